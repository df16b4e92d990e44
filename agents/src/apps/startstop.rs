//! The start / stop protocol (`chase eval startstop`): a policy set, run from its files
//! alone as in [`crate::deploy`], through a schedule of forward-speed commands (each
//! segment may hold a lateral and a yaw-rate command too), switching policies with the
//! set's hysteresis. The default schedule is the headline issue's: from
//! the default standing pose, 0 for 2 s, a ramp to 3.2 m/s over 4 s, 3.2 held for 4 s, a
//! ramp to 0 over 4 s, 0 held for 4 s.
//!
//! Targets it reports: no fall; on every held segment, from [`SETTLE_S`] after it starts,
//! the [`MOVING_AVERAGE`]-step moving average of each robot's forward speed within 0.2 m/s
//! of the command ([`SegmentResult::settled_error_max`]); each robot's net planar speed
//! over the last second (displacement / 1 s) below 0.1 m/s
//! ([`StartStopResult::final_net_speed_max`]; the mean instantaneous speed, sway
//! included, is reported beside it).
//!
//! Per policy step: the commanded `vx(t)` of the schedule; the set's active policy for it
//! ([`PolicySet::select`]) and that policy's command `clip(vx, its range)`; the trained gait
//! of the active policy nearest that command. When the policy or its gait changes, the phase
//! is carried over (+0.5 when the two gaits' phase-0 feet differ) and then advances at the
//! new gait's rate `dt / T` (the training task's rule). Per segment, each robot's mean
//! forward speed over the segment's second half is compared with the command.
use crate::deploy::fallen;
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
    /// Commanded forward speed (m/s): held, or reached at the end of a ramp.
    pub vx: f64,
    /// Duration (s).
    pub seconds: f64,
    /// A linear ramp from the previous segment's speed (0 before the first) to `vx`.
    pub ramp: bool,
    /// Lateral command held over the segment (m/s; 0 unless given).
    pub vy: f64,
    /// Yaw-rate command held over the segment (rad/s; 0 unless given).
    pub wz: f64,
}

/// The default schedule (the headline issue's): 0 for 2 s, a ramp to 3.2 m/s over 4 s,
/// 3.2 for 4 s, a ramp to 0 over 4 s, 0 for 4 s. `~` marks a ramp.
pub const DEFAULT_SCHEDULE: &str = "0:2,~3.2:4,3.2:4,~0:4,0:4";

/// From this long after a held segment starts its speed is held to the command (s).
pub const SETTLE_S: f64 = 1.0;
/// Policy steps of the moving average of the forward speed.
pub const MOVING_AVERAGE: usize = 30;
/// The last stretch of the schedule whose mean planar speed is reported (s).
pub const FINAL_S: f64 = 1.0;

/// How a run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// The default standing pose at rest, at phase 0 of the first policy's gait.
    Standing,
    /// The first policy's running start nearest the first command.
    Running,
}

/// Parses `[~]VX[/VY/WZ]:SECONDS,...` (`~`: a ramp to VX over SECONDS, else VX held; VY
/// and WZ, when given, are held over the segment as steps: what a pure pursuit sends along
/// a slalom); every speed finite in [0, 10] m/s, every lateral command in [-2, 2] m/s,
/// every yaw-rate command in [-4, 4] rad/s, every duration in [0.1, 600] s, at most 1000
/// segments.
pub fn parse_schedule(text: &str) -> Result<Vec<Segment>, TrainError> {
    let bad = |m: String| TrainError::Refused(format!("--schedule {text:?}: {m}"));
    let mut out = vec![];
    for (i, part) in text.split(',').enumerate() {
        let part = part.trim();
        let (ramp, part) = match part.strip_prefix('~') {
            Some(rest) => (true, rest),
            None => (false, part),
        };
        let (v, s) = part.split_once(':').ok_or_else(|| {
            bad(format!(
                "segment {i} ({part:?}): expected [~]VX[/VY/WZ]:SECONDS"
            ))
        })?;
        let number = |what: &str, text: &str| -> Result<f64, TrainError> {
            text.trim()
                .parse()
                .map_err(|_| bad(format!("segment {i}: {what} {text:?} is not a number")))
        };
        let fields: Vec<&str> = v.split('/').collect();
        let (vx, vy, wz) = match fields[..] {
            [vx] => (number("speed", vx)?, 0.0, 0.0),
            [vx, vy, wz] => (
                number("speed", vx)?,
                number("lateral command", vy)?,
                number("yaw-rate command", wz)?,
            ),
            _ => {
                return Err(bad(format!(
                    "segment {i} ({part:?}): expected VX or VX/VY/WZ before the ':'"
                )))
            }
        };
        let seconds = number("duration", s)?;
        for (what, value, limit, unit) in [
            ("speed", vx, None, "m/s"),
            ("lateral command", vy, Some(2.0), "m/s"),
            ("yaw-rate command", wz, Some(4.0), "rad/s"),
        ] {
            let ok = match limit {
                None => value.is_finite() && (0.0..=10.0).contains(&value),
                Some(l) => value.is_finite() && value.abs() <= l,
            };
            if !ok {
                let range = limit.map_or("[0, 10]".to_string(), |l| format!("[-{l}, {l}]"));
                return Err(bad(format!(
                    "segment {i}: {what} {value} must be in {range} {unit}"
                )));
            }
        }
        if !(seconds.is_finite() && (0.1..=600.0).contains(&seconds)) {
            return Err(bad(format!(
                "segment {i}: duration {seconds} must be in [0.1, 600] s"
            )));
        }
        out.push(Segment {
            vx,
            seconds,
            ramp,
            vy,
            wz,
        });
    }
    if out.len() > 1000 {
        return Err(bad(format!("{} segments: at most 1000", out.len())));
    }
    // The final stop is judged on the net speed over the last second.
    let total: f64 = out.iter().map(|s| s.seconds).sum();
    if total <= 1.0 {
        return Err(bad(format!(
            "{total} s in all: the schedule must last more than 1 s (the final stop is judged over the last second)"
        )));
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
    /// A held segment: the largest |moving average of the forward speed - command| over
    /// the robots up, from [`SETTLE_S`] after its start to its end (m/s); `None` on a ramp.
    pub settled_error_max: Option<f64>,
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
    /// How the run started.
    pub start: Start,
    /// Robots that fell in all.
    pub falls: usize,
    /// Largest mean instantaneous planar speed of a robot up over the last [`FINAL_S`]
    /// (m/s; sway and stepping in place count).
    pub final_speed_max: f64,
    /// Largest net planar speed of a robot up over the last [`FINAL_S`]: its displacement
    /// over that time, divided by it (m/s; what "stopped" is judged on).
    pub final_net_speed_max: f64,
    /// Every target met: no fall, every held segment settled within 0.2 m/s, the final
    /// net speed below 0.1 m/s.
    pub meets_targets: bool,
    /// Policy switches (the most of any robot).
    pub switches: usize,
    /// Leg clearance while up.
    pub leg_clearance: ClearanceStats,
    /// (t, commanded vx, mean forward speed of the robots up, active policy index) per
    /// policy step.
    pub trace: Vec<(f64, f64, f64, usize)>,
}

/// Runs `set` on `envs` copies of `robot` (randomized by `dr`) through `schedule` from
/// `start`.
#[allow(clippy::too_many_arguments)]
pub fn run_startstop(
    set: &PolicySet,
    robot: Arc<Robot>,
    schedule: &[Segment],
    start: Start,
    envs: usize,
    dr: Option<DomainRandomization>,
    threads: usize,
    seed: u64,
) -> Result<StartStopResult, TrainError> {
    let first = schedule
        .first()
        .ok_or_else(|| TrainError::Refused("--schedule: no segments".into()))?;
    // A leading ramp starts from 0: the first command is 0, not the ramp's end.
    let first_vx = if first.ramp { 0.0 } else { first.vx };
    let [lo, hi] = set.range();
    let slack = crate::eval::MAX_GAIT_DISTANCE;
    if first_vx < lo - slack {
        return Err(TrainError::Refused(format!(
            "--schedule segment 0: a ramp starts at 0 m/s, outside the [{lo}, {hi}] m/s that {} runs",
            set.origin.display()
        )));
    }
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
    let (mut driver, deploy) = SetDriver::new(set, &robot, first_vx, envs)?;
    let deploy = match start {
        Start::Standing => {
            driver.phi.iter_mut().for_each(|p| *p = 0.0);
            deploy.standing(&robot)
        }
        Start::Running => deploy,
    };
    let dt = driver.dt();
    let mut sim = deploy.sim(robot.clone(), envs, threads, seed, dr);
    let mut history: Vec<std::collections::VecDeque<f64>> = vec![Default::default(); envs];
    let total_steps: usize = schedule
        .iter()
        .map(|s| (s.seconds / dt).round() as usize)
        .sum();
    let final_steps = ((FINAL_S / dt).round() as usize).max(1);
    let mut final_sum = vec![0.0; envs];
    // Each robot's planar position when the final stretch starts, for its net speed.
    let mut final_from: Vec<Option<[f64; 2]>> = vec![None; envs];
    let mut step_index = 0usize;
    let mut previous_vx = 0.0;
    let mut clearance = ClearanceMeter::new(&robot);
    let mut fell = vec![false; envs];
    let (mut trace, mut segments) = (vec![], vec![]);
    let mut t = 0.0;
    for seg in schedule {
        let steps = (seg.seconds / dt).round() as usize;
        let half = steps / 2;
        let settle = (SETTLE_S / dt).round() as usize;
        let mut sums = vec![0.0; envs];
        // A held segment too short to settle reports nothing (it is not a pass).
        let mut settled: Option<f64> = (!seg.ramp && steps > settle).then_some(0.0);
        let falls_before = fell.iter().filter(|&&f| f).count();
        for k in 0..steps {
            let vx = if seg.ramp {
                previous_vx + (seg.vx - previous_vx) * (k + 1) as f64 / steps as f64
            } else {
                seg.vx
            };
            driver.step(&robot, &mut sim, [vx, seg.vy, seg.wz]);
            t += dt;
            step_index += 1;
            let (mut up_speed, mut up) = (0.0, 0usize);
            for i in 0..envs {
                if fell[i] {
                    continue;
                }
                let (model, data) = sim.model_data_mut(i);
                if fallen(data.qpos()) {
                    fell[i] = true;
                    continue;
                }
                clearance.add(clearance.pairs().measure(model, data));
                let h = heading_velocity(yaw_of(&data.qpos()[3..7]), data.qvel());
                let v = h[0];
                if k >= half {
                    sums[i] += v / (steps - half) as f64;
                }
                let hist = &mut history[i];
                hist.push_back(v);
                if hist.len() > MOVING_AVERAGE {
                    hist.pop_front();
                }
                if let Some(worst) = settled.as_mut().filter(|_| k >= settle) {
                    let avg = hist.iter().sum::<f64>() / hist.len() as f64;
                    *worst = worst.max((avg - vx).abs());
                }
                if step_index + final_steps == total_steps {
                    final_from[i] = Some([data.qpos()[0], data.qpos()[1]]);
                }
                if step_index + final_steps > total_steps {
                    final_sum[i] += h[0].hypot(h[1]) / final_steps as f64;
                }
                up_speed += v;
                up += 1;
            }
            trace.push((t, vx, up_speed / up.max(1) as f64, driver.most_active()));
        }
        previous_vx = seg.vx;
        let finals: Vec<f64> = (0..envs).filter(|&i| !fell[i]).map(|i| sums[i]).collect();
        let mean_error =
            finals.iter().map(|v| (v - seg.vx).abs()).sum::<f64>() / finals.len().max(1) as f64;
        segments.push(SegmentResult {
            segment: *seg,
            policy: set.entries[driver.most_active()].name.clone(),
            speed: mean_std(&finals),
            mean_error: if finals.is_empty() {
                f64::NAN
            } else {
                mean_error
            },
            settled_error_max: if finals.is_empty() { None } else { settled },
            falls: fell.iter().filter(|&&f| f).count() - falls_before,
        });
    }
    let falls = fell.iter().filter(|&&f| f).count();
    let final_speed_max = (0..envs)
        .filter(|&i| !fell[i])
        .map(|i| final_sum[i])
        .fold(f64::NAN, f64::max);
    let final_net_speed_max = (0..envs)
        .filter(|&i| !fell[i])
        .filter_map(|i| {
            let from = final_from[i]?;
            let q = sim.data(i).qpos();
            Some((q[0] - from[0]).hypot(q[1] - from[1]) / (final_steps as f64 * dt))
        })
        .fold(f64::NAN, f64::max);
    let meets_targets = falls == 0
        && segments
            .iter()
            .all(|s| s.settled_error_max.is_none_or(|e| e <= 0.2))
        && final_net_speed_max < 0.1;
    Ok(StartStopResult {
        policy_set: set.origin.display().to_string(),
        envs,
        segments,
        start,
        falls,
        final_speed_max,
        final_net_speed_max,
        meets_targets,
        switches: driver.max_switches(),
        leg_clearance: clearance.stats(),
        trace,
    })
}
