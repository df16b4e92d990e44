use chase_autonomy::course::{Course, CourseKind};
use chase_autonomy::runner::{run_course, StackConfig};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let speed: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(2.0);
    let n: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(5);
    let stack = StackConfig::default();
    for kind in [
        CourseKind::Posts,
        CourseKind::Slalom,
        CourseKind::Gap,
        CourseKind::Wall,
        CourseKind::Mixed,
    ] {
        for seed in 0..n {
            let c = Course::generate(kind, seed);
            let t0 = std::time::Instant::now();
            let r = run_course(&c, &stack, speed, true, seed, false).unwrap();
            let wall = t0.elapsed().as_secs_f64();
            let off = run_course(&c, &stack, speed, false, seed, false).unwrap();
            println!("{:<12} succ {} reach {} coll {} minclr {:.3} minh {:.3} speed {:.2} dev {:.2} t {:.1} | wall {:.2}s rtf {:.0} sweeps {} upd {:.1e} mpcfail {} | lidar {:.3} map {:.3} pois {:.3} mpc {:.3} | off: coll {} succ {}",
              r.course, r.success, r.reached_goal, r.collision_ticks, r.min_clearance, r.min_h, r.mean_speed, r.mean_deviation, r.time, wall, r.sim_time / wall, r.sor_max_sweeps, r.sor_final_update, r.mpc_failures,
              r.stage_seconds.lidar, r.stage_seconds.map, r.stage_seconds.poisson, r.stage_seconds.mpc, off.collision_ticks, off.success);
        }
    }
}
