//! The constraints' curvature for the SQP's subproblem: a partitioned (block) damped BFGS
//! approximation of `sum_i lambda_i grad^2 c_i(x)`, the part of the Lagrangian Hessian that
//! the Gauss-Newton model `J_r' J_r` leaves out.
//!
//! Without it the model is exact only in the cost: along the constraints' tangent the SQP
//! converges linearly (the gait solves spend most of their iterations there, at
//! actual / predicted merit ratios of 0.3-0.4). The Hessian of the constraint term is a
//! sum of small dense blocks, one per *element*: the rows of `c` and `g` that touch the
//! same tangent variables (one node's inverse dynamics touches that node's `q, v, a, u`
//! and forces, and nothing else), so it is approximated element by element (Griewank and
//! Toint's partitioned quasi-Newton updates, as multiple-shooting SQP codes do), each
//! block updated with its own secant pair after an accepted step:
//!
//! ```text
//! s_e = D^-1 dx |_e,     y_e = D (J(x+)' lambda - J(x)' lambda) |_e,
//! B_e+ = B_e + y y' / (s' y) - (B_e s)(B_e s)' / (s' B_e s)     (damped, Powell)
//! ```
//!
//! in the subproblem's scaled coordinates (`dx = D d`). `lambda` is the subproblem's dual
//! for the rows (`c + J dx = 0` and `g + J dx <= 0`). Powell's damping keeps every block
//! positive definite (the subproblem stays convex): when `s' y < 0.2 s' B s`, `y` is
//! replaced by `theta y + (1 - theta) B s` with `theta = 0.8 s'Bs / (s'Bs - s'y)`. A block
//! starts at zero (pure Gauss-Newton) and its first update is the rank-one `y y' / s' y`
//! when `s' y > 0`. Elements wider than `max_block` variables are left out (their dense
//! block would fill the subproblem's factorization).
use crate::sqp::{Evaluation, Triplets};
use std::collections::HashMap;

/// One element: a set of constraint rows and the tangent variables they touch, with its
/// dense curvature block (row-major, `cols.len()` squared, scaled coordinates).
#[derive(Debug, Clone)]
struct Element {
    /// Tangent indices, ascending.
    cols: Vec<usize>,
    /// The block `B_e`.
    block: Vec<f64>,
}

/// Block approximations of the constraints' curvature.
#[derive(Debug, Clone)]
pub struct ConstraintCurvature {
    elements: Vec<Element>,
    /// Groups of tangent indices no element holds two of (a greedy coloring), perturbed
    /// together by [`ConstraintCurvature::set_exact`].
    colors: Vec<Vec<usize>>,
    /// Element of each equality row, then of each inequality row (None: left out).
    element_of_row: Vec<Option<usize>>,
    n: usize,
    /// Updates applied and skipped (no positive curvature to learn), for reports.
    pub updates: usize,
    /// Updates skipped.
    pub skipped: usize,
}

/// The column support of every row of `t` (rows `0..m`), ascending.
fn supports(t: &Triplets, m: usize) -> Vec<Vec<usize>> {
    let mut s: Vec<Vec<usize>> = vec![vec![]; m];
    for (&r, &c) in t.rows.iter().zip(&t.cols) {
        s[r].push(c);
    }
    for row in &mut s {
        row.sort_unstable();
        row.dedup();
    }
    s
}

impl ConstraintCurvature {
    /// Elements from the Jacobians' sparsity at the first point: rows with the same column
    /// support share one element; a support wider than `max_block`, or empty, has none.
    pub fn new(ev: &Evaluation, n: usize, max_block: usize) -> ConstraintCurvature {
        let mut rows = supports(&ev.eq_jac, ev.eq.len());
        rows.extend(supports(&ev.ineq_jac, ev.ineq.len()));
        let mut index: HashMap<Vec<usize>, usize> = HashMap::new();
        let mut elements = vec![];
        let element_of_row = rows
            .into_iter()
            .map(|cols| {
                if cols.is_empty() || cols.len() > max_block {
                    return None;
                }
                let next = elements.len();
                let e = *index.entry(cols.clone()).or_insert(next);
                if e == next {
                    let k = cols.len();
                    elements.push(Element {
                        cols,
                        block: vec![0.0; k * k],
                    });
                }
                Some(e)
            })
            .collect();
        // Greedy coloring of the columns: two columns of one element never share a color.
        let mut of_col: Vec<Vec<usize>> = vec![vec![]; n];
        for (e, el) in elements.iter().enumerate() {
            for &c in &el.cols {
                of_col[c].push(e);
            }
        }
        let mut color_of = vec![usize::MAX; n];
        let mut colors: Vec<Vec<usize>> = vec![];
        let mut taken = vec![];
        for c in 0..n {
            if of_col[c].is_empty() {
                continue;
            }
            taken.clear();
            for &e in &of_col[c] {
                taken.extend(
                    elements[e]
                        .cols
                        .iter()
                        .map(|&o| color_of[o])
                        .filter(|&k| k != usize::MAX),
                );
            }
            taken.sort_unstable();
            taken.dedup();
            let k = (0..).find(|k| taken.binary_search(k).is_err()).unwrap_or(0);
            if k == colors.len() {
                colors.push(vec![]);
            }
            colors[k].push(c);
            color_of[c] = k;
        }
        ConstraintCurvature {
            elements,
            colors,
            element_of_row,
            n,
            updates: 0,
            skipped: 0,
        }
    }

    /// Number of column groups (problem evaluations per [`ConstraintCurvature::set_exact`]).
    pub fn num_colors(&self) -> usize {
        self.colors.len()
    }

    /// Replaces every block by the finite-difference Hessian of `lambda' c` over its
    /// element, projected onto the positive semidefinite cone (eigenvalues below 0 set to
    /// 0, as acados's "project" regularization does per stage):
    /// `H_e[:, k] = D (J(x + h D e_k)' lambda - J(x)' lambda) / h`, one evaluation of the
    /// Jacobians per color (`eval_at(dx)` evaluates them at `x` moved by the tangent step
    /// `dx`), then symmetrized, all in scaled coordinates.
    pub fn set_exact(
        &mut self,
        ev: &Evaluation,
        lambda: &[f64],
        scale: &[f64],
        h: f64,
        eval_at: impl Fn(&[f64]) -> Evaluation + Sync,
    ) {
        if lambda.len() != self.element_of_row.len() {
            return;
        }
        let g0 = self.element_gradients(ev, lambda);
        let mut raw: Vec<Vec<f64>> = self
            .elements
            .iter()
            .map(|e| vec![0.0; e.cols.len() * e.cols.len()])
            .collect();
        for color in &self.colors {
            let mut dx = vec![0.0; self.n];
            for &c in color {
                dx[c] = h * scale[c];
            }
            let g = self.element_gradients(&eval_at(&dx), lambda);
            for (e, el) in self.elements.iter().enumerate() {
                let k = el.cols.len();
                // At most one column of the element is in this color.
                let Some(j) = el.cols.iter().position(|c| dx[*c] != 0.0) else {
                    continue;
                };
                for i in 0..k {
                    raw[e][i * k + j] = scale[el.cols[i]] * (g[e][i] - g0[e][i]) / h;
                }
            }
        }
        for (el, h) in self.elements.iter_mut().zip(raw) {
            let k = el.cols.len();
            let m = nalgebra::DMatrix::from_fn(k, k, |i, j| 0.5 * (h[i * k + j] + h[j * k + i]));
            let eig = m.symmetric_eigen();
            let mut block = vec![0.0; k * k];
            for (l, &w) in eig.eigenvalues.iter().enumerate() {
                if !w.is_finite() || w <= 0.0 {
                    continue;
                }
                let v = eig.eigenvectors.column(l);
                for i in 0..k {
                    for j in 0..k {
                        block[i * k + j] += w * v[i] * v[j];
                    }
                }
            }
            el.block = block;
        }
        self.updates += 1;
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.elements.len()
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.elements.is_empty()
    }

    /// `J' lambda` restricted to each element's rows, per element (tangent coordinates,
    /// the element's columns).
    fn element_gradients(&self, ev: &Evaluation, lambda: &[f64]) -> Vec<Vec<f64>> {
        let me = ev.eq.len();
        let mut out: Vec<Vec<f64>> = self
            .elements
            .iter()
            .map(|e| vec![0.0; e.cols.len()])
            .collect();
        let mut add = |t: &Triplets, row0: usize| {
            for ((&r, &c), &v) in t.rows.iter().zip(&t.cols).zip(&t.vals) {
                let Some(e) = self.element_of_row.get(row0 + r).copied().flatten() else {
                    continue;
                };
                let l = lambda[row0 + r];
                if l == 0.0 {
                    continue;
                }
                if let Ok(k) = self.elements[e].cols.binary_search(&c) {
                    out[e][k] += v * l;
                }
            }
        };
        add(&ev.eq_jac, 0);
        add(&ev.ineq_jac, me);
        out
    }

    /// The damped BFGS update of every block after the step `dx` (tangent coordinates, the
    /// whole step taken) from `old` to `new`, with the multipliers `lambda` (equalities,
    /// then inequalities) of the subproblem that gave the step.
    pub fn update(
        &mut self,
        old: &Evaluation,
        new: &Evaluation,
        lambda: &[f64],
        dx: &[f64],
        scale: &[f64],
    ) {
        if lambda.len() != self.element_of_row.len() || dx.len() != self.n {
            return;
        }
        let g_old = self.element_gradients(old, lambda);
        let g_new = self.element_gradients(new, lambda);
        for (e, (go, gn)) in self.elements.iter_mut().zip(g_old.iter().zip(&g_new)) {
            let k = e.cols.len();
            let s: Vec<f64> = e.cols.iter().map(|&c| dx[c] / scale[c]).collect();
            let mut y: Vec<f64> = e
                .cols
                .iter()
                .zip(go.iter().zip(gn))
                .map(|(&c, (a, b))| (b - a) * scale[c])
                .collect();
            let bs: Vec<f64> = (0..k)
                .map(|i| (0..k).map(|j| e.block[i * k + j] * s[j]).sum())
                .collect();
            let sbs: f64 = s.iter().zip(&bs).map(|(a, b)| a * b).sum();
            let mut sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
            let ss: f64 = s.iter().map(|a| a * a).sum();
            let yy: f64 = y.iter().map(|a| a * a).sum();
            let tiny = 1e-12 * ss.sqrt() * yy.sqrt().max(1e-300);
            if sbs <= 1e-14 * ss {
                // An empty block (or one blind to s): start it when the curvature is
                // positive along s.
                if sy > tiny && sy > 0.0 {
                    for i in 0..k {
                        for j in 0..k {
                            e.block[i * k + j] += y[i] * y[j] / sy;
                        }
                    }
                    self.updates += 1;
                } else {
                    self.skipped += 1;
                }
                continue;
            }
            if sy < 0.2 * sbs {
                let theta = 0.8 * sbs / (sbs - sy);
                for (yi, bsi) in y.iter_mut().zip(&bs) {
                    *yi = theta * *yi + (1.0 - theta) * bsi;
                }
                sy = s.iter().zip(&y).map(|(a, b)| a * b).sum();
            }
            if !sy.is_finite() || sy <= 0.0 {
                self.skipped += 1;
                continue;
            }
            for i in 0..k {
                for j in 0..k {
                    e.block[i * k + j] += y[i] * y[j] / sy - bs[i] * bs[j] / sbs;
                }
            }
            self.updates += 1;
        }
    }

    /// The blocks' upper triangles as entries of the subproblem's (scaled) Hessian.
    pub fn push_upper(&self, p: &mut Triplets) {
        for e in &self.elements {
            let k = e.cols.len();
            for i in 0..k {
                for j in i..k {
                    // Symmetrized: the update keeps the block symmetric up to rounding.
                    let v = 0.5 * (e.block[i * k + j] + e.block[j * k + i]);
                    let (a, b) = (e.cols[i], e.cols[j]);
                    p.push(a.min(b), a.max(b), v);
                }
            }
        }
    }

    /// `1/2 d' B d` for the scaled step `d`.
    pub fn quadratic(&self, d: &[f64]) -> f64 {
        let mut q = 0.0;
        for e in &self.elements {
            let k = e.cols.len();
            for i in 0..k {
                let di = d[e.cols[i]];
                if di == 0.0 {
                    continue;
                }
                for j in 0..k {
                    q += di * e.block[i * k + j] * d[e.cols[j]];
                }
            }
        }
        0.5 * q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rows on (0, 1) and one on (2,): two elements; a row wider than the cap has none.
    #[test]
    fn rows_with_one_support_share_an_element() {
        let mut ev = Evaluation {
            eq: vec![0.0; 3],
            ineq: vec![0.0],
            ..Evaluation::default()
        };
        ev.eq_jac.push(0, 0, 1.0);
        ev.eq_jac.push(0, 1, 1.0);
        ev.eq_jac.push(1, 1, 2.0);
        ev.eq_jac.push(1, 0, 3.0);
        ev.eq_jac.push(2, 2, 1.0);
        for c in 0..3 {
            ev.ineq_jac.push(0, c, 1.0);
        }
        let cc = ConstraintCurvature::new(&ev, 3, 2);
        assert_eq!(cc.len(), 2);
        assert_eq!(cc.element_of_row, vec![Some(0), Some(0), Some(1), None]);
    }

    /// For c(x) = 1/2 x' A x with lambda = 1 the secant pair is exact: after updates along
    /// two A-conjugate directions the block is A (BFGS's hereditary property), and a third
    /// step leaves it there.
    #[test]
    fn the_block_learns_a_quadratic_constraints_hessian() {
        let a = [[2.0, 0.5], [0.5, 1.0]];
        let eval = |x: [f64; 2]| {
            let mut ev = Evaluation {
                eq: vec![
                    0.5 * (a[0][0] * x[0] * x[0]
                        + 2.0 * a[0][1] * x[0] * x[1]
                        + a[1][1] * x[1] * x[1]),
                ],
                ..Evaluation::default()
            };
            ev.eq_jac.push(0, 0, a[0][0] * x[0] + a[0][1] * x[1]);
            ev.eq_jac.push(0, 1, a[1][0] * x[0] + a[1][1] * x[1]);
            ev
        };
        let scale = [1.0, 1.0];
        let mut x = [1.0, 1.0];
        let mut cc = ConstraintCurvature::new(&eval(x), 2, 10);
        for dx in [[0.3, 0.0], [0.05, -0.2], [0.1, 0.1]] {
            let x1 = [x[0] + dx[0], x[1] + dx[1]];
            cc.update(&eval(x), &eval(x1), &[1.0], &dx, &scale);
            x = x1;
        }
        let b = &cc.elements[0].block;
        for i in 0..2 {
            for j in 0..2 {
                assert!((b[i * 2 + j] - a[i][j]).abs() < 1e-9, "{b:?}");
            }
        }
        assert!((cc.quadratic(&[1.0, 0.0]) - 1.0).abs() < 1e-9);
    }

    /// Negative curvature is damped away: the block stays positive semidefinite.
    #[test]
    fn negative_curvature_keeps_the_block_positive() {
        let eval = |x: [f64; 1]| {
            let mut ev = Evaluation {
                eq: vec![-0.5 * x[0] * x[0]],
                ..Evaluation::default()
            };
            ev.eq_jac.push(0, 0, -x[0]);
            ev
        };
        let mut cc = ConstraintCurvature::new(&eval([1.0]), 1, 4);
        cc.update(&eval([1.0]), &eval([1.5]), &[1.0], &[0.5], &[1.0]);
        assert_eq!(cc.updates, 0);
        assert_eq!(cc.skipped, 1);
        assert_eq!(cc.elements[0].block, vec![0.0]);
    }
}
