//! The declared observation terms of the running task: what each term reads, and the
//! actor and critic tables built from them.
use super::{MirrorRule, Noise, ObsInputs, ObsTerm};
use crate::spatial::rotate_to_body;
use crate::task::outputs::{NUM_JOINTS, NUM_OUTPUTS, NUM_OUTPUT_COORDS};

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

const BASE_ANGULAR_VELOCITY: ObsTerm = term(
    "base_angular_velocity",
    3,
    1.0,
    Some(Noise::AngularVelocity),
    ANGULAR_VELOCITY,
    base_angular_velocity,
);
const PROJECTED_GRAVITY: ObsTerm = term(
    "projected_gravity",
    3,
    1.0,
    Some(Noise::Gravity),
    VECTOR,
    projected_gravity_term,
);
const COMMAND_TERM: ObsTerm = term(
    "command_vx_vy_yaw_rate",
    3,
    COMMAND_SCALE,
    None,
    COMMAND,
    command,
);
const JOINT_POSITION: ObsTerm = term(
    "joint_position_minus_default",
    NUM_JOINTS,
    1.0,
    Some(Noise::JointPosition),
    MirrorRule::Joints,
    joint_position,
);
const JOINT_VELOCITY: ObsTerm = term(
    "joint_velocity",
    NUM_JOINTS,
    JOINT_VELOCITY_SCALE,
    Some(Noise::JointVelocity),
    MirrorRule::Joints,
    joint_velocity,
);
const PREVIOUS_ACTION: ObsTerm = term(
    "previous_action",
    NUM_JOINTS,
    1.0,
    None,
    MirrorRule::Joints,
    previous_action,
);
const GAIT_PHASE: ObsTerm = term(
    "gait_phase_sin_cos",
    2,
    1.0,
    None,
    MirrorRule::Negate,
    gait_phase,
);

/// A term without its noise (the critic sees the true state).
const fn clean(t: ObsTerm) -> ObsTerm {
    ObsTerm { noise: None, ..t }
}

/// The actor observation (what a deployed policy reads).
pub const ACTOR_TERMS: &[ObsTerm] = &[
    BASE_ANGULAR_VELOCITY,
    PROJECTED_GRAVITY,
    COMMAND_TERM,
    JOINT_POSITION,
    JOINT_VELOCITY,
    PREVIOUS_ACTION,
    GAIT_PHASE,
];

/// The critic's privileged observation (noise-free): the actor's terms without noise,
/// with the base's linear velocity and orientation, the stance foot and the CLF outputs.
pub const CRITIC_TERMS: &[ObsTerm] = &[
    term(
        "base_linear_velocity_body",
        3,
        1.0,
        None,
        VECTOR,
        base_linear_velocity,
    ),
    clean(BASE_ANGULAR_VELOCITY),
    term(
        "base_orientation",
        4,
        1.0,
        None,
        MirrorRule::Signs(&[1.0, -1.0, 1.0, -1.0]),
        base_orientation,
    ),
    clean(PROJECTED_GRAVITY),
    COMMAND_TERM,
    clean(JOINT_POSITION),
    clean(JOINT_VELOCITY),
    PREVIOUS_ACTION,
    GAIT_PHASE,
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
