//! One module per verb of `chase`: each owns its clap `Args` and a `run` that turns the
//! flags into calls of the crates and prints what they return.
use std::path::Path;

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

/// Makes sure `--out` names a folder this process can write, before any work is done, so a
/// bad `--out` costs nothing: creates it (and its parents), then writes and removes a
/// probe file in it.
pub fn output_folder(out: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    if out.exists() && !out.is_dir() {
        anyhow::bail!("--out {}: exists and is not a folder", out.display());
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("--out {}: cannot create the folder", out.display()))?;
    let probe = out.join(format!(".chase-write-probe.{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("--out {}: cannot write into the folder", out.display()))?;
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
