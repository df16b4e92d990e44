//! How an episode of the running task ends: a failure (a termination term fires) resets
//! without bootstrapping; the time limit resets with the value bootstrapped.
use crate::task::config::TaskConfig;

/// What the termination terms read.
pub struct TerminationInputs<'a> {
    /// Settings.
    pub config: &'a TaskConfig,
    /// The simulation's `qpos` after the step.
    pub qpos: &'a [f64],
    /// The lag integral after the step (m).
    pub lag: f64,
}

/// One failure condition.
#[derive(Debug, Clone, Copy)]
pub struct TerminationTerm {
    /// Name.
    pub name: &'static str,
    /// Whether it ends the episode.
    pub fires: fn(&TerminationInputs) -> bool,
}

/// The failure conditions, in order.
pub const TERMINATION_TERMS: &[TerminationTerm] = &[
    TerminationTerm {
        name: "pelvis_below_min_height",
        fires: |i| i.qpos[2] < i.config.min_pelvis_height,
    },
    TerminationTerm {
        name: "non_finite_state",
        fires: |i| !i.qpos.iter().all(|x| x.is_finite()),
    },
    TerminationTerm {
        name: "fell_behind_command",
        fires: |i| i.config.max_lag_m > 0.0 && i.lag > i.config.max_lag_m,
    },
    TerminationTerm {
        name: "ran_ahead_of_command",
        fires: |i| i.config.max_lead_m > 0.0 && i.lag < -i.config.max_lead_m,
    },
];

/// The first failure condition that fires, if any.
pub fn failure(inputs: &TerminationInputs) -> Option<&'static str> {
    TERMINATION_TERMS
        .iter()
        .find(|t| (t.fires)(inputs))
        .map(|t| t.name)
}

/// The lag integral after a step: `lag + (vx_cmd - vx) dt`. Without a lead termination
/// (`max_lead_m = 0`) it is floored at -0.5 m (a robot ahead of its command banks at most
/// half a metre); with one it is not floored, so running ahead is a failure as falling
/// behind is.
pub fn update_lag(config: &TaskConfig, lag: f64, commanded_vx: f64, vx: f64, dt: f64) -> f64 {
    let next = lag + (commanded_vx - vx) * dt;
    if config.max_lead_m > 0.0 {
        next
    } else {
        next.max(-0.5)
    }
}

/// The time limit: `steps dt >= episode_s`.
pub fn timed_out(config: &TaskConfig, steps: u64, dt: f64) -> bool {
    steps as f64 * dt >= config.episode_s
}
