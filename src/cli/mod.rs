//! One module per verb of `chase`: each owns its clap `Args` and a `run` that turns the
//! flags into calls of the crates and prints what they return.
use std::path::{Path, PathBuf};

/// Default training config (`chase train`, `chase bench train`).
pub const TRAIN_CONFIG: &str = "configs/train/running_kinematic.toml";
/// Default gait library (`chase play`, `chase eval`).
pub const LIBRARY: &str = "cache/retarget/dynamic.json";
/// Default robot config.
pub const ROBOT: &str = "configs/robot/g1.toml";
/// Default autonomy stack config (`chase course`, the kinematic stand-in).
pub const STACK: &str = "configs/autonomy/stack.toml";
/// Default autonomy stack config of the G1 (`chase course --policy`).
pub const G1_STACK: &str = "configs/autonomy/g1.toml";
/// Default folder of sim-to-sim robot variants (`chase eval sim2sim`).
pub const SIM2SIM: &str = "configs/robot/sim2sim";

/// An input path typed on the command line, against the working directory
/// ([`chase_env::config::cli_path`]).
pub fn input(path: &Path) -> std::path::PathBuf {
    chase_env::config::cli_path(path, None)
}

/// An input flag with a default: against the working directory, the default falling back
/// to the repository root's file ([`chase_env::config::cli_path`]).
pub fn input_or_default(path: &Path, default: &str) -> std::path::PathBuf {
    chase_env::config::cli_path(path, Some(default))
}

/// Files that mark a folder as a training run's (`chase train` writes them).
pub const TRAINING_RUN_FILES: [&str; 3] = ["checkpoint.json", "model.ot", "env_state.json"];

/// Whether `a` and `b` name one file: the same absolute path once `.` and `..` are taken
/// out lexically, or (where both exist) the same canonical path, links resolved.
pub fn same_path(a: &Path, b: &Path) -> bool {
    fn lexical(p: &Path) -> Option<PathBuf> {
        let mut out = PathBuf::new();
        for c in std::path::absolute(p).ok()?.components() {
            match c {
                std::path::Component::CurDir => {}
                std::path::Component::ParentDir => {
                    out.pop();
                }
                c => out.push(c),
            }
        }
        Some(out)
    }
    lexical(a).is_some_and(|x| lexical(b) == Some(x))
        || a.canonicalize()
            .ok()
            .is_some_and(|x| b.canonicalize().ok() == Some(x))
}

/// Makes sure `--out` names a folder this process can make and write, before any work is
/// done, so a bad `--out` costs nothing and a refused command leaves nothing behind: `out`
/// is a folder that holds no training run ([`TRAINING_RUN_FILES`]), or its nearest
/// existing ancestor is a folder, and a probe file can be written there (and is removed
/// at once).
pub fn output_folder(out: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    if out.exists() && !out.is_dir() {
        anyhow::bail!("--out {}: exists and is not a folder", out.display());
    }
    // A training run's folder: its run.json is the run's config, which every other verb
    // would replace with its own record (and the run could no longer resume or export).
    if let Some(file) = TRAINING_RUN_FILES.iter().find(|f| out.join(f).exists()) {
        anyhow::bail!(
            "--out {}: holds a training run ({file}), whose run.json this would replace; write elsewhere",
            out.display()
        );
    }
    let absolute = std::path::absolute(out)
        .with_context(|| format!("--out {}: not a usable path", out.display()))?;
    let existing = absolute
        .ancestors()
        .find(|p| p.exists())
        .ok_or_else(|| anyhow::anyhow!("--out {}: no part of it exists", out.display()))?;
    if !existing.is_dir() {
        anyhow::bail!(
            "--out {}: {} is not a folder",
            out.display(),
            existing.display()
        );
    }
    let probe = existing.join(format!(".chase-write-probe.{}", std::process::id()));
    std::fs::write(&probe, b"").with_context(|| {
        format!(
            "--out {}: cannot write into {}",
            out.display(),
            existing.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

pub mod bench;
pub mod course;
pub mod eval;
pub mod export;
pub mod play;
pub mod retarget;
pub mod robot;
pub mod sim;
pub mod train;
