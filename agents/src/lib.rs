//! `chase-agents`: PPO in tch (libtorch, CPU or CUDA) for chase, as a learner and its
//! applications.
//!
//! - [`learner`]: the actor-critic, rollout storage and GAE, PPO, Adam and the runner,
//!   generic over any `VecEnv`;
//! - [`apps`]: training on the running task, export, play, the evaluation protocols and
//!   the training benchmark;
//! - [`error`]: the crate's one error type, [`TrainError`].
//!
//! The modules are also re-exported at the crate root (`chase_agents::ppo`,
//! `chase_agents::train`, ...).
#![warn(missing_docs)]

pub mod apps;
pub mod error;
pub mod learner;

pub use apps::{
    bench, checkpoint, course_g1, deploy, eval, export, metrics, play, policy_set, set_driver,
    sim2sim, startstop, train, validate,
};
pub use error::TrainError;
pub use learner::{adam, model, normalizer, ppo, runner, storage};
pub use model::{ActorCritic, ActorCriticConfig};
pub use ppo::{Ppo, PpoConfig, UpdateStats};
pub use runner::{IterationStats, Runner};
pub use storage::RolloutStorage;
