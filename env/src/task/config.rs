//! The running task's settings: the task (episode, commands, resets, noise, the
//! "adjust" velocity method, early termination) and the reward weights and scales, as
//! read from the `[task]` and `[task.rewards]` tables of a training config.
use serde::{Deserialize, Serialize};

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
    /// Contacts of non-foot geoms with the floor or with the robot's other geoms (a count).
    pub undesired_contact: f64,
    /// `sum max(0, -dist)` (m) over the contacts between two of the robot's own geoms: how
    /// deep one leg presses into the other (or an arm into the torso). `undesired_contact`
    /// counts such a contact the same at 0.1 mm and at 20 mm, and not at all between the
    /// feet's corner spheres; this term grows with the depth, so a policy that already
    /// touches its legs together is pulled apart by how far it presses. Leg clearance
    /// (`chase_env::clearance`) is the same quantity measured between the legs' geoms,
    /// contact or not. Weight per metre, e.g. -200: a 10 mm press costs 2 a second
    /// (default 0 = off).
    #[serde(default)]
    pub self_penetration: f64,
    /// Weight of each of the 10 mimic groups exp(-||z - z_d||^2 / sigma_z) (the paper's
    /// mimic ablation: 1.5 each with the CLF terms at 0) (default 0 = off).
    #[serde(default)]
    pub mimic: f64,
    /// sigma_z of the mimic groups, in order: joint positions, joint velocities, pelvis
    /// position, pelvis orientation, pelvis linear velocity, pelvis angular velocity, body
    /// positions, body orientations, body linear velocities, body angular velocities (feet
    /// and elbows), all in the yaw-aligned stance-foot frame.
    #[serde(default = "default_mimic_sigma")]
    pub mimic_sigma: [f64; 10],
    /// Time constant (s) of the low-pass filter on the velocities the goal terms compare
    /// with the command: `u_bar <- u_bar + (dt / tau) (u - u_bar)` per policy step on
    /// (vx, vy in the heading frame, yaw rate), started at the first step's velocity after
    /// each reset. 0 (the default, the authors' form) compares the instantaneous ones. A
    /// running G1 sways its yaw rate by +-1 rad/s and its lateral speed by +-0.4 m/s within
    /// every stride; against a kernel of width 0.5 the instantaneous terms barely see the
    /// mean the command asks for (the campaign's running policies followed Table I's
    /// yaw-rate steps at -0.04 of the command). A filter of 0.5 s leaves a fifth of a
    /// 0.6 s stride's sway, 1 / sqrt(1 + (2 pi tau / 0.6)^2), and rewards the mean.
    #[serde(default)]
    pub goal_filter_s: f64,
    /// exp(-(vx - vx_cmd)^2 / goal_forward_sigma) on the filtered forward speed in the
    /// heading frame: a narrower kernel on the forward speed alone, beside the joint (vx,
    /// vy) term. With `goal_sigma = 0.25` a forward error of 0.1 m/s costs the joint term
    /// 4 % and its slope there is 0.77 per m/s; with 0.02 here the same error costs 39 %
    /// and the slope is 6 (default 0 = off).
    #[serde(default)]
    pub goal_forward: f64,
    /// Scale of `goal_forward` ((m/s)^2; default 0.02).
    #[serde(default = "default_goal_forward_sigma")]
    pub goal_forward_sigma: f64,
    /// exp(-(vy - vy_cmd)^2 / goal_lateral_sigma) on the filtered lateral speed in the
    /// heading frame: the lateral counterpart of `goal_forward`. The running policies
    /// answer Table I's 0.75 m/s lateral steps at 0.36-0.52 of the command, an error of
    /// about 0.2-0.4 m/s. At 0.2 m/s the joint term (`goal_sigma = 0.25`) keeps 85 % with
    /// a slope of 1.4 per m/s; with 0.1 here this term keeps 67 % with a slope of 2.7, so
    /// weight 4 beside the joint term's 8 doubles the pull toward the lateral command
    /// (default 0 = off).
    #[serde(default)]
    pub goal_lateral: f64,
    /// Scale of `goal_lateral` ((m/s)^2; default 0.1).
    #[serde(default = "default_goal_lateral_sigma")]
    pub goal_lateral_sigma: f64,
}

fn default_goal_forward_sigma() -> f64 {
    0.02
}

fn default_goal_lateral_sigma() -> f64 {
    0.1
}

fn default_mimic_sigma() -> [f64; 10] {
    [0.5, 50.0, 0.05, 0.2, 1.0, 2.0, 0.1, 0.5, 2.0, 8.0]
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
            goal_filter_s: 0.0,
            contact_position: 4.0,
            contact_pos_sigma: 0.05,
            contact_velocity: 2.0,
            contact_vel_sigma: 0.3,
            torque_l2: -1e-5,
            action_rate: -1e-3,
            torque_limit: -1.0,
            joint_limit: -1.0,
            undesired_contact: -0.1,
            self_penetration: 0.0,
            mimic: 0.0,
            mimic_sigma: default_mimic_sigma(),
            goal_forward: 0.0,
            goal_forward_sigma: default_goal_forward_sigma(),
            goal_lateral: 0.0,
            goal_lateral_sigma: default_goal_lateral_sigma(),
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
    /// Share of resets that start on the slowest gait (or on the gait nearest
    /// `reset_gait_speed` when that is set) whatever the command, so that the policy
    /// learns the transition from that gait into the commanded one.
    pub slowest_reset_share: f64,
    /// The gait those resets start on, by speed (m/s): e.g. 1.0, the fastest walking gait,
    /// for a running policy on a merged walking + running library (the paper's walk -> run
    /// resets). None: the slowest gait (default).
    #[serde(default)]
    pub reset_gait_speed: Option<f64>,
    /// Share of resets that start standing: the default pose (each actuated joint offset by
    /// U(-0.1, 0.1) rad), at rest, at phase 0 of the command's gait, so that a policy
    /// learns to start from a stand (the authors' off-reference resets). Drawn only when
    /// above 0, so configs without it draw what they drew before [0].
    #[serde(default)]
    pub standing_reset_share: f64,
    /// Observation noise amplitudes: angular velocity, gravity, joint position, joint velocity.
    pub noise: [f64; 4],
    /// Rewards.
    pub rewards: RewardConfig,
    /// The "adjust" velocity method: the reference itself is shifted by the commanded
    /// lateral velocity and turned by the commanded yaw rate over each step (about the
    /// stance foot), in the training loop (default false).
    #[serde(default)]
    pub adjust_reference: bool,
    /// How the adjust method moves the reference sideways (with `adjust_reference`): None
    /// shifts every frame but the stance foot by `vy tau` (the paper's heuristic, default),
    /// which at a full lateral command brings the trailing foot across the stance foot;
    /// [`LateralSteps`] places steps that never cross.
    #[serde(default)]
    pub lateral_steps: Option<LateralSteps>,
    /// Early termination on falling behind: the episode fails when the integral of
    /// (commanded - achieved) forward speed in the heading frame exceeds this (m), the
    /// distance a robot that stands or backs away loses to the command (0 = off; default 0).
    #[serde(default)]
    pub max_lag_m: f64,
    /// Early termination on running ahead, the mirror of `max_lag_m`: the episode fails
    /// when the same integral falls below `-max_lead_m` (m), so that the incentive about
    /// the commanded speed is symmetric (0 = off, and the integral is floored at -0.5 m as
    /// before; default 0). With both set the achieved distance stays within
    /// `[-max_lead_m, max_lag_m]` of the commanded one over every command segment.
    #[serde(default)]
    pub max_lead_m: f64,
    /// Early termination on legs pressed into each other: the episode fails when a contact
    /// between a left-leg and a right-leg collision geom is deeper than this (m; the
    /// contact's `-dist`). The protocols count a leg clearance below -5 mm as a defect; a
    /// penalty on the depth pays per step and barely weighs on a press that lasts one step,
    /// where ending the episode costs the return that would have followed (0 = off;
    /// default 0).
    #[serde(default)]
    pub max_leg_press_m: f64,
    /// Slew-rate limit of the forward command (m/s^2). A resampled forward speed is
    /// approached at this rate instead of stepped to, as a deployed stack ramps its
    /// commands (the start/stop protocol ramps at 0.8 m/s^2), and a reset on the
    /// transition gait (`slowest_reset_share`) starts its command at that gait's speed
    /// (clipped into `vx`) and ramps to the drawn one. The gait follows the slewed
    /// command, with the phase carried over. None: commands step (default).
    #[serde(default)]
    pub vx_rate_limit: Option<f64>,
    /// Early termination on a tilted pelvis: the episode fails when the world-z component
    /// of the pelvis's z axis falls below this (cos of the largest tilt; 0.5 is the 60
    /// degrees that the deployed protocols count as a fall, 0.7 about 45 degrees). A
    /// walking policy that trained without it walks bent over at the hips, its pelvis
    /// pitched 55-65 degrees, with the pelvis still 0.67 m up (0 = off; default 0).
    #[serde(default)]
    pub min_pelvis_upright: f64,
    /// Share of command draws (at resets and resamples) that are the zero command
    /// (0, 0, 0): with commands uniform on 0-1.1 m/s a walking policy saw under 10 % of
    /// them near standing still (default 0).
    #[serde(default)]
    pub zero_command_share: f64,
    /// Previous actor frames the policy sees behind the current one, newest first
    /// (`observations::history`; at most [`MAX_ACTOR_HISTORY`]). 0: the current frame
    /// alone, the paper's actor (default).
    #[serde(default)]
    pub actor_history: usize,
    /// The base's linear velocity in the body frame, as a state estimator gives it, at the
    /// end of the actor's input, after its frames and their history
    /// ([`LinearVelocityObservation`]); None: the actor does not observe it, the paper's
    /// actor (default). The critic reads it either way.
    #[serde(default)]
    pub actor_linear_velocity: Option<LinearVelocityObservation>,
    /// Weaving commands, as an avoidance stack's pure pursuit sends them ([`Weave`]);
    /// None: no episode weaves (default).
    #[serde(default)]
    pub weave: Option<Weave>,
    /// Commands replayed from a recording of the autonomy stack's ([`Replay`]); None: no
    /// episode replays (default).
    #[serde(default)]
    pub replay: Option<Replay>,
    /// Sidestep commands at the bottom of the forward range ([`Sidestep`]); None: the
    /// uniform draw alone (default).
    #[serde(default)]
    pub sidestep: Option<Sidestep>,
}

/// Sidesteps for a walking policy: a share of the velocity draws (at resets and at each
/// resample, after the zero command) asks for little forward speed and a large lateral
/// one,
///
/// `vx ~ U(vx_lo, vx_lo + vx_span)`, `|vy| ~ U(vy_min, vy_max)` on a random side, `wz`
/// uniform,
///
/// where the uniform draw gives `|vy| >= vy_min` at `vx < vx_lo + vx_span` to a few per
/// cent of the draws. An avoidance stack asks exactly this of a robot standing next to a
/// wall. The lateral P(D) group still sets its own vy, so the sidesteps are heard in the
/// open-loop and heading groups.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidestep {
    /// Share of the velocity draws that are sidesteps.
    pub share: f64,
    /// Width of the forward range above the bottom of `vx` (m/s).
    pub vx_span: f64,
    /// Smallest lateral speed (m/s), below the vy range's end on either side.
    pub vy_min: f64,
}

/// The command-replay group (`super::replay`): a share of episodes hear a recorded
/// sequence of the stack's commands, from a random sample on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Replay {
    /// Share of episodes that replay, drawn after the other groups' draws (so that a
    /// config without it draws what it drew before).
    pub share: f64,
    /// The recording (`super::replay::CommandRecording`, JSON), relative to the working
    /// directory like the gait library.
    pub file: std::path::PathBuf,
}

/// A command group that weaves like a course: the episode follows a target line `y*`
/// (world y, the episode starting on y = 0) that changes side at random times, by pure
/// pursuit at the commanded forward speed `v`:
///
/// `rel = wrap(atan2(y* - y, L) - psi)`, `vy = clip(v sin(rel))`, `wz = clip(k rel)`,
///
/// clipped to the task's vy and wz ranges, so that the lateral and yaw-rate commands share
/// their sign and saturate together, and flip when the target does. At each switch the
/// target moves to the other side, `|y*|` drawn from `offset_m`, and the next switch is
/// `switch_s` seconds away. The stack of `configs/autonomy/g1.toml` sends such commands
/// along a slalom (a side per post, twice a second at 3 m/s), which the other groups never
/// draw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weave {
    /// Share of episodes that weave, drawn at the reset before the other groups (which
    /// share the rest as `command_shares` says).
    pub share: f64,
    /// Range of the target line's distance from y = 0 (m).
    pub offset_m: [f64; 2],
    /// Range of the time between switches (s).
    pub switch_s: [f64; 2],
    /// Pursuit look-ahead `L` (m).
    pub lookahead_m: f64,
    /// Heading gain `k` (1/s).
    pub heading_gain: f64,
}

/// The longest actor history a config may ask for (policy steps; 0.4 s at 50 Hz).
pub const MAX_ACTOR_HISTORY: usize = 20;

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
            reset_gait_speed: None,
            standing_reset_share: 0.0,
            noise: [0.2, 0.05, 0.01, 0.5],
            rewards: RewardConfig::default(),
            adjust_reference: false,
            lateral_steps: None,
            max_lag_m: 0.0,
            max_lead_m: 0.0,
            max_leg_press_m: 0.0,
            vx_rate_limit: None,
            weave: None,
            replay: None,
            sidestep: None,
            min_pelvis_upright: 0.0,
            zero_command_share: 0.0,
            actor_history: 0,
            actor_linear_velocity: None,
        }
    }
}

/// The actor's view of the base's linear velocity: `v_b + n`, `v_b` the body-frame
/// velocity of the free joint (m/s; `R(q)^T v_world`) and `n ~ U(-a, a)` per component,
/// drawn per step, after the actor frame's and the critic's draws. The deployed robot
/// reads it from its state estimator (a kinematic-inertial filter on the G1), so the
/// noise stands for that estimator's error. The protocols that run in the training task
/// (Table I, `chase play`), which keep the training noise of the other terms
/// (`TaskConfig::default().noise`), draw it at [`PROTOCOL_VELOCITY_NOISE`]; the deployed
/// ones (the policy sets, the courses, sim-to-sim) run every term noise-free.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearVelocityObservation {
    /// `a` (m/s), in `[0, MAX_VELOCITY_NOISE]`.
    pub noise: f64,
    /// With a time constant `tau` (s), the actor also reads the leaky integral of the
    /// planar velocity error, `zeta_k = lambda zeta_{k-1} + (1 - lambda) (c_{k-1} - v_k)`,
    /// `lambda = exp(-dt / tau)` (`observations::velocity`): what a memoryless policy needs
    /// to hold a speed against what it cannot see (the floor's friction) rather than by a
    /// calibration. In `(0, MAX_ERROR_INTEGRAL_S]`; None: not observed (default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_integral_s: Option<f64>,
}

/// The longest accepted `actor_linear_velocity.error_integral_s` (s): past it the integral
/// outlasts a command segment.
pub const MAX_ERROR_INTEGRAL_S: f64 = 10.0;

/// The linear-velocity noise (m/s) of the protocols that run a policy in the training task
/// (the amplitude `configs/train` trains with).
pub const PROTOCOL_VELOCITY_NOISE: f64 = 0.2;

/// The largest accepted `actor_linear_velocity.noise` (m/s): past it the estimate says
/// less than its noise at walking speeds.
pub const MAX_VELOCITY_NOISE: f64 = 1.0;

impl TaskConfig {
    /// Checks ranges and shares; on error returns (key, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        if let Some(LinearVelocityObservation {
            noise,
            error_integral_s,
        }) = self.actor_linear_velocity
        {
            if !(0.0..=MAX_VELOCITY_NOISE).contains(&noise) {
                return Err((
                    "task.actor_linear_velocity.noise".into(),
                    format!("must be in [0, {MAX_VELOCITY_NOISE}] m/s, got {noise}"),
                ));
            }
            if let Some(tau) = error_integral_s {
                if !(tau > 0.0 && tau <= MAX_ERROR_INTEGRAL_S) {
                    return Err((
                        "task.actor_linear_velocity.error_integral_s".into(),
                        format!("must be in (0, {MAX_ERROR_INTEGRAL_S}] s, got {tau}"),
                    ));
                }
            }
        }
        if self.actor_history > MAX_ACTOR_HISTORY {
            return Err((
                "task.actor_history".into(),
                format!(
                    "at most {MAX_ACTOR_HISTORY} frames, got {}",
                    self.actor_history
                ),
            ));
        }
        if let Some(v) = self.reset_gait_speed {
            if !(v.is_finite() && v >= 0.0) {
                return Err((
                    "task.reset_gait_speed".into(),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        for (key, share) in [
            ("task.slowest_reset_share", self.slowest_reset_share),
            ("task.standing_reset_share", self.standing_reset_share),
            ("task.zero_command_share", self.zero_command_share),
        ] {
            if !(0.0..=1.0).contains(&share) {
                return Err((key.into(), format!("must be in [0, 1], got {share}")));
            }
        }
        for (key, value) in [
            ("task.max_lag_m", self.max_lag_m),
            ("task.max_lead_m", self.max_lead_m),
            ("task.max_leg_press_m", self.max_leg_press_m),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err((key.into(), format!("must be finite and >= 0, got {value}")));
            }
        }
        if !(0.0..1.0).contains(&self.min_pelvis_upright) {
            return Err((
                "task.min_pelvis_upright".into(),
                format!("must be in [0, 1), got {}", self.min_pelvis_upright),
            ));
        }
        if let Some(rate) = self.vx_rate_limit {
            if !(rate.is_finite() && rate > 0.0) {
                return Err((
                    "task.vx_rate_limit".into(),
                    format!("must be finite and > 0 (m/s^2), got {rate}"),
                ));
            }
        }
        for (key, sigma) in [
            ("task.rewards.goal_sigma", self.rewards.goal_sigma),
            (
                "task.rewards.goal_forward_sigma",
                self.rewards.goal_forward_sigma,
            ),
            (
                "task.rewards.goal_lateral_sigma",
                self.rewards.goal_lateral_sigma,
            ),
        ] {
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err((key.into(), format!("must be finite and > 0, got {sigma}")));
            }
        }
        if let Some(steps) = &self.lateral_steps {
            let c = steps.trail_shift_max_m;
            if !(c.is_finite() && c >= 0.0) {
                return Err((
                    "task.lateral_steps.trail_shift_max_m".into(),
                    format!("must be finite and >= 0 (m), got {c}"),
                ));
            }
            if !self.adjust_reference {
                return Err((
                    "task.lateral_steps".into(),
                    "shapes the adjust method: needs task.adjust_reference = true".into(),
                ));
            }
        }
        if let Some(w) = &self.weave {
            let bad = |key: &str, message: String| Err((format!("task.weave.{key}"), message));
            if !(0.0..=1.0).contains(&w.share) {
                return bad("share", format!("must be in [0, 1], got {}", w.share));
            }
            let [lo, hi] = w.offset_m;
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return bad(
                    "offset_m",
                    format!("need 0 <= lo <= hi (m), got [{lo}, {hi}]"),
                );
            }
            let [lo, hi] = w.switch_s;
            if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
                return bad(
                    "switch_s",
                    format!("need 0 < lo <= hi (s), got [{lo}, {hi}]"),
                );
            }
            if !(w.lookahead_m.is_finite() && w.lookahead_m > 0.0) {
                return bad(
                    "lookahead_m",
                    format!("must be finite and > 0 (m), got {}", w.lookahead_m),
                );
            }
            if !(w.heading_gain.is_finite() && w.heading_gain >= 0.0) {
                return bad(
                    "heading_gain",
                    format!("must be finite and >= 0 (1/s), got {}", w.heading_gain),
                );
            }
        }
        if let Some(st) = &self.sidestep {
            let bad = |key: &str, message: String| Err((format!("task.sidestep.{key}"), message));
            if !(0.0..=1.0).contains(&st.share) {
                return bad("share", format!("must be in [0, 1], got {}", st.share));
            }
            if !(st.vx_span.is_finite() && st.vx_span >= 0.0) {
                return bad(
                    "vx_span",
                    format!("must be finite and >= 0 (m/s), got {}", st.vx_span),
                );
            }
            let reach = (-self.vy[0]).min(self.vy[1]);
            if !(st.vy_min.is_finite() && st.vy_min >= 0.0 && st.vy_min < reach) {
                return bad(
                    "vy_min",
                    format!(
                        "must be >= 0 and below the vy range's end on both sides ({reach} m/s), got {}",
                        st.vy_min
                    ),
                );
            }
        }
        if let Some(r) = &self.replay {
            if !(0.0..=1.0).contains(&r.share) {
                return Err((
                    "task.replay.share".into(),
                    format!("must be in [0, 1], got {}", r.share),
                ));
            }
        }
        let sum: f64 = self.command_shares.iter().sum();
        if (sum - 1.0).abs() > 1e-6 || self.command_shares.iter().any(|&x| x < 0.0) {
            return Err((
                "task.command_shares".into(),
                format!("must be >= 0 and sum to 1, got {sum}"),
            ));
        }
        // Each range inside a bound no command of a humanoid comes near: a 1e308 m/s
        // command makes every reward term NaN on the first step.
        for (k, r, bound) in [
            ("task.vx", self.vx, 20.0),
            ("task.vy", self.vy, 20.0),
            ("task.wz", self.wz, 20.0),
            ("task.resample_s", self.resample_s, 3600.0),
            ("task.lateral_kp", self.lateral_kp, 100.0),
            ("task.lateral_kd", self.lateral_kd, 100.0),
            ("task.lateral_target", self.lateral_target, 100.0),
        ] {
            if r[0].is_nan() || r[1].is_nan() || r[0] >= r[1] {
                return Err((k.into(), format!("need lo < hi, got [{}, {}]", r[0], r[1])));
            }
            if r[0] < -bound || r[1] > bound {
                return Err((
                    k.into(),
                    format!(
                        "must lie in [-{bound}, {bound}], got [{:e}, {:e}]",
                        r[0], r[1]
                    ),
                ));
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

/// Non-crossing lateral steps for the adjust method (`[task.lateral_steps]`).
///
/// With a lateral command `vy` and step duration `T` the body moves `u = vy T` sideways per
/// step. The uniform shift lands every swing foot `u` over its nominal place, so the
/// trailing foot (the one on the side away from the motion) lands `u` closer to the stance
/// foot: at `vy = 0.75` m/s and `T = 0.3` s that is 0.225 m, more than the library's
/// 0.14-0.17 m of lateral foot separation. Here the trailing foot moves at most `c`
/// (`trail_shift_max_m`) toward the stance foot and the leading foot takes the rest, so the
/// two landings still sum to `2u` per stride:
///
/// `e_T = sign(u) min(|u|, c)`, `e_L = 2u - e_T`,
///
/// the pelvis (and hands) drift `vy` relative to the stance foot from `o_T = e_T / 2 - u`
/// (trailing step) or `o_L = -e_T / 2` (leading step), so that the pelvis path is periodic
/// and centred over the stride, and the swing foot moves from `-e_prev` (where the last
/// landing left it) to `e_s` by a smoothstep. With `hip_roll` the hip roll references
/// follow the new lateral foot-to-pelvis offsets, `atan2(dy, h)` changed by the shift, and
/// the ankle roll takes the opposite angle (clipped into its range) so the foot stays flat.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateralSteps {
    /// The largest shift of the trailing foot's landing toward the stance foot, `c` (m).
    pub trail_shift_max_m: f64,
    /// Whether the hip and ankle roll references follow the shifted feet.
    pub hip_roll: bool,
}
