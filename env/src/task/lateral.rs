//! Non-crossing lateral steps for the "adjust" velocity method
//! ([`crate::task::config::LateralSteps`]): where each swing foot lands, where the pelvis
//! is over the step, and the hip and ankle roll references that go with them.
//!
//! Offsets are lateral (stance-frame y), relative to the unadjusted reference, in metres.
//! Per step the body moves `u = vy T`; the trailing swing foot lands `e_T = sign(u)
//! min(|u|, c)` over its nominal place and the leading one `e_L = 2u - e_T`. The pelvis
//! starts a trailing step at `o_T = e_T / 2 - u` and a leading step at `o_L = -e_T / 2`,
//! and drifts `vy` relative to the stance foot; at a landing the frame moves to the new
//! stance foot, so the next step starts where this one ended:
//! `o_T + u - e_T = o_L` and `o_L + u - e_L = o_T`.
use crate::gait::Reference;
use crate::robot::Robot;
use crate::task::config::LateralSteps;
use crate::task::outputs::turn_and_shift;

/// The lateral offsets of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOffsets {
    /// Pelvis (and hands) offset at the start of the step (m); it grows by `vy tau`.
    pub pelvis_start: f64,
    /// Swing-foot offset at the start of the step: minus the last landing's (m).
    pub swing_start: f64,
    /// Swing-foot offset at its landing, the end of the step (m).
    pub swing_end: f64,
}

/// The offsets of a step with lateral travel `u = vy T` (m), the trailing foot's largest
/// shift `c` (m), and whether the swing foot is the leading one (on the side of motion).
pub fn step_offsets(u: f64, c: f64, leading: bool) -> StepOffsets {
    let e_t = u.signum() * u.abs().min(c);
    let e_l = 2.0 * u - e_t;
    if leading {
        StepOffsets {
            pelvis_start: -0.5 * e_t,
            swing_start: -e_t,
            swing_end: e_l,
        }
    } else {
        StepOffsets {
            pelvis_start: 0.5 * e_t - u,
            swing_start: -e_l,
            swing_end: e_t,
        }
    }
}

/// The hip and ankle roll joints of both legs, as indices into the reference's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct RollJoints {
    /// Hip roll joint index, left then right.
    pub hip: [usize; 2],
    /// Ankle roll joint index, left then right.
    pub ankle: [usize; 2],
    /// Ankle roll limits (rad), left then right.
    pub ankle_range: [[f64; 2]; 2],
}

impl RollJoints {
    /// The G1's roll joints by name; None when the robot lacks one of them.
    pub fn of(robot: &Robot) -> Option<RollJoints> {
        let idx = |n: &str| robot.joint_names.iter().position(|j| j == n);
        let hip = [idx("left_hip_roll_joint")?, idx("right_hip_roll_joint")?];
        let ankle = [
            idx("left_ankle_roll_joint")?,
            idx("right_ankle_roll_joint")?,
        ];
        Some(RollJoints {
            hip,
            ankle,
            ankle_range: [robot.joint_range[ankle[0]], robot.joint_range[ankle[1]]],
        })
    }
}

/// Smoothstep `3x^2 - 2x^3` on [0, 1] and its derivative.
fn smoothstep(x: f64) -> (f64, f64) {
    let x = x.clamp(0.0, 1.0);
    (x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x))
}

/// The adjust method with non-crossing steps: `tau` seconds into a step of `step_s`
/// seconds, every frame but the stance foot is shifted sideways by its offset (pelvis and
/// hands `pelvis_start + vy tau`, the swing foot a smoothstep from `swing_start` to
/// `swing_end`) and turned by `wz tau` about the stance foot; with `roll` and
/// `steps.hip_roll` the roll references follow.
pub fn adjust_stepping(
    r: &mut Reference,
    command: [f64; 2],
    tau: f64,
    step_s: f64,
    steps: &LateralSteps,
    roll: Option<&RollJoints>,
) {
    let [vy, wz] = command;
    let u = vy * step_s;
    let swing = 1 - r.stance;
    // The left foot (0) swings on the +y side of a right stance foot.
    let side = if swing == 0 { 1.0 } else { -1.0 };
    let o = step_offsets(u, steps.trail_shift_max_m, side * u > 0.0);
    let (h, dh) = smoothstep(tau / step_s);
    let body = (o.pelvis_start + vy * tau, vy);
    let foot = (
        o.swing_start + (o.swing_end - o.swing_start) * h,
        (o.swing_end - o.swing_start) * dh / step_s,
    );
    if let (Some(roll), true) = (roll, steps.hip_roll) {
        adjust_roll(r, roll, swing, body, foot);
    }
    turn_and_shift(r, wz, tau, |i| if i == 1 + swing { foot } else { body });
}

/// Hip roll `+ d theta` and ankle roll `- d theta` per leg, where `theta = atan2(dy, h)` is
/// the leg's lateral lean (foot-to-pelvis offset `dy` over the height `h`) and `d theta`
/// its change by the offsets (`(offset, rate)` of the body and of the swing foot; the
/// stance foot has none). Positive roll moves either foot to +y (both axes are +x).
fn adjust_roll(
    r: &mut Reference,
    roll: &RollJoints,
    swing: usize,
    body: (f64, f64),
    foot: (f64, f64),
) {
    let pelvis = r.frames[0];
    for leg in 0..2 {
        let f = r.frames[1 + leg];
        let (off, doff) = if leg == swing {
            (foot.0 - body.0, foot.1 - body.1)
        } else {
            (-body.0, -body.1)
        };
        let (dy0, ddy0) = (f.pos[1] - pelvis.pos[1], f.lin_vel[1] - pelvis.lin_vel[1]);
        let (h, dhh) = (pelvis.pos[2] - f.pos[2], pelvis.lin_vel[2] - f.lin_vel[2]);
        if h <= 1e-3 {
            continue;
        }
        let lean = |dy: f64, ddy: f64| (dy.atan2(h), (h * ddy - dy * dhh) / (h * h + dy * dy));
        let (t0, w0) = lean(dy0, ddy0);
        let (t1, w1) = lean(dy0 + off, ddy0 + doff);
        let (dt, dw) = (t1 - t0, w1 - w0);
        r.joints[roll.hip[leg]] += dt;
        r.joint_vel[roll.hip[leg]] += dw;
        let [lo, hi] = roll.ankle_range[leg];
        let a = r.joints[roll.ankle[leg]] - dt;
        r.joints[roll.ankle[leg]] = a.clamp(lo, hi);
        if (lo..=hi).contains(&a) {
            r.joint_vel[roll.ankle[leg]] -= dw;
        } else {
            r.joint_vel[roll.ankle[leg]] = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each step starts where the last ended (pelvis and swing foot, re-expressed in the
    /// new stance frame), the two landings of a stride sum to `2u`, the trailing landing
    /// moves at most `c` toward the stance foot, and with `c >= |u|` both land `u` over.
    #[test]
    fn steps_chain_into_a_periodic_stride_that_never_crosses() {
        for (u, c) in [
            (0.225, 0.04),
            (-0.225, 0.04),
            (0.02, 0.04),
            (-0.1, 0.0),
            (0.1, 1.0),
        ] {
            for leading in [true, false] {
                let a = step_offsets(u, c, leading);
                let b = step_offsets(u, c, !leading);
                // This step's pelvis end, less the landing, is the next step's start.
                assert!((a.pelvis_start + u - a.swing_end - b.pelvis_start).abs() < 1e-12);
                // The stance foot at offset 0 becomes the swing foot at -landing.
                assert!((b.swing_start + a.swing_end).abs() < 1e-12);
                assert!((a.swing_end + b.swing_end - 2.0 * u).abs() < 1e-12);
            }
            let trailing = step_offsets(u, c, false);
            assert!(trailing.swing_end.abs() <= c + 1e-12);
            assert!(trailing.swing_end * u >= 0.0);
            if c >= u.abs() {
                assert!((trailing.swing_end - u).abs() < 1e-12);
                assert!((step_offsets(u, c, true).swing_end - u).abs() < 1e-12);
            }
        }
        let zero = step_offsets(0.0, 0.04, true);
        assert_eq!(zero.pelvis_start + zero.swing_start + zero.swing_end, 0.0);
    }

    #[test]
    fn the_smoothstep_starts_and_lands_at_rest() {
        assert_eq!(smoothstep(0.0), (0.0, 0.0));
        assert_eq!(smoothstep(1.0), (1.0, 0.0));
        assert_eq!(smoothstep(0.5), (0.5, 1.5));
        assert_eq!(smoothstep(2.0), (1.0, 0.0));
    }
}
