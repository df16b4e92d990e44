//! Sim-to-sim: the learning-target protocol ([`running_target`]) on the training robot and
//! on each robot-config variant in a folder (`configs/robot/sim2sim/`: finer timestep,
//! RK4, elliptic cones, CG, capsule feet), one row per physics.
use crate::eval::{running_target, RunningTargetResult};
use crate::train::TrainError;
use chase_env::config::RobotConfig;
use chase_env::provenance::RunRecord;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The label of the first row, the robot the policy trained on.
pub const TRAINING_LABEL: &str = "training (g1.toml)";

/// One physics of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Sim2simRow {
    /// Label: [`TRAINING_LABEL`] or the variant's file stem.
    pub physics: String,
    /// Robot config.
    pub config: PathBuf,
    /// Its physics timestep (s).
    pub timestep: f64,
    /// The learning-target protocol on it.
    pub result: RunningTargetResult,
}

/// The configs of the sweep: the training robot ([`RobotConfig::default_path`], labelled
/// [`TRAINING_LABEL`]) first, then every `*.toml` in `dir` by path, labelled by file stem.
pub fn variants(dir: &Path) -> Result<Vec<(String, PathBuf)>, TrainError> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(TrainError::io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|x| x.to_str()) == Some("toml"))
        .collect();
    found.sort();
    if found.is_empty() {
        return Err(TrainError::Refused(format!(
            "--variants {}: holds no robot config (*.toml)",
            dir.display()
        )));
    }
    // Every variant is read and checked before the first row runs, so a bad one costs
    // nothing.
    for p in &found {
        RobotConfig::load(p).map_err(|e| TrainError::Refused(format!("variant {e}")))?;
    }
    Ok(
        std::iter::once((TRAINING_LABEL.to_string(), RobotConfig::default_path()))
            .chain(found.into_iter().map(|p| {
                let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("?");
                (name.to_string(), p)
            }))
            .collect(),
    )
}

/// Runs [`running_target`] (same policy, library, speed, robots, seconds, threads and
/// seed) on each `(label, robot config)` of `configs` in order; `on_row` sees each row
/// as it finishes.
#[allow(clippy::too_many_arguments)]
pub fn sim2sim(
    policy_path: &Path,
    library: &Path,
    configs: &[(String, PathBuf)],
    speed: f64,
    envs: usize,
    seconds: f64,
    threads: usize,
    seed: u64,
    mut on_row: impl FnMut(&Sim2simRow),
) -> Result<Vec<Sim2simRow>, TrainError> {
    // Every physics is checked against the policy (its control step a whole number of
    // physics steps) before the first row runs.
    for (_, c) in configs {
        let robot = chase_env::Robot::from_config_file(c)?;
        let policy = crate::export::Policy::load(policy_path, &robot)?;
        crate::eval::policy_decimation(&policy, &robot, c)?;
    }
    let mut rows = Vec::with_capacity(configs.len());
    for (name, c) in configs {
        let timestep = RobotConfig::load(c)?.sim.timestep;
        let result = running_target(policy_path, library, c, speed, envs, seconds, threads, seed)?;
        let row = Sim2simRow {
            physics: name.clone(),
            config: c.clone(),
            timestep,
            result,
        };
        on_row(&row);
        rows.push(row);
    }
    Ok(rows)
}

/// Writes `sim2sim.json` (the rows with `run`, the provenance record) and `sim2sim.svg`
/// (per physics, the mean forward speed of the robots still up over time) to `out`.
pub fn write_sim2sim(
    rows: &[Sim2simRow],
    run: &RunRecord,
    speed: f64,
    out: &Path,
) -> Result<(), TrainError> {
    std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
    let path = out.join("sim2sim.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({"run": run, "rows": rows}))
        .map_err(TrainError::format(&path))?;
    chase_env::provenance::write_atomic(&path, json.as_bytes()).map_err(TrainError::io(&path))?;
    let points: Vec<Vec<(f64, f64)>> = rows
        .iter()
        .map(|r| {
            r.result
                .trace
                .iter()
                .filter(|s| s.2 > 0)
                .map(|s| (s.0, s.1))
                .collect()
        })
        .collect();
    let series: Vec<chase_env::plot::Series> = rows
        .iter()
        .zip(points)
        .map(|(r, points)| chase_env::plot::Series {
            label: &r.physics,
            points,
        })
        .collect();
    chase_env::plot::line_chart(
        &out.join("sim2sim.svg"),
        &format!("sim-to-sim at {speed} m/s: mean forward speed of the robots up"),
        "time (s)",
        "forward speed (m/s)",
        &series,
    )?;
    Ok(())
}
