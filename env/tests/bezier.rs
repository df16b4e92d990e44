//! Bezier fitting and evaluation.
use chase_env::bezier::{bernstein, Bezier};

#[test]
fn bernstein_is_a_partition_of_unity() {
    for tau in [0.0, 0.3, 0.77, 1.0] {
        let s: f64 = bernstein(5, tau).iter().sum();
        assert!((s - 1.0).abs() < 1e-12);
    }
}

#[test]
fn a_polynomial_of_the_same_degree_is_fitted_exactly_with_pinned_ends() {
    let f = |t: f64| 0.3 - 1.2 * t + 2.0 * t * t * t - 0.5 * t.powi(5);
    let samples: Vec<(f64, f64)> = (0..=15)
        .map(|k| k as f64 / 15.0)
        .map(|t| (t, f(t)))
        .collect();
    let b = Bezier::fit(&samples, 5, 0.0);
    assert!(b.max_error(&samples) < 1e-9, "{}", b.max_error(&samples));
    assert_eq!(b.coeffs[0], f(0.0));
    assert_eq!(*b.coeffs.last().unwrap(), f(1.0));
    // The derivative matches the analytic one.
    let df = |t: f64| -1.2 + 6.0 * t * t - 2.5 * t.powi(4);
    for t in [0.0, 0.25, 0.5, 1.0] {
        assert!((b.derivative(t) - df(t)).abs() < 1e-7);
    }
}

#[test]
fn few_samples_stay_well_posed_with_the_regularizer() {
    let samples = [(0.0, 0.0), (0.5, 1.0), (1.0, 0.0)];
    let b = Bezier::fit(&samples, 5, 1e-6);
    assert!(b.coeffs.iter().all(|c| c.is_finite()));
    assert!(b.max_error(&samples) < 1e-3);
}

#[test]
fn the_allocation_free_basis_matches_the_binomial_form() {
    use chase_env::bezier::bernstein_into;
    for m in [1, 3, 5, 7] {
        for tau in [0.0, 0.2, 0.5, 0.9, 1.0] {
            let mut b = [0.0; 16];
            bernstein_into(m, tau, &mut b[..=m]);
            let want = bernstein(m, tau);
            for (j, w) in want.iter().enumerate() {
                assert!((b[j] - w).abs() < 1e-14, "m {m} tau {tau} j {j}");
            }
        }
    }
}
