//! What a course run needs from a robot beyond the velocity-command interface: its lidar
//! scan, contacts with and distance to the obstacles, whether it fell, its leg clearance,
//! and its video. The kinematic stand-in ([`crate::course::KinematicRobot`]) and the
//! policy-driven G1 (`chase_agents::course_g1`) implement it, and
//! [`crate::runner::run_course_on`] runs either through the same stack.
use crate::command::VelocityDriven;
use crate::lidar::Lidar;
use chase_env::video::{VideoConfig, VideoError, VideoSummary};
use mujoco_sys::Marker;

/// A robot on a course.
pub trait CourseRobot: VelocityDriven {
    /// Casts one frame of `lidar` from the robot's sensor (the robot's own geoms excluded),
    /// writing the world points of the hits into `out`.
    fn scan(&mut self, lidar: &mut Lidar, rng: &mut rand_pcg::Pcg64Mcg, out: &mut Vec<[f64; 3]>);
    /// MuJoCo contacts between any robot geom and any obstacle now.
    fn obstacle_contacts(&self) -> usize;
    /// Smallest true distance between the robot and any obstacle (m), searched up to
    /// `within`.
    fn clearance(&mut self, within: f64) -> f64;
    /// The robot is down (a legged robot's pelvis below its fall height); the stand-in
    /// never falls.
    fn fallen(&self) -> bool {
        false
    }
    /// Smallest signed distance between the two legs so far (m); `None` for a robot
    /// without legs.
    fn leg_clearance(&self) -> Option<f64> {
        None
    }
    /// Starts a video of the run at `path` (MP4) with a PNG filmstrip beside it.
    fn start_video(&mut self, path: &std::path::Path, cfg: &VideoConfig) -> Result<(), VideoError>;
    /// Renders a frame if a video is running and one is due, with `markers` drawn.
    fn capture(&mut self, markers: &[Marker]) -> Result<(), VideoError>;
    /// Closes the video, if one is running.
    fn finish_video(&mut self) -> Result<Option<VideoSummary>, VideoError>;
}
