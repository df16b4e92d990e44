//! Many seeded courses at several speeds, with and without the safety layer; and the
//! P-control layer on a long path.
use crate::command::VelocityDriven;
use crate::control::{LayeredController, Path};
use crate::course::{Course, CourseKind, KinematicRobot};
use crate::poisson::{Forcing, PoissonSafety};
use crate::runner::{run_course, RunResult, StackConfig};
use rand::SeedableRng;
use serde::Serialize;

/// Aggregates of one speed.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedSummary {
    /// Nominal speed (m/s).
    pub speed: f64,
    /// Runs.
    pub runs: usize,
    /// Share of runs that reached the goal in time without collision.
    pub success_rate: f64,
    /// Runs with any robot-obstacle contact.
    pub runs_with_collision: usize,
    /// Smallest true clearance over all runs (m).
    pub min_clearance: f64,
    /// Smallest h at the robot over all runs.
    pub min_h: f64,
    /// Mean progress speed (m/s).
    pub mean_speed: f64,
    /// Mean deviation of the sent from the nominal command.
    pub mean_deviation: f64,
    /// With the safety layer off: runs with a collision.
    pub unfiltered_runs_with_collision: usize,
    /// Compute per 10 Hz frame (ms): lidar, map, Poisson.
    pub ms_per_frame: [f64; 3],
    /// Compute per 100 Hz tick (ms): MPC, filter.
    pub ms_per_tick: [f64; 2],
    /// Simulated seconds per second of compute of the whole stack (one core).
    pub real_time_factor: f64,
    /// Simulated seconds per second of compute of the stack and the robot's simulation
    /// together (one core; for the G1, physics and policy inference included).
    pub real_time_factor_with_robot: f64,
    /// Compute per 100 Hz tick of the robot's simulation (ms).
    pub robot_ms_per_tick: f64,
    /// Runs that ended in a fall.
    pub falls: usize,
    /// Smallest leg clearance over all runs (m); `None` for the stand-in.
    pub min_leg_clearance: Option<f64>,
    /// Largest SOR sweep count and final RMS update of any solve.
    pub sor: (usize, f64),
    /// Runs that failed, by course name.
    pub failures: Vec<String>,
}

/// Runs the courses of `kind` with the given seeds at each speed with the kinematic
/// stand-in, on the calling thread's rayon pool.
pub fn course_bench(
    stack: &StackConfig,
    speeds: &[f64],
    seeds: std::ops::Range<u64>,
    kind: CourseKind,
    progress: impl Fn(&str),
) -> Result<Vec<SpeedSummary>, mujoco_sys::Error> {
    course_bench_with(
        stack,
        speeds,
        seeds,
        kind,
        progress,
        |course, speed, safety, seed| run_course(course, stack, speed, safety, seed, false),
    )
}

/// [`course_bench`] with any robot: `run(course, speed, safety, seed)` runs one course
/// (the same seeded courses, with the safety layer on and off).
pub fn course_bench_with<E>(
    stack: &StackConfig,
    speeds: &[f64],
    seeds: std::ops::Range<u64>,
    kind: CourseKind,
    progress: impl Fn(&str),
    run: impl Fn(&Course, f64, bool, u64) -> Result<RunResult, E>,
) -> Result<Vec<SpeedSummary>, E> {
    let mut out = vec![];
    for &speed in speeds {
        let mut runs: Vec<RunResult> = vec![];
        let mut off_collisions = 0;
        for seed in seeds.clone() {
            let course = Course::generate(kind, seed);
            let r = run(&course, speed, true, seed)?;
            let off = run(&course, speed, false, seed)?;
            if off.collision_ticks > 0 {
                off_collisions += 1;
            }
            progress(&format!(
                "{speed:.1} m/s seed {seed}: success {}{} clearance {:.3} (unfiltered collides: {})",
                r.success,
                r.failure
                    .as_deref()
                    .map(|f| format!(" ({f})"))
                    .unwrap_or_default(),
                r.min_clearance,
                off.collision_ticks > 0
            ));
            runs.push(r);
        }
        let n = runs.len().max(1) as f64;
        let frames: f64 = runs
            .iter()
            .map(|r| (r.sim_time * stack.lidar.rate_hz).ceil())
            .sum();
        let ticks: f64 = runs
            .iter()
            .map(|r| (r.sim_time * stack.control_hz).round())
            .sum();
        let sum = |f: &dyn Fn(&RunResult) -> f64| runs.iter().map(f).sum::<f64>();
        let compute = sum(&|r| {
            let s = r.stage_seconds;
            s.lidar + s.map + s.poisson + s.mpc + s.filter
        });
        out.push(SpeedSummary {
            speed,
            runs: runs.len(),
            success_rate: runs.iter().filter(|r| r.success).count() as f64 / n,
            runs_with_collision: runs.iter().filter(|r| r.collision_ticks > 0).count(),
            min_clearance: runs
                .iter()
                .map(|r| r.min_clearance)
                .fold(f64::INFINITY, f64::min),
            min_h: runs.iter().map(|r| r.min_h).fold(f64::INFINITY, f64::min),
            mean_speed: sum(&|r| r.mean_speed) / n,
            mean_deviation: sum(&|r| r.mean_deviation) / n,
            unfiltered_runs_with_collision: off_collisions,
            ms_per_frame: [
                1e3 * sum(&|r| r.stage_seconds.lidar) / frames,
                1e3 * sum(&|r| r.stage_seconds.map) / frames,
                1e3 * sum(&|r| r.stage_seconds.poisson) / frames,
            ],
            ms_per_tick: [
                1e3 * sum(&|r| r.stage_seconds.mpc) / ticks,
                1e3 * sum(&|r| r.stage_seconds.filter) / ticks,
            ],
            real_time_factor: sum(&|r| r.sim_time) / compute.max(1e-12),
            real_time_factor_with_robot: sum(&|r| r.sim_time)
                / (compute + sum(&|r| r.stage_seconds.robot)).max(1e-12),
            robot_ms_per_tick: 1e3 * sum(&|r| r.stage_seconds.robot) / ticks,
            falls: runs.iter().filter(|r| r.fell).count(),
            min_leg_clearance: runs.iter().filter_map(|r| r.leg_clearance).reduce(f64::min),
            sor: (
                runs.iter().map(|r| r.sor_max_sweeps).max().unwrap_or(0),
                runs.iter().map(|r| r.sor_final_update).fold(0.0, f64::max),
            ),
            failures: runs
                .iter()
                .filter(|r| !r.success)
                .map(|r| format!("{} ({})", r.course, r.failure.as_deref().unwrap_or("?")))
                .collect(),
        });
    }
    Ok(out)
}

/// How far the warm-started SOR solution of a run's last frame is from the converged one.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SorError {
    /// Largest |h - h_converged| over the grid (m).
    pub max_abs: f64,
    /// Largest |h - h_converged| within 2 m of the robot (m).
    pub max_abs_near_robot: f64,
}

/// Compares a run's final safety function with a fully converged solve of the same map.
pub fn sor_error(run: &RunResult) -> Option<SorError> {
    let (map, h) = run.snapshot.as_ref()?;
    let mut exact: PoissonSafety = h.clone();
    exact.config.max_sweeps = 5000;
    exact.config.tolerance = 1e-7;
    exact.solve(map, Forcing::AverageFlux);
    let robot = run.trace.last()?.pose;
    let n = map.frame.n;
    let (mut all, mut near) = (0.0f64, 0.0f64);
    for q in 0..h.num_slices() {
        let (a, b) = (h.slice_values(q), exact.slice_values(q));
        for j in 0..n {
            for i in 0..n {
                let d = (a[j * n + i] - b[j * n + i]).abs() as f64;
                all = all.max(d);
                let (x, y) = map.frame.center(i, j);
                if ((x - robot.x).powi(2) + (y - robot.y).powi(2)).sqrt() < 2.0 {
                    near = near.max(d);
                }
            }
        }
    }
    Some(SorError {
        max_abs: all,
        max_abs_near_robot: near,
    })
}

/// The P-control layer alone on a path (no obstacles, no safety layer).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PathFollowing {
    /// Path length (m).
    pub length: f64,
    /// Largest |lateral error| after the first 2 s (m).
    pub max_lateral: f64,
    /// RMS lateral error after the first 2 s (m).
    pub rms_lateral: f64,
    /// Whether the end was reached.
    pub finished: bool,
}

/// A 250 m path with heading changes: a zig-zag of 25 segments of 10 m turning by up to
/// +-30 degrees.
pub fn zigzag_path(seed: u64) -> Path {
    use rand::Rng;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut pts = vec![[0.0, 0.0]];
    let mut heading: f64 = 0.0;
    for _ in 0..25 {
        heading += rng.random_range(-0.5..0.5);
        heading = heading.clamp(-0.8, 0.8);
        let l = pts.last().unwrap();
        pts.push([l[0] + 10.0 * heading.cos(), l[1] + 10.0 * heading.sin()]);
    }
    Path { points: pts }
}

/// Follows `path` at `speed` with the layered controller on the kinematic stand-in.
pub fn follow_path(
    stack: &StackConfig,
    path: Path,
    speed: f64,
    seed: u64,
) -> Result<PathFollowing, mujoco_sys::Error> {
    let empty = Course {
        format: crate::course::COURSE_FORMAT,
        name: "path".into(),
        length: 10.0,
        goal_radius: 0.5,
        obstacle_height: 1.0,
        obstacles: vec![],
    };
    let mut robot = KinematicRobot::new(&empty)?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut ctrl = LayeredController::new(stack.control.clone(), path);
    let dt = 1.0 / stack.control_hz;
    let (mut max_lat, mut sq, mut count) = (0.0f64, 0.0, 0usize);
    let mut finished = false;
    let length = ctrl.path.locate(0.0, 0.0).length;
    let limit = length / speed * 1.5 + 10.0;
    while robot.time() < limit {
        let p = robot.pose();
        ctrl.observe(robot.time(), p, &mut rng);
        let cmd = stack.mpc.limits.saturate(ctrl.command(speed, 0.0));
        robot.command(cmd);
        robot.advance(dt);
        let f = ctrl.path.locate(robot.pose().x, robot.pose().y);
        if robot.time() > 2.0 {
            max_lat = max_lat.max(f.lateral.abs());
            sq += f.lateral * f.lateral;
            count += 1;
        }
        if f.along >= f.length - 0.5 {
            finished = true;
            break;
        }
    }
    Ok(PathFollowing {
        length,
        max_lateral: max_lat,
        rms_lateral: (sq / count.max(1) as f64).sqrt(),
        finished,
    })
}
