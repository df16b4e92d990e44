//! The applications of the learner to the running task: [`train`] (`chase train`, with
//! checkpoints and exact resume; [`metrics`] is its CSV), [`export`] (self-describing
//! TorchScript and the `Policy` that loads it), [`play`] (`chase export` / `chase play`),
//! [`eval`] (the Table I, Fig. 3 and learning-target protocols), [`sim2sim`] (the
//! learning-target protocol across physics setups) and [`bench`](mod@bench) (`chase bench train`).
pub mod bench;
pub mod checkpoint;
pub mod course_g1;
pub mod deploy;
pub mod eval;
pub mod export;
pub mod metrics;
pub mod play;
pub mod policy_set;
pub mod set_driver;
pub mod sim2sim;
pub mod startstop;
pub mod train;
pub mod validate;
