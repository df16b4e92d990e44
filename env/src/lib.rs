//! `chase-env`: the Unitree G1 in MuJoCo for chase.
//!
//! - [`config`]: typed TOML configs (robot, simulator options) that reject unknown keys;
//! - [`robot`]: the 21-DoF running G1 assembled from mjlab's MJCF (welded wrists and waist
//!   roll/pitch, armature, position-servo PD with effort limits, collision set), joint
//!   tables and the LAFAN-G1 column map;
//! - [`mirror`]: the left-right reflection;
//! - [`randomize`]: domain randomization of model parameters and pushes;
//! - [`batch`]: N environments stepped in parallel with rayon, deterministic per seed
//!   whatever the thread count;
//! - [`video`]: MP4 video and PNG filmstrip of a run (MuJoCo's renderer, ffmpeg).
#![warn(missing_docs)]

pub mod batch;
pub mod config;
pub mod mirror;
pub mod randomize;
pub mod robot;

pub use batch::{BatchConfig, BatchError, BatchedSim, EnvState};
pub use config::{ConfigError, RobotConfig, SelfCollision, SimOptions};
pub use mirror::Mirror;
pub use randomize::{DomainRandomization, RandomizationSample};
pub use robot::{Robot, RobotError, SceneExtras};
pub mod agreement;
pub mod bench;
pub mod bezier;
pub mod clearance;
pub mod gait;
pub mod plot;
pub mod provenance;
pub mod spatial;
pub mod standing;
pub mod symmetry;
pub mod synthetic_gait;
pub mod task;
pub mod vec_env;
pub mod video;
