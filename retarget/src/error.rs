//! The error type of a library build (`continuation`, `assemble`, the human-step choice
//! and the work-folder plots); the loaders and the checker keep their own (`ClipError`,
//! `StrideError`, `CheckError`).
use std::path::PathBuf;

/// Errors of building a gait library.
#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    /// Reading or writing a file of the work folder failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A gait could not be serialized.
    #[error("{path}: {message}")]
    Format {
        /// File.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A plot of the work folder.
    #[error(transparent)]
    Plot(#[from] chase_env::plot::PlotError),
    /// A speed outside what a gait can be solved for.
    #[error("speed {0}: must be finite, > 0 for running and >= 0 for walking")]
    BadSpeed(f64),
    /// The human step is of another kind than the problem.
    #[error("the human step is a {step} step but the problem is {problem}: pass a step of the same kind (--gait)")]
    GaitKindMismatch {
        /// The step's kind.
        step: String,
        /// The problem's kind.
        problem: String,
    },
    /// No gait converged, so there is no library.
    #[error("no gait converged ({0} m/s): no library written")]
    NoGaitConverged(String),
    /// The clip has no human step for the requested speeds.
    #[error("no running step within {window} m/s of {speed} m/s")]
    NoHumanStep {
        /// The search window (m/s).
        window: f64,
        /// The fastest requested speed (m/s).
        speed: f64,
    },
}

impl RetargetError {
    /// `Io` for `path`, as a `map_err` closure.
    pub fn io(path: &std::path::Path) -> impl Fn(std::io::Error) -> RetargetError + '_ {
        move |source| RetargetError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
