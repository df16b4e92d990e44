//! A training run's `metrics.csv`: one row per iteration, the iteration statistics then one
//! column per reward term of the task's declared table, so a term added to the table gets
//! its column, its plot line and its resume handling with no other change.
//!
//! On a resume the rows past the checkpoint are dropped (those iterations run again), and a
//! file written by an older version (other columns) is rewritten under the current header
//! by column name: a column the old file lacks is left empty on its rows, and an old
//! column the current header lacks is kept at the end (nothing already logged is lost).
use crate::runner::IterationStats;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The iteration-statistics columns, before the reward terms.
pub const STAT_COLUMNS: &[&str] = &[
    "iteration",
    "samples",
    "mean_reward",
    "episode_return",
    "episode_length_s",
    "collect_sps",
    "learn_sps",
    "surrogate",
    "value_loss",
    "entropy",
    "kl",
    "learning_rate",
];

/// Errors of the metrics file.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// An open `metrics.csv`, appending.
pub struct MetricsCsv {
    path: PathBuf,
    file: std::fs::File,
    /// Reward-term columns, in order.
    reward_columns: Vec<String>,
    /// Old columns kept at the end (empty on new rows).
    legacy: usize,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> MetricsError + '_ {
    move |source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl MetricsCsv {
    /// Creates `path` with the header of `reward_columns`.
    pub fn create(path: &Path, reward_columns: &[&str]) -> Result<MetricsCsv, MetricsError> {
        let header = header_of(reward_columns, &[]);
        let mut file = std::fs::File::create(path).map_err(io(path))?;
        file.write_all(header.as_bytes()).map_err(io(path))?;
        Ok(MetricsCsv {
            path: path.to_path_buf(),
            file,
            reward_columns: reward_columns.iter().map(|s| s.to_string()).collect(),
            legacy: 0,
        })
    }

    /// Opens `path` to continue a run at `iteration`: rows of iterations `>= iteration`
    /// are dropped, and a file with other columns is rewritten by column name (see the
    /// module docs).
    pub fn resume(
        path: &Path,
        reward_columns: &[&str],
        iteration: usize,
    ) -> Result<MetricsCsv, MetricsError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut lines = text.lines();
        let old: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let mut current: Vec<&str> = STAT_COLUMNS.to_vec();
        current.extend(reward_columns);
        let legacy: Vec<&str> = old
            .iter()
            .copied()
            .filter(|c| !c.is_empty() && !current.contains(c))
            .collect();
        let mut all = current.clone();
        all.extend(&legacy);
        let source: Vec<Option<usize>> = all
            .iter()
            .map(|c| old.iter().position(|o| o == c))
            .collect();
        let mut fixed = header_of(reward_columns, &legacy);
        for line in lines {
            let cells: Vec<&str> = line.split(',').collect();
            let kept = cells
                .first()
                .and_then(|x| x.parse::<usize>().ok())
                .is_some_and(|k| k < iteration);
            if !kept {
                continue;
            }
            let row: Vec<&str> = source
                .iter()
                .map(|s| s.and_then(|k| cells.get(k).copied()).unwrap_or(""))
                .collect();
            fixed.push_str(&row.join(","));
            fixed.push('\n');
        }
        if fixed != text {
            chase_env::provenance::write_atomic(path, fixed.as_bytes()).map_err(io(path))?;
        }
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io(path))?;
        Ok(MetricsCsv {
            path: path.to_path_buf(),
            file,
            reward_columns: reward_columns.iter().map(|s| s.to_string()).collect(),
            legacy: legacy.len(),
        })
    }

    /// Appends the row of one iteration: its statistics, episode length in seconds with the
    /// policy step `dt`, and the reward terms (one per reward column).
    pub fn append(
        &mut self,
        s: &IterationStats,
        dt: f64,
        reward_terms: &[f64],
    ) -> Result<(), MetricsError> {
        assert_eq!(
            reward_terms.len(),
            self.reward_columns.len(),
            "one value per reward column"
        );
        let u = &s.update;
        let mut row = format!(
            "{},{},{:.6},{:.6},{:.4},{:.1},{:.1},{:.6},{:.6},{:.5},{:.6},{:.3e}",
            s.iteration,
            s.samples,
            s.mean_reward,
            s.mean_episode_return,
            s.mean_episode_length * dt,
            s.collect_sps,
            s.learn_sps,
            u.surrogate,
            u.value,
            u.entropy,
            u.kl,
            u.learning_rate,
        );
        for x in reward_terms {
            row.push_str(&format!(",{x:.4}"));
        }
        row.push_str(&",".repeat(self.legacy));
        row.push('\n');
        self.file.write_all(row.as_bytes()).map_err(io(&self.path))
    }
}

fn header_of(reward_columns: &[&str], legacy: &[&str]) -> String {
    let mut cols: Vec<&str> = STAT_COLUMNS.to_vec();
    cols.extend(reward_columns);
    cols.extend(legacy);
    cols.join(",") + "\n"
}

/// A parsed `metrics.csv`: the header and the numeric rows (an empty or unparsable cell is
/// NaN).
pub struct MetricsTable {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<f64>>,
}

impl MetricsTable {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<MetricsTable, MetricsError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut lines = text.lines();
        let columns = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Ok(MetricsTable { columns, rows })
    }

    /// The points (x column, y column) of the rows where both are finite.
    pub fn series(&self, x: &str, y: &str) -> Vec<(f64, f64)> {
        let (Some(i), Some(j)) = (
            self.columns.iter().position(|c| c == x),
            self.columns.iter().position(|c| c == y),
        ) else {
            return vec![];
        };
        self.rows
            .iter()
            .filter_map(|r| Some((*r.get(i)?, *r.get(j)?)))
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .collect()
    }
}
