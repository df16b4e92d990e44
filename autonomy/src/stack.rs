//! One run's autonomy stack as a state machine of control ticks: what [`crate::runner`]
//! steps through a course and what a training run steps beside each robot it drives
//! ([`crate::drive`]).
//!
//! A tick, at `control_hz`:
//! 1. the layered controller reads the (noisy, delayed) odometry of the true pose;
//! 2. on a perception frame (every `control_hz / lidar.rate_hz` ticks): lidar scan, map
//!    update, Poisson solve, the detour's lateral target and whether the line to the goal
//!    is clear;
//! 3. the nominal command: the layered P control along the detour line, or on the final
//!    approach toward the goal itself (`control.goal_approach` capping its speed), within
//!    the command limits at the speed the MPC's response model still has;
//! 4. with the safety layer and a map: CBF-MPC, the closed-form real-time filter
//!    `u + max(0, -(dh/du u + alpha(h))) ...` (see [`crate::mpc::realtime_filter`]), the
//!    limits and the optional low-pass; then the optional forward rise limit;
//! 5. the sent command updates the MPC's response model (heard at the robot's forward
//!    floor if slower, with `mpc.plan_at_forward_floor`).
use crate::control::{Detour, GoalApproach, LayeredController, Path};
use crate::course::Course;
use crate::course_robot::CourseRobot;
use crate::geometry::{BodyCommand, Pose2, VelocityLimits};
use crate::lidar::Lidar;
use crate::map::OccupancyMap;
use crate::mpc::{class_k, realtime_filter, CbfMpc};
use crate::poisson::{Forcing, PoissonSafety};
use crate::runner::{StackConfig, StageTimes};
use rand::SeedableRng;
use std::time::Instant;

/// What one tick decided.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// The true pose the tick saw.
    pub truth: Pose2,
    /// The layered (nominal) command.
    pub nominal: BodyCommand,
    /// The command to send.
    pub sent: BodyCommand,
    /// The tick was a perception frame's (its index a multiple of the frame period,
    /// whether or not the safety layer is on).
    pub frame: bool,
}

/// The stack's state over one course.
pub struct StackRun {
    ctrl: LayeredController,
    lidar: Lidar,
    /// The occupancy map.
    pub map: OccupancyMap,
    /// The safety function of the latest map.
    pub safety_fn: PoissonSafety,
    mpc: CbfMpc,
    detour: Detour,
    rng: rand_pcg::Pcg64Mcg,
    /// The detour's lateral target relative to the path (m).
    pub offset: f64,
    /// The last command sent.
    pub sent: BodyCommand,
    /// A map has been built.
    pub have_map: bool,
    goal_line_clear: bool,
    final_approach_from: f64,
    goal: [f64; 2],
    speed: f64,
    safety: bool,
    frame_every: usize,
    k: usize,
    /// The latest scan's world points (for video markers).
    pub points: Vec<[f64; 3]>,
    /// Seconds per stage so far.
    pub times: StageTimes,
    /// MPC solves that fell back to the saturated nominal.
    pub mpc_failures: usize,
    /// Largest SOR sweep count of any solve.
    pub sor_max_sweeps: usize,
    /// Largest final SOR RMS update of any solve (m).
    pub sor_final_update: f64,
    /// Smallest h at the true pose, over the ticks with a map and the safety layer.
    pub min_h: f64,
}

impl StackRun {
    /// The stack at the start of `course` at nominal `speed` (`safety = false`: the layered
    /// command unfiltered), its sensor noise seeded by `seed`.
    pub fn new(
        course: &Course,
        stack: &StackConfig,
        speed: f64,
        safety: bool,
        seed: u64,
    ) -> Result<StackRun, mujoco_sys::Error> {
        let map = OccupancyMap::new(stack.map.clone(), 0.0, 0.0)
            .map_err(|e| mujoco_sys::Error::Spec(e.to_string()))?;
        let safety_fn = PoissonSafety::new(stack.poisson.clone(), map.frame);
        Ok(StackRun {
            ctrl: LayeredController::new(stack.control.clone(), Path::straight(course.length)),
            lidar: Lidar::new(stack.lidar.clone()),
            map,
            safety_fn,
            mpc: CbfMpc::new(stack.mpc.clone()),
            detour: Detour::for_speed(stack.detour.clone(), speed),
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed),
            offset: 0.0,
            // With the forward rise limit the run starts as if the course speed had been
            // sent.
            sent: BodyCommand {
                vx: if stack.filter.vx_accel_limit > 0.0 {
                    speed
                } else {
                    0.0
                },
                ..BodyCommand::default()
            },
            have_map: false,
            goal_line_clear: true,
            // The final approach: from here on the robot heads for the goal itself, once
            // the line to it is clear (`detour.goal_line_h`).
            final_approach_from: course.length - 2.0 * stack.detour.lookahead,
            goal: [course.length, 0.0],
            speed,
            safety,
            frame_every: (stack.control_hz / stack.lidar.rate_hz).round().max(1.0) as usize,
            k: 0,
            points: Vec::new(),
            times: StageTimes::default(),
            mpc_failures: 0,
            sor_max_sweeps: 0,
            sor_final_update: 0.0,
            min_h: f64::INFINITY,
        })
    }

    /// h at `pose` on the latest map (NaN before the first).
    pub fn h_at(&self, pose: Pose2) -> f64 {
        if self.have_map {
            self.safety_fn.value(pose.x, pose.y, pose.yaw)
        } else {
            f64::NAN
        }
    }

    /// One control tick with `robot` where it stands now (its pose, time and lidar); the
    /// caller sends [`Tick::sent`] and advances the robot by `1 / control_hz`.
    pub fn tick<R: CourseRobot>(&mut self, robot: &mut R, stack: &StackConfig) -> Tick {
        let dt = 1.0 / stack.control_hz;
        let truth = robot.pose();
        self.ctrl.observe(robot.time(), truth, &mut self.rng);
        // The forward speed the robot cannot brake below right now (its gait's), for the
        // plan (`mpc.plan_at_forward_floor`).
        self.mpc.set_forward_floor(robot.forward_floor());
        let frame = self.k.is_multiple_of(self.frame_every);
        if self.safety && frame {
            self.perceive(robot, truth, stack);
        }
        // The layered command within what the running policy can follow.
        // The final approach heads for the goal itself: a detour offset held to the end
        // would pass the goal beside it. With `detour.goal_line_h` it waits until the line
        // to the goal is clear, so that an obstacle on it is passed on the detour's side.
        // The speed the robot still has, for the turning envelope.
        let model_speed = self.mpc.model_forward_speed(truth.yaw);
        let nominal = stack.mpc.limits.saturate_at(
            match self.ctrl.odometry() {
                Some(odo) if odo.x >= self.final_approach_from && self.goal_line_clear => toward(
                    odo,
                    self.goal,
                    self.speed,
                    stack.control.heading_gain,
                    stack
                        .control
                        .goal_approach
                        .as_ref()
                        .map(|g| (g, &stack.mpc.limits)),
                ),
                _ => self.ctrl.command(self.speed, self.offset),
            },
            model_speed,
        );
        let cmd = if self.safety && self.have_map {
            self.filtered(truth, nominal, model_speed, stack)
        } else {
            nominal
        };
        let cmd = if stack.filter.vx_accel_limit > 0.0 {
            BodyCommand {
                vx: cmd.vx.min(self.sent.vx + stack.filter.vx_accel_limit * dt),
                ..cmd
            }
        } else {
            cmd
        };
        self.sent = cmd;
        self.mpc.observe_sent(cmd, truth.yaw, dt);
        self.k += 1;
        Tick {
            truth,
            nominal,
            sent: cmd,
            frame,
        }
    }

    /// A perception frame: scan, map, Poisson solve, the detour's target and the goal line.
    fn perceive<R: CourseRobot>(&mut self, robot: &mut R, truth: Pose2, stack: &StackConfig) {
        let t0 = Instant::now();
        robot.scan(&mut self.lidar, &mut self.rng, &mut self.points);
        let t1 = Instant::now();
        self.map.recentre(truth.x, truth.y);
        self.map.update(&self.points, 1.0 / stack.lidar.rate_hz);
        let t2 = Instant::now();
        let st = self.safety_fn.solve(&self.map, Forcing::AverageFlux);
        let t3 = Instant::now();
        self.times.lidar += (t1 - t0).as_secs_f64();
        self.times.map += (t2 - t1).as_secs_f64();
        self.times.poisson += (t3 - t2).as_secs_f64();
        self.sor_max_sweeps = self.sor_max_sweeps.max(st.max_sweeps);
        self.sor_final_update = self.sor_final_update.max(st.final_update);
        self.have_map = true;
        if let Some(odo) = self.ctrl.odometry() {
            let f = self.ctrl.path.locate(odo.x, odo.y);
            let (path, safety_fn) = (&self.ctrl.path, &self.safety_fn);
            self.offset = self.detour.update(f.along, f.lateral, |along, lat| {
                let g = path.locate(along.min(f.length), 0.0);
                let (s, c) = g.heading.sin_cos();
                let base = path.points[0];
                // Straight-path coordinates: along the heading, lateral to its left.
                let (x, y) = (base[0] + c * along - s * lat, base[1] + s * along + c * lat);
                safety_fn.value(x, y, g.heading)
            });
            self.goal_line_clear = goal_line_is_clear(
                &self.safety_fn,
                [odo.x, odo.y],
                self.goal,
                stack.detour.goal_line_h,
            );
        }
    }

    /// The safety layer on `nominal`: the CBF-MPC's first input, the real-time filter,
    /// the limits at `model_speed`, the optional low-pass.
    fn filtered(
        &mut self,
        truth: Pose2,
        nominal: BodyCommand,
        model_speed: f64,
        stack: &StackConfig,
    ) -> BodyCommand {
        let dt = 1.0 / stack.control_hz;
        let t0 = Instant::now();
        let out = self.mpc.solve(&self.safety_fn, truth, nominal);
        if !out.solved {
            self.mpc_failures += 1;
        }
        let t1 = Instant::now();
        let mut u = out.u0;
        let (hv, g) = self
            .safety_fn
            .value_and_gradient(truth.x, truth.y, truth.yaw);
        if stack.filter.enabled {
            u = realtime_filter(
                u,
                class_k(hv, stack.filter.rate, stack.mpc.braking_decel),
                self.mpc.command_gradient(g, truth.yaw),
                stack.mpc.weights,
                stack.filter.sigma,
            );
        }
        let mut c = stack
            .mpc
            .limits
            .saturate_at(BodyCommand::from_world(u, truth.yaw), model_speed);
        if stack.filter.lowpass_rad_s > 0.0 {
            let a = 1.0 - (-stack.filter.lowpass_rad_s * dt).exp();
            c = BodyCommand {
                vx: self.sent.vx + a * (c.vx - self.sent.vx),
                vy: self.sent.vy + a * (c.vy - self.sent.vy),
                wz: self.sent.wz + a * (c.wz - self.sent.wz),
            };
        }
        self.times.mpc += (t1 - t0).as_secs_f64();
        self.times.filter += t1.elapsed().as_secs_f64();
        self.min_h = self.min_h.min(hv);
        c
    }
}

/// Whether the straight line from `from` to `goal` is clear for the final approach: h
/// along it, from half a metre ahead and as far as the map reaches, above `min_h` (always
/// with `min_h` 0, `detour.goal_line_h` off). The first half metre is left out since the
/// robot's own h is low wherever it passes close by an obstacle.
fn goal_line_is_clear(safety: &PoissonSafety, from: [f64; 2], goal: [f64; 2], min_h: f64) -> bool {
    if min_h <= 0.0 {
        return true;
    }
    let (dx, dy) = (goal[0] - from[0], goal[1] - from[1]);
    let d = dx.hypot(dy);
    if d <= 0.5 {
        return true;
    }
    let start = [from[0] + 0.5 * dx / d, from[1] + 0.5 * dy / d];
    safety.min_along(start, goal, dy.atan2(dx)) > min_h
}

/// The body command at `speed` toward `goal` from `pose`, turning at `gain` times the
/// bearing error (forward speed falls off with the cosine of the error, never backwards);
/// with a goal approach, `speed` first capped by it at the goal's distance and bearing
/// error within `limits` ([`GoalApproach::cap`]).
fn toward(
    pose: Pose2,
    goal: [f64; 2],
    speed: f64,
    gain: f64,
    approach: Option<(&GoalApproach, &VelocityLimits)>,
) -> BodyCommand {
    let (dx, dy) = (goal[0] - pose.x, goal[1] - pose.y);
    let err = crate::geometry::wrap_angle(dy.atan2(dx) - pose.yaw);
    let speed = match approach {
        Some((g, limits)) => g.cap(speed, dx.hypot(dy), err, limits),
        None => speed,
    };
    BodyCommand {
        vx: speed * err.cos().max(0.0),
        vy: 0.0,
        wz: gain * err,
    }
}
