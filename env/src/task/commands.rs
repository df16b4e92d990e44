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
use crate::task::config::TaskConfig;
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
}

/// Draws `(vx, vy, wz)` uniformly from the config's ranges, or, with probability
/// `zero_command_share` (drawn only when above 0, so configs without it draw what they
/// drew before), the zero command.
pub fn draw_velocity(cfg: &TaskConfig, rng: &mut impl Rng) -> [f64; 3] {
    if cfg.zero_command_share > 0.0 && rng.random_bool(cfg.zero_command_share) {
        return [0.0; 3];
    }
    [
        rng.random_range(cfg.vx[0]..cfg.vx[1]),
        rng.random_range(cfg.vy[0]..cfg.vy[1]),
        rng.random_range(cfg.wz[0]..cfg.wz[1]),
    ]
}

/// Draws a command and its group (`command_shares`: open loop, heading, heading +
/// lateral).
pub fn draw(cfg: &TaskConfig, rng: &mut impl Rng) -> CommandDraw {
    let command = draw_velocity(cfg, rng);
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
    }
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
