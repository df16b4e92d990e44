//! Hybrid multiple-shooting optimization of one running half-stride (paper section
//! III-B), solved by the elastic SQP of [`crate::sqp`] with clarabel.
//!
//! Nodes `k = 0..=N` on a fixed grid: single support on `0..Ns` (step `h_s = T_ss / Ns`),
//! flight on `Ns..N` (`h_f = T_fl / (N - Ns)`), the other foot's impact at `N`.
//!
//! Decision variables: per node `q_k` (on the manifold, stepped in the tangent space),
//! `v_k`; for `k < N` the acceleration `a_k` and the 21 torques `u_k`; for `k < Ns` the
//! forces `f_k` at the four sole corners of the stance foot (world frame); at the impact
//! the post-impact velocity `v+` and the landing foot's impulse wrench `Lambda` (6).
//!
//! Constraints (`(.)` marks the row scale; all others are in SI units):
//! - semi-implicit Euler: `v_{k+1} = v_k + h a_k`, `q_{k+1} = q_k (+) h v_{k+1}`;
//! - inverse dynamics `(1/10 N m)`: `ID(q_k, v_k, a_k) = B u_k + sum_c J_c(q_k)' f_{k,c}`,
//!   where `ID` is `mj_inverse` on a copy of the model with contacts and actuators
//!   disabled (so forces enter only as decision variables), derivatives from
//!   `mjd_inverseFD`;
//! - stance foot fixed and flat for `k <= Ns`: foot position = `p_s`, orientation error
//!   `log(R_s' R) = 0`;
//! - friction cones `||(f_x, f_y)|| <= mu f_z` per corner (exact second-order cones), which
//!   include `f_z >= 0`;
//! - the swing foot's corners above the ground plus `swing_clearance` away from the
//!   domain ends; the stance foot's corners above the ground in flight; feet apart
//!   laterally by `min_foot_separation`;
//! - impact at `N`: `M(q_N) (v+ - v_N) = J_L(q_N)' Lambda`, `J_L(q_N) v+ = 0`, `Lambda_z >=
//!   0` inside its friction cone;
//! - periodicity on the mirrored state: `q_0 = Mirror(q_N) - L e_x`, `v_0 = Mirror(v+)`,
//!   with `L = v_des (T_ss + T_fl)`;
//! - joint, joint-velocity and torque limits (exact linear rows).
//!
//! Cost: weighted tracking of the human state (joint angles, base pose with `x` scaled by
//! `L / L_human`, velocities) plus small regularization of `u`, `a`, forces and impulse.
//! The posture variant tracks the default pose moving at `v_des` instead; the kinematic
//! variant drops the inverse-dynamics and impact-momentum rows.
//!
//! **Walking** ([`GaitKind::Walking`]): the step runs from the other foot's lift-off through
//! single support on `0..Ns`, the other foot's impact at `Ns`, and double support on
//! `Ns..N` (`h_d = T_ds / (N - Ns)`), to the stance foot's lift-off at `N`. Changes:
//! - the stance foot is fixed and flat at every node; the other foot is fixed and flat at
//!   `(p_s,x + L, -p_s,y)` with yaw `-psi_s` on `Ns..N-1` (at `N` periodicity and the fixed
//!   stance foot already imply it, so the row would be redundant);
//! - corner forces on both feet in double support (24), on the stance foot in single
//!   support, each corner in its exact cone;
//! - the impact at `Ns` with both feet on the ground: `M (v+ - v_Ns) = J_L' Lambda_L +
//!   J_S' Lambda_S`, `J_L v+ = 0`, `J_S v+ = 0`, both impulses' forces in their cones; the
//!   interval `Ns -> Ns+1` starts from `v+` (`v_{Ns+1} = v+ + h a_Ns`, `ID(q, v+, a)`);
//! - periodicity without an impact at the end: `q_0 = Mirror(q_N) - L e_x`, `v_0 =
//!   Mirror(v_N)`;
//! - swing clearance on the single-support nodes away from its ends; no flight rows.
use crate::sqp::{Evaluation, LinearRow, Problem, SqpReport, SqpSettings, Triplets};
pub use crate::stride::GaitKind;
use chase_env::gait::ReferenceType;
use chase_env::spatial::{quat_conj, quat_mul};
use chase_env::Robot;
use mujoco_sys::{differentiate_pos, ffi, integrate_pos, Data, Model};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Row scale of the inverse-dynamics rows (N m per scaled unit).
pub const TORQUE_ROW_SCALE: f64 = 10.0;

/// Which problem to pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Formulation {
    /// Dynamics rows, human tracking cost (the method).
    Dynamic,
    /// No dynamics rows, human tracking cost.
    Kinematic,
    /// Dynamics rows, posture cost only (no human data in the cost or the initial guess).
    Posture,
}

impl Formulation {
    /// The library's reference type.
    pub fn reference_type(self) -> ReferenceType {
        match self {
            Formulation::Dynamic => ReferenceType::DynamicHuman,
            Formulation::Kinematic => ReferenceType::KinematicOptimization,
            Formulation::Posture => ReferenceType::DynamicPosture,
        }
    }

    fn dynamics(self) -> bool {
        self != Formulation::Kinematic
    }
}

/// Standard deviations that normalize the cost residuals (defaults in brackets).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostScales {
    /// Joint angle tracking (rad) (default 0.1).
    pub joint: f64,
    /// Base position tracking (m) (default 0.05).
    pub base_position: f64,
    /// Base orientation tracking (rad) (default 0.1).
    pub base_orientation: f64,
    /// Joint rate tracking (rad/s) (default 3.0).
    pub joint_velocity: f64,
    /// Base velocity tracking (m/s, rad/s) (default 0.5).
    pub base_velocity: f64,
    /// Torque regularization (N m) (default 60).
    pub torque: f64,
    /// Acceleration regularization (rad/s^2, m/s^2) (default 300).
    pub acceleration: f64,
    /// Contact force regularization (N) (default 1500).
    pub force: f64,
    /// Impulse regularization (N s) (default 100).
    pub impulse: f64,
}

impl Default for CostScales {
    fn default() -> Self {
        CostScales {
            joint: 0.1,
            base_position: 0.05,
            base_orientation: 0.1,
            joint_velocity: 3.0,
            base_velocity: 0.5,
            torque: 60.0,
            acceleration: 300.0,
            force: 1500.0,
            impulse: 100.0,
        }
    }
}

/// Settings of the half-stride problem (defaults in brackets).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajOptConfig {
    /// Running (single support + flight) or walking (single support + double support)
    /// (default running).
    pub gait: GaitKind,
    /// Intervals in single support (default 10).
    pub single_support_intervals: usize,
    /// Intervals in flight, running (default 5).
    pub flight_intervals: usize,
    /// Intervals in double support, walking (default 4).
    pub double_support_intervals: usize,
    /// Least total normal force on each foot over every double-support interval (N), so
    /// that double support is real: both feet carry load (default 20).
    pub double_support_min_force: f64,
    /// Friction coefficient of the cones (default 0.7).
    pub friction: f64,
    /// Swing-foot sole clearance away from the domain ends (m) (default 0.02).
    pub swing_clearance: f64,
    /// Sole clearance of both feet at the flight nodes strictly between lift-off and
    /// touchdown (m), so that flight is real flight (default 0.01).
    #[serde(default = "default_flight_clearance")]
    pub flight_clearance: f64,
    /// Least lateral distance between the feet (m) (default 0.1).
    pub min_foot_separation: f64,
    /// Finite-difference step (tangent units) (default 1e-6).
    pub fd_eps: f64,
    /// Multiplier on the robot's torque limits (1 = the G1's) (default 1.0).
    pub effort_scale: f64,
    /// Acceleration regularization scale of the kinematic homotopy stage that seeds the
    /// dynamic problem (smaller = smoother seed) (default 30).
    pub homotopy_acceleration: f64,
    /// Cost normalization.
    pub cost: CostScales,
    /// The SQP.
    pub sqp: SqpSettings,
}

fn default_flight_clearance() -> f64 {
    0.01
}

impl TrajOptConfig {
    /// Intervals of the second domain: flight (running) or double support (walking).
    pub fn second_intervals(&self) -> usize {
        match self.gait {
            GaitKind::Running => self.flight_intervals,
            GaitKind::Walking => self.double_support_intervals,
        }
    }

    /// Number of intervals `N`.
    pub fn intervals(&self) -> usize {
        self.single_support_intervals + self.second_intervals()
    }

    /// The node of the other foot's impact: `N` running, `Ns` walking.
    pub fn impact_node(&self) -> usize {
        match self.gait {
            GaitKind::Running => self.intervals(),
            GaitKind::Walking => self.single_support_intervals,
        }
    }

    /// Feet with corner forces over interval `k`, as (stance, other): single support
    /// (stance only), flight (none), double support (both).
    pub fn feet_in_contact(&self, k: usize) -> (bool, bool) {
        let single = k < self.single_support_intervals;
        match self.gait {
            GaitKind::Running => (single, false),
            GaitKind::Walking => (true, !single),
        }
    }

    /// Corner-force entries of interval `k` (12 per foot in contact).
    pub fn forces_at(&self, k: usize) -> usize {
        let (s, o) = self.feet_in_contact(k);
        12 * (s as usize + o as usize)
    }

    /// Whether the stance foot is fixed and flat at node `k`.
    pub fn stance_fixed_at(&self, k: usize) -> bool {
        match self.gait {
            GaitKind::Running => k <= self.single_support_intervals,
            GaitKind::Walking => true,
        }
    }

    /// Whether the other foot is fixed and flat at node `k` (walking's double support but
    /// its last node, which periodicity implies).
    pub fn other_fixed_at(&self, k: usize) -> bool {
        self.gait == GaitKind::Walking && k >= self.single_support_intervals && k < self.intervals()
    }
}
impl Default for TrajOptConfig {
    fn default() -> Self {
        TrajOptConfig {
            gait: GaitKind::Running,
            single_support_intervals: 10,
            flight_intervals: 5,
            double_support_intervals: 4,
            double_support_min_force: 20.0,
            friction: 0.7,
            swing_clearance: 0.02,
            flight_clearance: 0.01,
            min_foot_separation: 0.1,
            fd_eps: 1e-6,
            effort_scale: 1.0,
            homotopy_acceleration: 30.0,
            cost: CostScales::default(),
            sqp: SqpSettings {
                max_iter: 150,
                ..SqpSettings::default()
            },
        }
    }
}

/// What one half-stride must do, with the reference it tracks.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HalfStrideTarget {
    /// Desired forward speed (m/s).
    pub speed: f64,
    /// Single-support duration (s).
    pub t_single: f64,
    /// Flight duration (s); 0 walking.
    pub t_flight: f64,
    /// Double-support duration (s); 0 running.
    #[serde(default)]
    pub t_double: f64,
    /// Stance foot: 0 left, 1 right.
    pub stance: usize,
    /// Reference configurations on the grid (N + 1).
    pub ref_q: Vec<Vec<f64>>,
    /// Reference velocities on the grid (N + 1).
    pub ref_v: Vec<Vec<f64>>,
    /// Stance-foot body position (world).
    pub stance_pos: [f64; 3],
    /// Stance-foot yaw (rad).
    pub stance_yaw: f64,
}

impl HalfStrideTarget {
    /// Step length L = v (T_ss + T_fl + T_ds).
    pub fn step_length(&self) -> f64 {
        self.speed * self.step_duration()
    }

    /// Step duration T_ss + T_fl + T_ds (s).
    pub fn step_duration(&self) -> f64 {
        self.t_single + self.t_flight + self.t_double
    }

    /// Where a walking step's other foot stands in double support: the mirrored stance
    /// foot one step ahead, `(p_s,x + L, -p_s,y, p_s,z)` with yaw `-psi_s`.
    pub fn other_foot_target(&self) -> ([f64; 3], f64) {
        other_foot_target(&self.stance_pos, self.stance_yaw, self.step_length())
    }
}

/// The other foot's double-support placement for a stance foot at `stance_pos` with yaw
/// `stance_yaw` and step length `length` (see [`HalfStrideTarget::other_foot_target`]).
pub fn other_foot_target(stance_pos: &[f64; 3], stance_yaw: f64, length: f64) -> ([f64; 3], f64) {
    (
        [stance_pos[0] + length, -stance_pos[1], stance_pos[2]],
        -stance_yaw,
    )
}

/// A half-stride trajectory: the decision variables.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Trajectory {
    /// Configurations (N + 1, nq each).
    pub q: Vec<Vec<f64>>,
    /// Velocities (N + 1); `v[N]` is pre-impact.
    pub v: Vec<Vec<f64>>,
    /// Accelerations (N).
    pub a: Vec<Vec<f64>>,
    /// Joint torques (N, 21 each).
    pub u: Vec<Vec<f64>>,
    /// Corner forces per interval with a foot in contact (corner-major x, y, z, world
    /// frame; the stance foot's 4 corners, then the other foot's in double support):
    /// running `Ns` of 12, walking `N` of 12 (single support) or 24 (double support).
    pub f: Vec<Vec<f64>>,
    /// Post-impact velocity.
    pub v_plus: Vec<f64>,
    /// Landing-foot impulse wrench (force 3, torque 3; world frame, at the foot origin).
    pub impulse: Vec<f64>,
    /// Walking: the stance foot's impulse wrench at the other foot's impact (empty
    /// running).
    #[serde(default)]
    pub impulse_stance: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
struct NodeOffsets {
    dq: usize,
    v: usize,
    a: Option<usize>,
    u: Option<usize>,
    f: Option<usize>,
    /// Corner-force entries at `f` (12 or 24).
    nf: usize,
}

/// The robot-specific geometry the problem and the checker share.
#[derive(Debug, Clone)]
pub struct FootGeometry {
    /// Corner sphere centres in each foot's body frame.
    pub corners: [Vec<[f64; 3]>; 2],
    /// Corner sphere radius (m).
    pub radius: f64,
    /// Foot-body height when the sole is flat on the ground (m).
    pub z_flat: f64,
}

impl FootGeometry {
    /// Reads the four corner spheres of each foot from the robot model.
    pub fn of(robot: &Robot) -> FootGeometry {
        let m = &robot.model;
        let mut corners: [Vec<[f64; 3]>; 2] = [vec![], vec![]];
        let mut radius = 0.0;
        for f in 0..2 {
            for &g in &robot.foot_geoms[f] {
                if m.geom_type()[g] == ffi::mjGEOM_SPHERE as i32 {
                    let p = &m.geom_pos()[3 * g..3 * g + 3];
                    corners[f].push([p[0], p[1], p[2]]);
                    radius = m.geom_size()[3 * g];
                }
            }
        }
        assert!(
            corners[0].len() == 4 && corners[1].len() == 4,
            "the trajectory optimizer expects four corner spheres per foot (robot config feet = corner spheres)"
        );
        let mean_z = corners[0].iter().map(|c| c[2]).sum::<f64>() / 4.0;
        FootGeometry {
            corners,
            radius,
            z_flat: radius - mean_z,
        }
    }
}

/// Swing-foot sole clearance required at node k of N: `swing_clearance` away from the
/// domain ends, at least `flight_clearance` strictly inside flight. Walking: the swing
/// domain is single support (`0..=Ns`), so `swing_clearance` on `2..=Ns-2`.
pub fn swing_clearance_at(config: &TrajOptConfig, k: usize, n: usize) -> f64 {
    if config.gait == GaitKind::Walking {
        let ns = config.single_support_intervals;
        return if k >= 2 && k + 2 <= ns {
            config.swing_clearance
        } else {
            0.0
        };
    }
    let mut c = 0.0;
    if k >= 2 && k + 2 <= n {
        c = config.swing_clearance;
    }
    if k > config.single_support_intervals && k < n {
        c = c.max(config.flight_clearance);
    }
    c
}

/// Stance-foot (lifting-off) sole clearance required at flight node k of N (running).
pub fn stance_clearance_at(config: &TrajOptConfig, k: usize, n: usize) -> f64 {
    if config.gait == GaitKind::Running && k > config.single_support_intervals && k < n {
        config.flight_clearance
    } else {
        0.0
    }
}

/// The model copy the optimizer and the checker use: contacts and actuators disabled.
pub fn dynamics_model(robot: &Robot) -> Model {
    let mut m = (*robot.model).clone();
    m.raw_mut().opt.disableflags |= (ffi::mjDSBL_CONTACT | ffi::mjDSBL_ACTUATION) as i32;
    m
}

pub use chase_env::spatial::{quat_log, yaw_quat};

/// Body `b`'s world orientation (w-first) after kinematics.
fn xquat(d: &Data, b: usize) -> [f64; 4] {
    let x = &d.xquat()[4 * b..4 * b + 4];
    [x[0], x[1], x[2], x[3]]
}

/// World position of a point given in a body's frame (after kinematics).
fn body_point(d: &Data, body: usize, local: &[f64; 3]) -> [f64; 3] {
    let p = &d.xpos()[3 * body..3 * body + 3];
    let r = &d.xmat()[9 * body..9 * body + 9];
    let mut w = [0.0; 3];
    for i in 0..3 {
        w[i] = p[i] + r[3 * i] * local[0] + r[3 * i + 1] * local[1] + r[3 * i + 2] * local[2];
    }
    w
}

/// Kinematic outputs of one node, shared by the problem and the checker:
/// `[stance foot position - p_s (3), log(R_s' R_foot) (3), swing corner z (4),
/// stance corner z (4), y_left - y_right (1), other foot position - p_o (3),
/// log(R_o' R_other) (3)]`, where `(p_o, psi_o)` is `other` (the walking double-support
/// placement; for running any value, the rows are not used).
#[allow(clippy::too_many_arguments)]
pub fn kinematic_outputs(
    robot: &Robot,
    model: &Model,
    d: &mut Data,
    geo: &FootGeometry,
    q: &[f64],
    stance: usize,
    stance_pos: &[f64; 3],
    stance_yaw: f64,
    other: ([f64; 3], f64),
) -> [f64; KINEMATIC_OUTPUTS] {
    d.qpos_mut().copy_from_slice(q);
    d.kinematics_com(model);
    let mut out = [0.0; KINEMATIC_OUTPUTS];
    let sb = robot.foot_bodies[stance];
    for i in 0..3 {
        out[i] = d.xpos()[3 * sb + i] - stance_pos[i];
    }
    let qs = yaw_quat(stance_yaw);
    let err = quat_mul(quat_conj(qs), xquat(d, sb));
    out[3..6].copy_from_slice(&quat_log(&err));
    let swing = 1 - stance;
    for (c, local) in geo.corners[swing].iter().enumerate() {
        out[6 + c] = body_point(d, robot.foot_bodies[swing], local)[2];
    }
    for (c, local) in geo.corners[stance].iter().enumerate() {
        out[10 + c] = body_point(d, sb, local)[2];
    }
    let (l, r) = (robot.foot_bodies[0], robot.foot_bodies[1]);
    out[14] = d.xpos()[3 * l + 1] - d.xpos()[3 * r + 1];
    let ob = robot.foot_bodies[swing];
    for i in 0..3 {
        out[15 + i] = d.xpos()[3 * ob + i] - other.0[i];
    }
    let err = quat_mul(quat_conj(yaw_quat(other.1)), xquat(d, ob));
    out[18..21].copy_from_slice(&quat_log(&err));
    out
}

/// Number of [`kinematic_outputs`].
pub const KINEMATIC_OUTPUTS: usize = 21;

/// The feet whose corners carry the forces of `f`: the stance foot, then the other foot
/// when `f` holds 24 entries (double support).
pub fn force_feet(stance: usize, f_len: usize) -> Vec<usize> {
    if f_len >= 24 {
        vec![stance, 1 - stance]
    } else {
        vec![stance]
    }
}

/// `sum_c J_c(q)' f_c` over the corners of the feet in contact (the stance foot's, then the
/// other's when `f` has 24 entries; after kinematics).
fn contact_generalized_force(
    robot: &Robot,
    model: &Model,
    d: &Data,
    geo: &FootGeometry,
    stance: usize,
    f: &[f64],
    out: &mut [f64],
) {
    let nv = model.nv();
    out.iter_mut().for_each(|x| *x = 0.0);
    let mut jacp = vec![0.0; 3 * nv];
    for (fi, foot) in force_feet(stance, f.len()).into_iter().enumerate() {
        let body = robot.foot_bodies[foot];
        for (c, local) in geo.corners[foot].iter().enumerate() {
            let p = body_point(d, body, local);
            d.jac(model, p, body, Some(&mut jacp), None);
            let f0 = 12 * fi + 3 * c;
            for j in 0..nv {
                out[j] += (0..3).map(|r| jacp[r * nv + j] * f[f0 + r]).sum::<f64>();
            }
        }
    }
}

/// Generalized force of a wrench (force, torque) on a body's origin: `J_p' F + J_r' tau`,
/// and `J v` into `jv` (6) when given.
fn body_wrench(
    model: &Model,
    d: &Data,
    body: usize,
    w: &[f64],
    out: &mut [f64],
    v: Option<(&[f64], &mut [f64])>,
) {
    let nv = model.nv();
    let mut jp = vec![0.0; 3 * nv];
    let mut jr = vec![0.0; 3 * nv];
    d.jac_body(model, body, Some(&mut jp), Some(&mut jr));
    for j in 0..nv {
        out[j] = (0..3)
            .map(|r| jp[r * nv + j] * w[r] + jr[r * nv + j] * w[3 + r])
            .sum::<f64>();
    }
    if let Some((v, jv)) = v {
        for r in 0..3 {
            jv[r] = (0..nv).map(|j| jp[r * nv + j] * v[j]).sum();
            jv[3 + r] = (0..nv).map(|j| jr[r * nv + j] * v[j]).sum();
        }
    }
}

/// Inverse dynamics `ID(q, v, a)` (contacts and actuators disabled in `model`).
pub fn inverse_dynamics(model: &Model, d: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    d.qpos_mut().copy_from_slice(q);
    d.qvel_mut().copy_from_slice(v);
    d.qacc_mut().copy_from_slice(a);
    d.inverse(model);
    d.qfrc_inverse().to_vec()
}

/// The mirrored, shifted configuration `Mirror(q) - L e_x`.
pub fn mirrored_shifted(robot: &Robot, q: &[f64], length: f64) -> Vec<f64> {
    let mut out = q.to_vec();
    robot.mirror.qpos(q, &mut out);
    out[0] -= length;
    out
}

/// The half-stride program.
pub struct HalfStrideProblem<'a> {
    robot: &'a Robot,
    model: Model,
    config: TrajOptConfig,
    formulation: Formulation,
    /// Track the default pose instead of the human (the posture formulation and its
    /// kinematic homotopy stage).
    posture: bool,
    target: HalfStrideTarget,
    geo: FootGeometry,
    nodes: Vec<NodeOffsets>,
    v_plus: usize,
    impulse: usize,
    /// Walking: the stance foot's impulse wrench.
    impulse_stance: Option<usize>,
    dim: usize,
    mirror_v: Vec<f64>,
}

impl<'a> HalfStrideProblem<'a> {
    /// Poses the program for `target`.
    pub fn new(
        robot: &'a Robot,
        config: TrajOptConfig,
        formulation: Formulation,
        target: HalfStrideTarget,
    ) -> Self {
        let model = dynamics_model(robot);
        let (nv, nj) = (model.nv(), robot.num_joints());
        let n = config.intervals();
        assert_eq!(target.ref_q.len(), n + 1, "reference must have N + 1 nodes");
        let mut nodes = vec![];
        let mut off = 0;
        for k in 0..=n {
            let mut o = NodeOffsets {
                dq: off,
                v: off + nv,
                a: None,
                u: None,
                f: None,
                nf: 0,
            };
            off += 2 * nv;
            if k < n {
                o.a = Some(off);
                o.u = Some(off + nv);
                off += nv + nj;
                let nf = config.forces_at(k);
                if nf > 0 {
                    o.f = Some(off);
                    o.nf = nf;
                    off += nf;
                }
            }
            nodes.push(o);
        }
        let v_plus = off;
        let impulse = off + nv;
        let (impulse_stance, dim) = match config.gait {
            GaitKind::Running => (None, impulse + 6),
            GaitKind::Walking => (Some(impulse + 6), impulse + 12),
        };
        let mut mirror_v = vec![0.0; nv * nv];
        let mut e = vec![0.0; nv];
        let mut out = vec![0.0; nv];
        for j in 0..nv {
            e.iter_mut().for_each(|x| *x = 0.0);
            e[j] = 1.0;
            robot.mirror.qvel(&e, &mut out);
            for i in 0..nv {
                mirror_v[i * nv + j] = out[i];
            }
        }
        HalfStrideProblem {
            geo: FootGeometry::of(robot),
            robot,
            model,
            config,
            formulation,
            posture: formulation == Formulation::Posture,
            target,
            nodes,
            v_plus,
            impulse,
            impulse_stance,
            dim,
            mirror_v,
        }
    }

    /// Number of nodes minus one.
    pub fn n(&self) -> usize {
        self.config.intervals()
    }

    fn ns(&self) -> usize {
        self.config.single_support_intervals
    }

    /// Step of interval k.
    pub fn h(&self, k: usize) -> f64 {
        if k < self.ns() {
            self.target.t_single / self.ns() as f64
        } else {
            (self.target.t_flight + self.target.t_double) / self.config.second_intervals() as f64
        }
    }

    /// The velocity interval k starts from: `v+` after the walking impact at `Ns`, else
    /// `v_k`.
    fn v_out<'t>(&self, x: &'t Trajectory, k: usize) -> &'t [f64] {
        if self.config.gait == GaitKind::Walking && k == self.ns() {
            &x.v_plus
        } else {
            &x.v[k]
        }
    }

    /// Tangent offset of the velocity interval k starts from (see `v_out`).
    fn v_out_offset(&self, k: usize) -> usize {
        if self.config.gait == GaitKind::Walking && k == self.ns() {
            self.v_plus
        } else {
            self.nodes[k].v
        }
    }

    /// The walking other foot's double-support placement.
    fn other_target(&self) -> ([f64; 3], f64) {
        self.target.other_foot_target()
    }

    /// Node times from the half-stride's start.
    pub fn times(&self) -> Vec<f64> {
        let mut t = vec![0.0];
        for k in 0..self.n() {
            t.push(t[k] + self.h(k));
        }
        t
    }

    /// The target.
    pub fn target(&self) -> &HalfStrideTarget {
        &self.target
    }

    /// Swing-foot clearance required at node k.
    fn clearance(&self, k: usize) -> f64 {
        swing_clearance_at(&self.config, k, self.n())
    }

    /// A dynamically consistent initial guess from the reference (or from a neighbour's
    /// solution `warm`, with the base x and forward velocity rescaled to this speed).
    pub fn initial_guess(&self, warm: Option<(&Trajectory, f64)>) -> Trajectory {
        let n = self.n();
        if let Some((w, old_speed)) = warm {
            let mut t = w.clone();
            // From a standing-in-place neighbour (speed 0) x is not rescaled.
            let s = if old_speed.abs() > 1e-9 {
                self.target.speed / old_speed
            } else {
                1.0
            };
            for k in 0..=n {
                t.q[k][0] *= s;
                t.v[k][0] *= s;
            }
            for a in &mut t.a {
                a[0] *= s;
            }
            t.v_plus[0] *= s;
            if self.config.gait == GaitKind::Walking && t.impulse_stance.len() != 6 {
                t.impulse_stance = vec![0.0, 0.0, 5.0, 0.0, 0.0, 0.0];
            }
            return self.clamp(t);
        }
        if self.posture {
            let (q, v): (Vec<_>, Vec<_>) = (0..=n).map(|k| self.reference(k)).unzip();
            return self.seed(q, v, None);
        }
        self.seed(self.target.ref_q.clone(), self.target.ref_v.clone(), None)
    }

    /// A guess from configurations and velocities: accelerations by differences, corner
    /// forces carrying the inverse-dynamics vertical base force, torques from the
    /// inverse-dynamics joint rows; `v_plus` from periodicity unless given.
    pub fn seed(&self, q: Vec<Vec<f64>>, v: Vec<Vec<f64>>, v_plus: Option<Vec<f64>>) -> Trajectory {
        let (nv, nj) = (self.model.nv(), self.robot.num_joints());
        let n = self.n();
        let mut d = Data::new(&self.model);
        let mut a = vec![];
        let mut u = vec![];
        let mut f = vec![];
        let mut jf = vec![0.0; nv];
        for k in 0..n {
            let ak: Vec<f64> = (0..nv)
                .map(|i| (v[k + 1][i] - v[k][i]) / self.h(k))
                .collect();
            let id = inverse_dynamics(&self.model, &mut d, &q[k], &v[k], &ak);
            let nf = self.config.forces_at(k);
            let mut fk = vec![0.0; nf];
            if nf > 0 {
                let corners = nf / 3;
                for c in 0..corners {
                    fk[3 * c + 2] = id[2].max(50.0) / corners as f64;
                }
                contact_generalized_force(
                    self.robot,
                    &self.model,
                    &d,
                    &self.geo,
                    self.target.stance,
                    &fk,
                    &mut jf,
                );
                f.push(fk);
            } else {
                jf.iter_mut().for_each(|x| *x = 0.0);
            }
            let uk: Vec<f64> = (0..nj)
                .map(|j| {
                    let dof = self.robot.dof_adr[j];
                    id[dof] - jf[dof]
                })
                .collect();
            a.push(ak);
            u.push(uk);
        }
        let walking = self.config.gait == GaitKind::Walking;
        let v_plus = v_plus.unwrap_or_else(|| {
            if walking {
                // No jump to start from: the pre-impact velocity.
                return v[self.ns()].clone();
            }
            let mut vp = vec![0.0; nv];
            self.robot.mirror.qvel(&v[0], &mut vp);
            vp
        });
        self.clamp(Trajectory {
            q,
            v,
            a,
            u,
            f,
            v_plus,
            impulse: vec![0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
            impulse_stance: if walking {
                vec![0.0, 0.0, 5.0, 0.0, 0.0, 0.0]
            } else {
                vec![]
            },
        })
    }

    /// Moves a trajectory inside the exact bounds (joint, velocity and torque limits,
    /// friction cones) so that the first subproblem is feasible.
    fn clamp(&self, mut t: Trajectory) -> Trajectory {
        let r = self.robot;
        for k in 0..t.q.len() {
            for j in 0..r.num_joints() {
                let [lo, hi] = r.joint_range[j];
                let qa = r.qpos_adr[j];
                t.q[k][qa] = t.q[k][qa].clamp(lo + 1e-4, hi - 1e-4);
                let da = r.dof_adr[j];
                let vl = r.velocity_limit[j] * 0.999;
                t.v[k][da] = t.v[k][da].clamp(-vl, vl);
            }
        }
        for u in &mut t.u {
            for j in 0..r.num_joints() {
                let e = r.effort[j] * self.config.effort_scale * 0.999;
                u[j] = u[j].clamp(-e, e);
            }
        }
        let mu = self.config.friction;
        let inside = |f: &mut [f64], floor: f64| {
            f[2] = f[2].max(floor);
            let tan = (f[0].powi(2) + f[1].powi(2)).sqrt();
            let lim = 0.999 * mu * f[2];
            if tan > lim {
                f[0] *= lim / tan;
                f[1] *= lim / tan;
            }
        };
        for f in &mut t.f {
            for c in f.chunks_mut(3) {
                inside(c, 1.0);
            }
        }
        inside(&mut t.impulse[..3], 1e-3);
        if t.impulse_stance.len() == 6 {
            inside(&mut t.impulse_stance[..3], 1e-3);
        }
        t
    }

    /// Puts variables that the interior-point subproblem left a hair outside their exact
    /// bounds (torque, joint and velocity limits, friction cones; violations of order 1e-8)
    /// back on them, so that the stored gait satisfies every bound exactly.
    fn project(&self, mut t: Trajectory) -> Trajectory {
        let r = self.robot;
        for k in 0..t.q.len() {
            for j in 0..r.num_joints() {
                let [lo, hi] = r.joint_range[j];
                let qa = r.qpos_adr[j];
                t.q[k][qa] = t.q[k][qa].clamp(lo, hi);
                let (da, vl) = (r.dof_adr[j], r.velocity_limit[j]);
                t.v[k][da] = t.v[k][da].clamp(-vl, vl);
            }
        }
        for u in &mut t.u {
            for j in 0..r.num_joints() {
                let e = r.effort[j] * self.config.effort_scale;
                u[j] = u[j].clamp(-e, e);
            }
        }
        let mu = self.config.friction;
        let cone = |f: &mut [f64]| {
            f[2] = f[2].max(0.0);
            let tan = (f[0] * f[0] + f[1] * f[1]).sqrt();
            if tan > mu * f[2] {
                let s = mu * f[2] / tan;
                f[0] *= s;
                f[1] *= s;
            }
        };
        for f in &mut t.f {
            for c in f.chunks_mut(3) {
                cone(c);
            }
        }
        cone(&mut t.impulse[..3]);
        if t.impulse_stance.len() == 6 {
            cone(&mut t.impulse_stance[..3]);
        }
        t
    }

    /// Central finite-difference Jacobian of `f` over the tangent of `q`, written as
    /// triplets at (row0 + i, col0 + j).
    fn fd_q(
        &self,
        q: &[f64],
        mut f: impl FnMut(&[f64]) -> Vec<f64>,
        row0: usize,
        col0: usize,
        out: &mut Triplets,
    ) {
        let nv = self.model.nv();
        let eps = self.config.fd_eps;
        let mut dq = vec![0.0; nv];
        for j in 0..nv {
            dq.iter_mut().for_each(|x| *x = 0.0);
            dq[j] = eps;
            let mut qp = q.to_vec();
            integrate_pos(&self.model, &mut qp, &dq, 1.0);
            let mut qm = q.to_vec();
            integrate_pos(&self.model, &mut qm, &dq, -1.0);
            let (fp, fm) = (f(&qp), f(&qm));
            for i in 0..fp.len() {
                out.push(row0 + i, col0 + j, (fp[i] - fm[i]) / (2.0 * eps));
            }
        }
    }

    /// The rows of node k (and of interval k -> k+1 when k < N).
    fn node_block(&self, x: &Trajectory, k: usize, jac: bool, d: &mut Data) -> Evaluation {
        let (m, r) = (&self.model, self.robot);
        let (nv, nj) = (m.nv(), r.num_joints());
        let n = self.n();
        let o = self.nodes[k];
        let mut e = Evaluation::default();
        let tgt = &self.target;
        // --- Equalities.
        if k < n {
            let h = self.h(k);
            let o1 = self.nodes[k + 1];
            let oa = o.a.expect("a");
            // v_{k+1} - v_k - h a_k.
            let row0 = e.eq.len();
            let (vk, ovk) = (self.v_out(x, k), self.v_out_offset(k));
            for i in 0..nv {
                e.eq.push(x.v[k + 1][i] - vk[i] - h * x.a[k][i]);
                if jac {
                    e.eq_jac.push(row0 + i, o1.v + i, 1.0);
                    e.eq_jac.push(row0 + i, ovk + i, -1.0);
                    e.eq_jac.push(row0 + i, oa + i, -h);
                }
            }
            // (q_k (+) h v_{k+1}) (-) ... : differentiate(pred -> q_{k+1}).
            let pos = |qk: &[f64], vk1: &[f64], qk1: &[f64]| {
                let mut pred = qk.to_vec();
                integrate_pos(m, &mut pred, vk1, h);
                let mut res = vec![0.0; nv];
                differentiate_pos(m, &mut res, 1.0, &pred, qk1);
                res
            };
            let row0 = e.eq.len();
            e.eq.extend(pos(&x.q[k], &x.v[k + 1], &x.q[k + 1]));
            if jac {
                self.fd_q(
                    &x.q[k],
                    |q| pos(q, &x.v[k + 1], &x.q[k + 1]),
                    row0,
                    o.dq,
                    &mut e.eq_jac,
                );
                self.fd_q(
                    &x.q[k + 1],
                    |q| pos(&x.q[k], &x.v[k + 1], q),
                    row0,
                    o1.dq,
                    &mut e.eq_jac,
                );
                let eps = self.config.fd_eps;
                for j in 0..nv {
                    let mut vp = x.v[k + 1].clone();
                    vp[j] += eps;
                    let mut vm = x.v[k + 1].clone();
                    vm[j] -= eps;
                    let (fp, fm) = (
                        pos(&x.q[k], &vp, &x.q[k + 1]),
                        pos(&x.q[k], &vm, &x.q[k + 1]),
                    );
                    for i in 0..nv {
                        e.eq_jac
                            .push(row0 + i, o1.v + j, (fp[i] - fm[i]) / (2.0 * eps));
                    }
                }
            }
            if self.formulation.dynamics() {
                // ID(q, v, a) - B u - J_c' f, scaled.
                let ou = o.u.expect("u");
                let id = inverse_dynamics(m, d, &x.q[k], vk, &x.a[k]);
                let mut jf = vec![0.0; nv];
                let in_stance = o.f.is_some();
                if in_stance {
                    contact_generalized_force(r, m, d, &self.geo, tgt.stance, &x.f[k], &mut jf);
                }
                let mut res = id.clone();
                for i in 0..nv {
                    res[i] -= jf[i];
                }
                for j in 0..nj {
                    res[r.dof_adr[j]] -= x.u[k][j];
                }
                let s = 1.0 / TORQUE_ROW_SCALE;
                let row0 = e.eq.len();
                e.eq.extend(res.iter().map(|v| v * s));
                if jac {
                    let nv2 = nv * nv;
                    let (mut dq, mut dv, mut da) = (vec![0.0; nv2], vec![0.0; nv2], vec![0.0; nv2]);
                    // inverse_fd works at the Data's current (qpos, qvel, qacc).
                    d.qpos_mut().copy_from_slice(&x.q[k]);
                    d.qvel_mut().copy_from_slice(vk);
                    d.qacc_mut().copy_from_slice(&x.a[k]);
                    d.inverse_fd(
                        m,
                        self.config.fd_eps,
                        false,
                        Some(&mut dq),
                        Some(&mut dv),
                        Some(&mut da),
                    );
                    for i in 0..nv {
                        for j in 0..nv {
                            // Transposed layout: entry (j, i) is d f_i / d x_j.
                            e.eq_jac.push(row0 + i, o.dq + j, s * dq[j * nv + i]);
                            e.eq_jac.push(row0 + i, ovk + j, s * dv[j * nv + i]);
                            e.eq_jac
                                .push(row0 + i, o.a.expect("a") + j, s * da[j * nv + i]);
                        }
                    }
                    for j in 0..nj {
                        e.eq_jac.push(row0 + r.dof_adr[j], ou + j, -s);
                    }
                    if in_stance {
                        let of = o.f.expect("f");
                        let fk = x.f[k].clone();
                        let mut jc = vec![0.0; nv];
                        let mut fd = Triplets::default();
                        self.fd_q(
                            &x.q[k],
                            |q| {
                                d.qpos_mut().copy_from_slice(q);
                                d.kinematics_com(m);
                                contact_generalized_force(
                                    r, m, d, &self.geo, tgt.stance, &fk, &mut jc,
                                );
                                jc.clone()
                            },
                            0,
                            0,
                            &mut fd,
                        );
                        for ((&ri, &ci), &v) in fd.rows.iter().zip(&fd.cols).zip(&fd.vals) {
                            e.eq_jac.push(row0 + ri, o.dq + ci, -s * v);
                        }
                        // d/d f: -J_c'.
                        d.qpos_mut().copy_from_slice(&x.q[k]);
                        d.kinematics_com(m);
                        let mut jacp = vec![0.0; 3 * nv];
                        for (fi, foot) in force_feet(tgt.stance, o.nf).into_iter().enumerate() {
                            let body = r.foot_bodies[foot];
                            for (c, local) in self.geo.corners[foot].iter().enumerate() {
                                let p = body_point(d, body, local);
                                d.jac(m, p, body, Some(&mut jacp), None);
                                for rr in 0..3 {
                                    for i in 0..nv {
                                        e.eq_jac.push(
                                            row0 + i,
                                            of + 12 * fi + 3 * c + rr,
                                            -s * jacp[rr * nv + i],
                                        );
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        // Kinematic outputs.
        let other = self.other_target();
        let kin = |q: &[f64], d: &mut Data| {
            kinematic_outputs(
                r,
                m,
                d,
                &self.geo,
                q,
                tgt.stance,
                &tgt.stance_pos,
                tgt.stance_yaw,
                other,
            )
            .to_vec()
        };
        let y = kin(&x.q[k], d);
        let mut ky = Triplets::default();
        if jac {
            self.fd_q(&x.q[k], |q| kin(q, d), 0, 0, &mut ky);
        }
        let ky_rows: Vec<Vec<(usize, f64)>> = {
            let mut rows = vec![vec![]; KINEMATIC_OUTPUTS];
            for ((&ri, &ci), &v) in ky.rows.iter().zip(&ky.cols).zip(&ky.vals) {
                rows[ri].push((ci, v));
            }
            rows
        };
        let put_eq = |e: &mut Evaluation, i: usize, value: f64| {
            let row = e.eq.len();
            e.eq.push(value);
            for &(c, v) in &ky_rows[i] {
                e.eq_jac.push(row, o.dq + c, v);
            }
        };
        if self.config.stance_fixed_at(k) {
            for i in 0..6 {
                put_eq(&mut e, i, y[i]);
            }
        }
        if self.config.other_fixed_at(k) {
            for i in 15..21 {
                put_eq(&mut e, i, y[i]);
            }
        }
        // --- Inequalities (g <= 0).
        let put_in = |e: &mut Evaluation, i: usize, value: f64, sign: f64| {
            let row = e.ineq.len();
            e.ineq.push(value);
            for &(c, v) in &ky_rows[i] {
                e.ineq_jac.push(row, o.dq + c, sign * v);
            }
        };
        let rad = self.geo.radius;
        let walking = self.config.gait == GaitKind::Walking;
        if k < n && !(walking && k >= self.ns()) {
            let clr = self.clearance(k);
            for c in 0..4 {
                put_in(&mut e, 6 + c, rad + clr - y[6 + c], -1.0);
            }
        }
        if !walking && k > self.ns() {
            let clr = stance_clearance_at(&self.config, k, n);
            for c in 0..4 {
                put_in(&mut e, 10 + c, rad + clr - y[10 + c], -1.0);
            }
        }
        put_in(&mut e, 14, self.config.min_foot_separation - y[14], -1.0);
        // --- Exact rows: joint, velocity and torque limits.
        for j in 0..nj {
            let [lo, hi] = r.joint_range[j];
            let (qa, da) = (r.qpos_adr[j], r.dof_adr[j]);
            let qj = x.q[k][qa];
            e.nonneg.push(LinearRow {
                value: qj - lo,
                coefs: vec![(o.dq + da, 1.0)],
            });
            e.nonneg.push(LinearRow {
                value: hi - qj,
                coefs: vec![(o.dq + da, -1.0)],
            });
            let vl = r.velocity_limit[j];
            let vj = x.v[k][da];
            e.nonneg.push(LinearRow {
                value: vl - vj,
                coefs: vec![(o.v + da, -1.0)],
            });
            e.nonneg.push(LinearRow {
                value: vl + vj,
                coefs: vec![(o.v + da, 1.0)],
            });
            if let Some(ou) = o.u {
                let (uj, lim) = (x.u[k][j], r.effort[j] * self.config.effort_scale);
                e.nonneg.push(LinearRow {
                    value: lim - uj,
                    coefs: vec![(ou + j, -1.0)],
                });
                e.nonneg.push(LinearRow {
                    value: lim + uj,
                    coefs: vec![(ou + j, 1.0)],
                });
            }
        }
        if let (Some(of), 24) = (o.f, o.nf) {
            // Double support: each foot carries at least the configured normal force.
            for fi in 0..2 {
                let fz: f64 = (0..4).map(|c| x.f[k][12 * fi + 3 * c + 2]).sum();
                e.nonneg.push(LinearRow {
                    value: fz - self.config.double_support_min_force,
                    coefs: (0..4).map(|c| (of + 12 * fi + 3 * c + 2, 1.0)).collect(),
                });
            }
        }
        if let Some(of) = o.f {
            let mu = self.config.friction;
            for c in 0..o.nf / 3 {
                let fc = &x.f[k][3 * c..3 * c + 3];
                e.cones.push([
                    LinearRow {
                        value: mu * fc[2],
                        coefs: vec![(of + 3 * c + 2, mu)],
                    },
                    LinearRow {
                        value: fc[0],
                        coefs: vec![(of + 3 * c, 1.0)],
                    },
                    LinearRow {
                        value: fc[1],
                        coefs: vec![(of + 3 * c + 1, 1.0)],
                    },
                ]);
            }
        }
        // --- Cost residuals, normalized by 1 / sqrt(N + 1).
        let cs = &self.config.cost;
        let w = 1.0 / ((n + 1) as f64).sqrt();
        let mut err = vec![0.0; nv];
        let (q_d, v_d) = self.reference(k);
        differentiate_pos(m, &mut err, 1.0, &q_d, &x.q[k]);
        for i in 0..nv {
            let sig = if i < 3 {
                cs.base_position
            } else if i < 6 {
                cs.base_orientation
            } else {
                cs.joint
            };
            let row = e.residual.len();
            e.residual.push(w * err[i] / sig);
            e.residual_jac.push(row, o.dq + i, w / sig);
        }
        for i in 0..nv {
            let sig = if i < 6 {
                cs.base_velocity
            } else {
                cs.joint_velocity
            };
            let row = e.residual.len();
            e.residual.push(w * (x.v[k][i] - v_d[i]) / sig);
            e.residual_jac.push(row, o.v + i, w / sig);
        }
        if let (Some(oa), Some(ou)) = (o.a, o.u) {
            for i in 0..nv {
                let row = e.residual.len();
                e.residual.push(w * x.a[k][i] / cs.acceleration);
                e.residual_jac.push(row, oa + i, w / cs.acceleration);
            }
            for j in 0..nj {
                let row = e.residual.len();
                e.residual.push(w * x.u[k][j] / cs.torque);
                e.residual_jac.push(row, ou + j, w / cs.torque);
            }
        }
        if let Some(of) = o.f {
            for i in 0..o.nf {
                let row = e.residual.len();
                e.residual.push(w * x.f[k][i] / cs.force);
                e.residual_jac.push(row, of + i, w / cs.force);
            }
        }
        e
    }

    /// The reference the cost tracks at node k: the human (x scaled to this step length)
    /// or, for the posture formulation, the default pose moving at the desired speed.
    fn reference(&self, k: usize) -> (Vec<f64>, Vec<f64>) {
        let t = &self.target;
        if self.posture {
            let mut q = self.robot.default_qpos.clone();
            q[0] = t.speed * self.times()[k];
            q[1] = 0.0;
            let mut v = vec![0.0; self.model.nv()];
            v[0] = t.speed;
            (q, v)
        } else {
            (t.ref_q[k].clone(), t.ref_v[k].clone())
        }
    }

    /// Impact and periodicity rows.
    fn boundary_block(&self, x: &Trajectory, jac: bool, d: &mut Data) -> Evaluation {
        let (m, r) = (&self.model, self.robot);
        let nv = m.nv();
        let n = self.n();
        let ni = self.config.impact_node();
        let (o0, on, oi) = (self.nodes[0], self.nodes[n], self.nodes[ni]);
        let (ovp, oim) = (self.v_plus, self.impulse);
        let landing = r.foot_bodies[1 - self.target.stance];
        let stance_body = r.foot_bodies[self.target.stance];
        let lam_s: Option<&[f64]> = self.impulse_stance.map(|_| &x.impulse_stance[..]);
        let mut e = Evaluation::default();
        // Impact at node ni: M(q)(v+ - v_ni) - J_L' Lambda [- J_S' Lambda_S] (momentum
        // rows), J_L v+ [and J_S v+] (velocity rows; walking keeps the stance foot down).
        let impact = |q: &[f64],
                      vp: &[f64],
                      vn: &[f64],
                      lam: &[f64],
                      lam_s: Option<&[f64]>,
                      d: &mut Data| {
            let zero = vec![0.0; nv];
            inverse_dynamics(m, d, q, &zero, &zero);
            let dv: Vec<f64> = (0..nv).map(|i| vp[i] - vn[i]).collect();
            let mut mom = vec![0.0; nv];
            d.mul_m(m, &dv, &mut mom);
            let mut jl = vec![0.0; nv];
            let mut jv = vec![0.0; 6];
            body_wrench(m, d, landing, lam, &mut jl, Some((vp, &mut jv)));
            let mut out: Vec<f64> = (0..nv).map(|i| mom[i] - jl[i]).collect();
            let mut jvs = vec![];
            if let Some(ls) = lam_s {
                let mut js = vec![0.0; nv];
                jvs = vec![0.0; 6];
                body_wrench(m, d, stance_body, ls, &mut js, Some((vp, &mut jvs)));
                for i in 0..nv {
                    out[i] -= js[i];
                }
            }
            out.extend(jv);
            out.extend(jvs);
            out
        };
        let dynamics = self.formulation.dynamics();
        let imp = impact(&x.q[ni], &x.v_plus, &x.v[ni], &x.impulse, lam_s, d);
        let skip = if dynamics { 0 } else { nv };
        let row0 = e.eq.len();
        e.eq.extend_from_slice(&imp[skip..]);
        if jac {
            let mut fd = Triplets::default();
            self.fd_q(
                &x.q[ni],
                |q| impact(q, &x.v_plus, &x.v[ni], &x.impulse, lam_s, d),
                0,
                0,
                &mut fd,
            );
            for ((&ri, &ci), &v) in fd.rows.iter().zip(&fd.cols).zip(&fd.vals) {
                if ri >= skip {
                    e.eq_jac.push(row0 + ri - skip, oi.dq + ci, v);
                }
            }
            // Linear parts by unit perturbations (exact: the rows are linear in them).
            for j in 0..nv {
                let mut vp = x.v_plus.clone();
                vp[j] += 1.0;
                let a = impact(&x.q[ni], &vp, &x.v[ni], &x.impulse, lam_s, d);
                for i in skip..a.len() {
                    e.eq_jac.push(row0 + i - skip, ovp + j, a[i] - imp[i]);
                    if i < nv {
                        // d/d v_ni = -M.
                        e.eq_jac.push(row0 + i - skip, oi.v + j, -(a[i] - imp[i]));
                    }
                }
            }
            for j in 0..6 {
                let mut lam = x.impulse.clone();
                lam[j] += 1.0;
                let a = impact(&x.q[ni], &x.v_plus, &x.v[ni], &lam, lam_s, d);
                for i in skip..nv {
                    e.eq_jac.push(row0 + i - skip, oim + j, a[i] - imp[i]);
                }
            }
            if let (Some(ois), Some(ls)) = (self.impulse_stance, lam_s) {
                for j in 0..6 {
                    let mut lam = ls.to_vec();
                    lam[j] += 1.0;
                    let a = impact(&x.q[ni], &x.v_plus, &x.v[ni], &x.impulse, Some(&lam), d);
                    for i in skip..nv {
                        e.eq_jac.push(row0 + i - skip, ois + j, a[i] - imp[i]);
                    }
                }
            }
        }
        // Periodicity: Mirror(q_N) - L e_x (-) q_0, and v_0 - Mirror(v_end) with v_end = v+
        // running (the impact ends the step) and v_N walking.
        let length = self.target.step_length();
        let per = |q0: &[f64], qn: &[f64]| {
            let target = mirrored_shifted(r, qn, length);
            let mut res = vec![0.0; nv];
            differentiate_pos(m, &mut res, 1.0, q0, &target);
            res
        };
        let row0 = e.eq.len();
        e.eq.extend(per(&x.q[0], &x.q[n]));
        if jac {
            self.fd_q(&x.q[0], |q| per(q, &x.q[n]), row0, o0.dq, &mut e.eq_jac);
            self.fd_q(&x.q[n], |q| per(&x.q[0], q), row0, on.dq, &mut e.eq_jac);
        }
        let (v_end, o_end) = match self.config.gait {
            GaitKind::Running => (&x.v_plus, ovp),
            GaitKind::Walking => (&x.v[n], on.v),
        };
        let row0 = e.eq.len();
        for i in 0..nv {
            let mv: f64 = (0..nv).map(|j| self.mirror_v[i * nv + j] * v_end[j]).sum();
            e.eq.push(x.v[0][i] - mv);
            if jac {
                e.eq_jac.push(row0 + i, o0.v + i, 1.0);
                for j in 0..nv {
                    e.eq_jac
                        .push(row0 + i, o_end + j, -self.mirror_v[i * nv + j]);
                }
            }
        }
        // Impulses: inside their friction cones (so Lambda_z >= 0).
        let mu = self.config.friction;
        let cs = &self.config.cost;
        let mut impulses = vec![(&x.impulse, oim)];
        if let Some(ois) = self.impulse_stance {
            impulses.push((&x.impulse_stance, ois));
        }
        for (lam, off) in impulses {
            e.cones.push([
                LinearRow {
                    value: mu * lam[2],
                    coefs: vec![(off + 2, mu)],
                },
                LinearRow {
                    value: lam[0],
                    coefs: vec![(off, 1.0)],
                },
                LinearRow {
                    value: lam[1],
                    coefs: vec![(off + 1, 1.0)],
                },
            ]);
            for j in 0..6 {
                let row = e.residual.len();
                e.residual.push(lam[j] / cs.impulse);
                e.residual_jac.push(row, off + j, 1.0 / cs.impulse);
            }
        }
        e
    }

    /// Tangent dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }
}

impl Problem for HalfStrideProblem<'_> {
    type Point = Trajectory;

    fn tangent_dim(&self) -> usize {
        self.dim
    }

    fn var_scale(&self) -> Vec<f64> {
        let (nv, nj) = (self.model.nv(), self.robot.num_joints());
        let mut s = vec![0.0; self.dim];
        for o in &self.nodes {
            s[o.dq..o.dq + nv].iter_mut().for_each(|x| *x = 0.05);
            s[o.v..o.v + nv].iter_mut().for_each(|x| *x = 0.5);
            if let Some(a) = o.a {
                s[a..a + nv].iter_mut().for_each(|x| *x = 10.0);
            }
            if let Some(u) = o.u {
                s[u..u + nj].iter_mut().for_each(|x| *x = 10.0);
            }
            if let Some(f) = o.f {
                s[f..f + o.nf].iter_mut().for_each(|x| *x = 50.0);
            }
        }
        s[self.v_plus..self.v_plus + nv]
            .iter_mut()
            .for_each(|x| *x = 0.5);
        s[self.impulse..self.impulse + 6]
            .iter_mut()
            .for_each(|x| *x = 5.0);
        if let Some(o) = self.impulse_stance {
            s[o..o + 6].iter_mut().for_each(|x| *x = 5.0);
        }
        s
    }

    fn evaluate(&self, x: &Trajectory, jac: bool) -> Evaluation {
        let n = self.n();
        let blocks: Vec<Evaluation> = (0..=n + 1)
            .into_par_iter()
            .map_init(
                || Data::new(&self.model),
                |d, b| {
                    if b <= n {
                        self.node_block(x, b, jac, d)
                    } else {
                        self.boundary_block(x, jac, d)
                    }
                },
            )
            .collect();
        let mut e = Evaluation::default();
        for b in blocks {
            let (r0, e0, i0) = (e.residual.len(), e.eq.len(), e.ineq.len());
            e.residual.extend(b.residual);
            e.residual_jac.append_shifted(&b.residual_jac, r0);
            e.eq.extend(b.eq);
            e.eq_jac.append_shifted(&b.eq_jac, e0);
            e.ineq.extend(b.ineq);
            e.ineq_jac.append_shifted(&b.ineq_jac, i0);
            e.nonneg.extend(b.nonneg);
            e.cones.extend(b.cones);
        }
        e
    }

    fn retract(&self, x: &Trajectory, dx: &[f64]) -> Trajectory {
        let (nv, nj) = (self.model.nv(), self.robot.num_joints());
        let mut t = x.clone();
        for (k, o) in self.nodes.iter().enumerate() {
            integrate_pos(&self.model, &mut t.q[k], &dx[o.dq..o.dq + nv], 1.0);
            for i in 0..nv {
                t.v[k][i] += dx[o.v + i];
            }
            if let Some(a) = o.a {
                for i in 0..nv {
                    t.a[k][i] += dx[a + i];
                }
            }
            if let Some(u) = o.u {
                for j in 0..nj {
                    t.u[k][j] += dx[u + j];
                }
            }
            if let Some(f) = o.f {
                for i in 0..o.nf {
                    t.f[k][i] += dx[f + i];
                }
            }
        }
        for i in 0..nv {
            t.v_plus[i] += dx[self.v_plus + i];
        }
        for i in 0..6 {
            t.impulse[i] += dx[self.impulse + i];
        }
        if let Some(o) = self.impulse_stance {
            for i in 0..6 {
                t.impulse_stance[i] += dx[o + i];
            }
        }
        self.project(t)
    }
}

/// Solves one half-stride; `progress` sees each SQP iteration.
pub fn solve_half_stride(
    problem: &HalfStrideProblem<'_>,
    warm: Option<(&Trajectory, f64)>,
    progress: impl FnMut(&crate::sqp::IterationLog),
) -> (Trajectory, SqpReport) {
    let mut progress = progress;
    if warm.is_none() && problem.formulation.dynamics() {
        // Homotopy: the kinematic problem (no dynamics rows) first, from the human
        // reference; its solution seeds the dynamic problem. Its iterations are logged
        // (and counted) with the dynamic ones.
        let mut kin_config = problem.config.clone();
        kin_config.cost.acceleration = kin_config.homotopy_acceleration;
        let mut kin = HalfStrideProblem::new(
            problem.robot,
            kin_config,
            Formulation::Kinematic,
            problem.target.clone(),
        );
        kin.posture = problem.posture;
        let (k, rep_k) = crate::sqp::solve(
            &kin,
            kin.initial_guess(None),
            &kin.config.sqp,
            &mut progress,
        );
        let x0 = problem.seed(k.q, k.v, Some(k.v_plus));
        let (x, mut rep) = crate::sqp::solve(problem, x0, &problem.config.sqp, &mut progress);
        rep.iterations += rep_k.iterations;
        rep.seconds += rep_k.seconds;
        rep.eval_seconds += rep_k.eval_seconds;
        rep.qp_seconds += rep_k.qp_seconds;
        rep.qp_setup_seconds += rep_k.qp_setup_seconds;
        rep.qp_solves += rep_k.qp_solves;
        rep.qp_iterations += rep_k.qp_iterations;
        rep.reason = format!(
            "kinematic stage: {} in {} it; dynamic: {}",
            rep_k.reason, rep_k.iterations, rep.reason
        );
        return (x, rep);
    }
    let x0 = problem.initial_guess(warm);
    crate::sqp::solve(problem, x0, &problem.config.sqp, progress)
}
