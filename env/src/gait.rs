//! Gait libraries: the file format, and evaluation of a reference at any gait phase.
//!
//! A gait is one half-stride (a step): single support on the stance foot, then flight,
//! ending at the other foot's touchdown. The second half-stride is its mirror, so the
//! phase phi in [0, 1) runs over the full two-step cycle of period 2 (T_ss + T_fl).
//! Per domain, every output is a Bezier curve in tau = t / T_d with pinned end points:
//! the 21 joint angles, and the poses (position, quaternion w-first) of the pelvis, both
//! feet and both hands in the yaw-aligned frame of the stance foot at touchdown, plus
//! separately fitted velocities (joint rates, frame linear and angular velocity in that
//! frame). The raw nodes (t, q, v and, for optimized gaits, a, u, contact forces) and the
//! solver's report are kept beside the curves. JSON, versioned by `format`.
use crate::bezier::Bezier;
use crate::mirror::mirror_name;
use crate::robot::Robot;
use crate::spatial::{yaw_of, YawFrame};
use mujoco_sys::{Data, ObjType};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Version of the library format written by this code.
pub const GAIT_LIBRARY_FORMAT: u32 = 1;

/// The bodies whose poses are reference outputs.
pub const OUTPUT_FRAMES: [&str; 5] = [
    "pelvis",
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_elbow_link",
    "right_elbow_link",
];

/// How the reference was made (the paper's Fig. 3 ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceType {
    /// The human step as retargeted, made periodic by construction.
    KinematicRetarget,
    /// Trajectory optimization without dynamics.
    KinematicOptimization,
    /// Dynamic trajectory optimization tracking the human step (the method).
    DynamicHuman,
    /// Dynamic trajectory optimization on a posture cost only.
    DynamicPosture,
}

/// The curves of one output frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameCurves {
    /// Position x, y, z.
    pub pos: Vec<Bezier>,
    /// Quaternion w, x, y, z (component-wise, renormalized on evaluation).
    pub quat: Vec<Bezier>,
    /// Linear velocity x, y, z.
    pub lin_vel: Vec<Bezier>,
    /// Angular velocity x, y, z.
    pub ang_vel: Vec<Bezier>,
}

/// One domain of a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// "single_support" or "flight".
    pub name: String,
    /// Duration (s).
    pub duration: f64,
    /// Joint angles, one curve per actuated joint.
    pub joints: Vec<Bezier>,
    /// Joint rates, fitted separately.
    pub joint_vel: Vec<Bezier>,
    /// Output frames in `OUTPUT_FRAMES` order.
    pub frames: Vec<FrameCurves>,
}

/// The raw nodes a gait was fitted to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Nodes {
    /// Times from the step's start (s).
    pub t: Vec<f64>,
    /// Configurations (nq each).
    pub q: Vec<Vec<f64>>,
    /// Velocities (nv each).
    pub v: Vec<Vec<f64>>,
    /// Accelerations (optimized gaits).
    pub a: Vec<Vec<f64>>,
    /// Joint torques (optimized gaits).
    pub u: Vec<Vec<f64>>,
    /// Stance-foot contact forces (optimized gaits).
    pub forces: Vec<Vec<f64>>,
}

/// One gait of the library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gait {
    /// Forward speed (m/s): step length / step duration.
    pub speed: f64,
    /// Stance foot of the first half-stride: 0 left, 1 right.
    pub stance: usize,
    /// Step length (m).
    pub step_length: f64,
    /// Single support, then flight.
    pub domains: Vec<Domain>,
    /// The fitted nodes.
    pub nodes: Nodes,
    /// Largest Bezier fit error over the nodes: (positions m, angles rad).
    pub fit_error: (f64, f64),
    /// The producer's report (solver residuals, iterations, times), free form.
    pub report: serde_json::Value,
}

/// A library of gaits of one reference type, sorted by speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitLibrary {
    /// Format version.
    pub format: u32,
    /// How the gaits were made.
    pub reference_type: ReferenceType,
    /// Joint names in curve order (must match the robot).
    pub joint_names: Vec<String>,
    /// Output frames in curve order.
    pub frames: Vec<String>,
    /// The gaits, by increasing speed.
    pub gaits: Vec<Gait>,
    /// Run record of the producer (config, seed, commit, versions).
    pub provenance: serde_json::Value,
}

/// Errors of reading or using a library.
#[derive(Debug, thiserror::Error)]
pub enum GaitError {
    /// Cannot read or write the file.
    #[error("gait library {path}: {message}")]
    Io {
        /// File.
        path: String,
        /// What failed.
        message: String,
    },
    /// The file does not fit this robot or this code.
    #[error("gait library {path}: {message}")]
    Invalid {
        /// File.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// A frame's reference at one instant, in the yaw-aligned stance-foot frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameRef {
    /// Position (m).
    pub pos: [f64; 3],
    /// Orientation, w-first, unit.
    pub quat: [f64; 4],
    /// Linear velocity (m/s).
    pub lin_vel: [f64; 3],
    /// Angular velocity (rad/s).
    pub ang_vel: [f64; 3],
}

/// The reference at one phase.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Joint angles.
    pub joints: Vec<f64>,
    /// Joint rates.
    pub joint_vel: Vec<f64>,
    /// Output frames.
    pub frames: Vec<FrameRef>,
    /// Domain index (0 single support, 1 flight or double support).
    pub domain: usize,
    /// Whether the stance foot is on the ground (single and double support, not flight).
    pub stance_down: bool,
    /// Current stance foot (0 left, 1 right).
    pub stance: usize,
    /// Whether this is the mirrored second half-stride.
    pub mirrored: bool,
}

impl Gait {
    /// Largest jump of any joint angle across the domain switch, the half-stride boundary
    /// and the cycle's wrap-around, evaluated 1e-9 of the phase either side (rad).
    pub fn boundary_jump(&self, mirror: &crate::mirror::Mirror, partners: &[usize]) -> f64 {
        let mut jump = 0.0f64;
        for phi in [
            self.domains[0].duration / self.period(),
            self.step_duration() / self.period(),
            1.0 - 1e-12,
        ] {
            let (a, b) = (
                self.eval(phi - 1e-9, mirror, partners),
                self.eval(phi + 1e-9, mirror, partners),
            );
            for (x, y) in a.joints.iter().zip(&b.joints) {
                jump = jump.max((x - y).abs());
            }
        }
        jump
    }
    /// Duration of one step (s).
    pub fn step_duration(&self) -> f64 {
        self.domains.iter().map(|d| d.duration).sum()
    }

    /// Whether this is a walking gait (its second domain is double support).
    pub fn is_walking(&self) -> bool {
        self.domains
            .get(1)
            .is_some_and(|d| d.name == "double_support")
    }

    /// Period of the full two-step cycle (s).
    pub fn period(&self) -> f64 {
        2.0 * self.step_duration()
    }

    /// The reference at phase `phi` (wrapped into [0, 1)). `mirror` is the robot's joint
    /// reflection (partner, sign) and `frame_partner` the mirror frame of each output.
    pub fn eval(
        &self,
        phi: f64,
        mirror: &crate::mirror::Mirror,
        frame_partner: &[usize],
    ) -> Reference {
        let t = phi.rem_euclid(1.0) * self.period();
        let step = self.step_duration();
        let mirrored = t >= step;
        let mut ts = if mirrored { t - step } else { t };
        let mut domain = 0;
        while domain + 1 < self.domains.len() && ts >= self.domains[domain].duration {
            ts -= self.domains[domain].duration;
            domain += 1;
        }
        let d = &self.domains[domain];
        let tau = (ts / d.duration).clamp(0.0, 1.0);
        // One basis per degree, shared by every curve of the domain.
        let mut bases: Vec<(usize, [f64; 16])> = vec![];
        let mut basis_of = |m: usize| -> [f64; 16] {
            if let Some(b) = bases.iter().find(|b| b.0 == m) {
                return b.1;
            }
            let mut b = [0.0; 16];
            crate::bezier::bernstein_into(m, tau, &mut b[..=m]);
            bases.push((m, b));
            b
        };
        let mut ev = |c: &Bezier| c.eval_basis(&basis_of(c.degree()));
        let joints: Vec<f64> = d.joints.iter().map(&mut ev).collect();
        let joint_vel: Vec<f64> = d.joint_vel.iter().map(&mut ev).collect();
        let frames: Vec<FrameRef> = d
            .frames
            .iter()
            .map(|f| {
                let mut e3 = |c: &[Bezier]| [ev(&c[0]), ev(&c[1]), ev(&c[2])];
                let pos = e3(&f.pos);
                let lin_vel = e3(&f.lin_vel);
                let ang_vel = e3(&f.ang_vel);
                let mut q = [
                    ev(&f.quat[0]),
                    ev(&f.quat[1]),
                    ev(&f.quat[2]),
                    ev(&f.quat[3]),
                ];
                let n = q.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
                q.iter_mut().for_each(|x| *x /= n);
                FrameRef {
                    pos,
                    quat: q,
                    lin_vel,
                    ang_vel,
                }
            })
            .collect();
        if !mirrored {
            return Reference {
                joints,
                joint_vel,
                frames,
                domain,
                stance_down: d.name != "flight",
                stance: self.stance,
                mirrored,
            };
        }
        let mut mj = joints.clone();
        let mut mjv = joint_vel.clone();
        mirror.joints(&joints, &mut mj);
        mirror.joints(&joint_vel, &mut mjv);
        let mframes = frame_partner
            .iter()
            .map(|&p| {
                let f = frames[p];
                FrameRef {
                    pos: [f.pos[0], -f.pos[1], f.pos[2]],
                    quat: [f.quat[0], -f.quat[1], f.quat[2], -f.quat[3]],
                    lin_vel: [f.lin_vel[0], -f.lin_vel[1], f.lin_vel[2]],
                    ang_vel: [-f.ang_vel[0], f.ang_vel[1], -f.ang_vel[2]],
                }
            })
            .collect();
        Reference {
            joints: mj,
            joint_vel: mjv,
            frames: mframes,
            domain,
            stance_down: d.name != "flight",
            stance: 1 - self.stance,
            mirrored,
        }
    }
}

impl GaitLibrary {
    /// A library of `gaits` for `robot` (sorted by speed), with the standard output frames.
    pub fn new(
        reference_type: ReferenceType,
        robot: &Robot,
        mut gaits: Vec<Gait>,
        provenance: serde_json::Value,
    ) -> GaitLibrary {
        gaits.sort_by(|a, b| a.speed.total_cmp(&b.speed));
        GaitLibrary {
            format: GAIT_LIBRARY_FORMAT,
            reference_type,
            joint_names: robot.joint_names.clone(),
            frames: OUTPUT_FRAMES.iter().map(|s| s.to_string()).collect(),
            gaits,
            provenance,
        }
    }

    /// Reads a library and checks it against `robot`.
    pub fn load(path: &Path, robot: &Robot) -> Result<GaitLibrary, GaitError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| GaitError::Io {
            path: p.clone(),
            message: e.to_string(),
        })?;
        let lib: GaitLibrary = serde_json::from_str(&text).map_err(|e| GaitError::Invalid {
            path: p.clone(),
            message: e.to_string(),
        })?;
        lib.check(robot, &p)?;
        Ok(lib)
    }

    /// Checks version, joint order and shape.
    pub fn check(&self, robot: &Robot, origin: &str) -> Result<(), GaitError> {
        let bad = |message: String| GaitError::Invalid {
            path: origin.to_string(),
            message,
        };
        if self.format != GAIT_LIBRARY_FORMAT {
            return Err(bad(format!(
                "format {} is not supported (expected {GAIT_LIBRARY_FORMAT})",
                self.format
            )));
        }
        if self.joint_names != robot.joint_names {
            return Err(bad("joint names or order differ from the robot's".into()));
        }
        if self.frames != OUTPUT_FRAMES {
            return Err(bad(format!(
                "frames {:?} are not the output frames {OUTPUT_FRAMES:?}",
                self.frames
            )));
        }
        if self.gaits.is_empty() {
            return Err(bad("no gaits".into()));
        }
        // Evaluation indexes 3 position, 4 quaternion, 3 + 3 velocity curves per frame, and
        // shares one basis of at most 16 coefficients.
        let curve_ok = |c: &Bezier| {
            (1..=16).contains(&c.coeffs.len()) && c.coeffs.iter().all(|x| x.is_finite())
        };
        let frame_ok = |f: &FrameCurves| {
            f.pos.len() == 3
                && f.quat.len() == 4
                && f.lin_vel.len() == 3
                && f.ang_vel.len() == 3
                && [&f.pos, &f.quat, &f.lin_vel, &f.ang_vel]
                    .iter()
                    .all(|cs| cs.iter().all(curve_ok))
        };
        for (i, g) in self.gaits.iter().enumerate() {
            if !(g.speed.is_finite() && g.step_length.is_finite()) {
                return Err(bad(format!(
                    "gaits[{i}]: speed {} and step_length {} must be finite",
                    g.speed, g.step_length
                )));
            }
            if g.stance > 1 {
                return Err(bad(format!("gaits[{i}]: stance {} (0 or 1)", g.stance)));
            }
            if g.domains.is_empty() {
                return Err(bad(format!("gaits[{i}] ({} m/s): no domains", g.speed)));
            }
            // A gait's speed is its step over the step's time: the library is looked up by
            // speed, so a speed that disagrees would hand out another gait.
            let step_s = g.step_duration();
            if step_s.is_finite() && step_s > 0.0 {
                let implied = g.step_length / step_s;
                if g.speed < -1e-9 || (g.speed - implied).abs() > 0.01 + 0.01 * implied.abs() {
                    return Err(bad(format!(
                        "gaits[{i}]: speed {} m/s, but its step is {:.3} m in {step_s:.3} s ({implied:.3} m/s)",
                        crate::config::short_number(g.speed),
                        g.step_length
                    )));
                }
            }
            let (nj, nf) = (self.joint_names.len(), self.frames.len());
            for (k, d) in g.domains.iter().enumerate() {
                let problem = if !(d.duration.is_finite() && d.duration > 0.0) {
                    Some(format!("duration {}", d.duration))
                } else if d.joints.len() != nj || d.joint_vel.len() != nj {
                    Some(format!(
                        "{} joint and {} joint-velocity curves for {nj} joints",
                        d.joints.len(),
                        d.joint_vel.len()
                    ))
                } else if d.frames.len() != nf {
                    Some(format!("{} frames for {nf}", d.frames.len()))
                } else if let Some(j) = d
                    .joints
                    .iter()
                    .chain(&d.joint_vel)
                    .position(|c| !curve_ok(c))
                {
                    let (what, j) = if j < nj {
                        ("joints", j)
                    } else {
                        ("joint_vel", j - nj)
                    };
                    Some(format!(
                        "{what}[{j}] ({}) is not a finite curve",
                        self.joint_names[j]
                    ))
                } else {
                    d.frames
                        .iter()
                        .position(|f| !frame_ok(f))
                        .map(|f| format!("frames[{f}] ({}) is not finite", self.frames[f]))
                };
                if let Some(p) = problem {
                    return Err(bad(format!(
                        "gaits[{i}] ({} m/s) domains[{k}]: {p}",
                        g.speed
                    )));
                }
            }
        }
        if self.gaits.windows(2).any(|w| w[0].speed > w[1].speed) {
            return Err(bad("gaits are not sorted by speed".into()));
        }
        if let Some(w) = self
            .gaits
            .windows(2)
            .find(|w| w[1].speed - w[0].speed < 1e-6)
        {
            return Err(bad(format!("two gaits at {:.3} m/s", w[0].speed)));
        }
        Ok(())
    }

    /// Writes the library atomically (a failed write leaves any old file intact).
    pub fn save(&self, path: &Path) -> Result<(), GaitError> {
        let text = serde_json::to_string(self).map_err(|e| GaitError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        crate::provenance::write_atomic(path, text.as_bytes()).map_err(|e| GaitError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }

    /// One library from several (a walking and a running one, say): the gaits of all,
    /// sorted by speed, for one lookup by commanded speed. The parts must agree on format,
    /// reference type, joints and frames, and no two gaits may share a speed (within
    /// 1e-6 m/s); `origins` names each part in errors. The provenance records each part's.
    pub fn merge(parts: Vec<(String, GaitLibrary)>) -> Result<GaitLibrary, GaitError> {
        let Some((first_origin, first)) = parts.first() else {
            return Err(GaitError::Invalid {
                path: "(merge)".into(),
                message: "no libraries to merge".into(),
            });
        };
        // Each gait with the library it came from, so a clash names both.
        let mut gaits: Vec<(Gait, &str)> = vec![];
        let mut provenance = serde_json::Map::new();
        for (origin, lib) in &parts {
            let bad = |message: String| GaitError::Invalid {
                path: origin.clone(),
                message,
            };
            if lib.format != first.format
                || lib.joint_names != first.joint_names
                || lib.frames != first.frames
            {
                return Err(bad(format!(
                    "format, joints or frames differ from {first_origin}'s"
                )));
            }
            if lib.reference_type != first.reference_type {
                return Err(bad(format!(
                    "reference type {:?} differs from {first_origin}'s {:?}",
                    lib.reference_type, first.reference_type
                )));
            }
            provenance.insert(origin.clone(), lib.provenance.clone());
            gaits.extend(lib.gaits.iter().map(|g| (g.clone(), origin.as_str())));
        }
        gaits.sort_by(|a, b| a.0.speed.total_cmp(&b.0.speed));
        if let Some(w) = gaits
            .windows(2)
            .find(|w| (w[1].0.speed - w[0].0.speed).abs() < 1e-6)
        {
            return Err(GaitError::Invalid {
                path: "(merge)".into(),
                message: format!(
                    "two gaits at {:.3} m/s (from {} and {})",
                    w[0].0.speed, w[0].1, w[1].1
                ),
            });
        }
        let gaits = gaits.into_iter().map(|(g, _)| g).collect();
        Ok(GaitLibrary {
            format: first.format,
            reference_type: first.reference_type,
            joint_names: first.joint_names.clone(),
            frames: first.frames.clone(),
            gaits,
            provenance: serde_json::json!({ "merged_from": provenance }),
        })
    }

    /// The gait nearest to `speed` (the paper picks by the commanded forward speed).
    pub fn nearest(&self, speed: f64) -> &Gait {
        self.gaits
            .iter()
            .min_by(|a, b| (a.speed - speed).abs().total_cmp(&(b.speed - speed).abs()))
            .expect("a checked library has gaits")
    }

    /// For each output frame, the index of its mirror frame.
    pub fn frame_partners(&self) -> Vec<usize> {
        self.frames
            .iter()
            .map(|f| {
                let m = mirror_name(f);
                self.frames.iter().position(|g| *g == m).unwrap_or(0)
            })
            .collect()
    }
}

/// Fits a running gait to one step's nodes: `t` from 0, `q` and `v` per node, `split` the
/// node index where flight begins (shared by both domains), `stance` the stance foot.
#[allow(clippy::too_many_arguments)]
pub fn fit_gait(
    robot: &Robot,
    nodes: Nodes,
    split: usize,
    stance: usize,
    degree: usize,
    report: serde_json::Value,
) -> Gait {
    fit_gait_with(
        robot,
        nodes,
        split,
        stance,
        degree,
        report,
        SecondDomain::flight(),
    )
}

/// The second domain of a step: its name and, when an impact opens it (the other foot's
/// touchdown at the start of a walking step's double support), the post-impact velocity
/// its curves start from instead of the node's pre-impact one.
#[derive(Debug, Clone)]
pub struct SecondDomain {
    /// "flight" or "double_support".
    pub name: &'static str,
    /// Post-impact velocity at the split node (nv), if an impact opens the domain.
    pub start_velocity: Option<Vec<f64>>,
}

impl SecondDomain {
    /// A running step's flight (no impact at its start).
    pub fn flight() -> Self {
        SecondDomain {
            name: "flight",
            start_velocity: None,
        }
    }

    /// A walking step's double support, opened by the impact that ends in `v_plus`.
    pub fn double_support(v_plus: Vec<f64>) -> Self {
        SecondDomain {
            name: "double_support",
            start_velocity: Some(v_plus),
        }
    }
}

/// Fits a gait to one step's nodes, as [`fit_gait`], with the second domain `second`.
#[allow(clippy::too_many_arguments)]
pub fn fit_gait_with(
    robot: &Robot,
    nodes: Nodes,
    split: usize,
    stance: usize,
    degree: usize,
    report: serde_json::Value,
    second: SecondDomain,
) -> Gait {
    let m = &robot.model;
    let mut d = Data::new(m);
    let nv = m.nv();
    let frame_ids: Vec<usize> = OUTPUT_FRAMES
        .iter()
        .map(|f| m.require_id(ObjType::Body, f).expect("output frame exists"))
        .collect();
    // The stance-foot frame at touchdown, yaw-aligned.
    d.qpos_mut().copy_from_slice(&nodes.q[0]);
    d.kinematics_com(m);
    let foot = robot.foot_bodies[stance];
    let p0 = [
        d.xpos()[3 * foot],
        d.xpos()[3 * foot + 1],
        d.xpos()[3 * foot + 2],
    ];
    let yaw = yaw_of(&d.xquat()[4 * foot..4 * foot + 4]);
    let yf = YawFrame::new(yaw);
    let rot = |v: [f64; 3]| yf.to_local(v);
    // Per node: [frame][pos 3, quat 4, lin 3, ang 3].
    let mut per_node: Vec<Vec<[f64; 13]>> = vec![];
    let mut jacp = vec![0.0; 3 * nv];
    let mut jacr = vec![0.0; 3 * nv];
    // The split node once more with the post-impact velocity (the second domain's start).
    let impact_node = second.start_velocity.as_ref().map(|v| (split, v));
    let node_list: Vec<(&Vec<f64>, &Vec<f64>)> = nodes
        .q
        .iter()
        .zip(&nodes.v)
        .chain(impact_node.map(|(k, v)| (&nodes.q[k], v)))
        .collect();
    for (q, v) in node_list {
        d.qpos_mut().copy_from_slice(q);
        d.kinematics_com(m);
        let mut frames = vec![];
        for &b in &frame_ids {
            let p = rot([
                d.xpos()[3 * b] - p0[0],
                d.xpos()[3 * b + 1] - p0[1],
                d.xpos()[3 * b + 2] - p0[2],
            ]);
            // Left-multiply by the inverse stance yaw.
            let qr = yf.quat_to_local(&d.xquat()[4 * b..4 * b + 4]);
            d.jac_body(m, b, Some(&mut jacp), Some(&mut jacr));
            let mul = |j: &[f64]| {
                let mut o = [0.0; 3];
                for r in 0..3 {
                    o[r] = (0..nv).map(|k| j[r * nv + k] * v[k]).sum();
                }
                rot(o)
            };
            let (lv, av) = (mul(&jacp), mul(&jacr));
            let mut row = [0.0; 13];
            row[..3].copy_from_slice(&p);
            row[3..7].copy_from_slice(&qr);
            row[7..10].copy_from_slice(&lv);
            row[10..13].copy_from_slice(&av);
            frames.push(row);
        }
        per_node.push(frames);
    }
    let n = nodes.t.len();
    let bounds = [(0usize, split), (split, n - 1)];
    let names = ["single_support", second.name];
    // Node k's per-node row and velocity in domain di: the post-impact ones at the start
    // of the second domain when an impact opens it.
    let row_of = |di: usize, k: usize| {
        if di == 1 && k == split && second.start_velocity.is_some() {
            n
        } else {
            k
        }
    };
    let vel_of = |di: usize, k: usize| -> &[f64] {
        match (&second.start_velocity, di == 1 && k == split) {
            (Some(v), true) => v,
            _ => &nodes.v[k],
        }
    };
    let mut err_pos = 0.0f64;
    let mut err_ang = 0.0f64;
    let mut domains = vec![];
    for (di, &(a, b)) in bounds.iter().enumerate() {
        let (t0, t1) = (nodes.t[a], nodes.t[b]);
        let tau: Vec<f64> = (a..=b).map(|k| (nodes.t[k] - t0) / (t1 - t0)).collect();
        let fit = |ys: Vec<f64>| {
            let samples: Vec<(f64, f64)> = tau.iter().copied().zip(ys).collect();
            let deg = degree.min(samples.len() + 2).max(1);
            let bz = Bezier::fit(&samples, deg, 1e-6);
            let e = bz.max_error(&samples);
            (bz, e)
        };
        let mut joints = vec![];
        let mut joint_vel = vec![];
        for (j, (&qa, &va)) in robot.qpos_adr.iter().zip(&robot.dof_adr).enumerate() {
            let _ = j;
            let (bz, e) = fit((a..=b).map(|k| nodes.q[k][qa]).collect());
            err_ang = err_ang.max(e);
            joints.push(bz);
            joint_vel.push(fit((a..=b).map(|k| vel_of(di, k)[va]).collect()).0);
        }
        let mut frames = vec![];
        #[allow(clippy::needless_range_loop)]
        for f in 0..frame_ids.len() {
            let comp = |i: usize| fit((a..=b).map(|k| per_node[row_of(di, k)][f][i]).collect());
            let pos: Vec<Bezier> = (0..3)
                .map(|i| {
                    let (bz, e) = comp(i);
                    err_pos = err_pos.max(e);
                    bz
                })
                .collect();
            let quat = (3..7)
                .map(|i| {
                    let (bz, e) = comp(i);
                    err_ang = err_ang.max(2.0 * e);
                    bz
                })
                .collect();
            frames.push(FrameCurves {
                pos,
                quat,
                lin_vel: (7..10).map(|i| comp(i).0).collect(),
                ang_vel: (10..13).map(|i| comp(i).0).collect(),
            });
        }
        domains.push(Domain {
            name: names[di].to_string(),
            duration: t1 - t0,
            joints,
            joint_vel,
            frames,
        });
    }
    let (qa, qb) = (&nodes.q[0], &nodes.q[n - 1]);
    // The advance along the heading (x) axis: the shift of the mirrored periodicity
    // q_N = Mirror(q_0) + L e_x (the pelvis also moves laterally, by -2 y_0).
    let step_length = qb[0] - qa[0];
    let duration = nodes.t[n - 1] - nodes.t[0];
    Gait {
        speed: step_length / duration,
        stance,
        step_length,
        domains,
        nodes,
        fit_error: (err_pos, err_ang),
        report,
    }
}

/// How far outside a range (m/s) a gait's stored speed may lie and still count as inside.
const SPEED_TOLERANCE: f64 = 1e-6;

/// The index of the item whose `key` (a speed) is nearest `speed` among the items with
/// `range[0] <= key <= range[1]` (to 1e-6 m/s), or among all items when none is inside;
/// None if `items` is empty.
///
/// A policy's command picks its gait by this rule (training, deployment, policy sets).
/// At the end of a range the plain nearest can fall outside it: on the merged library a
/// 1.1 m/s command is exactly as near the 1.0 m/s walking gait as the 1.2 m/s running
/// one, and the first of two equals is the walking gait, which a running policy
/// (1.1-3.7 m/s) does not run on.
pub fn nearest_within<T>(
    items: &[T],
    speed: f64,
    range: [f64; 2],
    key: impl Fn(&T) -> f64,
) -> Option<usize> {
    let distance = |i: &usize| (key(&items[*i]) - speed).abs();
    // A gait solved "at 0 m/s" may store -9e-18.
    let inside = |i: &usize| {
        (range[0] - SPEED_TOLERANCE..=range[1] + SPEED_TOLERANCE).contains(&key(&items[*i]))
    };
    let pick = |pool: &mut dyn Iterator<Item = usize>| {
        pool.min_by(|a, b| distance(a).total_cmp(&distance(b)))
    };
    pick(&mut (0..items.len()).filter(inside)).or_else(|| pick(&mut (0..items.len())))
}

#[cfg(test)]
mod nearest_tests {
    use super::nearest_within;

    #[test]
    fn a_command_at_the_end_of_its_range_picks_a_gait_inside_it() {
        let speeds = [
            -9.050731179009428e-18,
            0.5,
            1.0000000000000004,
            1.1999999999999997,
            1.4,
        ];
        let key = |v: &f64| *v;
        // The plain nearest of 1.1 is the walking gait (the first of two equals).
        let plain = nearest_within(&speeds, 1.1, [f64::NEG_INFINITY, f64::INFINITY], key);
        assert_eq!(plain, Some(2));
        assert_eq!(nearest_within(&speeds, 1.1, [1.1, 3.7], key), Some(3));
        assert_eq!(nearest_within(&speeds, 1.1, [0.0, 1.1], key), Some(2));
        // The stepping-in-place gait, stored a hair below 0, is inside [0, 1.1].
        assert_eq!(nearest_within(&speeds, 0.0, [0.0, 1.1], key), Some(0));
        assert_eq!(nearest_within(&speeds, 3.0, [1.1, 3.7], key), Some(4));
        // No gait inside: the nearest of all.
        assert_eq!(nearest_within(&speeds, 2.0, [1.8, 2.5], key), Some(4));
        assert_eq!(nearest_within(&[] as &[f64], 1.0, [0.0, 1.0], key), None);
    }
}
