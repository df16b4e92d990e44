//! The velocity-command interface: anything that takes body-frame (vx, vy, yaw rate) and
//! reports its pose. The kinematic stand-in implements it here; the policy-driven G1
//! implements it when a velocity-tracking policy exists.
use crate::geometry::{BodyCommand, Pose2};

/// A robot driven by body-frame velocity commands.
pub trait VelocityDriven {
    /// Sets the command; it holds until the next call.
    fn command(&mut self, cmd: BodyCommand);
    /// Advances the robot by `dt` seconds.
    fn advance(&mut self, dt: f64);
    /// True planar pose.
    fn pose(&self) -> Pose2;
    /// True body-frame velocity.
    fn velocity(&self) -> BodyCommand;
    /// Simulated time (s).
    fn time(&self) -> f64;
}
