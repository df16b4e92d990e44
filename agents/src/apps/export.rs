//! TorchScript export of the actor mean with self-describing metadata, and a `Policy`
//! that loads such a file and refuses a robot it was not made for.
//!
//! The metadata is a JSON record stored inside the TorchScript archive as the extra file
//! `extra/chase_metadata.json`, where `torch.jit.load(path, _extra_files={...})` finds it.
use crate::model::ActorCritic;
use chase_env::Robot;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::Path;
use tch::{nn, CModule, Kind, Tensor};

/// Name of the metadata record inside the archive.
pub const METADATA_FILE: &str = "chase_metadata.json";

/// The newest metadata format this chase writes and reads (3: the observation history;
/// 4: the observation tail, the linear-velocity estimate; 5: the estimate's training noise;
/// 6: the velocity error integral).
pub const METADATA_FORMAT: u32 = 6;

/// Everything a client needs to run the policy with nothing else.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMetadata {
    /// Metadata format version.
    pub format: u32,
    /// Actuated joints in action order.
    pub joint_names: Vec<String>,
    /// Default joint angles (rad); targets are default + scale * action.
    pub default_joint_pos: Vec<f64>,
    /// Action scales per joint.
    pub action_scale: Vec<f64>,
    /// PD stiffness per joint (N m / rad).
    pub kp: Vec<f64>,
    /// PD damping per joint (N m s / rad).
    pub kd: Vec<f64>,
    /// Observation layout of one actor frame: (name, size, scale) in order.
    pub observation: Vec<(String, usize, f64)>,
    /// Frames of the previous policy steps behind the current one in the policy's input,
    /// newest first: the input is `[f_t, f_{t-1}, ..., f_{t-H}]`, each frame laid out as
    /// `observation`, and at an episode's start the missing frames repeat the oldest
    /// there is (the first frame fills every slot at the first step). 0: the current
    /// frame alone (format 3; absent, so 0, in formats 1 and 2).
    #[serde(default)]
    pub observation_history: usize,
    /// Terms after the stacked frames, (name, size, scale) in order: the input is
    /// `[f_t, ..., f_{t-H}, tail]`. Empty (the paper's actor) or the body-frame linear
    /// velocity of the base, `("base_linear_velocity_body", 3, 1.0)`: `R(q)^T v_world` of
    /// the free joint in m/s, as a state estimator gives it
    /// (`chase_env::task::observations::velocity`; format 4, absent, so empty, before);
    /// and after it, with `velocity_error_integral_s`,
    /// `("velocity_error_integral_heading", 2, 5.0)` (format 6).
    #[serde(default)]
    pub observation_tail: Vec<(String, usize, f64)>,
    /// The time constant `tau` (s) of the tail's velocity error integral: `zeta_0 = 0` at the
    /// first policy step, then `zeta_k = lambda zeta_{k-1} + (1 - lambda) (c_{k-1} - v_k)`,
    /// `lambda = exp(-policy_dt / tau)`, `c_{k-1}` the (vx, vy) command of the previous
    /// policy step and `v_k` the base's planar velocity in the heading frame (yaw only) now,
    /// observed times 5 (format 6; absent without the term).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_error_integral_s: Option<f64>,
    /// The amplitude `a` (m/s) of the noise `U(-a, a)` on the linear-velocity estimate the
    /// policy trained with (`task.actor_linear_velocity.noise`; format 5). Absent in a
    /// policy without the estimate and in exports before format 5, whose runs all trained
    /// with [`chase_env::task::config::PROTOCOL_VELOCITY_NOISE`]. The protocols that keep
    /// the training noise (Table I, `chase play`) draw the estimate with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_velocity_noise: Option<f64>,
    /// Command scales (vx, vy, yaw rate).
    pub command_scale: [f64; 3],
    /// Gait cycle period (s) of the phase clock, per library gait speed.
    pub gait_periods: Vec<(f64, f64)>,
    /// Physics timestep (s).
    pub physics_dt: f64,
    /// Policy timestep (s).
    pub policy_dt: f64,
    /// Hash of the training config.
    pub config_hash: String,
    /// What a client outside chase needs to run the policy (format 2; absent in format 1).
    #[serde(default)]
    pub deployment: Option<Deployment>,
    /// Where the networks came from: the run, its checkpoint and the commits (absent in
    /// exports before it was recorded).
    #[serde(default)]
    pub training: Option<TrainingRecord>,
}

/// The training checkpoint an exported policy is, and how to make it again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingRecord {
    /// The run folder's name.
    pub run: String,
    /// PPO iterations the networks trained for.
    pub iteration: usize,
    /// Environment samples they trained on.
    pub samples: u64,
    /// The run's seed.
    pub seed: u64,
    /// The command that started the run (its `run.json`).
    pub command: Vec<String>,
    /// The commit the run started at (`run.json`'s `git_commit`).
    pub trained_at_commit: String,
    /// The commit of the chase that exported it.
    pub exported_at_commit: String,
}

/// The policy's contract with a simulator or a robot: the actuators and their PD law, the
/// phase clock, the commands, the model trained on, and a state to start running from
/// (format 2 of the metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    /// Torque limit per joint (N m), action order.
    pub effort_limit: Vec<f64>,
    /// Reflected rotor inertia per joint (kg m^2), MuJoCo `dof_armature`.
    pub armature: Vec<f64>,
    /// Joint-velocity limit per joint (rad/s), for a client's safety checks.
    pub velocity_limit: Vec<f64>,
    /// The PD law, in words, and where it acts.
    pub pd_law: String,
    /// The gait clock, in words.
    pub phase_convention: String,
    /// Per gait the policy trained on: speed (m/s), cycle period (s), the foot that
    /// touches down at phase 0 ("left" or "right").
    pub gaits: Vec<TrainedGait>,
    /// Training command ranges (vx, vy, yaw rate), min and max.
    pub command_ranges: [[f64; 2]; 3],
    /// The robot config trained on (collision model, solver, timestep, gains), as JSON.
    pub robot_config: serde_json::Value,
    /// The training gait library file and its reference type.
    pub library: String,
    /// Running starts: a state on each trained gait, with its phase.
    pub running_starts: Vec<RunningStart>,
    /// The hinge joints of `qpos[7..]` (and `qvel[6..]`) in order: the model's joints after
    /// the robot config's welds, so a client can map a running start onto its own model.
    pub qpos_joint_names: Vec<String>,
}

impl Deployment {
    /// The record's part that is `robot`'s own (its torque, armature and joint-velocity
    /// limits, the PD law and the gait clock in words); no gaits, starts, joint names or
    /// library, zero command ranges and an empty robot config, for the exporter (or a test)
    /// to fill in with struct-update syntax.
    pub fn for_robot(robot: &Robot) -> Deployment {
        Deployment {
            effort_limit: robot.effort.clone(),
            armature: robot.armature.clone(),
            velocity_limit: robot.velocity_limit.clone(),
            pd_law: PD_LAW.to_string(),
            phase_convention: PHASE_CONVENTION.to_string(),
            gaits: vec![],
            command_ranges: [[0.0; 2]; 3],
            robot_config: serde_json::json!({}),
            library: String::new(),
            running_starts: vec![],
            qpos_joint_names: vec![],
        }
    }
}

/// The largest magnitude of a running start's `qpos` / `qvel` entry a policy file may carry
/// (metres, radians, their rates): far past any state of a running G1.
pub const MAX_START_VALUE: f64 = 1e3;

/// One gait of the training library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedGait {
    /// Forward speed (m/s).
    pub speed: f64,
    /// Two-step cycle period (s).
    pub period: f64,
    /// The foot whose touchdown is phase 0.
    pub phase_zero_touchdown: String,
}

/// A state to start a running episode from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunningStart {
    /// The gait's speed (m/s).
    pub speed: f64,
    /// Gait phase of the state, in [0, 1).
    pub phase: f64,
    /// MuJoCo `qpos` (free joint: position, w-first quaternion; then the joints in the
    /// model's order), the base over the origin.
    pub qpos: Vec<f64>,
    /// MuJoCo `qvel`.
    pub qvel: Vec<f64>,
}

/// The PD law of the exported policies, in words.
pub const PD_LAW: &str = "q_target = default_joint_pos + action_scale * action; \
     tau = clip(kp (q_target - q) - kd dq, -effort_limit, effort_limit), applied at every \
     physics step (a MuJoCo position actuator: gainprm kp, biasprm (0, -kp, -kd), forcerange \
     +-effort_limit) with the action held for policy_dt / physics_dt steps";

/// The gait clock of the running task, in words.
pub const PHASE_CONVENTION: &str = "phi = ((t + t0) / period) mod 1 over the two-step cycle \
     of the commanded speed's gait (the nearest trained gait whose speed lies in the forward \
     command range, command_ranges[0]; the nearest of all when none does), t the time since the start and \
     t0 the start state's phase times the period; the observation holds (sin 2 pi phi, \
     cos 2 pi phi). Phase 0 is the touchdown of `phase_zero_touchdown`, phase 0.5 that of the \
     other foot. When a new command picks another gait, phi carries over (plus 0.5 when the \
     two gaits' phase_zero_touchdown feet differ) and advances at the new gait's rate from \
     there";

/// Errors of exporting or loading a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// File or archive trouble.
    #[error("policy {path}: {message}")]
    File {
        /// File.
        path: String,
        /// What failed.
        message: String,
    },
    /// The gait library would run the policy on a gait it was not trained on.
    #[error("policy {path} was not trained on this library's gait: {message}")]
    Library {
        /// File.
        path: String,
        /// What differs.
        message: String,
    },
    /// The exported file does not reproduce the training actor.
    #[error("{path}: exported actions differ from the actor mean by {max_abs_diff:.2e} (> {limit:e}); nothing written there")]
    Disagrees {
        /// File.
        path: String,
        /// Largest action difference.
        max_abs_diff: f64,
        /// The largest accepted difference.
        limit: f64,
    },
    /// The policy was made for another robot or observation.
    #[error("policy {path} does not match the robot: {message}")]
    Mismatch {
        /// File.
        path: String,
        /// Which field differs.
        message: String,
    },
}

/// Largest accepted |exported(obs) - actor_mean(obs)| over the compared observations and
/// joints: float32 round-off of the same network, far below any behavioural difference.
pub const MAX_ACTION_DIFF: f64 = 1e-5;

/// Refuses the export meant for `exported` when its actions differ from the in-training
/// actor mean by more than [`MAX_ACTION_DIFF`] (an error naming the file and the difference).
pub fn check_agreement(
    agreement: &crate::play::ExportAgreement,
    exported: &Path,
) -> Result<(), PolicyError> {
    check_agreement_within(agreement, exported, MAX_ACTION_DIFF)
}

/// [`check_agreement`] with the largest accepted difference `limit` (NaN never agrees).
pub fn check_agreement_within(
    agreement: &crate::play::ExportAgreement,
    exported: &Path,
    limit: f64,
) -> Result<(), PolicyError> {
    if agreement.max_abs_diff.is_nan() || agreement.max_abs_diff > limit {
        return Err(PolicyError::Disagrees {
            path: exported.display().to_string(),
            max_abs_diff: agreement.max_abs_diff,
            limit,
        });
    }
    Ok(())
}

/// A stable 64-bit FNV-1a hash, hex.
pub fn fnv_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The observation layout of the running task's actor, from its declared terms
/// ([`chase_env::task::ACTOR_TERMS`]).
pub fn running_observation_layout() -> Vec<(String, usize, f64)> {
    chase_env::task::observations::observation_layout(chase_env::task::ACTOR_TERMS)
}

/// The observation tail of a policy that reads the linear-velocity estimate
/// ([`chase_env::task::observations::velocity::LINEAR_VELOCITY_TERM`]).
pub fn linear_velocity_tail() -> Vec<(String, usize, f64)> {
    let (name, size, scale) = chase_env::task::observations::velocity::LINEAR_VELOCITY_TERM;
    vec![(name.to_string(), size, scale)]
}

/// The observation tail of a policy with `observed` after its frames: none, the
/// linear-velocity estimate, or the estimate and its error integral
/// ([`chase_env::task::observations::velocity::ERROR_INTEGRAL_TERM`]).
pub fn observation_tail(
    observed: Option<chase_env::task::LinearVelocityObservation>,
) -> Vec<(String, usize, f64)> {
    chase_env::task::observations::velocity::tail_terms(observed)
        .iter()
        .map(|t| (t.layout.0.to_string(), t.layout.1, t.layout.2))
        .collect()
}

impl PolicyMetadata {
    /// Metadata for `robot` with the running task's observation.
    pub fn for_robot(
        robot: &Robot,
        policy_dt: f64,
        gait_periods: Vec<(f64, f64)>,
        config_json: &str,
    ) -> PolicyMetadata {
        PolicyMetadata {
            format: 1,
            joint_names: robot.joint_names.clone(),
            default_joint_pos: robot.default_joint_pos.clone(),
            action_scale: robot.action_scale.clone(),
            kp: robot.kp.clone(),
            kd: robot.kd.clone(),
            observation: running_observation_layout(),
            observation_history: 0,
            observation_tail: vec![],
            linear_velocity_noise: None,
            velocity_error_integral_s: None,
            command_scale: [chase_env::task::observations::COMMAND_SCALE; 3],
            gait_periods,
            physics_dt: robot.model.timestep(),
            policy_dt,
            config_hash: fnv_hash(config_json),
            deployment: None,
            training: None,
        }
    }

    /// Size of one actor frame.
    pub fn frame_dim(&self) -> usize {
        self.observation.iter().map(|o| o.1).sum()
    }

    /// Size of the policy's input: the frame, its history and the tail.
    pub fn obs_dim(&self) -> usize {
        chase_env::task::observations::history::stacked_size(
            self.frame_dim(),
            self.observation_history,
        ) + self.observation_tail.iter().map(|o| o.1).sum::<usize>()
    }

    /// Whether the policy reads the linear-velocity estimate after its frames.
    pub fn observes_linear_velocity(&self) -> bool {
        !self.observation_tail.is_empty()
    }

    /// What the policy reads after its frames, as the task's setting for a protocol that
    /// runs it in the training task, with the estimate drawn at `noise` (m/s): None without
    /// the estimate ([`chase_env::task::config::PROTOCOL_VELOCITY_NOISE`] keeps it as noisy
    /// as the task's other terms).
    pub fn velocity_observation(
        &self,
        noise: f64,
    ) -> Option<chase_env::task::LinearVelocityObservation> {
        self.observes_linear_velocity()
            .then_some(chase_env::task::LinearVelocityObservation {
                noise,
                error_integral_s: self.velocity_error_integral_s,
            })
    }

    /// The noise amplitude (m/s) of the linear-velocity estimate in training: the recorded
    /// one, or [`chase_env::task::config::PROTOCOL_VELOCITY_NOISE`] for an export before
    /// the record (format 4, whose runs all trained with it).
    pub fn training_velocity_noise(&self) -> f64 {
        self.linear_velocity_noise
            .unwrap_or(chase_env::task::config::PROTOCOL_VELOCITY_NOISE)
    }

    /// Checks that the gait `library` picks for forward speed `vx` is one the policy was
    /// trained on, with the same period: the phase clock, the policy's only view of the
    /// reference, runs on that period.
    pub fn check_gait(
        &self,
        library: &chase_env::gait::GaitLibrary,
        library_path: &str,
        vx: f64,
        path: &str,
    ) -> Result<(), PolicyError> {
        let g = library.nearest(vx);
        let trained = self
            .gait_periods
            .iter()
            .min_by(|a, b| (a.0 - g.speed).abs().total_cmp(&(b.0 - g.speed).abs()));
        match trained {
            Some(&(speed, period))
                if (speed - g.speed).abs() < 1e-6
                    && (period - g.period()).abs() <= 1e-9 * (1.0 + period) =>
            {
                Ok(())
            }
            _ => Err(PolicyError::Library {
                path: path.to_string(),
                message: format!(
                    "{library_path} gives {vx} m/s its {:.2} m/s gait (period {:.4} s), which \
                     the policy was not trained on (its gaits: {}); pass the library it \
                     trained with (`--library`)",
                    g.speed,
                    g.period(),
                    self.gait_periods
                        .iter()
                        .map(|(v, t)| format!("{v:.2} m/s / {t:.4} s"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        }
    }

    /// Checks the metadata against the robot it will drive; names the first difference.
    pub fn check(&self, robot: &Robot, path: &str) -> Result<(), PolicyError> {
        let bad = |message: String| PolicyError::Mismatch {
            path: path.to_string(),
            message,
        };
        if self.joint_names.len() != robot.joint_names.len() {
            return Err(bad(format!(
                "the policy drives {} joints, the robot has {}",
                self.joint_names.len(),
                robot.joint_names.len()
            )));
        }
        if self.joint_names != robot.joint_names {
            let i = self
                .joint_names
                .iter()
                .zip(&robot.joint_names)
                .position(|(a, b)| a != b)
                .unwrap_or(0);
            return Err(bad(format!(
                "joint order: policy has {:?} at action {i}, robot has {:?}",
                self.joint_names.get(i),
                robot.joint_names.get(i)
            )));
        }
        let same = |x: &f64, y: &f64| (x - y).abs() <= 1e-9 * (1.0 + y.abs());
        let close =
            |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(x, y));
        if !close(&self.default_joint_pos, &robot.default_joint_pos) {
            return Err(bad("default pose differs".into()));
        }
        if !close(&self.action_scale, &robot.action_scale) {
            return Err(bad("action scales differ".into()));
        }
        if !close(&self.kp, &robot.kp) || !close(&self.kd, &robot.kd) {
            return Err(bad("PD gains differ".into()));
        }
        if !(1..=METADATA_FORMAT).contains(&self.format) {
            return Err(bad(format!(
                "metadata format {} (this chase reads formats 1 to {METADATA_FORMAT})",
                self.format
            )));
        }
        if let Some(a) = self.linear_velocity_noise {
            let most = chase_env::task::config::MAX_VELOCITY_NOISE;
            if !(0.0..=most).contains(&a) {
                return Err(bad(format!(
                    "linear_velocity_noise = {a}: must be in [0, {most}] m/s"
                )));
            }
            if !self.observes_linear_velocity() {
                return Err(bad(
                    "linear_velocity_noise without the estimate in observation_tail".into(),
                ));
            }
        }
        if let Some(tau) = self.velocity_error_integral_s {
            let most = chase_env::task::config::MAX_ERROR_INTEGRAL_S;
            if !(tau > 0.0 && tau <= most) {
                return Err(bad(format!(
                    "velocity_error_integral_s = {tau}: must be in (0, {most}] s"
                )));
            }
            if !self.observes_linear_velocity() {
                return Err(bad(
                    "velocity_error_integral_s without the estimate in observation_tail".into(),
                ));
            }
        }
        for (key, dt) in [
            ("physics_dt", self.physics_dt),
            ("policy_dt", self.policy_dt),
        ] {
            if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
                return Err(bad(format!("{key} = {dt}: must be in (0, 1] s")));
            }
        }
        let scale = chase_env::task::observations::COMMAND_SCALE;
        if self.command_scale != [scale; 3] {
            return Err(bad(format!(
                "command_scale {:?}: the observation scales commands by {scale}",
                self.command_scale
            )));
        }
        // The deployment record is what an outside client runs from: it must be the
        // robot's, or a client and chase would run two different robots.
        if let Some(d) = &self.deployment {
            for (key, ours, robots) in [
                ("effort_limit", &d.effort_limit, &robot.effort),
                ("armature", &d.armature, &robot.armature),
                ("velocity_limit", &d.velocity_limit, &robot.velocity_limit),
            ] {
                if !close(ours, robots) {
                    let j = ours
                        .iter()
                        .zip(robots.iter())
                        .position(|(a, b)| !same(a, b))
                        .unwrap_or(ours.len().min(robots.len()));
                    return Err(bad(format!(
                        "deployment.{key} differs from the robot's at joint {j} ({:?} against {:?}; {} values against {})",
                        ours.get(j),
                        robots.get(j),
                        ours.len(),
                        robots.len()
                    )));
                }
            }
            // The command ranges a client keeps its commands inside: ordered, finite and
            // within what a G1 can be asked (10 m/s, 10 rad/s).
            for (k, [lo, hi]) in d.command_ranges.iter().enumerate() {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo.abs().max(hi.abs()) <= 10.0)
                {
                    return Err(bad(format!(
                        "deployment.command_ranges[{k}] = [{}, {}]: must be finite, min <= max, within +-10",
                        chase_env::config::short_number(*lo),
                        chase_env::config::short_number(*hi)
                    )));
                }
            }
            if d.gaits.is_empty() {
                return Err(bad(
                    "deployment.gaits is empty: a policy lists the gaits it trained on".into(),
                ));
            }
            // The clock and the starts a client runs from: a period of 0 or a start off in
            // the numbers would run it on NaN.
            for (k, g) in d.gaits.iter().enumerate() {
                if !(g.speed.is_finite() && g.period.is_finite() && g.period > 0.0) {
                    return Err(bad(format!(
                        "deployment.gaits[{k}]: speed {} m/s, period {} s (a finite speed and a period > 0 needed)",
                        chase_env::config::short_number(g.speed),
                        chase_env::config::short_number(g.period)
                    )));
                }
            }
            for (k, st) in d.running_starts.iter().enumerate() {
                let in_reach = |v: &f64| v.is_finite() && v.abs() <= MAX_START_VALUE;
                if !(st.speed.is_finite()
                    && (0.0..1.0).contains(&st.phase)
                    && st.qpos.iter().all(in_reach)
                    && st.qvel.iter().all(in_reach))
                {
                    return Err(bad(format!(
                        "deployment.running_starts[{k}]: speed {}, phase {} (in [0, 1)), qpos and qvel must be finite and within +-{MAX_START_VALUE}",
                        chase_env::config::short_number(st.speed),
                        chase_env::config::short_number(st.phase)
                    )));
                }
            }
        }
        if self.gait_periods.is_empty() {
            return Err(bad(
                "gait_periods is empty: a policy lists the periods of the gaits it trained on"
                    .into(),
            ));
        }
        if self.observation != running_observation_layout() {
            return Err(bad(format!(
                "observation layout differs ({} numbers)",
                self.frame_dim()
            )));
        }
        // The tail must be the one its settings give: a client computes what the names say.
        let expected = if self.observation_tail.is_empty() {
            vec![]
        } else {
            observation_tail(self.velocity_observation(0.0))
        };
        if self.observation_tail != expected {
            let with = observation_tail(Some(chase_env::task::LinearVelocityObservation {
                noise: 0.0,
                error_integral_s: Some(1.0),
            }));
            return Err(bad(format!(
                "observation_tail {:?}: this chase knows none, {:?}, or {:?} with velocity_error_integral_s",
                self.observation_tail,
                linear_velocity_tail(),
                with
            )));
        }
        let most = chase_env::task::config::MAX_ACTOR_HISTORY;
        if self.observation_history > most {
            return Err(bad(format!(
                "observation_history {} (at most {most})",
                self.observation_history
            )));
        }
        Ok(())
    }
}

/// Traces the actor mean (observation -> action) and saves it with `meta` inside.
pub fn export(
    vs: &mut nn::VarStore,
    model: &ActorCritic,
    meta: &PolicyMetadata,
    path: &Path,
) -> Result<(), PolicyError> {
    let err = |m: String| PolicyError::File {
        path: path.display().to_string(),
        message: crate::error::first_line(&m),
    };
    let example = Tensor::zeros([1, model.obs_dim], (Kind::Float, tch::Device::Cpu));
    // An exported policy is CPU TorchScript whatever device the networks learn on: they
    // move to the CPU for the trace and back after it.
    let device = vs.device();
    vs.set_device(tch::Device::Cpu);
    // Freeze while tracing and saving (a traced module saved unfrozen fails to load).
    vs.freeze();
    let traced = CModule::create_by_tracing("policy", "forward", &[example], &mut |x| {
        vec![model.mean(&x[0])]
    });
    let tmp = path.with_extension("pt.tmp");
    let saved = traced.and_then(|m| m.save(&tmp));
    vs.unfreeze();
    vs.set_device(device);
    saved.map_err(|e| err(e.to_string()))?;
    // Add the metadata record to the archive, next to the archive's other records.
    let json = serde_json::to_string_pretty(meta).map_err(|e| err(e.to_string()))?;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&tmp)
        .map_err(|e| err(e.to_string()))?;
    let mut zip = zip::ZipWriter::new_append(file)
        .map_err(|e| err(format!("not a TorchScript archive: {e}")))?;
    let prefix = {
        let mut names =
            zip::ZipArchive::new(std::fs::File::open(&tmp).map_err(|e| err(e.to_string()))?)
                .map_err(|e| err(e.to_string()))?;
        let first = names
            .by_index(0)
            .map_err(|e| err(e.to_string()))?
            .name()
            .to_string();
        first.split('/').next().unwrap_or("policy").to_string()
    };
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file(format!("{prefix}/extra/{METADATA_FILE}"), opts)
        .map_err(|e| err(e.to_string()))?;
    zip.write_all(json.as_bytes())
        .map_err(|e| err(e.to_string()))?;
    zip.finish().map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

/// Reads the metadata record of an exported policy.
pub fn read_metadata(path: &Path) -> Result<PolicyMetadata, PolicyError> {
    let err = |m: String| PolicyError::File {
        path: path.display().to_string(),
        message: crate::error::first_line(&m),
    };
    let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut z =
        zip::ZipArchive::new(f).map_err(|e| err(format!("not a TorchScript archive: {e}")))?;
    let name = (0..z.len())
        .filter_map(|i| z.by_index(i).ok().map(|e| e.name().to_string()))
        .find(|n| n.ends_with(&format!("extra/{METADATA_FILE}")))
        .ok_or_else(|| err(format!("no extra/{METADATA_FILE}: not exported by chase")))?;
    let mut text = String::new();
    z.by_name(&name)
        .map_err(|e| err(e.to_string()))?
        .read_to_string(&mut text)
        .map_err(|e| err(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| err(format!("metadata: {e}")))
}

/// An exported policy, checked against its robot.
pub struct Policy {
    /// The metadata.
    pub metadata: PolicyMetadata,
    /// The file it was loaded from, for messages.
    pub path: String,
    module: CModule,
}

impl Policy {
    /// Loads `path` and checks it against `robot`.
    pub fn load(path: &Path, robot: &Robot) -> Result<Policy, PolicyError> {
        let metadata = read_metadata(path)?;
        metadata.check(robot, &path.display().to_string())?;
        let module = CModule::load(path).map_err(|e| PolicyError::File {
            path: path.display().to_string(),
            message: crate::error::first_line(&e.to_string()),
        })?;
        let policy = Policy {
            metadata,
            path: path.display().to_string(),
            module,
        };
        policy.probe(robot.num_joints())?;
        Ok(policy)
    }

    /// Runs the module once on two rows of zero observations: its forward must run and
    /// return two rows of `joints` finite actions. A module edited inside its archive
    /// passes every metadata check; without the probe a forward that fails panics in the
    /// middle of a run, and a wider output hands each robot another robot's actions.
    fn probe(&self, joints: usize) -> Result<(), PolicyError> {
        let d = self.metadata.obs_dim() as i64;
        let x = Tensor::zeros([2, d], (Kind::Float, tch::Device::Cpu));
        let file = |message: String| PolicyError::File {
            path: self.path.clone(),
            message,
        };
        let y = tch::no_grad(|| self.module.forward_ts(&[x])).map_err(|e| {
            file(format!(
                "its forward fails on zero observations of {d} numbers: {}",
                crate::error::first_line(&e.to_string())
            ))
        })?;
        if y.size() != [2, joints as i64] {
            return Err(PolicyError::Mismatch {
                path: self.path.clone(),
                message: format!(
                    "its forward returns shape {:?} for 2 observations, the robot needs [2, {joints}] actions",
                    y.size()
                ),
            });
        }
        let mut out = vec![0.0f32; 2 * joints];
        y.to_kind(Kind::Float).copy_data(&mut out, 2 * joints);
        if !out.iter().all(|v| v.is_finite()) {
            return Err(file(
                "its forward returns non-finite actions for zero observations".into(),
            ));
        }
        Ok(())
    }

    /// Actions for a batch of observations (rows of `obs_dim`).
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        let d = self.metadata.obs_dim();
        assert_eq!(obs.len() % d, 0, "observations must be rows of {d}");
        let x = Tensor::from_slice(obs).view([(obs.len() / d) as i64, d as i64]);
        // `load` ran the forward once (`probe`); a module that fails only on other inputs
        // is not one `export` writes.
        let y = tch::no_grad(|| self.module.forward_ts(&[x])).expect("policy forward");
        let n = y.numel();
        let mut out = vec![0.0f32; n];
        y.to_kind(Kind::Float).copy_data(&mut out, n);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::play::ExportAgreement;

    fn agreement(max_abs_diff: f64) -> ExportAgreement {
        ExportAgreement {
            rows: 1,
            max_abs_diff,
            observations: vec![],
            actor_mean: vec![],
        }
    }

    #[test]
    fn a_difference_above_the_tolerance_is_refused() {
        let p = Path::new("run/policy.pt");
        assert!(check_agreement(&agreement(0.0), p).is_ok());
        assert!(check_agreement(&agreement(MAX_ACTION_DIFF), p).is_ok());
        let e = check_agreement(&agreement(3e-5), p)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "run/policy.pt: exported actions differ from the actor mean by 3.00e-5 (> 1e-5); nothing written there"
        );
    }

    /// Hand-edited metadata a client would run from: reversed or wild command ranges and
    /// empty gait lists are refused by key.
    #[test]
    fn metadata_with_unusable_ranges_or_no_gaits_is_refused_by_key() {
        let robot = Robot::load_default().unwrap();
        let mut meta = PolicyMetadata::for_robot(&robot, 0.02, vec![(3.0, 0.7)], "{}");
        meta.deployment = Some(Deployment {
            gaits: vec![TrainedGait {
                speed: 3.0,
                period: 0.7,
                phase_zero_touchdown: "left".into(),
            }],
            command_ranges: [[1.1, 3.7], [-0.75, 0.75], [-0.75, 0.75]],
            ..Deployment::for_robot(&robot)
        });
        meta.check(&robot, "p.pt").unwrap();
        let refused = |m: &PolicyMetadata, key: &str| {
            let e = m.check(&robot, "p.pt").unwrap_err().to_string();
            assert!(e.contains("p.pt") && e.contains(key), "{e}");
        };
        for bad in [[3.7, 1.1], [-5.0, 100.0], [f64::NAN, 1.0]] {
            let mut m = meta.clone();
            m.deployment.as_mut().unwrap().command_ranges[0] = bad;
            refused(&m, "deployment.command_ranges[0]");
        }
        let mut m = meta.clone();
        m.deployment.as_mut().unwrap().gaits.clear();
        refused(&m, "deployment.gaits is empty");
        let mut m = meta.clone();
        m.gait_periods.clear();
        refused(&m, "gait_periods is empty");
    }
}
