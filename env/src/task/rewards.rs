//! The reward terms of the running task, declared once (paper section IV-B and
//! its Table II).
//!
//! [`REWARD_TERMS`] is the table the step reward is summed from,
//! `r = dt sum_k w_k f_k(s)` (a term whose weight is 0 is not evaluated), and from which
//! the per-term logging, the metrics CSV columns and the reward-term plot of a training
//! run take their names. A term added here shows up in all of them.
//!
//! - CLF tracking `exp(-V / sigma)` and CLF decay `clip((dV + alpha V) / M, 0, 1)`;
//! - goal conditioning: `exp(-|v_xy - v_cmd|^2 / sigma_g)` in the heading frame and
//!   `exp(-(w_z - w_cmd)^2 / sigma_g)`, and optionally narrower kernels on the forward
//!   and lateral speeds alone, `exp(-(v_x - v_x,cmd)^2 / sigma_f)` and
//!   `exp(-(v_y - v_y,cmd)^2 / sigma_l)`;
//! - contact: the stance foot held where it touched down, `exp(-|p - p_td| / sigma_p)`
//!   and `exp(-|v_foot| / sigma_v)` (single support only);
//! - regularization: `sum tau^2`, `sum (a - a_prev)^2`, PD torques over the effort
//!   limits, soft joint limits at 90 % of the range, non-foot contacts with the floor;
//! - the mimic ablation: `sum_g exp(-||z_g - z_g,d||^2 / sigma_g)` over 10 groups.
use crate::gait::Reference;
use crate::robot::Robot;
use crate::task::config::RewardConfig;
use crate::task::outputs::mimic_errors;
use mujoco_sys::Data;

/// What the terms read: one environment after a policy step.
pub struct RewardInputs<'a> {
    /// The robot.
    pub robot: &'a Robot,
    /// The environment's simulation after the step.
    pub data: &'a Data,
    /// Reward weights and scales.
    pub config: &'a RewardConfig,
    /// The reference at the new state.
    pub reference: &'a Reference,
    /// Per-output errors `(e, de)`.
    pub eta: &'a [(f64, f64)],
    /// CLF value `V`.
    pub v: f64,
    /// `V - V_prev` over the step (0 on the first step).
    pub dv: f64,
    /// What the goal terms compare with the command: (vx, vy) in the heading frame and the
    /// yaw rate, low-passed by `goal_filter_s` (instantaneous when it is 0).
    pub goal_measured: [f64; 3],
    /// Command (vx, vy, yaw rate).
    pub command: [f64; 3],
    /// The yaw rate the goal term tracks (the command, or the heading P control's).
    pub yaw_rate_command: f64,
    /// The action of this step.
    pub action: &'a [f64],
    /// The action of the step before.
    pub prev_action: &'a [f64],
    /// Stance-foot position at touchdown.
    pub foot_touchdown: [f64; 3],
    /// Per geom: a non-foot geom that collides.
    pub non_foot_geoms: &'a [bool],
    /// Per geom: one of the robot's own (not on the world body).
    pub robot_geoms: &'a [bool],
}

/// One reward term: `weight(config) * value(inputs)`.
#[derive(Debug, Clone, Copy)]
pub struct RewardTerm {
    /// Name (the metrics column and plot label).
    pub name: &'static str,
    /// The weight from the config.
    pub weight: fn(&RewardConfig) -> f64,
    /// The unweighted value.
    pub value: fn(&RewardInputs) -> f64,
}

fn clf_tracking(i: &RewardInputs) -> f64 {
    (-i.v / i.config.clf_sigma).exp()
}
fn clf_decay(i: &RewardInputs) -> f64 {
    let c = i.config;
    ((i.dv + c.clf_alpha * i.v) / c.clf_decay_scale).clamp(0.0, 1.0)
}
fn goal_velocity(i: &RewardInputs) -> f64 {
    let [vx, vy, _] = i.goal_measured;
    (-((vx - i.command[0]).powi(2) + (vy - i.command[1]).powi(2)) / i.config.goal_sigma).exp()
}
fn goal_forward(i: &RewardInputs) -> f64 {
    (-(i.goal_measured[0] - i.command[0]).powi(2) / i.config.goal_forward_sigma).exp()
}
fn goal_lateral(i: &RewardInputs) -> f64 {
    (-(i.goal_measured[1] - i.command[1]).powi(2) / i.config.goal_lateral_sigma).exp()
}
fn goal_yaw_rate(i: &RewardInputs) -> f64 {
    (-(i.goal_measured[2] - i.yaw_rate_command).powi(2) / i.config.goal_sigma).exp()
}

/// One step of the goal terms' low-pass filter: `prev + (dt / tau) (u - prev)`, or `u`
/// itself when `tau` is 0 or there is no previous value (the first step of an episode).
pub fn goal_filter(prev: Option<[f64; 3]>, u: [f64; 3], dt: f64, tau: f64) -> [f64; 3] {
    match prev {
        Some(p) if tau > 0.0 => {
            let k = (dt / tau).min(1.0);
            [
                p[0] + k * (u[0] - p[0]),
                p[1] + k * (u[1] - p[1]),
                p[2] + k * (u[2] - p[2]),
            ]
        }
        _ => u,
    }
}
fn contact_position(i: &RewardInputs) -> f64 {
    if !i.reference.stance_down {
        return 0.0;
    }
    let foot = i.robot.foot_bodies[i.reference.stance];
    let fp = &i.data.xpos()[3 * foot..3 * foot + 3];
    let t = i.foot_touchdown;
    let dist = ((fp[0] - t[0]).powi(2) + (fp[1] - t[1]).powi(2) + (fp[2] - t[2]).powi(2)).sqrt();
    (-dist / i.config.contact_pos_sigma).exp()
}
fn contact_velocity(i: &RewardInputs) -> f64 {
    if !i.reference.stance_down {
        return 0.0;
    }
    let foot = i.robot.foot_bodies[i.reference.stance];
    let nv = i.robot.model.nv();
    let mut jacp = vec![0.0; 3 * nv];
    i.data.jac_body(&i.robot.model, foot, Some(&mut jacp), None);
    let vel = i.data.qvel();
    let fv: f64 = (0..3)
        .map(|row| {
            (0..nv)
                .map(|k| jacp[row * nv + k] * vel[k])
                .sum::<f64>()
                .powi(2)
        })
        .sum::<f64>()
        .sqrt();
    (-fv / i.config.contact_vel_sigma).exp()
}
fn torque_l2(i: &RewardInputs) -> f64 {
    i.data.actuator_force().iter().map(|x| x * x).sum::<f64>()
}
fn action_rate(i: &RewardInputs) -> f64 {
    i.action
        .iter()
        .zip(i.prev_action)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
}
/// `sum_j max(0, |kp (q_target - q) - kd dq| - effort_j)`: the PD law's torque over the
/// limit the actuator clips it to.
fn torque_limit(i: &RewardInputs) -> f64 {
    let (r, q, vel) = (i.robot, i.data.qpos(), i.data.qvel());
    let mut over = 0.0;
    for j in 0..r.num_joints() {
        let qj = q[r.qpos_adr[j]];
        let target = r.default_joint_pos[j] + r.action_scale[j] * i.action[j];
        let tpd = r.kp[j] * (target - qj) - r.kd[j] * vel[r.dof_adr[j]];
        over += (tpd.abs() - r.effort[j]).max(0.0);
    }
    over
}
/// `sum_j max(0, |q_j - mid_j| - 0.45 (hi_j - lo_j))`: soft limits at 90 % of the range.
fn joint_limit(i: &RewardInputs) -> f64 {
    let (r, q) = (i.robot, i.data.qpos());
    let mut limit = 0.0;
    for j in 0..r.num_joints() {
        let qj = q[r.qpos_adr[j]];
        let [lo, hi] = r.joint_range[j];
        let (mid, half) = ((lo + hi) / 2.0, 0.45 * (hi - lo));
        limit += ((qj - mid).abs() - half).max(0.0);
    }
    limit
}
fn undesired_contact(i: &RewardInputs) -> f64 {
    let nf = i.non_foot_geoms;
    i.data
        .contacts()
        .iter()
        .filter(|ct| nf[ct.geom[0] as usize] || nf[ct.geom[1] as usize])
        .count() as f64
}
/// `sum max(0, -dist)` over the contacts whose two geoms are both the robot's.
fn self_penetration(i: &RewardInputs) -> f64 {
    let robot = i.robot_geoms;
    i.data
        .contacts()
        .iter()
        .filter(|ct| robot[ct.geom[0] as usize] && robot[ct.geom[1] as usize])
        .map(|ct| (-ct.dist).max(0.0))
        .sum()
}
fn mimic(i: &RewardInputs) -> f64 {
    mimic_errors(i.eta)
        .iter()
        .zip(&i.config.mimic_sigma)
        .map(|(z, sig)| (-z / sig).exp())
        .sum::<f64>()
}

/// The reward terms, in logging order.
pub const REWARD_TERMS: &[RewardTerm] = &[
    RewardTerm {
        name: "clf_tracking",
        weight: |c| c.clf_tracking,
        value: clf_tracking,
    },
    RewardTerm {
        name: "clf_decay",
        weight: |c| c.clf_decay,
        value: clf_decay,
    },
    RewardTerm {
        name: "goal_velocity",
        weight: |c| c.goal_velocity,
        value: goal_velocity,
    },
    RewardTerm {
        name: "goal_forward",
        weight: |c| c.goal_forward,
        value: goal_forward,
    },
    RewardTerm {
        name: "goal_lateral",
        weight: |c| c.goal_lateral,
        value: goal_lateral,
    },
    RewardTerm {
        name: "goal_yaw_rate",
        weight: |c| c.goal_yaw_rate,
        value: goal_yaw_rate,
    },
    RewardTerm {
        name: "contact_position",
        weight: |c| c.contact_position,
        value: contact_position,
    },
    RewardTerm {
        name: "contact_velocity",
        weight: |c| c.contact_velocity,
        value: contact_velocity,
    },
    RewardTerm {
        name: "torque_l2",
        weight: |c| c.torque_l2,
        value: torque_l2,
    },
    RewardTerm {
        name: "action_rate",
        weight: |c| c.action_rate,
        value: action_rate,
    },
    RewardTerm {
        name: "torque_limit",
        weight: |c| c.torque_limit,
        value: torque_limit,
    },
    RewardTerm {
        name: "joint_limit",
        weight: |c| c.joint_limit,
        value: joint_limit,
    },
    RewardTerm {
        name: "undesired_contact",
        weight: |c| c.undesired_contact,
        value: undesired_contact,
    },
    RewardTerm {
        name: "self_penetration",
        weight: |c| c.self_penetration,
        value: self_penetration,
    },
    RewardTerm {
        name: "mimic",
        weight: |c| c.mimic,
        value: mimic,
    },
];

/// The names of the reward terms, in table order.
pub fn reward_term_names() -> Vec<&'static str> {
    REWARD_TERMS.iter().map(|t| t.name).collect()
}

/// Evaluates every term into `terms` (`w_k f_k`, in table order; 0 where `w_k = 0`) and
/// returns their sum (the reward rate, before the `dt` of the step).
pub fn evaluate(inputs: &RewardInputs, terms: &mut Vec<f64>) -> f64 {
    terms.clear();
    for t in REWARD_TERMS {
        let w = (t.weight)(inputs.config);
        terms.push(if w == 0.0 { 0.0 } else { w * (t.value)(inputs) });
    }
    terms.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::goal_filter;

    #[test]
    fn the_goal_filter_passes_the_mean_of_a_sway_and_starts_on_the_first_value() {
        // Off, or on the first step: the value itself.
        assert_eq!(
            goal_filter(Some([1.0; 3]), [2.0, 3.0, 4.0], 0.02, 0.0),
            [2.0, 3.0, 4.0]
        );
        assert_eq!(
            goal_filter(None, [2.0, 3.0, 4.0], 0.02, 0.3),
            [2.0, 3.0, 4.0]
        );
        // A yaw rate of 0.5 +- 1.0 rad/s swaying at a 0.6 s stride, 50 Hz, tau 0.5 s: after
        // 3 s the filtered value stays within 0.25 of the mean 0.5 (a first-order low pass
        // leaves 1 / sqrt(1 + (w tau)^2) = 0.19 of the sway) while the raw one swings to
        // -0.5 and 1.5.
        let (dt, mut f) = (0.02, None);
        let mut worst: f64 = 0.0;
        for k in 0..300 {
            let t = k as f64 * dt;
            let u = 0.5 + (2.0 * std::f64::consts::PI * t / 0.6).sin();
            let y = goal_filter(f, [0.0, 0.0, u], dt, 0.5);
            f = Some(y);
            if t > 3.0 - 0.6 {
                worst = worst.max((y[2] - 0.5).abs());
            }
        }
        assert!(worst < 0.25 && worst > 0.1, "filtered sway {worst}");
    }
}
