//! `chase train`: PPO on the running task, with progress, metrics and checkpoints.
pub use crate::error::TrainError;
use crate::metrics::{MetricsCsv, MetricsTable};
use crate::runner::{IterationStats, Runner};
use crate::{ActorCriticConfig, Ppo, PpoConfig};
use chase_autonomy::drive::{StackDrive, StackDriveConfig};
use chase_autonomy::runner::StackConfig;
use chase_env::gait::GaitLibrary;
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::task::replay::CommandRecording;
use chase_env::task::{episode_end_names, reward_term_names, RunningTask, TaskConfig};
use chase_env::vec_env::VecEnv;
use chase_env::{DomainRandomization, Robot};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tch::Tensor;

/// A training run's settings (TOML; unknown keys are errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Gait library (JSON, from `chase retarget kinematic` or the optimizer).
    pub library: PathBuf,
    /// Robot config the run trains on (default `configs/robot/g1.toml`); its content is
    /// saved as `robot.json` in the run folder, which a resume and an export use.
    #[serde(default = "default_robot")]
    pub robot: PathBuf,
    /// Start the networks from another run's `model.ot` (a fine-tune: fresh optimizer,
    /// counters and environments; the networks must have this config's sizes).
    #[serde(default)]
    pub init_from: Option<PathBuf>,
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
    /// Where the networks live and learn: `cpu` (default), `cuda` or `cuda:N` (tch; the
    /// environments always step on the CPU's cores, and exported policies are CPU
    /// TorchScript either way). `chase train --device` overrides it.
    #[serde(default = "default_device")]
    pub device: String,
    /// Seed.
    pub seed: u64,
    /// Domain randomization on.
    pub randomize: bool,
    /// The randomization's ranges (`[randomization]`, every key of
    /// [`DomainRandomization`]); the authors' ranges when absent. Only with `randomize`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub randomization: Option<DomainRandomization>,
    /// The task.
    pub task: TaskConfig,
    /// The autonomy stack driving a share of the environments on virtual obstacle
    /// courses, closed loop (`[stack_drive]`, [`chase_autonomy::drive`]); None: no
    /// environment is driven (default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stack_drive: Option<StackDriveConfig>,
    /// Networks.
    pub network: ActorCriticConfig,
    /// PPO.
    pub ppo: PpoConfig,
}

fn default_robot() -> PathBuf {
    "configs/robot/g1.toml".into()
}

fn default_device() -> String {
    "cpu".into()
}

/// The tch device of `--device` / `device`: `cpu`, `cuda` (device 0) or `cuda:N`, refused
/// with the reason when libtorch sees no such CUDA device.
pub fn parse_device(text: &str) -> Result<tch::Device, String> {
    let device = match text.trim() {
        "cpu" => return Ok(tch::Device::Cpu),
        "cuda" => 0,
        t => match t.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => n,
            _ => return Err(format!("{text:?}: expected cpu, cuda or cuda:N")),
        },
    };
    let count = tch::Cuda::device_count().max(0) as usize;
    if device >= count {
        return Err(format!(
            "{text:?}: libtorch sees {count} CUDA device(s) (a CPU-only libtorch, such as the PyPI \
             CPU wheel, sees none); train with --device cpu"
        ));
    }
    Ok(tch::Device::Cuda(device))
}

/// The robot of a run: `robot.json` in its folder when present (the model it trained on),
/// else the config's robot file.
pub fn run_robot(run: &Path, cfg: &TrainConfig) -> Result<Robot, TrainError> {
    let saved = run.join(ROBOT_FILE);
    if saved.exists() {
        let text = std::fs::read_to_string(&saved).map_err(TrainError::io(&saved))?;
        let rc: chase_env::RobotConfig =
            serde_json::from_str(&text).map_err(TrainError::format(&saved))?;
        Ok(Robot::build(rc)?)
    } else {
        Ok(Robot::from_config_file(&chase_env::config::resolve(
            &cfg.robot,
        ))?)
    }
}

/// The robot config a run trained on, in its folder.
pub const ROBOT_FILE: &str = "robot.json";

/// The stack config a run's `[stack_drive]` read, in its folder.
pub const STACK_FILE: &str = "stack.json";

/// The stack of the config's `[stack_drive]`, or None without one: with `run`, the
/// config the run saved (`stack.json` in its folder, what a resume drives with), else
/// `stack_drive.stack` read and checked (a missing or bad file is refused naming it).
/// Either way the section's share and speeds are checked against it.
pub fn load_stack(
    cfg: &TrainConfig,
    run: Option<&Path>,
) -> Result<Option<StackConfig>, TrainError> {
    let Some(d) = &cfg.stack_drive else {
        return Ok(None);
    };
    let (stack, origin) = match run.map(|r| r.join(STACK_FILE)) {
        Some(saved) => {
            let text = std::fs::read_to_string(&saved).map_err(TrainError::io(&saved))?;
            let stack: StackConfig =
                serde_json::from_str(&text).map_err(TrainError::format(&saved))?;
            let origin = saved.display().to_string();
            stack
                .validate(&origin)
                .map_err(|e| TrainError::Refused(e.to_string()))?;
            (stack, origin)
        }
        None => {
            let path = chase_env::config::resolve(&d.stack);
            let stack = StackConfig::load(&path)
                .map_err(|e| TrainError::Refused(format!("stack_drive.stack: {e}")))?;
            (stack, path.display().to_string())
        }
    };
    // The key is the training config's; the stack it was checked against is named.
    d.check(&stack, cfg.num_envs).map_err(|(key, message)| {
        TrainError::Refused(format!(
            "key `stack_drive.{key}`: {message} (the stack: {origin})"
        ))
    })?;
    Ok(Some(stack))
}

/// `env` with the config's stack drive (`stack` from [`load_stack`]) and the drive, to
/// read its outcomes; `env` unchanged without one. Refused when the stack's control rate
/// is not a whole multiple of the policy's.
pub fn with_stack_drive(
    env: RunningTask,
    cfg: &TrainConfig,
    stack: Option<StackConfig>,
) -> Result<(RunningTask, Option<Arc<StackDrive>>), TrainError> {
    match (&cfg.stack_drive, stack) {
        (Some(d), Some(stack)) => {
            let drive = StackDrive::new(d.clone(), stack, cfg.num_envs, env.dt(), cfg.seed)
                .map_err(|message| TrainError::Refused(format!("stack_drive.stack: {message}")))?;
            let drive = Arc::new(drive);
            Ok((env.with_command_drive(drive.clone()), Some(drive)))
        }
        _ => Ok((env, None)),
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            library: "cache/retarget/kinematic-retarget.json".into(),
            robot: default_robot(),
            init_from: None,
            num_envs: 256,
            steps_per_env: 24,
            iterations: 1000,
            checkpoint_every: 50,
            threads: 2,
            device: default_device(),
            seed: 1,
            randomize: true,
            randomization: None,
            task: TaskConfig::default(),
            stack_drive: None,
            network: ActorCriticConfig::default(),
            ppo: PpoConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The domain randomization of the run: `[randomization]`, or the authors' ranges
    /// when it is absent; none when `randomize` is off.
    pub fn domain_randomization(&self) -> Option<DomainRandomization> {
        self.randomize
            .then(|| self.randomization.clone().unwrap_or_default())
    }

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
        crate::validate::validate(&c).map_err(|(key, message)| TrainError::Config {
            path: path.display().to_string(),
            message: format!("key `{key}`: {message}"),
        })?;
        // `[stack_drive]`'s stack file and its share and speeds against it.
        load_stack(&c, None).map_err(|e| TrainError::Config {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Ok(c)
    }
}

pub use crate::checkpoint::CheckpointInfo;

/// The environments at a checkpoint (`env_state.json`): with it, `--resume` continues the
/// episodes in progress bit for bit instead of starting fresh ones.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvCheckpoint {
    /// The iteration the state belongs to (that of `checkpoint.json`).
    pub iteration: usize,
    /// The run's seed (absent in older checkpoints): a resume refuses another run's state.
    #[serde(default)]
    pub seed: Option<u64>,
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
    let text = std::fs::read_to_string(&p).map_err(TrainError::io(&p))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(TrainError::format(&p))?;
    serde_json::from_value(v["config"].clone())
        .map_err(|e| TrainError::format(&p)(format!("config: {e}")))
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
    train_until(cfg, out, resume, None, progress)
}

/// [`train`], stopping after the checkpoint of iteration `until` when it is given (the
/// CLI's `--until`): a run longer than one sitting ends each sitting at a checkpoint of its
/// schedule (a multiple of `checkpoint_every`, or the run's last iteration), so that the
/// next `--resume` continues bit for bit. The run's config, `iterations` included, is not
/// changed. Refused before anything is written: an `until` off the schedule, past the
/// run's last iteration, or not past the iteration a resume starts from; a resume of a
/// run that is complete; a fresh run into a folder that holds one; a folder another
/// process trains in (the folder is locked while this one writes it).
pub fn train_until(
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    until: Option<usize>,
    progress: impl Fn(&str),
) -> Result<Vec<IterationStats>, TrainError> {
    crate::validate::validate(cfg).map_err(|(key, message)| TrainError::Config {
        path: out.join("run.json").display().to_string(),
        message: format!("key `{key}`: {message}"),
    })?;
    if let Some(n) = until {
        check_until(cfg, n)?;
    }
    if resume {
        // Read-only, before recovery or the metrics touch a file: where the run stands.
        if let Some(at) = info_iteration(out) {
            if let Some(n) = until.filter(|&n| n <= at) {
                return Err(TrainError::Refused(format!(
                    "--until {n}: {} is at iteration {at} already",
                    out.display()
                )));
            }
            if at >= cfg.iterations {
                return Err(TrainError::Refused(format!(
                    "{} is complete: at iteration {at}, its config plans {} (--iterations N, N > {at}, extends it)",
                    out.display(),
                    cfg.iterations
                )));
            }
        }
    }
    if !resume {
        if let Some(file) = RUN_MARKERS.iter().find(|f| out.join(f).exists()) {
            return Err(TrainError::Refused(format!(
                "{} holds a run already ({file}): resume it or train into another folder",
                out.display()
            )));
        }
    }
    // A fresh run reads its inputs (robot config, gait library, init_from networks)
    // before it writes anything, so a missing input leaves no run folder behind.
    let fresh_inputs = if resume {
        None
    } else {
        let robot = Robot::from_config_file(&chase_env::config::resolve(&cfg.robot))?;
        load_replay(cfg)?;
        let stack = load_stack(cfg, None)?;
        let library = GaitLibrary::load(&chase_env::config::resolve(&cfg.library), &robot)?;
        if let Some(from) = &cfg.init_from {
            let model = chase_env::config::resolve(from).join("model.ot");
            if !model.is_file() {
                return Err(TrainError::Refused(format!(
                    "init_from: {} is not a file (a run folder with model.ot)",
                    model.display()
                )));
            }
        }
        Some((robot, library, stack))
    };
    std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
    // One process writes a run folder at a time; the lock goes with the process.
    let _lock = lock_run_folder(out)?;
    let info: Option<CheckpointInfo> = if resume {
        Some(crate::checkpoint::recover(out)?)
    } else {
        let config =
            serde_json::to_value(cfg).map_err(TrainError::format(&out.join("run.json")))?;
        RunRecord::new(cfg.seed, config)
            .write(out)
            .map_err(TrainError::io(&out.join("run.json")))?;
        None
    };
    let start = info.as_ref().map_or(0, |i| i.iteration);
    let (robot, library) = match fresh_inputs {
        Some((robot, library, stack)) => {
            let path = out.join(ROBOT_FILE);
            let text =
                serde_json::to_string_pretty(&robot.config).map_err(TrainError::format(&path))?;
            write_atomic(&path, text.as_bytes()).map_err(TrainError::io(&path))?;
            if let Some(stack) = stack {
                let path = out.join(STACK_FILE);
                let text =
                    serde_json::to_string_pretty(&stack).map_err(TrainError::format(&path))?;
                write_atomic(&path, text.as_bytes()).map_err(TrainError::io(&path))?;
            }
            (robot, library)
        }
        None => {
            let robot = run_robot(out, cfg)?;
            let library = GaitLibrary::load(&chase_env::config::resolve(&cfg.library), &robot)?;
            (robot, library)
        }
    };
    let robot = Arc::new(robot);
    let dr = cfg.domain_randomization();
    let env_seed = cfg.seed ^ (start as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let device = parse_device(&cfg.device).map_err(|message| TrainError::Config {
        path: out.join("run.json").display().to_string(),
        message: format!("key `device`: {message}"),
    })?;
    let replay = load_replay(cfg)?;
    let stack = load_stack(cfg, Some(out))?;
    let (env, mut ppo) = task_and_learner(cfg, robot, library, replay, cfg.threads, env_seed, dr);
    let (mut env, drive) = with_stack_drive(env, cfg, stack)?;
    ppo.to_device(device);
    if let (None, Some(from)) = (&info, &cfg.init_from) {
        let model = chase_env::config::resolve(from).join("model.ot");
        let widened = crate::learner::model::load_widening_actor_input(&mut ppo.vs, &model)
            .map_err(|message| TrainError::Format {
                path: model.clone(),
                message,
            })?;
        ppo.bound_std();
        progress(&format!("networks from {}", model.display()));
        if widened > 0 {
            progress(&format!(
                "the actor's input widened by {widened} (task.actor_history, task.actor_linear_velocity), the new weights 0"
            ));
        }
    }
    let mut runner = Runner::with_device(&mut env, cfg.steps_per_env, device);
    runner.seed = cfg.seed;
    // The reward terms, then the share of the iteration's ended episodes by each cause.
    let mut reward_columns = reward_term_names();
    reward_columns.extend(episode_end_names());
    let metrics_path = out.join("metrics.csv");
    let mut csv = if let Some(info) = &info {
        let model = out.join("model.ot");
        ppo.vs.load(&model).map_err(TrainError::torch(&model))?;
        let adam = out.join("adam.ot");
        let state =
            Tensor::load_multi_with_device(&adam, device).map_err(TrainError::torch(&adam))?;
        ppo.optimizer
            .load_state(&state)
            .map_err(TrainError::format(&adam))?;
        ppo.learning_rate = info.learning_rate;
        runner.iteration = info.iteration;
        runner.samples = info.samples;
        let env_path = out.join("env_state.json");
        if env_path.exists() {
            let text = std::fs::read_to_string(&env_path).map_err(TrainError::io(&env_path))?;
            let saved: EnvCheckpoint =
                serde_json::from_str(&text).map_err(TrainError::format(&env_path))?;
            if let Some(seed) = saved.seed.filter(|&s| s != cfg.seed) {
                return Err(TrainError::Refused(format!(
                    "{}: the environments of a run with seed {seed}, but this run's seed is {} (run.json): not this run's checkpoint",
                    env_path.display(),
                    cfg.seed
                )));
            }
            if saved.iteration == info.iteration {
                env.restore(&saved.task)
                    .map_err(|source| TrainError::Task {
                        path: env_path.clone(),
                        source,
                    })?;
                runner.episode_return = saved.episode_return;
                runner.episode_length = saved.episode_length;
                // The drives' courses are not in the snapshot: they start anew at the
                // restored states, as the uninterrupted run's did at a checkpoint on the
                // schedule. At one off it (a stop, or the end of a run now extended) the
                // uninterrupted run drove on through its courses.
                env.restart_drives(info.iteration as u64);
                if cfg.stack_drive.is_some() && info.iteration % cfg.checkpoint_every.max(1) != 0 {
                    progress(&format!(
                        "iteration {} is off the checkpoint schedule (every {}): the stack drives start fresh courses here, so this resume differs from an uninterrupted run",
                        info.iteration, cfg.checkpoint_every
                    ));
                }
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
        MetricsCsv::resume(&metrics_path, &reward_columns, info.iteration)?
    } else {
        MetricsCsv::create(&metrics_path, &reward_columns)?
    };
    let dt = env.dt();
    let started = std::time::Instant::now();
    let mut all = vec![];
    let end = until.unwrap_or(cfg.iterations);
    if end <= start {
        // Only when another writer moved the checkpoint on after the checks above.
        return Err(TrainError::Refused(format!(
            "{} is at iteration {start} already, this sitting was to end at {end}",
            out.display()
        )));
    }
    for it in start..end {
        let s = runner.iterate(&mut env, &mut ppo);
        let stopping = stop_requested();
        if let Some(what) = non_finite(&s, &ppo) {
            // The curve of what was logged; a run that diverged at once has none.
            let _ = learning_curve(out);
            return Err(TrainError::Diverged {
                iteration: s.iteration,
                what,
                kept: info_iteration(out),
            });
        }
        let mut row = env.reward_terms();
        row.extend(env.take_episode_ends().shares());
        csv.append(&s, dt, &row)?;
        let el = started.elapsed().as_secs_f64();
        let done_here = (it + 1 - start) as f64;
        let eta = el / done_here * (end - it - 1) as f64;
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
        if (it + 1) % cfg.checkpoint_every.max(1) == 0 || it + 1 == end || stopping {
            // Staged files, then checkpoint.json with their hashes (the commit point), then
            // the renames: a kill anywhere leaves the old checkpoint or the new one.
            use crate::checkpoint::staged;
            let tmp = staged(out, "model.ot");
            ppo.vs.save(&tmp).map_err(TrainError::torch(&tmp))?;
            let tmp = staged(out, "adam.ot");
            let state = ppo.optimizer.state();
            let named: Vec<(&str, &Tensor)> = state.iter().map(|(n, t)| (n.as_str(), t)).collect();
            Tensor::save_multi(&named, &tmp).map_err(TrainError::torch(&tmp))?;
            let saved = EnvCheckpoint {
                iteration: it + 1,
                seed: Some(cfg.seed),
                task: env.snapshot(),
                episode_return: runner.episode_return.clone(),
                episode_length: runner.episode_length.clone(),
            };
            let env_path = staged(out, "env_state.json");
            let text = serde_json::to_string(&saved).map_err(TrainError::format(&env_path))?;
            std::fs::write(&env_path, text.as_bytes()).map_err(TrainError::io(&env_path))?;
            crate::checkpoint::commit(
                out,
                CheckpointInfo {
                    iteration: it + 1,
                    samples: s.samples,
                    learning_rate: ppo.learning_rate,
                    files: vec![],
                },
            )?;
            // The drives' state is not in the snapshot: at a checkpoint on the schedule
            // they start anew, as they do after a resume from it.
            if (it + 1) % cfg.checkpoint_every.max(1) == 0 {
                env.restart_drives((it + 1) as u64);
            }
            if let Some(d) = &drive {
                let o = d.outcomes();
                progress(&format!(
                    "stack drives since this process started: {} courses begun, {} goals, {} collisions, {} timeouts, {} cut by a reset, {} by a restart, {} by a non-finite command",
                    o.begun, o.goals, o.collisions, o.timeouts, o.cut, o.restarted, o.non_finite
                ));
            }
        }
        if stopping {
            learning_curve(out)?;
            return Err(TrainError::Interrupted {
                iteration: it + 1,
                run: out.display().to_string(),
            });
        }
    }
    learning_curve(out)?;
    if end < cfg.iterations {
        progress(&format!(
            "stopped after the checkpoint of iteration {end} of {} (--until); `chase train --resume {}` continues it bit for bit (with `--iterations {}` if this sitting extended the run)",
            cfg.iterations,
            out.display(),
            cfg.iterations
        ));
    }
    Ok(all)
}

/// Set by [`request_stop`]; read once per iteration.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Asks a running [`train`] to stop at the end of its current iteration, after writing a
/// checkpoint of it and the curve (the CLI calls this on SIGINT). Returns whether a stop
/// had been asked for already.
pub fn request_stop() -> bool {
    STOP.swap(true, std::sync::atomic::Ordering::SeqCst)
}

/// Whether a stop has been asked for.
pub fn stop_requested() -> bool {
    STOP.load(std::sync::atomic::Ordering::SeqCst)
}

/// The recording of the config's replay group (`task.replay.file`, resolved like the
/// library), or None without one; a missing or bad file is refused naming it.
pub fn load_replay(cfg: &TrainConfig) -> Result<Option<CommandRecording>, TrainError> {
    let Some(r) = &cfg.task.replay else {
        return Ok(None);
    };
    CommandRecording::load(&chase_env::config::resolve(&r.file))
        .map(Some)
        .map_err(|e| TrainError::Refused(format!("task.replay.file: {e}")))
}

/// The running task of `cfg` on `robot` and `library` (`threads` workers, environments
/// seeded by `env_seed`, randomized by `dr`) and its PPO learner seeded by `cfg.seed`, with
/// the mirror set when the config uses the symmetry loss or augmentation.
#[allow(clippy::too_many_arguments)]
pub fn task_and_learner(
    cfg: &TrainConfig,
    robot: Arc<Robot>,
    library: GaitLibrary,
    replay: Option<CommandRecording>,
    threads: usize,
    env_seed: u64,
    dr: Option<DomainRandomization>,
) -> (RunningTask, Ppo) {
    let env = RunningTask::new(
        robot,
        library,
        cfg.task.clone(),
        cfg.num_envs,
        threads,
        env_seed,
        dr,
    );
    let env = match replay {
        Some(recording) => env.with_command_replay(recording),
        None => env,
    };
    let mut ppo = Ppo::seeded(
        env.obs_dim() as i64,
        env.critic_obs_dim() as i64,
        env.act_dim() as i64,
        &cfg.network,
        cfg.ppo.clone(),
        cfg.seed,
    );
    if cfg.ppo.symmetry_coef > 0.0 || cfg.ppo.symmetry_augmentation {
        let mirror = &env.sim().robot().mirror;
        let (om, am) = (
            chase_env::symmetry::actor_input_mirror(
                mirror,
                cfg.task.actor_history,
                cfg.task.actor_linear_velocity,
            ),
            chase_env::symmetry::action_mirror(mirror),
        );
        ppo.set_symmetry(&om.perm, &om.sign, &am.perm, &am.sign);
    }
    (env, ppo)
}

/// The first non-finite quantity of an iteration (its losses, mean reward, learning rate, or
/// a network parameter), if any.
fn non_finite(s: &IterationStats, ppo: &Ppo) -> Option<String> {
    let u = &s.update;
    for (name, x) in [
        ("the surrogate loss", u.surrogate),
        ("the value loss", u.value),
        ("the entropy", u.entropy),
        ("the KL", u.kl),
        ("the learning rate", u.learning_rate),
        ("the mean reward", s.mean_reward),
    ] {
        if !x.is_finite() {
            return Some(format!("{name} is {x}"));
        }
    }
    for (name, t) in ppo.vs.variables() {
        let finite = t.isfinite().all().int64_value(&[]) != 0;
        if !finite {
            return Some(format!("parameter {name} is not finite"));
        }
    }
    None
}

/// The files any one of which marks a folder as a training run's (a fresh run refuses it).
pub const RUN_MARKERS: [&str; 4] = ["run.json", "checkpoint.json", "model.ot", "env_state.json"];

/// Whether a run of `cfg` can stop after iteration `n` (`--until`) and resume bit for bit:
/// `n` is one of its iterations and on its checkpoint schedule (a multiple of
/// `checkpoint_every`, or the last iteration).
pub fn check_until(cfg: &TrainConfig, n: usize) -> Result<(), TrainError> {
    let every = cfg.checkpoint_every.max(1);
    if n == 0 || n > cfg.iterations {
        return Err(TrainError::Refused(format!(
            "--until {n}: outside the run's iterations 1..={} (--iterations N extends the run)",
            cfg.iterations
        )));
    }
    if !n.is_multiple_of(every) && n != cfg.iterations {
        return Err(TrainError::Refused(format!(
            "--until {n} is off the checkpoint schedule (every {every} iterations): stop at a multiple of it or at the run's last iteration ({}), so that a resume continues bit for bit",
            cfg.iterations
        )));
    }
    Ok(())
}

/// Locks the run folder `out` for this process (an advisory `flock` on the folder itself,
/// released when the returned handle drops or the process dies, so a kill leaves no stale
/// lock): a second `chase train` on the same folder is refused instead of interleaving
/// its checkpoints with the first's.
pub fn lock_run_folder(out: &Path) -> Result<std::fs::File, TrainError> {
    let dir = std::fs::File::open(out).map_err(TrainError::io(out))?;
    match dir.try_lock() {
        Ok(()) => Ok(dir),
        Err(std::fs::TryLockError::WouldBlock) => Err(TrainError::Refused(format!(
            "{}: another `chase train` is writing this run (its folder is locked); wait for it or stop it",
            out.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => Err(TrainError::io(out)(e)),
    }
}

/// The iteration of the checkpoint in `out`, if any.
fn info_iteration(out: &Path) -> Option<usize> {
    let text = std::fs::read_to_string(out.join("checkpoint.json")).ok()?;
    serde_json::from_str::<CheckpointInfo>(&text)
        .ok()
        .map(|i| i.iteration)
}

/// Draws `learning_curve.svg` (reward per step and episode length) and `reward_terms.svg`
/// (one line per reward term of the task's table, as logged) from the whole `metrics.csv`
/// of a run (resumed runs included).
pub fn learning_curve(run: &Path) -> Result<(), TrainError> {
    use chase_env::plot::{line_chart, Series};
    let table = MetricsTable::read(&run.join("metrics.csv"))?;
    let length = table
        .series("samples", "episode_length_s")
        .into_iter()
        .map(|(x, y)| (x, y / 20.0))
        .collect();
    line_chart(
        &run.join("learning_curve.svg"),
        "running task: learning curve",
        "samples",
        "reward per step / episode length [s] / 20",
        &[
            Series {
                label: "mean reward per step",
                points: table.series("samples", "mean_reward"),
            },
            Series {
                label: "episode length [s] / 20",
                points: length,
            },
        ],
    )?;
    let terms: Vec<Series> = reward_term_names()
        .into_iter()
        .map(|name| Series {
            label: name,
            points: table.series("samples", name),
        })
        .filter(|s| s.points.iter().any(|p| p.1 != 0.0))
        .collect();
    if !terms.is_empty() {
        line_chart(
            &run.join("reward_terms.svg"),
            "running task: weighted reward terms (last step of each iteration)",
            "samples",
            "w_k f_k (per second)",
            &terms,
        )?;
    }
    let ends: Vec<Series> = episode_end_names()
        .into_iter()
        .filter(|name| name.starts_with("end_"))
        .map(|name| Series {
            label: name,
            points: table.series("samples", name),
        })
        .filter(|s| s.points.iter().any(|p| p.1 != 0.0))
        .collect();
    if !ends.is_empty() {
        line_chart(
            &run.join("episode_ends.svg"),
            "running task: how the episodes of each iteration ended",
            "samples",
            "share of the ended episodes",
            &ends,
        )?;
    }
    Ok(())
}
