//! The one error type of chase-agents: every fallible public function of the learner and
//! its applications returns it, each variant naming the file or key at fault.
use crate::export::PolicyError;
use crate::metrics::MetricsError;
use std::path::{Path, PathBuf};

/// Errors of training, evaluation, export and play.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad config file.
    #[error("config {path}: {message}")]
    Config {
        /// File.
        path: String,
        /// What is wrong (toml names line and key).
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A JSON file of a run (run.json, checkpoint.json, env_state.json) is malformed.
    #[error("{path}: {message}")]
    Format {
        /// File.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// libtorch failed on a file or tensor.
    #[error("{path}: {message}")]
    Torch {
        /// File (or what was being done).
        path: PathBuf,
        /// libtorch's message, first line only (no C++ trace).
        message: String,
    },
    /// The robot model.
    #[error(transparent)]
    Robot(#[from] chase_env::RobotError),
    /// A robot config file.
    #[error(transparent)]
    RobotConfig(#[from] chase_env::ConfigError),
    /// A gait library.
    #[error("{source} (build one with `chase retarget optimize` or `chase retarget kinematic`)")]
    Library {
        /// Cause.
        #[from]
        source: chase_env::gait::GaitError,
    },
    /// A policy file.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A saved task state that does not fit.
    #[error("{path}: {source}")]
    Task {
        /// File.
        path: PathBuf,
        /// Cause.
        source: chase_env::task::TaskError,
    },
    /// The metrics file.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    /// A chart.
    #[error(transparent)]
    Plot(#[from] chase_env::plot::PlotError),
    /// Training diverged: the run stopped before writing anything of this iteration, and
    /// the last checkpoint (if any) is intact.
    #[error("training diverged at iteration {iteration}: {what}; the last good checkpoint is {}", match kept { Some(k) => format!("iteration {k}, kept"), None => "none (none was written)".to_string() })]
    Diverged {
        /// The iteration that produced it.
        iteration: usize,
        /// What was not finite.
        what: String,
        /// The iteration of the checkpoint left in place.
        kept: Option<usize>,
    },
    /// Stopped on request (SIGINT): the curve and a checkpoint of the last iteration are
    /// written, and `--resume` continues from it bit for bit.
    #[error("interrupted: checkpoint of iteration {iteration} written; `chase train --resume {run}` continues from it")]
    Interrupted {
        /// The iteration checkpointed.
        iteration: usize,
        /// The run folder.
        run: String,
    },
    /// A video of a run (`--video`).
    #[error(transparent)]
    Video(#[from] chase_env::video::VideoError),
    /// A MuJoCo call (a scene lookup).
    #[error(transparent)]
    Mujoco(#[from] mujoco_sys::Error),
    /// A request the protocol refuses (with why).
    #[error("{0}")]
    Refused(String),
}

impl TrainError {
    /// `Io` for `path`, as a `map_err` closure.
    pub fn io(path: &Path) -> impl Fn(std::io::Error) -> TrainError + '_ {
        move |source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// `Format` for `path`, as a `map_err` closure.
    pub fn format<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> TrainError + '_ {
        move |e| TrainError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    /// `Torch` for `path`, as a `map_err` closure; keeps libtorch's first line.
    pub fn torch<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> TrainError + '_ {
        move |e| TrainError::Torch {
            path: path.to_path_buf(),
            message: first_line(&e.to_string()),
        }
    }
}

/// The first line of a libtorch message (the C++ stack trace after it is noise to a user).
pub fn first_line(message: &str) -> String {
    message.lines().next().unwrap_or("").trim_end().to_string()
}
