//! The autonomy stack in the training loop (`[stack_drive]` of a training config): a share
//! of the training environments hear the stack's commands on virtual obstacle courses,
//! closed loop, so that the running policy learns on what the stack sends it on a course
//! in answer to what the robot itself does.
//!
//! Each driven environment runs one seeded course at a time ([`Course::generate`], a
//! kind and a speed drawn per course) laid out ahead of where the robot stood when the
//! course began: the course's start is that pose, its +x axis that heading. The obstacles
//! are not in the training physics; a [`StandInScene`] of the course (the stand-in's) is the
//! robot's *shadow*: each policy step it is placed at the robot's pose in the course's
//! frame, moving with the robot's velocity, and the stack ([`StackRun`], the same code as
//! `chase course run`) scans, maps and filters from it. Between two policy steps the stack
//! ticks `round(control_hz * policy_dt)` times, the shadow advanced kinematically between
//! them; the policy hears the first tick's command (the G1 of a course run holds the
//! command of the tick its policy step falls on).
//!
//! A course ends at its goal, when the shadow's body touches an obstacle (the robot would
//! have hit it), at the course's time limit (`2 length / speed + 10 s`), when the stack's
//! command stops being finite, when the environment resets, or at a restart; the policy
//! step that ends it still hears its command, and the next one begins the next course
//! from where the robot is.
//!
//! What the robot hears is the task's clip of the stack's command: a running policy's
//! `task.vx` starts at 1.1 m/s, so a brake to a stop reaches it as 1.1 m/s, as on a
//! course, where the policy set's running policy hears its own range's clip until the
//! walking policy takes over (`control.gait_switch_hold_s`); the shadow then runs on into
//! the obstacle and the course ends as a collision.
//!
//! Seeds: course `c` of environment `i` after the restart under epoch `e` is generated
//! from `z = mix(seed, e, i, c)` (a 64-bit hash, so the benched course seeds 0-199 come up
//! with negligible odds), its speed drawn from `z` and the stack's sensor noise seeded by
//! `z ^ 0x5EED`: the drives depend only on the run's seed, the epoch and the environments'
//! states (see [`chase_env::task::drive`] for why a training run restarts them at its
//! checkpoints).
use crate::command::VelocityDriven;
use crate::course::{Course, CourseKind, StandInScene};
use crate::course_robot::CourseRobot;
use crate::geometry::{wrap_angle, BodyCommand, Pose2};
use crate::lidar::Lidar;
use crate::runner::StackConfig;
use crate::stack::StackRun;
use chase_env::task::drive::{CommandDrive, DriveState};
use chase_env::video::{VideoConfig, VideoError, VideoSummary};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

/// The `[stack_drive]` section of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackDriveConfig {
    /// Share of the environments the stack drives, in (0, 1]: environment `i` is driven
    /// when `floor((i + 1) share) > floor(i share)`, spread evenly over the batch.
    pub share: f64,
    /// The stack's config (`configs/autonomy/g1.toml`; TOML, relative to the working
    /// directory). A run saves the config it read as `stack.json` and resumes from that.
    pub stack: PathBuf,
    /// Each course's nominal speed is drawn uniformly from this range (m/s), within the
    /// stack's forward limit.
    pub speed: [f64; 2],
    /// Kind of the generated courses (default `mixed`: posts, slalom, gap and wall in a
    /// seeded order).
    #[serde(default = "mixed")]
    pub kind: CourseKind,
}

fn mixed() -> CourseKind {
    CourseKind::Mixed
}

impl StackDriveConfig {
    /// The share in (0, 1] and driving at least one of `num_envs` environments, the speed
    /// range inside (0, the stack's forward limit] (`Err((key, message))`, the key
    /// relative to `[stack_drive]`).
    pub fn check(&self, stack: &StackConfig, num_envs: usize) -> Result<(), (String, String)> {
        if !(self.share > 0.0 && self.share <= 1.0) {
            return Err((
                "share".into(),
                format!("must be in (0, 1], got {}", self.share),
            ));
        }
        if !(0..num_envs).any(|i| self.drives(i)) {
            return Err((
                "share".into(),
                format!("{} drives none of the {num_envs} environments", self.share),
            ));
        }
        let [lo, hi] = self.speed;
        let top = stack.mpc.limits.vx[1];
        if !(lo > 0.0 && lo <= hi && hi <= top) {
            return Err((
                "speed".into(),
                format!(
                    "must be [lo, hi] with 0 < lo <= hi <= {top} m/s (the stack's mpc.limits.vx), got [{lo}, {hi}]"
                ),
            ));
        }
        Ok(())
    }

    /// Whether environment `i` is driven.
    pub fn drives(&self, i: usize) -> bool {
        ((i + 1) as f64 * self.share).floor() > (i as f64 * self.share).floor()
    }
}

/// How the drives' courses ended so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DriveOutcomes {
    /// Courses begun.
    pub begun: usize,
    /// Goals reached.
    pub goals: usize,
    /// The shadow touched an obstacle.
    pub collisions: usize,
    /// The course's time limit passed.
    pub timeouts: usize,
    /// The environment reset (a fall or the episode's time limit) inside a course.
    pub cut: usize,
    /// A restart ([`CommandDrive::restart`]) ended the course.
    pub restarted: usize,
    /// The stack's command stopped being finite (the robot heard zeros).
    pub non_finite: usize,
}

/// One course in progress.
struct Active {
    course: Course,
    shadow: Shadow,
    run: StackRun,
    /// The course's start in the world: x, y, heading.
    origin: [f64; 3],
    /// Episode time at the course's start (s).
    t0: f64,
    time_limit: f64,
}

#[derive(Default)]
struct Slot {
    active: Option<Active>,
    /// Courses begun since the last restart.
    count: u64,
}

/// The stack driving a share of the training environments.
pub struct StackDrive {
    /// Settings.
    pub config: StackDriveConfig,
    /// The stack.
    pub stack: StackConfig,
    seed: u64,
    epoch: AtomicU64,
    ticks_per_step: usize,
    slots: Vec<Mutex<Slot>>,
    begun: AtomicUsize,
    goals: AtomicUsize,
    collisions: AtomicUsize,
    timeouts: AtomicUsize,
    cut: AtomicUsize,
    restarted: AtomicUsize,
    non_finite: AtomicUsize,
}

/// A 64-bit mix of the drive's seed, epoch, environment and course count (SplitMix64's
/// finalizer over their combination).
fn mix(seed: u64, epoch: u64, env: usize, count: u64) -> u64 {
    let mut z = seed
        ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (env as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9)
        ^ count.wrapping_mul(0x94D0_49BB_1331_11EB);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl StackDrive {
    /// The drive of `num_envs` environments stepping every `policy_dt` seconds, seeded by
    /// `seed`, under epoch 0. Refused when the stack's control rate is not a whole
    /// multiple of the policy's (the shadow's clock would drift from the robot's).
    pub fn new(
        config: StackDriveConfig,
        stack: StackConfig,
        num_envs: usize,
        policy_dt: f64,
        seed: u64,
    ) -> Result<StackDrive, String> {
        let ratio = stack.control_hz * policy_dt;
        if !(ratio >= 1.0 - 1e-9 && (ratio - ratio.round()).abs() < 1e-6) {
            return Err(format!(
                "control_hz {} is not a whole multiple of the policy's rate {} Hz",
                stack.control_hz,
                1.0 / policy_dt
            ));
        }
        Ok(StackDrive {
            ticks_per_step: ratio.round() as usize,
            config,
            stack,
            seed,
            epoch: AtomicU64::new(0),
            slots: (0..num_envs).map(|_| Mutex::new(Slot::default())).collect(),
            begun: AtomicUsize::new(0),
            goals: AtomicUsize::new(0),
            collisions: AtomicUsize::new(0),
            timeouts: AtomicUsize::new(0),
            cut: AtomicUsize::new(0),
            restarted: AtomicUsize::new(0),
            non_finite: AtomicUsize::new(0),
        })
    }

    /// How the courses ended since the drive was made.
    pub fn outcomes(&self) -> DriveOutcomes {
        DriveOutcomes {
            begun: self.begun.load(Ordering::Relaxed),
            goals: self.goals.load(Ordering::Relaxed),
            collisions: self.collisions.load(Ordering::Relaxed),
            timeouts: self.timeouts.load(Ordering::Relaxed),
            cut: self.cut.load(Ordering::Relaxed),
            restarted: self.restarted.load(Ordering::Relaxed),
            non_finite: self.non_finite.load(Ordering::Relaxed),
        }
    }

    /// Course `count` of environment `env`, begun at `state`.
    fn begin(&self, env: usize, count: u64, state: &DriveState) -> Active {
        let z = mix(self.seed, self.epoch.load(Ordering::Relaxed), env, count);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(z);
        let [lo, hi] = self.config.speed;
        let speed = if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        };
        let course = Course::generate(self.config.kind, z);
        let shadow =
            Shadow(StandInScene::new(&course).expect("a generated course's scene compiles"));
        let run = StackRun::new(&course, &self.stack, speed, true, z ^ 0x5EED)
            .expect("a validated stack config makes a map");
        self.begun.fetch_add(1, Ordering::Relaxed);
        Active {
            time_limit: course.length / speed.max(0.1) * 2.0 + 10.0,
            course,
            shadow,
            run,
            origin: state.pose,
            t0: state.time,
        }
    }
}

impl Active {
    /// `state`'s pose in the course's frame.
    fn local_pose(&self, state: &DriveState) -> Pose2 {
        let [x0, y0, yaw0] = self.origin;
        let (s, c) = yaw0.sin_cos();
        let (dx, dy) = (state.pose[0] - x0, state.pose[1] - y0);
        Pose2 {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
            yaw: wrap_angle(state.pose[2] - yaw0),
        }
    }
}

/// The stand-in's scene placed where the driven robot is: what the stack scans from.
struct Shadow(StandInScene);

impl VelocityDriven for Shadow {
    fn command(&mut self, cmd: BodyCommand) {
        self.0.command(cmd);
    }
    fn advance(&mut self, dt: f64) {
        self.0.advance(dt);
    }
    fn pose(&self) -> Pose2 {
        self.0.pose()
    }
    fn velocity(&self) -> BodyCommand {
        self.0.velocity()
    }
    fn time(&self) -> f64 {
        self.0.time()
    }
}

impl CourseRobot for Shadow {
    fn scan(&mut self, lidar: &mut Lidar, rng: &mut rand_pcg::Pcg64Mcg, out: &mut Vec<[f64; 3]>) {
        self.0.scan(lidar, rng, out);
    }
    fn obstacle_contacts(&self) -> usize {
        self.0.obstacle_contacts()
    }
    fn clearance(&mut self, within: f64) -> f64 {
        self.0.obstacle_distance(within)
    }
    fn start_video(&mut self, path: &std::path::Path, _: &VideoConfig) -> Result<(), VideoError> {
        Err(VideoError::Path {
            path: path.to_path_buf(),
            reason: "a training drive's shadow records no video".into(),
        })
    }
    fn capture(&mut self, _: &[mujoco_sys::Marker]) -> Result<(), VideoError> {
        Ok(())
    }
    fn finish_video(&mut self) -> Result<Option<VideoSummary>, VideoError> {
        Ok(None)
    }
}

/// How a tick left its course.
enum Ended {
    Goal,
    Collision,
    Timeout,
}

impl CommandDrive for StackDrive {
    fn drives(&self, env: usize) -> bool {
        self.config.drives(env)
    }

    fn start(&self, env: usize) {
        let mut slot = self.slots[env].lock().expect("drive slot");
        if slot.active.take().is_some() {
            self.cut.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn command(&self, env: usize, state: &DriveState) -> [f64; 3] {
        let mut slot = self.slots[env].lock().expect("drive slot");
        if slot.active.is_none() {
            let count = slot.count;
            slot.active = Some(self.begin(env, count, state));
            slot.count += 1;
        }
        let a = slot.active.as_mut().expect("a course in progress");
        let pose = a.local_pose(state);
        let [vx, vy, wz] = state.velocity;
        let velocity = BodyCommand { vx, vy, wz };
        let t = state.time - a.t0;
        a.shadow.0.place(pose, velocity, t);
        let ended = if a.shadow.0.obstacle_contacts() > 0 {
            Some(Ended::Collision)
        } else if (pose.x - a.course.length).hypot(pose.y) <= a.course.goal_radius {
            Some(Ended::Goal)
        } else if t >= a.time_limit {
            Some(Ended::Timeout)
        } else {
            None
        };
        let first = a.run.tick(&mut a.shadow, &self.stack);
        let dt = 1.0 / self.stack.control_hz;
        for _ in 1..self.ticks_per_step {
            a.shadow.command(velocity);
            a.shadow.advance(dt);
            a.run.tick(&mut a.shadow, &self.stack);
        }
        let sent = first.sent;
        let finite = [sent.vx, sent.vy, sent.wz].iter().all(|v| v.is_finite());
        if let Some(e) = ended {
            let counter = match e {
                Ended::Goal => &self.goals,
                Ended::Collision => &self.collisions,
                Ended::Timeout => &self.timeouts,
            };
            counter.fetch_add(1, Ordering::Relaxed);
            slot.active = None;
        } else if !finite {
            self.non_finite.fetch_add(1, Ordering::Relaxed);
            slot.active = None;
        }
        if finite {
            [sent.vx, sent.vy, sent.wz]
        } else {
            [0.0; 3]
        }
    }

    fn restart(&self, epoch: u64) {
        self.epoch.store(epoch, Ordering::Relaxed);
        for s in &self.slots {
            let mut slot = s.lock().expect("drive slot");
            if slot.active.is_some() {
                self.restarted.fetch_add(1, Ordering::Relaxed);
            }
            *slot = Slot::default();
        }
    }
}
