//! The observation terms of the running task, declared once.
//!
//! [`ACTOR_TERMS`] and [`CRITIC_TERMS`] are the tables the observations are built from
//! (in order, each term `clip(scale * (raw + noise))`), the mirror permutation of the
//! symmetry loss is derived from ([`crate::symmetry::actor_obs_mirror`]), and the export
//! metadata's layout is written from ([`observation_layout`]). No other code spells out an
//! offset: a term added here shows up in all three.
//!
//! The actor sees proprioception, the command and the gait clock (and, with
//! `task.actor_linear_velocity`, a linear-velocity estimate after its frames:
//! [`velocity`]); the critic also sees the base's linear velocity and orientation, the stance foot, and
//! the desired and actual CLF outputs.
use crate::gait::Reference;
use crate::robot::Robot;
use crate::spatial::projected_gravity;
use crate::task::outputs::NUM_OUTPUT_COORDS;
use mujoco_sys::Data;
use rand::Rng;

pub mod history;
mod terms;
pub mod velocity;
pub use terms::{ACTOR_TERMS, COMMAND_SCALE, CRITIC_TERMS, JOINT_VELOCITY_SCALE, OUTPUT_RATE_CLIP};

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

    pub(crate) fn outputs(&self) -> &OutputInputs<'a> {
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
