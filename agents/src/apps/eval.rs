//! The velocity-tracking protocol of the paper's Table I, in MuJoCo:
//! per target speed, `trials` robots (one batched env each) with the torso mass x U(0.9,
//! 1.1), torso CoM +-5 cm in x, y and +-1 cm in z, and the PD damping x U(0.95, 1.05) (our
//! stand-in for the joint damping: the G1 model's joints carry none); vx ramps from the
//! slowest gait to the target over 3 s; vy is -0.75 on 6-8 s and +0.75 on 8-10 s; the yaw
//! rate -0.75 on 10-12 s and +0.75 on 12-14 s. The error is |moving average (30 samples at
//! 50 Hz) of the body-frame velocity - command| after the ramp, mean and std over samples
//! and trials; a robot that falls counts as a failure and its samples stop at the fall.
use crate::export::Policy;
use crate::train::TrainError;
use chase_env::gait::GaitLibrary;
use chase_env::randomize::{DomainRandomization, PushConfig};
use chase_env::task::{RunningTask, TaskConfig, CRITIC_OBS};
use chase_env::vec_env::VecEnv;
use chase_env::Robot;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Protocol length (s).
pub const DURATION_S: f64 = 14.0;
/// Moving-average window (policy steps).
pub const WINDOW: usize = 30;

/// The command at time `t` for target speed `v`, ramping from `v0`.
pub fn command_at(t: f64, v0: f64, v: f64) -> [f64; 3] {
    let vx = v0 + (v - v0) * (t / 3.0).clamp(0.0, 1.0);
    let vy = if (6.0..8.0).contains(&t) {
        -0.75
    } else if (8.0..10.0).contains(&t) {
        0.75
    } else {
        0.0
    };
    let wz = if (10.0..12.0).contains(&t) {
        -0.75
    } else if (12.0..14.0).contains(&t) {
        0.75
    } else {
        0.0
    };
    [vx, vy, wz]
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

/// Mean and (population) standard deviation of `x` (NaN for an empty slice).
pub fn mean_std(x: &[f64]) -> MeanStd {
    if x.is_empty() {
        return MeanStd {
            mean: f64::NAN,
            std: f64::NAN,
        };
    }
    let m = x.iter().sum::<f64>() / x.len() as f64;
    let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / x.len() as f64;
    MeanStd {
        mean: m,
        std: v.sqrt(),
    }
}

/// One target speed's result.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedResult {
    /// Target forward speed (m/s).
    pub speed: f64,
    /// Trials run.
    pub trials: usize,
    /// Trials that fell.
    pub failures: usize,
    /// e_vx (m/s).
    pub e_vx: MeanStd,
    /// e_vy (m/s).
    pub e_vy: MeanStd,
    /// e_yaw rate (rad/s).
    pub e_wz: MeanStd,
    /// Mean achieved forward speed over the last 3 s of the straight part (4-6 s), m/s.
    pub vx_4_6s: f64,
    /// The noise amplitude (m/s) the linear-velocity estimate was drawn with (`None`: the
    /// policy reads no estimate).
    pub velocity_noise: Option<f64>,
    /// Leg clearance of the trials while up.
    pub leg_clearance: ClearanceStats,
    /// Failures by the protocol segment they fell in (see [`FailureSegments`]).
    pub failures_by_segment: FailureSegments,
    /// The response to the lateral and yaw-rate steps: in each step's window (6-10 s for
    /// vy, 10-14 s for the yaw rate), the moving average of the achieved velocity times
    /// the sign of the command, over the command's magnitude: 1 follows the command, 0
    /// ignores it, below 0 moves the other way (means over the trials' samples).
    pub step_gains: StepGains,
    /// The three errors by the segment of [`command_at`] they were measured in, so that a
    /// Table I error can be told apart: sway and bias on the straight, the answer to the
    /// steps in their own segments.
    pub errors_by_segment: SegmentErrors,
    /// The mean response over the robots still up, step by step (written to
    /// `velocity_trace.csv` and the response charts, not to the JSON).
    #[serde(skip)]
    pub trace: ResponseTrace,
}

/// The Table I protocol's mean response, one row per policy step: what was commanded and
/// what the robots still up did on average, raw and as the [`WINDOW`]-step moving average
/// the errors are measured on. It shows whether a step is answered late (a lag) or only in
/// part (a gain), which one error figure cannot tell apart.
#[derive(Debug, Clone, Default)]
pub struct ResponseTrace {
    /// Protocol time (s) at the end of each step.
    pub t: Vec<f64>,
    /// Commanded (vx, vy, yaw rate) during the step.
    pub command: Vec<[f64; 3]>,
    /// Mean body-frame (vx, vy, yaw rate) over the robots up after the step.
    pub achieved: Vec<[f64; 3]>,
    /// Mean of the robots' moving averages (NaN until the window is full).
    pub moving_average: Vec<[f64; 3]>,
    /// Robots up after the step.
    pub up: Vec<usize>,
}

/// One up robot's step for [`ResponseTrace`]: its body-frame (vx, vy, yaw rate) and its
/// moving average (NaN until the window is full).
type RobotSample = ([f64; 3], [f64; 3]);

impl ResponseTrace {
    /// Appends one step: `samples` holds each up robot's (raw, moving average or NaN).
    fn push(&mut self, t: f64, command: [f64; 3], samples: &[RobotSample]) {
        let n = samples.len();
        let mean = |pick: fn(&RobotSample) -> [f64; 3]| {
            if n == 0 {
                return [f64::NAN; 3];
            }
            let mut m = [0.0; 3];
            for s in samples {
                let v = pick(s);
                for j in 0..3 {
                    m[j] += v[j] / n as f64;
                }
            }
            m
        };
        self.t.push(t);
        self.command.push(command);
        self.achieved.push(mean(|s| s.0));
        self.moving_average.push(mean(|s| s.1));
        self.up.push(n);
    }
}

/// Mean errors over one segment's samples (m/s, m/s, rad/s).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct AxisErrors {
    /// Mean e_vx.
    pub e_vx: f64,
    /// Mean e_vy.
    pub e_vy: f64,
    /// Mean e_yaw-rate.
    pub e_wz: f64,
    /// Samples.
    pub samples: usize,
}

/// [`AxisErrors`] of the measured segments of [`command_at`] (the ramp is not measured).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SegmentErrors {
    /// 3-6 s: the target speed held straight.
    pub straight: AxisErrors,
    /// 6-10 s: the lateral steps.
    pub lateral: AxisErrors,
    /// 10-14 s: the yaw-rate steps.
    pub yaw: AxisErrors,
}

impl SegmentErrors {
    /// Adds one sample's errors at protocol time `t` (s); the ramp is not counted.
    pub fn add(&mut self, t: f64, e: [f64; 3]) {
        let seg = match Segment::at(t) {
            Segment::Ramp => return,
            Segment::Straight => &mut self.straight,
            Segment::Lateral => &mut self.lateral,
            Segment::Yaw => &mut self.yaw,
        };
        let n = seg.samples as f64;
        let mean = |m: f64, x: f64| (m * n + x) / (n + 1.0);
        seg.e_vx = mean(seg.e_vx, e[0]);
        seg.e_vy = mean(seg.e_vy, e[1]);
        seg.e_wz = mean(seg.e_wz, e[2]);
        seg.samples += 1;
    }
}

/// How much of the lateral and yaw-rate steps of [`command_at`] a policy follows.
///
/// `vy` and `wz` average over each whole 2 s step, so they mix how late a step is
/// answered with how much of it: a perfect follower scores only about 0.78 on them, since
/// the [`WINDOW`]-step average itself takes 0.6 s to follow a step (0.85 on the first
/// step from 0, 0.70 on the reversal). The settled gains measure the last
/// [`SETTLED_S`] of each step, where a follower that has caught up scores 1: a low step
/// gain with a settled gain near 1 is a lag, not a partial answer.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepGains {
    /// Lateral: mean of `avg(vy) sign(vy_cmd) / |vy_cmd|` over 6-10 s.
    pub vy: f64,
    /// Yaw rate: mean of `avg(wz) sign(wz_cmd) / |wz_cmd|` over 10-14 s.
    pub wz: f64,
    /// Lateral, the last [`SETTLED_S`] of each lateral step (7.5-8 and 9.5-10 s).
    pub vy_settled: f64,
    /// Yaw rate, the last [`SETTLED_S`] of each yaw-rate step (11.5-12 and 13.5-14 s).
    pub wz_settled: f64,
    /// The sideways slip in the turns: mean of `-avg(vy) sign(wz_cmd)` (m/s) over the last
    /// [`SETTLED_S`] of each yaw-rate step, where no lateral speed is commanded. Positive
    /// when the heading turns ahead of the velocity (the robot crabs to the outside).
    pub turn_slip: f64,
}

/// The end of each 2 s step that [`StepGains`]' settled figures measure (s).
pub const SETTLED_S: f64 = 0.5;

/// Whether protocol time `t` lies in the last [`SETTLED_S`] of one of [`command_at`]'s 2 s
/// lateral or yaw-rate steps (6-14 s).
fn settled(t: f64) -> bool {
    (6.0..14.0).contains(&t) && (t - 6.0).rem_euclid(2.0) >= 2.0 - SETTLED_S
}

/// Failures of the Table I protocol by the segment of [`command_at`] they fell in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FailureSegments {
    /// 0-3 s: the ramp from the start gait's speed to the target.
    pub ramp: usize,
    /// 3-6 s: the target speed held straight.
    pub straight: usize,
    /// 6-10 s: lateral commands, -0.75 then +0.75 m/s.
    pub lateral: usize,
    /// 10-14 s: yaw-rate commands, -0.75 then +0.75 rad/s.
    pub yaw: usize,
}

impl FailureSegments {
    /// Counts a failure at protocol time `t` (s).
    pub fn count(&mut self, t: f64) {
        *match Segment::at(t) {
            Segment::Ramp => &mut self.ramp,
            Segment::Straight => &mut self.straight,
            Segment::Lateral => &mut self.lateral,
            Segment::Yaw => &mut self.yaw,
        } += 1;
    }
}

/// The mean of the last [`WINDOW`] samples of a robot's (vx, vy, yaw rate) history, once
/// it holds that many.
fn moving_average(h: &[[f64; 3]]) -> Option<[f64; 3]> {
    let w = h.get(h.len().checked_sub(WINDOW)?..)?;
    Some([0, 1, 2].map(|j| w.iter().map(|s| s[j]).sum::<f64>() / WINDOW as f64))
}

/// The segments of [`command_at`]'s schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Segment {
    /// 0-3 s: the ramp from the start gait's speed to the target.
    Ramp,
    /// 3-6 s: the target speed held straight.
    Straight,
    /// 6-10 s: the lateral steps.
    Lateral,
    /// 10-14 s: the yaw-rate steps.
    Yaw,
}

impl Segment {
    /// The segment protocol time `t` (s) falls in.
    pub fn at(t: f64) -> Segment {
        match t {
            t if t < 3.0 => Segment::Ramp,
            t if t < 6.0 => Segment::Straight,
            t if t < 10.0 => Segment::Lateral,
            _ => Segment::Yaw,
        }
    }
}

/// Checks what [`velocity_tracking`] checks of its inputs before its first robot steps, for
/// each (policy file, speed) of `runs` (a policy set runs each speed on its own policy):
/// the trials; every speed's value and its policy's command range first (no file but the
/// policies read); then each policy against the robot's timestep and the library's gaits.
/// Runs nothing (nor checks the run's size): a caller that runs one speed at a time checks
/// them all first.
pub fn check_velocity_tracking(
    runs: &[(PathBuf, f64)],
    library: &Path,
    robot_config: &Path,
    trials: usize,
) -> Result<(), TrainError> {
    if !(1..=4096).contains(&trials) {
        return Err(TrainError::Refused(format!(
            "--trials {trials}: must be in [1, 4096]"
        )));
    }
    for (_, v) in runs {
        if v.is_nan() || *v <= 0.0 {
            return Err(TrainError::Refused(format!("speed {v}: must be > 0")));
        }
    }
    let robot = Robot::from_config_file(robot_config)?;
    for (path, v) in runs {
        check_speed_range(&Policy::load(path, &robot)?, path, *v)?;
    }
    for (path, v) in runs {
        let (policy, lib) = policy_and_library(path, library, &robot, &[*v])?;
        policy_decimation(&policy, &robot, robot_config)?;
        start_gait_speed(&policy, path, &lib, library)?;
    }
    Ok(())
}

/// Refuses a linear-velocity noise outside `[0, MAX_VELOCITY_NOISE]` m/s (`--velocity-noise`).
pub fn check_velocity_noise(noise: f64) -> Result<(), TrainError> {
    let most = chase_env::task::config::MAX_VELOCITY_NOISE;
    if !(0.0..=most).contains(&noise) {
        return Err(TrainError::Refused(format!(
            "--velocity-noise {noise}: must be in [0, {most}] m/s"
        )));
    }
    Ok(())
}

/// Runs the protocol for each speed of `speeds`, the linear-velocity estimate of a policy
/// that reads one drawn with `velocity_noise` (m/s; `None`: the policy's own training
/// amplitude, [`crate::export::PolicyMetadata::training_velocity_noise`]), as the task's
/// other terms keep their training noise.
#[allow(clippy::too_many_arguments)]
pub fn velocity_tracking(
    policy_path: &Path,
    library: &Path,
    robot_config: &Path,
    speeds: &[f64],
    trials: usize,
    threads: usize,
    seed: u64,
    velocity_noise: Option<f64>,
) -> Result<Vec<SpeedResult>, TrainError> {
    if let Some(a) = velocity_noise {
        check_velocity_noise(a)?;
    }
    if !(1..=4096).contains(&trials) {
        return Err(TrainError::Refused(format!(
            "--trials {trials}: must be in [1, 4096]"
        )));
    }
    check_run_size(trials, 14.0, threads)?;
    let robot = Arc::new(Robot::from_config_file(robot_config)?);
    let (policy, lib) = policy_and_library(policy_path, library, &robot, speeds)?;
    let decimation = policy_decimation(&policy, &robot, robot_config)?;
    let v0 = start_gait_speed(&policy, policy_path, &lib, library)?;
    let dr = table1_randomization(&robot);
    let mut out = vec![];
    for &v in speeds {
        if v.is_nan() || v <= 0.0 {
            return Err(TrainError::Refused(format!("speed {v}: must be > 0")));
        }
        let actor_linear_velocity = policy.metadata.velocity_observation(
            velocity_noise.unwrap_or_else(|| policy.metadata.training_velocity_noise()),
        );
        let cfg = TaskConfig {
            vx: [v0, v0 + 1e-6],
            slowest_reset_share: 1.0,
            reset_gait_speed: Some(v0),
            episode_s: DURATION_S + 1.0,
            decimation,
            actor_history: policy.metadata.observation_history,
            actor_linear_velocity,
            ..TaskConfig::default()
        };
        let mut env = RunningTask::new(
            robot.clone(),
            lib.clone(),
            cfg,
            trials,
            threads,
            seed ^ v.to_bits(),
            Some(dr.clone()),
        );
        let dt = env.dt();
        let steps = (DURATION_S / dt).round() as usize;
        let (mut obs, mut cobs) = (
            vec![0.0f32; env.obs_dim() * trials],
            vec![0.0f32; CRITIC_OBS * trials],
        );
        let mut alive = vec![true; trials];
        let mut clearance = ClearanceMeter::new(env.sim().robot());
        let mut hist: Vec<Vec<[f64; 3]>> = vec![vec![]; trials];
        let (mut ex, mut ey, mut ew, mut vx46) = (vec![], vec![], vec![], vec![]);
        let mut segments = FailureSegments::default();
        let mut by_segment = SegmentErrors::default();
        let (mut gain_vy, mut gain_wz) = (vec![], vec![]);
        let (mut settled_vy, mut settled_wz, mut slip) = (vec![], vec![], vec![]);
        let mut trace = ResponseTrace::default();
        let mut step_samples = Vec::with_capacity(trials);
        for k in 0..steps {
            let t = k as f64 * dt;
            let cmd = command_at(t, v0, v);
            for i in 0..trials {
                env.set_command(i, cmd);
            }
            env.observe(&mut obs, &mut cobs);
            let a = policy.act(&obs);
            let res = env.step(&a);
            clearance.record(&mut env, |i| alive[i] && !res.dones[i]);
            step_samples.clear();
            for i in 0..trials {
                if !alive[i] {
                    continue;
                }
                if res.dones[i] && !res.timeouts[i] {
                    alive[i] = false;
                    segments.count(t);
                    continue;
                }
                hist[i].push(env.base_velocity(i));
                let h = &hist[i];
                let t_after = t + dt;
                let avg = moving_average(h);
                step_samples.push((h[h.len() - 1], avg.unwrap_or([f64::NAN; 3])));
                if let (Some(avg), true) = (avg, t_after > 3.0) {
                    let t_c = t_after - dt;
                    let c = command_at(t_c, v0, v);
                    let e = [0, 1, 2].map(|j| (avg[j] - c[j]).abs());
                    ex.push(e[0]);
                    ey.push(e[1]);
                    ew.push(e[2]);
                    by_segment.add(t_c, e);
                    if c[1] != 0.0 {
                        gain_vy.push(avg[1] / c[1]);
                        if settled(t_c) {
                            settled_vy.push(avg[1] / c[1]);
                        }
                    }
                    if c[2] != 0.0 {
                        gain_wz.push(avg[2] / c[2]);
                        if settled(t_c) {
                            settled_wz.push(avg[2] / c[2]);
                            slip.push(-avg[1] * c[2].signum());
                        }
                    }
                    if (4.0..6.0).contains(&t_after) {
                        vx46.push(h[h.len() - 1][0]);
                    }
                }
            }
            trace.push(t + dt, cmd, &step_samples);
        }
        out.push(SpeedResult {
            speed: v,
            trials,
            failures: alive.iter().filter(|a| !**a).count(),
            e_vx: mean_std(&ex),
            e_vy: mean_std(&ey),
            e_wz: mean_std(&ew),
            vx_4_6s: mean_std(&vx46).mean,
            velocity_noise: actor_linear_velocity.map(|o| o.noise),
            leg_clearance: clearance.stats(),
            failures_by_segment: segments,
            step_gains: StepGains {
                vy: mean_std(&gain_vy).mean,
                wz: mean_std(&gain_wz).mean,
                vy_settled: mean_std(&settled_vy).mean,
                wz_settled: mean_std(&settled_wz).mean,
                turn_slip: mean_std(&slip).mean,
            },
            errors_by_segment: by_segment,
            trace,
        });
    }
    Ok(out)
}

/// The paper's Table I, best column (goal-conditioned policy + CLF reward + dynamic
/// library): (target speed in m/s, e_vx in m/s).
pub const PAPER_TABLE_I_E_VX: [(f64, f64); 4] =
    [(1.4, 0.139), (2.0, 0.104), (2.6, 0.081), (3.2, 0.076)];

/// Writes `velocity_tracking.json` (the results with `run`, the provenance record),
/// `e_vx.svg` (e_vx per target speed against [`PAPER_TABLE_I_E_VX`]), `velocity_trace.csv`
/// (each speed's [`ResponseTrace`]) and the step-response charts `vx_response.svg`,
/// `vy_response.svg` and `yaw_rate_response.svg` (the command and each speed's mean moving
/// average over time) to `out`.
pub fn write_velocity_tracking(
    results: &[SpeedResult],
    run: &chase_env::provenance::RunRecord,
    out: &Path,
) -> Result<(), TrainError> {
    std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
    let path = out.join("velocity_tracking.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({"run": run, "results": results}))
        .map_err(TrainError::format(&path))?;
    chase_env::provenance::write_atomic(&path, json.as_bytes()).map_err(TrainError::io(&path))?;
    let ours: Vec<(f64, f64)> = results.iter().map(|r| (r.speed, r.e_vx.mean)).collect();
    chase_env::plot::line_chart(
        &out.join("e_vx.svg"),
        "forward-velocity tracking error (Table I protocol)",
        "target speed [m/s]",
        "e_vx [m/s]",
        &[
            chase_env::plot::Series {
                label: "this policy",
                points: ours,
            },
            chase_env::plot::Series {
                label: "paper, best column",
                points: PAPER_TABLE_I_E_VX.to_vec(),
            },
        ],
    )?;
    write_response(results, out)
}

/// Writes `velocity_trace.csv` and the three step-response charts of
/// [`write_velocity_tracking`].
fn write_response(results: &[SpeedResult], out: &Path) -> Result<(), TrainError> {
    use std::fmt::Write as _;
    let mut csv = String::from("speed,t,up,vx_cmd,vy_cmd,wz_cmd,vx,vy,wz,vx_avg,vy_avg,wz_avg\n");
    for r in results {
        let tr = &r.trace;
        for k in 0..tr.t.len() {
            let (c, a, m) = (tr.command[k], tr.achieved[k], tr.moving_average[k]);
            let _ = writeln!(
                csv,
                "{},{:.3},{},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
                r.speed, tr.t[k], tr.up[k], c[0], c[1], c[2], a[0], a[1], a[2], m[0], m[1], m[2]
            );
        }
    }
    let path = out.join("velocity_trace.csv");
    chase_env::provenance::write_atomic(&path, csv.as_bytes()).map_err(TrainError::io(&path))?;
    let axes = [
        ("vx_response.svg", "forward speed", "vx [m/s]"),
        ("vy_response.svg", "lateral speed", "vy [m/s]"),
        ("yaw_rate_response.svg", "yaw rate", "yaw rate [rad/s]"),
    ];
    for (j, (file, what, unit)) in axes.into_iter().enumerate() {
        // One command line per target speed for vx; the lateral and yaw-rate commands are
        // the same at every speed, so one line.
        let commands = if j == 0 { results.len() } else { 1 };
        let lines: Vec<(String, &SpeedResult, &[[f64; 3]])> = results
            .iter()
            .take(commands)
            .map(|r| {
                let label = if j == 0 {
                    format!("command, {:.1} m/s", r.speed)
                } else {
                    "command".to_string()
                };
                (label, r, r.trace.command.as_slice())
            })
            .chain(results.iter().map(|r| {
                let label = format!("{:.1} m/s, {WINDOW}-step average", r.speed);
                (label, r, r.trace.moving_average.as_slice())
            }))
            .collect();
        let series: Vec<chase_env::plot::Series> = lines
            .iter()
            .map(|(label, r, values)| chase_env::plot::Series {
                label,
                points: r
                    .trace
                    .t
                    .iter()
                    .zip(values.iter())
                    .filter(|(_, v)| v[j].is_finite())
                    .map(|(&t, v)| (t, v[j]))
                    .collect(),
            })
            .collect();
        chase_env::plot::line_chart(
            &out.join(file),
            &format!("{what}: command and mean response (Table I protocol)"),
            "protocol time [s]",
            unit,
            &series,
        )?;
    }
    Ok(())
}

/// The reference-tracking protocol of the paper's Fig. 3: `envs` robots with the training
/// domain randomization, `seconds` at the forward speed `speed` (reset on its gait), error =
/// mean over robots of the time average of the squared output tracking error (the 51 CLF
/// outputs); robots that fall count as failures and their average stops at the fall.
#[derive(Debug, Clone, Serialize)]
pub struct TrackingResult {
    /// Forward speed (m/s).
    pub speed: f64,
    /// Robots.
    pub envs: usize,
    /// Robots that fell.
    pub failures: usize,
    /// Mean over robots of the time-averaged squared output error.
    pub error: MeanStd,
    /// Leg clearance of the robots while up.
    pub leg_clearance: ClearanceStats,
}

/// Loads the policy at `policy_path` for `robot` and the gait library at `library`, and
/// checks that every speed in `speeds` picks a gait the policy trained on.
pub(crate) fn policy_and_library(
    policy_path: &Path,
    library: &Path,
    robot: &Robot,
    speeds: &[f64],
) -> Result<(Policy, GaitLibrary), TrainError> {
    for &v in speeds {
        check_speed_value(v)?;
    }
    let policy = Policy::load(policy_path, robot)?;
    for &v in speeds {
        check_speed_range(&policy, policy_path, v)?;
    }
    let lib = GaitLibrary::load(library, robot)?;
    check_speeds(&policy, policy_path, &lib, library, speeds)?;
    Ok((policy, lib))
}

/// Where the Table I protocol starts: the slowest gait of `lib` that `policy` trained on
/// within its forward command range (the slowest running gait for a running policy on a
/// merged walking + running library; the library's slowest gait for a policy over all of
/// it).
pub fn start_gait_speed(
    policy: &Policy,
    policy_path: &Path,
    lib: &GaitLibrary,
    library: &Path,
) -> Result<f64, TrainError> {
    lib.gaits
        .iter()
        .map(|g| g.speed)
        .find(|&v| {
            within_command_range(policy, v)
                && check_speeds(policy, policy_path, lib, library, &[v]).is_ok()
        })
        .ok_or_else(|| {
            TrainError::Refused(format!(
                "{}: no gait of {} is one {} trained on",
                library.display(),
                library.display(),
                policy_path.display()
            ))
        })
}

/// Whether forward speed `v` lies inside the forward command range `policy` trained on,
/// without [`check_speed_range`]'s tolerance (true for a format 1 file, which records no
/// range). A start speed must: the running policy of a merged walking + running library
/// trains its walking resets (the 1.0 m/s gait) with running commands (>= 1.1 m/s), so a
/// 1.0 m/s command on the walking gait's clock is a state it never saw (all 20 of 20
/// trials fell within 3 s when Table I started there).
pub fn within_command_range(policy: &Policy, v: f64) -> bool {
    policy.metadata.deployment.as_ref().is_none_or(|dep| {
        let [lo, hi] = dep.command_ranges[0];
        (lo - 1e-9..=hi + 1e-9).contains(&v)
    })
}

/// Checks that every speed in `speeds` picks a gait of `lib` that `policy` trained on.
fn check_speeds(
    policy: &Policy,
    policy_path: &Path,
    lib: &GaitLibrary,
    library: &Path,
    speeds: &[f64],
) -> Result<(), TrainError> {
    for &v in speeds {
        check_speed(policy, policy_path, lib, library, v)?;
        policy.metadata.check_gait(
            lib,
            &library.display().to_string(),
            v,
            &policy_path.display().to_string(),
        )?;
    }
    Ok(())
}

/// Refuses run sizes a protocol cannot run or that would exhaust memory: 1 to 4096 robots,
/// 1 to 256 threads, more than 0 and at most 3600 simulated seconds.
pub fn check_run_size(envs: usize, seconds: f64, threads: usize) -> Result<(), TrainError> {
    if !(1..=4096).contains(&envs) {
        return Err(TrainError::Refused(format!(
            "--envs {envs}: must be in [1, 4096]"
        )));
    }
    if !(1..=256).contains(&threads) {
        return Err(TrainError::Refused(format!(
            "--threads {threads}: must be in [1, 256]"
        )));
    }
    if !(seconds.is_finite() && (MIN_RUN_SECONDS..=3600.0).contains(&seconds)) {
        return Err(TrainError::Refused(format!(
            "--seconds {}: must be in [{MIN_RUN_SECONDS}, 3600]",
            chase_env::config::short_number(seconds)
        )));
    }
    Ok(())
}

/// The shortest run a protocol accepts (s): five policy steps. Under one step the
/// averages of a run divided by zero.
pub const MIN_RUN_SECONDS: f64 = 0.1;

/// Refuses a forward speed that is not finite and non-negative (0 is stepping in place,
/// for a policy that trained on it; the trained range is [`check_speed_range`]'s).
pub fn check_speed_value(v: f64) -> Result<(), TrainError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(TrainError::Refused(format!(
            "speed {v}: must be a finite forward speed >= 0 m/s"
        )))
    }
}

/// Refuses a forward speed outside the command range the policy trained on (format 2
/// metadata; a format 1 file records no range).
pub fn check_speed_range(policy: &Policy, policy_path: &Path, v: f64) -> Result<(), TrainError> {
    if let Some(dep) = &policy.metadata.deployment {
        let [lo, hi] = dep.command_ranges[0];
        if v < lo - MAX_GAIT_DISTANCE || v > hi + MAX_GAIT_DISTANCE {
            return Err(TrainError::Refused(format!(
                "speed {v} m/s: {} trained on forward commands in [{lo}, {hi}] m/s",
                policy_path.display()
            )));
        }
    }
    Ok(())
}

/// Largest distance (m/s) from a commanded speed to the library gait that serves it.
pub const MAX_GAIT_DISTANCE: f64 = 0.2;

/// Refuses a forward speed that is not finite and positive, outside the command range the
/// policy trained on (format 2 metadata), or farther than [`MAX_GAIT_DISTANCE`] from every
/// gait of the library.
pub fn check_speed(
    policy: &Policy,
    policy_path: &Path,
    lib: &GaitLibrary,
    library: &Path,
    v: f64,
) -> Result<(), TrainError> {
    check_speed_value(v)?;
    check_speed_range(policy, policy_path, v)?;
    let g = lib.nearest(v);
    if (g.speed - v).abs() > MAX_GAIT_DISTANCE {
        return Err(TrainError::Refused(format!(
            "speed {v} m/s: the nearest gait of {} is {:.2} m/s (more than {MAX_GAIT_DISTANCE} m/s away)",
            library.display(),
            g.speed
        )));
    }
    Ok(())
}

/// Physics steps per policy step on `robot` (its timestep keeps the policy at its rate),
/// refused when the timestep does not divide the policy's.
pub(crate) fn policy_decimation(
    policy: &Policy,
    robot: &Robot,
    robot_config: &Path,
) -> Result<usize, TrainError> {
    let physics_dt = robot.model.timestep();
    let ratio = policy.metadata.policy_dt / physics_dt;
    let decimation = ratio.round() as usize;
    if decimation == 0 || (ratio - decimation as f64).abs() > 1e-6 {
        return Err(TrainError::Refused(format!(
            "{}: physics timestep {physics_dt} s does not divide the policy's {} s",
            robot_config.display(),
            policy.metadata.policy_dt
        )));
    }
    Ok(decimation)
}

/// The task the fixed-speed protocols run: the robot of `robot_config` (its timestep sets
/// the decimation, so the policy keeps its rate), the policy checked against it and against
/// the library's gait for `speed`, `envs` robots with the training randomization reset on
/// that gait, each holding the command (speed, 0, 0) for an episode longer than `seconds`.
#[allow(clippy::too_many_arguments)]
fn fixed_speed_task(
    policy_path: &Path,
    library: &Path,
    robot_config: &Path,
    speed: f64,
    envs: usize,
    seconds: f64,
    threads: usize,
    seed: u64,
) -> Result<(Policy, RunningTask), TrainError> {
    check_run_size(envs, seconds, threads)?;
    let robot = Arc::new(Robot::from_config_file(robot_config)?);
    let (policy, lib) = policy_and_library(policy_path, library, &robot, &[speed])?;
    let decimation = policy_decimation(&policy, &robot, robot_config)?;
    let cfg = TaskConfig {
        vx: [speed, speed + 1e-6],
        slowest_reset_share: 0.0,
        episode_s: seconds + 1.0,
        decimation,
        actor_history: policy.metadata.observation_history,
        actor_linear_velocity: policy
            .metadata
            .velocity_observation(chase_env::task::config::PROTOCOL_VELOCITY_NOISE),
        ..TaskConfig::default()
    };
    let mut env = RunningTask::new(
        robot,
        lib,
        cfg,
        envs,
        threads,
        seed,
        Some(DomainRandomization::default()),
    );
    for i in 0..envs {
        env.set_command(i, [speed, 0.0, 0.0]);
    }
    Ok((policy, env))
}

/// Runs the reference-tracking protocol.
pub fn reference_tracking(
    policy_path: &Path,
    library: &Path,
    speed: f64,
    envs: usize,
    seconds: f64,
    threads: usize,
    seed: u64,
) -> Result<TrackingResult, TrainError> {
    let (policy, mut env) = fixed_speed_task(
        policy_path,
        library,
        &chase_env::config::RobotConfig::default_path(),
        speed,
        envs,
        seconds,
        threads,
        seed,
    )?;
    let steps = (seconds / env.dt()).round() as usize;
    let (mut obs, mut cobs) = (
        vec![0.0f32; env.obs_dim() * envs],
        vec![0.0f32; CRITIC_OBS * envs],
    );
    let mut alive = vec![true; envs];
    let mut sum = vec![0.0; envs];
    let mut count = vec![0usize; envs];
    let mut clearance = ClearanceMeter::new(env.sim().robot());
    for _ in 0..steps {
        env.observe(&mut obs, &mut cobs);
        let a = policy.act(&obs);
        let res = env.step(&a);
        clearance.record(&mut env, |i| alive[i] && !res.dones[i]);
        for i in 0..envs {
            if !alive[i] {
                continue;
            }
            if res.dones[i] && !res.timeouts[i] {
                alive[i] = false;
                continue;
            }
            sum[i] += env.tracking_error(i);
            count[i] += 1;
        }
    }
    let per: Vec<f64> = (0..envs)
        .filter(|&i| count[i] > 0)
        .map(|i| sum[i] / count[i] as f64)
        .collect();
    Ok(TrackingResult {
        speed,
        envs,
        failures: alive.iter().filter(|a| !**a).count(),
        error: mean_std(&per),
        leg_clearance: clearance.stats(),
    })
}

/// Result of the learning-target protocol ([`running_target`]).
#[derive(Debug, Clone, Serialize)]
pub struct RunningTargetResult {
    /// Commanded forward speed (m/s).
    pub speed: f64,
    /// Robots.
    pub envs: usize,
    /// Episode length (s).
    pub seconds: f64,
    /// Mean time to a fall (episode length; a robot that never falls counts `seconds`).
    pub mean_episode_s: f64,
    /// Robots that ran the whole episode.
    pub survivors: usize,
    /// Per survivor, the mean forward speed over the last `window_s` seconds: mean, std.
    pub final_speed: MeanStd,
    /// Seconds at the end over which `final_speed` averages.
    pub window_s: f64,
    /// Mean over survivors of |final speed - command|.
    pub final_speed_error: f64,
    /// (time, mean forward speed of the robots still up, robots up) every policy step.
    pub trace: Vec<(f64, f64, usize)>,
    /// Leg clearance of the robots while up.
    pub leg_clearance: ClearanceStats,
}

/// The randomization of the paper's Table I protocol: torso mass x U(0.9, 1.1), torso CoM
/// +-5 cm in x and y and +-1 cm in z, joint damping x U(0.95, 1.05) (on the PD's kd), no
/// pushes, the robot's own foot friction.
pub fn table1_randomization(robot: &Robot) -> DomainRandomization {
    DomainRandomization {
        foot_friction: [robot.config.collision.foot_friction; 2],
        torso_mass_scale: [0.9, 1.1],
        torso_com_offset_xy: 0.05,
        torso_com_offset_z: 0.01,
        joint_frictionloss: [0.0, 0.0],
        joint_damping: [0.0, 0.0],
        armature_scale: [1.0, 1.0],
        kp_scale: [1.0, 1.0],
        kd_scale: [0.95, 1.05],
        push: PushConfig {
            enabled: false,
            interval: [10.0, 15.0],
            max_velocity: 0.0,
        },
    }
}

/// Leg clearance over a protocol's robot-steps while up ([`chase_env::clearance`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClearanceStats {
    /// Smallest clearance seen (m; negative: one leg inside the other).
    pub min_m: f64,
    /// Share of robot-steps with clearance below -5 mm.
    pub share_below_5mm: f64,
    /// Robot-steps measured.
    pub samples: u64,
}

/// Accumulates [`ClearanceStats`] step by step.
pub struct ClearanceMeter {
    pairs: chase_env::clearance::LegClearance,
    min: f64,
    below: u64,
    samples: u64,
}

impl ClearanceMeter {
    /// A meter for the leg geoms of `robot`.
    pub fn new(robot: &Robot) -> ClearanceMeter {
        ClearanceMeter {
            pairs: chase_env::clearance::LegClearance::new(robot),
            min: chase_env::clearance::CLEARANCE_CAP_M,
            below: 0,
            samples: 0,
        }
    }

    /// Records one measured clearance (m).
    pub fn add(&mut self, c: f64) {
        self.min = self.min.min(c);
        self.below += (c < -0.005) as u64;
        self.samples += 1;
    }

    /// The geom pairs measured.
    pub fn pairs(&self) -> &chase_env::clearance::LegClearance {
        &self.pairs
    }

    /// Measures every environment of `env` and records those for which `up(i)`.
    pub fn record(&mut self, env: &mut RunningTask, up: impl Fn(usize) -> bool) {
        for (i, c) in env.leg_clearances(&self.pairs).into_iter().enumerate() {
            if up(i) {
                self.add(c);
            }
        }
    }

    /// The statistics so far.
    pub fn stats(&self) -> ClearanceStats {
        ClearanceStats {
            min_m: self.min,
            share_below_5mm: self.below as f64 / self.samples.max(1) as f64,
            samples: self.samples,
        }
    }
}

/// The issue-4 learning-target protocol: `envs` robots reset on the reference at a random
/// phase with the training randomization (friction, torso mass and CoM, joint friction,
/// armature, PD gains, pushes), the forward speed `speed` commanded open loop (no lateral
/// or yaw-rate command), the deterministic policy, `seconds` long. Reports the mean episode
/// length (time to a fall) and, for the robots that stay up, the forward speed (world
/// velocity along the pelvis heading) averaged over the last 5 s.
#[allow(clippy::too_many_arguments)]
pub fn running_target(
    policy_path: &Path,
    library: &Path,
    robot_config: &Path,
    speed: f64,
    envs: usize,
    seconds: f64,
    threads: usize,
    seed: u64,
) -> Result<RunningTargetResult, TrainError> {
    if seconds <= 5.0 {
        return Err(TrainError::Refused(format!(
            "--seconds {seconds}: must be > 5 (the speed is measured over the last 5 s)"
        )));
    }
    let (policy, mut env) = fixed_speed_task(
        policy_path,
        library,
        robot_config,
        speed,
        envs,
        seconds,
        threads,
        seed,
    )?;
    let dt = env.dt();
    let steps = (seconds / dt).round() as usize;
    let window_s = 5.0;
    let window = (window_s / dt).round() as usize;
    let (mut obs, mut cobs) = (
        vec![0.0f32; env.obs_dim() * envs],
        vec![0.0f32; CRITIC_OBS * envs],
    );
    let mut fell_at = vec![None; envs];
    let mut final_sum = vec![0.0; envs];
    let mut trace = Vec::with_capacity(steps);
    let mut clearance = ClearanceMeter::new(env.sim().robot());
    for k in 0..steps {
        env.observe(&mut obs, &mut cobs);
        let a = policy.act(&obs);
        let res = env.step(&a);
        clearance.record(&mut env, |i| fell_at[i].is_none() && !res.dones[i]);
        let (mut sum, mut up) = (0.0, 0usize);
        for i in 0..envs {
            if fell_at[i].is_some() {
                continue;
            }
            if res.dones[i] && !res.timeouts[i] {
                fell_at[i] = Some((k + 1) as f64 * dt);
                continue;
            }
            let forward = env.base_velocity(i)[0];
            if k + window >= steps {
                final_sum[i] += forward / window as f64;
            }
            sum += forward;
            up += 1;
        }
        trace.push(((k + 1) as f64 * dt, sum / up.max(1) as f64, up));
    }
    let survivors: Vec<usize> = (0..envs).filter(|&i| fell_at[i].is_none()).collect();
    let finals: Vec<f64> = survivors.iter().map(|&i| final_sum[i]).collect();
    let final_speed_error = if finals.is_empty() {
        f64::NAN
    } else {
        finals.iter().map(|v| (v - speed).abs()).sum::<f64>() / finals.len() as f64
    };
    Ok(RunningTargetResult {
        speed,
        envs,
        seconds,
        mean_episode_s: fell_at.iter().map(|f| f.unwrap_or(seconds)).sum::<f64>() / envs as f64,
        survivors: survivors.len(),
        final_speed: mean_std(&finals),
        window_s,
        final_speed_error,
        trace,
        leg_clearance: clearance.stats(),
    })
}

/// Writes `running_target.json` (the result with `run`, the provenance record) and
/// `running_target.svg` (mean forward speed of the robots still up, and the share still
/// up, over time) to `out`.
pub fn write_running_target(
    r: &RunningTargetResult,
    run: &chase_env::provenance::RunRecord,
    out: &Path,
) -> Result<(), TrainError> {
    std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
    let path = out.join("running_target.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({"run": run, "result": r}))
        .map_err(TrainError::format(&path))?;
    chase_env::provenance::write_atomic(&path, json.as_bytes()).map_err(TrainError::io(&path))?;
    let speed: Vec<(f64, f64)> = r
        .trace
        .iter()
        .filter(|s| s.2 > 0)
        .map(|s| (s.0, s.1))
        .collect();
    let up: Vec<(f64, f64)> = r
        .trace
        .iter()
        .map(|s| (s.0, r.speed * s.2 as f64 / r.envs as f64))
        .collect();
    let command: Vec<(f64, f64)> = r.trace.iter().map(|s| (s.0, r.speed)).collect();
    chase_env::plot::line_chart(
        &out.join("running_target.svg"),
        &format!(
            "{} robots at {:.1} m/s, training randomization: mean episode {:.1} s, {} up at {:.0} s",
            r.envs, r.speed, r.mean_episode_s, r.survivors, r.seconds
        ),
        "time (s)",
        "forward speed (m/s)",
        &[
            chase_env::plot::Series {
                label: "command",
                points: command,
            },
            chase_env::plot::Series {
                label: "mean forward speed of the robots up",
                points: speed,
            },
            chase_env::plot::Series {
                label: "share of robots up (x command)",
                points: up,
            },
        ],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_settled_windows_are_the_last_half_second_of_each_step() {
        for t in [7.5, 7.99, 9.6, 11.5, 13.99] {
            assert!(settled(t), "{t}");
        }
        for t in [3.0, 5.9, 6.0, 7.49, 8.0, 9.2, 10.0, 12.1, 14.0] {
            assert!(!settled(t), "{t}");
        }
    }

    #[test]
    fn the_response_trace_averages_the_robots_up_and_is_written_with_its_charts() {
        let mut tr = ResponseTrace::default();
        tr.push(
            0.02,
            [1.0, 0.0, 0.0],
            &[
                ([1.0, 0.2, 0.0], [f64::NAN; 3]),
                ([3.0, 0.4, 0.2], [f64::NAN; 3]),
            ],
        );
        tr.push(
            0.04,
            [1.0, -0.75, 0.0],
            &[([2.0, -0.5, 0.1], [1.5, -0.1, 0.0])],
        );
        tr.push(0.06, [1.0, -0.75, 0.0], &[]);
        assert_eq!(tr.up, vec![2, 1, 0]);
        assert!((tr.achieved[0][0] - 2.0).abs() < 1e-12 && (tr.achieved[0][1] - 0.3).abs() < 1e-12);
        assert!(tr.moving_average[0][0].is_nan() && tr.moving_average[1][1] == -0.1);
        assert!(tr.achieved[2][0].is_nan());
        let r = SpeedResult {
            speed: 2.0,
            trials: 2,
            failures: 1,
            e_vx: MeanStd::default(),
            e_vy: MeanStd::default(),
            e_wz: MeanStd::default(),
            vx_4_6s: 2.0,
            velocity_noise: None,
            leg_clearance: ClearanceStats {
                min_m: 0.03,
                share_below_5mm: 0.0,
                samples: 3,
            },
            failures_by_segment: FailureSegments::default(),
            step_gains: StepGains {
                vy: 0.5,
                wz: 0.5,
                vy_settled: 1.0,
                wz_settled: 1.0,
                turn_slip: 0.0,
            },
            errors_by_segment: SegmentErrors::default(),
            trace: tr,
        };
        let dir = std::env::temp_dir().join(format!("chase-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_response(&[r], &dir).unwrap();
        let csv = std::fs::read_to_string(dir.join("velocity_trace.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[0].starts_with("speed,t,up,") && lines[2].starts_with("2,0.040,1,"));
        for f in [
            "vx_response.svg",
            "vy_response.svg",
            "yaw_rate_response.svg",
        ] {
            assert!(
                std::fs::read_to_string(dir.join(f))
                    .unwrap()
                    .contains("<svg"),
                "{f}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn errors_are_split_by_the_segment_they_were_measured_in() {
        let mut b = SegmentErrors::default();
        b.add(2.9, [9.0; 3]);
        b.add(4.0, [0.1, 0.2, 0.3]);
        b.add(5.9, [0.3, 0.4, 0.5]);
        b.add(7.0, [0.0, 0.6, 0.0]);
        b.add(13.9, [0.0, 0.0, 0.7]);
        assert_eq!(b.straight.samples, 2);
        assert!((b.straight.e_vx - 0.2).abs() < 1e-12 && (b.straight.e_wz - 0.4).abs() < 1e-12);
        assert_eq!((b.lateral.samples, b.lateral.e_vy), (1, 0.6));
        assert_eq!((b.yaw.samples, b.yaw.e_wz), (1, 0.7));
    }

    #[test]
    fn the_protocol_schedule() {
        assert_eq!(command_at(0.0, 1.2, 3.2), [1.2, 0.0, 0.0]);
        assert_eq!(command_at(1.5, 1.2, 3.2), [2.2, 0.0, 0.0]);
        assert_eq!(command_at(5.0, 1.2, 3.2), [3.2, 0.0, 0.0]);
        assert_eq!(command_at(7.0, 1.2, 3.2)[1], -0.75);
        assert_eq!(command_at(9.0, 1.2, 3.2)[1], 0.75);
        assert_eq!(command_at(11.0, 1.2, 3.2), [3.2, 0.0, -0.75]);
        assert_eq!(command_at(13.0, 1.2, 3.2)[2], 0.75);
        let m = mean_std(&[1.0, 3.0]);
        assert!((m.mean - 2.0).abs() < 1e-12 && (m.std - 1.0).abs() < 1e-12);
    }
}
