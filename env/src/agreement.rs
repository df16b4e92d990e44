//! Sim-to-sim agreement of simulator settings: the same PD-tracked motion, with targets
//! held for each 50 Hz policy step, simulated under two settings and compared at the
//! policy rate. Used to pick the cheapest timestep / integrator / foot model that still
//! agrees with a fine (1 ms) reference.
use crate::robot::Robot;
use mujoco_sys::Data;
use serde::Serialize;

/// Policy period of the comparison (s).
pub const POLICY_DT: f64 = 0.02;

/// Joint targets of the test motion at time t: a squat (hips, knees, ankles in the ratio
/// that keeps the feet flat) at `freq` Hz plus an arm swing and a waist twist.
pub fn squat_targets(robot: &Robot, t: f64, amplitude: f64, freq: f64, out: &mut [f64]) {
    let s = (2.0 * std::f64::consts::PI * freq * t).sin();
    let c = (2.0 * std::f64::consts::PI * freq * t).cos();
    out.copy_from_slice(&robot.default_joint_pos);
    for (j, name) in robot.joint_names.iter().enumerate() {
        let delta = if name.ends_with("hip_pitch_joint") {
            -amplitude * (1.0 - c) * 0.5
        } else if name.ends_with("knee_joint") {
            2.0 * amplitude * (1.0 - c) * 0.5
        } else if name.ends_with("ankle_pitch_joint") {
            -amplitude * (1.0 - c) * 0.5
        } else if name.ends_with("shoulder_pitch_joint") {
            let sign = if name.starts_with("left") { 1.0 } else { -1.0 };
            sign * amplitude * s
        } else if name == "waist_yaw_joint" {
            0.5 * amplitude * s
        } else {
            0.0
        };
        out[j] += delta;
    }
}

/// A trajectory sampled at the policy rate.
#[derive(Debug, Clone, Serialize)]
pub struct Trajectory {
    /// Actuated joint angles per sample.
    pub joints: Vec<Vec<f64>>,
    /// Pelvis position per sample.
    pub pelvis: Vec<[f64; 3]>,
    /// Whether every state stayed finite.
    pub finite: bool,
}

/// Simulates the squat motion for `seconds` on `robot` (its model's options decide the
/// timestep); `gravity = false` makes it a contact-free test of the PD integration.
pub fn track_squat(
    robot: &Robot,
    seconds: f64,
    amplitude: f64,
    freq: f64,
    gravity: bool,
) -> Trajectory {
    let mut model = (*robot.model).clone();
    if !gravity {
        model.raw_mut().opt.gravity = [0.0; 3];
    }
    let m = &model;
    let dt = m.timestep();
    let substeps = (POLICY_DT / dt).round() as usize;
    assert!(
        (substeps as f64 * dt - POLICY_DT).abs() < 1e-9,
        "timestep {dt} does not divide the policy period"
    );
    let mut d = Data::new(m);
    d.qpos_mut().copy_from_slice(&robot.default_qpos);
    if !gravity {
        d.qpos_mut()[2] = 2.0;
    }
    d.ctrl_mut().copy_from_slice(&robot.default_joint_pos);
    d.forward(m);
    let n = (seconds / POLICY_DT).round() as usize;
    let mut targets = vec![0.0; robot.num_joints()];
    let mut tr = Trajectory {
        joints: vec![],
        pelvis: vec![],
        finite: true,
    };
    for k in 0..n {
        squat_targets(robot, k as f64 * POLICY_DT, amplitude, freq, &mut targets);
        d.ctrl_mut().copy_from_slice(&targets);
        for _ in 0..substeps {
            d.step(m);
        }
        let q = d.qpos();
        if !q.iter().all(|x| x.is_finite()) {
            tr.finite = false;
            break;
        }
        tr.joints
            .push(robot.qpos_adr.iter().map(|&a| q[a]).collect());
        tr.pelvis.push([q[0], q[1], q[2]]);
    }
    tr
}

/// How far two trajectories are apart.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Agreement {
    /// RMS over samples and joints of the joint-angle difference (rad).
    pub rms_joint: f64,
    /// Largest joint-angle difference (rad).
    pub max_joint: f64,
    /// Largest pelvis position difference (m).
    pub max_pelvis: f64,
}

/// Compares `a` with the reference `b` over their common length.
pub fn compare(a: &Trajectory, b: &Trajectory) -> Agreement {
    let n = a.joints.len().min(b.joints.len());
    let (mut sq, mut cnt, mut max_j, mut max_p) = (0.0, 0usize, 0.0f64, 0.0f64);
    for k in 0..n {
        for (x, y) in a.joints[k].iter().zip(&b.joints[k]) {
            sq += (x - y) * (x - y);
            cnt += 1;
            max_j = max_j.max((x - y).abs());
        }
        let dp = (0..3)
            .map(|i| (a.pelvis[k][i] - b.pelvis[k][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        max_p = max_p.max(dp);
    }
    if n < a.joints.len().max(b.joints.len()) {
        return Agreement {
            rms_joint: f64::INFINITY,
            max_joint: f64::INFINITY,
            max_pelvis: f64::INFINITY,
        };
    }
    Agreement {
        rms_joint: (sq / cnt.max(1) as f64).sqrt(),
        max_joint: max_j,
        max_pelvis: max_p,
    }
}
