//! LAFAN1 clips retargeted to the G1: loading, the map to our 21 joints, and velocities.
//!
//! File format (`../shared/data/lafan1_g1/README.md`): headerless CSV at 30 fps, 36
//! columns: root position (3), root quaternion x, y, z, w (4), the 29 joints of the mjlab
//! G1 in its joint order. Our configuration is qpos = (position, quaternion w-first, the
//! 21 actuated joints); the welded joints' columns are dropped.
use chase_env::Robot;
use std::path::{Path, PathBuf};

/// Frames per second of the LAFAN-G1 clips.
pub const CLIP_FPS: f64 = 30.0;
/// Columns per row.
pub const CLIP_COLUMNS: usize = 36;

/// Errors of reading a clip.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    /// The file cannot be read.
    #[error("clip {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A malformed row.
    #[error("clip {path}, line {line}: {message}")]
    Row {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No rows.
    #[error("clip {path}: no frames")]
    Empty {
        /// File.
        path: PathBuf,
    },
    /// A frame range outside the clip.
    #[error("clip {path}: frames {first}..={last} outside 0..{len}")]
    Range {
        /// File.
        path: PathBuf,
        /// First frame asked for.
        first: usize,
        /// Last frame asked for.
        last: usize,
        /// Frames in the clip.
        len: usize,
    },
}

/// Where the clips are: an explicit folder, else `CHASE_LAFAN_DIR`, else
/// `../shared/data/lafan1_g1` next to the repository (if it exists).
pub fn clip_dir(explicit: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = explicit {
        return Some(p.to_path_buf());
    }
    if let Some(p) = std::env::var_os("CHASE_LAFAN_DIR") {
        return Some(PathBuf::from(p));
    }
    let default = chase_env::config::repo_root().join("../shared/data/lafan1_g1");
    default.is_dir().then_some(default)
}

/// A clip in our coordinates.
#[derive(Debug, Clone)]
pub struct Clip {
    /// Source file.
    pub path: PathBuf,
    /// Frames per second.
    pub fps: f64,
    /// Configurations (nq = 28 each: position, quaternion w-first, 21 joints).
    pub qpos: Vec<Vec<f64>>,
}

/// Parses one CSV row; `line` is 1-based for messages.
fn parse_row(path: &Path, line: usize, text: &str) -> Result<[f64; CLIP_COLUMNS], ClipError> {
    let bad = |message: String| ClipError::Row {
        path: path.to_path_buf(),
        line,
        message,
    };
    let fields: Vec<&str> = text.trim_end_matches(['\r', '\n']).split(',').collect();
    if fields.len() != CLIP_COLUMNS {
        return Err(bad(format!(
            "{} columns, expected {CLIP_COLUMNS}",
            fields.len()
        )));
    }
    let mut row = [0.0; CLIP_COLUMNS];
    for (c, f) in fields.iter().enumerate() {
        let v: f64 = f
            .trim()
            .parse()
            .map_err(|_| bad(format!("column {c}: {f:?} is not a number")))?;
        if !v.is_finite() {
            return Err(bad(format!("column {c}: {v} is not finite")));
        }
        row[c] = v;
    }
    let n = (row[3] * row[3] + row[4] * row[4] + row[5] * row[5] + row[6] * row[6]).sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(bad(format!("root quaternion has norm {n:.6}, expected 1")));
    }
    Ok(row)
}

impl Clip {
    /// Loads a clip and maps it to `robot`'s configuration.
    pub fn load(path: &Path, robot: &Robot) -> Result<Clip, ClipError> {
        let text = std::fs::read_to_string(path).map_err(|source| ClipError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let nq = robot.model.nq();
        let mut qpos = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let row = parse_row(path, i + 1, line)?;
            let mut q = vec![0.0; nq];
            q[..3].copy_from_slice(&row[..3]);
            // x, y, z, w -> w, x, y, z
            q[3] = row[6];
            q[4] = row[3];
            q[5] = row[4];
            q[6] = row[5];
            for (j, &col) in robot.source_columns.iter().enumerate() {
                q[robot.qpos_adr[j]] = row[7 + col];
            }
            qpos.push(q);
        }
        if qpos.is_empty() {
            return Err(ClipError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Clip {
            path: path.to_path_buf(),
            fps: CLIP_FPS,
            qpos,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.qpos.len()
    }

    /// Whether the clip has no frames.
    pub fn is_empty(&self) -> bool {
        self.qpos.is_empty()
    }

    /// Generalized velocities (nv per frame): central differences on the configuration
    /// manifold (`mj_differentiatePos`, one-sided at the ends), then a zero-phase [1 2 1]/4
    /// smoothing. Why that filter: at 30 fps a central difference already halves the
    /// bandwidth; the 3-tap binomial has its -3 dB point at fs/4 = 7.5 Hz, above the
    /// fourth harmonic of a 1.6 Hz running stride, and removes the frame-to-frame jitter of
    /// the retarget (the foot heights wobble by about a centimetre).
    pub fn velocities(&self, robot: &Robot) -> Vec<Vec<f64>> {
        let m = &robot.model;
        let nv = m.nv();
        let dt = 1.0 / self.fps;
        let n = self.len();
        let mut raw = vec![vec![0.0; nv]; n];
        for k in 0..n {
            let (a, b, h) = match (k.checked_sub(1), (k + 1 < n).then_some(k + 1)) {
                (Some(a), Some(b)) => (a, b, 2.0 * dt),
                (None, Some(b)) => (k, b, dt),
                (Some(a), None) => (a, k, dt),
                (None, None) => continue,
            };
            mujoco_sys::differentiate_pos(m, &mut raw[k], h, &self.qpos[a], &self.qpos[b]);
        }
        (0..n)
            .map(|k| {
                let a = &raw[k.saturating_sub(1)];
                let b = &raw[(k + 1).min(n - 1)];
                (0..nv)
                    .map(|i| 0.25 * a[i] + 0.5 * raw[k][i] + 0.25 * b[i])
                    .collect()
            })
            .collect()
    }

    /// Frames `first..=last` as a new clip.
    pub fn slice(&self, first: usize, last: usize) -> Result<Clip, ClipError> {
        if first > last || last >= self.len() {
            return Err(ClipError::Range {
                path: self.path.clone(),
                first,
                last,
                len: self.len(),
            });
        }
        Ok(Clip {
            path: self.path.clone(),
            fps: self.fps,
            qpos: self.qpos[first..=last].to_vec(),
        })
    }
}
