//! The task's per-environment state between policy steps (commands, the phase clock, the
//! latched stance frame, the CLF value of the last step, the lag integral, actions), and
//! the snapshot that saves it with the simulations for an exact resume.
use crate::gait::{Gait, Reference};
use crate::task::outputs::StanceFrame;
use serde::{Deserialize, Serialize};

/// Serde for an `f64` that may be infinite or NaN (JSON has no such numbers): finite
/// values as numbers, the others as the strings "inf", "-inf", "nan".
mod any_f64 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Number(f64),
        Text(String),
    }

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            Repr::Number(*x)
        } else if x.is_nan() {
            Repr::Text("nan".into())
        } else if *x > 0.0 {
            Repr::Text("inf".into())
        } else {
            Repr::Text("-inf".into())
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        match Repr::deserialize(d)? {
            Repr::Number(x) => Ok(x),
            Repr::Text(t) => match t.as_str() {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" => Ok(f64::NAN),
                other => Err(serde::de::Error::custom(format!(
                    "expected a number, \"inf\", \"-inf\" or \"nan\", got \"{other}\""
                ))),
            },
        }
    }
}

/// The outputs of one environment at its current state: the reference (adjusted when the
/// config says so) and the actual outputs `(y, dy)` in the latched stance frame.
pub(crate) type Outputs = (Reference, Vec<f64>, Vec<f64>);

/// The task's per-environment state. Everything but `cache` is saved by
/// [`super::RunningTask::snapshot`]; the cache is recomputed from the simulation state.
/// The field names are the `env_state.json` format of committed checkpoints.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EnvTask {
    /// Time into the gait cycle at the episode's start (s).
    pub phase_offset: f64,
    /// Policy steps since the reset.
    pub steps: u64,
    /// The command (vx, vy, yaw rate) in the heading frame.
    pub command: [f64; 3],
    /// Heading P control of the yaw rate is on.
    pub heading_control: bool,
    /// (target y, kp, kd) of the lateral-position P(D) group.
    pub lateral: Option<(f64, f64, f64)>,
    /// Episode time of the next command resampling (s).
    #[serde(with = "any_f64")]
    pub next_resample: f64,
    /// Action before the last.
    pub prev_action: Vec<f64>,
    /// The last action.
    pub action: Vec<f64>,
    /// V at the last step.
    #[serde(with = "any_f64")]
    pub prev_v: f64,
    /// Integral of (commanded - achieved) forward speed (m), floored at -0.5.
    #[serde(with = "any_f64")]
    pub lag: f64,
    /// Latched stance-foot position (world).
    pub latch_pos: [f64; 3],
    /// Latched stance-foot heading.
    pub latch_yaw: f64,
    /// (stance foot, mirrored) of the latched single support.
    pub latch_key: (usize, bool),
    /// Stance-foot position at touchdown (the contact rewards' anchor).
    pub foot_touchdown: [f64; 3],
    /// The gait the phase clock currently runs on (index into the library); when the
    /// command picks another gait the phase is carried over (see
    /// `RunningTask::sync_gait`). None in snapshots from before the carry-over: the next
    /// sync adopts the command's gait without moving the phase.
    #[serde(default)]
    pub gait: Option<usize>,
    /// The weighted reward terms of the last step, in [`super::rewards::REWARD_TERMS`]
    /// order (logging only; older snapshots hold another layout, which the next step
    /// overwrites).
    #[serde(default)]
    pub reward_terms: Vec<f64>,
    /// The low-passed (vx, vy, yaw rate) of the goal terms (`rewards.goal_filter_s`); None
    /// until the first step after a reset.
    #[serde(default)]
    pub goal_filtered: Option<[f64; 3]>,
    /// The forward speed the slewed command is ramping to (`task.vx_rate_limit`); None
    /// once reached, and always without a rate limit.
    #[serde(default)]
    pub vx_target: Option<f64>,
    /// The actor frames of the previous policy steps, newest first, at most
    /// `task.actor_history` of them (empty after a reset; see
    /// [`super::observations::history`]).
    #[serde(default)]
    pub past_frames: Vec<f32>,
    /// The weave group's target line and next switch ([`crate::task::config::Weave`]);
    /// None outside that group.
    #[serde(default)]
    pub weave: Option<WeaveState>,
    /// The replay group's place in its recording ([`crate::task::config::Replay`]); None
    /// outside that group and once its sequence has run out.
    #[serde(default)]
    pub replay: Option<crate::task::replay::ReplayState>,
    /// The leaky integral `zeta` of the (vx, vy) error in the heading frame
    /// (`task.actor_linear_velocity.error_integral_s`; [`super::observations::velocity`]);
    /// zeros after a reset and without it.
    #[serde(default)]
    pub velocity_error: [f64; 2],
    /// Reference and actual outputs at the current state, computed by `step` for its
    /// rewards and reused by the next `observe` (None after a reset, a latch or a new
    /// command).
    #[serde(skip)]
    pub cache: Option<Outputs>,
}

/// Where a weaving episode is: its target line and when it next changes side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeaveState {
    /// The target line `y*` (world y, m).
    pub target_y: f64,
    /// Episode time of the next switch (s).
    pub next_switch: f64,
}

impl EnvTask {
    /// Out of every command group (heading and lateral P control, weave, replay): the
    /// command is set from outside from now on.
    pub(crate) fn leave_command_groups(&mut self) {
        self.heading_control = false;
        self.lateral = None;
        self.weave = None;
        self.replay = None;
    }

    /// Gait phase in [0, 1) over the full two-step cycle of `g` after `steps` policy steps
    /// of `dt`.
    pub fn phase(&self, g: &Gait, dt: f64) -> f64 {
        ((self.steps as f64 * dt + self.phase_offset) / g.period()).rem_euclid(1.0)
    }

    /// The latched stance frame.
    pub fn stance_frame(&self) -> StanceFrame {
        StanceFrame {
            pos: self.latch_pos,
            yaw: self.latch_yaw,
        }
    }
}

/// A saved [`super::RunningTask`] between policy steps: the simulations and the
/// per-environment task state (commands, phase, latched stance frame, previous V, lag,
/// actions, ...).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSnapshot {
    /// The simulations.
    pub sim: Vec<crate::batch::EnvSnapshot>,
    pub(crate) tasks: Vec<EnvTask>,
}
