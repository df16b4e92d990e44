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
}

impl Default for VelocityLimits {
    fn default() -> Self {
        VelocityLimits {
            vx: [-0.5, 3.5],
            vy: 0.75,
            wz: 1.5,
        }
    }
}

impl VelocityLimits {
    /// Clamps a command into the limits.
    pub fn saturate(&self, c: BodyCommand) -> BodyCommand {
        BodyCommand {
            vx: c.vx.clamp(self.vx[0], self.vx[1]),
            vy: c.vy.clamp(-self.vy, self.vy),
            wz: c.wz.clamp(-self.wz, self.wz),
        }
    }
}
