//! `chase bench sim`: raw `mj_step` against the batched environment, on one and two
//! threads, for the chosen and the full-collision model.
//!
//! Protocol (same for every row): episodes of `episode_s` from the default pose with the
//! servos holding it (the running gains let the G1 sag and topple within about 2 s, so an
//! episode covers standing, falling and lying contacts), reset at each episode end.
use crate::batch::{BatchConfig, BatchedSim};
use crate::randomize::DomainRandomization;
use crate::robot::Robot;
use mujoco_sys::Data;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Benchmark settings.
#[derive(Debug, Clone, Serialize)]
pub struct SimBenchConfig {
    /// Environments in the batch.
    pub num_envs: usize,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// Simulated seconds per environment per measurement.
    pub seconds: f64,
    /// Episode length before a reset (s).
    pub episode_s: f64,
}

/// One measured row.
#[derive(Debug, Clone, Serialize)]
pub struct SimBenchRow {
    /// What was measured.
    pub name: String,
    /// Physics timestep (s).
    pub timestep: f64,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// Threads.
    pub threads: usize,
    /// Physics steps per wall second (all environments together).
    pub physics_steps_per_s: f64,
    /// Policy steps per wall second (all environments together).
    pub policy_steps_per_s: f64,
    /// Wall microseconds per physics step (per core: multiply by threads).
    pub us_per_physics_step: f64,
    /// Mean active contacts per physics step.
    pub mean_contacts: f64,
    /// Simulated seconds per wall second, all environments together.
    pub real_time_factor: f64,
}

/// Raw `mj_step` on one thread, one `Data`, with the protocol's resets.
pub fn raw_mj_step(robot: &Robot, cfg: &SimBenchConfig) -> SimBenchRow {
    let m = &robot.model;
    let mut d = Data::new(m);
    let dt = m.timestep();
    let per_episode = (cfg.episode_s / dt).round() as usize;
    let total = (cfg.seconds * cfg.num_envs as f64 / dt).round() as usize;
    let reset = |d: &mut Data| {
        d.reset(m);
        d.qpos_mut().copy_from_slice(&robot.default_qpos);
        d.ctrl_mut().copy_from_slice(&robot.default_joint_pos);
        d.forward(m);
    };
    reset(&mut d);
    let mut contacts = 0usize;
    let t0 = Instant::now();
    for k in 0..total {
        if k % per_episode == 0 && k > 0 {
            reset(&mut d);
        }
        d.step(m);
        contacts += d.contacts().len();
    }
    let wall = t0.elapsed().as_secs_f64();
    row(
        "raw mj_step",
        dt,
        cfg.decimation,
        1,
        total as f64,
        wall,
        contacts as f64 / total as f64,
    )
}

fn row(
    name: &str,
    dt: f64,
    dec: usize,
    threads: usize,
    steps: f64,
    wall: f64,
    contacts: f64,
) -> SimBenchRow {
    SimBenchRow {
        name: name.to_string(),
        timestep: dt,
        decimation: dec,
        threads,
        physics_steps_per_s: steps / wall,
        policy_steps_per_s: steps / wall / dec as f64,
        us_per_physics_step: wall * 1e6 / steps,
        mean_contacts: contacts,
        real_time_factor: steps * dt / wall,
    }
}

/// The batched environment with `threads` workers, optionally with domain randomization.
pub fn batched(
    robot: &Arc<Robot>,
    cfg: &SimBenchConfig,
    threads: usize,
    dr: Option<DomainRandomization>,
    name: &str,
) -> SimBenchRow {
    let mut sim = BatchedSim::new(
        robot.clone(),
        BatchConfig {
            num_envs: cfg.num_envs,
            decimation: cfg.decimation,
            threads,
            seed: 1,
        },
        dr,
    );
    let targets: Vec<f64> = (0..cfg.num_envs)
        .flat_map(|_| robot.default_joint_pos.iter().copied())
        .collect();
    let policy_dt = sim.policy_dt();
    let per_episode = (cfg.episode_s / policy_dt).round() as usize;
    let total = (cfg.seconds / policy_dt).round() as usize;
    let q0 = robot.default_qpos.clone();
    let v0 = vec![0.0; robot.model.nv()];
    let pool = sim.pool();
    let t0 = Instant::now();
    // The loop runs on the batch's pool, as a training rollout does.
    let contacts = pool.install(|| {
        let mut contacts = 0usize;
        for k in 0..total {
            if k % per_episode == 0 && k > 0 {
                for i in 0..cfg.num_envs {
                    sim.reset(i, &q0, &v0);
                }
            }
            sim.step(&targets);
            // Sampled once per policy step to keep the counting off the hot path.
            contacts += (0..cfg.num_envs)
                .map(|i| sim.data(i).contacts().len())
                .sum::<usize>();
        }
        contacts
    });
    let wall = t0.elapsed().as_secs_f64();
    let steps = (total * cfg.decimation * cfg.num_envs) as f64;
    row(
        name,
        robot.model.timestep(),
        cfg.decimation,
        threads,
        steps,
        wall,
        contacts as f64 / (total * cfg.num_envs) as f64,
    )
}
