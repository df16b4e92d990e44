//! Bezier curves in normalized time, as the gait library stores its references.
//!
//! A curve of degree M on tau in [0, 1]:
//!   y(tau) = sum_{j=0}^{M} a_j C(M, j) tau^j (1 - tau)^(M - j),
//!   dy/dtau = M sum_{j=0}^{M-1} (a_{j+1} - a_j) C(M-1, j) tau^j (1 - tau)^(M-1-j).
//! A domain of duration T maps time t to tau = t / T, so dy/dt = (dy/dtau) / T.
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Binomial coefficient.
fn choose(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// The M + 1 Bernstein polynomials of degree M at tau.
pub fn bernstein(m: usize, tau: f64) -> Vec<f64> {
    (0..=m)
        .map(|j| choose(m, j) * tau.powi(j as i32) * (1.0 - tau).powi((m - j) as i32))
        .collect()
}

/// Writes the M + 1 Bernstein polynomials of degree M at tau into `out` (no allocation).
pub fn bernstein_into(m: usize, tau: f64, out: &mut [f64]) {
    // de Casteljau-style recurrence: b_{j,k}(tau) built up degree by degree.
    out[0] = 1.0;
    for k in 1..=m {
        let mut prev = 0.0;
        for o in out.iter_mut().take(k) {
            let cur = *o;
            *o = prev + (1.0 - tau) * cur;
            prev = tau * cur;
        }
        out[k] = prev;
    }
}

/// A scalar Bezier curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bezier {
    /// Control points a_0..a_M.
    pub coeffs: Vec<f64>,
}

impl Bezier {
    /// Degree M.
    pub fn degree(&self) -> usize {
        self.coeffs.len() - 1
    }

    /// y from precomputed Bernstein values of this curve's degree (`bernstein_into`), so
    /// that many curves of one domain share one basis evaluation.
    #[inline]
    pub fn eval_basis(&self, basis: &[f64]) -> f64 {
        self.coeffs.iter().zip(basis).map(|(a, b)| a * b).sum()
    }

    /// y(tau).
    pub fn eval(&self, tau: f64) -> f64 {
        bernstein(self.degree(), tau)
            .iter()
            .zip(&self.coeffs)
            .map(|(b, a)| b * a)
            .sum()
    }

    /// dy/dtau.
    pub fn derivative(&self, tau: f64) -> f64 {
        let m = self.degree();
        if m == 0 {
            return 0.0;
        }
        let diffs: Vec<f64> = self.coeffs.windows(2).map(|w| w[1] - w[0]).collect();
        m as f64
            * bernstein(m - 1, tau)
                .iter()
                .zip(&diffs)
                .map(|(b, d)| b * d)
                .sum::<f64>()
    }

    /// Least-squares fit of degree `degree` to samples (tau_i, y_i) sorted in tau from 0 to
    /// 1, with the end points pinned to the first and last sample (so curves of adjacent
    /// domains meet) and a small second-difference penalty `reg` on the control points
    /// (it keeps the fit well posed with few samples).
    pub fn fit(samples: &[(f64, f64)], degree: usize, reg: f64) -> Bezier {
        assert!(
            samples.len() >= 2 && degree >= 1,
            "need two samples and degree >= 1"
        );
        let (y0, y1) = (samples[0].1, samples[samples.len() - 1].1);
        if degree == 1 {
            return Bezier {
                coeffs: vec![y0, y1],
            };
        }
        // Unknowns: a_1..a_{M-1}.
        let k = degree - 1;
        let rows = samples.len() + degree - 1;
        let mut a = DMatrix::<f64>::zeros(rows, k);
        let mut b = DVector::<f64>::zeros(rows);
        for (r, &(tau, y)) in samples.iter().enumerate() {
            let basis = bernstein(degree, tau);
            for j in 0..k {
                a[(r, j)] = basis[j + 1];
            }
            b[r] = y - basis[0] * y0 - basis[degree] * y1;
        }
        // Second differences a_{j-1} - 2 a_j + a_{j+1}, j = 1..M-1, scaled by sqrt(reg).
        let w = reg.sqrt();
        for j in 1..degree {
            let r = samples.len() + j - 1;
            for (offset, c) in [(-1i64, 1.0), (0, -2.0), (1, 1.0)] {
                let idx = j as i64 + offset;
                if idx == 0 {
                    b[r] -= w * c * y0;
                } else if idx == degree as i64 {
                    b[r] -= w * c * y1;
                } else {
                    a[(r, (idx - 1) as usize)] += w * c;
                }
            }
        }
        let x = a
            .clone()
            .svd(true, true)
            .solve(&b, 1e-12)
            .expect("SVD least squares");
        let mut coeffs = vec![y0];
        coeffs.extend(x.iter());
        coeffs.push(y1);
        Bezier { coeffs }
    }

    /// Largest |y(tau_i) - y_i| over the samples.
    pub fn max_error(&self, samples: &[(f64, f64)]) -> f64 {
        samples
            .iter()
            .map(|&(t, y)| (self.eval(t) - y).abs())
            .fold(0.0, f64::max)
    }
}
