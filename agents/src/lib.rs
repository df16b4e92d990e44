//! `chase-agents`: PPO in tch (libtorch, CPU) for chase.
//!
//! Split like rsl_rl: [`model`] (the asymmetric actor-critic), [`storage`] (rollouts and
//! GAE with timeout bootstrapping), [`ppo`] (the algorithm). To come (the RL issue): the
//! training runner with checkpoints and exact resume, TorchScript export with metadata,
//! and a `Policy` that loads an exported file and checks it against the robot.
#![warn(missing_docs)]

pub mod adam;
pub mod bench;
pub mod error;
pub mod eval;
pub mod export;
pub mod metrics;
pub mod model;
pub mod play;
pub mod ppo;
pub mod runner;
pub mod sim2sim;
pub mod storage;
pub mod train;

pub use error::TrainError;
pub use model::{ActorCritic, ActorCriticConfig};
pub use ppo::{Ppo, PpoConfig, UpdateStats};
pub use runner::{IterationStats, Runner};
pub use storage::RolloutStorage;
