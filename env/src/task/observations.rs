//! The observation terms of the running task, declared once.
//!
//! [`ACTOR_TERMS`] and [`CRITIC_TERMS`] are the tables the observations are built from
//! (in order, each term `clip(scale * (raw + noise))`), the mirror permutation of the
//! symmetry loss is derived from ([`crate::symmetry::actor_obs_mirror`]), and the export
//! metadata's layout is written from ([`observation_layout`]). No other code spells out an
//! offset: a term added here shows up in all three.
//!
//! The actor sees proprioception, the command and the gait clock;
//! the critic also sees the base's linear velocity and orientation, the stance foot, and
//! the desired and actual CLF outputs.
use crate::gait::Reference;
use crate::robot::Robot;
use crate::spatial::{projected_gravity, rotate_to_body};
use crate::task::outputs::{NUM_JOINTS, NUM_OUTPUTS, NUM_OUTPUT_COORDS};
use mujoco_sys::Data;
use rand::Rng;

/// Where a term's noise amplitude comes from: the entry of
/// [`crate::task::TaskConfig::noise`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Noise {
    /// `noise[0]`: base angular velocity (rad/s).
    AngularVelocity = 0,
    /// `noise[1]`: projected gravity.
    Gravity = 1,
    /// `noise[2]`: joint positions (rad).
    JointPosition = 2,
    /// `noise[3]`: joint velocities (rad/s).
    JointVelocity = 3,
}

/// How a term maps under the left-right mirror (the reflection `y -> -y` of
/// [`crate::Mirror`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MirrorRule {
    /// Each component keeps its index and takes the sign (vectors and pseudovectors).
    Signs(&'static [f32]),
    /// Joint-indexed: entry `j` becomes `sign_j x[partner_j]`.
    Joints,
    /// Every component changes sign (the gait clock moves by half a cycle: the mirrored
    /// state is the other foot's step, so `(sin, cos) -> (-sin, -cos)`).
    Negate,
    /// The two components swap (a one-hot over the two feet).
    Swap,
    /// Not defined (a term the symmetry loss never sees).
    Undefined,
}

/// What the terms read: one environment's simulation, command, last action and gait
/// clock, with the quantities several terms share computed once; the critic's terms also
/// read the CLF outputs.
pub struct ObsInputs<'a> {
    /// The robot.
    pub robot: &'a Robot,
    /// The environment's simulation.
    pub data: &'a Data,
    /// The command (vx, vy, yaw rate).
    pub command: [f64; 3],
    /// The last action.
    pub action: &'a [f64],
    /// Base orientation (w-first).
    pub quat: [f64; 4],
    /// Gravity in the base frame.
    pub gravity: [f64; 3],
    /// The gait clock `(sin 2 pi phi, cos 2 pi phi)`.
    pub phase: [f64; 2],
    /// The outputs the critic terms read (None: actor terms only).
    pub outputs: Option<OutputInputs<'a>>,
}

/// The CLF outputs at the current state, for the critic's terms.
pub struct OutputInputs<'a> {
    /// The reference at the current state.
    pub reference: &'a Reference,
    /// Desired outputs (y 56, dy 51).
    pub desired: (Vec<f64>, Vec<f64>),
    /// Actual outputs (y 56, dy 51).
    pub actual: (&'a [f64], &'a [f64]),
}

impl<'a> ObsInputs<'a> {
    /// The inputs of the actor terms: `data`'s state, `command`, `action` and the gait
    /// phase `phi` in [0, 1).
    pub fn actor(
        robot: &'a Robot,
        data: &'a Data,
        command: [f64; 3],
        action: &'a [f64],
        phi: f64,
    ) -> ObsInputs<'a> {
        let q = data.qpos();
        let quat = [q[3], q[4], q[5], q[6]];
        let (s2, c2) = (2.0 * std::f64::consts::PI * phi).sin_cos();
        ObsInputs {
            robot,
            data,
            command,
            action,
            quat,
            gravity: projected_gravity(quat),
            phase: [s2, c2],
            outputs: None,
        }
    }

    fn outputs(&self) -> &OutputInputs<'a> {
        self.outputs
            .as_ref()
            .expect("a critic term needs the CLF outputs in its inputs")
    }
}

/// One observation term.
#[derive(Debug, Clone, Copy)]
pub struct ObsTerm {
    /// Name (the export metadata's key).
    pub name: &'static str,
    /// Number of values.
    pub size: usize,
    /// Multiplier applied after the noise.
    pub scale: f64,
    /// Uniform noise `U(-a, a)` added to the raw value, `a` from the config.
    pub noise: Option<Noise>,
    /// Symmetric clip applied last.
    pub clip: Option<f64>,
    /// Mirror rule.
    pub mirror: MirrorRule,
    /// Writes the `size` raw values.
    pub read: fn(&ObsInputs, &mut [f64]),
}

fn base_angular_velocity(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.data.qvel()[3..6]);
}
fn projected_gravity_term(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.gravity);
}
fn command(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.command);
}
fn joint_position(i: &ObsInputs, out: &mut [f64]) {
    let q = i.data.qpos();
    for (j, (o, &a)) in out.iter_mut().zip(&i.robot.qpos_adr).enumerate() {
        *o = q[a] - i.robot.default_joint_pos[j];
    }
}
fn joint_velocity(i: &ObsInputs, out: &mut [f64]) {
    let v = i.data.qvel();
    for (o, &a) in out.iter_mut().zip(&i.robot.dof_adr) {
        *o = v[a];
    }
}
fn previous_action(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(i.action);
}
fn gait_phase(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.phase);
}
fn base_linear_velocity(i: &ObsInputs, out: &mut [f64]) {
    let v = i.data.qvel();
    out.copy_from_slice(&rotate_to_body(i.quat, [v[0], v[1], v[2]]));
}
fn base_orientation(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.quat);
}
fn stance_foot(i: &ObsInputs, out: &mut [f64]) {
    let stance = i.outputs().reference.stance;
    out[0] = (stance == 0) as u8 as f64;
    out[1] = (stance == 1) as u8 as f64;
}
fn desired_outputs(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.outputs().desired.0);
}
fn actual_outputs(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(i.outputs().actual.0);
}
fn desired_output_rates(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(&i.outputs().desired.1);
}
fn actual_output_rates(i: &ObsInputs, out: &mut [f64]) {
    out.copy_from_slice(i.outputs().actual.1);
}

const fn term(
    name: &'static str,
    size: usize,
    scale: f64,
    noise: Option<Noise>,
    mirror: MirrorRule,
    read: fn(&ObsInputs, &mut [f64]),
) -> ObsTerm {
    ObsTerm {
        name,
        size,
        scale,
        noise,
        clip: None,
        mirror,
        read,
    }
}

/// Scale of the command entries (in every observation and the export metadata).
pub const COMMAND_SCALE: f64 = 2.0;
/// Scale of the joint velocities.
pub const JOINT_VELOCITY_SCALE: f64 = 0.05;
/// Clip of the output rates in the critic observation.
pub const OUTPUT_RATE_CLIP: f64 = 20.0;

const ANGULAR_VELOCITY: MirrorRule = MirrorRule::Signs(&[-1.0, 1.0, -1.0]);
const VECTOR: MirrorRule = MirrorRule::Signs(&[1.0, -1.0, 1.0]);
const COMMAND: MirrorRule = MirrorRule::Signs(&[1.0, -1.0, -1.0]);

/// The actor observation (what a deployed policy reads).
pub const ACTOR_TERMS: &[ObsTerm] = &[
    term(
        "base_angular_velocity",
        3,
        1.0,
        Some(Noise::AngularVelocity),
        ANGULAR_VELOCITY,
        base_angular_velocity,
    ),
    term(
        "projected_gravity",
        3,
        1.0,
        Some(Noise::Gravity),
        VECTOR,
        projected_gravity_term,
    ),
    term(
        "command_vx_vy_yaw_rate",
        3,
        COMMAND_SCALE,
        None,
        COMMAND,
        command,
    ),
    term(
        "joint_position_minus_default",
        NUM_JOINTS,
        1.0,
        Some(Noise::JointPosition),
        MirrorRule::Joints,
        joint_position,
    ),
    term(
        "joint_velocity",
        NUM_JOINTS,
        JOINT_VELOCITY_SCALE,
        Some(Noise::JointVelocity),
        MirrorRule::Joints,
        joint_velocity,
    ),
    term(
        "previous_action",
        NUM_JOINTS,
        1.0,
        None,
        MirrorRule::Joints,
        previous_action,
    ),
    term(
        "gait_phase_sin_cos",
        2,
        1.0,
        None,
        MirrorRule::Negate,
        gait_phase,
    ),
];

/// The critic's privileged observation (noise-free).
pub const CRITIC_TERMS: &[ObsTerm] = &[
    term(
        "base_linear_velocity_body",
        3,
        1.0,
        None,
        VECTOR,
        base_linear_velocity,
    ),
    term(
        "base_angular_velocity",
        3,
        1.0,
        None,
        ANGULAR_VELOCITY,
        base_angular_velocity,
    ),
    term(
        "base_orientation",
        4,
        1.0,
        None,
        MirrorRule::Signs(&[1.0, -1.0, 1.0, -1.0]),
        base_orientation,
    ),
    term(
        "projected_gravity",
        3,
        1.0,
        None,
        VECTOR,
        projected_gravity_term,
    ),
    term(
        "command_vx_vy_yaw_rate",
        3,
        COMMAND_SCALE,
        None,
        COMMAND,
        command,
    ),
    term(
        "joint_position_minus_default",
        NUM_JOINTS,
        1.0,
        None,
        MirrorRule::Joints,
        joint_position,
    ),
    term(
        "joint_velocity",
        NUM_JOINTS,
        JOINT_VELOCITY_SCALE,
        None,
        MirrorRule::Joints,
        joint_velocity,
    ),
    term(
        "previous_action",
        NUM_JOINTS,
        1.0,
        None,
        MirrorRule::Joints,
        previous_action,
    ),
    term(
        "gait_phase_sin_cos",
        2,
        1.0,
        None,
        MirrorRule::Negate,
        gait_phase,
    ),
    term(
        "stance_foot_one_hot",
        2,
        1.0,
        None,
        MirrorRule::Swap,
        stance_foot,
    ),
    term(
        "desired_outputs",
        NUM_OUTPUT_COORDS,
        1.0,
        None,
        MirrorRule::Undefined,
        desired_outputs,
    ),
    term(
        "actual_outputs",
        NUM_OUTPUT_COORDS,
        1.0,
        None,
        MirrorRule::Undefined,
        actual_outputs,
    ),
    ObsTerm {
        clip: Some(OUTPUT_RATE_CLIP),
        ..term(
            "desired_output_rates",
            NUM_OUTPUTS,
            1.0,
            None,
            MirrorRule::Undefined,
            desired_output_rates,
        )
    },
    ObsTerm {
        clip: Some(OUTPUT_RATE_CLIP),
        ..term(
            "actual_output_rates",
            NUM_OUTPUTS,
            1.0,
            None,
            MirrorRule::Undefined,
            actual_output_rates,
        )
    },
];

/// Total size of a table of terms.
pub const fn observation_size(terms: &[ObsTerm]) -> usize {
    let mut i = 0;
    let mut n = 0;
    while i < terms.len() {
        n += terms[i].size;
        i += 1;
    }
    n
}

/// Actor observation size.
pub const ACTOR_OBS: usize = observation_size(ACTOR_TERMS);
/// Critic observation size.
pub const CRITIC_OBS: usize = observation_size(CRITIC_TERMS);

/// The largest term (scratch size).
const MAX_TERM: usize = NUM_OUTPUT_COORDS;

/// The layout `(name, size, scale)` of a table, in order (the export metadata's
/// `observation`).
pub fn observation_layout(terms: &[ObsTerm]) -> Vec<(String, usize, f64)> {
    terms
        .iter()
        .map(|t| (t.name.to_string(), t.size, t.scale))
        .collect()
}

/// The term named `name` and its offset in the table.
pub fn find_term(terms: &[ObsTerm], name: &str) -> Option<(usize, ObsTerm)> {
    let mut offset = 0;
    for t in terms {
        if t.name == name {
            return Some((offset, *t));
        }
        offset += t.size;
    }
    None
}

/// Writes the observation of `terms` into `out`, each value `clip(scale * (raw + n))`
/// with `n ~ U(-a, a)` drawn from `rng` in table order for the terms with noise
/// (`a = noise[slot]`; 0 draws nothing).
pub fn write_observation(
    terms: &[ObsTerm],
    inputs: &ObsInputs,
    noise: &[f64; 4],
    rng: &mut impl Rng,
    out: &mut [f32],
) {
    let mut raw = [0.0f64; MAX_TERM];
    let mut k = 0;
    for term in terms {
        let raw = &mut raw[..term.size];
        (term.read)(inputs, raw);
        for &x in raw.iter() {
            let mut y = x;
            if let Some(slot) = term.noise {
                let a = noise[slot as usize];
                y += if a > 0.0 {
                    rng.random_range(-a..a)
                } else {
                    0.0
                };
            }
            let mut y = term.scale * y;
            if let Some(c) = term.clip {
                y = y.clamp(-c, c);
            }
            out[k] = y as f32;
            k += 1;
        }
    }
    debug_assert_eq!(k, out.len());
}

/// The inputs of every term (actor and critic) for one environment of the task.
pub(crate) fn inputs<'a>(
    robot: &'a Robot,
    data: &'a Data,
    task: &'a crate::task::state::EnvTask,
    phi: f64,
    outputs: &'a (Reference, Vec<f64>, Vec<f64>),
) -> ObsInputs<'a> {
    ObsInputs {
        outputs: Some(OutputInputs {
            reference: &outputs.0,
            desired: crate::task::outputs::desired_outputs(&outputs.0),
            actual: (&outputs.1, &outputs.2),
        }),
        ..ObsInputs::actor(robot, data, task.command, &task.action, phi)
    }
}
