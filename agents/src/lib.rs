//! `chase-agents`: PPO in tch (libtorch, CPU) for chase.
//!
//! Planned contents (issue "Control-guided RL"): asymmetric actor-critic with ELU MLPs and
//! a state-independent log std; rollout storage with GAE and timeout bootstrapping; the
//! clipped-surrogate PPO update with an adaptive KL learning rate; the training runner with
//! checkpoints and exact resume; TorchScript export with metadata, and a `Policy` that
//! loads an exported file and checks it against the robot it will drive.
//!
//! Nothing is implemented yet; this crate only fixes its place in the dependency graph
//! (`chase-env` <- `chase-agents` <- `chase-autonomy`).
#![warn(missing_docs)]
