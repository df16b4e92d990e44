//! The running task (paper section IV) as a `VecEnv` over the batched
//! G1: a thin composition of its concerns, one file each.
//!
//! - [`config`]: the settings and reward weights (`[task]`, `[task.rewards]`);
//! - [`outputs`]: the 51 CLF outputs in the latched stance-foot frame, `eta`, `V`;
//! - [`observations`]: the declared actor and critic observation terms;
//! - [`rewards`]: the declared reward terms;
//! - [`commands`]: command draws, resampling, heading and lateral P control;
//! - [`replay`]: recorded stack commands for a share of the episodes, open loop;
//! - [`drive`]: closed-loop commands for a share of the environments (the autonomy
//!   stack on virtual courses, `chase_autonomy::drive`);
//! - [`terminations`]: failures and the time limit;
//! - [`state`]: the per-environment state and the snapshot of an exact resume.
//!
//! A policy step: actions become PD targets, the simulations step, then per environment
//! the reference at the new phase, the outputs, `V`, the reward terms and the
//! terminations are computed in parallel; finished episodes reset on the reference (a
//! random node of the gait's two-step cycle), the others resample their command when due
//! and latch the stance frame when the reference enters a new single support.
use crate::batch::{BatchConfig, BatchError, BatchedSim};
use crate::gait::GaitLibrary;
use crate::randomize::DomainRandomization;
use crate::robot::Robot;
use crate::spatial::{heading_velocity, yaw_of};
use crate::vec_env::{StepOutput, VecEnv};
use mujoco_sys::ObjType;
use rayon::prelude::*;
use std::sync::Arc;

pub mod commands;
pub mod config;
pub mod drive;
pub mod lateral;
pub mod observations;
pub mod outputs;
pub mod replay;
pub mod resets;
pub mod rewards;
pub mod state;
pub mod terminations;

pub use config::{
    LateralSteps, LinearVelocityObservation, Replay, RewardConfig, Sidestep, TaskConfig, Weave,
};
pub use observations::{ACTOR_OBS, ACTOR_TERMS, CRITIC_OBS, CRITIC_TERMS};
pub use outputs::{adjust_reference, clf_p, clf_weights, mimic_errors, NUM_JOINTS, NUM_OUTPUTS};
pub use rewards::{reward_term_names, REWARD_TERMS};
pub use state::TaskSnapshot;
pub use terminations::{episode_end_names, EpisodeEnds, TERMINATION_TERMS};

use outputs::{actual_outputs, desired_outputs, eta, reference_at, Clf};
use state::{EnvTask, Outputs};

/// Errors of the running task.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// A snapshot that does not fit this task.
    #[error("task snapshot: {0}")]
    Snapshot(String),
    /// The simulations refused their snapshot.
    #[error(transparent)]
    Batch(#[from] BatchError),
}

/// The running task over a batch of G1 environments.
pub struct RunningTask {
    /// Settings.
    pub config: TaskConfig,
    sim: BatchedSim,
    library: GaitLibrary,
    frame_ids: Vec<usize>,
    frame_partners: Vec<usize>,
    roll_joints: Option<lateral::RollJoints>,
    clf: Clf,
    tasks: Vec<EnvTask>,
    non_foot_geoms: Vec<bool>,
    robot_geoms: Vec<bool>,
    leg_contacts: crate::clearance::LegContacts,
    /// How the episodes ended since the last [`RunningTask::take_episode_ends`].
    ends: terminations::EpisodeEnds,
    /// The replay group's recording (`task.replay`), once given.
    recording: Option<Arc<replay::CommandRecording>>,
    /// The closed-loop command source of the driven environments, once given.
    drive: Option<Arc<dyn drive::CommandDrive>>,
}

impl RunningTask {
    /// The task on `num_envs` environments with `library` as the reference.
    pub fn new(
        robot: Arc<Robot>,
        library: GaitLibrary,
        config: TaskConfig,
        num_envs: usize,
        threads: usize,
        seed: u64,
        dr: Option<DomainRandomization>,
    ) -> RunningTask {
        assert_eq!(
            robot.num_joints(),
            NUM_JOINTS,
            "the running task is written for the {NUM_JOINTS}-joint G1"
        );
        let sim = BatchedSim::new(
            robot.clone(),
            BatchConfig {
                num_envs,
                decimation: config.decimation,
                threads,
                seed,
            },
            dr,
        );
        let frame_ids = crate::gait::OUTPUT_FRAMES
            .iter()
            .map(|f| {
                robot
                    .model
                    .require_id(ObjType::Body, f)
                    .expect("output frame")
            })
            .collect();
        let feet: Vec<usize> = robot.foot_geoms.iter().flatten().copied().collect();
        let non_foot_geoms = (0..robot.model.ngeom())
            .map(|g| robot.model.geom_conaffinity()[g] != 0 && !feet.contains(&g))
            .collect();
        let robot_geoms = (0..robot.model.ngeom())
            .map(|g| robot.model.geom_bodyid()[g] != 0)
            .collect();
        let frame_partners = library.frame_partners();
        let roll_joints = lateral::RollJoints::of(&robot);
        let mut t = RunningTask {
            clf: Clf::default(),
            tasks: vec![EnvTask::default(); num_envs],
            config,
            sim,
            library,
            frame_ids,
            frame_partners,
            roll_joints,
            non_foot_geoms,
            robot_geoms,
            leg_contacts: crate::clearance::LegContacts::new(&robot),
            ends: terminations::EpisodeEnds::new(),
            recording: None,
            drive: None,
        };
        t.reset_all();
        t
    }

    /// The task with the replay group's recording (`task.replay`): every environment is
    /// reset again so that the first episodes draw the group too.
    pub fn with_command_replay(mut self, recording: replay::CommandRecording) -> RunningTask {
        self.recording = Some(Arc::new(recording));
        self.reset_all();
        self
    }

    /// The batched simulation.
    pub fn sim(&self) -> &BatchedSim {
        &self.sim
    }

    /// Saves every environment between policy steps; [`RunningTask::restore`] continues
    /// from it bit for bit.
    pub fn snapshot(&self) -> TaskSnapshot {
        TaskSnapshot {
            sim: self.sim.snapshot(),
            tasks: self.tasks.clone(),
        }
    }

    /// Restores a [`RunningTask::snapshot`] of a task with the same robot, library and
    /// number of environments.
    pub fn restore(&mut self, snapshot: &TaskSnapshot) -> Result<(), TaskError> {
        if snapshot.tasks.len() != self.tasks.len() {
            return Err(TaskError::Snapshot(format!(
                "{} saved environments for a task with {}",
                snapshot.tasks.len(),
                self.tasks.len()
            )));
        }
        self.sim.restore(&snapshot.sim)?;
        self.tasks = snapshot.tasks.clone();
        for t in &mut self.tasks {
            t.cache = None;
            t.reward_terms.resize(REWARD_TERMS.len(), 0.0);
        }
        Ok(())
    }

    /// Policy step (s).
    pub fn dt(&self) -> f64 {
        self.sim.policy_dt()
    }

    /// Mean of each weighted reward term ([`REWARD_TERMS`] order) over the environments at
    /// the last step.
    pub fn reward_terms(&self) -> Vec<f64> {
        let mut s = vec![0.0; REWARD_TERMS.len()];
        for t in &self.tasks {
            for (a, b) in s.iter_mut().zip(&t.reward_terms) {
                *a += b;
            }
        }
        let n = self.tasks.len().max(1) as f64;
        s.into_iter().map(|x| x / n).collect()
    }

    /// How the episodes ended since the last call (by failure term, then the time limit),
    /// and a fresh count.
    pub fn take_episode_ends(&mut self) -> terminations::EpisodeEnds {
        std::mem::replace(&mut self.ends, terminations::EpisodeEnds::new())
    }

    /// Squared output tracking error `sum_i (y_i - y_d,i)^2` over the 51 outputs (box-minus
    /// for orientations) at environment `i`'s current state (from the outputs `step`
    /// computed when they are cached).
    pub fn tracking_error(&self, i: usize) -> f64 {
        let (r, ya, dya) = match &self.tasks[i].cache {
            Some(c) => c.clone(),
            None => self.fresh_outputs(i),
        };
        let (yd, dyd) = desired_outputs(&r);
        eta(&ya, &dya, &yd, &dyd).iter().map(|(x, _)| x * x).sum()
    }

    /// The reference (adjusted when the config says so) and the actual outputs of
    /// environment `i`, computed afresh.
    fn fresh_outputs(&self, i: usize) -> Outputs {
        let robot = self.sim.robot();
        let t = &self.tasks[i];
        let g = self.command_gait(t.command[0]);
        let phi = t.phase(g, self.dt());
        let r = reference_at(
            g,
            phi,
            &robot.mirror,
            &self.frame_partners,
            &self.config,
            t.command,
            self.roll_joints.as_ref(),
        );
        let nv = robot.model.nv();
        let mut jac = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
        let (ya, dya) = actual_outputs(
            robot,
            self.sim.data(i),
            &self.frame_ids,
            &t.stance_frame(),
            &mut jac,
        );
        (r, ya, dya)
    }

    /// Sets environment `i`'s command (vx, vy, yaw rate) and holds it (no resampling, no
    /// heading control) until the episode ends.
    pub fn set_command(&mut self, i: usize, command: [f64; 3]) {
        let t = &mut self.tasks[i];
        t.command = command;
        t.vx_target = None;
        t.leave_command_groups();
        t.next_resample = f64::INFINITY;
        // The command picks the gait (and shapes an adjusted reference); the phase clock
        // carries over into it.
        t.cache = None;
        self.sync_gait(i);
    }

    /// Drops the outputs cached by `step` (the next `observe` recomputes them); for tests
    /// that check the cache against a fresh computation.
    pub fn clear_output_cache(&mut self) {
        self.tasks.iter_mut().for_each(|t| t.cache = None);
    }

    /// Planar velocity of environment `i`'s base in its heading frame and its yaw rate.
    pub fn base_velocity(&self, i: usize) -> [f64; 3] {
        let d = self.sim.data(i);
        let v = d.qvel();
        let [vx, vy] = heading_velocity(yaw_of(&d.qpos()[3..7]), v);
        [vx, vy, v[5]]
    }

    /// The leg clearance of every environment at its current state (m, negative: one leg
    /// inside the other), in parallel on the batch's pool.
    pub fn leg_clearances(&mut self, clearance: &crate::clearance::LegClearance) -> Vec<f64> {
        self.sim
            .map_envs(|_, model, state| clearance.measure(model, &mut state.data))
    }

    /// The CLF value V of every environment at its current state.
    pub fn clf_values(&self) -> Vec<f64> {
        (0..self.num_envs())
            .map(|i| {
                let (r, ya, dya) = self.fresh_outputs(i);
                let (yd, dyd) = desired_outputs(&r);
                self.clf.value(&eta(&ya, &dya, &yd, &dyd))
            })
            .collect()
    }

    /// The rewards and terminations of environment `t` after a physics step: returns
    /// (reward, the failure term that fired, timed out) and leaves the outputs in the cache.
    fn evaluate_env(&self, i: usize, t: &mut EnvTask) -> (f64, Option<usize>, bool) {
        let (robot, cfg, dt) = (self.sim.robot(), &self.config, self.dt());
        t.steps += 1;
        let d = self.sim.data(i);
        let g = self.command_gait(t.command[0]);
        let phi = t.phase(g, dt);
        let r = reference_at(
            g,
            phi,
            &robot.mirror,
            &self.frame_partners,
            cfg,
            t.command,
            self.roll_joints.as_ref(),
        );
        let nv = robot.model.nv();
        let mut jac = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
        let (ya, dya) = actual_outputs(robot, d, &self.frame_ids, &t.stance_frame(), &mut jac);
        let (yd, dyd) = desired_outputs(&r);
        let e = eta(&ya, &dya, &yd, &dyd);
        let v = self.clf.value(&e);
        let dv = if t.steps > 1 { v - t.prev_v } else { 0.0 };
        t.prev_v = v;
        let q = d.qpos();
        let yaw = yaw_of(&q[3..7]);
        let hv = heading_velocity(yaw, d.qvel());
        let measured = rewards::goal_filter(
            t.goal_filtered,
            [hv[0], hv[1], d.qvel()[5]],
            dt,
            cfg.rewards.goal_filter_s,
        );
        t.goal_filtered = Some(measured);
        if let Some(tau) = cfg.actor_linear_velocity.and_then(|o| o.error_integral_s) {
            let command = [t.command[0], t.command[1]];
            observations::velocity::update_error_integral(
                &mut t.velocity_error,
                tau,
                dt,
                command,
                hv,
            );
        }
        let inputs = rewards::RewardInputs {
            robot,
            data: d,
            config: &cfg.rewards,
            reference: &r,
            eta: &e,
            v,
            dv,
            goal_measured: measured,
            command: t.command,
            yaw_rate_command: commands::yaw_rate_command(cfg, t.heading_control, yaw, t.command[2]),
            action: &t.action,
            prev_action: &t.prev_action,
            foot_touchdown: t.foot_touchdown,
            non_foot_geoms: &self.non_foot_geoms,
            robot_geoms: &self.robot_geoms,
        };
        let mut terms = std::mem::take(&mut t.reward_terms);
        let total = rewards::evaluate(&inputs, &mut terms) * dt;
        t.reward_terms = terms;
        t.lag = terminations::update_lag(cfg, t.lag, t.command[0], hv[0], dt);
        let failed = terminations::failure(&terminations::TerminationInputs {
            config: cfg,
            qpos: q,
            lag: t.lag,
            leg_press: if cfg.max_leg_press_m > 0.0 {
                self.leg_contacts.deepest_press(d)
            } else {
                0.0
            },
        });
        let timeout = terminations::timed_out(cfg, t.steps, dt);
        t.cache = Some((r, ya, dya));
        (total, failed, timeout && failed.is_none())
    }

    /// Before a step, each environment's actor frame of the current state (the one
    /// `observe` gave the policy: the same noise draws) goes in front of its history
    /// (`task.actor_history`; nothing to do without one).
    fn record_frames(&mut self) {
        let history = self.config.actor_history;
        if history == 0 {
            return;
        }
        let mut tasks = std::mem::take(&mut self.tasks);
        let this = &*self;
        let (robot, dt, noise) = (this.sim.robot(), this.dt(), &this.config.noise);
        this.sim.pool().install(|| {
            tasks.par_iter_mut().enumerate().for_each(|(i, t)| {
                let phi = t.phase(this.command_gait(t.command[0]), dt);
                let d = this.sim.data(i);
                let inputs = observations::ObsInputs::actor(robot, d, t.command, &t.action, phi);
                let mut frame = [0.0f32; ACTOR_OBS];
                let mut rng = observation_rng(i, t);
                observations::write_observation(ACTOR_TERMS, &inputs, noise, &mut rng, &mut frame);
                observations::history::push(&mut t.past_frames, &frame, history);
            });
        });
        self.tasks = tasks;
    }

    /// Between steps of a running episode: the command resample when due, the lateral P(D)
    /// and heading P control (their outputs are the observed command), and the stance latch.
    fn advance_commands(&mut self, i: usize) {
        let t_now = self.tasks[i].steps as f64 * self.dt();
        self.replay_commands(i, t_now);
        if t_now >= self.tasks[i].next_resample {
            let mut rng = self.sim_rng(i);
            let cmd = commands::draw_velocity(&self.config, &mut rng);
            let next = t_now + commands::resample_delay(&self.config, &mut rng);
            let t = &mut self.tasks[i];
            match self.config.vx_rate_limit {
                Some(_) => {
                    t.command[1..].copy_from_slice(&cmd[1..]);
                    t.vx_target = Some(cmd[0]);
                }
                None => t.command = cmd,
            }
            t.next_resample = next;
            // Another command may pick another gait: the cached reference is stale, and
            // the phase clock carries over into the new gait.
            t.cache = None;
            self.sync_gait(i);
        }
        if let (Some(rate), Some(target)) = (self.config.vx_rate_limit, self.tasks[i].vx_target) {
            let max_step = rate * self.dt();
            let t = &mut self.tasks[i];
            t.command[0] = commands::slew(t.command[0], target, max_step);
            if t.command[0] == target {
                t.vx_target = None;
            }
            self.sync_gait(i);
        }
        if let Some(lateral) = self.tasks[i].lateral {
            let d = self.sim.data(i);
            let vy = commands::lateral_velocity(&self.config, lateral, d.qpos()[1], d.qvel()[1]);
            self.tasks[i].command[1] = vy;
        }
        self.weave_commands(i);
        if self.tasks[i].heading_control {
            // The heading P control's yaw rate is the command the policy sees (and the one
            // the goal term tracks).
            let yaw = yaw_of(&self.sim.data(i).qpos()[3..7]);
            self.tasks[i].command[2] = commands::yaw_rate_command(&self.config, true, yaw, 0.0);
        }
        self.latch(i, false);
    }
}

impl RunningTask {
    /// The replay group's command at episode time `t_now`: the recorded sample, clipped
    /// to the command ranges, the forward one as the rate limit's target when there is
    /// one; when the sequence has run out, the episode leaves the group and resamples at
    /// once. Nothing outside the group.
    pub(super) fn replay_commands(&mut self, i: usize, t_now: f64) {
        let (Some(rec), Some(state)) = (&self.recording, self.tasks[i].replay) else {
            return;
        };
        let sample = rec.at(state.sequence, state.start, t_now);
        let Some([vx, vy, wz]) = sample else {
            let t = &mut self.tasks[i];
            t.replay = None;
            t.next_resample = t_now;
            return;
        };
        self.hear_command(i, [vx, vy, wz]);
    }

    /// Environment `i` hears an outside `command` (a replayed sample, a drive's answer):
    /// each component clipped to the command ranges, the forward one as the rate limit's
    /// target when there is one, and no resample after it.
    pub(super) fn hear_command(&mut self, i: usize, [vx, vy, wz]: [f64; 3]) {
        let cfg = &self.config;
        let t = &mut self.tasks[i];
        let vx = vx.clamp(cfg.vx[0], cfg.vx[1]);
        match cfg.vx_rate_limit {
            Some(_) => t.vx_target = (t.command[0] != vx).then_some(vx),
            None => t.command[0] = vx,
        }
        t.command[1] = vy.clamp(cfg.vy[0], cfg.vy[1]);
        t.command[2] = wz.clamp(cfg.wz[0], cfg.wz[1]);
        t.next_resample = f64::INFINITY;
        self.sync_gait(i);
    }

    /// The weave group's switch when due and its pursuit's (vy, yaw rate), the command the
    /// policy sees; nothing outside that group.
    fn weave_commands(&mut self, i: usize) {
        let (Some(w), Some(state)) = (self.config.weave, self.tasks[i].weave) else {
            return;
        };
        let t_now = self.tasks[i].steps as f64 * self.dt();
        let state = if t_now >= state.next_switch {
            let side = if state.target_y > 0.0 { -1.0 } else { 1.0 };
            let mut rng = self.sim_rng(i);
            commands::weave_switch(&w, side, t_now, &mut rng)
        } else {
            state
        };
        let d = self.sim.data(i);
        let yaw = yaw_of(&d.qpos()[3..7]);
        let [vy, wz] = commands::weave_command(
            &self.config,
            &w,
            state.target_y,
            d.qpos()[1],
            yaw,
            self.tasks[i].command[0],
        );
        let t = &mut self.tasks[i];
        t.weave = Some(state);
        t.command[1] = vy;
        t.command[2] = wz;
    }
}

/// The observation noise stream of environment `i` at its current step (the actor's draws
/// first, then the critic's): the same state gives the same noisy observation.
fn observation_rng(i: usize, t: &EnvTask) -> rand_pcg::Pcg64Mcg {
    rand_pcg::Pcg64Mcg::new((i as u128) << 64 | t.steps as u128)
}

impl VecEnv for RunningTask {
    fn num_envs(&self) -> usize {
        self.sim.num_envs()
    }
    fn obs_dim(&self) -> usize {
        observations::velocity::actor_input_size(
            ACTOR_OBS,
            self.config.actor_history,
            self.config.actor_linear_velocity,
        )
    }
    fn critic_obs_dim(&self) -> usize {
        CRITIC_OBS
    }
    fn act_dim(&self) -> usize {
        self.sim.robot().num_joints()
    }

    fn reset_all(&mut self) {
        for i in 0..self.num_envs() {
            self.reset_env(i);
        }
    }

    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        let this = &*self;
        let robot = this.sim.robot();
        let dt = this.dt();
        let history = this.config.actor_history;
        this.sim.pool().install(|| {
            obs.par_chunks_mut(this.obs_dim())
                .zip(critic_obs.par_chunks_mut(CRITIC_OBS))
                .zip(this.tasks.par_iter())
                .enumerate()
                .for_each(|(i, ((o, co), t))| {
                    let d = this.sim.data(i);
                    let phi = t.phase(this.command_gait(t.command[0]), dt);
                    // The outputs `step` computed for this state, else computed here.
                    let outputs = t.cache.clone().unwrap_or_else(|| this.fresh_outputs(i));
                    let inputs = observations::inputs(robot, d, t, phi, &outputs);
                    let mut rng = observation_rng(i, t);
                    let noise = &this.config.noise;
                    let (now, rest) = o.split_at_mut(ACTOR_OBS);
                    let (past, tail) = rest.split_at_mut(ACTOR_OBS * history);
                    observations::write_observation(ACTOR_TERMS, &inputs, noise, &mut rng, now);
                    observations::write_observation(CRITIC_TERMS, &inputs, noise, &mut rng, co);
                    observations::history::write_past(now, &t.past_frames, history, past);
                    if let Some(v) = this.config.actor_linear_velocity {
                        let (estimate, integral) =
                            tail.split_at_mut(observations::velocity::LINEAR_VELOCITY_TERM.1);
                        observations::velocity::write_linear_velocity(
                            &inputs, v.noise, &mut rng, estimate,
                        );
                        if v.error_integral_s.is_some() {
                            observations::velocity::write_error_integral(
                                t.velocity_error,
                                integral,
                            );
                        }
                    }
                });
        });
    }

    fn step(&mut self, actions: &[f32]) -> StepOutput {
        let robot = self.sim.robot().clone();
        let nj = robot.num_joints();
        let n = self.num_envs();
        let mut targets = vec![0.0; n * nj];
        self.record_frames();
        for i in 0..n {
            let a: Vec<f64> = actions[i * nj..(i + 1) * nj]
                .iter()
                .map(|&x| x as f64)
                .collect();
            robot.action_to_targets(&a, &mut targets[i * nj..(i + 1) * nj]);
            let t = &mut self.tasks[i];
            t.prev_action = std::mem::replace(&mut t.action, a);
        }
        self.sim.step(&targets);
        let mut tasks = std::mem::take(&mut self.tasks);
        let this = &*self;
        let results: Vec<(f64, Option<usize>, bool)> = this.sim.pool().install(|| {
            tasks
                .par_iter_mut()
                .enumerate()
                .map(|(i, t)| this.evaluate_env(i, t))
                .collect()
        });
        self.tasks = tasks;
        let going_on: Vec<bool> = results
            .iter()
            .map(|(_, failed, timeout)| failed.is_none() && !timeout)
            .collect();
        let driven = self.drive_commands(&going_on);
        let mut out = StepOutput {
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
        };
        for (i, (r, failed, timeout)) in results.into_iter().enumerate() {
            out.rewards[i] = r as f32;
            out.dones[i] = failed.is_some() || timeout;
            out.timeouts[i] = timeout;
            match failed {
                Some(k) => self.ends.failures[k] += 1,
                None if timeout => self.ends.timeouts += 1,
                None => {}
            }
            if out.dones[i] {
                self.reset_env(i);
            } else {
                if let Some(c) = driven[i] {
                    self.hear_drive(i, c);
                }
                self.advance_commands(i);
            }
        }
        out
    }
}
