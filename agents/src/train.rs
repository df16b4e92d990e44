//! `chase train`: PPO on the running task, with progress, metrics and checkpoints.
use crate::runner::{IterationStats, Runner};
use crate::{ActorCriticConfig, Ppo, PpoConfig};
use chase_env::gait::GaitLibrary;
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::task::{RunningTask, TaskConfig};
use chase_env::vec_env::VecEnv;
use chase_env::{DomainRandomization, Robot};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A training run's settings (TOML; unknown keys are errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Gait library (JSON, from `chase retarget kinematic` or the optimizer).
    pub library: PathBuf,
    /// Environments.
    pub num_envs: usize,
    /// Steps per environment per iteration.
    pub steps_per_env: usize,
    /// Iterations.
    pub iterations: usize,
    /// Checkpoint every this many iterations.
    pub checkpoint_every: usize,
    /// Worker threads for the environments.
    pub threads: usize,
    /// Seed.
    pub seed: u64,
    /// Domain randomization on.
    pub randomize: bool,
    /// The task.
    pub task: TaskConfig,
    /// Networks.
    pub network: ActorCriticConfig,
    /// PPO.
    pub ppo: PpoConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            library: "cache/retarget/kinematic-retarget.json".into(),
            num_envs: 256,
            steps_per_env: 24,
            iterations: 1000,
            checkpoint_every: 50,
            threads: 2,
            seed: 1,
            randomize: true,
            task: TaskConfig::default(),
            network: ActorCriticConfig::default(),
            ppo: PpoConfig::default(),
        }
    }
}

/// Errors of a training run.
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
    /// Something else, with context.
    #[error("{0}")]
    Other(String),
}

impl TrainConfig {
    /// Reads a config file.
    pub fn load(path: &Path) -> Result<TrainConfig, TrainError> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::Config {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let c: TrainConfig = toml::from_str(&text).map_err(|e| TrainError::Config {
            path: path.display().to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        if c.num_envs == 0 || c.steps_per_env == 0 || c.threads == 0 {
            return Err(TrainError::Config {
                path: path.display().to_string(),
                message: "num_envs, steps_per_env and threads must be >= 1".into(),
            });
        }
        Ok(c)
    }
}

fn csv_header() -> &'static str {
    "iteration,samples,mean_reward,episode_return,episode_length_s,collect_sps,learn_sps,surrogate,value_loss,entropy,kl,learning_rate,clf_tracking,clf_decay,goal_velocity,goal_yaw_rate,contact_position,contact_velocity,regularization\n"
}

/// Trains; writes `metrics.csv`, `learning_curve.svg`, checkpoints and `run.json` to `out`.
pub fn train(
    cfg: &TrainConfig,
    out: &Path,
    progress: impl Fn(&str),
) -> Result<Vec<IterationStats>, TrainError> {
    let other = |e: &dyn std::fmt::Display| TrainError::Other(e.to_string());
    std::fs::create_dir_all(out).map_err(|e| other(&e))?;
    RunRecord::new(cfg.seed, serde_json::to_value(cfg).map_err(|e| other(&e))?)
        .write(out)
        .map_err(|e| other(&e))?;
    tch::manual_seed(cfg.seed as i64);
    let robot = Arc::new(Robot::load_default().map_err(|e| other(&e))?);
    let lib_path = chase_env::config::resolve(&cfg.library);
    let library = GaitLibrary::load(&lib_path, &robot).map_err(|e| {
        TrainError::Other(format!("{e} (build one with `chase retarget kinematic`)"))
    })?;
    let dr = cfg.randomize.then(DomainRandomization::default);
    let mut env = RunningTask::new(
        robot,
        library,
        cfg.task.clone(),
        cfg.num_envs,
        cfg.threads,
        cfg.seed,
        dr,
    );
    let mut ppo = Ppo::new(
        env.obs_dim() as i64,
        env.critic_obs_dim() as i64,
        env.act_dim() as i64,
        &cfg.network,
        cfg.ppo.clone(),
    );
    let mut runner = Runner::new(&mut env, cfg.steps_per_env);
    let mut csv = std::fs::File::create(out.join("metrics.csv")).map_err(|e| other(&e))?;
    csv.write_all(csv_header().as_bytes())
        .map_err(|e| other(&e))?;
    let dt = env.dt();
    let started = std::time::Instant::now();
    let mut all = vec![];
    for it in 0..cfg.iterations {
        let s = runner.iterate(&mut env, &mut ppo);
        let terms = env.reward_terms();
        let u = s.update;
        writeln!(
            csv,
            "{},{},{:.6},{:.6},{:.4},{:.1},{:.1},{:.6},{:.6},{:.5},{:.6},{:.3e},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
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
            terms[0],
            terms[1],
            terms[2],
            terms[3],
            terms[4],
            terms[5],
            terms[6]
        )
        .map_err(|e| other(&e))?;
        let el = started.elapsed().as_secs_f64();
        let eta = el / (it + 1) as f64 * (cfg.iterations - it - 1) as f64;
        let total_sps = s.samples as f64 / el;
        progress(&format!(
            "it {:>5}/{} | {:>6.0} samples/s (collect {:>6.0}, learn {:>6.0}) | reward/step {:>7.4} | episode {:>5.2} s | ETA {:>6.0} s",
            it + 1,
            cfg.iterations,
            total_sps,
            s.collect_sps,
            s.learn_sps,
            s.mean_reward,
            s.mean_episode_length * dt,
            eta
        ));
        all.push(s);
        if (it + 1) % cfg.checkpoint_every.max(1) == 0 || it + 1 == cfg.iterations {
            let tmp = out.join("model.ot.tmp");
            ppo.vs.save(&tmp).map_err(|e| other(&e))?;
            std::fs::rename(&tmp, out.join("model.ot")).map_err(|e| other(&e))?;
            write_atomic(
                &out.join("checkpoint.json"),
                serde_json::to_string_pretty(&serde_json::json!({"iteration": it + 1, "samples": s.samples, "learning_rate": ppo.learning_rate}))
                    .map_err(|e| other(&e))?
                    .as_bytes(),
            )
            .map_err(|e| other(&e))?;
        }
    }
    let pts = |f: &dyn Fn(&IterationStats) -> f64| {
        all.iter()
            .map(|s| (s.samples as f64, f(s)))
            .filter(|p| p.1.is_finite())
            .collect::<Vec<_>>()
    };
    chase_env::plot::line_chart(
        &out.join("learning_curve.svg"),
        "running task: learning curve",
        "samples",
        "reward per step / episode length [s]",
        &[
            chase_env::plot::Series {
                label: "mean reward per step",
                points: pts(&|s| s.mean_reward),
            },
            chase_env::plot::Series {
                label: "episode length [s] / 20",
                points: pts(&|s| s.mean_episode_length * dt / 20.0),
            },
        ],
    )
    .map_err(|e| other(&e))?;
    Ok(all)
}
