//! What every run records beside its results: command, config, seed, git commit and
//! library versions, so any figure can be traced back and reproduced.
use serde::Serialize;
use std::path::Path;
use std::process::Command;

/// The record written as `run.json` in a run folder.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    /// The command line.
    pub command: Vec<String>,
    /// Seed of the run.
    pub seed: u64,
    /// `git rev-parse HEAD` of the repository, or "unknown".
    pub git_commit: String,
    /// Whether the work tree had uncommitted changes.
    pub git_dirty: bool,
    /// chase version.
    pub chase_version: &'static str,
    /// Loaded MuJoCo library version.
    pub mujoco_version: String,
    /// The pinned native packages `scripts/setup` installed (MuJoCo, the torch wheel that
    /// provides libtorch, the CUDA stubs), from `.deps/py/.stamp`; tch is pinned in Cargo.
    pub native_packages: String,
    /// Seconds since the Unix epoch when the run started.
    pub started_unix: u64,
    /// The run's configuration, as JSON.
    pub config: serde_json::Value,
}

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(crate::config::repo_root())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

impl RunRecord {
    /// A record of the current process with `config`.
    pub fn new(seed: u64, config: serde_json::Value) -> RunRecord {
        RunRecord {
            command: std::env::args().collect(),
            seed,
            git_commit: git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into()),
            git_dirty: git(&["status", "--porcelain", "--untracked-files=no"])
                .map(|s| !s.is_empty())
                .unwrap_or(false),
            chase_version: env!("CARGO_PKG_VERSION"),
            mujoco_version: mujoco_sys::version_string(),
            native_packages: std::fs::read_to_string(
                crate::config::repo_root().join(".deps/py/.stamp"),
            )
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| "unknown (no .deps/py/.stamp)".into()),
            started_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
            config,
        }
    }

    /// Writes `run.json` into `dir` (atomically).
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        write_atomic(&dir.join("run.json"), text.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader never sees
/// a half-written file and an interrupted write leaves the old file intact. The temporary
/// name is unique to the process and the call (two writers never share it), the data is
/// fsynced before the rename, the temporary is removed when anything fails, and only a
/// regular file (or nothing) at `path` is replaced: a device, FIFO, socket or directory
/// there is an error, not something to rename over.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{} exists and is not a regular file", path.display()),
            ));
        }
        _ => {}
    }
    // Every error names the path it is about (an io::Error alone names none).
    fn about(p: &Path) -> impl Fn(std::io::Error) -> std::io::Error + '_ {
        move |e| std::io::Error::new(e.kind(), format!("{}: {e}", p.display()))
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(about(parent))?;
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(about(path))
}

/// The first non-finite number of `value` (as its dotted key and the value), if any: JSON
/// would write it as `null`, and a record holding it could not be read back. Checked
/// through TOML, which keeps NaN and infinities; a value TOML cannot hold is not checked.
pub fn first_non_finite<T: Serialize>(value: &T) -> Option<(String, f64)> {
    fn walk(v: &toml::Value, key: &str) -> Option<(String, f64)> {
        match v {
            toml::Value::Float(x) if !x.is_finite() => Some((key.to_string(), *x)),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk(x, &format!("{key}[{i}]"))),
            toml::Value::Table(t) => t.iter().find_map(|(k, x)| {
                let key = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}.{k}")
                };
                walk(x, &key)
            }),
            _ => None,
        }
    }
    walk(&toml::Value::try_from(value).ok()?, "")
}
