//! One module per verb of `chase`: each owns its clap `Args` and a `run` that turns the
//! flags into calls of the crates and prints what they return.
pub mod bench;
pub mod course;
pub mod eval;
pub mod export;
pub mod play;
pub mod retarget;
pub mod robot;
pub mod sim;
pub mod train;
