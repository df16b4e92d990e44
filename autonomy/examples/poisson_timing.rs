use chase_autonomy::map::{MapConfig, OccupancyMap};
use chase_autonomy::poisson::{Forcing, PoissonConfig, PoissonSafety};
fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| {
        let mut map = OccupancyMap::new(MapConfig::default(), 0.0, 0.0).unwrap();
        let n = map.frame.n;
        for j in 0..n {
            for i in 0..n {
                let (x, y) = map.frame.center(i, j);
                if ((x - 1.5).powi(2) + y * y).sqrt() < 0.3 || (x > 2.5 && x < 2.7 && y < 0.5) {
                    map.occupied[j * n + i] = true;
                }
            }
        }
        for sweeps in [10, 30, 100, 1000] {
            let cfg = PoissonConfig {
                max_sweeps: sweeps,
                tolerance: 0.0,
                ..PoissonConfig::default()
            };
            let mut p = PoissonSafety::new(cfg, map.frame);
            let t0 = std::time::Instant::now();
            let st = p.solve(&map, Forcing::AverageFlux);
            let dt = t0.elapsed().as_secs_f64();
            println!(
                "cold sweeps {sweeps}: {:.2} ms, final update {:.2e}, h(0,0,0) {:.4}",
                dt * 1e3,
                st.final_update,
                p.value(0.0, 0.0, 0.0)
            );
            let t0 = std::time::Instant::now();
            let st = p.solve(&map, Forcing::AverageFlux);
            println!(
                "   warm again: {:.2} ms, final update {:.2e}, h {:.4}",
                t0.elapsed().as_secs_f64() * 1e3,
                st.final_update,
                p.value(0.0, 0.0, 0.0)
            );
        }
    });
}
