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
    /// The slowest forward speed the robot follows now (m/s): a forward command below it
    /// is heard as this. A policy set's running policy trained on 1.1-3.7 m/s hears a brake
    /// to a stop as 1.1 m/s until the set hands the robot to its walking policy
    /// (`switch.down`, its gates and holds), so braking does not slow it below this
    /// meanwhile. 0 (the default): it follows any forward command within the limits.
    fn forward_floor(&self) -> f64 {
        0.0
    }
}
