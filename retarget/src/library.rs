//! The gait library by continuation: the human step becomes the
//! reference of each half-stride problem, 3.6 m/s is solved first and each slower gait is
//! warm-started from its faster neighbour. Finished gaits are kept in a work folder, so an
//! interrupted run resumes without redoing them; the library file is written once, at the
//! end, atomically.
use crate::clip::{Clip, ClipError};
use crate::error::RetargetError;
use crate::reference::periodic_nodes;
use crate::sqp::{IterationLog, SqpReport};
use crate::stride::{detect_contacts, find_steps, ContactConfig, Contacts, StepCandidate};
use crate::trajopt::{
    dynamics_model, inverse_dynamics, kinematic_outputs, mirrored_shifted, quat_log,
    solve_half_stride, stance_clearance_at, swing_clearance_at, yaw_quat, FootGeometry,
    Formulation, HalfStrideProblem, HalfStrideTarget, TrajOptConfig, Trajectory, TORQUE_ROW_SCALE,
};
use chase_env::gait::{fit_gait, Gait, Nodes};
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
    let (t_single, t_flight) = (step.t_single, step.t_flight);
    let (ns, nf) = (config.single_support_intervals, config.flight_intervals);
    let mut times: Vec<f64> = (0..ns).map(|k| k as f64 * t_single / ns as f64).collect();
    times.extend((0..=nf).map(|k| t_single + k as f64 * t_flight / nf as f64));
    let human_length = nodes.q.last().expect("nodes")[0] - nodes.q[0][0];
    let scale = speed * (t_single + t_flight) / human_length;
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
        t_flight,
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
    let n = config.single_support_intervals + config.flight_intervals;
    let mut d = Data::new(m);
    d.qpos_mut().copy_from_slice(&robot.default_qpos);
    d.kinematics_com(m);
    let b = robot.foot_bodies[step.stance];
    let geo = FootGeometry::of(robot);
    HalfStrideTarget {
        speed,
        t_single: step.t_single,
        t_flight: step.t_flight,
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
    /// Friction cones and unilateral forces (N).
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
    /// Flight duration (s).
    pub t_flight: f64,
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
    let ns = rep.config.single_support_intervals;
    let dynamics = rep.formulation != Formulation::Kinematic;
    let mu = rep.config.friction;
    let mut viol = Violations::default();
    let upd = |x: &mut f64, v: f64| *x = x.max(v.abs());
    for k in 0..=n {
        let q = &nodes.q[k];
        if k < n {
            let h = nodes.t[k + 1] - nodes.t[k];
            for i in 0..nv {
                upd(
                    &mut viol.integration,
                    nodes.v[k + 1][i] - nodes.v[k][i] - h * nodes.a[k][i],
                );
            }
            let mut pred = q.clone();
            integrate_pos(&m, &mut pred, &nodes.v[k + 1], h);
            let mut res = vec![0.0; nv];
            differentiate_pos(&m, &mut res, 1.0, &pred, &nodes.q[k + 1]);
            res.iter().for_each(|r| upd(&mut viol.integration, *r));
            if dynamics {
                d.qpos_mut().copy_from_slice(q);
                d.qvel_mut().copy_from_slice(&nodes.v[k]);
                d.qacc_mut().copy_from_slice(&nodes.a[k]);
                d.inverse(&m);
                let mut f = d.qfrc_inverse().to_vec();
                for j in 0..nj {
                    f[robot.dof_adr[j]] -= nodes.u[k][j];
                }
                if k < ns {
                    let body = robot.foot_bodies[rep.stance];
                    let mut jacp = vec![0.0; 3 * nv];
                    let (p, r) = (
                        d.xpos()[3 * body..3 * body + 3].to_vec(),
                        d.xmat()[9 * body..9 * body + 9].to_vec(),
                    );
                    for (c, l) in geo.corners[rep.stance].iter().enumerate() {
                        let w: Vec<f64> = (0..3)
                            .map(|i| {
                                p[i] + r[3 * i] * l[0] + r[3 * i + 1] * l[1] + r[3 * i + 2] * l[2]
                            })
                            .collect();
                        d.jac(&m, [w[0], w[1], w[2]], body, Some(&mut jacp), None);
                        for j in 0..nv {
                            f[j] -= (0..3)
                                .map(|rr| jacp[rr * nv + j] * nodes.forces[k][3 * c + rr])
                                .sum::<f64>();
                        }
                    }
                }
                f.iter().for_each(|x| upd(&mut viol.dynamics, *x));
            }
            for j in 0..nj {
                viol.torque = viol
                    .torque
                    .max(nodes.u[k][j].abs() - robot.effort[j] * rep.config.effort_scale);
            }
            if k < ns {
                for c in 0..4 {
                    let fc = &nodes.forces[k][3 * c..3 * c + 3];
                    let tan = (fc[0] * fc[0] + fc[1] * fc[1]).sqrt();
                    viol.friction = viol.friction.max(tan - mu * fc[2]).max(-fc[2]);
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
        );
        if k <= ns {
            y[..6].iter().for_each(|v| upd(&mut viol.stance_foot, *v));
        }
        let clr = swing_clearance_at(&rep.config, k, n);
        if k < n {
            for c in 0..4 {
                viol.clearance = viol.clearance.max(geo.radius + clr - y[6 + c]);
            }
        }
        if k > ns {
            let clr = stance_clearance_at(&rep.config, k, n);
            for c in 0..4 {
                viol.clearance = viol.clearance.max(geo.radius + clr - y[10 + c]);
            }
        }
        viol.clearance = viol.clearance.max(rep.config.min_foot_separation - y[14]);
        for j in 0..nj {
            let [lo, hi] = robot.joint_range[j];
            let qj = q[robot.qpos_adr[j]];
            viol.joint = viol.joint.max(lo - qj).max(qj - hi);
            let vj = nodes.v[k][robot.dof_adr[j]];
            viol.velocity = viol.velocity.max(vj.abs() - robot.velocity_limit[j]);
        }
    }
    // Impact and periodicity.
    let qn = &nodes.q[n];
    let zero = vec![0.0; nv];
    inverse_dynamics(&m, &mut d, qn, &zero, &zero);
    let mut mfull = vec![0.0; nv * nv];
    d.full_m(&m, &mut mfull);
    let landing = robot.foot_bodies[1 - rep.stance];
    let mut jp = vec![0.0; 3 * nv];
    let mut jr = vec![0.0; 3 * nv];
    d.jac_body(&m, landing, Some(&mut jp), Some(&mut jr));
    if dynamics {
        for i in 0..nv {
            let mom: f64 = (0..nv)
                .map(|j| mfull[i * nv + j] * (rep.v_plus[j] - nodes.v[n][j]))
                .sum();
            let jl: f64 = (0..3)
                .map(|r| jp[r * nv + i] * rep.impulse[r] + jr[r * nv + i] * rep.impulse[3 + r])
                .sum();
            upd(&mut viol.impact, mom - jl);
        }
        let lam = &rep.impulse;
        viol.friction = viol
            .friction
            .max((lam[0] * lam[0] + lam[1] * lam[1]).sqrt() - mu * lam[2]);
    }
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
    let length = rep.speed * (rep.t_single + rep.t_flight);
    let target = mirrored_shifted(robot, qn, length);
    let mut res = vec![0.0; nv];
    differentiate_pos(&m, &mut res, 1.0, &nodes.q[0], &target);
    res.iter().for_each(|r| upd(&mut viol.periodicity, *r));
    let mut mv = vec![0.0; nv];
    robot.mirror.qvel(&rep.v_plus, &mut mv);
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
    let nodes = Nodes {
        t: problem.times(),
        q: traj.q.clone(),
        v: traj.v.clone(),
        a: traj.a.clone(),
        u: traj.u.clone(),
        forces: (0..n)
            .map(|k| {
                if k < ns {
                    traj.f[k].clone()
                } else {
                    vec![0.0; 12]
                }
            })
            .collect(),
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
        stance: target.stance,
        stance_pos: target.stance_pos,
        stance_yaw: target.stance_yaw,
        v_plus: traj.v_plus.clone(),
        impulse: traj.impulse.clone(),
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
    let gait = fit_gait(
        robot,
        nodes,
        ns,
        target.stance,
        degree,
        serde_json::to_value(&report).expect("report serializes"),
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
    /// Lowest sole-corner height of both feet in flight (m): > 0 is a real flight phase.
    pub flight_min_height: f64,
}

/// The report of an optimized gait, read back from its `Gait::report`.
pub fn optimized_report(gait: &Gait) -> Option<OptimizedReport> {
    serde_json::from_value(gait.report.clone()).ok()
}

/// Lowest sole-corner height of both feet over the flight nodes strictly between lift-off
/// and touchdown (m).
fn flight_clearance(g: &SolvedGait, rep: &OptimizedReport) -> f64 {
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
        step_time: rep.t_single + rep.t_flight,
        resumed,
        fit_error: g.gait.fit_error,
        flight_min_height: flight_clearance(g, &rep),
    }
}

/// File name of a finished gait in the work folder.
pub fn gait_file(work: &Path, speed: f64) -> std::path::PathBuf {
    work.join(format!("gait-{speed:.2}.json"))
}

/// Solves the gaits of `speeds` in order, each warm-started from the last converged one
/// (the first from the human reference), skipping those already in `work`. Returns the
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
    let mut out: Vec<(SolvedGait, GaitRow)> = vec![];
    let mut warm: Option<(Trajectory, f64)> = None;
    let source = serde_json::json!({
        "clip": clip.path, "frames": [step.start, step.end], "flight_start": step.flight_start,
        "human_speed": step.speed, "periodicity_score": step.score
    });
    for &speed in speeds {
        if !(speed > 0.0 && speed.is_finite()) {
            return Err(RetargetError::BadSpeed(speed));
        }
        let path = gait_file(work, speed);
        if let Some(mut done) = load_solved(&path) {
            // Re-fit the Bezier outputs from the stored nodes (cheap), so a resumed gait
            // always has the current fit.
            done.gait = fit_gait(
                robot,
                done.gait.nodes.clone(),
                config.single_support_intervals,
                done.target.stance,
                degree,
                done.gait.report.clone(),
            );
            let same = optimized_report(&done.gait)
                .is_some_and(|r| same_settings(&r, formulation, config, &source));
            let row = gait_row(&done, 0.0, true);
            // A finished feasible gait is kept; an infeasible one is solved again.
            if same && row.converged {
                on_gait(&row);
                warm = Some((done.trajectory.clone(), speed));
                out.push((done, row));
                continue;
            }
        }
        let target = if formulation == Formulation::Posture {
            posture_target(robot, step, speed, config)
        } else {
            target_from_step(robot, clip, step, speed, config)
        };
        let t = std::time::Instant::now();
        let (solved, _) = optimize_gait(
            robot,
            config,
            formulation,
            target,
            warm.as_ref().map(|(t, v)| (t, *v)),
            source.clone(),
            degree,
            |log| on_iter(speed, log),
        );
        let row = gait_row(&solved, t.elapsed().as_secs_f64(), false);
        let text = serde_json::to_string(&solved).map_err(|e| RetargetError::Format {
            path: path.clone(),
            message: e.to_string(),
        })?;
        chase_env::provenance::write_atomic(&path, text.as_bytes())
            .map_err(RetargetError::io(&path))?;
        on_gait(&row);
        if row.converged {
            warm = Some((solved.trajectory.clone(), speed));
        }
        out.push((solved, row));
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

/// The default human step of an optimized library: the most periodic running step of
/// `clip` (at least [`SEARCH_MIN_SPEED`]) within [`HUMAN_STEP_WINDOW`] of the fastest of
/// `speeds`; an error naming that speed when there is none.
pub fn human_step_for(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    speeds: &[f64],
) -> Result<StepCandidate, RetargetError> {
    let fastest = speeds.iter().cloned().fold(f64::MIN, f64::max);
    find_steps(robot, clip, contacts, SEARCH_MIN_SPEED)
        .into_iter()
        .filter(|s| (s.speed - fastest).abs() <= HUMAN_STEP_WINDOW)
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .ok_or(RetargetError::NoHumanStep {
            window: HUMAN_STEP_WINDOW,
            speed: fastest,
        })
}
