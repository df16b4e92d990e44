//! CBF-constrained MPC on a single integrator in (x, y, yaw), solved by SQP with clarabel.
//!
//! x_{k+1} = x_k + dt u_k (u world-frame), k = 0..N-1. The states are eliminated
//! (x_k = x_0 + dt sum_{j<k} u_j), so the decision vector is z = (u_0..u_{N-1}, s_1..s_N):
//!
//!   min  sum_k w_k (u_k - u_d)^T W_k (u_k - u_d) + mu sum_k s_k,   w_{N-1} = 2,
//!        W_k = blockdiag(R(psi_k) diag(p_x, p_y) R(psi_k)^T, p_yaw)
//!   s.t. h(x_{k+1}) + s_{k+1} >= rho h(x_k),  rho = exp(-w_n dt)   (discrete CBF)
//!        s >= 0                                                   (L1 slack: always feasible)
//!        R(psi_k)^T u_k within the policy's body-frame velocity limits.
//!
//! The CBF rows are linearized at the previous iterate; each SQP iteration is one clarabel
//! QP, followed by a line search on the linearization point that maximizes
//! sum_k min(0, h(x_{k+1}) - rho h(x_k)) of the true h.
use crate::geometry::{BodyCommand, Pose2, VelocityLimits};
use crate::poisson::PoissonSafety;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use serde::{Deserialize, Serialize};

/// MPC settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Horizon steps N.
    pub steps: usize,
    /// Step length (s).
    pub dt: f64,
    /// CBF rate w_n (1/s).
    pub cbf_rate: f64,
    /// Weights (p_x, p_y, p_yaw) on the deviation from the nominal command.
    pub weights: [f64; 3],
    /// L1 penalty on the CBF slack.
    pub slack_penalty: f64,
    /// SQP iterations per tick.
    pub sqp_iterations: usize,
    /// Body-frame velocity limits.
    pub limits: VelocityLimits,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            steps: 8,
            dt: 0.125,
            cbf_rate: 2.0,
            weights: [3.0, 3.0, 1.0],
            slack_penalty: 1e4,
            sqp_iterations: 1,
            limits: VelocityLimits::default(),
        }
    }
}

/// What one MPC tick produced.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MpcOutput {
    /// First world-frame input (x_dot, y_dot, yaw_dot).
    pub u0: [f64; 3],
    /// Smallest predicted h along the horizon (true h at the rolled-out states).
    pub min_h_pred: f64,
    /// Largest CBF slack used.
    pub max_slack: f64,
    /// QPs solved.
    pub qps: usize,
    /// Whether the last QP reported a solution (else the nominal was kept, saturated).
    pub solved: bool,
}

/// The MPC with its warm start (the previous input sequence) and its clarabel solver: the
/// QP's sparsity pattern is the same every tick, so after the first tick only the numbers
/// are updated and the symbolic factorization is reused.
pub struct CbfMpc {
    /// Settings.
    pub config: MpcConfig,
    u_prev: Vec<[f64; 3]>,
    solver: Option<DefaultSolver<f64>>,
}

impl std::fmt::Debug for CbfMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CbfMpc")
            .field("config", &self.config)
            .finish()
    }
}

fn rollout(x0: Pose2, u: &[[f64; 3]], dt: f64) -> Vec<[f64; 3]> {
    let mut x = vec![[x0.x, x0.y, x0.yaw]];
    for uk in u {
        let l = *x.last().unwrap();
        x.push([l[0] + dt * uk[0], l[1] + dt * uk[1], l[2] + dt * uk[2]]);
    }
    x
}

impl CbfMpc {
    /// A new MPC; the first tick warm-starts from the nominal command.
    pub fn new(config: MpcConfig) -> CbfMpc {
        CbfMpc {
            config,
            u_prev: vec![],
            solver: None,
        }
    }

    fn weight(&self, yaw: f64, k: usize) -> [[f64; 3]; 3] {
        let [px, py, pw] = self.config.weights;
        let (s, c) = yaw.sin_cos();
        let w = if k + 1 == self.config.steps { 2.0 } else { 1.0 };
        // R diag(px, py) R^T
        [
            [w * (c * c * px + s * s * py), w * (c * s * (px - py)), 0.0],
            [w * (c * s * (px - py)), w * (s * s * px + c * c * py), 0.0],
            [0.0, 0.0, w * pw],
        ]
    }

    /// One tick: the safe input closest to the nominal body-frame command `nominal` at
    /// pose `x0`. Never fails: an infeasible start is absorbed by the slack.
    pub fn solve(&mut self, h: &PoissonSafety, x0: Pose2, nominal: BodyCommand) -> MpcOutput {
        let n = self.config.steps;
        let dt = self.config.dt;
        let ud = nominal.to_world(x0.yaw);
        let rho = (-self.config.cbf_rate * dt).exp();
        // Linearization point: the previous sequence shifted by one step, the nominal, or
        // standing still, whichever violates the nonlinear CBF least. Linearizing along a
        // rollout that passes through an obstacle would read gradients from its far side;
        // standing still keeps h constant and so always satisfies the CBF.
        let cbf_score = |u: &[[f64; 3]]| {
            let xs = rollout(x0, u, dt);
            let hs: Vec<f64> = xs.iter().map(|x| h.value(x[0], x[1], x[2])).collect();
            (0..n)
                .map(|k| (hs[k + 1] - rho * hs[k]).min(0.0))
                .sum::<f64>()
        };
        let mut candidates: Vec<Vec<[f64; 3]>> = vec![];
        if self.u_prev.len() == n {
            let mut u = self.u_prev[1..].to_vec();
            u.push(*self.u_prev.last().unwrap());
            candidates.push(u);
        }
        candidates.push(vec![ud; n]);
        candidates.push(vec![[0.0; 3]; n]);
        // Up the gradient of h at 0.5 m/s: the way out when the start is already unsafe.
        let g = h.value_and_gradient(x0.x, x0.y, x0.yaw).1;
        let gn = (g[0] * g[0] + g[1] * g[1]).sqrt();
        if gn > 1e-9 {
            candidates.push(vec![[0.5 * g[0] / gn, 0.5 * g[1] / gn, 0.0]; n]);
        }
        let mut ubar = candidates[0].clone();
        let mut best_score = cbf_score(&ubar);
        for c in &candidates[1..] {
            let sc = cbf_score(c);
            if sc > best_score + 1e-9 {
                best_score = sc;
                ubar = c.clone();
            }
        }
        let mut out = MpcOutput {
            u0: ud,
            ..Default::default()
        };
        for _ in 0..self.config.sqp_iterations.max(1) {
            let xbar = rollout(x0, &ubar, dt);
            let lin: Vec<(f64, [f64; 3])> = xbar
                .iter()
                .map(|x| h.value_and_gradient(x[0], x[1], x[2]))
                .collect();
            match self.qp(&xbar, &lin, &ubar, ud, rho) {
                Some((u, slack)) => {
                    out.solved = true;
                    out.max_slack = slack;
                    out.qps += 1;
                    // Line search on the linearization point with the true h.
                    let mut best = (f64::NEG_INFINITY, 1.0);
                    for a10 in 1..=10 {
                        let a = a10 as f64 / 10.0;
                        let cand: Vec<[f64; 3]> = ubar
                            .iter()
                            .zip(&u)
                            .map(|(b, q)| {
                                [
                                    (1.0 - a) * b[0] + a * q[0],
                                    (1.0 - a) * b[1] + a * q[1],
                                    (1.0 - a) * b[2] + a * q[2],
                                ]
                            })
                            .collect();
                        let xs = rollout(x0, &cand, dt);
                        let hs: Vec<f64> = xs.iter().map(|x| h.value(x[0], x[1], x[2])).collect();
                        let score: f64 = (0..n).map(|k| (hs[k + 1] - rho * hs[k]).min(0.0)).sum();
                        if score > best.0 + 1e-12 {
                            best = (score, a);
                        }
                    }
                    let a = best.1;
                    for (b, q) in ubar.iter_mut().zip(&u) {
                        for r in 0..3 {
                            b[r] = (1.0 - a) * b[r] + a * q[r];
                        }
                    }
                    out.u0 = u[0];
                }
                None => {
                    out.qps += 1;
                    out.solved = false;
                    let sat = self.config.limits.saturate(nominal);
                    out.u0 = sat.to_world(x0.yaw);
                    break;
                }
            }
        }
        let xs = rollout(x0, &ubar, dt);
        out.min_h_pred = xs[1..]
            .iter()
            .map(|x| h.value(x[0], x[1], x[2]))
            .fold(f64::INFINITY, f64::min);
        self.u_prev = ubar;
        out
    }

    /// Builds and solves the QP; returns the input sequence and the largest slack.
    #[allow(clippy::needless_range_loop)]
    fn qp(
        &mut self,
        xbar: &[[f64; 3]],
        lin: &[(f64, [f64; 3])],
        ubar: &[[f64; 3]],
        ud: [f64; 3],
        rho: f64,
    ) -> Option<(Vec<[f64; 3]>, f64)> {
        let n = self.config.steps;
        let dt = self.config.dt;
        let nu = 3 * n;
        let nz = nu + n;
        // Cost.
        let (mut pi, mut pj, mut pv) = (vec![], vec![], vec![]);
        let mut q = vec![0.0; nz];
        for k in 0..n {
            let w = self.weight(xbar[k][2], k);
            for r in 0..3 {
                for c in r..3 {
                    // Every entry of the pattern is kept, zero or not, so the pattern is
                    // fixed across ticks.
                    if c < 2 || r == 2 {
                        pi.push(3 * k + r);
                        pj.push(3 * k + c);
                        pv.push(2.0 * w[r][c]);
                    }
                }
                q[3 * k + r] = -2.0 * (0..3).map(|c| w[r][c] * ud[c]).sum::<f64>();
            }
        }
        for k in 0..n {
            q[nu + k] = self.config.slack_penalty;
        }
        let p = CscMatrix::new_from_triplets(nz, nz, pi, pj, pv);
        // Constraints: all rows a.z <= b (NonnegativeCone on b - a.z).
        let (mut ai, mut aj, mut av) = (vec![], vec![], vec![]);
        let mut b = vec![];
        let mut row = 0;
        // CBF rows, for k = 0..N-1 on x_{k+1}.
        let mut sum_ubar_k = [0.0; 3]; // sum_{j<k} ubar_j
        for k in 0..n {
            let (h1, g1) = lin[k + 1];
            let (h0, g0) = lin[k];
            let mut sum_le_k = sum_ubar_k;
            for r in 0..3 {
                sum_le_k[r] += ubar[k][r];
            }
            // coefficient of u_j: dt g1 (j <= k) - rho dt g0 (j < k, k >= 1)
            for j in 0..=k {
                for r in 0..3 {
                    let mut coef = dt * g1[r];
                    if j < k {
                        coef -= rho * dt * g0[r];
                    }
                    ai.push(row);
                    aj.push(3 * j + r);
                    av.push(-coef);
                }
            }
            ai.push(row);
            aj.push(nu + k);
            av.push(-1.0);
            let dot = |g: [f64; 3], s: [f64; 3]| g[0] * s[0] + g[1] * s[1] + g[2] * s[2];
            let c = -h1 + rho * h0 + dt * dot(g1, sum_le_k)
                - if k > 0 {
                    rho * dt * dot(g0, sum_ubar_k)
                } else {
                    0.0
                };
            b.push(-c);
            row += 1;
            sum_ubar_k = sum_le_k;
        }
        let _ = xbar;
        // Slack >= 0.
        for k in 0..n {
            ai.push(row);
            aj.push(nu + k);
            av.push(-1.0);
            b.push(0.0);
            row += 1;
        }
        // Body-frame box at the linearization headings.
        let lim = self.config.limits;
        for k in 0..n {
            let (s, c) = xbar[k][2].sin_cos();
            let rows: [([f64; 3], f64); 6] = [
                ([c, s, 0.0], lim.vx[1]),
                ([-c, -s, 0.0], -lim.vx[0]),
                ([-s, c, 0.0], lim.vy),
                ([s, -c, 0.0], lim.vy),
                ([0.0, 0.0, 1.0], lim.wz),
                ([0.0, 0.0, -1.0], lim.wz),
            ];
            for (ri, (a, bound)) in rows.into_iter().enumerate() {
                // Fixed pattern: x-y entries for the first four rows, yaw for the last two.
                let cols: &[usize] = if ri < 4 { &[0, 1] } else { &[2] };
                for &r in cols {
                    ai.push(row);
                    aj.push(3 * k + r);
                    av.push(a[r]);
                }
                b.push(bound);
                row += 1;
            }
        }
        let a = CscMatrix::new_from_triplets(row, nz, ai, aj, av);
        let cones = [SupportedConeT::NonnegativeConeT(row)];
        let _ = &cones;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(50)
            .tol_gap_abs(1e-5)
            .tol_gap_rel(1e-5)
            .tol_feas(1e-5)
            .equilibrate_max_iter(3)
            .presolve_enable(false)
            .build()
            .ok()?;
        let reuse = match self.solver.as_mut() {
            Some(sol) => {
                sol.update_P(&p.nzval).is_ok()
                    && sol.update_q(&q).is_ok()
                    && sol.update_A(&a.nzval).is_ok()
                    && sol.update_b(&b).is_ok()
            }
            None => false,
        };
        if !reuse {
            self.solver = Some(DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?);
        }
        let solver = self.solver.as_mut()?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &solver.solution.x;
                let u = (0..n)
                    .map(|k| [x[3 * k], x[3 * k + 1], x[3 * k + 2]])
                    .collect();
                let slack = x[nu..].iter().copied().fold(0.0, f64::max);
                Some((u, slack))
            }
            _ => None,
        }
    }
}

/// The closed-form real-time filter (smooth "half-Sontag" universal formula) applied to
/// the MPC output at the current state:
/// a = w h + grad(h).u, b = grad(h)^T W^-1 grad(h), lambda = (-a + sqrt(a^2 + sigma b^2)) / (2 b),
/// u_f = u + lambda W^-1 grad(h). It leaves u alone when the CBF condition holds with margin.
pub fn realtime_filter(
    u: [f64; 3],
    h: f64,
    grad: [f64; 3],
    rate: f64,
    weights: [f64; 3],
    sigma: f64,
) -> [f64; 3] {
    let winv = [1.0 / weights[0], 1.0 / weights[1], 1.0 / weights[2]];
    let a = rate * h + grad[0] * u[0] + grad[1] * u[1] + grad[2] * u[2];
    let b: f64 = (0..3).map(|r| grad[r] * grad[r] * winv[r]).sum();
    if b < 1e-12 {
        return u;
    }
    let lambda = (-a + (a * a + sigma * b * b).sqrt()) / (2.0 * b);
    [
        u[0] + lambda * winv[0] * grad[0],
        u[1] + lambda * winv[1] * grad[1],
        u[2] + lambda * winv[2] * grad[2],
    ]
}
