//! The actor's linear-velocity estimate: with `task.actor_linear_velocity`, the policy's
//! input ends with the base's body-frame linear velocity after its stacked frames,
//!
//! `o_t = [f_t, f_{t-1}, ..., f_{t-H}, v_b + n]`, `v_b = R(q)^T v_world`,
//!
//! `n ~ U(-a, a)` per component in training ([`crate::task::config::LinearVelocityObservation`])
//! and in the protocols that run in the training task (Table I,
//! [`crate::task::config::PROTOCOL_VELOCITY_NOISE`]), 0 in the deployed ones. It is not part
//! of a frame: the history holds proprioception
//! alone, and a policy trained without it fine-tunes with three more input columns at the
//! end of its input layer, weighted 0 (`load_widening_actor_input`).
//!
//! The paper's actor reads no linear velocity (74 numbers); with one frame the lateral
//! speed is to be read from the joint velocities alone, so a lateral step is answered
//! feed-forward. A G1 has the estimate from its state estimator (leg kinematics and the
//! IMU), at the policy's rate.
use super::ObsInputs;
use crate::spatial::rotate_to_body;
use rand::Rng;

/// The estimate's layout in the export metadata's `observation_tail`: name, size, scale.
pub const LINEAR_VELOCITY_TERM: (&str, usize, f64) = ("base_linear_velocity_body", 3, 1.0);

/// Its mirror under `y -> -y`: a vector, so the lateral component changes sign.
pub const LINEAR_VELOCITY_MIRROR_SIGNS: [f32; 3] = [1.0, -1.0, 1.0];

/// Numbers after the stacked frames: 3 with the estimate, else 0.
pub const fn tail_size(observed: bool) -> usize {
    if observed {
        LINEAR_VELOCITY_TERM.1
    } else {
        0
    }
}

/// The policy's input size: `frame (history + 1)` numbers of stacked frames and the tail.
pub const fn actor_input_size(frame: usize, history: usize, velocity_observed: bool) -> usize {
    super::history::stacked_size(frame, history) + tail_size(velocity_observed)
}

/// Writes `v_b + n` into `out` (3 numbers), `n ~ U(-noise, noise)` drawn from `rng`
/// (nothing drawn at `noise` 0).
pub fn write_linear_velocity(inputs: &ObsInputs, noise: f64, rng: &mut impl Rng, out: &mut [f32]) {
    let v = inputs.data.qvel();
    let vb = rotate_to_body(inputs.quat, [v[0], v[1], v[2]]);
    for (o, x) in out.iter_mut().zip(vb) {
        let n = if noise > 0.0 {
            rng.random_range(-noise..noise)
        } else {
            0.0
        };
        *o = (LINEAR_VELOCITY_TERM.2 * (x + n)) as f32;
    }
}
