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
use tch::Tensor;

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
        c.task
            .validate()
            .map_err(|(key, message)| TrainError::Config {
                path: path.display().to_string(),
                message: format!("key `{key}`: {message}"),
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
    "iteration,samples,mean_reward,episode_return,episode_length_s,collect_sps,learn_sps,surrogate,value_loss,entropy,kl,learning_rate,clf_tracking,clf_decay,goal_velocity,goal_yaw_rate,contact_position,contact_velocity,regularization,mimic\n"
}

/// Where a run stands, written beside each checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointInfo {
    /// Iterations done.
    pub iteration: usize,
    /// Samples collected.
    pub samples: u64,
    /// Learning rate of the adaptive schedule.
    pub learning_rate: f64,
}

/// The environments at a checkpoint (`env_state.json`): with it, `--resume` continues the
/// episodes in progress bit for bit instead of starting fresh ones.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvCheckpoint {
    /// The iteration the state belongs to (that of `checkpoint.json`).
    pub iteration: usize,
    /// The task and simulations.
    pub task: chase_env::task::TaskSnapshot,
    /// Return so far of each environment's episode.
    pub episode_return: Vec<f64>,
    /// Steps so far of each environment's episode.
    pub episode_length: Vec<u64>,
}

/// Reads the config a run was started with (its `run.json`).
pub fn run_config(run: &Path) -> Result<TrainConfig, TrainError> {
    let p = run.join("run.json");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| TrainError::Other(format!("{}: {e}", p.display())))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| TrainError::Other(format!("{}: {e}", p.display())))?;
    serde_json::from_value(v["config"].clone())
        .map_err(|e| TrainError::Other(format!("{}: config: {e}", p.display())))
}

/// Trains; writes `metrics.csv`, `learning_curve.svg`, checkpoints and `run.json` to `out`.
/// With `resume`, continues the run in `out` from its last checkpoint exactly: the networks,
/// the Adam moments, the learning rate, the iteration and sample counts, and every
/// environment (simulation state, randomization, RNG, task state, episode statistics, from
/// `env_state.json`) are restored, and each iteration draws its action noise and minibatch
/// order from its own stream (seed, iteration), so the run continues bit for bit as it
/// would have uninterrupted.
/// A checkpoint without `env_state.json` (older runs) resumes with fresh episodes.
pub fn train(
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    progress: impl Fn(&str),
) -> Result<Vec<IterationStats>, TrainError> {
    let other = |e: &dyn std::fmt::Display| TrainError::Other(e.to_string());
    std::fs::create_dir_all(out).map_err(|e| other(&e))?;
    let info: Option<CheckpointInfo> = if resume {
        let p = out.join("checkpoint.json");
        let text = std::fs::read_to_string(&p)
            .map_err(|e| TrainError::Other(format!("--resume: {}: {e}", p.display())))?;
        Some(
            serde_json::from_str(&text)
                .map_err(|e| TrainError::Other(format!("{}: {e}", p.display())))?,
        )
    } else {
        RunRecord::new(cfg.seed, serde_json::to_value(cfg).map_err(|e| other(&e))?)
            .write(out)
            .map_err(|e| other(&e))?;
        None
    };
    let start = info.as_ref().map_or(0, |i| i.iteration);
    let robot = Arc::new(Robot::load_default().map_err(|e| other(&e))?);
    let lib_path = chase_env::config::resolve(&cfg.library);
    let library = GaitLibrary::load(&lib_path, &robot).map_err(|e| {
        TrainError::Other(format!("{e} (build one with `chase retarget kinematic`)"))
    })?;
    let dr = cfg.randomize.then(DomainRandomization::default);
    let env_seed = cfg.seed ^ (start as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut env = RunningTask::new(
        robot,
        library,
        cfg.task.clone(),
        cfg.num_envs,
        cfg.threads,
        env_seed,
        dr,
    );
    let mut ppo = Ppo::seeded(
        env.obs_dim() as i64,
        env.critic_obs_dim() as i64,
        env.act_dim() as i64,
        &cfg.network,
        cfg.ppo.clone(),
        cfg.seed,
    );
    if cfg.ppo.symmetry_coef > 0.0 || cfg.ppo.symmetry_augmentation {
        let robot = env.sim().robot().clone();
        let (om, am) = (
            chase_env::symmetry::actor_obs_mirror(&robot.mirror),
            chase_env::symmetry::action_mirror(&robot.mirror),
        );
        ppo.set_symmetry(&om.perm, &om.sign, &am.perm, &am.sign);
    }
    let mut runner = Runner::new(&mut env, cfg.steps_per_env);
    runner.seed = cfg.seed;
    let mut csv = if let Some(info) = &info {
        ppo.vs
            .load(out.join("model.ot"))
            .map_err(|e| TrainError::Other(format!("{}: {e}", out.join("model.ot").display())))?;
        let state = Tensor::load_multi(out.join("adam.ot"))
            .map_err(|e| TrainError::Other(format!("{}: {e}", out.join("adam.ot").display())))?;
        ppo.optimizer
            .load_state(&state)
            .map_err(TrainError::Other)?;
        ppo.learning_rate = info.learning_rate;
        runner.iteration = info.iteration;
        runner.samples = info.samples;
        let env_path = out.join("env_state.json");
        if env_path.exists() {
            let saved: EnvCheckpoint = std::fs::read_to_string(&env_path)
                .map_err(|e| e.to_string())
                .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
                .map_err(|e| TrainError::Other(format!("{}: {e}", env_path.display())))?;
            if saved.iteration == info.iteration {
                env.restore(&saved.task)
                    .map_err(|e| TrainError::Other(format!("{}: {e}", env_path.display())))?;
                runner.episode_return = saved.episode_return;
                runner.episode_length = saved.episode_length;
            } else {
                // An interrupted checkpoint write: the environments start fresh episodes.
                progress(&format!(
                    "{} holds iteration {}, checkpoint.json {}: the environments start fresh episodes",
                    env_path.display(),
                    saved.iteration,
                    info.iteration
                ));
            }
        } else {
            progress(&format!(
                "{} has no env_state.json: the environments start fresh episodes",
                out.display()
            ));
        }
        progress(&format!(
            "resuming {} at iteration {} ({} samples)",
            out.display(),
            info.iteration,
            info.samples
        ));
        // Rows logged after the checkpoint are dropped (those iterations run again), and a
        // run from before the mimic column gets it (0) on its earlier rows.
        let path = out.join("metrics.csv");
        let text = std::fs::read_to_string(&path).map_err(|e| other(&e))?;
        let old_format = !text.starts_with(csv_header().trim_end());
        let mut fixed = csv_header().to_string();
        for line in text.lines().skip(1) {
            let iteration: Option<usize> = line.split(',').next().and_then(|x| x.parse().ok());
            if iteration.is_some_and(|k| k < info.iteration) {
                fixed.push_str(line);
                fixed.push_str(if old_format { ",0\n" } else { "\n" });
            }
        }
        if fixed != text {
            chase_env::provenance::write_atomic(&path, fixed.as_bytes()).map_err(|e| other(&e))?;
        }
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| other(&e))?
    } else {
        let mut f = std::fs::File::create(out.join("metrics.csv")).map_err(|e| other(&e))?;
        f.write_all(csv_header().as_bytes())
            .map_err(|e| other(&e))?;
        f
    };
    let dt = env.dt();
    let started = std::time::Instant::now();
    let mut all = vec![];
    for it in start..cfg.iterations {
        let s = runner.iterate(&mut env, &mut ppo);
        let terms = env.reward_terms();
        let u = s.update;
        writeln!(
            csv,
            "{},{},{:.6},{:.6},{:.4},{:.1},{:.1},{:.6},{:.6},{:.5},{:.6},{:.3e},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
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
            terms[6],
            terms[7]
        )
        .map_err(|e| other(&e))?;
        let el = started.elapsed().as_secs_f64();
        let done_here = (it + 1 - start) as f64;
        let eta = el / done_here * (cfg.iterations - it - 1) as f64;
        let total_sps = done_here * (cfg.num_envs * cfg.steps_per_env) as f64 / el;
        progress(&format!(
            "it {:>5}/{} | {:>6.0} samples/s (collect {:>6.0}, learn {:>6.0}) | reward/step {:>7.4} | return {:>8.2} | episode {:>5.2} s | ETA {:>6.0} s",
            it + 1,
            cfg.iterations,
            total_sps,
            s.collect_sps,
            s.learn_sps,
            s.mean_reward,
            s.mean_episode_return,
            s.mean_episode_length * dt,
            eta
        ));
        all.push(s);
        if (it + 1) % cfg.checkpoint_every.max(1) == 0 || it + 1 == cfg.iterations {
            // Each file is written to a temporary name and renamed, the info last, so an
            // interruption leaves the previous checkpoint usable.
            let tmp = out.join("model.ot.tmp");
            ppo.vs.save(&tmp).map_err(|e| other(&e))?;
            std::fs::rename(&tmp, out.join("model.ot")).map_err(|e| other(&e))?;
            let tmp = out.join("adam.ot.tmp");
            let state = ppo.optimizer.state();
            let named: Vec<(&str, &Tensor)> = state.iter().map(|(n, t)| (n.as_str(), t)).collect();
            Tensor::save_multi(&named, &tmp).map_err(|e| other(&e))?;
            std::fs::rename(&tmp, out.join("adam.ot")).map_err(|e| other(&e))?;
            let saved = EnvCheckpoint {
                iteration: it + 1,
                task: env.snapshot(),
                episode_return: runner.episode_return.clone(),
                episode_length: runner.episode_length.clone(),
            };
            write_atomic(
                &out.join("env_state.json"),
                serde_json::to_string(&saved)
                    .map_err(|e| other(&e))?
                    .as_bytes(),
            )
            .map_err(|e| other(&e))?;
            let info = CheckpointInfo {
                iteration: it + 1,
                samples: s.samples,
                learning_rate: ppo.learning_rate,
            };
            write_atomic(
                &out.join("checkpoint.json"),
                serde_json::to_string_pretty(&info)
                    .map_err(|e| other(&e))?
                    .as_bytes(),
            )
            .map_err(|e| other(&e))?;
        }
    }
    learning_curve(out).map_err(|e| other(&e))?;
    Ok(all)
}

/// Draws `learning_curve.svg` from the whole `metrics.csv` of a run (resumed runs included).
pub fn learning_curve(run: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(run.join("metrics.csv"))
        .map_err(|e| format!("{}: {e}", run.join("metrics.csv").display()))?;
    let (mut reward, mut length) = (vec![], vec![]);
    for line in text.lines().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        if f.len() > 4 {
            reward.push((f[1], f[2]));
            if f[4].is_finite() {
                length.push((f[1], f[4] / 20.0));
            }
        }
    }
    chase_env::plot::line_chart(
        &run.join("learning_curve.svg"),
        "running task: learning curve",
        "samples",
        "reward per step / episode length [s] / 20",
        &[
            chase_env::plot::Series {
                label: "mean reward per step",
                points: reward,
            },
            chase_env::plot::Series {
                label: "episode length [s] / 20",
                points: length,
            },
        ],
    )
}
