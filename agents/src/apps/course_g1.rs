//! The G1 on an obstacle course: the training physics' G1 (its collision model, self-
//! collisions included) in a scene with the course's obstacles as static MuJoCo geoms,
//! driven by an exported policy or policy set at its own rate, holding the latest body
//! velocity command of the autonomy stack ([`chase_autonomy::course_robot::CourseRobot`]).
//!
//! - **Policy**: a [`SetDriver`] (the walking / running switch with hysteresis inside);
//!   each command is clipped to the ranges the active policy trained on. A control tick of
//!   `dt` runs the policy steps due by then (50 Hz policies: one step per two 100 Hz ticks).
//! - **Start**: the first policy's running start on its gait nearest the course speed,
//!   moved to the course's start (x = y = 0, its heading kept).
//! - **Lidar**: a site on the torso at the head ([`LIDAR_SITE_POS`], about 1.25 m above the
//!   floor standing), so the scan moves and tilts with the torso; the rays see only visual
//!   group 0 (floor and obstacles): the robot's geoms are in groups 2 and 3.
//! - **Collision**: any MuJoCo contact between a robot geom and an obstacle geom. Every
//!   robot geom that touches the floor touches the obstacles (the floor's contact bits).
//! - **Fall**: pelvis below [`FALL_HEIGHT_M`](crate::deploy::FALL_HEIGHT_M) (the training
//!   termination).
use crate::error::TrainError;
use crate::eval::ClearanceMeter;
use crate::policy_set::PolicySet;
use crate::set_driver::SetDriver;
use chase_autonomy::command::VelocityDriven;
use chase_autonomy::course::{Course, Obstacle};
use chase_autonomy::course_robot::CourseRobot;
use chase_autonomy::geometry::{BodyCommand, Pose2};
use chase_autonomy::lidar::Lidar;
use chase_env::batch::BatchedSim;
use chase_env::spatial::{heading_velocity, rotation_matrix, yaw_of};
use chase_env::video::{RobotVideo, VideoConfig, VideoError, VideoSummary};
use chase_env::{DomainRandomization, Robot, RobotConfig, SceneExtras};
use mujoco_sys::{GeomKind, Marker, ObjType};
use std::sync::Arc;

/// Lidar position in the torso frame (m): at the head, where the G1's Mid-360 sits (the
/// head's collision sphere is centred at z = 0.43 in `torso_link`, the robot config's
/// `torso_body`).
pub const LIDAR_SITE_POS: [f64; 3] = [0.0, 0.0, 0.43];
/// The visual groups the lidar sees: group 0 (floor, obstacles) only.
pub const LIDAR_GROUPS: [u8; 6] = [1, 0, 0, 0, 0, 0];
/// Obstacles farther than this from the pelvis in the plane (m) are skipped by the
/// clearance search before any distance query (no G1 geom reaches farther).
pub const BODY_REACH_M: f64 = 1.0;

/// The course's obstacles as static geoms of the robot's scene (named `obstacle{i}`, the
/// stand-in scene's names) and the lidar site on `torso_body`.
pub fn course_scene(course: &Course, torso_body: &str) -> SceneExtras {
    let h = course.obstacle_height;
    let world_geoms = course
        .obstacles
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let name = format!("obstacle{i}");
            match *o {
                Obstacle::Post { x, y, radius } => SceneExtras::obstacle(
                    &name,
                    GeomKind::Cylinder,
                    [radius, h / 2.0, 0.0],
                    [x, y, h / 2.0],
                    0.0,
                ),
                Obstacle::Wall {
                    from,
                    to,
                    thickness,
                } => {
                    let (cx, cy) = ((from[0] + to[0]) / 2.0, (from[1] + to[1]) / 2.0);
                    let len = (to[0] - from[0]).hypot(to[1] - from[1]);
                    let yaw = (to[1] - from[1]).atan2(to[0] - from[0]);
                    SceneExtras::obstacle(
                        &name,
                        GeomKind::Box,
                        [len / 2.0, thickness / 2.0, h / 2.0],
                        [cx, cy, h / 2.0],
                        yaw,
                    )
                }
            }
        })
        .collect();
    SceneExtras {
        world_geoms,
        sites: vec![(torso_body.into(), "lidar".into(), LIDAR_SITE_POS)],
    }
}

/// The policy-driven G1 on a course.
pub struct G1CourseRobot<'a> {
    robot: Arc<Robot>,
    sim: BatchedSim,
    driver: SetDriver<'a>,
    cmd: BodyCommand,
    /// The command the active policy saw at its last step (clipped to its ranges).
    pub seen: [f64; 3],
    time: f64,
    /// Policy steps run.
    policy_steps: u64,
    /// The simulation left the schedule of policy steps (MuJoCo reset it after a
    /// divergence): counted as a fall.
    diverged: bool,
    /// Physics steps of the last control tick with a robot-obstacle contact.
    contact_substeps: usize,
    obstacles: Vec<Obstacle>,
    obstacle_geoms: Vec<usize>,
    robot_geoms: Vec<usize>,
    is_obstacle: Vec<bool>,
    lidar_site: usize,
    clearance: ClearanceMeter,
    video: Option<RobotVideo>,
}

impl<'a> G1CourseRobot<'a> {
    /// The G1 of `config` in `course`'s scene, driven by `set`, started on the first
    /// policy's running start nearest `speed` at the course's start; `dr` randomizes the
    /// robot (seeded by `seed`).
    pub fn new(
        set: &'a PolicySet,
        config: RobotConfig,
        course: &Course,
        speed: f64,
        dr: Option<DomainRandomization>,
        seed: u64,
    ) -> Result<G1CourseRobot<'a>, TrainError> {
        if !config.collision.fall_contacts {
            return Err(TrainError::Refused(
                "the robot config has collision.fall_contacts = false: only the feet would \
                 collide, so a body hitting an obstacle would go unseen"
                    .into(),
            ));
        }
        let scene = course_scene(course, &config.torso_body);
        let robot = Arc::new(Robot::build_in_scene(config, scene)?);
        let (driver, start) = SetDriver::new(set, &robot, speed, 1)?;
        let mut sim = start.sim(robot.clone(), 1, 1, seed, dr);
        let mut qpos = start.qpos.clone();
        qpos[0] = 0.0;
        qpos[1] = 0.0;
        sim.reset(0, &qpos, &start.qvel);
        let m = &robot.model;
        let obstacle_geoms = (0..course.obstacles.len())
            .map(|i| m.require_id(ObjType::Geom, &format!("obstacle{i}")))
            .collect::<Result<Vec<_>, _>>()?;
        let mut is_obstacle = vec![false; m.ngeom()];
        for &g in &obstacle_geoms {
            is_obstacle[g] = true;
        }
        let robot_geoms: Vec<usize> = (0..m.ngeom())
            .filter(|&g| {
                m.geom_bodyid()[g] != 0 && (m.geom_contype()[g] | m.geom_conaffinity()[g]) != 0
            })
            .collect();
        if let Some(&g) = robot_geoms
            .iter()
            .find(|&&g| LIDAR_GROUPS.get(m.geom_group()[g].max(0) as usize) == Some(&1))
        {
            return Err(TrainError::Refused(format!(
                "robot geom {} is in visual group 0, the group the lidar sees: the scan would hit the robot",
                m.name(ObjType::Geom, g).unwrap_or("?")
            )));
        }
        let lidar_site = m.require_id(ObjType::Site, "lidar")?;
        Ok(G1CourseRobot {
            clearance: ClearanceMeter::new(&robot),
            robot,
            sim,
            driver,
            cmd: BodyCommand::default(),
            seen: [0.0; 3],
            time: 0.0,
            policy_steps: 0,
            diverged: false,
            contact_substeps: 0,
            obstacles: course.obstacles.clone(),
            obstacle_geoms,
            robot_geoms,
            is_obstacle,
            lidar_site,
            video: None,
        })
    }

    /// The robot (its model holds the course's obstacles).
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Policy switches so far.
    pub fn switches(&self) -> usize {
        self.driver.max_switches()
    }

    /// The simulation's `qpos`.
    pub fn qpos(&self) -> &[f64] {
        self.sim.data(0).qpos()
    }
}

/// MuJoCo contacts between a robot geom (any body but the world) and an obstacle geom.
fn obstacle_contacts(m: &mujoco_sys::Model, d: &mujoco_sys::Data, is_obstacle: &[bool]) -> usize {
    d.contacts()
        .iter()
        .filter(|c| {
            let (a, b) = (c.geom[0] as usize, c.geom[1] as usize);
            let robot = |g: usize| m.geom_bodyid()[g] != 0;
            (is_obstacle[a] && robot(b)) || (is_obstacle[b] && robot(a))
        })
        .count()
}

impl VelocityDriven for G1CourseRobot<'_> {
    fn command(&mut self, cmd: BodyCommand) {
        self.cmd = cmd;
    }

    fn advance(&mut self, dt: f64) {
        let target = self.time + dt;
        let step = self.driver.dt();
        self.contact_substeps = 0;
        // The policy steps due by `target`, by count (a step starts while the simulation
        // is behind the tick by more than half a step).
        while (self.policy_steps as f64 + 0.5) * step <= target {
            if self.fallen() {
                break;
            }
            let c = [self.cmd.vx, self.cmd.vy, self.cmd.wz];
            let touching = std::sync::atomic::AtomicUsize::new(0);
            let is_obstacle = &self.is_obstacle;
            let hook = |_: usize, m: &mujoco_sys::Model, d: &mujoco_sys::Data| {
                if obstacle_contacts(m, d, is_obstacle) > 0 {
                    touching.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            };
            self.seen = self
                .driver
                .step_observed(&self.robot, &mut self.sim, c, &hook);
            self.contact_substeps += touching.into_inner();
            self.policy_steps += 1;
            let (model, data) = self.sim.model_data_mut(0);
            // MuJoCo resets a diverged simulation to its initial state (time 0): the
            // clock leaving the schedule is how that shows.
            let expected = self.policy_steps as f64 * step;
            if (data.time() - expected).abs() > 1e-6 * expected.max(1.0) {
                self.diverged = true;
                break;
            }
            let c = self.clearance.pairs().measure(model, data);
            self.clearance.add(c);
        }
        self.time = target;
    }

    fn pose(&self) -> Pose2 {
        let q = self.sim.data(0).qpos();
        Pose2 {
            x: q[0],
            y: q[1],
            yaw: yaw_of(&q[3..7]),
        }
    }

    fn velocity(&self) -> BodyCommand {
        let d = self.sim.data(0);
        let (q, v) = (d.qpos(), d.qvel());
        let h = heading_velocity(yaw_of(&q[3..7]), v);
        // The free joint's angular velocity is in the pelvis frame: the world yaw rate is
        // the third row of R times it.
        let r = rotation_matrix([q[3], q[4], q[5], q[6]]);
        let wz = r[2][0] * v[3] + r[2][1] * v[4] + r[2][2] * v[5];
        BodyCommand {
            vx: h[0],
            vy: h[1],
            wz,
        }
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn forward_floor(&self) -> f64 {
        self.driver.forward_floor(0)
    }
}

impl CourseRobot for G1CourseRobot<'_> {
    fn scan(&mut self, lidar: &mut Lidar, rng: &mut rand_pcg::Pcg64Mcg, out: &mut Vec<[f64; 3]>) {
        let s = self.lidar_site;
        let (model, data) = self.sim.model_data_mut(0);
        let p = &data.site_xpos()[3 * s..3 * s + 3];
        let origin = [p[0], p[1], p[2]];
        let rot: [f64; 9] = data.site_xmat()[9 * s..9 * s + 9]
            .try_into()
            .expect("a site's frame has 9 numbers");
        lidar.scan_groups(model, data, origin, rot, Some(LIDAR_GROUPS), -1, rng, out);
    }

    /// The physics steps of the last control tick that had a robot-obstacle contact, or
    /// the contacts now (before the first tick).
    fn obstacle_contacts(&self) -> usize {
        self.contact_substeps.max(obstacle_contacts(
            &self.robot.model,
            self.sim.data(0),
            &self.is_obstacle,
        ))
    }

    fn clearance(&mut self, within: f64) -> f64 {
        let p = self.pose();
        let mut best = within;
        for (o, &g) in self.obstacles.iter().zip(&self.obstacle_geoms) {
            if o.distance(p.x, p.y) > within + BODY_REACH_M {
                continue;
            }
            let (model, data) = self.sim.model_data_mut(0);
            for &r in &self.robot_geoms {
                best = best.min(data.geom_distance(model, r, g, best));
            }
        }
        best
    }

    fn fallen(&self) -> bool {
        self.diverged || crate::deploy::fallen(self.sim.data(0).qpos())
    }

    fn leg_clearance(&self) -> Option<f64> {
        Some(self.clearance.stats().min_m)
    }

    fn start_video(&mut self, path: &std::path::Path, cfg: &VideoConfig) -> Result<(), VideoError> {
        self.video = Some(RobotVideo::new(&self.robot, path, cfg)?);
        Ok(())
    }

    fn capture(&mut self, markers: &[Marker]) -> Result<(), VideoError> {
        let t = self.time;
        if let Some(v) = self.video.as_mut().filter(|v| v.due(t)) {
            v.capture_with(self.sim.data(0).qpos(), t, markers)?;
        }
        Ok(())
    }

    fn finish_video(&mut self) -> Result<Option<VideoSummary>, VideoError> {
        self.video.take().map(RobotVideo::finish).transpose()
    }
}
