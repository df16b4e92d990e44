//! Runs a course end to end: odometry + layered control -> (lidar -> map -> Poisson at
//! 10 Hz) -> CBF-MPC + real-time filter at 100 Hz -> the robot, with per-stage timing and
//! the safety metrics.
use crate::control::{DetourConfig, LayeredConfig};
use crate::course::{Course, KinematicRobot};
use crate::course_robot::CourseRobot;
use crate::geometry::{BodyCommand, Pose2};
use crate::lidar::LidarConfig;
use crate::map::{MapConfig, OccupancyMap};
use crate::mpc::MpcConfig;
use crate::poisson::{PoissonConfig, PoissonSafety};
use crate::stack::{StackRun, Tick};
use chase_env::video::{VideoConfig, VideoError, VideoSummary};
use mujoco_sys::{Marker, MarkerShape};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The real-time filter after the MPC.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Apply the closed-form filter.
    pub enabled: bool,
    /// Smoothing of the half-Sontag formula.
    pub sigma: f64,
    /// CBF rate of the filter (1/s).
    pub rate: f64,
    /// First-order low-pass cut-off on the command (rad/s); 0 disables it.
    pub lowpass_rad_s: f64,
    /// Largest rise of the sent forward command (m/s^2), the last stage before the robot;
    /// a fall passes at once, so every slow-down the safety layer asks for is sent
    /// unchanged. The trained G1 policies learned commands slewed at 1 m/s^2
    /// (`task.vx_rate_limit`); near obstacles the filtered command swings by more than
    /// 1 m/s within a second. The run starts with the course speed as the last command.
    /// 0 disables it (default). Measured on the G1 with the session-5 headline set (`chase
    /// course bench --policy checkpoints/headline --seeds 10 --speeds 2.0,3.0`): at 1.0,
    /// 10 % / 0 % success as without it (collisions at 2 m/s 9 -> 5 runs, falls 8 -> 9),
    /// so `configs/autonomy/g1.toml` leaves it off.
    #[serde(default)]
    pub vx_accel_limit: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            enabled: true,
            sigma: 0.1,
            rate: 4.0,
            lowpass_rad_s: 0.0,
            vx_accel_limit: 0.0,
        }
    }
}

/// Everything a run needs besides the course.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    /// Lidar.
    pub lidar: LidarConfig,
    /// Occupancy map.
    pub map: MapConfig,
    /// Poisson safety function.
    pub poisson: PoissonConfig,
    /// MPC.
    pub mpc: MpcConfig,
    /// Real-time filter.
    pub filter: FilterConfig,
    /// Layered control.
    pub control: LayeredConfig,
    /// Local detours around blocked paths.
    pub detour: DetourConfig,
    /// Control rate (Hz) of the MPC and filter.
    pub control_hz: f64,
}

impl Default for StackConfig {
    fn default() -> Self {
        StackConfig {
            lidar: LidarConfig::default(),
            map: MapConfig::default(),
            poisson: PoissonConfig::default(),
            mpc: MpcConfig::default(),
            filter: FilterConfig::default(),
            control: LayeredConfig::default(),
            detour: DetourConfig::default(),
            control_hz: 100.0,
        }
    }
}

/// Seconds spent per stage over a run.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StageTimes {
    /// Ray casting.
    pub lidar: f64,
    /// Map update.
    pub map: f64,
    /// Poisson solve.
    pub poisson: f64,
    /// MPC.
    pub mpc: f64,
    /// Real-time filter and command shaping.
    pub filter: f64,
    /// The robot's own simulation (for the G1: physics and policy inference).
    pub robot: f64,
}

/// One sample of the run, for plots.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TraceSample {
    /// Time (s).
    pub t: f64,
    /// True pose.
    pub pose: Pose2,
    /// Nominal body command.
    pub nominal: BodyCommand,
    /// Sent body command.
    pub sent: BodyCommand,
    /// Safety function at the true pose.
    pub h: f64,
    /// True clearance (m).
    pub clearance: f64,
    /// The detour's lateral target relative to the path (m; 0 = the path itself). On the
    /// final approach, once it heads for the goal, the last target is kept here.
    pub detour_offset: f64,
}

/// The outcome of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// Course name.
    pub course: String,
    /// Nominal speed (m/s).
    pub speed: f64,
    /// Safety layer on.
    pub safety: bool,
    /// Goal reached in time without collision.
    pub success: bool,
    /// Goal region (within `goal_radius` of the goal) reached in time.
    pub reached_goal: bool,
    /// The robot fell (the run ended there).
    pub fell: bool,
    /// Smallest signed distance between the two legs over the run (m); `None` for the
    /// stand-in.
    pub leg_clearance: Option<f64>,
    /// Why the run failed: "goal unreachable" (no free way for the body into the goal
    /// region), "non-finite state" (the stack's command or the robot's pose stopped being
    /// finite numbers), "fall", "timeout" (the goal region not reached in time) or
    /// "collision";
    /// `None` on success.
    pub failure: Option<String>,
    /// Control ticks with at least one robot-obstacle contact.
    pub collision_ticks: usize,
    /// Smallest true clearance (m).
    pub min_clearance: f64,
    /// Smallest h at the true pose (after the first map).
    pub min_h: f64,
    /// Mean forward progress speed (m/s).
    pub mean_speed: f64,
    /// Mean |sent - nominal| command (m/s, rad/s combined norm).
    pub mean_deviation: f64,
    /// Time to goal or the time limit (s).
    pub time: f64,
    /// Simulated seconds.
    pub sim_time: f64,
    /// Seconds per stage.
    pub stage_seconds: StageTimes,
    /// Largest SOR sweep count of any solve.
    pub sor_max_sweeps: usize,
    /// Largest final SOR RMS update of any solve (m).
    pub sor_final_update: f64,
    /// MPC solves that fell back to the saturated nominal.
    pub mpc_failures: usize,
    /// Samples at 10 Hz (empty unless recorded).
    #[serde(skip)]
    pub trace: Vec<TraceSample>,
    /// The map and safety function at the end (for plots), if recorded.
    #[serde(skip)]
    pub snapshot: Option<(OccupancyMap, PoissonSafety)>,
}

/// Errors of a course run with a video.
#[derive(Debug, thiserror::Error)]
pub enum CourseRunError {
    /// The course scene.
    #[error(transparent)]
    Mujoco(#[from] mujoco_sys::Error),
    /// The video (`--video`).
    #[error(transparent)]
    Video(#[from] VideoError),
}

/// Runs `course` at nominal `speed`; `safety = false` sends the layered command unfiltered.
pub fn run_course(
    course: &Course,
    stack: &StackConfig,
    speed: f64,
    safety: bool,
    seed: u64,
    record: bool,
) -> Result<RunResult, mujoco_sys::Error> {
    match run_course_video(course, stack, speed, safety, seed, record, None) {
        Ok((r, _)) => Ok(r),
        Err(CourseRunError::Mujoco(e)) => Err(e),
        Err(CourseRunError::Video(e)) => unreachable!("a run without video failed on it: {e}"),
    }
}

/// Most lidar hits drawn in a video frame (every k-th hit of the latest scan beyond this).
pub const VIDEO_MAX_HITS: usize = 1000;

/// The course's video markers: the goal disc and the latest scan's hits above the floor.
fn course_markers(course: &Course, hits: &[[f64; 3]]) -> Vec<Marker> {
    let mut out = vec![Marker {
        shape: MarkerShape::Cylinder,
        size: [course.goal_radius, 0.004, 0.0],
        pos: [course.length, 0.0, 0.004],
        mat: Marker::IDENTITY,
        rgba: [0.2, 0.8, 0.3, 0.8],
    }];
    let above: Vec<&[f64; 3]> = hits.iter().filter(|p| p[2] > 0.05).collect();
    let every = above.len().div_ceil(VIDEO_MAX_HITS).max(1);
    out.extend(above.iter().step_by(every).map(|p| Marker {
        shape: MarkerShape::Box,
        size: [0.025; 3],
        pos: **p,
        mat: Marker::IDENTITY,
        rgba: [0.1, 0.9, 0.9, 1.0],
    }));
    out
}

/// [`run_course`], and with `video` an MP4 of the run (camera tracking the robot, the
/// obstacles, the goal and the latest lidar hits drawn) and its filmstrip.
pub fn run_course_video(
    course: &Course,
    stack: &StackConfig,
    speed: f64,
    safety: bool,
    seed: u64,
    record: bool,
    video: Option<(&std::path::Path, &VideoConfig)>,
) -> Result<(RunResult, Option<VideoSummary>), CourseRunError> {
    let mut robot = KinematicRobot::new(course)?;
    run_course_on(
        &mut robot, course, stack, speed, safety, seed, record, video,
    )
}

/// Runs `robot` (standing at the course's start) through `course` at nominal `speed`:
/// the stack of [`run_course`] with any [`CourseRobot`]. The run ends at the goal, on a
/// fall, or at the time limit `2 length / speed + 10 s`.
#[allow(clippy::too_many_arguments)]
pub fn run_course_on<R: CourseRobot>(
    robot: &mut R,
    course: &Course,
    stack: &StackConfig,
    speed: f64,
    safety: bool,
    seed: u64,
    record: bool,
    video: Option<(&std::path::Path, &VideoConfig)>,
) -> Result<(RunResult, Option<VideoSummary>), CourseRunError> {
    if let Some((path, cfg)) = video {
        robot.start_video(path, cfg)?;
        robot.capture(&course_markers(course, &[]))?;
    }
    let mut run = StackRun::new(course, stack, speed, safety, seed)?;
    let dt = 1.0 / stack.control_hz;
    let time_limit = course.length / speed.max(0.1) * 2.0 + 10.0;
    let (mut collision_ticks, mut min_clear) = (0usize, f64::INFINITY);
    let (mut dev_sum, mut ticks) = (0.0, 0usize);
    let mut trace = vec![];
    let (mut reached, mut fell, mut diverged) = (false, false, false);
    while robot.time() < time_limit {
        let Tick {
            truth,
            nominal,
            sent: cmd,
            frame,
        } = run.tick(robot, stack);
        dev_sum += ((cmd.vx - nominal.vx).powi(2)
            + (cmd.vy - nominal.vy).powi(2)
            + (cmd.wz - nominal.wz).powi(2))
        .sqrt();
        ticks += 1;
        let t0 = Instant::now();
        robot.command(cmd);
        robot.advance(dt);
        run.times.robot += t0.elapsed().as_secs_f64();
        if robot.obstacle_contacts() > 0 {
            collision_ticks += 1;
        }
        let clear = robot.clearance(2.0);
        min_clear = min_clear.min(clear);
        if record && frame {
            trace.push(TraceSample {
                t: robot.time(),
                pose: robot.pose(),
                nominal,
                sent: cmd,
                h: run.h_at(truth),
                clearance: clear,
                detour_offset: run.offset,
            });
        }
        if video.is_some() {
            robot.capture(&course_markers(course, &run.points))?;
        }
        let p = robot.pose();
        if ![p.x, p.y, p.yaw, cmd.vx, cmd.vy, cmd.wz]
            .iter()
            .all(|v| v.is_finite())
        {
            // Not a timeout: the run cannot go on, and its figures would be NaN.
            diverged = true;
            break;
        }
        if robot.fallen() {
            fell = true;
            break;
        }
        if (p.x - course.length).hypot(p.y) <= course.goal_radius {
            reached = true;
            break;
        }
    }
    let time = robot.time();
    // A goal that no free way leads to is unreachable, even when the run got there
    // through an obstacle.
    let failure = if !course.goal_reachable() {
        Some("goal unreachable")
    } else if diverged {
        Some("non-finite state")
    } else if fell {
        Some("fall")
    } else if !reached {
        Some("timeout")
    } else if collision_ticks > 0 {
        Some("collision")
    } else {
        None
    };
    let video = robot.finish_video()?;
    let result = RunResult {
        course: course.name.clone(),
        speed,
        safety,
        success: failure.is_none(),
        reached_goal: reached,
        fell,
        leg_clearance: robot.leg_clearance(),
        failure: failure.map(str::to_string),
        collision_ticks,
        min_clearance: min_clear,
        min_h: run.min_h,
        mean_speed: robot.pose().x / time.max(1e-9),
        mean_deviation: dev_sum / ticks.max(1) as f64,
        time,
        sim_time: time,
        stage_seconds: run.times,
        sor_max_sweeps: run.sor_max_sweeps,
        sor_final_update: run.sor_final_update,
        mpc_failures: run.mpc_failures,
        trace,
        snapshot: record.then_some((run.map, run.safety_fn)),
    };
    Ok((result, video))
}

/// Errors of the stack configuration.
#[derive(Debug, thiserror::Error)]
pub enum StackConfigError {
    /// Cannot read the file.
    #[error("config {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// TOML syntax, unknown key, wrong type.
    #[error("config {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// toml's message (line, column, key).
        message: String,
    },
    /// A value out of range.
    #[error("config {path}: key `{key}`: {message}")]
    Invalid {
        /// File.
        path: String,
        /// Dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
}

impl StackConfig {
    /// Reads and validates a stack config file.
    pub fn load(path: &std::path::Path) -> Result<StackConfig, StackConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| StackConfigError::Io {
            path: p.clone(),
            source,
        })?;
        StackConfig::parse(&text, &p)
    }

    /// Parses and validates config text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<StackConfig, StackConfigError> {
        let c: StackConfig = toml::from_str(text).map_err(|e| StackConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        // The text parsed as a config, so it parses as a table.
        if let Ok(table) = toml::from_str::<toml::Table>(text) {
            if let Some((key, v)) = chase_env::config::first_non_finite(&table) {
                return Err(StackConfigError::Invalid {
                    path: origin.to_string(),
                    key,
                    message: format!("{v} is not a finite number"),
                });
            }
        }
        c.validate(origin)?;
        Ok(c)
    }

    /// Checks the ranges that would make the stack misbehave.
    pub fn validate(&self, origin: &str) -> Result<(), StackConfigError> {
        let bad = |key: &str, message: String| StackConfigError::Invalid {
            path: origin.to_string(),
            key: key.to_string(),
            message,
        };
        // Every number's interval; what follows checks the rest (shares, relations, the
        // parts' own checks).
        crate::stack_ranges::check(self).map_err(|(key, message)| bad(&key, message))?;
        self.map.validate().map_err(|e| bad(&e.key, e.message))?;
        let p = &self.poisson;
        if p.yaw_slices == 0 || p.yaw_slices > 72 {
            return Err(bad(
                "poisson.yaw_slices",
                format!("must be in 1..=72, got {}", p.yaw_slices),
            ));
        }
        if !(p.omega > 0.0 && p.omega < 2.0) {
            return Err(bad(
                "poisson.omega",
                format!("SOR needs 0 < omega < 2, got {}", p.omega),
            ));
        }
        for (key, value, unit) in [
            ("filter.vx_accel_limit", self.filter.vx_accel_limit, "m/s^2"),
            ("mpc.braking_decel", self.mpc.braking_decel, "m/s^2"),
            ("detour.lookahead_s", self.detour.lookahead_s, "s"),
            ("detour.goal_line_h", self.detour.goal_line_h, "m"),
            (
                "control.pursuit_lookahead",
                self.control.pursuit_lookahead,
                "m",
            ),
            (
                "control.gait_switch_hold_s",
                self.control.gait_switch_hold_s.unwrap_or(0.0),
                "s",
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(bad(
                    key,
                    format!("must be finite and >= 0 {unit} (0: off), got {value}"),
                ));
            }
        }
        // A hold longer than a policy set's longest (`policy_set::MAX_DOWN_HOLD_S`) would
        // keep the running policy on for good.
        if let Some(h) = self.control.gait_switch_hold_s.filter(|&h| h > 10.0) {
            return Err(bad(
                "control.gait_switch_hold_s",
                format!("must be at most 10 s, got {h}"),
            ));
        }
        self.mpc
            .response
            .check()
            .map_err(|m| bad("mpc.response", m))?;
        self.mpc.limits.check().map_err(|m| bad("mpc.limits", m))?;
        if let Some(g) = &self.control.goal_approach {
            g.check().map_err(|m| bad("control.goal_approach", m))?;
        }
        Ok(())
    }
}
