//! `chase bench train`: end-to-end PPO throughput on the running task, collection and
//! learning separately, on 1 and 2 threads, with the authors' network sizes.
use crate::runner::Runner;
use crate::train::{TrainConfig, TrainError};
use crate::Ppo;
use chase_env::gait::GaitLibrary;
use chase_env::task::RunningTask;
use chase_env::vec_env::VecEnv;
use chase_env::{DomainRandomization, Robot};
use serde::Serialize;
use std::sync::Arc;

/// One measured setting.
#[derive(Debug, Clone, Serialize)]
pub struct TrainBenchRow {
    /// Worker threads (environments and libtorch).
    pub threads: usize,
    /// Environments.
    pub num_envs: usize,
    /// Collection samples per second.
    pub collect_sps: f64,
    /// Learning samples per second.
    pub learn_sps: f64,
    /// End-to-end samples per second.
    pub total_sps: f64,
}

/// Measures `iterations` iterations (after one warm-up) for each thread count.
pub fn bench_train(
    cfg: &TrainConfig,
    threads: &[usize],
    iterations: usize,
) -> Result<Vec<TrainBenchRow>, TrainError> {
    let other = |e: &dyn std::fmt::Display| TrainError::Other(e.to_string());
    let robot = Arc::new(Robot::load_default().map_err(|e| other(&e))?);
    let lib = GaitLibrary::load(&chase_env::config::resolve(&cfg.library), &robot)
        .map_err(|e| other(&e))?;
    let mut rows = vec![];
    for &t in threads {
        tch::set_num_threads(t as i32);
        tch::manual_seed(cfg.seed as i64);
        let dr = cfg.randomize.then(DomainRandomization::default);
        let mut env = RunningTask::new(
            robot.clone(),
            lib.clone(),
            cfg.task.clone(),
            cfg.num_envs,
            t,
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
        runner.iterate(&mut env, &mut ppo);
        let (mut ct, mut lt) = (0.0, 0.0);
        let batch = (cfg.num_envs * cfg.steps_per_env) as f64;
        for _ in 0..iterations {
            let s = runner.iterate(&mut env, &mut ppo);
            ct += batch / s.collect_sps;
            lt += batch / s.learn_sps;
        }
        let n = batch * iterations as f64;
        rows.push(TrainBenchRow {
            threads: t,
            num_envs: cfg.num_envs,
            collect_sps: n / ct,
            learn_sps: n / lt,
            total_sps: n / (ct + lt),
        });
    }
    Ok(rows)
}
