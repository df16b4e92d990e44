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
    /// The deepest contact between the two legs' geoms after the step (m, `max -dist`;
    /// 0 when none penetrates).
    pub leg_press: f64,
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
    TerminationTerm {
        name: "pelvis_tilted",
        fires: |i| {
            i.config.min_pelvis_upright > 0.0
                && pelvis_upright(i.qpos) < i.config.min_pelvis_upright
        },
    },
    TerminationTerm {
        name: "legs_pressed",
        fires: |i| i.config.max_leg_press_m > 0.0 && i.leg_press > i.config.max_leg_press_m,
    },
];

/// The world-z component of the pelvis's z axis, `1 - 2 (x^2 + y^2)` of its w-first
/// quaternion `qpos[3..7]`: 1 upright, cos(theta) at a tilt theta, below 0 upside down.
pub fn pelvis_upright(qpos: &[f64]) -> f64 {
    1.0 - 2.0 * (qpos[4] * qpos[4] + qpos[5] * qpos[5])
}

/// The index in [`TERMINATION_TERMS`] of the first failure condition that fires, if any.
pub fn failure(inputs: &TerminationInputs) -> Option<usize> {
    TERMINATION_TERMS.iter().position(|t| (t.fires)(inputs))
}

/// How the episodes ended: one count per [`TERMINATION_TERMS`] entry, then the time
/// limit.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EpisodeEnds {
    /// Episodes ended by each failure term, in [`TERMINATION_TERMS`] order.
    pub failures: Vec<u64>,
    /// Episodes ended by the time limit.
    pub timeouts: u64,
}

impl EpisodeEnds {
    /// No episode ended yet.
    pub fn new() -> EpisodeEnds {
        EpisodeEnds {
            failures: vec![0; TERMINATION_TERMS.len()],
            timeouts: 0,
        }
    }

    /// Every episode counted.
    pub fn total(&self) -> u64 {
        self.failures.iter().sum::<u64>() + self.timeouts
    }

    /// The number of ended episodes, then the share of them that each cause ended
    /// ([`episode_end_names`] order); shares all zero when none ended.
    pub fn shares(&self) -> Vec<f64> {
        let n = self.total().max(1) as f64;
        std::iter::once(self.total() as f64)
            .chain(
                self.failures
                    .iter()
                    .chain(std::iter::once(&self.timeouts))
                    .map(|&c| c as f64 / n),
            )
            .collect()
    }
}

/// The `metrics.csv` columns of the episode ends: `episodes_ended` (how many ended in the
/// iteration), then the share `end_<term>` per failure term and `end_time_limit`.
pub fn episode_end_names() -> Vec<&'static str> {
    const NAMES: &[&str] = &[
        "episodes_ended",
        "end_pelvis_below_min_height",
        "end_non_finite_state",
        "end_fell_behind_command",
        "end_ran_ahead_of_command",
        "end_pelvis_tilted",
        "end_legs_pressed",
        "end_time_limit",
    ];
    debug_assert_eq!(NAMES.len(), TERMINATION_TERMS.len() + 2);
    NAMES.to_vec()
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A pelvis pitched 60 degrees (upright 0.5) fails against a 0.7 bound, with the
    /// tilt term; it does not without the bound, or upright.
    #[test]
    fn a_tilted_pelvis_ends_the_episode() {
        let half = 30f64.to_radians();
        let mut qpos = vec![0.0; 7];
        qpos[2] = 0.7;
        qpos[3..7].copy_from_slice(&[half.cos(), 0.0, half.sin(), 0.0]);
        assert!((pelvis_upright(&qpos) - 0.5).abs() < 1e-12);
        let fires = |min_pelvis_upright: f64, qpos: &[f64]| {
            let config = TaskConfig {
                min_pelvis_upright,
                ..TaskConfig::default()
            };
            failure(&TerminationInputs {
                config: &config,
                qpos,
                lag: 0.0,
                leg_press: 0.0,
            })
            .map(|k| TERMINATION_TERMS[k].name)
        };
        assert_eq!(fires(0.7, &qpos), Some("pelvis_tilted"));
        assert_eq!(fires(0.0, &qpos), None);
        let upright = [0.0, 0.0, 0.7, 1.0, 0.0, 0.0, 0.0];
        assert_eq!(fires(0.7, &upright), None);
    }

    /// Legs pressed deeper than `max_leg_press_m` end the episode; not at the bound, and
    /// not without one.
    #[test]
    fn pressed_legs_end_the_episode_past_the_bound() {
        let upright = [0.0, 0.0, 0.7, 1.0, 0.0, 0.0, 0.0];
        let fires = |max_leg_press_m: f64, leg_press: f64| {
            let config = TaskConfig {
                max_leg_press_m,
                ..TaskConfig::default()
            };
            failure(&TerminationInputs {
                config: &config,
                qpos: &upright,
                lag: 0.0,
                leg_press,
            })
            .map(|k| TERMINATION_TERMS[k].name)
        };
        assert_eq!(fires(0.003, 0.004), Some("legs_pressed"));
        assert_eq!(fires(0.003, 0.003), None);
        assert_eq!(fires(0.0, 0.05), None);
    }

    #[test]
    fn episode_end_columns_name_the_terms_in_order() {
        let names = episode_end_names();
        assert_eq!(names.len(), TERMINATION_TERMS.len() + 2);
        assert_eq!(names[0], "episodes_ended");
        for (name, term) in names[1..].iter().zip(TERMINATION_TERMS) {
            assert_eq!(*name, format!("end_{}", term.name));
        }
        assert_eq!(names.last(), Some(&"end_time_limit"));
    }

    #[test]
    fn shares_divide_by_every_ended_episode() {
        let mut ends = EpisodeEnds::new();
        assert!(ends.shares().iter().all(|&s| s == 0.0));
        ends.failures[0] = 3;
        ends.timeouts = 1;
        let s = ends.shares();
        assert_eq!(s[0], 4.0, "the count first");
        assert_eq!(s[1], 0.75);
        assert_eq!(*s.last().unwrap(), 0.25);
        assert_eq!(ends.total(), 4);
    }
}
