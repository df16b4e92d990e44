//! The running task (paper section IV, DESIGN.md section 4): observations, the CLF and
//! goal-conditioning rewards, commands, resets on the reference, terminations. A `VecEnv`
//! over the batched G1.
//!
//! Outputs y (51 velocity outputs): the 21 joints, then for the pelvis, both feet and both
//! hands the position (3) and orientation (3, by box-minus) in the yaw-aligned frame of the
//! stance foot latched at touchdown. Each output is a double integrator with
//! eta = (y_act - y_des, dy_act - dy_des) and P from the closed-form CARE
//! p12 = sqrt(q1 r), p22 = sqrt(r (q2 + 2 p12)), p11 = p12 p22 / r; V = sum eta^T P eta.
#![allow(clippy::needless_range_loop)]
use crate::batch::{BatchConfig, BatchedSim};
use crate::gait::{yaw_of, GaitLibrary, Reference, OUTPUT_FRAMES};
use crate::randomize::DomainRandomization;
use crate::robot::Robot;
use crate::vec_env::{StepOutput, VecEnv};
use mujoco_sys::{Data, ObjType};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Reward weights and scales.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// exp(-V / clf_sigma).
    pub clf_tracking: f64,
    /// Scale of V in the tracking term.
    pub clf_sigma: f64,
    /// clip((dV + alpha V) / clf_decay_scale, 0, 1), per policy step.
    pub clf_decay: f64,
    /// alpha of the decay condition (per policy step).
    pub clf_alpha: f64,
    /// Normalization of the decay violation.
    pub clf_decay_scale: f64,
    /// exp(-|v_xy - v_cmd|^2 / goal_sigma).
    pub goal_velocity: f64,
    /// exp(-(w - w_cmd)^2 / goal_sigma).
    pub goal_yaw_rate: f64,
    /// Goal scale.
    pub goal_sigma: f64,
    /// exp(-|p_foot - p_touchdown| / contact_pos_sigma) on the stance foot.
    pub contact_position: f64,
    /// Scale (m).
    pub contact_pos_sigma: f64,
    /// exp(-|v_foot| / contact_vel_sigma) on the stance foot.
    pub contact_velocity: f64,
    /// Scale (m/s).
    pub contact_vel_sigma: f64,
    /// sum tau^2.
    pub torque_l2: f64,
    /// sum (a - a_prev)^2.
    pub action_rate: f64,
    /// sum max(0, |tau_PD| - effort).
    pub torque_limit: f64,
    /// sum of violations of the soft joint limits (rad).
    pub joint_limit: f64,
    /// Contacts of non-foot geoms with the floor.
    pub undesired_contact: f64,
    /// Weight of each of the 10 mimic groups exp(-||z - z_d||^2 / sigma_z) (the paper's
    /// mimic ablation: 1.5 each with the CLF terms at 0) [0 = off].
    #[serde(default)]
    pub mimic: f64,
    /// sigma_z of the mimic groups, in order: joint positions, joint velocities, pelvis
    /// position, pelvis orientation, pelvis linear velocity, pelvis angular velocity, body
    /// positions, body orientations, body linear velocities, body angular velocities (feet
    /// and elbows), all in the yaw-aligned stance-foot frame.
    #[serde(default = "default_mimic_sigma")]
    pub mimic_sigma: [f64; 10],
}

fn default_mimic_sigma() -> [f64; 10] {
    [0.5, 50.0, 0.05, 0.2, 1.0, 2.0, 0.1, 0.5, 2.0, 8.0]
}

/// The 10 mimic group errors `||z - z_d||^2` from the per-output errors `eta` (joints,
/// then pelvis, then the other four frames, each frame position 3 and rotation 3).
pub fn mimic_errors(e: &[(f64, f64)]) -> [f64; 10] {
    let mut g = [0.0; 10];
    for &(x, xd) in &e[..21] {
        g[0] += x * x;
        g[1] += xd * xd;
    }
    for f in 0..5 {
        let base = 21 + 6 * f;
        let off = if f == 0 { 2 } else { 6 };
        for k in 0..3 {
            let (p, v) = e[base + k];
            let (r, w) = e[base + 3 + k];
            g[off] += p * p;
            g[off + 1] += r * r;
            g[off + 2] += v * v;
            g[off + 3] += w * w;
        }
    }
    g
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            // Authors' [BASE] constants: sigma = lambda_max(P) eta_max^2 with
            // lambda_max = 4.4641, eta_max = 12; decay scale
            // M = 0.02 eta_dot_max |P| + alpha lambda_max eta_max^2 with eta_dot_max = 24.
            clf_tracking: 10.0,
            clf_sigma: 4.4641 * 144.0,
            clf_decay: -5.0,
            clf_alpha: 0.02,
            clf_decay_scale: 0.02 * 24.0 * 4.4641 + 0.02 * 4.4641 * 144.0,
            goal_velocity: 1.0,
            goal_yaw_rate: 1.0,
            goal_sigma: 0.75,
            contact_position: 4.0,
            contact_pos_sigma: 0.05,
            contact_velocity: 2.0,
            contact_vel_sigma: 0.3,
            torque_l2: -1e-5,
            action_rate: -1e-3,
            torque_limit: -1.0,
            joint_limit: -1.0,
            undesired_contact: -0.1,
            mimic: 0.0,
            mimic_sigma: default_mimic_sigma(),
        }
    }
}

/// The task's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Physics steps per 50 Hz policy step.
    pub decimation: usize,
    /// Episode length (s).
    pub episode_s: f64,
    /// Pelvis height below which the episode fails (m).
    pub min_pelvis_height: f64,
    /// Forward speed command range (m/s).
    pub vx: [f64; 2],
    /// Lateral command range (m/s).
    pub vy: [f64; 2],
    /// Yaw-rate command range (rad/s).
    pub wz: [f64; 2],
    /// Commands are resampled after this many seconds (uniform).
    pub resample_s: [f64; 2],
    /// Shares of the command groups: open loop, heading P control (yaw rate from the
    /// heading error to 0), heading P plus lateral-position P(D) control (lateral velocity
    /// from the offset to a target line); they must sum to 1.
    pub command_shares: [f64; 3],
    /// Lateral P gain range (1/s).
    pub lateral_kp: [f64; 2],
    /// Lateral D gain range.
    pub lateral_kd: [f64; 2],
    /// Range of the lateral target line around the start (m).
    pub lateral_target: [f64; 2],
    /// Share of resets that start on the slowest gait.
    pub slowest_reset_share: f64,
    /// Observation noise amplitudes: angular velocity, gravity, joint position, joint velocity.
    pub noise: [f64; 4],
    /// Rewards.
    pub rewards: RewardConfig,
    /// The "adjust" velocity method: the reference itself is shifted by the commanded
    /// lateral velocity and turned by the commanded yaw rate over each step (about the
    /// stance foot), in the training loop [false].
    #[serde(default)]
    pub adjust_reference: bool,
    /// Early termination on falling behind: the episode fails when the integral of
    /// (commanded - achieved) forward speed in the heading frame exceeds this (m), the
    /// distance a robot that stands or backs away loses to the command (0 = off) [0].
    #[serde(default)]
    pub max_lag_m: f64,
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            decimation: 4,
            episode_s: 20.0,
            min_pelvis_height: 0.25,
            vx: [1.1, 3.7],
            vy: [-0.75, 0.75],
            wz: [-0.75, 0.75],
            resample_s: [7.0, 10.0],
            command_shares: [0.2, 0.25, 0.55],
            lateral_kp: [1.2, 1.8],
            lateral_kd: [0.2, 0.4],
            lateral_target: [-0.5, 0.5],
            slowest_reset_share: 0.4,
            noise: [0.2, 0.05, 0.01, 0.5],
            rewards: RewardConfig::default(),
            adjust_reference: false,
            max_lag_m: 0.0,
        }
    }
}

impl TaskConfig {
    /// Checks ranges and shares; on error returns (key, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        if self.max_lag_m.is_nan() || self.max_lag_m < 0.0 {
            return Err((
                "task.max_lag_m".into(),
                format!("must be >= 0, got {}", self.max_lag_m),
            ));
        }
        let sum: f64 = self.command_shares.iter().sum();
        if (sum - 1.0).abs() > 1e-6 || self.command_shares.iter().any(|&x| x < 0.0) {
            return Err((
                "task.command_shares".into(),
                format!("must be >= 0 and sum to 1, got {sum}"),
            ));
        }
        for (k, r) in [
            ("task.vx", self.vx),
            ("task.vy", self.vy),
            ("task.wz", self.wz),
            ("task.resample_s", self.resample_s),
            ("task.lateral_kp", self.lateral_kp),
            ("task.lateral_kd", self.lateral_kd),
            ("task.lateral_target", self.lateral_target),
        ] {
            if r[0].is_nan() || r[1].is_nan() || r[0] >= r[1] {
                return Err((k.into(), format!("need lo < hi, got [{}, {}]", r[0], r[1])));
            }
        }
        if self.decimation == 0 || self.episode_s <= 0.0 {
            return Err((
                "task.decimation".into(),
                "decimation >= 1 and episode_s > 0".into(),
            ));
        }
        Ok(())
    }
}

/// Actor observation size.
pub const ACTOR_OBS: usize = 74;
/// Number of velocity outputs (21 joints + 5 frames x 6).
pub const NUM_OUTPUTS: usize = 51;
/// Critic observation size.
pub const CRITIC_OBS: usize = 3 + 3 + 4 + 3 + 3 + 21 + 21 + 21 + 2 + 2 + 56 + 56 + 51 + 51;

/// The CARE solution of one output's double integrator: (p11, p12, p22).
pub fn clf_p(q1: f64, q2: f64, r: f64) -> (f64, f64, f64) {
    let p12 = (q1 * r).sqrt();
    let p22 = (r * (q2 + 2.0 * p12)).sqrt();
    (p12 * p22 / r, p12, p22)
}

/// (q1, q2, r) per output in output order (authors' weights).
pub fn clf_weights() -> Vec<(f64, f64, f64)> {
    let mut w = vec![(3.0, 0.1, 0.05); 21];
    // pelvis: x, y, z, roll, pitch, yaw
    w.extend([
        (1.0, 10.0, 1.0),
        (1.0, 10.0, 1.0),
        (1.0, 1.0, 0.05),
        (1.0, 1.0, 0.05),
        (1.0, 1.0, 0.05),
        (1.0, 10.0, 1.0),
    ]);
    for _ in 0..4 {
        w.extend([(1.0, 1.0, 0.05); 6]);
    }
    w
}

/// Serde for an `f64` that may be infinite or NaN (JSON has no such numbers): finite
/// values as numbers, the others as the strings "inf", "-inf", "nan".
mod any_f64 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Number(f64),
        Text(String),
    }

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            Repr::Number(*x)
        } else if x.is_nan() {
            Repr::Text("nan".into())
        } else if *x > 0.0 {
            Repr::Text("inf".into())
        } else {
            Repr::Text("-inf".into())
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        match Repr::deserialize(d)? {
            Repr::Number(x) => Ok(x),
            Repr::Text(t) => match t.as_str() {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" => Ok(f64::NAN),
                other => Err(serde::de::Error::custom(format!(
                    "expected a number, \"inf\", \"-inf\" or \"nan\", got \"{other}\""
                ))),
            },
        }
    }
}

/// The task's per-environment state. Everything but `cache` is saved by
/// [`RunningTask::snapshot`]; the cache is recomputed from the simulation state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvTask {
    phase_offset: f64,
    steps: u64,
    command: [f64; 3],
    heading_control: bool,
    /// (target y, kp, kd) of the lateral-position P(D) group.
    lateral: Option<(f64, f64, f64)>,
    #[serde(with = "any_f64")]
    next_resample: f64,
    prev_action: Vec<f64>,
    action: Vec<f64>,
    #[serde(with = "any_f64")]
    prev_v: f64,
    /// Integral of (commanded - achieved) forward speed (m), floored at -0.5.
    #[serde(with = "any_f64")]
    lag: f64,
    latch_pos: [f64; 3],
    latch_yaw: f64,
    latch_key: (usize, bool),
    foot_touchdown: [f64; 3],
    reward_terms: [f64; 9],
    /// Reference and actual outputs at the current state, computed by `step` for its
    /// rewards and reused by the next `observe` (None after a reset, a latch or a new
    /// command).
    #[serde(skip)]
    cache: Option<(Reference, Vec<f64>, Vec<f64>)>,
}

impl EnvTask {
    /// Gait phase in [0, 1) over the full two-step cycle of `g` after `steps` policy steps
    /// of `dt`.
    fn phase(&self, g: &crate::gait::Gait, dt: f64) -> f64 {
        ((self.steps as f64 * dt + self.phase_offset) / g.period()).rem_euclid(1.0)
    }
}

/// A saved [`RunningTask`] between policy steps: the simulations and the per-environment
/// task state (commands, phase, latched stance frame, previous V, lag, actions, ...).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSnapshot {
    /// The simulations.
    pub sim: Vec<crate::batch::EnvSnapshot>,
    tasks: Vec<EnvTask>,
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Box-minus of unit quaternions: the rotation vector of q_des^-1 q_act.
fn box_minus(act: [f64; 4], des: [f64; 4]) -> [f64; 3] {
    let inv = [des[0], -des[1], -des[2], -des[3]];
    let mut d = quat_mul(inv, act);
    if d[0] < 0.0 {
        d.iter_mut().for_each(|x| *x = -*x);
    }
    let s = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    if s < 1e-9 {
        return [2.0 * d[1], 2.0 * d[2], 2.0 * d[3]];
    }
    let angle = 2.0 * s.atan2(d[0]);
    [angle * d[1] / s, angle * d[2] / s, angle * d[3] / s]
}

/// Actual outputs of a robot state in the latched stance frame: (y 56, dy 51).
fn actual_outputs(
    robot: &Robot,
    d: &Data,
    frames: &[usize],
    latch_pos: [f64; 3],
    latch_yaw: f64,
    jac: &mut (Vec<f64>, Vec<f64>),
) -> (Vec<f64>, Vec<f64>) {
    let m = &robot.model;
    let nv = m.nv();
    let (s, c) = latch_yaw.sin_cos();
    let rot = |v: [f64; 3]| [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]];
    let (hs, hc) = (-latch_yaw / 2.0).sin_cos();
    let mut y: Vec<f64> = robot.qpos_adr.iter().map(|&a| d.qpos()[a]).collect();
    let mut dy: Vec<f64> = robot.dof_adr.iter().map(|&a| d.qvel()[a]).collect();
    for &b in frames {
        let p = rot([
            d.xpos()[3 * b] - latch_pos[0],
            d.xpos()[3 * b + 1] - latch_pos[1],
            d.xpos()[3 * b + 2] - latch_pos[2],
        ]);
        let x = &d.xquat()[4 * b..4 * b + 4];
        let q = [
            hc * x[0] - hs * x[3],
            hc * x[1] - hs * x[2],
            hc * x[2] + hs * x[1],
            hc * x[3] + hs * x[0],
        ];
        y.extend(p);
        y.extend(q);
        d.jac_body(m, b, Some(&mut jac.0), Some(&mut jac.1));
        let mul = |j: &[f64]| {
            let mut o = [0.0; 3];
            for r in 0..3 {
                o[r] = (0..nv).map(|k| j[r * nv + k] * d.qvel()[k]).sum();
            }
            rot(o)
        };
        dy.extend(mul(&jac.0));
        dy.extend(mul(&jac.1));
    }
    (y, dy)
}

/// The "adjust" velocity method on one reference: every output frame but the stance foot,
/// `tau` seconds into the step, is turned by `wz tau` about the stance foot and shifted by
/// `vy tau` sideways; velocities gain the matching `(0, vy, 0) + wz e_z x p` and `wz e_z`.
pub fn adjust_reference(r: &mut Reference, vy: f64, wz: f64, tau: f64) {
    let (s, c) = (wz * tau).sin_cos();
    let (hs, hc) = (0.5 * wz * tau).sin_cos();
    let turn = [hc, 0.0, 0.0, hs];
    let stance_frame = 1 + r.stance;
    for (i, f) in r.frames.iter_mut().enumerate() {
        if i == stance_frame {
            continue;
        }
        let p = f.pos;
        let rp = [c * p[0] - s * p[1], s * p[0] + c * p[1] + vy * tau, p[2]];
        let v = f.lin_vel;
        f.lin_vel = [
            c * v[0] - s * v[1] - wz * rp[1],
            s * v[0] + c * v[1] + vy + wz * rp[0],
            v[2],
        ];
        f.pos = rp;
        f.quat = quat_mul(turn, f.quat);
        let w = f.ang_vel;
        f.ang_vel = [c * w[0] - s * w[1], s * w[0] + c * w[1], w[2] + wz];
    }
}

/// The reference of gait `g` at phase `phi`, adjusted by the command when the config asks
/// for the "adjust" velocity method.
fn reference_at(
    g: &crate::gait::Gait,
    phi: f64,
    mirror: &crate::mirror::Mirror,
    partners: &[usize],
    config: &TaskConfig,
    command: [f64; 3],
) -> Reference {
    let mut r = g.eval(phi, mirror, partners);
    if config.adjust_reference {
        let tau = (phi * g.period()).rem_euclid(g.step_duration());
        adjust_reference(&mut r, command[1], command[2], tau);
    }
    r
}

/// Desired outputs (y 56, dy 51) from a reference.
fn desired_outputs(r: &Reference) -> (Vec<f64>, Vec<f64>) {
    let mut y = r.joints.clone();
    let mut dy = r.joint_vel.clone();
    for f in &r.frames {
        y.extend(f.pos);
        y.extend(f.quat);
        dy.extend(f.lin_vel);
        dy.extend(f.ang_vel);
    }
    (y, dy)
}

/// eta (error, rate error) per velocity output: positions by difference, orientations by
/// box-minus.
fn eta(ya: &[f64], dya: &[f64], yd: &[f64], dyd: &[f64]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(NUM_OUTPUTS);
    for j in 0..21 {
        out.push((ya[j] - yd[j], dya[j] - dyd[j]));
    }
    for f in 0..5 {
        let (yo, vo) = (21 + 7 * f, 21 + 6 * f);
        for k in 0..3 {
            out.push((ya[yo + k] - yd[yo + k], dya[vo + k] - dyd[vo + k]));
        }
        let qa = [ya[yo + 3], ya[yo + 4], ya[yo + 5], ya[yo + 6]];
        let qd = [yd[yo + 3], yd[yo + 4], yd[yo + 5], yd[yo + 6]];
        let e = box_minus(qa, qd);
        for k in 0..3 {
            out.push((e[k], dya[vo + 3 + k] - dyd[vo + 3 + k]));
        }
    }
    out
}

/// The running task over a batch of G1 environments.
pub struct RunningTask {
    /// Settings.
    pub config: TaskConfig,
    sim: BatchedSim,
    library: GaitLibrary,
    frame_ids: Vec<usize>,
    frame_partners: Vec<usize>,
    p: Vec<(f64, f64, f64)>,
    tasks: Vec<EnvTask>,
    non_foot_geoms: Vec<bool>,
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
        let frame_ids = OUTPUT_FRAMES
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
        let frame_partners = library.frame_partners();
        let mut t = RunningTask {
            p: clf_weights()
                .into_iter()
                .map(|(a, b, c)| clf_p(a, b, c))
                .collect(),
            tasks: vec![EnvTask::default(); num_envs],
            config,
            sim,
            library,
            frame_ids,
            frame_partners,
            non_foot_geoms,
        };
        t.reset_all();
        t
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
    pub fn restore(&mut self, snapshot: &TaskSnapshot) -> Result<(), String> {
        if snapshot.tasks.len() != self.tasks.len() {
            return Err(format!(
                "{} saved environments for a task with {}",
                snapshot.tasks.len(),
                self.tasks.len()
            ));
        }
        self.sim.restore(&snapshot.sim)?;
        self.tasks = snapshot.tasks.clone();
        for t in &mut self.tasks {
            t.cache = None;
        }
        Ok(())
    }

    /// Policy step (s).
    pub fn dt(&self) -> f64 {
        self.sim.policy_dt()
    }

    /// Mean of each reward term over the environments at the last step: CLF tracking, CLF
    /// decay, goal velocity, goal yaw rate, contact position, contact velocity,
    /// regularization, mimic, total.
    pub fn reward_terms(&self) -> [f64; 9] {
        let mut s = [0.0; 9];
        for t in &self.tasks {
            for k in 0..9 {
                s[k] += t.reward_terms[k];
            }
        }
        s.map(|x| x / self.tasks.len().max(1) as f64)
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
    fn fresh_outputs(&self, i: usize) -> (Reference, Vec<f64>, Vec<f64>) {
        let robot = self.sim.robot();
        let t = &self.tasks[i];
        let g = self.library.nearest(t.command[0]);
        let phi = t.phase(g, self.dt());
        let r = reference_at(
            g,
            phi,
            &robot.mirror,
            &self.frame_partners,
            &self.config,
            t.command,
        );
        let nv = robot.model.nv();
        let mut jac = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
        let (ya, dya) = actual_outputs(
            robot,
            self.sim.data(i),
            &self.frame_ids,
            t.latch_pos,
            t.latch_yaw,
            &mut jac,
        );
        (r, ya, dya)
    }

    /// Sets environment `i`'s command (vx, vy, yaw rate) and holds it (no resampling, no
    /// heading control) until the episode ends.
    pub fn set_command(&mut self, i: usize, command: [f64; 3]) {
        let t = &mut self.tasks[i];
        t.command = command;
        t.heading_control = false;
        t.lateral = None;
        t.next_resample = f64::INFINITY;
        // The command picks the gait (and shapes an adjusted reference).
        t.cache = None;
    }

    /// Drops the outputs cached by `step` (the next `observe` recomputes them); for tests
    /// that check the cache against a fresh computation.
    pub fn clear_output_cache(&mut self) {
        self.tasks.iter_mut().for_each(|t| t.cache = None);
    }

    /// Planar velocity of environment `i`'s base in its heading frame and its yaw rate.
    pub fn base_velocity(&self, i: usize) -> [f64; 3] {
        let d = self.sim.data(i);
        let q = d.qpos();
        let yaw = yaw_of(&q[3..7]);
        let (s, c) = yaw.sin_cos();
        let v = d.qvel();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[5]]
    }

    /// The CLF value V of every environment at its current state.
    pub fn clf_values(&self) -> Vec<f64> {
        (0..self.num_envs())
            .map(|i| {
                let (r, ya, dya) = self.fresh_outputs(i);
                let (yd, dyd) = desired_outputs(&r);
                eta(&ya, &dya, &yd, &dyd)
                    .iter()
                    .zip(&self.p)
                    .map(|(&(x, xd), &(p11, p12, p22))| {
                        p11 * x * x + 2.0 * p12 * x * xd + p22 * xd * xd
                    })
                    .sum()
            })
            .collect()
    }

    fn reset_env(&mut self, i: usize) {
        let robot = self.sim.robot().clone();
        let cfg = self.config.clone();
        let n_gaits = self.library.gaits.len();
        // Commands and gait.
        let rng = &mut self.sim_rng(i);
        let vx = rng.random_range(cfg.vx[0]..cfg.vx[1]);
        let vy = rng.random_range(cfg.vy[0]..cfg.vy[1]);
        let wz = rng.random_range(cfg.wz[0]..cfg.wz[1]);
        let group: f64 = rng.random();
        let heading = group >= cfg.command_shares[0];
        let lateral = (group >= cfg.command_shares[0] + cfg.command_shares[1]).then(|| {
            (
                rng.random_range(cfg.lateral_target[0]..cfg.lateral_target[1]),
                rng.random_range(cfg.lateral_kp[0]..cfg.lateral_kp[1]),
                rng.random_range(cfg.lateral_kd[0]..cfg.lateral_kd[1]),
            )
        });
        let slowest = rng.random_bool(cfg.slowest_reset_share);
        let resample = rng.random_range(cfg.resample_s[0]..cfg.resample_s[1]);
        let gi = if slowest { 0 } else { self.gait_index(vx) };
        let g = &self.library.gaits[gi.min(n_gaits - 1)];
        // A random node of the two-step cycle.
        let nodes = g.nodes.q.len() - 1;
        let k = rng.random_range(0..2 * nodes);
        let (mirrored, node) = (k >= nodes, k % nodes);
        let mut q = g.nodes.q[node].clone();
        let mut v = g.nodes.v[node].clone();
        if mirrored {
            let (q0, v0) = (q.clone(), v.clone());
            robot.mirror.qpos(&q0, &mut q);
            robot.mirror.qvel(&v0, &mut v);
        }
        q[0] = 0.0;
        q[1] = 0.0;
        q[2] += 0.03;
        let t0 = g.nodes.t[node] + if mirrored { g.step_duration() } else { 0.0 };
        self.sim.reset(i, &q, &v);
        let t = &mut self.tasks[i];
        *t = EnvTask {
            phase_offset: t0,
            command: [vx, vy, wz],
            heading_control: heading,
            lateral,
            next_resample: resample,
            prev_action: vec![0.0; robot.num_joints()],
            action: vec![0.0; robot.num_joints()],
            latch_key: (usize::MAX, false),
            ..EnvTask::default()
        };
        self.latch(i, true);
    }

    fn sim_rng(&mut self, i: usize) -> rand_pcg::Pcg64Mcg {
        // A per-episode stream derived from the environment's own RNG state.
        let seed: u64 = self.sim.env(i).rng.clone().random();
        use rand::SeedableRng;
        rand_pcg::Pcg64Mcg::seed_from_u64(
            seed ^ self.tasks[i].steps ^ (i as u64) << 32 ^ self.sim.data(i).time().to_bits(),
        )
    }

    fn gait_index(&self, vx: f64) -> usize {
        let g = self.library.nearest(vx);
        self.library
            .gaits
            .iter()
            .position(|x| std::ptr::eq(x, g))
            .unwrap_or(0)
    }

    fn phase(&self, i: usize) -> (usize, f64) {
        let t = &self.tasks[i];
        let gi = self.gait_index(t.command[0]);
        let g = &self.library.gaits[gi];
        let time = t.steps as f64 * self.dt() + t.phase_offset;
        (gi, (time / g.period()).rem_euclid(1.0))
    }

    /// Latches the stance-foot frame when the reference enters a new single support.
    /// Returns whether the frame was (re)latched.
    fn latch(&mut self, i: usize, force: bool) -> bool {
        let (domain, stance, mirrored) = match &self.tasks[i].cache {
            Some((r, _, _)) => (r.domain, r.stance, r.mirrored),
            None => {
                let (gi, phi) = self.phase(i);
                let r = self.library.gaits[gi].eval(
                    phi,
                    &self.sim.robot().mirror,
                    &self.frame_partners,
                );
                (r.domain, r.stance, r.mirrored)
            }
        };
        let key = (stance, mirrored);
        let t = &mut self.tasks[i];
        if force || (domain == 0 && key != t.latch_key) {
            let r_stance = stance;
            let d = self.sim.data(i);
            let foot = self.sim.robot().foot_bodies[r_stance];
            t.latch_pos = [
                d.xpos()[3 * foot],
                d.xpos()[3 * foot + 1],
                d.xpos()[3 * foot + 2],
            ];
            t.latch_yaw = yaw_of(&d.xquat()[4 * foot..4 * foot + 4]);
            t.foot_touchdown = [
                d.xpos()[3 * foot],
                d.xpos()[3 * foot + 1],
                d.xpos()[3 * foot + 2],
            ];
            t.latch_key = key;
            t.cache = None;
            return true;
        }
        false
    }
}

impl VecEnv for RunningTask {
    fn num_envs(&self) -> usize {
        self.sim.num_envs()
    }
    fn obs_dim(&self) -> usize {
        ACTOR_OBS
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
        let robot = self.sim.robot().clone();
        let noise = self.config.noise;
        let lib = &self.library;
        let dt = self.sim.policy_dt();
        let sim = &self.sim;
        let pool = sim.pool();
        pool.install(|| {
            obs.par_chunks_mut(ACTOR_OBS)
                .zip(critic_obs.par_chunks_mut(CRITIC_OBS))
                .zip(self.tasks.par_iter())
                .enumerate()
                .for_each(|(i, ((o, co), t))| {
                    let d = sim.data(i);
                    let g = lib.nearest(t.command[0]);
                    let phi = t.phase(g, dt);
                    // The outputs `step` computed for this state, else computed here.
                    let (r, ya, dya) = t.cache.clone().unwrap_or_else(|| this.fresh_outputs(i));
                    let q = d.qpos();
                    let v = d.qvel();
                    let quat = [q[3], q[4], q[5], q[6]];
                    // Projected gravity: R^T (0, 0, -1).
                    let (w, x, y, z) = (quat[0], quat[1], quat[2], quat[3]);
                    let grav = [
                        -(2.0 * (x * z - w * y)),
                        -(2.0 * (y * z + w * x)),
                        -(1.0 - 2.0 * (x * x + y * y)),
                    ];
                    // Body-frame linear velocity: R^T v_world.
                    let r_t = |u: [f64; 3]| {
                        let m = [
                            [
                                1.0 - 2.0 * (y * y + z * z),
                                2.0 * (x * y - z * w),
                                2.0 * (x * z + y * w),
                            ],
                            [
                                2.0 * (x * y + z * w),
                                1.0 - 2.0 * (x * x + z * z),
                                2.0 * (y * z - x * w),
                            ],
                            [
                                2.0 * (x * z - y * w),
                                2.0 * (y * z + x * w),
                                1.0 - 2.0 * (x * x + y * y),
                            ],
                        ];
                        [
                            m[0][0] * u[0] + m[1][0] * u[1] + m[2][0] * u[2],
                            m[0][1] * u[0] + m[1][1] * u[1] + m[2][1] * u[2],
                            m[0][2] * u[0] + m[1][2] * u[1] + m[2][2] * u[2],
                        ]
                    };
                    let lin = r_t([v[0], v[1], v[2]]);
                    let mut rng = rand_pcg::Pcg64Mcg::new((i as u128) << 64 | t.steps as u128);
                    let mut u = |a: f64| {
                        if a > 0.0 {
                            rng.random_range(-a..a)
                        } else {
                            0.0
                        }
                    };
                    let mut k = 0;
                    let put = |buf: &mut [f32], k: &mut usize, x: f64| {
                        buf[*k] = x as f32;
                        *k += 1;
                    };
                    for j in 0..3 {
                        put(o, &mut k, v[3 + j] + u(noise[0]));
                    }
                    for gv in grav {
                        put(o, &mut k, gv + u(noise[1]));
                    }
                    for c in t.command {
                        put(o, &mut k, 2.0 * c);
                    }
                    for (j, &a) in robot.qpos_adr.iter().enumerate() {
                        put(o, &mut k, q[a] - robot.default_joint_pos[j] + u(noise[2]));
                    }
                    for &a in &robot.dof_adr {
                        put(o, &mut k, 0.05 * (v[a] + u(noise[3])));
                    }
                    for &a in &t.action {
                        put(o, &mut k, a);
                    }
                    let (s2, c2) = (2.0 * std::f64::consts::PI * phi).sin_cos();
                    put(o, &mut k, s2);
                    put(o, &mut k, c2);
                    debug_assert_eq!(k, ACTOR_OBS);
                    // Critic.
                    let mut k = 0;
                    for x in lin.iter().chain(&v[3..6]).chain(&quat).chain(&grav) {
                        put(co, &mut k, *x);
                    }
                    for c in t.command {
                        put(co, &mut k, 2.0 * c);
                    }
                    for (j, &a) in robot.qpos_adr.iter().enumerate() {
                        put(co, &mut k, q[a] - robot.default_joint_pos[j]);
                    }
                    for &a in &robot.dof_adr {
                        put(co, &mut k, 0.05 * v[a]);
                    }
                    for &a in &t.action {
                        put(co, &mut k, a);
                    }
                    put(co, &mut k, s2);
                    put(co, &mut k, c2);
                    put(co, &mut k, (r.stance == 0) as u8 as f64);
                    put(co, &mut k, (r.stance == 1) as u8 as f64);
                    let (yd, dyd) = desired_outputs(&r);
                    for x in yd.iter().chain(&ya) {
                        put(co, &mut k, *x);
                    }
                    for x in dyd.iter().chain(&dya) {
                        put(co, &mut k, x.clamp(-20.0, 20.0));
                    }
                    debug_assert_eq!(k, CRITIC_OBS);
                });
        });
    }

    fn step(&mut self, actions: &[f32]) -> StepOutput {
        let robot = self.sim.robot().clone();
        let nj = robot.num_joints();
        let n = self.num_envs();
        let mut targets = vec![0.0; n * nj];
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
        let dt = self.dt();
        let mut out = StepOutput {
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
        };
        let cfg = self.config.clone();
        let rc = cfg.rewards.clone();
        // Per-environment rewards in parallel.
        let lib = &self.library;
        let partners = &self.frame_partners;
        let frames = &self.frame_ids;
        let p = &self.p;
        let sim = &self.sim;
        let non_foot = &self.non_foot_geoms;
        let pool = sim.pool();
        let results: Vec<(f64, bool, bool, [f64; 9])> = pool.install(|| {
            self.tasks
                .par_iter_mut()
                .enumerate()
                .map(|(i, t)| {
                    t.steps += 1;
                    let d = sim.data(i);
                    let g = lib.nearest(t.command[0]);
                    let phi = t.phase(g, dt);
                    let r = reference_at(g, phi, &robot.mirror, partners, &cfg, t.command);
                    let nv = robot.model.nv();
                    let mut jac = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
                    let (ya, dya) =
                        actual_outputs(&robot, d, frames, t.latch_pos, t.latch_yaw, &mut jac);
                    let (yd, dyd) = desired_outputs(&r);
                    let e = eta(&ya, &dya, &yd, &dyd);
                    let v: f64 = e
                        .iter()
                        .zip(p)
                        .map(|(&(x, xd), &(p11, p12, p22))| {
                            p11 * x * x + 2.0 * p12 * x * xd + p22 * xd * xd
                        })
                        .sum();
                    let dv = if t.steps > 1 { v - t.prev_v } else { 0.0 };
                    t.prev_v = v;
                    let tracking = (-v / rc.clf_sigma).exp();
                    let mimic: f64 = if rc.mimic != 0.0 {
                        mimic_errors(&e)
                            .iter()
                            .zip(&rc.mimic_sigma)
                            .map(|(z, sig)| (-z / sig).exp())
                            .sum::<f64>()
                            * rc.mimic
                    } else {
                        0.0
                    };
                    let decay = ((dv + rc.clf_alpha * v) / rc.clf_decay_scale).clamp(0.0, 1.0);
                    // Goal conditioning in the heading frame.
                    let q = d.qpos();
                    let yaw = yaw_of(&q[3..7]);
                    let (s, c) = yaw.sin_cos();
                    let vel = d.qvel();
                    let (vbx, vby) = (c * vel[0] + s * vel[1], -s * vel[0] + c * vel[1]);
                    let cmd = t.command;
                    let wz_cmd = if t.heading_control {
                        (-yaw).clamp(cfg.wz[0], cfg.wz[1])
                    } else {
                        cmd[2]
                    };
                    let goal_v =
                        (-((vbx - cmd[0]).powi(2) + (vby - cmd[1]).powi(2)) / rc.goal_sigma).exp();
                    let goal_w = (-(vel[5] - wz_cmd).powi(2) / rc.goal_sigma).exp();
                    // Stance foot held since touchdown (single support only).
                    let (cpos, cvel) = if r.domain == 0 {
                        let foot = robot.foot_bodies[r.stance];
                        let fp = &d.xpos()[3 * foot..3 * foot + 3];
                        let dist = ((fp[0] - t.foot_touchdown[0]).powi(2)
                            + (fp[1] - t.foot_touchdown[1]).powi(2)
                            + (fp[2] - t.foot_touchdown[2]).powi(2))
                        .sqrt();
                        d.jac_body(&robot.model, foot, Some(&mut jac.0), None);
                        let fv: f64 = (0..3)
                            .map(|row| {
                                (0..nv)
                                    .map(|k| jac.0[row * nv + k] * vel[k])
                                    .sum::<f64>()
                                    .powi(2)
                            })
                            .sum::<f64>()
                            .sqrt();
                        (
                            (-dist / rc.contact_pos_sigma).exp(),
                            (-fv / rc.contact_vel_sigma).exp(),
                        )
                    } else {
                        (0.0, 0.0)
                    };
                    // Regularization.
                    let mut reg = 0.0;
                    let tau = d.actuator_force();
                    reg += rc.torque_l2 * tau.iter().map(|x| x * x).sum::<f64>();
                    reg += rc.action_rate
                        * t.action
                            .iter()
                            .zip(&t.prev_action)
                            .map(|(a, b)| (a - b).powi(2))
                            .sum::<f64>();
                    let mut over = 0.0;
                    let mut limit = 0.0;
                    for j in 0..nj {
                        let qj = q[robot.qpos_adr[j]];
                        let target =
                            robot.default_joint_pos[j] + robot.action_scale[j] * t.action[j];
                        let tpd = robot.kp[j] * (target - qj) - robot.kd[j] * vel[robot.dof_adr[j]];
                        over += (tpd.abs() - robot.effort[j]).max(0.0);
                        let [lo, hi] = robot.joint_range[j];
                        let (mid, half) = ((lo + hi) / 2.0, 0.45 * (hi - lo));
                        limit += ((qj - mid).abs() - half).max(0.0);
                    }
                    reg += rc.torque_limit * over + rc.joint_limit * limit;
                    let bad_contacts = d
                        .contacts()
                        .iter()
                        .filter(|ct| non_foot[ct.geom[0] as usize] || non_foot[ct.geom[1] as usize])
                        .count();
                    reg += rc.undesired_contact * bad_contacts as f64;
                    let terms = [
                        rc.clf_tracking * tracking,
                        rc.clf_decay * decay,
                        rc.goal_velocity * goal_v,
                        rc.goal_yaw_rate * goal_w,
                        rc.contact_position * cpos,
                        rc.contact_velocity * cvel,
                        reg,
                        mimic,
                        0.0,
                    ];
                    let total: f64 = terms[..8].iter().sum::<f64>() * dt;
                    t.lag = (t.lag + (cmd[0] - vbx) * dt).max(-0.5);
                    let failed = q[2] < cfg.min_pelvis_height
                        || !q.iter().all(|x| x.is_finite())
                        || (cfg.max_lag_m > 0.0 && t.lag > cfg.max_lag_m);
                    let timeout = t.steps as f64 * dt >= cfg.episode_s;
                    let mut terms = terms;
                    terms[8] = total;
                    t.reward_terms = terms;
                    t.cache = Some((r, ya, dya));
                    (total, failed, timeout && !failed, terms)
                })
                .collect()
        });
        for (i, (r, failed, timeout, _)) in results.into_iter().enumerate() {
            out.rewards[i] = r as f32;
            out.dones[i] = failed || timeout;
            out.timeouts[i] = timeout;
            if out.dones[i] {
                self.reset_env(i);
            } else {
                // Command resampling and the touchdown latch.
                let t_now = self.tasks[i].steps as f64 * dt;
                if t_now >= self.tasks[i].next_resample {
                    let mut rng = self.sim_rng(i);
                    let c = &self.config;
                    let cmd = [
                        rng.random_range(c.vx[0]..c.vx[1]),
                        rng.random_range(c.vy[0]..c.vy[1]),
                        rng.random_range(c.wz[0]..c.wz[1]),
                    ];
                    let next = t_now + rng.random_range(c.resample_s[0]..c.resample_s[1]);
                    self.tasks[i].command = cmd;
                    self.tasks[i].next_resample = next;
                    // Another command may pick another gait: the cached reference is stale.
                    self.tasks[i].cache = None;
                }
                if let Some((y_target, kp, kd)) = self.tasks[i].lateral {
                    let d = self.sim.data(i);
                    let vy = (kp * (y_target - d.qpos()[1]) - kd * d.qvel()[1])
                        .clamp(self.config.vy[0], self.config.vy[1]);
                    self.tasks[i].command[1] = vy;
                }
                self.latch(i, false);
            }
        }
        out
    }
}
