//! The gait library by continuation: the human step becomes the
//! reference of each half-stride problem, 3.6 m/s is solved first and each slower gait is
//! warm-started from its faster neighbour. Finished gaits are kept in a work folder, so an
//! interrupted run resumes without redoing them; the library file is written once, at the
//! end, atomically.
use crate::clip::{Clip, ClipError};
use crate::error::RetargetError;
use crate::reference::periodic_nodes;
use crate::sqp::{IterationLog, SqpReport};
use crate::stride::{
    detect_contacts, find_steps, find_steps_of, ContactConfig, Contacts, StepCandidate,
};
use crate::trajopt::{
    dynamics_model, inverse_dynamics, kinematic_outputs, mirrored_shifted, other_foot_target,
    quat_log, solve_half_stride, stance_clearance_at, swing_clearance_at, yaw_quat, FootGeometry,
    Formulation, GaitKind, HalfStrideProblem, HalfStrideTarget, TrajOptConfig, Trajectory,
    TORQUE_ROW_SCALE,
};
use chase_env::gait::{fit_gait_with, Gait, Nodes, SecondDomain};
use chase_env::Robot;
use mujoco_sys::{differentiate_pos, integrate_pos, Data};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The half-stride target of `step` at `speed`: the human step (heading frame, made
/// periodic) resampled on the optimizer's grid, its base x and forward velocity scaled to
/// the step length `speed (T_ss + T_fl)`, domain durations from the human.
pub fn target_from_step(
    robot: &Robot,
    clip: &Clip,
    step: &StepCandidate,
    speed: f64,
    config: &TrajOptConfig,
) -> HalfStrideTarget {
    let m = &robot.model;
    let nodes = periodic_nodes(robot, clip, step);
    let (t_single, t_second) = (step.t_single, step.t_flight + step.t_double);
    let (ns, nf) = (config.single_support_intervals, config.second_intervals());
    let mut times: Vec<f64> = (0..ns).map(|k| k as f64 * t_single / ns as f64).collect();
    times.extend((0..=nf).map(|k| t_single + k as f64 * t_second / nf as f64));
    let human_length = nodes.q.last().expect("nodes")[0] - nodes.q[0][0];
    let scale = speed * (t_single + t_second) / human_length;
    let nv = m.nv();
    let last = nodes.q.len() - 1;
    let (mut ref_q, mut ref_v) = (vec![], vec![]);
    for &t in &times {
        let f = (t * clip.fps).clamp(0.0, last as f64);
        let lo = (f.floor() as usize).min(last);
        let hi = (lo + 1).min(last);
        let w = f - lo as f64;
        let mut dq = vec![0.0; nv];
        differentiate_pos(m, &mut dq, 1.0, &nodes.q[lo], &nodes.q[hi]);
        let mut q = nodes.q[lo].clone();
        integrate_pos(m, &mut q, &dq, w);
        let mut v: Vec<f64> = (0..nv)
            .map(|i| (1.0 - w) * nodes.v[lo][i] + w * nodes.v[hi][i])
            .collect();
        q[0] *= scale;
        v[0] *= scale;
        ref_q.push(q);
        ref_v.push(v);
    }
    // The stance foot where the human put it, flat on the ground.
    let mut d = Data::new(m);
    d.qpos_mut().copy_from_slice(&ref_q[0]);
    d.kinematics_com(m);
    let b = robot.foot_bodies[step.stance];
    let yaw = chase_env::spatial::yaw_of(&d.xquat()[4 * b..4 * b + 4]);
    let geo = FootGeometry::of(robot);
    HalfStrideTarget {
        speed,
        t_single,
        t_flight: step.t_flight,
        t_double: step.t_double,
        stance: step.stance,
        ref_q,
        ref_v,
        stance_pos: [d.xpos()[3 * b], d.xpos()[3 * b + 1], geo.z_flat],
        stance_yaw: yaw,
    }
}

/// The target without human data (posture formulation): the human step's durations and
/// stance foot only, the stance foot placed under the hip of the default pose, yaw 0; the
/// reference the cost tracks is the default pose moving at `speed` (see the problem).
pub fn posture_target(
    robot: &Robot,
    step: &StepCandidate,
    speed: f64,
    config: &TrajOptConfig,
) -> HalfStrideTarget {
    let m = &robot.model;
    let n = config.intervals();
    let mut d = Data::new(m);
    d.qpos_mut().copy_from_slice(&robot.default_qpos);
    d.kinematics_com(m);
    let b = robot.foot_bodies[step.stance];
    let geo = FootGeometry::of(robot);
    HalfStrideTarget {
        speed,
        t_single: step.t_single,
        t_flight: step.t_flight,
        t_double: step.t_double,
        stance: step.stance,
        ref_q: vec![robot.default_qpos.clone(); n + 1],
        ref_v: vec![vec![0.0; m.nv()]; n + 1],
        stance_pos: [d.xpos()[3 * b], d.xpos()[3 * b + 1], geo.z_flat],
        stance_yaw: 0.0,
    }
}

/// The largest violation of each kind, recomputed from stored nodes.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Violations {
    /// Inverse dynamics `mj_inverse - B u - J_c' f` (N m).
    pub dynamics: f64,
    /// Semi-implicit Euler (rad, m and rad/s, m/s).
    pub integration: f64,
    /// Stance foot position and orientation (m, rad).
    pub stance_foot: f64,
    /// Impact momentum (N s) and landing-foot velocity (m/s, rad/s).
    pub impact: f64,
    /// Mirrored periodicity (rad, m, rad/s, m/s).
    pub periodicity: f64,
    /// Friction cones, unilateral forces and (walking) each foot's least normal force in
    /// double support (N).
    pub friction: f64,
    /// Torque limits (N m).
    pub torque: f64,
    /// Joint position limits (rad).
    pub joint: f64,
    /// Joint velocity limits (rad/s).
    pub velocity: f64,
    /// Ground clearance and foot separation (m).
    pub clearance: f64,
}

impl Violations {
    /// Largest scaled equality violation (dynamics rows divided by their row scale).
    pub fn max_equality_scaled(&self) -> f64 {
        (self.dynamics / TORQUE_ROW_SCALE)
            .max(self.integration)
            .max(self.stance_foot)
            .max(self.impact)
            .max(self.periodicity)
    }

    /// Largest inequality violation.
    pub fn max_inequality(&self) -> f64 {
        self.friction
            .max(self.torque)
            .max(self.joint)
            .max(self.velocity)
            .max(self.clearance)
    }
}

/// What an optimized gait's report keeps for the checker.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OptimizedReport {
    /// Which problem.
    pub formulation: Formulation,
    /// Problem settings.
    pub config: TrajOptConfig,
    /// Speed, durations, stance and stance-foot placement (the reference is dropped).
    pub speed: f64,
    /// Single-support duration (s).
    pub t_single: f64,
    /// Flight duration (s); 0 walking.
    pub t_flight: f64,
    /// Double-support duration (s); 0 running (and in files from before walking gaits).
    #[serde(default)]
    pub t_double: f64,
    /// Stance foot.
    pub stance: usize,
    /// Stance-foot body position.
    pub stance_pos: [f64; 3],
    /// Stance-foot yaw.
    pub stance_yaw: f64,
    /// Post-impact velocity.
    pub v_plus: Vec<f64>,
    /// Landing impulse wrench.
    pub impulse: Vec<f64>,
    /// Walking: the stance foot's impulse wrench at the impact (empty running).
    #[serde(default)]
    pub impulse_stance: Vec<f64>,
    /// Solver outcome (its per-iteration log dropped to keep files small).
    pub sqp: SqpReport,
    /// Independent check at the time of writing.
    pub violations: Violations,
    /// RMS joint difference from the human reference (rad).
    pub rms_joint_vs_human: f64,
    /// RMS pelvis position difference from the (scaled) human reference (m).
    pub rms_pelvis_vs_human: f64,
    /// Source step.
    pub source: serde_json::Value,
}

/// Re-verifies a gait from its stored nodes and report, by a path independent of the
/// solver's residual code: `mj_inverse` per node on a contact-free copy of the model,
/// Jacobians from `mj_jac`, and the constraint definitions written out again here.
pub fn verify(robot: &Robot, nodes: &Nodes, rep: &OptimizedReport) -> Violations {
    let m = dynamics_model(robot);
    let mut d = Data::new(&m);
    let geo = FootGeometry::of(robot);
    let (nv, nj) = (m.nv(), robot.num_joints());
    let n = nodes.q.len() - 1;
    let cfg = &rep.config;
    let ns = cfg.single_support_intervals;
    let walking = cfg.gait == GaitKind::Walking;
    // The other foot's impact: at the end running, at the end of single support walking.
    let ni = if walking { ns } else { n };
    let dynamics = rep.formulation != Formulation::Kinematic;
    let mu = cfg.friction;
    let length = rep.speed * (rep.t_single + rep.t_flight + rep.t_double);
    let other = other_foot_target(&rep.stance_pos, rep.stance_yaw, length);
    let mut viol = Violations::default();
    let upd = |x: &mut f64, v: f64| *x = x.max(v.abs());
    for k in 0..=n {
        let q = &nodes.q[k];
        // The velocity interval k starts from: v+ after the walking impact.
        let vk = if walking && k == ns {
            &rep.v_plus
        } else {
            &nodes.v[k]
        };
        if k < n {
            let h = nodes.t[k + 1] - nodes.t[k];
            for i in 0..nv {
                upd(
                    &mut viol.integration,
                    nodes.v[k + 1][i] - vk[i] - h * nodes.a[k][i],
                );
            }
            let mut pred = q.clone();
            integrate_pos(&m, &mut pred, &nodes.v[k + 1], h);
            let mut res = vec![0.0; nv];
            differentiate_pos(&m, &mut res, 1.0, &pred, &nodes.q[k + 1]);
            res.iter().for_each(|r| upd(&mut viol.integration, *r));
            let (stance_down, other_down) = cfg.feet_in_contact(k);
            let feet: Vec<usize> = [(stance_down, rep.stance), (other_down, 1 - rep.stance)]
                .iter()
                .filter(|(down, _)| *down)
                .map(|(_, f)| *f)
                .collect();
            if dynamics {
                d.qpos_mut().copy_from_slice(q);
                d.qvel_mut().copy_from_slice(vk);
                d.qacc_mut().copy_from_slice(&nodes.a[k]);
                d.inverse(&m);
                let mut f = d.qfrc_inverse().to_vec();
                for j in 0..nj {
                    f[robot.dof_adr[j]] -= nodes.u[k][j];
                }
                let mut jacp = vec![0.0; 3 * nv];
                for (fi, &foot) in feet.iter().enumerate() {
                    let body = robot.foot_bodies[foot];
                    let (p, r) = (
                        d.xpos()[3 * body..3 * body + 3].to_vec(),
                        d.xmat()[9 * body..9 * body + 9].to_vec(),
                    );
                    for (c, l) in geo.corners[foot].iter().enumerate() {
                        let w: Vec<f64> = (0..3)
                            .map(|i| {
                                p[i] + r[3 * i] * l[0] + r[3 * i + 1] * l[1] + r[3 * i + 2] * l[2]
                            })
                            .collect();
                        d.jac(&m, [w[0], w[1], w[2]], body, Some(&mut jacp), None);
                        let f0 = 12 * fi + 3 * c;
                        for j in 0..nv {
                            f[j] -= (0..3)
                                .map(|rr| jacp[rr * nv + j] * nodes.forces[k][f0 + rr])
                                .sum::<f64>();
                        }
                    }
                }
                f.iter().for_each(|x| upd(&mut viol.dynamics, *x));
            }
            for j in 0..nj {
                viol.torque = viol
                    .torque
                    .max(nodes.u[k][j].abs() - robot.effort[j] * cfg.effort_scale);
            }
            for c in 0..4 * feet.len() {
                let fc = &nodes.forces[k][3 * c..3 * c + 3];
                let tan = (fc[0] * fc[0] + fc[1] * fc[1]).sqrt();
                viol.friction = viol.friction.max(tan - mu * fc[2]).max(-fc[2]);
            }
            if feet.len() == 2 {
                for fi in 0..2 {
                    let fz: f64 = (0..4).map(|c| nodes.forces[k][12 * fi + 3 * c + 2]).sum();
                    viol.friction = viol.friction.max(cfg.double_support_min_force - fz);
                }
            }
        }
        let y = kinematic_outputs(
            robot,
            &m,
            &mut d,
            &geo,
            q,
            rep.stance,
            &rep.stance_pos,
            rep.stance_yaw,
            other,
        );
        if cfg.stance_fixed_at(k) {
            y[..6].iter().for_each(|v| upd(&mut viol.stance_foot, *v));
        }
        if cfg.other_fixed_at(k) {
            y[15..21]
                .iter()
                .for_each(|v| upd(&mut viol.stance_foot, *v));
        }
        let clr = swing_clearance_at(cfg, k, n);
        if k < n && !(walking && k >= ns) {
            for c in 0..4 {
                viol.clearance = viol.clearance.max(geo.radius + clr - y[6 + c]);
            }
        }
        if !walking && k > ns {
            let clr = stance_clearance_at(cfg, k, n);
            for c in 0..4 {
                viol.clearance = viol.clearance.max(geo.radius + clr - y[10 + c]);
            }
        }
        viol.clearance = viol.clearance.max(cfg.min_foot_separation - y[14]);
        for j in 0..nj {
            let [lo, hi] = robot.joint_range[j];
            let qj = q[robot.qpos_adr[j]];
            viol.joint = viol.joint.max(lo - qj).max(qj - hi);
            let vj = nodes.v[k][robot.dof_adr[j]];
            viol.velocity = viol.velocity.max(vj.abs() - robot.velocity_limit[j]);
        }
    }
    // The impact at node ni: M(q)(v+ - v_ni) = J_L' Lambda [+ J_S' Lambda_S], J_L v+ = 0
    // [and J_S v+ = 0 walking].
    let qi = &nodes.q[ni];
    let zero = vec![0.0; nv];
    inverse_dynamics(&m, &mut d, qi, &zero, &zero);
    let mut mfull = vec![0.0; nv * nv];
    d.full_m(&m, &mut mfull);
    let jac_of = |d: &Data, body: usize| {
        let mut jp = vec![0.0; 3 * nv];
        let mut jr = vec![0.0; 3 * nv];
        d.jac_body(&m, body, Some(&mut jp), Some(&mut jr));
        (jp, jr)
    };
    let mut wrenches = vec![(jac_of(&d, robot.foot_bodies[1 - rep.stance]), &rep.impulse)];
    if walking {
        wrenches.push((
            jac_of(&d, robot.foot_bodies[rep.stance]),
            &rep.impulse_stance,
        ));
    }
    if dynamics {
        for i in 0..nv {
            let mom: f64 = (0..nv)
                .map(|j| mfull[i * nv + j] * (rep.v_plus[j] - nodes.v[ni][j]))
                .sum();
            let jl: f64 = wrenches
                .iter()
                .map(|((jp, jr), lam)| {
                    (0..3)
                        .map(|r| jp[r * nv + i] * lam[r] + jr[r * nv + i] * lam[3 + r])
                        .sum::<f64>()
                })
                .sum();
            upd(&mut viol.impact, mom - jl);
        }
        for (_, lam) in &wrenches {
            viol.friction = viol
                .friction
                .max((lam[0] * lam[0] + lam[1] * lam[1]).sqrt() - mu * lam[2]);
        }
    }
    for ((jp, jr), _) in &wrenches {
        for r in 0..3 {
            upd(
                &mut viol.impact,
                (0..nv).map(|j| jp[r * nv + j] * rep.v_plus[j]).sum::<f64>(),
            );
            upd(
                &mut viol.impact,
                (0..nv).map(|j| jr[r * nv + j] * rep.v_plus[j]).sum::<f64>(),
            );
        }
    }
    // Periodicity: q_0 = Mirror(q_N) - L e_x, v_0 = Mirror(v_end) (v+ running, v_N
    // walking).
    let target = mirrored_shifted(robot, &nodes.q[n], length);
    let mut res = vec![0.0; nv];
    differentiate_pos(&m, &mut res, 1.0, &nodes.q[0], &target);
    res.iter().for_each(|r| upd(&mut viol.periodicity, *r));
    let v_end = if walking { &nodes.v[n] } else { &rep.v_plus };
    let mut mv = vec![0.0; nv];
    robot.mirror.qvel(v_end, &mut mv);
    for i in 0..nv {
        upd(&mut viol.periodicity, nodes.v[0][i] - mv[i]);
    }
    let _ = (quat_log, yaw_quat);
    for x in [
        &mut viol.friction,
        &mut viol.torque,
        &mut viol.joint,
        &mut viol.velocity,
        &mut viol.clearance,
    ] {
        *x = x.max(0.0);
    }
    viol
}

/// One optimized gait: the trajectory (for warm starts) and the fitted gait.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolvedGait {
    /// The decision variables.
    pub trajectory: Trajectory,
    /// The reference it tracked.
    pub target: HalfStrideTarget,
    /// The Bezier-fitted gait with its report.
    pub gait: Gait,
}

/// Solves the half-stride for `target` and fits its Bezier gait.
#[allow(clippy::too_many_arguments)]
pub fn optimize_gait(
    robot: &Robot,
    config: &TrajOptConfig,
    formulation: Formulation,
    target: HalfStrideTarget,
    warm: Option<(&Trajectory, f64)>,
    source: serde_json::Value,
    degree: usize,
    progress: impl FnMut(&IterationLog),
) -> (SolvedGait, SqpReport) {
    let problem = HalfStrideProblem::new(robot, config.clone(), formulation, target.clone());
    let (traj, rep) = solve_half_stride(&problem, warm, progress);
    let n = problem.n();
    let ns = config.single_support_intervals;
    // Per interval: the stance foot's 4 corners, then (walking) the other foot's, zeros
    // where a foot is in the air.
    let width = match config.gait {
        GaitKind::Running => 12,
        GaitKind::Walking => 24,
    };
    let mut forces = traj.f.clone();
    forces.resize(n, vec![]);
    for f in &mut forces {
        f.resize(width, 0.0);
    }
    let nodes = Nodes {
        t: problem.times(),
        q: traj.q.clone(),
        v: traj.v.clone(),
        a: traj.a.clone(),
        u: traj.u.clone(),
        forces,
    };
    let nv = robot.model.nv();
    let (mut sj, mut sp) = (0.0, 0.0);
    for k in 0..=n {
        let mut e = vec![0.0; nv];
        differentiate_pos(&robot.model, &mut e, 1.0, &target.ref_q[k], &traj.q[k]);
        sj += e[6..].iter().map(|x| x * x).sum::<f64>() / (nv - 6) as f64;
        sp += e[..3].iter().map(|x| x * x).sum::<f64>();
    }
    let mut report = OptimizedReport {
        formulation,
        config: config.clone(),
        speed: target.speed,
        t_single: target.t_single,
        t_flight: target.t_flight,
        t_double: target.t_double,
        stance: target.stance,
        stance_pos: target.stance_pos,
        stance_yaw: target.stance_yaw,
        v_plus: traj.v_plus.clone(),
        impulse: traj.impulse.clone(),
        impulse_stance: traj.impulse_stance.clone(),
        sqp: SqpReport {
            log: vec![],
            ..rep.clone()
        },
        violations: Violations::default(),
        rms_joint_vs_human: (sj / (n + 1) as f64).sqrt(),
        rms_pelvis_vs_human: (sp / (n + 1) as f64).sqrt(),
        source,
    };
    report.violations = verify(robot, &nodes, &report);
    let gait = fit_gait_with(
        robot,
        nodes,
        ns,
        target.stance,
        degree,
        serde_json::to_value(&report).expect("report serializes"),
        second_domain(config.gait, &traj.v_plus),
    );
    (
        SolvedGait {
            trajectory: traj,
            target,
            gait,
        },
        rep,
    )
}

/// The second domain of a gait of `kind` whose impact ends in `v_plus`.
pub fn second_domain(kind: GaitKind, v_plus: &[f64]) -> SecondDomain {
    match kind {
        GaitKind::Running => SecondDomain::flight(),
        GaitKind::Walking => SecondDomain::double_support(v_plus.to_vec()),
    }
}

/// Reads a finished gait from the work folder, if it is there and whole.
pub fn load_solved(path: &Path) -> Option<SolvedGait> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// One line of the library table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GaitRow {
    /// Desired speed (m/s).
    pub speed: f64,
    /// Feasible: every constraint within 1e-6 by the independent check (this decides
    /// whether the gait enters the library).
    pub converged: bool,
    /// The SQP also stopped on its optimality test (else on its iteration limit).
    pub optimal: bool,
    /// SQP iterations.
    pub iterations: usize,
    /// Wall time (s); 0 when resumed from the work folder.
    pub seconds: f64,
    /// Independent check.
    pub violations: Violations,
    /// RMS joint difference from the human (rad).
    pub rms_joint: f64,
    /// RMS pelvis difference from the scaled human (m).
    pub rms_pelvis: f64,
    /// Peak |torque| (N m).
    pub peak_torque: f64,
    /// Step length (m).
    pub step_length: f64,
    /// Step duration (s).
    pub step_time: f64,
    /// Whether it came from the work folder.
    pub resumed: bool,
    /// Largest Bezier fit error over the outputs (m, rad).
    pub fit_error: (f64, f64),
    /// Running: lowest sole-corner height of both feet in flight (m): > 0 is a real
    /// flight phase. Walking: NaN (no flight).
    pub flight_min_height: f64,
    /// Walking: the smaller foot's total normal force, least over the double-support
    /// intervals (N): > 0 is real double support. Running: NaN.
    #[serde(default = "nan")]
    pub double_support_min_force: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// The least, over the double-support intervals, of the smaller of the two feet's total
/// normal forces (N); NaN for a running gait.
fn double_support_force(g: &SolvedGait, rep: &OptimizedReport) -> f64 {
    if rep.config.gait != GaitKind::Walking {
        return f64::NAN;
    }
    let ns = rep.config.single_support_intervals;
    g.gait.nodes.forces[ns..]
        .iter()
        .map(|f| {
            let total = |foot: usize| (0..4).map(|c| f[12 * foot + 3 * c + 2]).sum::<f64>();
            total(0).min(total(1))
        })
        .fold(f64::INFINITY, f64::min)
}

/// The report of an optimized gait, read back from its `Gait::report`.
pub fn optimized_report(gait: &Gait) -> Option<OptimizedReport> {
    serde_json::from_value(gait.report.clone()).ok()
}

/// Lowest sole-corner height of both feet over the flight nodes strictly between lift-off
/// and touchdown (m).
fn flight_clearance(g: &SolvedGait, rep: &OptimizedReport) -> f64 {
    if rep.config.gait != GaitKind::Running {
        return f64::NAN;
    }
    let robot = match Robot::load_default() {
        Ok(r) => r,
        Err(_) => return f64::NAN,
    };
    let m = &robot.model;
    let geo = FootGeometry::of(&robot);
    let mut d = Data::new(m);
    let ns = rep.config.single_support_intervals;
    let n = g.gait.nodes.q.len() - 1;
    let mut low = f64::INFINITY;
    for q in &g.gait.nodes.q[ns + 1..n] {
        d.qpos_mut().copy_from_slice(q);
        d.kinematics_com(m);
        for f in 0..2 {
            let b = robot.foot_bodies[f];
            for c in &geo.corners[f] {
                let r = &d.xmat()[9 * b..9 * b + 9];
                let z = d.xpos()[3 * b + 2] + r[6] * c[0] + r[7] * c[1] + r[8] * c[2] - geo.radius;
                low = low.min(z);
            }
        }
    }
    low
}

/// The table row of a solved gait.
pub fn gait_row(g: &SolvedGait, seconds: f64, resumed: bool) -> GaitRow {
    let rep = optimized_report(&g.gait).expect("optimized gait report");
    let peak = g
        .trajectory
        .u
        .iter()
        .flatten()
        .fold(0.0f64, |m, u| m.max(u.abs()));
    GaitRow {
        speed: rep.speed,
        converged: rep.violations.max_equality_scaled() <= 1e-6
            && rep.violations.max_inequality() <= 1e-6,
        optimal: rep.sqp.converged,
        iterations: rep.sqp.iterations,
        seconds,
        violations: rep.violations.clone(),
        rms_joint: rep.rms_joint_vs_human,
        rms_pelvis: rep.rms_pelvis_vs_human,
        peak_torque: peak,
        step_length: g.target.step_length(),
        step_time: rep.t_single + rep.t_flight + rep.t_double,
        resumed,
        fit_error: g.gait.fit_error,
        flight_min_height: flight_clearance(g, &rep),
        double_support_min_force: double_support_force(g, &rep),
    }
}

/// File name of a finished gait in the work folder.
pub fn gait_file(work: &Path, speed: f64) -> std::path::PathBuf {
    work.join(format!("gait-{speed:.2}.json"))
}

/// Solves the gaits of `speeds` in order, each warm-started from the converged gait
/// nearest in speed solved so far (the first from the human reference), skipping those
/// already in `work`; so `0.6,0.8,1.0,0.4,0.2,0.0` continues up from 0.6 and then down from
/// it. Speeds must be > 0 for running and >= 0 for walking (0: stepping in place). Returns the
/// solved gaits (converged or not) with their table rows. `on_iter(speed, log)` sees each
/// SQP iteration; `on_gait(row)` each finished gait.
#[allow(clippy::too_many_arguments)]
pub fn continuation(
    robot: &Robot,
    clip: &Clip,
    step: &StepCandidate,
    speeds: &[f64],
    config: &TrajOptConfig,
    formulation: Formulation,
    degree: usize,
    work: &Path,
    mut on_iter: impl FnMut(f64, &IterationLog),
    mut on_gait: impl FnMut(&GaitRow),
) -> Result<Vec<(SolvedGait, GaitRow)>, RetargetError> {
    std::fs::create_dir_all(work).map_err(RetargetError::io(work))?;
    if step.kind != config.gait {
        return Err(RetargetError::GaitKindMismatch {
            step: format!("{:?}", step.kind).to_lowercase(),
            problem: format!("{:?}", config.gait).to_lowercase(),
        });
    }
    let mut out: Vec<(SolvedGait, GaitRow)> = vec![];
    // Converged gaits so far, for warm starts from the nearest.
    let mut solved: Vec<(Trajectory, f64)> = vec![];
    let nearest = |solved: &[(Trajectory, f64)], speed: f64| -> Option<(Trajectory, f64)> {
        solved
            .iter()
            .min_by(|a, b| (a.1 - speed).abs().total_cmp(&(b.1 - speed).abs()))
            .cloned()
    };
    let mut source = serde_json::json!({
        "clip": clip.path, "frames": [step.start, step.end], "flight_start": step.flight_start,
        "human_speed": step.speed, "periodicity_score": step.score
    });
    // (Running sources keep their old shape, so older work folders still resume.)
    if step.kind == GaitKind::Walking {
        source["gait"] = serde_json::json!(step.kind);
    }
    let slowest = match config.gait {
        GaitKind::Running => f64::MIN_POSITIVE,
        GaitKind::Walking => 0.0,
    };
    for &speed in speeds {
        if !(speed >= slowest && speed.is_finite()) {
            return Err(RetargetError::BadSpeed(speed));
        }
        let path = gait_file(work, speed);
        if let Some(mut done) = load_solved(&path) {
            // Re-fit the Bezier outputs from the stored nodes (cheap), so a resumed gait
            // always has the current fit.
            done.gait = fit_gait_with(
                robot,
                done.gait.nodes.clone(),
                config.single_support_intervals,
                done.target.stance,
                degree,
                done.gait.report.clone(),
                second_domain(config.gait, &done.trajectory.v_plus),
            );
            let same = optimized_report(&done.gait)
                .is_some_and(|r| same_settings(&r, formulation, config, &source));
            let row = gait_row(&done, 0.0, true);
            // A finished feasible gait is kept; an infeasible one is solved again.
            if same && row.converged {
                on_gait(&row);
                solved.push((done.trajectory.clone(), speed));
                out.push((done, row));
                continue;
            }
        }
        let warm = nearest(&solved, speed);
        let target = if formulation == Formulation::Posture {
            posture_target(robot, step, speed, config)
        } else {
            target_from_step(robot, clip, step, speed, config)
        };
        let t = std::time::Instant::now();
        let (result, _) = optimize_gait(
            robot,
            config,
            formulation,
            target,
            warm.as_ref().map(|(t, v)| (t, *v)),
            source.clone(),
            degree,
            |log| on_iter(speed, log),
        );
        let row = gait_row(&result, t.elapsed().as_secs_f64(), false);
        let text = serde_json::to_string(&result).map_err(|e| RetargetError::Format {
            path: path.clone(),
            message: e.to_string(),
        })?;
        chase_env::provenance::write_atomic(&path, text.as_bytes())
            .map_err(RetargetError::io(&path))?;
        on_gait(&row);
        if row.converged {
            solved.push((result.trajectory.clone(), speed));
        }
        out.push((result, row));
    }
    Ok(out)
}

/// Whether a gait solved with `rep` was posed as `formulation` with `config` on the human
/// step `source` (clip, frames): every setting that shapes the gait (the SQP's iteration
/// limit aside), so a resume re-solves a gait of other settings instead of keeping it.
pub fn same_settings(
    rep: &OptimizedReport,
    formulation: Formulation,
    config: &TrajOptConfig,
    source: &serde_json::Value,
) -> bool {
    let mut stored = rep.config.clone();
    stored.sqp.max_iter = config.sqp.max_iter;
    // The clip by its file name (the folder it was read from may be spelled otherwise).
    let step = |s: &serde_json::Value| {
        let mut s = s.clone();
        if let Some(c) = s.get_mut("clip") {
            let name = c
                .as_str()
                .and_then(|p| std::path::Path::new(p).file_name())
                .map(|n| n.to_string_lossy().into_owned());
            *c = serde_json::json!(name);
        }
        s
    };
    rep.formulation == formulation
        && serde_json::to_value(&stored).ok() == serde_json::to_value(config).ok()
        && step(&rep.source) == step(source)
}

/// Assembles the library from the converged gaits only; an error (and no library) when
/// none converged. Gaits that did not converge are named in the error or, when others did,
/// left out (the caller prints them from the rows).
pub fn assemble(
    robot: &Robot,
    formulation: Formulation,
    solved: Vec<(SolvedGait, GaitRow)>,
    provenance: serde_json::Value,
) -> Result<chase_env::gait::GaitLibrary, RetargetError> {
    let failed: Vec<String> = solved
        .iter()
        .filter(|(_, r)| !r.converged)
        .map(|(_, r)| format!("{:.2}", r.speed))
        .collect();
    let gaits: Vec<Gait> = solved
        .into_iter()
        .filter(|(_, r)| r.converged)
        .map(|(s, _)| s.gait)
        .collect();
    if gaits.is_empty() {
        return Err(RetargetError::NoGaitConverged(failed.join(", ")));
    }
    Ok(chase_env::gait::GaitLibrary::new(
        formulation.reference_type(),
        robot,
        gaits,
        provenance,
    ))
}

/// Slowest human step the library searches consider (m/s).
pub const SEARCH_MIN_SPEED: f64 = 0.5;

/// Slowest human walking step the walking library's search considers (m/s).
pub const WALKING_SEARCH_MIN_SPEED: f64 = 0.3;

/// The clips the kinematic-retarget library draws its steps from.
pub const KINEMATIC_CLIPS: [&str; 2] = ["sprint1_subject2.csv", "run1_subject2.csv"];

/// How far from the fastest speed of an optimized library its default human step may be
/// (m/s).
pub const HUMAN_STEP_WINDOW: f64 = 0.15;

/// Loads each clip of `names` from `dir` and finds its running steps (at least
/// [`SEARCH_MIN_SPEED`], default contact detection), best score first.
pub fn step_pool(
    robot: &Robot,
    dir: &Path,
    names: &[&str],
) -> Result<Vec<(Clip, Vec<StepCandidate>)>, ClipError> {
    let mut pool = vec![];
    for name in names {
        let c = Clip::load(&dir.join(name), robot)?;
        let contacts = detect_contacts(robot, &c, ContactConfig::default());
        let steps = find_steps(robot, &c, &contacts, SEARCH_MIN_SPEED);
        pool.push((c, steps));
    }
    Ok(pool)
}

/// The most periodic step of `pool` (lowest score; the first of equals, in pool order)
/// whose speed is within `tolerance` of `speed`, with its clip.
pub fn pooled_step_near(
    pool: &[(Clip, Vec<StepCandidate>)],
    speed: f64,
    tolerance: f64,
) -> Option<(&Clip, &StepCandidate)> {
    pool.iter()
        .flat_map(|(c, steps)| steps.iter().map(move |s| (c, s)))
        .filter(|(_, s)| (s.speed - speed).abs() <= tolerance)
        .min_by(|a, b| a.1.score.total_cmp(&b.1.score))
}

/// The default human step of an optimized library: the most periodic step of `kind` in
/// `clip` (at least [`SEARCH_MIN_SPEED`] running, [`WALKING_SEARCH_MIN_SPEED`] walking)
/// within [`HUMAN_STEP_WINDOW`] of the first of `speeds` (where the continuation starts:
/// the fastest, 3.6 m/s, for the running library); an error naming that speed when there
/// is none.
pub fn human_step_for(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    speeds: &[f64],
    kind: GaitKind,
) -> Result<StepCandidate, RetargetError> {
    let first = speeds.first().copied().unwrap_or(f64::NAN);
    let min_speed = match kind {
        GaitKind::Running => SEARCH_MIN_SPEED,
        GaitKind::Walking => WALKING_SEARCH_MIN_SPEED,
    };
    find_steps_of(robot, clip, contacts, min_speed, kind)
        .into_iter()
        .filter(|s| (s.speed - first).abs() <= HUMAN_STEP_WINDOW)
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .ok_or(RetargetError::NoHumanStep {
            window: HUMAN_STEP_WINDOW,
            speed: first,
        })
}
