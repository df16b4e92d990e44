//! `chase bench sim`: raw `mj_step` against the batched environment, on one and two
//! threads, for the chosen and the full-collision model.
//!
//! Protocol (same for every row): episodes of `episode_s` from the default pose with the
//! servos holding it (the running gains let the G1 sag and topple within about 2 s, so an
//! episode covers standing, falling and lying contacts), reset at each episode end.
//! [`sim_bench`] runs the whole table ([`SIM_BENCH_ROWS`]) with interleaved repetitions.
use crate::batch::{BatchConfig, BatchedSim};
use crate::config::{FootCollision, RobotConfig};
use crate::randomize::DomainRandomization;
use crate::robot::{Robot, RobotError};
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

/// The rows of [`sim_bench`], in order: the chosen model (raw `mj_step`; the environment on
/// 1 and 2 threads; with domain randomization; with joint friction too) and mjlab's capsule
/// feet (raw; the environment on 1 and 2 threads).
pub const SIM_BENCH_ROWS: [&str; 10] = [
    "chosen: raw mj_step",
    "chosen: env",
    "chosen: env",
    "chosen: env + DR",
    "chosen: env + DR + joint friction",
    "mjlab capsule feet: raw mj_step",
    "mjlab capsule feet: env",
    "mjlab capsule feet: env",
    "chosen, no self-collision: raw mj_step",
    "chosen, no self-collision: env",
];

/// Throughput ratios between rows of [`sim_bench`] (physics steps per second).
#[derive(Debug, Clone, Serialize)]
pub struct SimBenchRatios {
    /// Chosen model: the environment on 1 thread over raw `mj_step`.
    pub chosen_env1_over_raw: f64,
    /// Chosen model: the environment on 2 threads over 1 thread.
    pub chosen_env2_over_env1: f64,
    /// Chosen model, 2 threads: with domain randomization over without.
    #[serde(rename = "chosen_envDR_over_env2")]
    pub chosen_env_dr_over_env2: f64,
    /// Chosen model, 2 threads: with joint friction too over domain randomization alone.
    #[serde(rename = "chosen_envDRfriction_over_envDR")]
    pub chosen_env_dr_friction_over_env_dr: f64,
    /// Capsule feet: the environment on 1 thread over raw `mj_step`.
    pub capsules_env1_over_raw: f64,
    /// Capsule feet: the environment on 2 threads over 1 thread.
    pub capsules_env2_over_env1: f64,
    /// Raw `mj_step`: the chosen model over capsule feet.
    pub chosen_raw_over_capsules_raw: f64,
    /// Raw `mj_step`: the chosen model over the same without self-collision (its cost).
    pub chosen_raw_over_no_self_collision_raw: f64,
    /// The environment on 2 threads: the chosen model over the same without self-collision.
    pub chosen_env2_over_no_self_collision_env2: f64,
}

/// Result of [`sim_bench`].
#[derive(Debug, Clone, Serialize)]
pub struct SimBenchReport {
    /// Per row of [`SIM_BENCH_ROWS`], the repetition with the median physics throughput.
    pub rows: Vec<SimBenchRow>,
    /// Ratios between the rows.
    pub ratios: SimBenchRatios,
}

fn named(mut row: SimBenchRow, name: &str) -> SimBenchRow {
    row.name = name.to_string();
    row
}

/// The `chase bench sim` table: the rows of [`SIM_BENCH_ROWS`] for the robot of `config`
/// (its timestep as given) and for the same robot with mjlab's capsule feet, `reps`
/// interleaved repetitions (this VM's speed drifts by +-20 % over seconds, so back-to-back
/// rows would compare different machine states), the median repetition per row.
/// `progress(done, seconds_left)` is called after each repetition with an estimate of the
/// time left.
///
/// # Panics
/// If `reps` is 0.
pub fn sim_bench(
    config: &RobotConfig,
    bench: &SimBenchConfig,
    reps: usize,
    mut progress: impl FnMut(usize, f64),
) -> Result<SimBenchReport, RobotError> {
    assert!(reps >= 1, "sim_bench: reps must be >= 1");
    let bc = bench;
    let mut capsules = config.clone();
    capsules.collision.feet = FootCollision::Capsules;
    let mut no_self = config.clone();
    no_self.collision.self_collision = crate::config::SelfCollision::None;
    let chosen = Arc::new(Robot::build(config.clone())?);
    let capsules = Arc::new(Robot::build(capsules)?);
    let no_self = Arc::new(Robot::build(no_self)?);
    let friction = DomainRandomization {
        joint_frictionloss: [0.0, 0.3],
        ..Default::default()
    };
    let n = SIM_BENCH_ROWS;
    type Job<'a> = Box<dyn Fn() -> SimBenchRow + 'a>;
    let jobs: Vec<Job> = vec![
        Box::new(|| named(raw_mj_step(&chosen, bc), n[0])),
        Box::new(|| batched(&chosen, bc, 1, None, n[1])),
        Box::new(|| batched(&chosen, bc, 2, None, n[2])),
        Box::new(|| batched(&chosen, bc, 2, Some(DomainRandomization::default()), n[3])),
        Box::new(|| batched(&chosen, bc, 2, Some(friction.clone()), n[4])),
        Box::new(|| named(raw_mj_step(&capsules, bc), n[5])),
        Box::new(|| batched(&capsules, bc, 1, None, n[6])),
        Box::new(|| batched(&capsules, bc, 2, None, n[7])),
        Box::new(|| named(raw_mj_step(&no_self, bc), n[8])),
        Box::new(|| batched(&no_self, bc, 2, None, n[9])),
    ];
    let mut runs: Vec<Vec<SimBenchRow>> = vec![Vec::new(); jobs.len()];
    for rep in 0..reps {
        let t0 = Instant::now();
        for (i, job) in jobs.iter().enumerate() {
            runs[i].push(job());
        }
        progress(
            rep + 1,
            t0.elapsed().as_secs_f64() * (reps - rep - 1) as f64,
        );
    }
    let rows: Vec<SimBenchRow> = runs
        .into_iter()
        .map(|mut r| {
            r.sort_by(|a, b| a.physics_steps_per_s.total_cmp(&b.physics_steps_per_s));
            r.swap_remove(r.len() / 2)
        })
        .collect();
    let ratio = |a: usize, b: usize| rows[a].physics_steps_per_s / rows[b].physics_steps_per_s;
    let ratios = SimBenchRatios {
        chosen_env1_over_raw: ratio(1, 0),
        chosen_env2_over_env1: ratio(2, 1),
        chosen_env_dr_over_env2: ratio(3, 2),
        chosen_env_dr_friction_over_env_dr: ratio(4, 3),
        capsules_env1_over_raw: ratio(6, 5),
        capsules_env2_over_env1: ratio(7, 6),
        chosen_raw_over_capsules_raw: ratio(0, 5),
        chosen_raw_over_no_self_collision_raw: ratio(0, 8),
        chosen_env2_over_no_self_collision_env2: ratio(2, 9),
    };
    Ok(SimBenchReport { rows, ratios })
}
