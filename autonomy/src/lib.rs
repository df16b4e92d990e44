//! `chase-autonomy`: the autonomy layer for chase.
//!
//! Planned contents (issue "Autonomy layer"): a velocity-command interface (vx, vy, yaw
//! rate in the body frame), heading and lateral-position P control with noisy 10 Hz
//! odometry, a simulated Mid-360-like lidar (`mj_multiRay`, already exposed by
//! `mujoco_sys::Data::multi_ray`), a robot-centred occupancy map, the Poisson safety
//! function by red-black SOR, a CBF-constrained MPC solved with clarabel, and seeded
//! obstacle courses with their metrics.
//!
//! Nothing is implemented yet.
#![warn(missing_docs)]
