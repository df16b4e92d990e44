//! The kinematic-retarget reference type: a human step as it is, moved into the heading
//! frame and made periodic by construction, fitted to Bezier outputs.
use crate::clip::Clip;
use crate::stride::{to_heading_frame, StepCandidate};
use chase_env::gait::{fit_gait, Gait, Nodes};
use chase_env::Robot;
use mujoco_sys::{differentiate_pos, integrate_pos};

/// Nodes of `step` in the heading frame, made half-periodic: the last node becomes the
/// mirrored first node shifted by the step length, and the difference is spread linearly
/// over the step (on the configuration manifold).
pub fn periodic_nodes(robot: &Robot, clip: &Clip, step: &StepCandidate) -> Nodes {
    let m = &robot.model;
    let vel = clip.velocities(robot);
    let (a, b) = (step.start, step.end);
    let base0 = [clip.qpos[a][0], clip.qpos[a][1]];
    let (s, c) = (-step.heading).sin_cos();
    let rel = |q: &[f64]| {
        [
            c * (q[0] - base0[0]) - s * (q[1] - base0[1]),
            s * (q[0] - base0[0]) + c * (q[1] - base0[1]),
        ]
    };
    // Centre the lateral offset so that mirroring about y = 0 maps start onto end.
    let y_mid = 0.5 * (rel(&clip.qpos[a])[1] + rel(&clip.qpos[b])[1]);
    let mut q: Vec<Vec<f64>> = vec![];
    let mut v: Vec<Vec<f64>> = vec![];
    for k in a..=b {
        let (qq, vv) = to_heading_frame(&clip.qpos[k], &vel[k], step.heading);
        let r = rel(&clip.qpos[k]);
        let mut qq = qq;
        qq[0] = r[0];
        qq[1] = r[1] - y_mid;
        q.push(qq);
        v.push(vv);
    }
    let n = q.len() - 1;
    let mut target = q[0].clone();
    robot.mirror.qpos(&q[0], &mut target);
    target[0] += step.length;
    let mut vt = v[0].clone();
    robot.mirror.qvel(&v[0], &mut vt);
    let nv = m.nv();
    let mut delta = vec![0.0; nv];
    differentiate_pos(m, &mut delta, 1.0, &q[n], &target);
    let dv: Vec<f64> = (0..nv).map(|i| vt[i] - v[n][i]).collect();
    for k in 1..=n {
        let w = k as f64 / n as f64;
        let scaled: Vec<f64> = delta.iter().map(|d| d * w).collect();
        integrate_pos(m, &mut q[k], &scaled, 1.0);
        for i in 0..nv {
            v[k][i] += w * dv[i];
        }
    }
    q[n] = target;
    v[n] = vt;
    Nodes {
        t: (0..=n).map(|k| k as f64 / clip.fps).collect(),
        q,
        v,
        ..Nodes::default()
    }
}

/// The kinematic-retarget gait of `step`, with Bezier outputs of degree `degree`.
pub fn kinematic_gait(robot: &Robot, clip: &Clip, step: &StepCandidate, degree: usize) -> Gait {
    let nodes = periodic_nodes(robot, clip, step);
    let split = step.flight_start - step.start;
    let report = serde_json::json!({
        "source": clip.path, "frames": [step.start, step.end], "flight_start": step.flight_start,
        "periodicity_score": step.score, "human_speed": step.speed
    });
    fit_gait(robot, nodes, split, step.stance, degree, report)
}
