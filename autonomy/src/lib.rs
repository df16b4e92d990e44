//! `chase-autonomy`: the autonomy layer of chase (paper section V-C).
//!
//! The stack, from sensing to command:
//! - [`lidar`]: `mj_multiRay` in a Mid-360-like pattern (or a 2-D ring), noisy,
//!   range-limited, the robot's own body excluded;
//! - [`map`]: a robot-centred occupancy grid with a confidence filter and hysteresis;
//! - [`poisson`]: the Poisson safety function h(x, y, yaw) per yaw slice, red-black SOR,
//!   warm-started, rayon over slices;
//! - [`mpc`]: a CBF-constrained MPC (clarabel QPs in an SQP loop, L1 slack so it never
//!   fails) and the closed-form real-time filter;
//! - [`control`]: heading and lateral-position P control on noisy, delayed odometry;
//! - [`command`]: the velocity-command interface every robot implements;
//! - [`course`]: obstacle courses (file format, generation, MuJoCo scene, the kinematic
//!   stand-in robot); [`course_robot`]: what a run needs from a robot (the stand-in and
//!   the policy-driven G1 implement it); [`runner`]: a full run with its metrics.
#![warn(missing_docs)]

pub mod bench;
pub mod command;
pub mod control;
pub mod course;
pub mod course_robot;
pub mod drive;
pub mod geometry;
pub mod lidar;
pub mod map;
pub mod mpc;
pub mod poisson;
pub mod replay;
pub mod report;
pub mod runner;
pub mod stack;
pub mod stack_ranges;
