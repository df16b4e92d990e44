//! A trust-region Sl1QP solver (Fletcher's elastic SQP) for nonlinear least-squares
//! programs on a manifold, with clarabel QP/SOCP subproblems.
//!
//! The program is
//!
//! ```text
//! min_x  1/2 ||r(x)||^2
//! s.t.   c(x) = 0                    (nonlinear equalities, elastic)
//!        g(x) <= 0                   (nonlinear inequalities, elastic)
//!        l_i + a_i . dx >= 0         (rows linear in the step, exact)
//!        (s_0, s_1, s_2) in SOC      (rows linear in the step, exact)
//! ```
//!
//! where `x` lives on a manifold and a step `dx` is a tangent vector applied by
//! [`Problem::retract`]. Each iteration solves, in the scaled step `d` (`dx = D d`, `D` the
//! problem's variable scales),
//!
//! ```text
//! min_d  1/2 ||r + J_r D d||^2 + (mu/2) ||d||^2 + rho (1'p + 1'm + 1't)
//! s.t.   c + J_c D d = m - p,   g + J_g D d <= t,   p, m, t >= 0,   |d|_inf <= Delta,
//!        the exact linear and cone rows,
//! ```
//!
//! a Gauss-Newton model of the exact L1 merit `phi(x) = 1/2 ||r||^2 + rho (||c||_1 +
//! ||g^+||_1)`: the subproblem is always feasible (the slacks absorb any linearized
//! equality), so infeasible starts are fine. A step is taken when the actual merit
//! reduction is at least `accept_ratio` of the model's; the trust radius `Delta` grows after
//! good steps that reach it and shrinks after rejected ones. If the iterates stall with the
//! constraints still violated, `rho` grows.
use crate::curvature::ConstraintCurvature;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Sparse matrix triplets (row, column, value); duplicates are summed.
#[derive(Debug, Clone, Default)]
pub struct Triplets {
    /// Row indices.
    pub rows: Vec<usize>,
    /// Column indices.
    pub cols: Vec<usize>,
    /// Values.
    pub vals: Vec<f64>,
}

impl Triplets {
    /// Adds one entry (zeros are skipped).
    pub fn push(&mut self, r: usize, c: usize, v: f64) {
        if v != 0.0 {
            self.rows.push(r);
            self.cols.push(c);
            self.vals.push(v);
        }
    }

    /// Appends `other` with its rows shifted by `row0`.
    pub fn append_shifted(&mut self, other: &Triplets, row0: usize) {
        self.rows.extend(other.rows.iter().map(|r| r + row0));
        self.cols.extend_from_slice(&other.cols);
        self.vals.extend_from_slice(&other.vals);
    }

    /// `y += J x` for a matrix with these entries.
    pub fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for ((&r, &c), &v) in self.rows.iter().zip(&self.cols).zip(&self.vals) {
            y[r] += v * x[c];
        }
    }
}

/// A row linear in the step: `value + sum coef_j dx_j`.
#[derive(Debug, Clone, Default)]
pub struct LinearRow {
    /// Value at the current point.
    pub value: f64,
    /// (tangent index, coefficient) pairs.
    pub coefs: Vec<(usize, f64)>,
}

impl LinearRow {
    /// The row's value after the step `dx`.
    pub fn at(&self, dx: &[f64]) -> f64 {
        self.value + self.coefs.iter().map(|&(j, a)| a * dx[j]).sum::<f64>()
    }
}

/// Everything the solver needs at one point. Jacobians are with respect to the tangent
/// step `dx` and may be empty when not requested.
#[derive(Debug, Clone, Default)]
pub struct Evaluation {
    /// Cost residuals r (cost = 1/2 ||r||^2).
    pub residual: Vec<f64>,
    /// d r / d dx.
    pub residual_jac: Triplets,
    /// Equalities c(x) = 0.
    pub eq: Vec<f64>,
    /// d c / d dx.
    pub eq_jac: Triplets,
    /// Inequalities g(x) <= 0.
    pub ineq: Vec<f64>,
    /// d g / d dx.
    pub ineq_jac: Triplets,
    /// Exact rows `value + a . dx >= 0` (linear in the step, kept feasible).
    pub nonneg: Vec<LinearRow>,
    /// Exact second-order cones of three rows each: `||(s_1, s_2)|| <= s_0`.
    pub cones: Vec<[LinearRow; 3]>,
}

impl Evaluation {
    /// 1/2 ||r||^2.
    pub fn cost(&self) -> f64 {
        0.5 * self.residual.iter().map(|r| r * r).sum::<f64>()
    }

    /// ||c||_1 + ||g^+||_1.
    pub fn violation_l1(&self) -> f64 {
        self.eq.iter().map(|c| c.abs()).sum::<f64>()
            + self.ineq.iter().map(|g| g.max(0.0)).sum::<f64>()
    }

    /// max(|c|_inf, max g^+).
    pub fn violation_inf(&self) -> f64 {
        let e = self.eq.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        self.ineq.iter().fold(e, |m, g| m.max(*g))
    }
}

/// A program for [`solve`].
pub trait Problem: Sync {
    /// A point (it may hold manifold coordinates).
    type Point: Clone + Send + Sync;
    /// Tangent dimension (number of step variables).
    fn tangent_dim(&self) -> usize;
    /// Typical magnitude of each step variable (the solver works in `dx / scale`).
    fn var_scale(&self) -> Vec<f64>;
    /// Residuals, constraints and (with `jacobians`) their derivatives at `x`.
    fn evaluate(&self, x: &Self::Point, jacobians: bool) -> Evaluation;
    /// `x` moved by the tangent step `dx`.
    fn retract(&self, x: &Self::Point, dx: &[f64]) -> Self::Point;
}

/// SQP settings (defaults in brackets).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SqpSettings {
    /// Maximum SQP iterations (default 100).
    pub max_iter: usize,
    /// Constraint tolerance on the infinity norm of c and g^+ (default 1e-7).
    pub tol_feas: f64,
    /// Stop when the model predicts a merit reduction below `tol_opt (1 + phi)` (default 1e-12).
    pub tol_opt: f64,
    /// ... or when the largest scaled step component is below this (default 1e-7).
    pub tol_step: f64,
    /// ... or, at a feasible point, when the step lies inside the trust region (the
    /// model's own minimizer) and predicts a merit reduction below `tol_interior (1 +
    /// phi)` (default 1e-4; 0 turns the test off, as in [`SqpSettings::legacy`] and in
    /// stored settings from before it existed).
    #[serde(default = "zero_f64")]
    pub tol_interior: f64,
    /// ... or, once feasible, when the cost fell by less than this fraction over the last
    /// `stall_window` iterations (Gauss-Newton converges only linearly in the directions
    /// along the constraints, where it lacks their curvature) (default 1e-2).
    pub tol_cost_stall: f64,
    /// Iterations of that window (default 10).
    pub stall_window: usize,
    /// Initial trust radius in scaled units (default 1.0).
    pub trust_radius: f64,
    /// Largest trust radius (default 1000).
    pub max_trust_radius: f64,
    /// Initial L1 penalty rho (default 100).
    pub penalty: f64,
    /// Largest penalty (default 1e5).
    pub max_penalty: f64,
    /// After an accepted step, a penalty above 10 times the subproblem's largest
    /// multiplier falls to `max(rho / 10, 2 max |lambda|, penalty)` (default true; false
    /// in [`SqpSettings::legacy`] and in stored settings from before this field: rho
    /// only grew).
    #[serde(default)]
    pub penalty_decrease: bool,
    /// Proximal weight mu on the scaled step (keeps the Gauss-Newton Hessian definite) (default 1e-8).
    pub proximal: f64,
    /// Accept a step when actual / predicted merit reduction exceeds this (default 0.1).
    pub accept_ratio: f64,
    /// Double the trust radius after an accepted step that reached it with actual /
    /// predicted merit reduction above this (default 0.5).
    pub grow_ratio: f64,
    /// After a rejected step, the radius does not grow back to that step's size for this
    /// many accepted steps, unless a step's ratio exceeds 0.9 (default 5; 0 off, as in
    /// [`SqpSettings::legacy`] and in stored settings from before it existed).
    #[serde(default)]
    pub growth_memory: usize,
    /// Try a second-order correction when actual / predicted merit reduction is below this
    /// (default 0.75, nearly every step; at `accept_ratio`, only when the step would be
    /// rejected, measured 3x the SQP iterations on the 3.4 m/s gait: keep it).
    pub correction_below_ratio: f64,
    /// Second-order corrections tried per step, each from the last trial point, while the
    /// ratio stays below `correction_below_ratio` and improves (default 1).
    pub max_corrections: usize,
    /// Linearize the second-order correction at the trial point (a Newton projection onto
    /// the constraints, one more Jacobian evaluation) instead of at `x` (default true; the legacy
    /// solver, and stored settings from before this field, linearized it at `x`).
    #[serde(default)]
    pub correction_at_trial: bool,
    /// Trust region in the 2-norm of the scaled step (one second-order cone) instead of
    /// the infinity norm (a box) (default true; the box measured 3.2x the SQP iterations
    /// on the 3.4 m/s gait).
    pub l2_trust_region: bool,
    /// clarabel's sparse LDL factorization ["qdldl"; "faer" needs clarabel's faer-sparse
    /// feature and measured 2.3x slower on the half-stride problem].
    pub linear_solver: String,
    /// The subproblem solver's settings (see [`QpSettings`]).
    pub qp: QpSettings,
    /// Add the constraints' curvature `sum lambda_i grad^2 c_i` to the subproblem's
    /// Gauss-Newton Hessian, per element of rows sharing one column support (see
    /// [`crate::curvature`]) (default none).
    pub constraint_curvature: CurvatureMode,
    /// Relative finite-difference step (in units of each variable's scale) of the exact
    /// mode (default 1e-4).
    pub curvature_fd_step: f64,
    /// Elements (rows sharing one column support) wider than this many tangent variables
    /// get no curvature block (default 200).
    pub curvature_max_block: usize,
}

/// The value a stored setting from before its field existed reads as.
fn zero_f64() -> f64 {
    0.0
}

/// How the subproblem models the constraints' curvature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurvatureMode {
    /// Gauss-Newton only.
    None,
    /// Damped block BFGS updates from the accepted steps' secant pairs.
    Bfgs,
    /// Finite differences of `J' lambda` at every accepted point, one problem evaluation
    /// per column color, projected onto the PSD cone per element.
    Exact,
}

/// clarabel's settings for the subproblem, and how the subproblem is posed (the values of
/// [`QpSettings::loose`] in brackets, the legacy defaults in parentheses).
///
/// Measured on the 3.4 m/s gait warm-started from 3.6 m/s (`chase bench retarget`, issue
/// 12): clarabel's LDL factorization (qdldl) is 81 % of the time and its setup 1.5 %, so
/// what counts is the number of interior-point iterations. The legacy tolerances took 31
/// per subproblem; the loose ones 26, with the same SQP iterations and the same certified
/// gait, but from scratch at 3.6 m/s they did not converge in 150 iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpSettings {
    /// Absolute duality-gap tolerance [1e-7] (1e-11).
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance [1e-7] (1e-10).
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance [1e-8] (1e-10): the linearized constraints
    /// hold to it after a step, so it stays below the SQP's `tol_feas`.
    pub tol_feas: f64,
    /// Interior-point iteration limit [200] (200).
    pub max_iter: u32,
    /// clarabel's Ruiz equilibration [true] (true; off measured 7 % slower).
    pub equilibrate: bool,
    /// Gap and feasibility tolerance of the second-order correction's subproblem, which
    /// only needs to bring the step back near the constraints (None: the tolerances
    /// above) [1e-6] (None).
    pub correction_tol: Option<f64>,
    /// Interior-point iteration limit of the correction's subproblem (its last iterate is
    /// used when it runs out, and kept only if it improves the merit) [200] (200).
    pub correction_max_iter: u32,
    /// Elastic slacks only where a row needs one: an inequality strictly satisfied at the
    /// current point (`g < 0`) is kept exactly in the model (the zero step still
    /// satisfies it), so its slack and nonnegativity row are left out [false] (false;
    /// measured no faster: the slacks add little fill to the factorization).
    pub slack_active_only: bool,
}

impl Default for QpSettings {
    /// The looser values of [`QpSettings::loose`]. With the correction linearized at `x`
    /// they left the 3.6 m/s gait from scratch unconverged (161 SQP iterations, violation
    /// 2.3e-7); with the Newton projection ([`SqpSettings::correction_at_trial`]) it
    /// converges, with 15-25 % fewer interior-point iterations than the legacy values
    /// (session 7, `chase bench retarget`).
    fn default() -> Self {
        QpSettings::loose()
    }
}

impl QpSettings {
    /// Looser tolerances (gap 1e-7, feasibility 1e-8, the correction at 1e-6): 1.20x fewer
    /// interior-point iterations on the 3.4 m/s gait warm-started from 3.6, same gait (see
    /// [`Default`]).
    pub fn loose() -> QpSettings {
        QpSettings {
            tol_gap_abs: 1e-7,
            tol_gap_rel: 1e-7,
            tol_feas: 1e-8,
            correction_tol: Some(1e-6),
            ..QpSettings::legacy()
        }
    }

    /// The subproblem as it was solved before issue 12.
    pub fn legacy() -> QpSettings {
        QpSettings {
            tol_gap_abs: 1e-11,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            max_iter: 200,
            equilibrate: true,
            correction_tol: None,
            correction_max_iter: 200,
            slack_active_only: false,
        }
    }
}

impl Default for SqpSettings {
    fn default() -> Self {
        SqpSettings {
            max_iter: 100,
            tol_feas: 1e-7,
            tol_opt: 1e-12,
            tol_step: 1e-7,
            tol_interior: 1e-4,
            tol_cost_stall: 1e-2,
            stall_window: 10,
            trust_radius: 1.0,
            max_trust_radius: 1000.0,
            penalty: 100.0,
            max_penalty: 1e5,
            penalty_decrease: true,
            proximal: 1e-8,
            accept_ratio: 0.1,
            grow_ratio: 0.5,
            growth_memory: 5,
            correction_below_ratio: 0.75,
            max_corrections: 1,
            correction_at_trial: true,
            l2_trust_region: true,
            linear_solver: "qdldl".into(),
            qp: QpSettings::default(),
            constraint_curvature: CurvatureMode::None,
            curvature_fd_step: 1e-4,
            curvature_max_block: 200,
        }
    }
}

impl SqpSettings {
    /// The solver as it was before issue 12's speed-ups (clarabel at 1e-10/1e-11, every
    /// row elastic), kept selectable so that `chase bench retarget` can compare.
    pub fn legacy() -> SqpSettings {
        SqpSettings {
            qp: QpSettings::legacy(),
            correction_below_ratio: 0.75,
            constraint_curvature: CurvatureMode::None,
            correction_at_trial: false,
            tol_interior: 0.0,
            growth_memory: 0,
            penalty_decrease: false,
            ..SqpSettings::default()
        }
    }
}

/// One SQP iteration, for progress and reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IterationLog {
    /// Iteration number (from 0).
    pub iter: usize,
    /// Cost 1/2 ||r||^2 after the iteration.
    pub cost: f64,
    /// Infinity-norm constraint violation after the iteration.
    pub violation: f64,
    /// Trust radius used.
    pub trust_radius: f64,
    /// Penalty used.
    pub penalty: f64,
    /// actual / predicted merit reduction.
    pub ratio: f64,
    /// The largest |multiplier| of the linearized rows in the step's subproblem (the
    /// exact penalty needs rho above it).
    #[serde(default)]
    pub multiplier_max: f64,
    /// The same ratio before any second-order correction.
    #[serde(default)]
    pub ratio_step: f64,
    /// The model's predicted merit reduction.
    #[serde(default)]
    pub predicted: f64,
    /// The step's length in the trust region's norm (scaled units; 0 when the subproblem
    /// failed).
    #[serde(default)]
    pub step_norm: f64,
    /// Whether the step was taken.
    pub accepted: bool,
    /// clarabel's status for the subproblem.
    pub qp_status: String,
    /// Seconds in the subproblem solve.
    pub qp_seconds: f64,
    /// Subproblems solved in this iteration (steering re-solves and corrections included).
    #[serde(default)]
    pub qp_solves: usize,
    /// clarabel's interior-point iterations over those subproblems.
    #[serde(default)]
    pub qp_iterations: usize,
}

/// The outcome of [`solve`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SqpReport {
    /// Whether the tolerances were met.
    pub converged: bool,
    /// Why it stopped.
    pub reason: String,
    /// Iterations run.
    pub iterations: usize,
    /// Final cost.
    pub cost: f64,
    /// Final infinity-norm violation.
    pub violation: f64,
    /// Wall time (s).
    pub seconds: f64,
    /// Seconds spent evaluating the problem (residuals and derivatives).
    pub eval_seconds: f64,
    /// Seconds spent in clarabel.
    pub qp_seconds: f64,
    /// Of those, seconds in clarabel's setup (equilibration, KKT assembly, ordering).
    #[serde(default)]
    pub qp_setup_seconds: f64,
    /// Subproblems solved.
    #[serde(default)]
    pub qp_solves: usize,
    /// clarabel's interior-point iterations over all subproblems.
    #[serde(default)]
    pub qp_iterations: usize,
    /// Per-iteration log (empty in stored gait reports).
    #[serde(default)]
    pub log: Vec<IterationLog>,
}

/// Upper-triangular CSC from triplets, summing duplicates.
fn csc(m: usize, n: usize, t: &Triplets, upper_only: bool) -> CscMatrix<f64> {
    let mut e: Vec<(usize, usize, f64)> = t
        .rows
        .iter()
        .zip(&t.cols)
        .zip(&t.vals)
        .filter(|((r, c), _)| !upper_only || r <= c)
        .map(|((&r, &c), &v)| (c, r, v))
        .collect();
    e.sort_unstable_by_key(|a| (a.0, a.1));
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(e.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(e.len());
    let mut last: Option<(usize, usize)> = None;
    for (c, r, v) in e {
        if last == Some((c, r)) {
            *nzval.last_mut().expect("entry") += v;
            continue;
        }
        last = Some((c, r));
        colptr[c + 1] += 1;
        rowval.push(r);
        nzval.push(v);
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// `||c + J_c dx||_1 + ||(g + J_g dx)^+||_1`.
fn linearized_violation(ev: &Evaluation, dx: &[f64]) -> f64 {
    let mut c = ev.eq.clone();
    ev.eq_jac.mul_add(dx, &mut c);
    let mut g = ev.ineq.clone();
    ev.ineq_jac.mul_add(dx, &mut g);
    c.iter().map(|x| x.abs()).sum::<f64>() + g.iter().map(|x| x.max(0.0)).sum::<f64>()
}

/// The model's merit at step `dx`: the Gauss-Newton cost, plus `1/2 d' B d` of the
/// constraints' curvature when there is one (`d = D^-1 dx`), plus rho times the linearized
/// violation.
fn model_merit(
    ev: &Evaluation,
    dx: &[f64],
    rho: f64,
    curvature: Option<(&ConstraintCurvature, &[f64])>,
) -> f64 {
    let bend = curvature.map_or(0.0, |(cc, scale)| {
        let d: Vec<f64> = dx.iter().zip(scale).map(|(a, s)| a / s).collect();
        cc.quadratic(&d)
    });
    let mut r = ev.residual.clone();
    ev.residual_jac.mul_add(dx, &mut r);
    let mut c = ev.eq.clone();
    ev.eq_jac.mul_add(dx, &mut c);
    let mut g = ev.ineq.clone();
    ev.ineq_jac.mul_add(dx, &mut g);
    0.5 * r.iter().map(|x| x * x).sum::<f64>()
        + bend
        + rho * (c.iter().map(|x| x.abs()).sum::<f64>() + g.iter().map(|x| x.max(0.0)).sum::<f64>())
}

/// One subproblem's outcome.
struct QpOutcome {
    /// The tangent step, when clarabel returned a usable one.
    dx: Option<Vec<f64>>,
    /// The duals of the linearized rows (equalities, then inequalities), `lambda` of the
    /// Lagrangian `f + lambda' c + mu' g`, when `dx` is.
    lambda: Vec<f64>,
    /// clarabel's status (or the setup error).
    status: String,
    /// Interior-point iterations.
    iterations: usize,
    /// Seconds in clarabel's setup.
    setup_seconds: f64,
}

/// Solves the subproblem at trust radius `radius` and penalty `rho`.
fn subproblem(
    ev: &Evaluation,
    scale: &[f64],
    radius: f64,
    rho: f64,
    settings: &SqpSettings,
    correction: bool,
    curvature: Option<&ConstraintCurvature>,
) -> QpOutcome {
    let (mu, l2, qs) = (settings.proximal, settings.l2_trust_region, &settings.qp);
    let (gap_abs, gap_rel, feas) = match qs.correction_tol {
        Some(t) if correction => (t, t, t),
        _ => (qs.tol_gap_abs, qs.tol_gap_rel, qs.tol_feas),
    };
    let n = scale.len();
    let (me, mi) = (ev.eq.len(), ev.ineq.len());
    // Inequalities with an elastic slack: all, or only those violated at the point.
    let elastic: Vec<usize> = (0..mi)
        .filter(|&k| !qs.slack_active_only || ev.ineq[k] > 0.0)
        .collect();
    let mt = elastic.len();
    let nz = n + 2 * me + mt;
    let scaled = |t: &Triplets| Triplets {
        rows: t.rows.clone(),
        cols: t.cols.clone(),
        vals: t
            .vals
            .iter()
            .zip(&t.cols)
            .map(|(v, &c)| v * scale[c])
            .collect(),
    };
    // P = D J_r' J_r D + mu I, upper triangle; q = D J_r' r.
    let jr = scaled(&ev.residual_jac);
    let mut by_row: Vec<Vec<(usize, f64)>> = vec![vec![]; ev.residual.len()];
    for ((&r, &c), &v) in jr.rows.iter().zip(&jr.cols).zip(&jr.vals) {
        by_row[r].push((c, v));
    }
    let mut p = Triplets::default();
    let mut q = vec![0.0; nz];
    for (r, row) in by_row.iter().enumerate() {
        for &(i, a) in row {
            q[i] += a * ev.residual[r];
            for &(j, b) in row {
                if i <= j {
                    p.push(i, j, a * b);
                }
            }
        }
    }
    for i in 0..n {
        p.push(i, i, mu);
    }
    if let Some(cc) = curvature {
        cc.push_upper(&mut p);
    }
    for qi in q.iter_mut().skip(n) {
        *qi = rho;
    }
    let pm = csc(nz, nz, &p, true);
    // Constraints A z + s = b.
    let mut a = Triplets::default();
    let mut b = vec![];
    let mut row = 0;
    // Zero cone: J_c D d + p - m = -c.
    let jc = scaled(&ev.eq_jac);
    a.append_shifted(&jc, 0);
    for k in 0..me {
        a.push(k, n + k, 1.0);
        a.push(k, n + me + k, -1.0);
        b.push(-ev.eq[k]);
    }
    row += me;
    let zero_rows = row;
    // Nonnegative cone: J_g D d - t <= -g; -p, -m, -t <= 0; |d| <= radius; exact rows.
    let jg = scaled(&ev.ineq_jac);
    a.append_shifted(&jg, row);
    for (j, &k) in elastic.iter().enumerate() {
        a.push(row + k, n + 2 * me + j, -1.0);
    }
    b.extend(ev.ineq.iter().map(|g| -g));
    row += mi;
    for k in 0..(2 * me + mt) {
        a.push(row + k, n + k, -1.0);
        b.push(0.0);
    }
    row += 2 * me + mt;
    if !l2 {
        for i in 0..n {
            a.push(row, i, 1.0);
            b.push(radius);
            a.push(row + 1, i, -1.0);
            b.push(radius);
            row += 2;
        }
    }
    for lr in &ev.nonneg {
        for &(j, c) in &lr.coefs {
            a.push(row, j, -c * scale[j]);
        }
        b.push(lr.value);
        row += 1;
    }
    let nonneg_rows = row - zero_rows;
    for cone in &ev.cones {
        for lr in cone {
            for &(j, c) in &lr.coefs {
                a.push(row, j, -c * scale[j]);
            }
            b.push(lr.value);
            row += 1;
        }
    }
    if l2 {
        // ||d||_2 <= radius: (radius, d) in the (n+1)-dimensional second-order cone.
        b.push(radius);
        row += 1;
        for i in 0..n {
            a.push(row, i, -1.0);
            b.push(0.0);
            row += 1;
        }
    }
    let am = csc(row, nz, &a, false);
    let mut cones = vec![
        SupportedConeT::ZeroConeT(zero_rows),
        SupportedConeT::NonnegativeConeT(nonneg_rows),
    ];
    cones.extend(ev.cones.iter().map(|_| SupportedConeT::SecondOrderConeT(3)));
    if l2 {
        cones.push(SupportedConeT::SecondOrderConeT(n + 1));
    }
    let cl = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(if correction {
            qs.correction_max_iter
        } else {
            qs.max_iter
        })
        .tol_gap_abs(gap_abs)
        .tol_gap_rel(gap_rel)
        .tol_feas(feas)
        .equilibrate_enable(qs.equilibrate)
        .direct_solve_method(settings.linear_solver.clone())
        .build()
        .expect("valid clarabel settings");
    let t = Instant::now();
    let mut solver = match DefaultSolver::new(&pm, &q, &am, &b, &cones, cl) {
        Ok(s) => s,
        Err(e) => {
            return QpOutcome {
                dx: None,
                lambda: vec![],
                status: format!("setup: {e:?}"),
                iterations: 0,
                setup_seconds: t.elapsed().as_secs_f64(),
            }
        }
    };
    let setup_seconds = t.elapsed().as_secs_f64();
    solver.solve();
    let status = format!("{:?}", solver.solution.status);
    let iterations = solver.info.iterations as usize;
    let dx = match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::MaxIterations => {
            let dx: Vec<f64> = (0..n).map(|i| solver.solution.x[i] * scale[i]).collect();
            dx.iter().all(|v| v.is_finite()).then_some(dx)
        }
        _ => None,
    };
    let lambda = if dx.is_some() {
        let z = &solver.solution.z;
        z[..me]
            .iter()
            .chain(&z[zero_rows..zero_rows + mi])
            .copied()
            .collect()
    } else {
        vec![]
    };
    QpOutcome {
        dx,
        lambda,
        status,
        iterations,
        setup_seconds,
    }
}

/// Solves `problem` from `x0`. `progress` sees each iteration's log line.
pub fn solve<P: Problem>(
    problem: &P,
    x0: P::Point,
    settings: &SqpSettings,
    mut progress: impl FnMut(&IterationLog),
) -> (P::Point, SqpReport) {
    let start = Instant::now();
    let scale = problem.var_scale();
    assert_eq!(
        scale.len(),
        problem.tangent_dim(),
        "one scale per tangent variable"
    );
    let mut eval_s = 0.0;
    let mut qp_s = 0.0;
    let qp_setup_s = std::cell::Cell::new(0.0);
    let timed = |x: &P::Point, jac: bool, acc: &mut f64| {
        let t = Instant::now();
        let e = problem.evaluate(x, jac);
        *acc += t.elapsed().as_secs_f64();
        e
    };
    let mut x = x0;
    let mut ev = timed(&x, true, &mut eval_s);
    let mut curvature = (settings.constraint_curvature != CurvatureMode::None)
        .then(|| ConstraintCurvature::new(&ev, scale.len(), settings.curvature_max_block));
    let mut radius = settings.trust_radius;
    // (step size rejected, accepted steps left before the radius may grow to it again)
    let mut failed: Option<(f64, usize)> = None;
    let mut rho = settings.penalty;
    let mut log = vec![];
    let mut converged = false;
    let mut reason = "iteration limit".to_string();
    for iter in 0..settings.max_iter {
        let t = Instant::now();
        let (it_solves, it_iters) = (std::cell::Cell::new(0), std::cell::Cell::new(0));
        let qp = |ev: &Evaluation,
                  rho: f64,
                  radius: f64,
                  correction: bool,
                  cc: Option<&ConstraintCurvature>| {
            let o = subproblem(ev, &scale, radius, rho, settings, correction, cc);
            it_solves.set(it_solves.get() + 1);
            it_iters.set(it_iters.get() + o.iterations);
            qp_setup_s.set(qp_setup_s.get() + o.setup_seconds);
            (o.dx, o.status, o.lambda)
        };
        let (mut dx, mut status, mut lambda) = qp(&ev, rho, radius, false, curvature.as_ref());
        // Steering: when the step does not even halve the linearized violation, the
        // penalty is too small for the constraints' multipliers; raise it and re-solve.
        let v0 = ev.violation_l1();
        if let Some(d) = dx.as_ref() {
            if v0 > settings.tol_feas
                && rho < settings.max_penalty
                && linearized_violation(&ev, d) > 0.5 * v0
            {
                rho = (10.0 * rho).min(settings.max_penalty);
                (dx, status, lambda) = qp(&ev, rho, radius, false, curvature.as_ref());
            }
        }
        let qp_time = t.elapsed().as_secs_f64();
        qp_s += qp_time;
        let phi = ev.cost() + rho * v0;
        let mut entry = IterationLog {
            iter,
            cost: ev.cost(),
            violation: ev.violation_inf(),
            trust_radius: radius,
            penalty: rho,
            ratio: 0.0,
            ratio_step: 0.0,
            multiplier_max: lambda.iter().fold(0.0f64, |m, l| m.max(l.abs())),
            predicted: 0.0,
            step_norm: 0.0,
            accepted: false,
            qp_status: status.clone(),
            qp_seconds: qp_time,
            qp_solves: it_solves.get(),
            qp_iterations: it_iters.get(),
        };
        let Some(dx) = dx else {
            radius *= 0.25;
            progress(&entry);
            log.push(entry);
            if radius < 1e-12 {
                reason = format!("subproblem failed ({status})");
                break;
            }
            continue;
        };
        let pred = phi - model_merit(&ev, &dx, rho, curvature.as_ref().map(|c| (c, &scale[..])));
        let feasible = ev.violation_inf() <= settings.tol_feas;
        let dmax = dx
            .iter()
            .zip(&scale)
            .fold(0.0f64, |m, (d, s)| m.max((d / s).abs()));
        // The step's length in the trust region's norm.
        let dnorm = if settings.l2_trust_region {
            dx.iter()
                .zip(&scale)
                .map(|(d, s)| (d / s).powi(2))
                .sum::<f64>()
                .sqrt()
        } else {
            dmax
        };
        let interior_stop =
            feasible && dnorm < 0.9 * radius && pred <= settings.tol_interior * (1.0 + phi.abs());
        if pred <= settings.tol_opt * (1.0 + phi.abs())
            || dmax <= settings.tol_step
            || interior_stop
        {
            if feasible {
                converged = true;
                reason = "converged".into();
                progress(&entry);
                log.push(entry);
                break;
            }
            // Stalled while infeasible: the penalty is too small for this point.
            if rho < settings.max_penalty {
                rho *= 10.0;
                progress(&entry);
                log.push(entry);
                continue;
            }
            reason = "stalled infeasible at the largest penalty".into();
            progress(&entry);
            log.push(entry);
            break;
        }
        let mut x_new = problem.retract(&x, &dx);
        let mut ev_new = timed(&x_new, false, &mut eval_s);
        let mut ratio = (phi - (ev_new.cost() + rho * ev_new.violation_l1())) / pred;
        // The whole step taken (the correction's included), for the curvature update.
        let mut step = dx.clone();
        let ratio_step = ratio;
        for _ in 0..settings.max_corrections {
            if !(ratio.is_nan() || ratio < settings.correction_below_ratio) {
                break;
            }
            // Second-order correction (against the Maratos effect): the least-norm step
            // that removes the constraint values at the trial point, with the Jacobians
            // there (`correction_at_trial`, a Newton projection) or at x. Only the
            // nonlinear part of the constraints is corrected: the rows the model left at
            // c + J dx (slacked) stay there.
            let t = Instant::now();
            let mut lin = ev.eq.clone();
            ev.eq_jac.mul_add(&step, &mut lin);
            let at_trial = settings
                .correction_at_trial
                .then(|| timed(&x_new, true, &mut eval_s));
            let jac_from = at_trial.as_ref().unwrap_or(&ev);
            let mut fix = Evaluation {
                residual: vec![0.0; scale.len()],
                eq: ev_new.eq.iter().zip(&lin).map(|(c, l)| c - l).collect(),
                eq_jac: jac_from.eq_jac.clone(),
                ineq: ev_new.ineq.clone(),
                ineq_jac: jac_from.ineq_jac.clone(),
                nonneg: ev_new.nonneg.clone(),
                cones: ev_new.cones.clone(),
                ..Evaluation::default()
            };
            for (i, s) in scale.iter().enumerate() {
                fix.residual_jac.push(i, i, 1.0 / s);
            }
            let (dc, _, _) = qp(&fix, rho, radius, true, None);
            qp_s += t.elapsed().as_secs_f64();
            let Some(dc) = dc else { break };
            let x_c = problem.retract(&x_new, &dc);
            let ev_c = timed(&x_c, false, &mut eval_s);
            let phi_c = ev_c.cost() + rho * ev_c.violation_l1();
            let ratio_c = (phi - phi_c) / pred;
            if !(ratio.is_nan() || ratio_c > ratio) {
                break;
            }
            x_new = x_c;
            ev_new = ev_c;
            ratio = ratio_c;
            for (s, c) in step.iter_mut().zip(&dc) {
                *s += c;
            }
        }
        entry.ratio = ratio;
        entry.ratio_step = ratio_step;
        entry.predicted = pred;
        entry.step_norm = dnorm;
        entry.qp_solves = it_solves.get();
        entry.qp_iterations = it_iters.get();
        if ratio.is_finite() && ratio >= settings.accept_ratio {
            x = x_new;
            let old = std::mem::replace(&mut ev, timed(&x, true, &mut eval_s));
            if let Some(cc) = curvature.as_mut() {
                if settings.constraint_curvature == CurvatureMode::Exact {
                    let t = Instant::now();
                    let xc = &x;
                    cc.set_exact(&ev, &lambda, &scale, settings.curvature_fd_step, |d| {
                        problem.evaluate(&problem.retract(xc, d), true)
                    });
                    eval_s += t.elapsed().as_secs_f64();
                } else {
                    cc.update(&old, &ev, &lambda, &step, &scale);
                }
            }
            entry.accepted = true;
            entry.cost = ev.cost();
            entry.violation = ev.violation_inf();
            // An exact penalty only needs rho above the multipliers; one far above them
            // makes the merit weigh the violation each step leaves over the cost.
            let lmax = entry.multiplier_max;
            if settings.penalty_decrease && lmax > 0.0 && rho > 10.0 * lmax {
                rho = (rho / 10.0).max(2.0 * lmax).max(settings.penalty);
            }
            let grown = (2.0 * radius).min(settings.max_trust_radius);
            // A radius whose step was just rejected is tried again only after
            // `growth_memory` accepted steps, or on a ratio above 0.9.
            let blocked =
                matches!(failed, Some((size, left)) if left > 0 && grown >= size) && ratio <= 0.9;
            if ratio > settings.grow_ratio && dnorm > 0.9 * radius && !blocked {
                radius = grown;
            }
            failed = failed.and_then(|(size, left)| (left > 1).then_some((size, left - 1)));
        } else {
            if settings.growth_memory > 0 {
                failed = Some((dnorm.min(radius), settings.growth_memory));
            }
            radius = 0.5 * dnorm.min(radius);
        }
        progress(&entry);
        log.push(entry);
        let w = settings.stall_window;
        if ev.violation_inf() <= settings.tol_feas && log.len() > w {
            let before = log[log.len() - 1 - w].cost;
            if before - ev.cost() <= settings.tol_cost_stall * before.abs().max(1e-12) {
                converged = true;
                reason = format!(
                    "feasible; cost fell by less than {} in {w} iterations",
                    settings.tol_cost_stall
                );
                break;
            }
        }
        if radius < 1e-12 {
            reason = "trust region collapsed".into();
            converged = ev.violation_inf() <= settings.tol_feas;
            break;
        }
    }
    let report = SqpReport {
        converged,
        reason,
        iterations: log.len(),
        cost: ev.cost(),
        violation: ev.violation_inf(),
        seconds: start.elapsed().as_secs_f64(),
        eval_seconds: eval_s,
        qp_seconds: qp_s,
        qp_setup_seconds: qp_setup_s.get(),
        qp_solves: log.iter().map(|l| l.qp_solves).sum(),
        qp_iterations: log.iter().map(|l| l.qp_iterations).sum(),
        log,
    };
    (x, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A program in the plane: min 1/2 |x - target|^2 plus the rows `rows(x)` adds.
    struct Plane {
        target: [f64; 2],
        rows: fn(&[f64; 2], &mut Evaluation),
    }

    impl Problem for Plane {
        type Point = [f64; 2];
        fn tangent_dim(&self) -> usize {
            2
        }
        fn var_scale(&self) -> Vec<f64> {
            vec![1.0, 1.0]
        }
        fn evaluate(&self, x: &[f64; 2], _: bool) -> Evaluation {
            let mut e = Evaluation {
                residual: vec![x[0] - self.target[0], x[1] - self.target[1]],
                ..Evaluation::default()
            };
            e.residual_jac.push(0, 0, 1.0);
            e.residual_jac.push(1, 1, 1.0);
            (self.rows)(x, &mut e);
            e
        }
        fn retract(&self, x: &[f64; 2], dx: &[f64]) -> [f64; 2] {
            [x[0] + dx[0], x[1] + dx[1]]
        }
    }

    /// The exact cone ||(x, y)|| <= radius.
    fn disc(x: &[f64; 2], radius: f64) -> [LinearRow; 3] {
        let row = |v: f64, j: Option<usize>| LinearRow {
            value: v,
            coefs: j.map(|j| vec![(j, 1.0)]).unwrap_or_default(),
        };
        [row(radius, None), row(x[0], Some(0)), row(x[1], Some(1))]
    }

    /// min (x-2)^2 + (y-1)^2 on the unit circle, with y >= x^2 - 1 (inactive) and the
    /// exact cone ||(x, y)|| <= 2 (inactive), from an infeasible start: (2, 1) / sqrt(5).
    #[test]
    fn sqp_finds_the_known_solution_from_an_infeasible_start() {
        let circle = Plane {
            target: [2.0, 1.0],
            rows: |x, e| {
                e.eq.push(x[0] * x[0] + x[1] * x[1] - 1.0);
                e.eq_jac.push(0, 0, 2.0 * x[0]);
                e.eq_jac.push(0, 1, 2.0 * x[1]);
                e.ineq.push(x[0] * x[0] - 1.0 - x[1]);
                e.ineq_jac.push(0, 0, 2.0 * x[0]);
                e.ineq_jac.push(0, 1, -1.0);
                e.cones.push(disc(x, 2.0));
            },
        };
        // Linear convergence along the circle (the Gauss-Newton Hessian lacks the
        // constraint's curvature): 1e-4 here with the legacy subproblem tolerances, 3e-4
        // with the current ones (the model's predicted reduction, which stops the SQP, is
        // only as exact as clarabel's gap), while the constraint holds to 1e-7.
        for (base, tol) in [
            (SqpSettings::legacy(), 1e-4),
            (SqpSettings::default(), 3e-4),
        ] {
            let settings = SqpSettings {
                tol_cost_stall: 0.0,
                tol_interior: 0.0,
                ..base
            };
            let (x, rep) = solve(&circle, [-1.5, -0.5], &settings, |_| {});
            assert!(rep.converged, "{rep:?}");
            let s = 5f64.sqrt();
            assert!(
                (x[0] - 2.0 / s).abs() < tol && (x[1] - 1.0 / s).abs() < tol,
                "{x:?}"
            );
            assert!(rep.violation < 1e-7);
        }
    }

    /// min 1/2 |x - (2, 1)|^2 on the unit circle: (2, 1) / sqrt(5).
    fn unit_circle() -> Plane {
        Plane {
            target: [2.0, 1.0],
            rows: |x, e| {
                e.eq.push(x[0] * x[0] + x[1] * x[1] - 1.0);
                e.eq_jac.push(0, 0, 2.0 * x[0]);
                e.eq_jac.push(0, 1, 2.0 * x[1]);
            },
        }
    }

    /// The constraints' curvature turns the linear end game along the circle into a fast
    /// one: the same point to 1e-6 (clarabel's loose tolerances bound it), in fewer
    /// iterations.
    #[test]
    fn constraint_curvature_speeds_up_the_circle() {
        let circle = unit_circle();
        let run = |constraint_curvature| {
            let settings = SqpSettings {
                tol_cost_stall: 0.0,
                tol_interior: 0.0,
                constraint_curvature: if constraint_curvature {
                    CurvatureMode::Bfgs
                } else {
                    CurvatureMode::None
                },
                ..SqpSettings::default()
            };
            solve(&circle, [-1.5, -0.5], &settings, |_| {})
        };
        let (x0, r0) = run(false);
        let (x1, r1) = run(true);
        assert!(r0.converged && r1.converged, "{r0:?} {r1:?}");
        let s = 5f64.sqrt();
        assert!(
            (x1[0] - 2.0 / s).abs() < 1e-6 && (x1[1] - 1.0 / s).abs() < 1e-6,
            "{x1:?}"
        );
        assert!(
            r1.iterations < r0.iterations,
            "{} vs {} ({x0:?})",
            r1.iterations,
            r0.iterations
        );
    }

    /// The interior stop ends within its tolerance of the optimal cost, feasible, and
    /// sooner than the legacy solver's end game.
    #[test]
    fn the_interior_stop_ends_near_the_optimal_cost() {
        let circle = unit_circle();
        let best = 0.5 * (5f64.sqrt() - 1.0).powi(2);
        let (_, now) = solve(&circle, [-1.5, -0.5], &SqpSettings::default(), |_| {});
        let (_, legacy) = solve(&circle, [-1.5, -0.5], &SqpSettings::legacy(), |_| {});
        assert!(now.converged && legacy.converged, "{now:?} {legacy:?}");
        assert!(now.violation <= 1e-7, "{now:?}");
        assert!(
            (now.cost - best).abs() <= 1e-4 * (1.0 + best),
            "{} vs {best}",
            now.cost
        );
        assert!(
            now.iterations < legacy.iterations,
            "{} vs {}",
            now.iterations,
            legacy.iterations
        );
    }

    /// Settings stored before the session-7 fields existed read back as what solved them:
    /// the correction at `x`, no interior stop, no growth memory.
    #[test]
    fn stored_settings_without_the_new_fields_read_as_the_old_solver() {
        let mut v = serde_json::to_value(SqpSettings::legacy()).expect("serializes");
        let m = v.as_object_mut().expect("an object");
        for k in [
            "correction_at_trial",
            "tol_interior",
            "growth_memory",
            "penalty_decrease",
        ] {
            assert!(m.remove(k).is_some(), "{k}");
        }
        let back: SqpSettings = serde_json::from_value(v).expect("reads");
        assert!(!back.correction_at_trial);
        assert_eq!(back.tol_interior, 0.0);
        assert_eq!(back.growth_memory, 0);
        assert!(!back.penalty_decrease);
        let now = SqpSettings::default();
        assert!(now.correction_at_trial && now.tol_interior > 0.0 && now.growth_memory > 0);
    }

    /// A penalty far above the multipliers comes down; the legacy solver's only grows.
    #[test]
    fn a_penalty_far_above_the_multipliers_comes_down() {
        let line = Plane {
            target: [3.0, 4.0],
            rows: |x, e| {
                e.eq.push(x[0] - 2.0 * x[1] + 1.0);
                e.eq_jac.push(0, 0, 1.0);
                e.eq_jac.push(0, 1, -2.0);
            },
        };
        // A tiny first trust region cannot reach the line, so the steering raises rho
        // while the radius grows.
        let start = SqpSettings {
            trust_radius: 0.01,
            tol_cost_stall: 0.0,
            tol_interior: 0.0,
            ..SqpSettings::default()
        };
        let (x, now) = solve(&line, [0.0, 0.0], &start, |_| {});
        let legacy = SqpSettings {
            trust_radius: 0.01,
            ..SqpSettings::legacy()
        };
        let (_, old) = solve(&line, [0.0, 0.0], &legacy, |_| {});
        assert!(now.converged && old.converged, "{now:?} {old:?}");
        let top = |r: &SqpReport| r.log.iter().fold(0.0f64, |m, l| m.max(l.penalty));
        let last = |r: &SqpReport| r.log.last().map(|l| l.penalty).unwrap_or(f64::NAN);
        assert!(top(&old) >= 1e4 && last(&old) == top(&old), "{:?}", old.log);
        // The line's multiplier is about 0.8 here: rho ends well below its peak.
        assert!(
            top(&now) >= 1e4 && last(&now) <= 0.1 * top(&now),
            "{:?}",
            now.log
        );
        assert!((x[0] - 2.0 * x[1] + 1.0).abs() < 1e-7, "{x:?}");
    }

    /// The legacy subproblem settings and the current ones reach the same point.
    #[test]
    fn legacy_and_current_settings_agree() {
        let in_cone = Plane {
            target: [3.0, 4.0],
            rows: |x, e| {
                e.eq.push(x[0] - 2.0 * x[1] + 1.0);
                e.eq_jac.push(0, 0, 1.0);
                e.eq_jac.push(0, 1, -2.0);
                e.cones.push(disc(x, 2.0));
            },
        };
        let (a, ra) = solve(&in_cone, [0.0, 0.0], &SqpSettings::legacy(), |_| {});
        let loose = SqpSettings {
            qp: QpSettings::loose(),
            ..SqpSettings::default()
        };
        let (b, rb) = solve(&in_cone, [0.0, 0.0], &loose, |_| {});
        assert!(ra.converged && rb.converged, "{ra:?} {rb:?}");
        assert!(
            rb.qp_solves > 0 && rb.qp_iterations >= rb.qp_solves,
            "{rb:?}"
        );
        assert!(
            (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6,
            "{a:?} {b:?}"
        );
    }

    /// An active exact cone: min (x-3)^2 + (y-4)^2 with ||(x, y)|| <= 1 gives (0.6, 0.8).
    #[test]
    fn exact_cones_hold_at_the_solution() {
        let in_cone = Plane {
            target: [3.0, 4.0],
            rows: |x, e| e.cones.push(disc(x, 1.0)),
        };
        let (x, rep) = solve(&in_cone, [0.0, 0.0], &SqpSettings::default(), |_| {});
        assert!(rep.converged, "{rep:?}");
        assert!(
            (x[0] - 0.6).abs() < 1e-6 && (x[1] - 0.8).abs() < 1e-6,
            "{x:?}"
        );
    }
}
