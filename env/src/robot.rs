//! The G1 as chase simulates it: scene assembly from the upstream MJCF, joint tables, PD
//! gains, default pose and the LAFAN-G1 column map.
use crate::config::{
    ConfigError, FootCollision, Integrator, RobotConfig, SelfCollision, SimOptions, Solver,
};
use crate::mirror::Mirror;
use mujoco_sys::{ffi, GeomContact, GeomDef, GeomKind, Model, ObjType, Spec};
use std::path::Path;
use std::sync::Arc;

/// Errors of building the robot.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// Bad configuration file or value.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// MuJoCo refused the model (its message included).
    #[error(transparent)]
    Mujoco(#[from] mujoco_sys::Error),
    /// The config and the model disagree (a joint in no motor group, an unknown name, ...).
    #[error("robot {0}")]
    Mismatch(String),
}

/// Contact bit of the floor and obstacles (`contype`); robot geoms carry it in
/// `conaffinity`, so they touch the world but never each other.
pub const WORLD_CONTACT_BIT: i32 = 1;
/// Contact bit of robot-robot contacts: with [`SelfCollision::Legs`] the left leg's geoms
/// carry it in `contype` and the right leg's in `conaffinity` (left touches right, neither
/// touches itself); with [`SelfCollision::All`] every robot geom carries it in both.
pub const SELF_CONTACT_BIT: i32 = 2;

/// The leg (0 left, 1 right) a collision geom of mjlab's G1 belongs to, by name.
pub fn leg_of_geom(name: &str) -> Option<usize> {
    const PARTS: [&str; 5] = ["hip", "thigh", "shin", "linkage_brace", "foot"];
    for (side, prefix) in ["left_", "right_"].into_iter().enumerate() {
        if let Some(rest) = name.strip_prefix(prefix) {
            if PARTS.iter().any(|p| rest.starts_with(p)) {
                return Some(side);
            }
        }
    }
    None
}

/// The assembled robot with everything later stages look up by index.
#[derive(Debug)]
pub struct Robot {
    /// The configuration it was built from.
    pub config: RobotConfig,
    /// The compiled model (shared by all environments without randomization).
    pub model: Arc<Model>,
    /// The actuated joints in model order (= actuator order = action order).
    pub joint_names: Vec<String>,
    /// qpos address of each actuated joint.
    pub qpos_adr: Vec<usize>,
    /// dof address of each actuated joint.
    pub dof_adr: Vec<usize>,
    /// Joint limits (rad).
    pub joint_range: Vec<[f64; 2]>,
    /// Default joint angles (rad).
    pub default_joint_pos: Vec<f64>,
    /// Default full configuration: base at `base_height`, identity orientation, default pose.
    pub default_qpos: Vec<f64>,
    /// PD stiffness K (N m / rad), after `gain_scale`.
    pub kp: Vec<f64>,
    /// PD damping D (N m s / rad), after `gain_scale`.
    pub kd: Vec<f64>,
    /// Effort limits (N m).
    pub effort: Vec<f64>,
    /// Velocity limits (rad/s).
    pub velocity_limit: Vec<f64>,
    /// Armature per actuated joint.
    pub armature: Vec<f64>,
    /// Action scale s_j = factor * effort_j / K_j (computed from the unscaled K).
    pub action_scale: Vec<f64>,
    /// The 29 joint names of the upstream model, which are the LAFAN-G1 CSV columns 7..36.
    pub source_joint_names: Vec<String>,
    /// For each actuated joint, its column among the 29 source joints.
    pub source_columns: Vec<usize>,
    /// Left-right reflection.
    pub mirror: Mirror,
    /// Body ids of the left and right ankle-roll links (the feet).
    pub foot_bodies: [usize; 2],
    /// Contact geoms of the left and right foot.
    pub foot_geoms: [Vec<usize>; 2],
    /// Body id of the pelvis (floating base).
    pub pelvis_body: usize,
    /// Body id of the randomized torso.
    pub torso_body: usize,
    /// Geom id of the floor.
    pub floor_geom: usize,
    /// The assembled scene as MJCF, for inspection and for clients in other languages.
    pub xml: String,
    /// What the scene adds to the robot and its floor (obstacles, sensor sites); a render
    /// copy is built with the same.
    pub scene: SceneExtras,
}

/// The contact of the world's geoms (the floor, obstacles): every robot geom with the world
/// bit in its affinity touches them; condim 3, friction 1.
fn world_contact() -> GeomContact {
    GeomContact {
        contype: WORLD_CONTACT_BIT,
        conaffinity: 0,
        condim: 3,
        priority: 0,
        friction: [1.0, 0.005, 0.0001],
    }
}

/// What a scene adds to the robot and its floor: static world geoms (obstacles) and sites
/// on the robot's bodies (sensor mounts).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneExtras {
    /// Geoms on the world body.
    pub world_geoms: Vec<GeomDef>,
    /// Sites: (body, name, position in the body frame).
    pub sites: Vec<(String, String, [f64; 3])>,
}

impl SceneExtras {
    /// A static obstacle geom the robot collides with: every robot geom that touches the
    /// floor touches it (the floor's contact bits, condim 3, friction 1), visual group 0.
    pub fn obstacle(
        name: &str,
        kind: GeomKind,
        size: [f64; 3],
        pos: [f64; 3],
        yaw: f64,
    ) -> GeomDef {
        let (s, c) = (yaw / 2.0).sin_cos();
        GeomDef {
            name: name.to_string(),
            kind,
            size,
            pos,
            quat: [c, 0.0, 0.0, s],
            contact: world_contact(),
            group: 0,
            rgba: [0.8, 0.3, 0.2, 1.0],
            mass: 0.0,
        }
    }
}

fn is_foot_capsule(name: &str) -> bool {
    let rest = name
        .strip_prefix("left_foot")
        .or_else(|| name.strip_prefix("right_foot"));
    matches!(rest, Some(r) if r.ends_with("_collision") && r.len() == "1_collision".len())
}

impl Robot {
    /// Builds the default robot from `configs/robot/g1.toml`.
    pub fn load_default() -> Result<Robot, RobotError> {
        Robot::from_config_file(&RobotConfig::default_path())
    }

    /// Builds the robot described by a config file.
    pub fn from_config_file(path: &Path) -> Result<Robot, RobotError> {
        Robot::build(RobotConfig::load(path)?).map_err(|e| match e {
            RobotError::Mismatch(m) => {
                RobotError::Mismatch(format!("config {}: {m}", path.display()))
            }
            e => e,
        })
    }

    /// Builds the robot: parse the upstream MJCF, weld, strip, add floor, feet, actuators
    /// and options, compile, and derive the joint tables.
    pub fn build(config: RobotConfig) -> Result<Robot, RobotError> {
        Robot::build_in_scene(config, SceneExtras::default())
    }

    /// [`Robot::build`] with `scene`'s world geoms and robot sites added before compiling.
    pub fn build_in_scene(config: RobotConfig, scene: SceneExtras) -> Result<Robot, RobotError> {
        let mut spec = Spec::from_file(config.model_path())?;
        let source_joint_names: Vec<String> = spec
            .joint_names()
            .into_iter()
            .filter(|n| n != "floating_base_joint")
            .collect();
        for j in &config.welded_joints {
            spec.delete_joint(j)
                .map_err(|e| RobotError::Mismatch(format!("welded_joints: {e}")))?;
        }
        if !config.keep_sensors {
            spec.delete_all_sensors()?;
        }
        Self::assemble_contacts(&mut spec, &config)?;
        Self::add_actuators(&mut spec, &config)?;
        for g in &scene.world_geoms {
            spec.add_geom("world", g)?;
        }
        for (body, name, pos) in &scene.sites {
            spec.add_site(body, name, *pos)?;
        }
        apply_sim_options(spec.option_mut(), &config.sim);
        let model = spec.compile()?;
        let xml = spec.to_xml_string()?;
        let mut robot = Self::from_model(config, model, source_joint_names, xml)?;
        robot.scene = scene;
        Ok(robot)
    }

    fn assemble_contacts(spec: &mut Spec, config: &RobotConfig) -> Result<(), RobotError> {
        let c = &config.collision;
        if config.strip_visual_meshes {
            spec.delete_geoms_where(|g| g.kind == GeomKind::Mesh)?;
            spec.delete_all_meshes()?;
        }
        let corner_spheres = c.feet == FootCollision::CornerSpheres;
        let fall = c.fall_contacts;
        let selfc = c.self_collision;
        // With corner spheres the foot capsules leave the floor contact; they stay as the
        // feet's volume against the other leg when self-collision is on.
        let keep_foot_volume = corner_spheres && selfc != SelfCollision::None;
        spec.delete_geoms_where(|g| {
            let foot = is_foot_capsule(&g.name);
            let collides = g.contype != 0 || g.conaffinity != 0;
            (foot && corner_spheres && !keep_foot_volume) || (!foot && collides && !fall)
        })?;
        // The self-collision bits of a geom (contype, conaffinity).
        let self_bits = |name: &str| -> (i32, i32) {
            match (selfc, leg_of_geom(name)) {
                (SelfCollision::None, _) => (0, 0),
                (SelfCollision::Legs, Some(0)) => (SELF_CONTACT_BIT, 0),
                (SelfCollision::Legs, Some(_)) => (0, SELF_CONTACT_BIT),
                (SelfCollision::Legs, None) => (0, 0),
                (SelfCollision::All, _) => (SELF_CONTACT_BIT, SELF_CONTACT_BIT),
            }
        };
        let contact = |name: &str, world: bool, foot: bool| {
            let (t, a) = self_bits(name);
            GeomContact {
                contype: t,
                conaffinity: a | if world { WORLD_CONTACT_BIT } else { 0 },
                condim: if foot { 3 } else { 1 },
                priority: if foot { 1 } else { 0 },
                friction: if foot {
                    [c.foot_friction, 0.005, 0.0001]
                } else {
                    [1.0, 0.005, 0.0001]
                },
            }
        };
        let foot_contact = GeomContact {
            contype: 0,
            conaffinity: WORLD_CONTACT_BIT,
            condim: 3,
            priority: 1,
            friction: [c.foot_friction, 0.005, 0.0001],
        };
        for g in spec.geoms() {
            if g.contype == 0 && g.conaffinity == 0 {
                continue;
            }
            let foot = is_foot_capsule(&g.name);
            let world = !(foot && corner_spheres);
            spec.set_geom_contact(&g.name, contact(&g.name, world, foot))?;
        }
        if corner_spheres {
            for side in ["left", "right"] {
                for (i, xy) in c.corner_xy.iter().enumerate() {
                    spec.add_geom(
                        &format!("{side}_ankle_roll_link"),
                        &GeomDef {
                            name: format!("{side}_foot_corner{i}"),
                            kind: GeomKind::Sphere,
                            size: [c.corner_radius, 0.0, 0.0],
                            pos: [xy[0], xy[1], c.corner_z],
                            quat: [1.0, 0.0, 0.0, 0.0],
                            contact: GeomContact {
                                contype: self_bits(&format!("{side}_foot_corner{i}")).0,
                                conaffinity: foot_contact.conaffinity
                                    | self_bits(&format!("{side}_foot_corner{i}")).1,
                                ..foot_contact
                            },
                            group: 3,
                            rgba: [0.9, 0.3, 0.1, 1.0],
                            mass: 0.0,
                        },
                    )?;
                }
            }
        }
        spec.add_geom(
            "world",
            &GeomDef {
                name: "floor".into(),
                kind: GeomKind::Plane,
                size: [0.0, 0.0, 0.05],
                pos: [0.0; 3],
                quat: [1.0, 0.0, 0.0, 0.0],
                contact: world_contact(),
                group: 0,
                rgba: [0.5, 0.55, 0.6, 1.0],
                mass: 0.0,
            },
        )?;
        Ok(())
    }

    fn add_actuators(spec: &mut Spec, config: &RobotConfig) -> Result<(), RobotError> {
        let welded: std::collections::HashSet<&str> =
            config.welded_joints.iter().map(String::as_str).collect();
        let omega = 2.0 * std::f64::consts::PI * config.pd.natural_frequency_hz;
        for joint in spec.joint_names() {
            if joint == "floating_base_joint" || welded.contains(joint.as_str()) {
                continue;
            }
            let group = config
                .pd
                .groups
                .iter()
                .find(|g| g.joints.iter().any(|j| j == &joint))
                .ok_or_else(|| {
                    RobotError::Mismatch(format!(
                        "joint {joint:?} is actuated but in no pd.groups entry"
                    ))
                })?;
            let kp = config.pd.gain_scale * group.armature * omega * omega;
            let kv = config.pd.gain_scale * 2.0 * config.pd.damping_ratio * group.armature * omega;
            spec.set_joint_dynamics(&joint, group.armature, 0.0, 0.0)?;
            let name = joint.trim_end_matches("_joint").to_string();
            spec.add_position_actuator(&name, &joint, kp, kv, group.effort)?;
        }
        Ok(())
    }

    fn from_model(
        config: RobotConfig,
        model: Model,
        source_joint_names: Vec<String>,
        xml: String,
    ) -> Result<Robot, RobotError> {
        let mismatch = RobotError::Mismatch;
        let njnt = model.njnt();
        if model.raw().jnt_type.is_null()
            || njnt < 2
            || model.jnt_type()[0] != ffi::mjJNT_FREE as i32
        {
            return Err(mismatch(
                "model: the first joint must be the floating base".into(),
            ));
        }
        let mut joint_names = Vec::new();
        let (mut qpos_adr, mut dof_adr, mut joint_range) = (vec![], vec![], vec![]);
        for j in 1..njnt {
            joint_names.push(
                model
                    .name(ObjType::Joint, j)
                    .unwrap_or_default()
                    .to_string(),
            );
            qpos_adr.push(model.jnt_qposadr()[j] as usize);
            dof_adr.push(model.jnt_dofadr()[j] as usize);
            joint_range.push([model.jnt_range()[2 * j], model.jnt_range()[2 * j + 1]]);
        }
        let n = joint_names.len();
        if model.nu() != n {
            return Err(mismatch(format!(
                "has {} actuators for {n} joints",
                model.nu()
            )));
        }
        for name in config.default_pose.keys() {
            if !joint_names.contains(name) {
                return Err(mismatch(format!(
                    "default_pose.{name}: no such actuated joint"
                )));
            }
        }
        for (name, &v) in &config.default_pose {
            if let Some(i) = joint_names.iter().position(|n| n == name) {
                let [lo, hi] = joint_range[i];
                if lo < hi && !(lo..=hi).contains(&v) {
                    return Err(mismatch(format!(
                        "default_pose.{name}: {v} rad is outside the joint range [{lo}, {hi}]"
                    )));
                }
            }
        }
        for (gi, g) in config.pd.groups.iter().enumerate() {
            for j in &g.joints {
                if !joint_names.contains(j) {
                    return Err(mismatch(format!(
                        "pd.groups[{gi}] ({}): no actuated joint {j:?}",
                        g.name
                    )));
                }
            }
        }
        let group_of = |name: &str| {
            config
                .pd
                .groups
                .iter()
                .find(|g| g.joints.iter().any(|j| j == name))
                .expect("checked in add_actuators")
        };
        let omega = 2.0 * std::f64::consts::PI * config.pd.natural_frequency_hz;
        let mut kp = vec![];
        let mut kd = vec![];
        let mut effort = vec![];
        let mut velocity_limit = vec![];
        let mut armature = vec![];
        let mut action_scale = vec![];
        for name in &joint_names {
            let g = group_of(name);
            let k = g.armature * omega * omega;
            kp.push(config.pd.gain_scale * k);
            kd.push(config.pd.gain_scale * 2.0 * config.pd.damping_ratio * g.armature * omega);
            effort.push(g.effort);
            velocity_limit.push(g.velocity_limit);
            armature.push(g.armature);
            action_scale.push(config.pd.action_scale_factor * g.effort / k);
        }
        let default_joint_pos: Vec<f64> = joint_names
            .iter()
            .map(|n| config.default_pose.get(n).copied().unwrap_or(0.0))
            .collect();
        let mut default_qpos = model.qpos0().to_vec();
        default_qpos[..7].copy_from_slice(&[0.0, 0.0, config.base_height, 1.0, 0.0, 0.0, 0.0]);
        for (i, &a) in qpos_adr.iter().enumerate() {
            default_qpos[a] = default_joint_pos[i];
        }
        let source_columns = joint_names
            .iter()
            .map(|n| {
                source_joint_names
                    .iter()
                    .position(|s| s == n)
                    .ok_or_else(|| mismatch(format!("joint {n:?} not among the source joints")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let body = |name: &str| model.require_id(ObjType::Body, name);
        let foot_bodies = [
            body("left_ankle_roll_link")?,
            body("right_ankle_roll_link")?,
        ];
        let foot_geoms = foot_bodies.map(|b| {
            (0..model.ngeom())
                .filter(|&g| {
                    model.geom_bodyid()[g] as usize == b
                        && model.geom_conaffinity()[g] & WORLD_CONTACT_BIT != 0
                })
                .collect::<Vec<_>>()
        });
        let pelvis_body = body("pelvis")?;
        let torso_body =
            body(&config.torso_body).map_err(|e| mismatch(format!("torso_body: {e}")))?;
        let floor_geom = model.require_id(ObjType::Geom, "floor")?;
        let mirror = Mirror::from_model(&model, &joint_names, &qpos_adr, &dof_adr)?;
        Ok(Robot {
            config,
            model: Arc::new(model),
            joint_names,
            qpos_adr,
            dof_adr,
            joint_range,
            default_joint_pos,
            default_qpos,
            kp,
            kd,
            effort,
            velocity_limit,
            armature,
            action_scale,
            source_joint_names,
            source_columns,
            mirror,
            foot_bodies,
            foot_geoms,
            pelvis_body,
            torso_body,
            floor_geom,
            xml,
            scene: SceneExtras::default(),
        })
    }

    /// Number of actuated joints (21 for the running G1).
    pub fn num_joints(&self) -> usize {
        self.joint_names.len()
    }

    /// Joint targets for a normalized action: q* = q_default + s a.
    pub fn action_to_targets(&self, action: &[f64], targets: &mut [f64]) {
        for j in 0..self.num_joints() {
            targets[j] = self.default_joint_pos[j] + self.action_scale[j] * action[j];
        }
    }
}

/// Writes simulator options into an `mjOption` (used by the scene builder and by the
/// sim-to-sim suite on compiled models).
pub fn apply_sim_options(opt: &mut ffi::mjOption, sim: &SimOptions) {
    opt.timestep = sim.timestep;
    opt.integrator = match sim.integrator {
        Integrator::Euler => ffi::mjINT_EULER,
        Integrator::Rk4 => ffi::mjINT_RK4,
        Integrator::Implicit => ffi::mjINT_IMPLICIT,
        Integrator::Implicitfast => ffi::mjINT_IMPLICITFAST,
    } as i32;
    opt.solver = match sim.solver {
        Solver::Pgs => ffi::mjSOL_PGS,
        Solver::Cg => ffi::mjSOL_CG,
        Solver::Newton => ffi::mjSOL_NEWTON,
    } as i32;
    opt.iterations = sim.iterations;
    opt.ls_iterations = sim.ls_iterations;
    opt.cone = match sim.cone {
        crate::config::Cone::Pyramidal => ffi::mjCONE_PYRAMIDAL,
        crate::config::Cone::Elliptic => ffi::mjCONE_ELLIPTIC,
    } as i32;
    opt.impratio = sim.impratio;
}
