//! The learner: PPO and what it needs, written against the [`chase_env::vec_env::VecEnv`]
//! trait alone (no module here imports the running task; `agents/tests/architecture.rs`
//! checks it). Split like rsl_rl: [`model`] (the asymmetric actor-critic, with [`normalizer`] for its inputs), [`storage`]
//! (rollouts and GAE with timeout bootstrapping), [`ppo`] (the algorithm: clipped
//! surrogate, clipped value loss, KL-adaptive learning rate, symmetry loss and
//! augmentation), [`adam`] (the optimizer with inspectable state), [`runner`] (collect,
//! GAE, update, log, with per-iteration random streams for an exact resume).
pub mod adam;
pub mod model;
pub mod normalizer;
pub mod ppo;
pub mod runner;
pub mod storage;
