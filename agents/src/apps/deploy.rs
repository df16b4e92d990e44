//! Running an exported policy from its file alone, as an outside client would: the robot
//! config, the policy's metadata (PD law, phase clock, running start) and nothing else, no
//! gait library and no task. The cargo sim-to-sim suite (`tests/sim_to_sim_policies.rs`)
//! and `scripts/run_policy_mujoco.py` (the same loop in Python MuJoCo) run policies this way.
//!
//! Per policy step of every robot: the actor observation from the declared actor terms
//! (no noise) with the command `(speed, 0, 0)` and the phase
//! `phi = ((t + phase_0 T) / T) mod 1` of the trained gait nearest the speed, the policy's
//! action, the PD targets `q_default + scale a`, `policy_dt / physics_dt` physics steps.
use crate::error::TrainError;
use crate::eval::{ClearanceMeter, MeanStd};
use crate::export::Policy;
use chase_env::batch::{BatchConfig, BatchedSim};
use chase_env::spatial::{heading_velocity, yaw_of};
use chase_env::task::observations::history::{stacked_size, FrameHistory};
use chase_env::task::observations::velocity::{
    update_error_integral, write_error_integral, write_linear_velocity, LINEAR_VELOCITY_TERM,
};
use chase_env::task::observations::{write_observation, ObsInputs};
use chase_env::task::{ACTOR_OBS, ACTOR_TERMS};
use chase_env::video::{RobotVideo, VideoConfig, VideoSummary};
use chase_env::{DomainRandomization, Robot};
use serde::Serialize;
use std::sync::Arc;

/// Pelvis height below which a deployed robot counts as fallen (the training termination).
pub const FALL_HEIGHT_M: f64 = 0.25;

/// Smallest upright component of the pelvis's z axis (its world z, `cos` of the tilt) of
/// a robot that is up: below it (a tilt over 60 degrees) the robot counts as fallen.
pub const FALL_UPRIGHT_MIN: f64 = 0.5;

/// Whether a robot at `qpos` is down: pelvis below [`FALL_HEIGHT_M`], tilted by more than
/// 60 degrees ([`FALL_UPRIGHT_MIN`]), or a non-finite state. For a unit quaternion
/// `(w, x, y, z)` the pelvis z axis's world z is `1 - 2 (x^2 + y^2)`. The tilt catches a
/// robot on its hands and knees, whose pelvis can stay above 0.25 m: a course run at
/// 3 m/s once ended as a 36 s "timeout" with the G1 on all fours from 5 s on.
pub fn fallen(qpos: &[f64]) -> bool {
    let upright = chase_env::task::terminations::pelvis_upright(qpos);
    qpos[2] < FALL_HEIGHT_M || upright < FALL_UPRIGHT_MIN || !qpos.iter().all(|x| x.is_finite())
}

/// What a deployed run measured.
#[derive(Debug, Clone, Serialize)]
pub struct DeployResult {
    /// Commanded forward speed (m/s).
    pub speed: f64,
    /// Robots.
    pub envs: usize,
    /// Seconds run.
    pub seconds: f64,
    /// Physics timestep (s) and physics steps per policy step.
    pub physics_dt: f64,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// Sliding friction of the foot geoms (the robot config's `collision.foot_friction`;
    /// the Table I randomization leaves it as it is).
    pub foot_friction: f64,
    /// Robots that fell (pelvis below [`FALL_HEIGHT_M`]).
    pub falls: usize,
    /// Per robot up at the end, the mean forward speed (heading frame) over the last 5 s.
    pub final_speed: MeanStd,
    /// Largest |final speed - command| over the robots up (None when every robot fell).
    pub worst_speed_error: Option<f64>,
    /// Leg clearance while up.
    pub leg_clearance: crate::eval::ClearanceStats,
}

/// Where a deployed run starts: the policy's trained gait nearest the commanded speed, its
/// running start nearest it (a state and its phase), and the physics steps per policy
/// step, each checked against the robot.
#[derive(Debug, Clone)]
pub struct DeployStart {
    /// The trained gait the phase clock runs on.
    pub gait: crate::export::TrainedGait,
    /// Phase of the start state, in [0, 1).
    pub phase: f64,
    /// The start state.
    pub qpos: Vec<f64>,
    /// Its velocity.
    pub qvel: Vec<f64>,
    /// Physics steps per policy step.
    pub decimation: usize,
}

impl DeployStart {
    /// The start of `policy` on `robot` for the forward command `speed`.
    pub fn new(policy: &Policy, robot: &Robot, speed: f64) -> Result<DeployStart, TrainError> {
        let meta = &policy.metadata;
        let dep = meta.deployment.as_ref().ok_or_else(|| {
            TrainError::Refused(format!(
                "policy {}: its metadata (format {}) has no deployment record: export it again",
                policy.path, meta.format
            ))
        })?;
        // The gait and start the command picks inside the policy's forward range.
        let range = dep.command_ranges[0];
        let gait = chase_env::gait::nearest_within(&dep.gaits, speed, range, |g| g.speed)
            .map(|i| &dep.gaits[i])
            .ok_or_else(|| {
                TrainError::Refused(format!("policy {}: lists no trained gait", policy.path))
            })?;
        let start = chase_env::gait::nearest_within(&dep.running_starts, speed, range, |s| s.speed)
            .map(|i| &dep.running_starts[i])
            .ok_or_else(|| {
                TrainError::Refused(format!("policy {}: lists no running start", policy.path))
            })?;
        let physics_dt = robot.model.timestep();
        let ratio = meta.policy_dt / physics_dt;
        let decimation = ratio.round() as usize;
        if decimation == 0 || (ratio - decimation as f64).abs() > 1e-6 {
            return Err(TrainError::Refused(format!(
                "policy {}: the robot's physics timestep {physics_dt} s (its config's `sim.timestep`, --robot) does not divide the policy's control step {} s",
                policy.path, meta.policy_dt
            )));
        }
        if start.qpos.len() != robot.model.nq() || start.qvel.len() != robot.model.nv() {
            return Err(TrainError::Refused(format!(
                "policy {}: the running start has {} / {} numbers, the robot needs nq {} / nv {}",
                policy.path,
                start.qpos.len(),
                start.qvel.len(),
                robot.model.nq(),
                robot.model.nv()
            )));
        }
        Ok(DeployStart {
            gait: gait.clone(),
            phase: start.phase,
            qpos: start.qpos.clone(),
            qvel: start.qvel.clone(),
            decimation,
        })
    }

    /// The same gait and rate from the default standing pose at rest, at phase 0.
    pub fn standing(&self, robot: &Robot) -> DeployStart {
        DeployStart {
            phase: 0.0,
            qpos: robot.default_qpos.clone(),
            qvel: vec![0.0; robot.model.nv()],
            ..self.clone()
        }
    }

    /// `envs` copies of `robot` (randomized by `dr`, seeded by `seed`), each at the start
    /// state.
    pub fn sim(
        &self,
        robot: Arc<Robot>,
        envs: usize,
        threads: usize,
        seed: u64,
        dr: Option<DomainRandomization>,
    ) -> BatchedSim {
        let mut sim = BatchedSim::new(
            robot,
            BatchConfig {
                num_envs: envs,
                decimation: self.decimation,
                threads,
                seed,
            },
            dr,
        );
        for i in 0..envs {
            sim.reset(i, &self.qpos, &self.qvel);
        }
        sim
    }
}

/// The buffers of one policy step of a batch of deployed robots: this step's actor
/// frames, their histories, the stacked observations, the last actions (the next
/// observation reads them), the PD targets and, for the policies that read one, the
/// velocity error integral of each robot.
pub struct PolicyStep {
    frames: Vec<f32>,
    history: FrameHistory,
    /// Per policy that reads one (`velocity_error_integral_s`; None for the others), per
    /// robot: the error integral `zeta`, updated whichever policy a robot runs, so that a
    /// switch finds it current.
    error_integrals: Vec<Option<Vec<[f64; 2]>>>,
    /// The commands of the last step (None before the first).
    last_commands: Option<Vec<[f64; 3]>>,
    obs: Vec<f32>,
    actions: Vec<f64>,
    targets: Vec<f64>,
    no_rng: rand_pcg::Pcg64Mcg,
    non_finite: bool,
}

impl PolicyStep {
    /// Whether a policy has returned a non-finite action since these buffers were made
    /// (the PD targets then carry it into the physics).
    pub fn non_finite_actions(&self) -> bool {
        self.non_finite
    }

    /// Robot `robot`'s velocity error integral `zeta` as policy `policy` (an index into
    /// the policies of [`PolicyStep::for_policies`]) reads it at the last step; None when
    /// that policy reads none.
    pub fn error_integral(&self, policy: usize, robot: usize) -> Option<[f64; 2]> {
        self.error_integrals
            .get(policy)?
            .as_ref()?
            .get(robot)
            .copied()
    }

    /// Zeroed buffers for `envs` robots with `joints` actuated joints driven by
    /// `policies`, keeping as many past frames as the longest `observation_history` among
    /// them.
    pub fn for_policies(envs: usize, joints: usize, policies: &[Policy]) -> PolicyStep {
        let history = policies
            .iter()
            .map(|p| p.metadata.observation_history)
            .max()
            .unwrap_or(0);
        PolicyStep {
            frames: vec![0.0; envs * ACTOR_OBS],
            history: FrameHistory::new(envs, ACTOR_OBS, history),
            error_integrals: policies
                .iter()
                .map(|p| {
                    let reads = p.metadata.velocity_error_integral_s.is_some();
                    reads.then(|| vec![[0.0; 2]; envs])
                })
                .collect(),
            last_commands: None,
            obs: vec![],
            actions: vec![0.0; envs * joints],
            targets: vec![0.0; envs * joints],
            no_rng: rand_pcg::Pcg64Mcg::new(0),
            non_finite: false,
        }
    }

    /// One policy step of every robot of `sim`: the actor observation (no noise) with
    /// `command` and phase `phi`, `policy`'s actions, the PD targets `q_default + scale a`,
    /// and the physics steps of one policy step.
    pub fn step(
        &mut self,
        policy: &Policy,
        robot: &Robot,
        sim: &mut BatchedSim,
        command: [f64; 3],
        phi: f64,
    ) {
        self.step_observed(policy, robot, sim, command, phi, &|_, _, _| {});
    }

    /// [`PolicyStep::step`] with `after_substep` called after every physics step
    /// ([`BatchedSim::step_observed`]).
    pub fn step_observed(
        &mut self,
        policy: &Policy,
        robot: &Robot,
        sim: &mut BatchedSim,
        command: [f64; 3],
        phi: f64,
        after_substep: &(dyn Fn(usize, &mujoco_sys::Model, &mujoco_sys::Data) + Sync),
    ) {
        let n = sim.num_envs();
        self.step_each(
            std::slice::from_ref(policy),
            &vec![0; n],
            robot,
            sim,
            &vec![command; n],
            &vec![phi; n],
            after_substep,
        );
    }

    /// One policy step with a policy, command and phase per robot: robot `i`
    /// runs `policies[which[i]]` on `commands[i]` at phase `phis[i]` (each policy that some
    /// robot runs acts on the whole batch once; its rows go to its robots).
    #[allow(clippy::too_many_arguments)]
    pub fn step_each(
        &mut self,
        policies: &[Policy],
        which: &[usize],
        robot: &Robot,
        sim: &mut BatchedSim,
        commands: &[[f64; 3]],
        phis: &[f64],
        after_substep: &(dyn Fn(usize, &mujoco_sys::Model, &mujoco_sys::Data) + Sync),
    ) {
        let (nj, n) = (robot.num_joints(), sim.num_envs());
        // The error integrals move by the step that ended here (zeta_0 = 0 at the first).
        if let Some(last) = &self.last_commands {
            for (zetas, policy) in self.error_integrals.iter_mut().zip(policies) {
                let (Some(zetas), Some(tau)) = (zetas, policy.metadata.velocity_error_integral_s)
                else {
                    continue;
                };
                for (i, zeta) in zetas.iter_mut().enumerate() {
                    let d = sim.data(i);
                    let v = heading_velocity(yaw_of(&d.qpos()[3..7]), d.qvel());
                    let c = [last[i][0], last[i][1]];
                    update_error_integral(zeta, tau, policy.metadata.policy_dt, c, v);
                }
            }
        }
        self.last_commands = Some(commands.to_vec());
        for i in 0..n {
            let a = &self.actions[i * nj..(i + 1) * nj];
            let inputs = ObsInputs::actor(robot, sim.data(i), commands[i], a, phis[i]);
            let row = &mut self.frames[i * ACTOR_OBS..(i + 1) * ACTOR_OBS];
            write_observation(ACTOR_TERMS, &inputs, &[0.0; 4], &mut self.no_rng, row);
        }
        for (p, policy) in policies.iter().enumerate() {
            if !which.contains(&p) {
                continue;
            }
            // The policy's input: each robot's frame and as many past frames as it observes.
            // The linear-velocity estimate after them when it reads one (exact here: the
            // protocols run without observation noise).
            let h = policy.metadata.observation_history;
            let stacked = stacked_size(ACTOR_OBS, h);
            let d = policy.metadata.obs_dim();
            self.obs.resize(n * d, 0.0);
            for i in 0..n {
                let frame = &self.frames[i * ACTOR_OBS..(i + 1) * ACTOR_OBS];
                let (head, tail) = self.obs[i * d..(i + 1) * d].split_at_mut(stacked);
                self.history.stack(i, frame, h, head);
                if policy.metadata.observes_linear_velocity() {
                    let a = &self.actions[i * nj..(i + 1) * nj];
                    let inputs = ObsInputs::actor(robot, sim.data(i), commands[i], a, phis[i]);
                    let (estimate, integral) = tail.split_at_mut(LINEAR_VELOCITY_TERM.1);
                    write_linear_velocity(&inputs, 0.0, &mut self.no_rng, estimate);
                    if let Some(zetas) = &self.error_integrals[p] {
                        write_error_integral(zetas[i], integral);
                    }
                }
            }
            let out = policy.act(&self.obs);
            self.non_finite |= out.iter().any(|a| !a.is_finite());
            for i in (0..sim.num_envs()).filter(|&i| which[i] == p) {
                for j in 0..nj {
                    self.actions[i * nj + j] = out[i * nj + j] as f64;
                }
            }
        }
        for i in 0..n {
            self.history
                .push(i, &self.frames[i * ACTOR_OBS..(i + 1) * ACTOR_OBS]);
            robot.action_to_targets(
                &self.actions[i * nj..(i + 1) * nj],
                &mut self.targets[i * nj..(i + 1) * nj],
            );
        }
        sim.step_observed(&self.targets, after_substep);
    }
}

/// Runs `policy` on `envs` copies of `robot` (randomized by `dr`, seeded by `seed`) from
/// its running start on the gait nearest `speed`, commanded `(speed, 0, 0)` for `seconds`.
#[allow(clippy::too_many_arguments)]
pub fn run_deployed(
    policy: &Policy,
    robot: Arc<Robot>,
    speed: f64,
    envs: usize,
    seconds: f64,
    dr: Option<DomainRandomization>,
    threads: usize,
    seed: u64,
) -> Result<DeployResult, TrainError> {
    run_deployed_video(policy, robot, speed, envs, seconds, dr, threads, seed, None).map(|(r, _)| r)
}

/// [`run_deployed`], and with `video` an MP4 of the first robot (until it falls) and its
/// filmstrip, rendered from a copy of `robot` that keeps the visual meshes.
#[allow(clippy::too_many_arguments)]
pub fn run_deployed_video(
    policy: &Policy,
    robot: Arc<Robot>,
    speed: f64,
    envs: usize,
    seconds: f64,
    dr: Option<DomainRandomization>,
    threads: usize,
    seed: u64,
    video: Option<(&std::path::Path, &VideoConfig)>,
) -> Result<(DeployResult, Option<VideoSummary>), TrainError> {
    if let Some((path, _)) = video {
        chase_env::video::prepare_output(path)?;
    }
    crate::eval::check_run_size(envs, seconds, threads)?;
    if seconds <= 5.0 {
        return Err(TrainError::Refused(format!(
            "--seconds {seconds}: must be > 5 (the speed is measured over the last 5 s)"
        )));
    }
    crate::eval::check_speed_value(speed)?;
    crate::eval::check_speed_range(policy, std::path::Path::new("the policy"), speed)?;
    let meta = &policy.metadata;
    let start = DeployStart::new(policy, &robot, speed)?;
    let (physics_dt, decimation) = (robot.model.timestep(), start.decimation);
    let gait = &start.gait;
    let mut sim = start.sim(robot.clone(), envs, threads, seed, dr);
    let mut recorder = match video {
        Some((path, cfg)) => {
            let mut r = RobotVideo::new(&robot, path, cfg)?;
            r.capture(sim.data(0).qpos(), 0.0)?;
            Some(r)
        }
        None => None,
    };
    let nj = robot.num_joints();
    let dt = meta.policy_dt;
    let steps = (seconds / dt).round() as usize;
    let window = (5.0 / dt).round() as usize;
    let mut clearance = ClearanceMeter::new(&robot);
    let mut buffers = PolicyStep::for_policies(envs, nj, std::slice::from_ref(policy));
    let (mut fell, mut final_sum) = (vec![false; envs], vec![0.0; envs]);
    let command = [speed, 0.0, 0.0];
    for k in 0..steps {
        let phi = ((k as f64 * dt + start.phase * gait.period) / gait.period).rem_euclid(1.0);
        buffers.step(policy, &robot, &mut sim, command, phi);
        if buffers.non_finite_actions() {
            return Err(TrainError::Refused(format!(
                "policy {}: returned a non-finite action at t = {:.2} s: its results would be NaN",
                policy.path,
                k as f64 * dt
            )));
        }
        for i in 0..envs {
            if fell[i] {
                continue;
            }
            let (model, data) = sim.model_data_mut(i);
            if fallen(data.qpos()) {
                fell[i] = true;
                continue;
            }
            let c = clearance.pairs().measure(model, data);
            clearance.add(c);
            if k + window >= steps {
                let v = heading_velocity(yaw_of(&data.qpos()[3..7]), data.qvel());
                final_sum[i] += v[0] / window as f64;
            }
        }
        if let Some(r) = recorder.as_mut().filter(|_| !fell[0]) {
            r.capture(sim.data(0).qpos(), (k + 1) as f64 * dt)?;
        }
    }
    let video = recorder.map(RobotVideo::finish).transpose()?;
    let finals: Vec<f64> = (0..envs)
        .filter(|&i| !fell[i])
        .map(|i| final_sum[i])
        .collect();
    let result = DeployResult {
        speed,
        envs,
        seconds,
        physics_dt,
        decimation,
        foot_friction: robot.config.collision.foot_friction,
        falls: fell.iter().filter(|&&f| f).count(),
        worst_speed_error: finals.iter().map(|v| (v - speed).abs()).reduce(f64::max),
        final_speed: crate::eval::mean_std(&finals),
        leg_clearance: clearance.stats(),
    };
    Ok((result, video))
}

#[cfg(test)]
mod fall_tests {
    use super::fallen;

    /// A free-joint qpos: pelvis at height `z`, tilted by `angle` about x.
    fn pose(z: f64, angle: f64) -> Vec<f64> {
        let (s, c) = (0.5 * angle).sin_cos();
        vec![0.0, 0.0, z, c, s, 0.0, 0.0]
    }

    #[test]
    fn a_robot_is_down_when_low_tilted_or_diverged() {
        assert!(!fallen(&pose(0.75, 0.0)));
        // Running lean: 25 degrees.
        assert!(!fallen(&pose(0.7, 25f64.to_radians())));
        assert!(fallen(&pose(0.2, 0.0)));
        // On all fours: pelvis at 0.4 m, torso pitched 80 degrees.
        assert!(fallen(&pose(0.4, 80f64.to_radians())));
        assert!(fallen(&[0.0, 0.0, f64::NAN, 1.0, 0.0, 0.0, 0.0]));
    }
}
