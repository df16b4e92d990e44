//! The G1 holding its default pose under joint PD: the smallest real simulation, used by
//! `chase sim` and by the PD tests.
use crate::robot::Robot;
use mujoco_sys::{Data, Model};
use serde::Serialize;

/// What the robot did, sampled every `sample_dt`.
#[derive(Debug, Clone, Serialize)]
pub struct HoldTrace {
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Pelvis height (m).
    pub pelvis_z: Vec<f64>,
    /// Largest |q - q_default| over the actuated joints (rad).
    pub max_joint_error: Vec<f64>,
    /// Active contacts.
    pub contacts: Vec<usize>,
    /// First time the pelvis fell below `fall_height`, if it did.
    pub fell_at: Option<f64>,
    /// Whether every state stayed finite.
    pub finite: bool,
}

/// Pelvis height below which the robot counts as fallen (m).
pub const FALL_HEIGHT: f64 = 0.5;

/// A copy of `robot.model` with the PD switched off (zero servo gains).
pub fn model_without_pd(robot: &Robot) -> Model {
    let mut m = (*robot.model).clone();
    m.actuator_gainprm_mut().iter_mut().for_each(|x| *x = 0.0);
    m.actuator_biasprm_mut().iter_mut().for_each(|x| *x = 0.0);
    m
}

/// Simulates `seconds` from the default pose with the servos holding it.
pub fn hold_default_pose(robot: &Robot, model: &Model, seconds: f64, sample_dt: f64) -> HoldTrace {
    let mut d = Data::new(model);
    d.qpos_mut().copy_from_slice(&robot.default_qpos);
    d.ctrl_mut().copy_from_slice(&robot.default_joint_pos);
    d.forward(model);
    let dt = model.timestep();
    let steps = (seconds / dt).round() as usize;
    let every = ((sample_dt / dt).round() as usize).max(1);
    let mut tr = HoldTrace {
        time: vec![],
        pelvis_z: vec![],
        max_joint_error: vec![],
        contacts: vec![],
        fell_at: None,
        finite: true,
    };
    for k in 0..=steps {
        if k > 0 {
            d.step(model);
        }
        let z = d.qpos()[2];
        if !d.qpos().iter().all(|x| x.is_finite()) {
            tr.finite = false;
            break;
        }
        if tr.fell_at.is_none() && z < FALL_HEIGHT {
            tr.fell_at = Some(d.time());
        }
        if k % every == 0 {
            let err = robot
                .qpos_adr
                .iter()
                .zip(&robot.default_joint_pos)
                .map(|(&a, &q0)| (d.qpos()[a] - q0).abs())
                .fold(0.0, f64::max);
            tr.time.push(d.time());
            tr.pelvis_z.push(z);
            tr.max_joint_error.push(err);
            tr.contacts.push(d.contacts().len());
        }
    }
    tr
}
