//! `chase bench train`: end-to-end PPO throughput on the running task, collection and
//! learning separately, on 1 and 2 threads, with the authors' network sizes, against two
//! baselines measured in the same run: the batched physics alone, and collection with
//! inference on every libtorch thread (the previous scheme).
use crate::runner::Runner;
use crate::train::{TrainConfig, TrainError};
use chase_env::batch::{BatchConfig, BatchedSim};
use chase_env::gait::GaitLibrary;
use chase_env::Robot;
use serde::Serialize;
use std::sync::Arc;

/// One measured setting.
#[derive(Debug, Clone, Serialize)]
pub struct TrainBenchRow {
    /// Worker threads (environments and libtorch).
    pub threads: usize,
    /// Environments.
    pub num_envs: usize,
    /// Baseline: policy steps per second of the batched physics alone (`decimation`
    /// `mj_step`s per policy step, fixed targets, no task, no network), same envs and
    /// threads.
    pub physics_sps: f64,
    /// Baseline: collection samples per second with inference on all `threads` libtorch
    /// threads (the previous scheme).
    pub collect_sps_all_threads: f64,
    /// Collection samples per second.
    pub collect_sps: f64,
    /// Learning samples per second.
    pub learn_sps: f64,
    /// End-to-end samples per second.
    pub total_sps: f64,
    /// Wall time per sample by part (microseconds), the parts of collection measured in
    /// the runner (the scheme with one inference thread) beside the physics alone.
    pub micros_per_sample: MicrosPerSample,
}

/// Wall time per sample (microseconds) of collection's parts, learning and the physics
/// alone: `env_step - physics_alone` is what the task adds to the physics (rewards,
/// terminations, resets, and the physics of running rather than standing robots).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MicrosPerSample {
    /// The batched physics alone (the baseline).
    pub physics_alone: f64,
    /// `VecEnv::step` (physics and task).
    pub env_step: f64,
    /// The actor's forward pass on the inference thread.
    pub inference: f64,
    /// `VecEnv::observe`.
    pub observe: f64,
    /// Rollout storage and episode bookkeeping.
    pub storage: f64,
    /// The critic over the rollout and GAE.
    pub returns: f64,
    /// The PPO update.
    pub learning: f64,
}

/// Measures `iterations` iterations (after one warm-up) for each thread count.
pub fn bench_train(
    cfg: &TrainConfig,
    threads: &[usize],
    iterations: usize,
) -> Result<Vec<TrainBenchRow>, TrainError> {
    let robot = Arc::new(Robot::from_config_file(&chase_env::config::resolve(
        &cfg.robot,
    ))?);
    let lib = GaitLibrary::load(&chase_env::config::resolve(&cfg.library), &robot)?;
    let replay = crate::train::load_replay(cfg)?;
    let stack = crate::train::load_stack(cfg, None)?;
    let mut rows = vec![];
    for &t in threads {
        tch::set_num_threads(t as i32);
        let dr = cfg.domain_randomization();
        let (env, mut ppo) = crate::train::task_and_learner(
            cfg,
            robot.clone(),
            lib.clone(),
            replay.clone(),
            t,
            cfg.seed,
            dr,
        );
        let (mut env, _) = crate::train::with_stack_drive(env, cfg, stack.clone())?;
        let mut runner = Runner::new(&mut env, cfg.steps_per_env);
        runner.seed = cfg.seed;
        runner.iterate(&mut env, &mut ppo);
        let (mut ct, mut lt, mut ct_all) = (0.0, 0.0, 0.0);
        let batch = (cfg.num_envs * cfg.steps_per_env) as f64;
        let mut parts = crate::runner::CollectionTimes::default();
        for _ in 0..iterations {
            runner.inference_threads = 1;
            runner.times = Default::default();
            let s = runner.iterate(&mut env, &mut ppo);
            parts += runner.times;
            ct += batch / s.collect_sps;
            lt += batch / s.learn_sps;
            // On one thread the two schemes are the same: no second measurement.
            if t > 1 {
                runner.inference_threads = t;
                let s = runner.iterate(&mut env, &mut ppo);
                ct_all += batch / s.collect_sps;
            }
        }
        let n = batch * iterations as f64;
        // The physics alone, as many policy steps.
        let mut sim = BatchedSim::new(
            robot.clone(),
            BatchConfig {
                num_envs: cfg.num_envs,
                decimation: cfg.task.decimation,
                threads: t,
                seed: cfg.seed,
            },
            cfg.domain_randomization(),
        );
        let targets: Vec<f64> = (0..cfg.num_envs)
            .flat_map(|_| robot.default_joint_pos.iter().copied())
            .collect();
        let steps = cfg.steps_per_env * iterations;
        let start = std::time::Instant::now();
        for _ in 0..steps {
            sim.step(&targets);
        }
        let physics = (steps * cfg.num_envs) as f64 / start.elapsed().as_secs_f64();
        let us = |seconds: f64| seconds / n * 1e6;
        rows.push(TrainBenchRow {
            micros_per_sample: MicrosPerSample {
                physics_alone: 1e6 / physics,
                env_step: us(parts.env_step_s),
                inference: us(parts.inference_s),
                observe: us(parts.observe_s),
                storage: us(parts.storage_s),
                returns: us(parts.returns_s),
                learning: us(lt),
            },
            threads: t,
            num_envs: cfg.num_envs,
            physics_sps: physics,
            collect_sps_all_threads: if t > 1 { n / ct_all } else { n / ct },
            collect_sps: n / ct,
            learn_sps: n / lt,
            total_sps: n / (ct + lt),
        });
    }
    Ok(rows)
}
