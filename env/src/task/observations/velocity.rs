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
//!
//! With `error_integral_s = tau` two more numbers follow: the leaky integral of the planar
//! velocity error in the heading frame (the frame of the command),
//!
//! `zeta_k = lambda zeta_{k-1} + (1 - lambda) (c_{k-1} - v_h,k)`, `lambda = exp(-dt / tau)`,
//! `zeta_0 = 0`,
//!
//! `c_{k-1}` the (vx, vy) command of the policy step that ended at state `k`, `v_h,k` the
//! base's velocity in the heading frame there (m/s), observed as
//! `ERROR_INTEGRAL_TERM.2 zeta_k`. It is `(1/tau) int e^{-(t-s)/tau} e(s) ds`, the error's
//! mean over about the last `tau`: where a memoryless policy answers an error only in
//! proportion, so that its speed at a command is a calibration that moves with the floor,
//! this lets it answer the error's history (integral action with a leak, so that it
//! forgets a command segment it has left). It integrates the exact velocity: the estimate's
//! noise, independent per step, averages out of it; an estimator's bias would not, and is
//! not modelled.
use super::ObsInputs;
use crate::spatial::rotate_to_body;
use crate::task::config::LinearVelocityObservation;
use rand::Rng;

/// The estimate's layout in the export metadata's `observation_tail`: name, size, scale.
pub const LINEAR_VELOCITY_TERM: (&str, usize, f64) = ("base_linear_velocity_body", 3, 1.0);

/// Its mirror under `y -> -y`: a vector, so the lateral component changes sign.
pub const LINEAR_VELOCITY_MIRROR_SIGNS: [f32; 3] = [1.0, -1.0, 1.0];

/// The error integral's layout in `observation_tail`, after the estimate: name, size, scale
/// (5: the steady error of a speed calibration, a few cm/s, reads a few tenths).
pub const ERROR_INTEGRAL_TERM: (&str, usize, f64) = ("velocity_error_integral_heading", 2, 5.0);

/// Its mirror under `y -> -y`: the lateral error changes sign.
pub const ERROR_INTEGRAL_MIRROR_SIGNS: [f32; 2] = [1.0, -1.0];

/// One term after the stacked frames: its layout (name, size, scale) and its mirror signs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TailTerm {
    /// Name, size, scale (the export metadata's `observation_tail` entry).
    pub layout: (&'static str, usize, f64),
    /// Per component, its sign under the mirror `y -> -y`.
    pub mirror_signs: &'static [f32],
}

/// Every tail term in input order; a policy's tail is a prefix of it ([`tail_terms`]).
const TAIL_TERMS: [TailTerm; 2] = [
    TailTerm {
        layout: LINEAR_VELOCITY_TERM,
        mirror_signs: &LINEAR_VELOCITY_MIRROR_SIGNS,
    },
    TailTerm {
        layout: ERROR_INTEGRAL_TERM,
        mirror_signs: &ERROR_INTEGRAL_MIRROR_SIGNS,
    },
];

/// The terms after the stacked frames, in order: none, the estimate, or the estimate and
/// its error integral. What the input size, the mirror and the export's `observation_tail`
/// are all read from.
pub fn tail_terms(observed: Option<LinearVelocityObservation>) -> &'static [TailTerm] {
    let n = match observed {
        None => 0,
        Some(v) if v.error_integral_s.is_some() => 2,
        Some(_) => 1,
    };
    &TAIL_TERMS[..n]
}

/// Numbers after the stacked frames: 3 with the estimate, 2 more with its error integral,
/// else 0.
pub fn tail_size(observed: Option<LinearVelocityObservation>) -> usize {
    tail_terms(observed).iter().map(|t| t.layout.1).sum()
}

/// The policy's input size: `frame (history + 1)` numbers of stacked frames and the tail.
pub fn actor_input_size(
    frame: usize,
    history: usize,
    observed: Option<LinearVelocityObservation>,
) -> usize {
    super::history::stacked_size(frame, history) + tail_size(observed)
}

/// One step of the error integral: `zeta <- lambda zeta + (1 - lambda) (command - v)`,
/// `lambda = exp(-dt / tau)`, with `command` the (vx, vy) command of the step that ended
/// and `v` the heading-frame planar velocity at its end (m/s).
pub fn update_error_integral(
    zeta: &mut [f64; 2],
    tau: f64,
    dt: f64,
    command: [f64; 2],
    v: [f64; 2],
) {
    let lambda = (-dt / tau).exp();
    for k in 0..2 {
        zeta[k] = lambda * zeta[k] + (1.0 - lambda) * (command[k] - v[k]);
    }
}

/// Writes the observed error integral `scale zeta` into `out` (2 numbers).
pub fn write_error_integral(zeta: [f64; 2], out: &mut [f32]) {
    for (o, z) in out.iter_mut().zip(zeta) {
        *o = (ERROR_INTEGRAL_TERM.2 * z) as f32;
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant error is approached as `1 - lambda^k`: after `tau` about 63 %, and it is
    /// forgotten at the same rate once the error is gone.
    #[test]
    fn the_error_integral_is_a_leaky_mean_of_the_error() {
        let (tau, dt) = (1.0, 0.02);
        let mut zeta = [0.0; 2];
        for _ in 0..50 {
            update_error_integral(&mut zeta, tau, dt, [3.2, 0.0], [3.0, 0.1]);
        }
        let reached = 1.0 - (-1.0f64).exp();
        assert!((zeta[0] - 0.2 * reached).abs() < 1e-9, "{zeta:?}");
        assert!((zeta[1] + 0.1 * reached).abs() < 1e-9, "{zeta:?}");
        for _ in 0..50 {
            update_error_integral(&mut zeta, tau, dt, [3.2, 0.0], [3.2, 0.0]);
        }
        assert!((zeta[0] - 0.2 * reached * (-1.0f64).exp()).abs() < 1e-9);
        let mut out = [0.0f32; 2];
        write_error_integral(zeta, &mut out);
        assert!((out[0] as f64 - ERROR_INTEGRAL_TERM.2 * zeta[0]).abs() < 1e-6);
        let with = |error_integral_s| LinearVelocityObservation {
            noise: 0.0,
            error_integral_s,
        };
        assert_eq!(tail_size(None), 0);
        assert_eq!(tail_size(Some(with(None))), 3);
        assert_eq!(tail_size(Some(with(Some(1.0)))), 5);
    }
}
