//! The start / stop protocol (`chase eval startstop`): a policy set, run from its files
//! alone as in [`crate::deploy`], through a schedule of forward-speed commands (say
//! 0 -> 0.5 -> 1 -> 2 -> 3 -> 1 -> 0 m/s), switching policies with the set's hysteresis.
//!
//! Per policy step: the commanded `vx(t)` of the schedule; the set's active policy for it
//! ([`PolicySet::select`]) and that policy's command `clip(vx, its range)`; the trained gait
//! of the active policy nearest that command. When the policy or its gait changes, the phase
//! is carried over (+0.5 when the two gaits' phase-0 feet differ) and then advances at the
//! new gait's rate `dt / T` (the training task's rule). Per segment, each robot's mean
//! forward speed over the segment's second half is compared with the command.
use crate::deploy::FALL_HEIGHT_M;
use crate::error::TrainError;
use crate::eval::{mean_std, ClearanceMeter, ClearanceStats, MeanStd};
use crate::policy_set::PolicySet;
use crate::set_driver::SetDriver;
use chase_env::spatial::{heading_velocity, yaw_of};
use chase_env::{DomainRandomization, Robot};
use serde::Serialize;
use std::sync::Arc;

/// One segment of a command schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Segment {
    /// Commanded forward speed (m/s).
    pub vx: f64,
    /// Duration (s).
    pub seconds: f64,
}

/// The default schedule: stepping in place, walking, running, back to a walk and a stop.
pub const DEFAULT_SCHEDULE: &str = "0:4,0.5:5,1:5,2:6,3:6,1:6,0:6";

/// Parses `VX:SECONDS,VX:SECONDS,...`; every speed finite and >= 0, every duration in
/// (2, 600] s (a segment's speed is measured over its second half), at most 100 segments.
pub fn parse_schedule(text: &str) -> Result<Vec<Segment>, TrainError> {
    let bad = |m: String| TrainError::Refused(format!("--schedule {text:?}: {m}"));
    let mut out = vec![];
    for (i, part) in text.split(',').enumerate() {
        let (v, s) = part
            .split_once(':')
            .ok_or_else(|| bad(format!("segment {i} ({part:?}): expected VX:SECONDS")))?;
        let vx: f64 = v
            .trim()
            .parse()
            .map_err(|_| bad(format!("segment {i}: speed {v:?} is not a number")))?;
        let seconds: f64 = s
            .trim()
            .parse()
            .map_err(|_| bad(format!("segment {i}: duration {s:?} is not a number")))?;
        if !(vx.is_finite() && (0.0..=10.0).contains(&vx)) {
            return Err(bad(format!(
                "segment {i}: speed {vx} must be in [0, 10] m/s"
            )));
        }
        if !(seconds.is_finite() && seconds > 2.0 && seconds <= 600.0) {
            return Err(bad(format!(
                "segment {i}: duration {seconds} must be in (2, 600] s"
            )));
        }
        out.push(Segment { vx, seconds });
    }
    if out.len() > 100 {
        return Err(bad(format!("{} segments: at most 100", out.len())));
    }
    Ok(out)
}

/// What one segment measured.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentResult {
    /// The segment.
    pub segment: Segment,
    /// The policy active at its end.
    pub policy: String,
    /// Per robot up at the segment's end, the mean forward speed over its second half.
    pub speed: MeanStd,
    /// Mean |speed - command| over those robots (m/s).
    pub mean_error: f64,
    /// Robots that fell during the segment.
    pub falls: usize,
}

/// What the protocol measured.
#[derive(Debug, Clone, Serialize)]
pub struct StartStopResult {
    /// Where the set came from.
    pub policy_set: String,
    /// Robots.
    pub envs: usize,
    /// Per segment.
    pub segments: Vec<SegmentResult>,
    /// Robots that fell in all.
    pub falls: usize,
    /// Policy switches.
    pub switches: usize,
    /// Leg clearance while up.
    pub leg_clearance: ClearanceStats,
    /// (t, commanded vx, mean forward speed of the robots up, active policy index) per
    /// policy step.
    pub trace: Vec<(f64, f64, f64, usize)>,
}

/// Runs `set` on `envs` copies of `robot` (randomized by `dr`) through `schedule`, from the
/// first policy's running start nearest the first command.
#[allow(clippy::too_many_arguments)]
pub fn run_startstop(
    set: &PolicySet,
    robot: Arc<Robot>,
    schedule: &[Segment],
    envs: usize,
    dr: Option<DomainRandomization>,
    threads: usize,
    seed: u64,
) -> Result<StartStopResult, TrainError> {
    let first = schedule
        .first()
        .ok_or_else(|| TrainError::Refused("--schedule: no segments".into()))?;
    let [lo, hi] = set.range();
    let slack = crate::eval::MAX_GAIT_DISTANCE;
    if let Some((i, s)) = schedule
        .iter()
        .enumerate()
        .find(|(_, s)| s.vx < lo - slack || s.vx > hi + slack)
    {
        return Err(TrainError::Refused(format!(
            "--schedule segment {i}: {} m/s is outside the [{lo}, {hi}] m/s that {} runs",
            s.vx,
            set.origin.display()
        )));
    }
    let total: f64 = schedule.iter().map(|s| s.seconds).sum();
    crate::eval::check_run_size(envs, total, threads)?;
    let (mut driver, start) = SetDriver::new(set, &robot, first.vx, envs)?;
    let dt = driver.dt();
    let mut sim = start.sim(robot.clone(), envs, threads, seed, dr);
    let mut clearance = ClearanceMeter::new(&robot);
    let mut fell = vec![false; envs];
    let (mut trace, mut segments) = (vec![], vec![]);
    let mut t = 0.0;
    for seg in schedule {
        let steps = (seg.seconds / dt).round() as usize;
        let half = steps / 2;
        let mut sums = vec![0.0; envs];
        let falls_before = fell.iter().filter(|&&f| f).count();
        for k in 0..steps {
            driver.step(&robot, &mut sim, [seg.vx, 0.0, 0.0]);
            t += dt;
            let (mut up_speed, mut up) = (0.0, 0usize);
            for i in 0..envs {
                if fell[i] {
                    continue;
                }
                let (model, data) = sim.model_data_mut(i);
                if data.qpos()[2] < FALL_HEIGHT_M || !data.qpos().iter().all(|x| x.is_finite()) {
                    fell[i] = true;
                    continue;
                }
                clearance.add(clearance.pairs().measure(model, data));
                let v = heading_velocity(yaw_of(&data.qpos()[3..7]), data.qvel())[0];
                if k >= half {
                    sums[i] += v / (steps - half) as f64;
                }
                up_speed += v;
                up += 1;
            }
            trace.push((t, seg.vx, up_speed / up.max(1) as f64, driver.active));
        }
        let finals: Vec<f64> = (0..envs).filter(|&i| !fell[i]).map(|i| sums[i]).collect();
        let mean_error =
            finals.iter().map(|v| (v - seg.vx).abs()).sum::<f64>() / finals.len().max(1) as f64;
        segments.push(SegmentResult {
            segment: *seg,
            policy: set.entries[driver.active].name.clone(),
            speed: mean_std(&finals),
            mean_error: if finals.is_empty() {
                f64::NAN
            } else {
                mean_error
            },
            falls: fell.iter().filter(|&&f| f).count() - falls_before,
        });
    }
    Ok(StartStopResult {
        policy_set: set.origin.display().to_string(),
        envs,
        segments,
        falls: fell.iter().filter(|&&f| f).count(),
        switches: driver.switches,
        leg_clearance: clearance.stats(),
        trace,
    })
}
