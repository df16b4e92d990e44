//! CBF-constrained MPC in (x, y, yaw), solved by SQP with clarabel.
//!
//! The robot answers a command u (world frame) through the response model of
//! [`ResponseModel`]: a first-order lag with steady-state gains G (body-frame gains
//! (g_x, g_y) on the velocity, g_yaw on the yaw rate),
//!
//!   v_k = beta v_{k-1} + (1 - beta) G(psi_k) u_k,   x_{k+1} = x_k + dt v_k,
//!   beta = exp(-dt / T),  v_{-1} = the model's velocity from the commands already sent,
//!
//! so `T = 0`, `G = I` is the single integrator x_{k+1} = x_k + dt u_k. The states are
//! eliminated,
//!
//!   x_{k+1} = x_0 + dt v_{-1} sum_{i<=k} beta^{i+1} + dt sum_{j<=k} (1 - beta^{k-j+1}) G_j u_j,
//!
//! so the decision vector is z = (u_0..u_{N-1}, s_1..s_N):
//!
//!   min  sum_k w_k (u_k - u_d)^T W_k (u_k - u_d) + mu sum_k s_k,   w_{N-1} = 2,
//!        W_k = blockdiag(R(psi_k) diag(p_x, p_y) R(psi_k)^T, p_yaw)
//!   s.t. h(x_{k+1}) + s_{k+1} >= b(h(x_k))                          (discrete CBF)
//!        b(h) = rho h,  rho = exp(-w_n dt), or with a braking limit a
//!        b(h) = max(rho h, h - dt sqrt(2 a h))  (h > 0)
//!        s >= 0                                                   (L1 slack: always feasible)
//!        R(psi_k)^T u_k within the policy's body-frame velocity limits (the forward one
//!        from the robot's forward floor up, with `plan_at_forward_floor`),
//!        |yaw rate_k| <= min(w_max, a_turn / v_k)                   (turning envelope)
//!
//! with v_k the larger of the linearization input's forward speed and the model's
//! forward speed left after k + 1 steps of the lag, |v_{-1}| beta^{k+1}.
//!
//! The CBF rows are linearized at the previous iterate; each SQP iteration is one clarabel
//! QP, followed by a line search on the linearization point that maximizes
//! sum_k min(0, h(x_{k+1}) - b(h(x_k))) of the true h.
//!
//! The braking limit: h reads as a distance (m), and a robot that brakes at only `a` m/s^2
//! must approach no faster than sqrt(2 a h), the speed it can shed over the distance left.
//! The class-K function of the CBF is then alpha(h) = min(w_n h, sqrt(2 a h)): the linear
//! rate near obstacles, the braking limit far from them (past h* = 2 a dt^2 / (1 - rho)^2
//! in discrete time, 0.64 m at a = 1, w_n = 2, dt = 0.125).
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
    /// Deceleration the robot can brake at (m/s^2): the approach to an obstacle is held to
    /// sqrt(2 a h) as well as w_n h (see the module doc). 0: no braking limit.
    pub braking_decel: f64,
    /// Weights (p_x, p_y, p_yaw) on the deviation from the nominal command.
    pub weights: [f64; 3],
    /// L1 penalty on the CBF slack.
    pub slack_penalty: f64,
    /// SQP iterations per tick.
    pub sqp_iterations: usize,
    /// Body-frame velocity limits.
    pub limits: VelocityLimits,
    /// How the robot answers a command, for the prediction.
    pub response: ResponseModel,
    /// Plan at the robot's forward floor ([`CbfMpc::set_forward_floor`], from
    /// `VelocityDriven::forward_floor`): the horizon's body-frame forward speed is held
    /// at or above it, the candidates of the linearization with it, and the response model
    /// hears a slower command as the floor. A policy set's running policy hears a brake to
    /// a stop as 1.1 m/s until the set hands over to walking (1.5 s later on the G1's
    /// stack), so a plan that brakes to avoid an obstacle ahead runs into it; at the floor
    /// the plan steers round it instead. The real-time filter after the MPC still brakes
    /// below the floor, which is what starts the handover. false (the default): the
    /// horizon's forward speed starts at `limits.vx[0]`.
    #[serde(default)]
    pub plan_at_forward_floor: bool,
}

impl MpcConfig {
    /// The discrete CBF's bound b(h) with its constants evaluated once.
    pub fn cbf_bound(&self) -> CbfBound {
        CbfBound {
            rho: (-self.cbf_rate * self.dt).exp(),
            dt: self.dt,
            decel: self.braking_decel,
        }
    }
}

/// The discrete CBF's lower bound on the next step's h (module doc): `rho h`, or with a
/// braking limit `max(rho h, h - dt sqrt(2 a h))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CbfBound {
    rho: f64,
    dt: f64,
    decel: f64,
}

impl CbfBound {
    /// b(h) and its slope b'(h).
    pub fn next(&self, h: f64) -> (f64, f64) {
        let a = self.decel;
        if a > 0.0 && h > 0.0 {
            let root = (2.0 * a * h).sqrt();
            let braking = h - self.dt * root;
            if braking > self.rho * h {
                return (braking, 1.0 - self.dt * a / root);
            }
        }
        (self.rho * h, self.rho)
    }

    /// `sum_k min(0, h_{k+1} - b(h_k))` along a predicted sequence of h: 0 when every
    /// step satisfies the CBF.
    pub fn violation(&self, hs: &[f64]) -> f64 {
        hs.windows(2)
            .map(|w| (w[1] - self.next(w[0]).0).min(0.0))
            .sum()
    }
}

/// The continuous class-K function of a CBF at rate `rate` with braking limit `decel`:
/// `alpha(h) = min(rate h, sqrt(2 decel h))` for h > 0 and `decel > 0`, else `rate h`.
pub fn class_k(h: f64, rate: f64, decel: f64) -> f64 {
    if decel > 0.0 && h > 0.0 {
        (rate * h).min((2.0 * decel * h).sqrt())
    } else {
        rate * h
    }
}

/// The robot's answer to a body-frame command, as the MPC predicts it: the velocity
/// approaches `G u` with time constant `lag_s`, `G = diag(g_x, g_y, g_yaw)` in the body
/// frame. The kinematic stand-in is `gains = [1, 1, 1]`, `lag_s = 0`; a trained policy
/// follows a lateral or yaw-rate step only in part and a forward change late, and a
/// prediction that ignores that plans dodges the robot cannot make.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ResponseModel {
    /// Steady-state share of the command realized (forward, lateral, yaw rate).
    pub gains: [f64; 3],
    /// First-order time constant (s); 0 is an immediate answer.
    pub lag_s: f64,
}

impl Default for ResponseModel {
    fn default() -> Self {
        ResponseModel {
            gains: [1.0; 3],
            lag_s: 0.0,
        }
    }
}

impl ResponseModel {
    /// `beta = exp(-dt / T)` (0 when T = 0).
    pub fn beta(&self, dt: f64) -> f64 {
        if self.lag_s > 0.0 {
            (-dt / self.lag_s).exp()
        } else {
            0.0
        }
    }

    /// `G` in the world frame at heading `yaw`: `R diag(g_x, g_y) R^T` and `g_yaw`.
    pub fn world_gain(&self, yaw: f64) -> [[f64; 3]; 3] {
        let [gx, gy, gw] = self.gains;
        let (s, c) = yaw.sin_cos();
        [
            [c * c * gx + s * s * gy, c * s * (gx - gy), 0.0],
            [c * s * (gx - gy), s * s * gx + c * c * gy, 0.0],
            [0.0, 0.0, gw],
        ]
    }

    /// One step of the lag: `v <- beta v + (1 - beta) G(yaw) u`.
    pub fn step(&self, v: [f64; 3], u: [f64; 3], yaw: f64, dt: f64) -> [f64; 3] {
        let beta = self.beta(dt);
        let gu = mat_vec(&self.world_gain(yaw), u);
        [
            beta * v[0] + (1.0 - beta) * gu[0],
            beta * v[1] + (1.0 - beta) * gu[1],
            beta * v[2] + (1.0 - beta) * gu[2],
        ]
    }

    /// Why the model is unusable, if it is: gains must be positive and finite, the lag
    /// finite and >= 0.
    pub fn check(&self) -> Result<(), String> {
        if !self.gains.iter().all(|g| g.is_finite() && *g > 0.0) {
            return Err(format!("gains must be positive, got {:?}", self.gains));
        }
        if !(self.lag_s.is_finite() && self.lag_s >= 0.0) {
            return Err(format!("lag_s must be finite and >= 0, got {}", self.lag_s));
        }
        Ok(())
    }
}

fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `m^T v`.
fn mat_t_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            steps: 8,
            dt: 0.125,
            cbf_rate: 2.0,
            braking_decel: 0.0,
            weights: [3.0, 3.0, 1.0],
            slack_penalty: 1e4,
            sqp_iterations: 1,
            limits: VelocityLimits::default(),
            response: ResponseModel::default(),
            plan_at_forward_floor: false,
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
    /// The response model's velocity (world frame) from the commands sent so far.
    v_model: [f64; 3],
    /// The robot's forward floor (m/s; 0 unless `plan_at_forward_floor`).
    floor: f64,
    solver: Option<DefaultSolver<f64>>,
}

impl std::fmt::Debug for CbfMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CbfMpc")
            .field("config", &self.config)
            .finish()
    }
}

/// The predicted states x_0..x_N of input sequence `u` from `x0` with model velocity `v0`.
fn rollout(x0: Pose2, v0: [f64; 3], u: &[[f64; 3]], dt: f64, m: &ResponseModel) -> Vec<[f64; 3]> {
    let mut x = vec![[x0.x, x0.y, x0.yaw]];
    let mut v = v0;
    for uk in u {
        let l = *x.last().unwrap();
        v = m.step(v, *uk, l[2], dt);
        x.push([l[0] + dt * v[0], l[1] + dt * v[1], l[2] + dt * v[2]]);
    }
    x
}

impl CbfMpc {
    /// A new MPC; the first tick warm-starts from the nominal command.
    pub fn new(config: MpcConfig) -> CbfMpc {
        CbfMpc {
            config,
            u_prev: vec![],
            v_model: [0.0; 3],
            floor: 0.0,
            solver: None,
        }
    }

    /// Sets the robot's forward floor (m/s; `VelocityDriven::forward_floor`) for the next
    /// ticks; ignored (kept 0) without `plan_at_forward_floor`.
    pub fn set_forward_floor(&mut self, floor: f64) {
        self.floor = if self.config.plan_at_forward_floor && floor.is_finite() {
            floor.max(0.0)
        } else {
            0.0
        };
    }

    /// The body-frame forward speeds the plan may use: `limits.vx` with its lower end
    /// raised to the forward floor (not past the upper end).
    pub fn forward_range(&self) -> [f64; 2] {
        let [lo, hi] = self.config.limits.vx;
        [lo.max(self.floor.min(hi)), hi]
    }

    /// `u` (world frame) with its body-frame forward speed at heading `yaw` raised to the
    /// forward floor.
    fn at_floor(&self, u: [f64; 3], yaw: f64) -> [f64; 3] {
        let lo = self.forward_range()[0];
        let b = BodyCommand::from_world(u, yaw);
        if b.vx >= lo {
            u
        } else {
            BodyCommand { vx: lo, ..b }.to_world(yaw)
        }
    }

    /// Advances the response model by `dt` under the command `sent` (body frame) at
    /// heading `yaw`: call once per control tick with what was sent to the robot (heard
    /// at the forward floor if slower).
    pub fn observe_sent(&mut self, sent: BodyCommand, yaw: f64, dt: f64) {
        let u = self.at_floor(sent.to_world(yaw), yaw);
        self.v_model = self.config.response.step(self.v_model, u, yaw, dt);
    }

    /// The response model's velocity (world frame: x_dot, y_dot, yaw_dot).
    pub fn model_velocity(&self) -> [f64; 3] {
        self.v_model
    }

    /// The response model's forward speed at heading `yaw` (m/s): the speed the robot
    /// still has, for the turning envelope.
    pub fn model_forward_speed(&self, yaw: f64) -> f64 {
        BodyCommand::from_world(self.v_model, yaw).vx
    }

    /// The gradient of `h` as seen by a command at heading `yaw`: `G(yaw)^T grad`, so that
    /// `grad . (G u)` (the steady-state rate of h) is `(G^T grad) . u`.
    pub fn command_gradient(&self, grad: [f64; 3], yaw: f64) -> [f64; 3] {
        mat_t_vec(&self.config.response.world_gain(yaw), grad)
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
        let bound = self.config.cbf_bound();
        let model = self.config.response;
        let v0 = self.v_model;
        // Linearization point: the previous sequence shifted by one step, the nominal, or
        // standing still, whichever violates the nonlinear CBF least. Linearizing along a
        // rollout that passes through an obstacle would read gradients from its far side;
        // standing still keeps h constant and so always satisfies the CBF.
        let cbf_score = |u: &[[f64; 3]]| {
            let xs = rollout(x0, v0, u, dt, &model);
            let hs: Vec<f64> = xs.iter().map(|x| h.value(x[0], x[1], x[2])).collect();
            bound.violation(&hs)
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
        // At the floor the robot cannot stand still: each candidate's forward speed is
        // raised to it (at the start's heading; the QP then holds it at each step's).
        if self.floor > 0.0 {
            for c in &mut candidates {
                for u in c.iter_mut() {
                    *u = self.at_floor(*u, x0.yaw);
                }
            }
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
            let xbar = rollout(x0, v0, &ubar, dt, &model);
            let lin: Vec<(f64, [f64; 3])> = xbar
                .iter()
                .map(|x| h.value_and_gradient(x[0], x[1], x[2]))
                .collect();
            match self.qp(&xbar, &lin, &ubar, ud) {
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
                        let xs = rollout(x0, v0, &cand, dt, &model);
                        let hs: Vec<f64> = xs.iter().map(|x| h.value(x[0], x[1], x[2])).collect();
                        let score = bound.violation(&hs);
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
                    let sat = self
                        .config
                        .limits
                        .saturate_at(nominal, self.model_forward_speed(x0.yaw));
                    out.u0 = self.at_floor(sat.to_world(x0.yaw), x0.yaw);
                    break;
                }
            }
        }
        let xs = rollout(x0, v0, &ubar, dt, &model);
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
        // CBF rows, for k = 0..N-1 on x_{k+1}, with b(h0 + d) ~ b0 + rho d (rho = b'(h0)):
        // h1 + a1.(u - ubar) + s >= b0 + rho a0.(u - ubar),
        // a1_j = dt (1 - beta^{k-j+1}) G_j^T g1 (j <= k), a0_j = dt (1 - beta^{k-j}) G_j^T g0
        // (j < k); as a row, -sum_j (a1_j - rho a0_j).u_j - s <= h1 - b0 - sum_j (..).ubar_j.
        let model = self.config.response;
        let beta = model.beta(dt);
        let bound = self.config.cbf_bound();
        let gains: Vec<[[f64; 3]; 3]> = (0..n).map(|j| model.world_gain(xbar[j][2])).collect();
        for k in 0..n {
            let (h1, g1) = lin[k + 1];
            let (h0, g0) = lin[k];
            let (b0, rho) = bound.next(h0);
            let mut rhs = h1 - b0;
            for j in 0..=k {
                let a1 = mat_t_vec(&gains[j], g1);
                let w1 = dt * (1.0 - beta.powi((k - j + 1) as i32));
                let a0 = mat_t_vec(&gains[j], g0);
                let w0 = if j < k {
                    dt * (1.0 - beta.powi((k - j) as i32))
                } else {
                    0.0
                };
                for r in 0..3 {
                    let coef = w1 * a1[r] - rho * w0 * a0[r];
                    ai.push(row);
                    aj.push(3 * j + r);
                    av.push(-coef);
                    rhs -= coef * ubar[j][r];
                }
            }
            ai.push(row);
            aj.push(nu + k);
            av.push(-1.0);
            b.push(rhs);
            row += 1;
        }
        // Slack >= 0.
        for k in 0..n {
            ai.push(row);
            aj.push(nu + k);
            av.push(-1.0);
            b.push(0.0);
            row += 1;
        }
        // Body-frame box at the linearization headings; the yaw rate within the turning
        // envelope at the larger of the linearization input's forward speed and the model
        // speed left after k + 1 steps of the lag.
        let lim = self.config.limits;
        let [vx_lo, vx_hi] = self.forward_range();
        let beta = self.config.response.beta(self.config.dt);
        let v0 = self.model_forward_speed(xbar[0][2]).abs();
        for k in 0..n {
            let (s, c) = xbar[k][2].sin_cos();
            let speed = (c * ubar[k][0] + s * ubar[k][1])
                .abs()
                .max(v0 * beta.powi(k as i32 + 1));
            let wz = lim.wz_max(speed);
            let rows: [([f64; 3], f64); 6] = [
                ([c, s, 0.0], vx_hi),
                ([-c, -s, 0.0], -vx_lo),
                ([-s, c, 0.0], lim.vy),
                ([s, -c, 0.0], lim.vy),
                ([0.0, 0.0, 1.0], wz),
                ([0.0, 0.0, -1.0], wz),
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
/// a = alpha(h) + grad(h).u, b = grad(h)^T W^-1 grad(h), lambda = (-a + sqrt(a^2 + sigma b^2)) / (2 b),
/// u_f = u + lambda W^-1 grad(h), with `alpha_h` = alpha(h) the class-K function's value
/// (`w h`, or [`class_k`] with a braking limit). It leaves u alone when the CBF condition
/// holds with margin.
pub fn realtime_filter(
    u: [f64; 3],
    alpha_h: f64,
    grad: [f64; 3],
    weights: [f64; 3],
    sigma: f64,
) -> [f64; 3] {
    let winv = [1.0 / weights[0], 1.0 / weights[1], 1.0 / weights[2]];
    let a = alpha_h + grad[0] * u[0] + grad[1] * u[1] + grad[2] * u[2];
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
