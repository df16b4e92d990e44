//! A gait library's reference as a motion: the configuration of a gait at any time over
//! several two-step cycles, from its stored nodes (the optimizer's or the retargeted
//! human's), for watching a gait (`chase retarget video`).
//!
//! Within a step the configuration is interpolated between nodes on the manifold
//! (`q_k (+) w (q_{k+1} (-) q_k)`). The second step of a cycle is the mirror of the first
//! moved one step ahead, `Mirror(q(t - T)) + L e_x`, and cycle `c` is cycle 0 moved
//! `2 c L` ahead, so the motion is continuous exactly where the gait is periodic.
use chase_env::gait::Gait;
use chase_env::Robot;
use mujoco_sys::{differentiate_pos, integrate_pos};

/// The configuration of `gait` at time `t >= 0` from the start of its first step (nq).
pub fn configuration_at(robot: &Robot, gait: &Gait, t: f64) -> Vec<f64> {
    let m = &robot.model;
    let nodes = &gait.nodes;
    let step = gait.step_duration();
    let steps = (t / step).floor().max(0.0);
    let tau = (t - steps * step).clamp(0.0, step);
    // The node interval holding tau.
    let k = nodes
        .t
        .windows(2)
        .position(|w| tau < w[1])
        .unwrap_or(nodes.t.len().saturating_sub(2));
    let (t0, t1) = (nodes.t[k], nodes.t[k + 1]);
    let w = if t1 > t0 { (tau - t0) / (t1 - t0) } else { 0.0 };
    let mut dq = vec![0.0; m.nv()];
    differentiate_pos(m, &mut dq, 1.0, &nodes.q[k], &nodes.q[k + 1]);
    let mut q = nodes.q[k].clone();
    integrate_pos(m, &mut q, &dq, w.clamp(0.0, 1.0));
    let n = steps as u64;
    if n % 2 == 1 {
        let q0 = q.clone();
        robot.mirror.qpos(&q0, &mut q);
    }
    q[0] += n as f64 * gait.step_length;
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use chase_env::synthetic_gait::synthetic_library;

    /// Continuous across the step boundary (the synthetic gait is periodic), and the base
    /// advances one step length per step.
    #[test]
    fn the_replay_is_continuous_and_advances() {
        let robot = Robot::load_default().unwrap();
        let lib = synthetic_library(&robot, &[3.0]);
        let g = &lib.gaits[0];
        let step = g.step_duration();
        let nv = robot.model.nv();
        for boundary in [step, 2.0 * step, 3.0 * step] {
            let (a, b) = (
                configuration_at(&robot, g, boundary - 1e-9),
                configuration_at(&robot, g, boundary + 1e-9),
            );
            let mut d = vec![0.0; nv];
            differentiate_pos(&robot.model, &mut d, 1.0, &a, &b);
            let jump = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(jump < 1e-5, "jump {jump} at {boundary}");
        }
        let x0 = configuration_at(&robot, g, 0.0)[0];
        let x2 = configuration_at(&robot, g, 2.0 * step)[0];
        assert!((x2 - x0 - 2.0 * g.step_length).abs() < 1e-9);
    }
}
