//! The batched environment core: N independent G1 simulations stepped in parallel.
//!
//! Each environment owns its `Data`, a seeded RNG, and its own copy of the model, into which
//! domain randomization writes its draws. A policy step writes joint targets
//! to the position servos and advances `decimation` physics steps; MuJoCo recomputes the
//! PD force inside every physics step. Environments never share mutable state, so the
//! result is the same bit for bit whatever the thread count.
use crate::randomize::{DomainRandomization, RandomizationSample};
use crate::robot::Robot;
use mujoco_sys::{Data, Model};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Per-environment RNG: PCG64 (MCG variant), seeded from (seed, env index).
pub type EnvRng = Pcg64Mcg;

/// A snapshot that does not fit the batch it is restored into.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// Another number of environments.
    #[error("{saved} saved environments for a batch of {batch}")]
    EnvCount {
        /// Saved.
        saved: usize,
        /// In the batch.
        batch: usize,
    },
    /// A state vector of another model.
    #[error("environment {env}: saved state has {saved} numbers, this model needs {needed}")]
    StateSize {
        /// Environment index.
        env: usize,
        /// Saved.
        saved: usize,
        /// Needed.
        needed: usize,
    },
}

/// Size and timing of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchConfig {
    /// Number of environments.
    pub num_envs: usize,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// Worker threads (rayon pool owned by the batch).
    pub threads: usize,
    /// Base seed.
    pub seed: u64,
}

/// The mutable part of one environment.
pub struct EnvState {
    /// Simulation state.
    pub data: Data,
    /// This environment's random stream.
    pub rng: EnvRng,
    /// The randomization drawn at the last reset.
    pub sample: Option<RandomizationSample>,
    /// Simulation time of the next push.
    pub next_push: f64,
    /// Pushes applied since the last reset.
    pub pushes: u32,
}

/// One environment: its own model when randomized, and its state.
pub struct EnvSlot {
    /// This environment's copy of the model (55 kB for the mesh-free G1); domain
    /// randomization writes its draws here. A private copy per environment also keeps
    /// the threads off each other's cache lines.
    model: Model,
    /// State.
    pub state: EnvState,
}

/// One environment saved between policy steps: its MuJoCo integration state
/// (`mjSTATE_INTEGRATION`: time, qpos, qvel, act, warm start, controls, applied forces, ...),
/// its RNG, its randomization draw and its push timer. With [`BatchedSim::restore`] it
/// resumes the environment bit for bit: everything `step` and the tasks read before the next
/// `mj_step` is either in it or recomputed from it (the poses, by `mj_kinematics` +
/// `mj_comPos`, as `step` leaves them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSnapshot {
    /// `mj_getState(.., mjSTATE_INTEGRATION)`.
    pub state: Vec<f64>,
    /// The environment's random stream.
    pub rng: EnvRng,
    /// The randomization in force.
    pub sample: Option<RandomizationSample>,
    /// Simulation time of the next push (None: never).
    pub next_push: Option<f64>,
    /// Pushes since the last reset.
    pub pushes: u32,
}

/// N environments of one robot.
pub struct BatchedSim {
    robot: Arc<Robot>,
    cfg: BatchConfig,
    dr: Option<DomainRandomization>,
    envs: Vec<EnvSlot>,
    pool: Arc<rayon::ThreadPool>,
}

/// The RNG of environment `index` under base `seed`.
pub fn env_rng(seed: u64, index: usize) -> EnvRng {
    // Distinct, well-mixed 64-bit seeds per environment (SplitMix-style constant).
    EnvRng::seed_from_u64(seed ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

impl BatchedSim {
    /// Creates `cfg.num_envs` environments at the default pose.
    pub fn new(robot: Arc<Robot>, cfg: BatchConfig, dr: Option<DomainRandomization>) -> BatchedSim {
        assert!(cfg.num_envs > 0 && cfg.decimation > 0 && cfg.threads > 0);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("chase-env-{i}"))
            .build()
            .map(Arc::new)
            .expect("rayon pool");
        let envs = (0..cfg.num_envs)
            .map(|i| EnvSlot {
                model: (*robot.model).clone(),
                state: EnvState {
                    data: Data::new(&robot.model),
                    rng: env_rng(cfg.seed, i),
                    sample: None,
                    next_push: f64::INFINITY,
                    pushes: 0,
                },
            })
            .collect();
        let mut sim = BatchedSim {
            robot,
            cfg,
            dr,
            envs,
            pool,
        };
        let (q, v) = (
            sim.robot.default_qpos.clone(),
            vec![0.0; sim.robot.model.nv()],
        );
        for i in 0..sim.cfg.num_envs {
            sim.reset(i, &q, &v);
        }
        sim
    }

    /// The robot.
    pub fn robot(&self) -> &Arc<Robot> {
        &self.robot
    }
    /// The model and state of environment `i`, for a reset written by hand.
    pub fn model_data_mut(&mut self, i: usize) -> (&Model, &mut Data) {
        let EnvSlot { model, state } = &mut self.envs[i];
        (model, &mut state.data)
    }
    /// The batch settings.
    pub fn config(&self) -> &BatchConfig {
        &self.cfg
    }
    /// The batch's thread pool. Running a whole rollout loop inside
    /// `pool.install(|| ...)` keeps the caller on a worker thread, so each `step` starts
    /// its parallel loop without waking a sleeping thread and waiting for it.
    pub fn pool(&self) -> Arc<rayon::ThreadPool> {
        self.pool.clone()
    }
    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }
    /// Policy step duration (s).
    pub fn policy_dt(&self) -> f64 {
        self.robot.model.timestep() * self.cfg.decimation as f64
    }
    /// State of environment `i`.
    pub fn env(&self, i: usize) -> &EnvState {
        &self.envs[i].state
    }
    /// The model environment `i` simulates with.
    pub fn model(&self, i: usize) -> &Model {
        &self.envs[i].model
    }
    /// The simulation state of environment `i`.
    pub fn data(&self, i: usize) -> &Data {
        &self.envs[i].state.data
    }

    /// Resets environment `i` to (qpos, qvel) at time 0 with the servos holding the given
    /// joint angles; redraws its randomization and push timer from its own RNG.
    pub fn reset(&mut self, i: usize, qpos: &[f64], qvel: &[f64]) {
        let robot = &self.robot;
        let EnvSlot { model, state: env } = &mut self.envs[i];
        if let Some(dr) = &self.dr {
            let s = dr.sample(robot.num_joints(), &mut env.rng);
            s.apply(robot, model);
            env.sample = Some(s);
            env.next_push = if dr.push.enabled {
                dr.next_push_interval(&mut env.rng)
            } else {
                f64::INFINITY
            };
        }
        env.pushes = 0;
        let model = &*model;
        env.data.reset(model);
        env.data.qpos_mut().copy_from_slice(qpos);
        env.data.qvel_mut().copy_from_slice(qvel);
        for (j, &a) in robot.qpos_adr.iter().enumerate() {
            env.data.ctrl_mut()[j] = qpos[a];
        }
        env.data.forward(model);
    }

    /// Saves every environment (see [`EnvSnapshot`]).
    pub fn snapshot(&self) -> Vec<EnvSnapshot> {
        let sig = mujoco_sys::StateSig::INTEGRATION;
        self.envs
            .iter()
            .map(|slot| {
                let mut state = vec![0.0; Data::state_size(&slot.model, sig)];
                slot.state.data.get_state(&slot.model, sig, &mut state);
                EnvSnapshot {
                    state,
                    rng: slot.state.rng.clone(),
                    sample: slot.state.sample.clone(),
                    next_push: slot
                        .state
                        .next_push
                        .is_finite()
                        .then_some(slot.state.next_push),
                    pushes: slot.state.pushes,
                }
            })
            .collect()
    }

    /// Restores every environment from `snapshots` (one per environment, from
    /// [`BatchedSim::snapshot`] on a batch of the same robot): the randomization is written
    /// into each model copy again, the state set, and the poses recomputed.
    pub fn restore(&mut self, snapshots: &[EnvSnapshot]) -> Result<(), BatchError> {
        if snapshots.len() != self.envs.len() {
            return Err(BatchError::EnvCount {
                saved: snapshots.len(),
                batch: self.envs.len(),
            });
        }
        let sig = mujoco_sys::StateSig::INTEGRATION;
        let robot = self.robot.clone();
        for (i, (slot, snap)) in self.envs.iter_mut().zip(snapshots).enumerate() {
            let size = Data::state_size(&slot.model, sig);
            if snap.state.len() != size {
                return Err(BatchError::StateSize {
                    env: i,
                    saved: snap.state.len(),
                    needed: size,
                });
            }
            slot.model = (*robot.model).clone();
            if let Some(s) = &snap.sample {
                s.apply(&robot, &mut slot.model);
            }
            let EnvSlot { model, state } = slot;
            state.data.set_state(model, sig, &snap.state);
            state.data.kinematics_com(model);
            state.rng = snap.rng.clone();
            state.sample = snap.sample.clone();
            state.next_push = snap.next_push.unwrap_or(f64::INFINITY);
            state.pushes = snap.pushes;
        }
        Ok(())
    }

    /// One policy step for every environment: `targets` holds `num_joints` joint targets
    /// per environment, back to back.
    pub fn step(&mut self, targets: &[f64]) {
        self.step_observed(targets, &|_, _, _| {});
    }

    /// [`BatchedSim::step`], calling `after_substep(env, model, data)` after every physics
    /// step of every environment (on the pool's threads): what only a substep shows, such as
    /// a brief contact, is seen.
    pub fn step_observed(
        &mut self,
        targets: &[f64],
        after_substep: &(dyn Fn(usize, &Model, &Data) + Sync),
    ) {
        let nj = self.robot.num_joints();
        assert_eq!(
            targets.len(),
            nj * self.envs.len(),
            "targets: num_envs x num_joints"
        );
        let decimation = self.cfg.decimation;
        let dr = self.dr.as_ref();
        let step_one = |i: usize, slot: &mut EnvSlot, t: &[f64]| {
            let EnvSlot { model, state: env } = slot;
            env.data.ctrl_mut().copy_from_slice(t);
            for _ in 0..decimation {
                env.data.step(model);
                after_substep(i, model, &env.data);
            }
            // mj_step leaves poses of the state before its last integration; tasks read
            // the current ones.
            env.data.kinematics_com(model);
            if let Some(dr) = dr {
                if env.data.time() >= env.next_push {
                    let m = dr.push.max_velocity;
                    let dvx = env.rng.random_range(-m..=m);
                    let dvy = env.rng.random_range(-m..=m);
                    env.data.qvel_mut()[0] += dvx;
                    env.data.qvel_mut()[1] += dvy;
                    env.pushes += 1;
                    env.next_push += dr.next_push_interval(&mut env.rng);
                }
            }
        };
        if self.cfg.threads == 1 {
            // One thread: step on the caller's thread, no hand-off to a worker.
            for (i, (slot, t)) in self.envs.iter_mut().zip(targets.chunks(nj)).enumerate() {
                step_one(i, slot, t);
            }
            return;
        }
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(targets.par_chunks(nj))
                .enumerate()
                .for_each(|(i, (slot, t))| step_one(i, slot, t));
        });
    }

    /// `f(index, model, state)` of every environment, computed in parallel on the batch's
    /// pool, in environment order.
    pub fn map_envs<R, F>(&mut self, f: F) -> Vec<R>
    where
        R: Send,
        F: Fn(usize, &Model, &mut EnvState) -> R + Sync + Send,
    {
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .enumerate()
                .map(|(i, slot)| {
                    let EnvSlot { model, state } = slot;
                    f(i, model, state)
                })
                .collect()
        })
    }

    /// Runs `f(index, model, state)` on every environment in parallel on the batch's
    /// pool (for tasks that compute observations or rewards per environment).
    pub fn for_each_env<F>(&mut self, f: F)
    where
        F: Fn(usize, &Model, &mut EnvState) + Sync + Send,
    {
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut().enumerate().for_each(|(i, slot)| {
                let EnvSlot { model, state } = slot;
                f(i, model, state)
            })
        });
    }
}
