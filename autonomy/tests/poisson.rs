//! The Poisson safety function against closed forms and its own invariants.
use chase_autonomy::map::{MapConfig, OccupancyMap};
use chase_autonomy::poisson::{Forcing, PoissonConfig, PoissonSafety};

fn map_with(f: impl Fn(f64, f64) -> bool) -> OccupancyMap {
    let cfg = MapConfig {
        size_m: 6.0,
        resolution: 0.05,
        ..MapConfig::default()
    };
    let mut map = OccupancyMap::new(cfg, 0.0, 0.0).unwrap();
    let n = map.frame.n;
    for j in 0..n {
        for i in 0..n {
            let (x, y) = map.frame.center(i, j);
            map.occupied[j * n + i] = f(x, y);
        }
    }
    map
}

/// A point-sized footprint: no inflation, so the obstacle is exactly the occupied cells.
fn point_robot(sweeps: usize) -> PoissonConfig {
    PoissonConfig {
        yaw_slices: 1,
        footprint_length: 0.001,
        footprint_width: 0.001,
        inflation: 1.0,
        max_sweeps: sweeps,
        tolerance: 1e-7,
        ..PoissonConfig::default()
    }
}

/// Worst error against the radial solution on an annulus at cell size `res`.
fn annulus_error(res: f64) -> (f64, f64) {
    // Free space between a disc of radius 0.5 and a circle of radius 2.5; laplacian h = f.
    let (r0, r1, f) = (0.5, 2.5, -2.0);
    let cfg = MapConfig {
        size_m: 6.0,
        resolution: res,
        ..MapConfig::default()
    };
    let mut map = OccupancyMap::new(cfg, 0.0, 0.0).unwrap();
    let n = map.frame.n;
    for j in 0..n {
        for i in 0..n {
            let (x, y) = map.frame.center(i, j);
            let r = (x * x + y * y).sqrt();
            map.occupied[j * n + i] = r <= r0 || r >= r1;
        }
    }
    let mut cfg = point_robot(50_000);
    cfg.omega = 2.0 / (1.0 + (std::f64::consts::PI / n as f64).sin());
    let mut p = PoissonSafety::new(cfg, map.frame);
    let st = p.solve(&map, Forcing::Constant(f));
    assert!(st.final_update < 1e-6, "did not converge: {st:?}");
    // Dirichlet cells are the free cells touching the obstacle: the boundary sits about one
    // cell inside the free space.
    let (a, b) = (r0 + res, r1 - res);
    let c = -f / 4.0 * (b * b - a * a) / (b / a).ln();
    let exact = |r: f64| f / 4.0 * (r * r - a * a) + c * (r / a).ln();
    let peak = (0..100)
        .map(|k| exact(a + (b - a) * k as f64 / 99.0))
        .fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for k in 1..20 {
        let r = a + (b - a) * k as f64 / 20.0;
        for ang in [0.0, 0.7, 2.0, 4.0] {
            let h = p.value(r * f64::cos(ang), r * f64::sin(ang), 0.0);
            worst = worst.max((h - exact(r)).abs());
        }
    }
    (worst, peak)
}

#[test]
fn annulus_matches_the_radial_solution_and_converges_with_the_grid() {
    let (coarse, peak) = annulus_error(0.05);
    let (fine, _) = annulus_error(0.025);
    println!("annulus: peak {peak:.4}, worst error {coarse:.4} at 5 cm, {fine:.4} at 2.5 cm");
    // The staircase boundary is the error source: about one cell of 2 m.
    assert!(coarse < 0.05 * peak, "{coarse} vs peak {peak}");
    assert!(
        fine < 0.6 * coarse,
        "no convergence with the grid: {fine} vs {coarse}"
    );
}

#[test]
fn h_is_positive_outside_zero_on_the_boundary_negative_inside() {
    let map = map_with(|x, y| ((x - 0.5).powi(2) + y * y).sqrt() < 0.4);
    let mut p = PoissonSafety::new(point_robot(20_000), map.frame);
    p.solve(&map, Forcing::AverageFlux);
    let n = map.frame.n;
    let vals = p.slice_values(0);
    for j in 1..n - 1 {
        for i in 1..n - 1 {
            let (x, y) = map.frame.center(i, j);
            let d = ((x - 0.5).powi(2) + y * y).sqrt();
            let v = vals[j * n + i];
            if d < 0.3 {
                assert!(v < 0.0, "inside ({x:.2}, {y:.2}): {v}");
            } else if d > 0.5 && i > 2 && j > 2 && i < n - 3 && j < n - 3 {
                assert!(v > 0.0, "outside ({x:.2}, {y:.2}): {v}");
            }
        }
    }
    // The border is a Dirichlet boundary.
    assert_eq!(vals[0], 0.0);
    assert_eq!(vals[n * n - 1], 0.0);
    // With the average-flux forcing h is a distance-like field: about 1 m/m slope near the
    // obstacle (between 0.5 and 2, averaged over the boundary it is exactly 1).
    let slope = (p.value(0.0, 0.0, 0.0) - p.value(-0.2, 0.0, 0.0)).abs() / 0.2;
    let g = p.value_and_gradient(0.5 - 0.6, 0.0, 0.0).1;
    println!("slope {slope:.3}, gradient {g:?}");
    assert!(g[0] < 0.0, "h must grow away from the obstacle");
}

#[test]
fn warm_start_converges_in_fewer_sweeps_than_cold() {
    let map = map_with(|x, y| {
        ((x - 0.5).powi(2) + y * y).sqrt() < 0.4 || (x > 1.5 && x < 1.7 && y < 0.8)
    });
    let cfg = PoissonConfig {
        yaw_slices: 4,
        max_sweeps: 5000,
        tolerance: 1e-5,
        ..PoissonConfig::default()
    };
    let mut p = PoissonSafety::new(cfg, map.frame);
    let cold = p.solve(&map, Forcing::AverageFlux).max_sweeps;
    // The next frame: the robot moved by two cells; the map moves with it.
    let mut moved = map.clone();
    moved.recentre(0.1, 0.0);
    let n = moved.frame.n;
    for j in 0..n {
        for i in 0..n {
            let (x, y) = moved.frame.center(i, j);
            moved.occupied[j * n + i] =
                ((x - 0.5).powi(2) + y * y).sqrt() < 0.4 || (x > 1.5 && x < 1.7 && y < 0.8);
        }
    }
    let warm = p.solve(&moved, Forcing::AverageFlux).max_sweeps;
    println!("cold {cold} sweeps, warm {warm} sweeps");
    assert!(
        (warm as f64) < 0.8 * cold as f64,
        "warm {warm} vs cold {cold}"
    );
}

/// The smallest h along a segment: negative through an obstacle, positive beside it, and
/// only as far as the map reaches (the 6 m map ends 3 m from its centre, and h falls to the
/// border's 0 over the last metre; off the grid `value` reads negative): neither counts
/// as an obstacle.
#[test]
fn the_smallest_h_along_a_segment_sees_what_lies_on_it_inside_the_map() {
    let map = map_with(|x, y| ((x - 1.0).powi(2) + y * y).sqrt() < 0.3);
    let mut p = PoissonSafety::new(point_robot(20_000), map.frame);
    p.solve(&map, Forcing::AverageFlux);
    let through = p.min_along([-1.0, 0.0], [2.0, 0.0], 0.0);
    assert!(through < 0.0, "a segment through the post: {through}");
    let beside = p.min_along([-1.0, 1.0], [2.0, 1.0], 0.0);
    assert!(beside > 0.3, "a segment 0.7 m beside the post: {beside}");
    // Out to 10 m, 8 m of it in the border band or off the grid: as the part in reach.
    let long = p.min_along([-1.0, 1.0], [10.0, 1.0], 0.0);
    assert!(long > 0.3, "the part off the map counted: {long}");
    assert!(p.value(5.0, 1.0, 0.0) < 0.0 && p.value(2.95, 1.0, 0.0) < 0.1);
    assert!(p.in_reach(1.9, 1.0) && !p.in_reach(2.1, 1.0));
    assert_eq!(p.min_along([5.0, 5.0], [6.0, 5.0], 0.0), f64::INFINITY);
}
