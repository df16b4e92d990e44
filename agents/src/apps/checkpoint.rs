//! A checkpoint written so that any interruption leaves either the previous checkpoint or
//! the new one, never a mix.
//!
//! The files ([`FILES`]) are first written under staged names (`<name>.next`) and fsynced.
//! `checkpoint.json` is then replaced atomically; it names every file with its FNV-1a hash,
//! and this write is the commit point. Only after it are the staged files renamed into place.
//! [`recover`] runs before a resume:
//! - it verifies every file against the record;
//! - it finishes the renames of a checkpoint that was committed but not yet in place;
//! - it refuses a torn checkpoint with an error that names the file.
use crate::error::TrainError;
use chase_env::provenance::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The files of a checkpoint, besides `checkpoint.json`.
pub const FILES: [&str; 3] = ["model.ot", "adam.ot", "env_state.json"];

/// Where a run stands, written last (`checkpoint.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointInfo {
    /// Iterations done.
    pub iteration: usize,
    /// Samples collected.
    pub samples: u64,
    /// Learning rate of the adaptive schedule.
    pub learning_rate: f64,
    /// (file, FNV-1a hash) of each file of the checkpoint (empty in checkpoints written
    /// before the record existed, which are then not verified).
    #[serde(default)]
    pub files: Vec<(String, String)>,
}

/// The staged name of a checkpoint file.
pub fn staged(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}.next"))
}

/// FNV-1a 64 of a file's bytes, hex.
pub fn file_hash(path: &Path) -> std::io::Result<String> {
    let bytes = std::fs::read(path)?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Ok(format!("{h:016x}"))
}

/// Commits the staged files of `out` (all of [`FILES`], already written under
/// [`staged`] names) as the checkpoint `info`.
pub fn commit(out: &Path, mut info: CheckpointInfo) -> Result<(), TrainError> {
    info.files.clear();
    for name in FILES {
        let p = staged(out, name);
        std::fs::File::open(&p)
            .and_then(|f| f.sync_all())
            .map_err(TrainError::io(&p))?;
        info.files
            .push((name.to_string(), file_hash(&p).map_err(TrainError::io(&p))?));
    }
    let path = out.join("checkpoint.json");
    let text = serde_json::to_string_pretty(&info).map_err(TrainError::format(&path))?;
    write_atomic(&path, text.as_bytes()).map_err(TrainError::io(&path))?;
    for name in FILES {
        let p = staged(out, name);
        std::fs::rename(&p, out.join(name)).map_err(TrainError::io(&p))?;
    }
    Ok(())
}

/// Reads `out`'s checkpoint and makes its files whole: each file either matches its hash
/// or is rolled forward from its staged copy. Any other state is an error naming the file.
pub fn recover(out: &Path) -> Result<CheckpointInfo, TrainError> {
    let path = out.join("checkpoint.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| TrainError::Refused(format!("--resume: {}: {e}", path.display())))?;
    let info: CheckpointInfo = serde_json::from_str(&text).map_err(TrainError::format(&path))?;
    for (name, hash) in &info.files {
        let p = out.join(name);
        if file_hash(&p).ok().as_deref() == Some(hash.as_str()) {
            continue;
        }
        let s = staged(out, name);
        if file_hash(&s).ok().as_deref() == Some(hash.as_str()) {
            std::fs::rename(&s, &p).map_err(TrainError::io(&s))?;
            continue;
        }
        return Err(TrainError::Refused(format!(
            "{}: does not match the hash {hash} that {} records for iteration {}: the checkpoint is torn",
            p.display(),
            path.display(),
            info.iteration
        )));
    }
    // Staged files of a checkpoint that was never committed.
    for name in FILES {
        let _ = std::fs::remove_file(staged(out, name));
    }
    Ok(info)
}
