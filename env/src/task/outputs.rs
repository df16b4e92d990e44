//! The CLF outputs of the running task (paper section IV-A): 51 velocity outputs y, the
//! 21 joints, then for the pelvis, both feet and both hands the position (3) and the
//! orientation (3, by box-minus) in the yaw-aligned frame of the stance foot latched at
//! touchdown.
//!
//! Each output is a double integrator with `eta = (y_act - y_des, dy_act - dy_des)` and
//! `P` from the closed-form CARE of `A = [[0, 1], [0, 0]]`, `B = (0, 1)`,
//! `Q = diag(q1, q2)`, `R = r`:
//! `p12 = sqrt(q1 r)`, `p22 = sqrt(r (q2 + 2 p12))`, `p11 = p12 p22 / r`, and
//! `V = sum_i eta_i^T P_i eta_i`.
use crate::gait::{Gait, Reference};
use crate::mirror::Mirror;
use crate::robot::Robot;
use crate::spatial::{box_minus, quat_mul, YawFrame};
use crate::task::config::TaskConfig;
use crate::task::lateral::{adjust_stepping, RollJoints};
use mujoco_sys::Data;

/// Number of actuated joints of the running G1.
pub const NUM_JOINTS: usize = 21;
/// Number of output frames (pelvis, both feet, both hands).
pub const NUM_FRAMES: usize = 5;
/// Number of velocity outputs (21 joints + 5 frames x 6).
pub const NUM_OUTPUTS: usize = NUM_JOINTS + 6 * NUM_FRAMES;
/// Number of position-level output coordinates (orientations as quaternions: 21 + 5 x 7).
pub const NUM_OUTPUT_COORDS: usize = NUM_JOINTS + 7 * NUM_FRAMES;

/// The CARE solution of one output's double integrator: (p11, p12, p22).
pub fn clf_p(q1: f64, q2: f64, r: f64) -> (f64, f64, f64) {
    let p12 = (q1 * r).sqrt();
    let p22 = (r * (q2 + 2.0 * p12)).sqrt();
    (p12 * p22 / r, p12, p22)
}

/// (q1, q2, r) per output in output order (authors' weights).
pub fn clf_weights() -> Vec<(f64, f64, f64)> {
    let mut w = vec![(3.0, 0.1, 0.05); NUM_JOINTS];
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

/// The control Lyapunov function `V(eta) = sum_i eta_i^T P_i eta_i` over the outputs.
#[derive(Debug, Clone)]
pub struct Clf {
    p: Vec<(f64, f64, f64)>,
}

impl Default for Clf {
    fn default() -> Self {
        Clf {
            p: clf_weights()
                .into_iter()
                .map(|(a, b, c)| clf_p(a, b, c))
                .collect(),
        }
    }
}

impl Clf {
    /// `V = sum_i p11 e_i^2 + 2 p12 e_i de_i + p22 de_i^2`.
    pub fn value(&self, eta: &[(f64, f64)]) -> f64 {
        eta.iter()
            .zip(&self.p)
            .map(|(&(x, xd), &(p11, p12, p22))| p11 * x * x + 2.0 * p12 * x * xd + p22 * xd * xd)
            .sum()
    }
}

/// The stance-foot frame latched at touchdown: the origin and heading the frame outputs
/// are expressed in, and the foot position the contact rewards hold it to.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StanceFrame {
    /// Stance-foot position at touchdown (world).
    pub pos: [f64; 3],
    /// Stance-foot heading at touchdown (rad).
    pub yaw: f64,
}

/// Actual outputs of a robot state in the latched stance frame: (y 56, dy 51).
/// `jac` is scratch of two 3 x nv Jacobians.
pub fn actual_outputs(
    robot: &Robot,
    d: &Data,
    frames: &[usize],
    stance: &StanceFrame,
    jac: &mut (Vec<f64>, Vec<f64>),
) -> (Vec<f64>, Vec<f64>) {
    let m = &robot.model;
    let nv = m.nv();
    let yf = YawFrame::new(stance.yaw);
    let mut y: Vec<f64> = robot.qpos_adr.iter().map(|&a| d.qpos()[a]).collect();
    let mut dy: Vec<f64> = robot.dof_adr.iter().map(|&a| d.qvel()[a]).collect();
    let o = stance.pos;
    for &b in frames {
        let p = yf.to_local([
            d.xpos()[3 * b] - o[0],
            d.xpos()[3 * b + 1] - o[1],
            d.xpos()[3 * b + 2] - o[2],
        ]);
        y.extend(p);
        y.extend(yf.quat_to_local(&d.xquat()[4 * b..4 * b + 4]));
        d.jac_body(m, b, Some(&mut jac.0), Some(&mut jac.1));
        let mul = |j: &[f64]| {
            let mut o = [0.0; 3];
            for (r, o) in o.iter_mut().enumerate() {
                *o = (0..nv).map(|k| j[r * nv + k] * d.qvel()[k]).sum();
            }
            yf.to_local(o)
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
    turn_and_shift(r, wz, tau, |_| (vy * tau, vy));
}

/// Turns every output frame but the stance foot by `wz tau` about the stance foot, then
/// shifts frame `i` sideways by `shift(i) = (dy, dy_rate)`: positions `R p + (0, dy, 0)`,
/// velocities `R v + (0, dy_rate, 0) + wz e_z x p'`, orientations `q_z(wz tau) q`, angular
/// velocities `R w + wz e_z`.
pub fn turn_and_shift(r: &mut Reference, wz: f64, tau: f64, shift: impl Fn(usize) -> (f64, f64)) {
    let (s, c) = (wz * tau).sin_cos();
    let (hs, hc) = (0.5 * wz * tau).sin_cos();
    let turn = [hc, 0.0, 0.0, hs];
    let stance_frame = 1 + r.stance;
    for (i, f) in r.frames.iter_mut().enumerate() {
        if i == stance_frame {
            continue;
        }
        let (dy, dvy) = shift(i);
        let p = f.pos;
        let rp = [c * p[0] - s * p[1], s * p[0] + c * p[1] + dy, p[2]];
        let v = f.lin_vel;
        f.lin_vel = [
            c * v[0] - s * v[1] - wz * rp[1],
            s * v[0] + c * v[1] + dvy + wz * rp[0],
            v[2],
        ];
        f.pos = rp;
        f.quat = quat_mul(turn, f.quat);
        let w = f.ang_vel;
        f.ang_vel = [c * w[0] - s * w[1], s * w[0] + c * w[1], w[2] + wz];
    }
}

/// The reference of gait `g` at phase `phi`, adjusted by the command when the config asks
/// for the "adjust" velocity method: by the uniform shift ([`adjust_reference`]) or, with
/// `task.lateral_steps`, by non-crossing steps ([`adjust_stepping`], whose roll references
/// need `roll`).
pub fn reference_at(
    g: &Gait,
    phi: f64,
    mirror: &Mirror,
    partners: &[usize],
    config: &TaskConfig,
    command: [f64; 3],
    roll: Option<&RollJoints>,
) -> Reference {
    let mut r = g.eval(phi, mirror, partners);
    if config.adjust_reference {
        let step_s = g.step_duration();
        let tau = (phi * g.period()).rem_euclid(step_s);
        match &config.lateral_steps {
            None => adjust_reference(&mut r, command[1], command[2], tau),
            Some(steps) => {
                adjust_stepping(&mut r, [command[1], command[2]], tau, step_s, steps, roll)
            }
        }
    }
    r
}

/// Desired outputs (y 56, dy 51) from a reference.
pub fn desired_outputs(r: &Reference) -> (Vec<f64>, Vec<f64>) {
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
pub fn eta(ya: &[f64], dya: &[f64], yd: &[f64], dyd: &[f64]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(NUM_OUTPUTS);
    for j in 0..NUM_JOINTS {
        out.push((ya[j] - yd[j], dya[j] - dyd[j]));
    }
    for f in 0..NUM_FRAMES {
        let (yo, vo) = (NUM_JOINTS + 7 * f, NUM_JOINTS + 6 * f);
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

/// The 10 mimic group errors `||z - z_d||^2` from the per-output errors `eta` (joints,
/// then pelvis, then the other four frames, each frame position 3 and rotation 3).
pub fn mimic_errors(e: &[(f64, f64)]) -> [f64; 10] {
    let mut g = [0.0; 10];
    for &(x, xd) in &e[..NUM_JOINTS] {
        g[0] += x * x;
        g[1] += xd * xd;
    }
    for f in 0..NUM_FRAMES {
        let base = NUM_JOINTS + 6 * f;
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
