//! Planar poses and commands.
use serde::{Deserialize, Serialize};

/// A planar pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
}

/// A velocity command in the body frame: forward, lateral (m/s) and yaw rate (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct BodyCommand {
    /// Forward velocity (m/s).
    pub vx: f64,
    /// Lateral velocity, left positive (m/s).
    pub vy: f64,
    /// Yaw rate (rad/s).
    pub wz: f64,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut x = (a + std::f64::consts::PI) % two_pi;
    if x <= 0.0 {
        x += two_pi;
    }
    x - std::f64::consts::PI
}

impl BodyCommand {
    /// The world-frame velocity (x_dot, y_dot, yaw_dot) at heading `yaw`.
    pub fn to_world(&self, yaw: f64) -> [f64; 3] {
        let (s, c) = yaw.sin_cos();
        [
            c * self.vx - s * self.vy,
            s * self.vx + c * self.vy,
            self.wz,
        ]
    }

    /// The body-frame command of a world-frame velocity at heading `yaw`.
    pub fn from_world(u: [f64; 3], yaw: f64) -> BodyCommand {
        let (s, c) = yaw.sin_cos();
        BodyCommand {
            vx: c * u[0] + s * u[1],
            vy: -s * u[0] + c * u[1],
            wz: u[2],
        }
    }
}

/// Body-frame velocity limits of the running policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityLimits {
    /// Forward range (m/s).
    pub vx: [f64; 2],
    /// Largest |lateral| velocity (m/s).
    pub vy: f64,
    /// Largest |yaw rate| (rad/s).
    pub wz: f64,
    /// The turning envelope: the largest centripetal acceleration `v |w_z|` (m/s^2) a turn
    /// may ask for, so that at forward speed `v` the yaw rate is held to
    /// `min(wz, turn_accel / v)`. 0: no envelope (the yaw-rate limit alone). A running
    /// policy's yaw-rate answer saturates near a fixed lateral acceleration (the headline
    /// one settles at 1.05-1.54 m/s^2 for a 0.75 rad/s command at 1.4-3.2 m/s), and a
    /// command past it is a turn the robot slips out of.
    #[serde(default)]
    pub turn_accel: f64,
}

impl Default for VelocityLimits {
    fn default() -> Self {
        VelocityLimits {
            vx: [-0.5, 3.5],
            vy: 0.75,
            wz: 1.5,
            turn_accel: 0.0,
        }
    }
}

impl VelocityLimits {
    /// The largest |yaw rate| at forward speed `speed` (m/s): `wz`, or with the turning
    /// envelope `min(wz, turn_accel / |speed|)`.
    pub fn wz_max(&self, speed: f64) -> f64 {
        if self.turn_accel > 0.0 {
            self.wz.min(self.turn_accel / speed.abs().max(1e-6))
        } else {
            self.wz
        }
    }

    /// Clamps a command into the limits, the yaw rate by the envelope at the command's own
    /// forward speed.
    pub fn saturate(&self, c: BodyCommand) -> BodyCommand {
        self.saturate_at(c, 0.0)
    }

    /// Clamps a command into the limits, the yaw rate by the envelope at the larger of the
    /// command's forward speed and `speed`, the speed the robot still has (a brake asks
    /// for a slow speed long before the robot runs it).
    pub fn saturate_at(&self, c: BodyCommand, speed: f64) -> BodyCommand {
        let vx = c.vx.clamp(self.vx[0], self.vx[1]);
        let wz = self.wz_max(vx.abs().max(speed.abs()));
        BodyCommand {
            vx,
            vy: c.vy.clamp(-self.vy, self.vy),
            wz: c.wz.clamp(-wz, wz),
        }
    }

    /// Why the limits are unusable, if they are: finite, `vx` ordered, `vy`, `wz` and
    /// `turn_accel` >= 0.
    pub fn check(&self) -> Result<(), String> {
        let all = [self.vx[0], self.vx[1], self.vy, self.wz, self.turn_accel];
        if !all.iter().all(|v| v.is_finite()) {
            return Err(format!("limits must be finite, got {self:?}"));
        }
        if self.vx[0] > self.vx[1] {
            return Err(format!(
                "vx = {:?}: the lower bound is above the upper",
                self.vx
            ));
        }
        if self.vy < 0.0 || self.wz < 0.0 || self.turn_accel < 0.0 {
            return Err(format!(
                "vy, wz and turn_accel must be >= 0, got {}, {}, {}",
                self.vy, self.wz, self.turn_accel
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_turning_envelope_holds_the_yaw_rate_to_the_centripetal_limit() {
        let lim = VelocityLimits {
            vx: [0.0, 3.5],
            vy: 0.75,
            wz: 0.75,
            turn_accel: 1.5,
        };
        let c = BodyCommand {
            vx: 3.0,
            vy: 0.2,
            wz: -0.75,
        };
        // 1.5 / 3.0 = 0.5 rad/s at 3 m/s; the full 0.75 below 2 m/s.
        assert!((lim.saturate(c).wz + 0.5).abs() < 1e-12);
        let slow = BodyCommand { vx: 1.5, ..c };
        assert_eq!(lim.saturate(slow).wz, -0.75);
        // A brake: the command asks for 0.5 m/s, the robot still runs 3 m/s.
        let brake = BodyCommand { vx: 0.5, ..c };
        assert!((lim.saturate_at(brake, 3.0).wz + 0.5).abs() < 1e-12);
        assert_eq!(lim.saturate(brake).wz, -0.75);
        let off = VelocityLimits {
            turn_accel: 0.0,
            ..lim
        };
        assert_eq!(off.saturate_at(c, 3.0).wz, -0.75);
        assert!(off.check().is_ok());
        assert!(VelocityLimits {
            turn_accel: -1.0,
            ..lim
        }
        .check()
        .is_err());
    }
}
