//! Velocity commands of the running task (paper section IV-C): drawn at reset from the
//! config's ranges into one of three groups, resampled on a timer, and shaped each step by
//! the group's P control.
//!
//! - open loop: `(vx, vy, wz)` held until the next resample;
//! - heading P control: the goal's yaw rate is `clip(-yaw, wz range)` (heading 0 held);
//! - heading plus lateral-position P(D) control: also `vy = clip(kp (y* - y) - kd dy)` toward
//!   a target line `y*`, with `kp`, `kd`, `y*` drawn per episode.
//!
//! With `vx_rate_limit` the forward speed is slewed toward each new draw at that rate
//! ([`slew`]) instead of stepped.
use crate::task::config::{TaskConfig, Weave};
use crate::task::state::WeaveState;
use rand::Rng;

/// A command drawn at reset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandDraw {
    /// (vx, vy, yaw rate).
    pub command: [f64; 3],
    /// The heading P control group (or the lateral one, which includes it).
    pub heading_control: bool,
    /// (target y, kp, kd) of the lateral-position P(D) group.
    pub lateral: Option<(f64, f64, f64)>,
    /// The weave group's first target and switch ([`Weave`]).
    pub weave: Option<WeaveState>,
}

/// Draws `(vx, vy, wz)` uniformly from the config's ranges, or, with probability
/// `zero_command_share` (drawn only when above 0, so configs without it draw what they
/// drew before), the zero command, or with `sidestep`'s share a sidestep
/// ([`crate::task::config::Sidestep`]; drawn only when configured).
pub fn draw_velocity(cfg: &TaskConfig, rng: &mut impl Rng) -> [f64; 3] {
    if cfg.zero_command_share > 0.0 && rng.random_bool(cfg.zero_command_share) {
        return [0.0; 3];
    }
    if let Some(s) = &cfg.sidestep {
        if rng.random_bool(s.share) {
            let vx = uniform(rng, [cfg.vx[0], (cfg.vx[0] + s.vx_span).min(cfg.vx[1])]);
            let vy = if rng.random_bool(0.5) {
                uniform(rng, [s.vy_min, cfg.vy[1]])
            } else {
                -uniform(rng, [s.vy_min, -cfg.vy[0]])
            };
            return [vx, vy, uniform(rng, cfg.wz)];
        }
    }
    [
        rng.random_range(cfg.vx[0]..cfg.vx[1]),
        rng.random_range(cfg.vy[0]..cfg.vy[1]),
        rng.random_range(cfg.wz[0]..cfg.wz[1]),
    ]
}

/// Draws a command and its group: with `weave` configured, the weave group with its share
/// (drawn first, so configs without it draw what they drew before), else by
/// `command_shares` (open loop, heading, heading + lateral).
pub fn draw(cfg: &TaskConfig, rng: &mut impl Rng) -> CommandDraw {
    let command = draw_velocity(cfg, rng);
    if let Some(w) = &cfg.weave {
        if rng.random_bool(w.share) {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            return CommandDraw {
                command,
                heading_control: false,
                lateral: None,
                weave: Some(weave_switch(w, side, 0.0, rng)),
            };
        }
    }
    let group: f64 = rng.random();
    let heading_control = group >= cfg.command_shares[0];
    let lateral = (group >= cfg.command_shares[0] + cfg.command_shares[1]).then(|| {
        (
            rng.random_range(cfg.lateral_target[0]..cfg.lateral_target[1]),
            rng.random_range(cfg.lateral_kp[0]..cfg.lateral_kp[1]),
            rng.random_range(cfg.lateral_kd[0]..cfg.lateral_kd[1]),
        )
    });
    CommandDraw {
        command,
        heading_control,
        lateral,
        weave: None,
    }
}

fn uniform(rng: &mut impl Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// A new weave target on the side `side` (+1 or -1), `|y*|` from `offset_m`, and the
/// switch after it, `switch_s` past `t_now`.
pub fn weave_switch(w: &Weave, side: f64, t_now: f64, rng: &mut impl Rng) -> WeaveState {
    WeaveState {
        target_y: side * uniform(rng, w.offset_m),
        next_switch: t_now + uniform(rng, w.switch_s),
    }
}

/// The weave group's (vy, yaw rate) at world y `y` and heading `yaw`, forward command
/// `vx`: pure pursuit of the line `target_y`, clipped to the task's ranges.
pub fn weave_command(
    cfg: &TaskConfig,
    w: &Weave,
    target_y: f64,
    y: f64,
    yaw: f64,
    vx: f64,
) -> [f64; 2] {
    let bearing = (target_y - y).atan2(w.lookahead_m);
    let rel = (bearing - yaw + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    [
        (vx * rel.sin()).clamp(cfg.vy[0], cfg.vy[1]),
        (w.heading_gain * rel).clamp(cfg.wz[0], cfg.wz[1]),
    ]
}

/// One step of a slew-rate limited command: `x + clip(target - x, -max_step, max_step)`
/// (exactly `target` once within reach).
pub fn slew(x: f64, target: f64, max_step: f64) -> f64 {
    x + (target - x).clamp(-max_step, max_step)
}

/// Seconds until the next resample, uniform in `resample_s`.
pub fn resample_delay(cfg: &TaskConfig, rng: &mut impl Rng) -> f64 {
    rng.random_range(cfg.resample_s[0]..cfg.resample_s[1])
}

/// The yaw rate the goal term tracks: the heading P control's `clip(-yaw)` in its groups,
/// else the commanded one.
pub fn yaw_rate_command(cfg: &TaskConfig, heading_control: bool, yaw: f64, command: f64) -> f64 {
    if heading_control {
        (-yaw).clamp(cfg.wz[0], cfg.wz[1])
    } else {
        command
    }
}

/// The lateral-position P(D) group's lateral velocity command from the base's world
/// position `y` and velocity `dy`.
pub fn lateral_velocity(
    cfg: &TaskConfig,
    (target, kp, kd): (f64, f64, f64),
    y: f64,
    dy: f64,
) -> f64 {
    (kp * (target - y) - kd * dy).clamp(cfg.vy[0], cfg.vy[1])
}
