//! Command replay: a share of training episodes hear commands recorded from the autonomy
//! stack on the obstacle courses (`task.replay`), so that the policy trains on what it
//! will be sent there: brakes for a wall inside a saturated turn, sidesteps that flip
//! twice a second, the filter's cuts of the forward command.
//!
//! A recording ([`CommandRecording`], JSON) holds sequences of body commands
//! `(vx, vy, wz)` sampled every `dt` seconds (`scripts/course_replay` writes one from its
//! course traces). A replay episode starts at a random sample of a random sequence and
//! at episode time `t` hears sample `start + floor(t / dt)`, each component clipped to
//! the task's command ranges, the forward one reached through `task.vx_rate_limit` like
//! every other command. When the sequence runs out the episode draws commands as the
//! other groups do.
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Recorded command sequences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandRecording {
    /// What the recording is (where its sequences came from).
    pub description: String,
    /// Sample period of every sequence (s).
    pub dt: f64,
    /// The sequences: `(vx, vy, wz)` per sample (m/s, m/s, rad/s, body frame).
    pub sequences: Vec<Vec<[f64; 3]>>,
}

/// A recording that could not be read or does not make sense.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file cannot be read.
    #[error("command recording {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not a recording, or out of range.
    #[error("command recording {path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong (with the line and column for JSON errors).
        message: String,
    },
}

impl CommandRecording {
    /// Reads and checks a recording.
    pub fn load(path: &Path) -> Result<CommandRecording, RecordingError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RecordingError::Io {
            path: shown.clone(),
            source,
        })?;
        let rec: CommandRecording =
            serde_json::from_str(&text).map_err(|e| RecordingError::Invalid {
                path: shown.clone(),
                message: e.to_string(),
            })?;
        rec.check().map_err(|message| RecordingError::Invalid {
            path: shown,
            message,
        })?;
        Ok(rec)
    }

    /// A positive finite `dt`, at least one sequence, no empty sequence, every sample
    /// finite.
    pub fn check(&self) -> Result<(), String> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(format!("dt must be finite and > 0 s, got {}", self.dt));
        }
        if self.sequences.is_empty() {
            return Err("no sequences".into());
        }
        for (k, s) in self.sequences.iter().enumerate() {
            if s.is_empty() {
                return Err(format!("sequence {k} is empty"));
            }
            if let Some(j) = s.iter().position(|c| c.iter().any(|x| !x.is_finite())) {
                return Err(format!("sequence {k}, sample {j}: not finite"));
            }
        }
        Ok(())
    }

    /// The sample of sequence `sequence` heard `t` seconds after starting at `start`, or
    /// None once the sequence has run out.
    pub fn at(&self, sequence: usize, start: usize, t: f64) -> Option<[f64; 3]> {
        let k = start + (t / self.dt + 1e-9).floor().max(0.0) as usize;
        self.sequences.get(sequence)?.get(k).copied()
    }
}

/// Where a replay episode is in its recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayState {
    /// The sequence.
    pub sequence: usize,
    /// Its sample at the episode's start.
    pub start: usize,
}
