//! `chase course ...`: obstacle courses with the autonomy stack (the work lives in
//! chase-autonomy).
use anyhow::{Context, Result};
use chase_agents::course_g1::G1CourseRobot;
use chase_agents::policy_set::PolicySet;
use chase_autonomy::bench::{course_bench, course_bench_with, follow_path, sor_error, zigzag_path};
use chase_autonomy::course::{Course, CourseKind};
use chase_autonomy::report;
use chase_autonomy::runner::{run_course_on, run_course_video, RunResult, StackConfig};
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::video::VideoConfig;
use clap::{Subcommand, ValueEnum};
use std::path::{Path, PathBuf};

/// Obstacle courses with the autonomy stack: the kinematic stand-in, or with `--policy` the
/// G1 driven by an exported policy or policy set.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Command,
}

/// Kind of generated course (the spellings of [`CourseKind`]'s serde names).
#[derive(Clone, Copy, ValueEnum)]
enum Kind {
    /// Scattered posts.
    Posts,
    /// Posts across the path, alternating sides.
    Slalom,
    /// A wall across the path with a gap.
    Gap,
    /// A wall blocking the path from one side.
    Wall,
    /// One of each, in a random order.
    Mixed,
}

impl From<Kind> for CourseKind {
    fn from(k: Kind) -> CourseKind {
        match k {
            Kind::Posts => CourseKind::Posts,
            Kind::Slalom => CourseKind::Slalom,
            Kind::Gap => CourseKind::Gap,
            Kind::Wall => CourseKind::Wall,
            Kind::Mixed => CourseKind::Mixed,
        }
    }
}

/// The robot of a course run: the stand-in, or the G1 under a policy; and the stack.
#[derive(clap::Args)]
struct RobotArgs {
    /// Run the G1 driven by this exported policy (.pt) or policy set (a folder with
    /// policies.toml) instead of the kinematic stand-in. Relative to the working
    /// directory.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Robot config of the G1 (with --policy).
    /// Relative to the working directory; the default falls back to the repository
    /// root's file when the working directory has none.
    #[arg(long, default_value = crate::cli::ROBOT)]
    robot: PathBuf,
    /// Stack config [default: configs/autonomy/stack.toml, with --policy
    /// configs/autonomy/g1.toml].
    /// Relative to the working directory; the default falls back to the repository
    /// root's file when the working directory has none.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl RobotArgs {
    /// The stack config and, with --policy, the G1 (warning when the stack commands
    /// speeds the set cannot run).
    fn load(&self) -> Result<(StackConfig, Option<G1Driver>)> {
        let stack = load_stack(self.config.as_deref(), self.policy.is_some())?;
        let mut g1 = self
            .policy
            .as_deref()
            .map(|p| G1Driver::load(p, &self.robot))
            .transpose()?;
        if let Some(g1) = &mut g1 {
            g1.warn_limits(&stack);
            if let Some(hold) = stack.control.gait_switch_hold_s {
                g1.set.hold_switches_down(hold);
            }
        }
        Ok((stack, g1))
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run one course; write a JSON summary and SVG plots.
    Run {
        /// A course file (TOML, relative to the working directory); else one is generated
        /// from --kind and --seed.
        #[arg(long)]
        course: Option<PathBuf>,
        /// Kind of generated course.
        #[arg(long, value_enum, default_value = "mixed")]
        kind: Kind,
        /// Seed of the generated course and of the sensor noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Nominal forward speed (m/s).
        #[arg(long, default_value_t = 2.0)]
        speed: f64,
        /// Send the layered command unfiltered (no lidar, map, Poisson, MPC).
        #[arg(long)]
        no_safety: bool,
        #[command(flatten)]
        robot: RobotArgs,
        /// Output folder.
        #[arg(long, default_value = "runs/course")]
        out: PathBuf,
        /// Also render the run to this MP4 (640x360, 30 fps of simulated time, a camera
        /// tracking the robot; obstacles, goal and lidar hits drawn) and a PNG filmstrip
        /// beside it (FILE.filmstrip.png). Needs ffmpeg.
        #[arg(long, value_name = "FILE.mp4")]
        video: Option<PathBuf>,
    },
    /// Many seeded courses at several speeds, with and without the safety layer, on one core.
    Bench {
        /// Seeds per speed (1 to 100000).
        #[arg(long, default_value_t = 50)]
        seeds: u64,
        /// The first seed: the courses are seeds FIRST..FIRST+SEEDS (held-out seeds, or a
        /// long bench split over processes).
        #[arg(long, value_name = "FIRST", default_value_t = 0)]
        first_seed: u64,
        /// Nominal speeds (m/s), comma separated.
        #[arg(long, default_value = "2.0,3.0", value_delimiter = ',')]
        speeds: Vec<f64>,
        /// Kind of generated course.
        #[arg(long, value_enum, default_value = "mixed")]
        kind: Kind,
        #[command(flatten)]
        robot: RobotArgs,
        /// Output folder.
        #[arg(long, default_value = "runs/course-bench")]
        out: PathBuf,
    },
    /// Write a generated course to a TOML file.
    Write {
        /// Kind of course.
        #[arg(long, value_enum, default_value = "mixed")]
        kind: Kind,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Destination file.
        file: PathBuf,
    },
}

/// A course speed within the stack's forward limit (the MPC clips every command to it, so
/// a faster nominal speed would only stretch the course's time budget).
fn check_course_speed(flag: &str, speed: f64, stack: &StackConfig) -> Result<()> {
    let top = stack.mpc.limits.vx[1];
    anyhow::ensure!(
        speed <= top,
        "{flag} {}: above the stack's forward limit (mpc.limits.vx[1] = {top} m/s)",
        chase_env::config::short_number(speed)
    );
    Ok(())
}

/// The course camera: higher and farther than play's, so the obstacles ahead and the
/// lidar hits show.
fn course_video_config() -> VideoConfig {
    VideoConfig {
        distance: 6.0,
        azimuth: 35.0,
        elevation: -28.0,
        ..VideoConfig::default()
    }
}

/// The stack config: `--config`, else the stand-in's or (with a policy) the G1's default.
fn load_stack(path: Option<&Path>, g1: bool) -> Result<StackConfig> {
    let default = if g1 {
        crate::cli::G1_STACK
    } else {
        crate::cli::STACK
    };
    let path = path.unwrap_or(Path::new(default));
    Ok(StackConfig::load(&crate::cli::input_or_default(
        path, default,
    ))?)
}

/// The G1 of a course run: its robot config and the policy set that drives it.
struct G1Driver {
    config: chase_env::RobotConfig,
    set: PolicySet,
}

impl G1Driver {
    fn load(policy: &Path, robot: &Path) -> Result<G1Driver> {
        let path = crate::cli::input_or_default(robot, crate::cli::ROBOT);
        let config = chase_env::RobotConfig::load(&path)?;
        let plain = chase_env::Robot::from_config_file(&path)?;
        let set = PolicySet::load(&crate::cli::input(policy), &plain)?;
        Ok(G1Driver { config, set })
    }

    /// Says on stderr when the stack may command forward speeds the set cannot run: they
    /// reach the policy clipped to its range (a stop below a running policy's slowest speed
    /// is not a stop).
    fn warn_limits(&self, stack: &StackConfig) {
        let [lo, hi] = self.set.range();
        let [vmin, vmax] = stack.mpc.limits.vx;
        if vmin < lo || vmax > hi {
            eprintln!(
                "warning: the stack commands vx in [{vmin}, {vmax}] m/s, the policy set runs [{lo}, {hi}]: commands outside reach the policy clipped"
            );
        }
    }

    /// Runs `course` with the G1 (no randomization: the nominal robot).
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        course: &Course,
        stack: &StackConfig,
        speed: f64,
        safety: bool,
        seed: u64,
        record: bool,
        video: Option<(&Path, &VideoConfig)>,
    ) -> Result<(RunResult, Option<chase_env::video::VideoSummary>)> {
        let mut robot =
            G1CourseRobot::new(&self.set, self.config.clone(), course, speed, None, seed)?;
        Ok(run_course_on(
            &mut robot, course, stack, speed, safety, seed, record, video,
        )?)
    }
}

/// The run record: the stack config; with the G1, `{stack, policy, policies, robot}`.
fn run_record(
    seed: u64,
    stack: &StackConfig,
    policy: Option<&Path>,
    g1: Option<&G1Driver>,
) -> Result<RunRecord> {
    let mut config = serde_json::to_value(stack)?;
    if let (Some(p), Some(g1)) = (policy, g1) {
        config = serde_json::json!({ "stack": config });
        config["policy"] = serde_json::json!(p.display().to_string());
        config["policies"] = serde_json::json!(g1
            .set
            .entries
            .iter()
            .map(|e| e.path.display().to_string())
            .collect::<Vec<_>>());
        config["robot"] = serde_json::to_value(&g1.config)?;
    }
    Ok(RunRecord::new(seed, config))
}

fn one_core<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("rayon pool")
        .install(f)
}

/// The most courses a speed `course bench` runs (about 30 h a speed on one core).
const MAX_SEEDS: u64 = 100_000;

/// Runs one course, the course benchmark, or writes a course.
pub fn run(args: Args) -> Result<()> {
    match args.which {
        Command::Write { kind, seed, file } => {
            let c = Course::generate(kind.into(), seed);
            // A course file may be replaced by another; any other file is left alone.
            if file.is_file() {
                Course::load(&file).map_err(|e| {
                    anyhow::anyhow!(
                        "{} is there and is not a course file ({e}); not replaced",
                        file.display()
                    )
                })?;
            }
            write_atomic(&file, c.to_toml().as_bytes())?;
            println!(
                "wrote {} ({} obstacles, {} m)",
                file.display(),
                c.obstacles.len(),
                c.length
            );
            Ok(())
        }
        Command::Run {
            course,
            kind,
            seed,
            speed,
            no_safety,
            robot,
            out,
            video,
        } => {
            crate::cli::output_folder(&out)?;
            anyhow::ensure!(
                speed > 0.0 && speed.is_finite(),
                "--speed must be > 0, got {speed}"
            );
            let (stack, g1) = robot.load()?;
            check_course_speed("--speed", speed, &stack)?;
            // A course read from the output folder's own course.toml is not written back
            // (that would drop the file's comments).
            let course_in_out = course.as_ref().is_some_and(|p| {
                let (a, b) = (crate::cli::input(p), out.join("course.toml"));
                a.canonicalize()
                    .ok()
                    .is_some_and(|a| b.canonicalize().ok() == Some(a))
            });
            let c = match course {
                Some(p) => Course::load(&crate::cli::input(&p))?,
                None => Course::generate(kind.into(), seed),
            };
            let video_cfg = course_video_config();
            let started = std::time::Instant::now();
            let video_arg = video.as_deref().map(|p| (p, &video_cfg));
            let (r, video) = one_core(|| match &g1 {
                Some(g1) => g1.run(&c, &stack, speed, !no_safety, seed, true, video_arg),
                None => Ok(run_course_video(
                    &c, &stack, speed, !no_safety, seed, true, video_arg,
                )?),
            })?;
            let wall = started.elapsed().as_secs_f64();
            let s = &r.stage_seconds;
            let frames = (r.sim_time * stack.lidar.rate_hz).ceil().max(1.0);
            let ticks = (r.sim_time * stack.control_hz).round().max(1.0);
            println!(
                "{}: success {}{} (goal {}, collision ticks {}), min clearance {:.3} m, min h {:.3}, mean speed {:.2} m/s, mean deviation {:.3}, {:.1} s",
                c.name, r.success, r.failure.as_deref().map(|f| format!(": {f}")).unwrap_or_default(), r.reached_goal, r.collision_ticks, r.min_clearance, r.min_h, r.mean_speed, r.mean_deviation, r.time
            );
            if let Some(leg) = r.leg_clearance {
                println!(
                    "G1: fell {}, leg clearance min {:.1} mm; its simulation {:.2} ms/tick, {:.1}x real time with the stack",
                    r.fell,
                    1e3 * leg,
                    1e3 * s.robot / ticks,
                    r.sim_time / (s.lidar + s.map + s.poisson + s.mpc + s.filter + s.robot).max(1e-12)
                );
            }
            let compute = s.lidar + s.map + s.poisson + s.mpc + s.filter;
            println!(
                "compute on one core: lidar {:.2} map {:.2} Poisson {:.2} ms/frame; MPC {:.3} filter {:.4} ms/tick; {:.0}x real time; SOR <= {} sweeps, final RMS update {:.1e}",
                1e3 * s.lidar / frames,
                1e3 * s.map / frames,
                1e3 * s.poisson / frames,
                1e3 * s.mpc / ticks,
                1e3 * s.filter / ticks,
                r.sim_time / compute.max(1e-12),
                r.sor_max_sweeps,
                r.sor_final_update
            );
            if let Some(v) = &video {
                let ticks_ms = 1e3
                    * (wall
                        - 1e-3 * v.render_ms_per_frame * v.frames as f64
                        - 1e-3 * v.encode_ms_per_frame * v.frames as f64)
                    / ticks;
                let what = if g1.is_some() {
                    "control tick (stack + G1)"
                } else {
                    "control tick (stack + stand-in)"
                };
                crate::cli::play::print_video(v, ticks_ms, what);
                println!(
                    "wall time {wall:.1} s for {:.1} s of course ({:.2}x its duration)",
                    r.sim_time,
                    wall / r.sim_time.max(1e-9)
                );
            }
            let sor = sor_error(&r);
            if let Some(e) = sor {
                println!("SOR error vs converged at the last frame: max {:.4} m, within 2 m of the robot {:.4} m", e.max_abs, e.max_abs_near_robot);
            }
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            report::top_view(&out.join("top_view.svg"), &c, &r).map_err(anyhow::Error::msg)?;
            report::commands(&out.join("commands.svg"), &r).map_err(anyhow::Error::msg)?;
            write_atomic(&out.join("trace.csv"), report::trace_csv(&r).as_bytes())?;
            let footprint = stack
                .poisson
                .footprint_length
                .max(stack.poisson.footprint_width);
            write_atomic(
                &out.join("replay.html"),
                chase_autonomy::replay::replay_html(&c, &r, footprint).as_bytes(),
            )?;
            if !course_in_out {
                write_atomic(&out.join("course.toml"), c.to_toml().as_bytes())?;
            }
            write_atomic(
                &out.join("summary.json"),
                serde_json::to_string_pretty(
                    &serde_json::json!({"result": r, "sor_error": sor, "video": video}),
                )?
                .as_bytes(),
            )?;
            run_record(seed, &stack, robot.policy.as_deref(), g1.as_ref())?.write(&out)?;
            println!(
                "wrote {}/top_view.svg, commands.svg, trace.csv, replay.html (open it in a browser), course.toml, summary.json, run.json",
                out.display()
            );
            Ok(())
        }
        Command::Bench {
            seeds,
            first_seed,
            speeds,
            kind,
            robot,
            out,
        } => {
            crate::cli::output_folder(&out)?;
            anyhow::ensure!(
                (1..=MAX_SEEDS).contains(&seeds),
                "--seeds: 1 to {MAX_SEEDS} courses a speed, got {seeds}"
            );
            anyhow::ensure!(!speeds.is_empty(), "--speeds: at least one speed");
            for &v in &speeds {
                anyhow::ensure!(v > 0.0 && v.is_finite(), "--speeds: {v} must be > 0");
            }
            let range = first_seed
                .checked_add(seeds)
                .map(|end| first_seed..end)
                .ok_or_else(|| {
                    anyhow::anyhow!("--first-seed {first_seed} + --seeds {seeds} overflows")
                })?;
            let (stack, g1) = robot.load()?;
            for &v in &speeds {
                check_course_speed("--speeds", v, &stack)?;
            }
            let kind = CourseKind::from(kind);
            let started = std::time::Instant::now();
            let total = seeds as usize * speeds.len();
            let done = std::sync::atomic::AtomicUsize::new(0);
            let progress = |line: &str| {
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                let el = started.elapsed().as_secs_f64();
                eprintln!(
                    "[{d}/{total}, ETA {:.0} s] {line}",
                    el / d as f64 * (total - d) as f64
                );
            };
            let summary = one_core(|| match &g1 {
                Some(g1) => course_bench_with(
                    &stack,
                    &speeds,
                    range.clone(),
                    kind,
                    progress,
                    |c, speed, safety, seed| {
                        g1.run(c, &stack, speed, safety, seed, false, None)
                            .map(|(r, _)| r)
                    },
                ),
                None => Ok(course_bench(
                    &stack,
                    &speeds,
                    range.clone(),
                    kind,
                    progress,
                )?),
            })?;
            let path_result = one_core(|| follow_path(&stack, zigzag_path(7), 3.0, 7))?;
            println!(
                "{:>5} {:>5} {:>8} {:>9} {:>10} {:>7} {:>9} {:>9} {:>9} {:>22} {:>14} {:>5}",
                "speed",
                "runs",
                "success",
                "collided",
                "min clear",
                "min h",
                "speed",
                "deviation",
                "unfilt.",
                "lidar/map/Poisson ms",
                "MPC/filter ms",
                "RTF"
            );
            for s in &summary {
                println!(
                    "{:>5.1} {:>5} {:>7.0}% {:>9} {:>10.3} {:>7.3} {:>9.2} {:>9.3} {:>9} {:>7.2}/{:>5.2}/{:>6.2} {:>7.3}/{:>6.4} {:>5.0}",
                    s.speed,
                    s.runs,
                    100.0 * s.success_rate,
                    s.runs_with_collision,
                    s.min_clearance,
                    s.min_h,
                    s.mean_speed,
                    s.mean_deviation,
                    s.unfiltered_runs_with_collision,
                    s.ms_per_frame[0],
                    s.ms_per_frame[1],
                    s.ms_per_frame[2],
                    s.ms_per_tick[0],
                    s.ms_per_tick[1],
                    s.real_time_factor
                );
                if let Some(leg) = s.min_leg_clearance {
                    println!(
                        "      G1: {} falls, leg clearance min {:.1} mm, its simulation {:.2} ms/tick, {:.1}x real time with the stack",
                        s.falls,
                        1e3 * leg,
                        s.robot_ms_per_tick,
                        s.real_time_factor_with_robot
                    );
                }
                if !s.failures.is_empty() {
                    println!("      failed: {}", s.failures.join(", "));
                }
            }
            println!(
                "P-control layer on a {:.0} m zig-zag path at 3.0 m/s: max lateral error {:.3} m, RMS {:.3} m, finished {}",
                path_result.length, path_result.max_lateral, path_result.rms_lateral, path_result.finished
            );
            std::fs::create_dir_all(&out)?;
            write_atomic(
                &out.join("course_bench.json"),
                serde_json::to_string_pretty(&serde_json::json!({"kind": kind, "seeds": seeds, "first_seed": first_seed, "speeds": summary, "path_following": path_result}))?.as_bytes(),
            )?;
            run_record(0, &stack, robot.policy.as_deref(), g1.as_ref())?.write(&out)?;
            println!("wrote {}/course_bench.json", out.display());
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_flags_are_the_course_kinds_serde_names() {
        for k in Kind::value_variants() {
            let flag = k.to_possible_value().unwrap();
            let serde = serde_json::to_value(CourseKind::from(*k)).unwrap();
            assert_eq!(serde.as_str(), Some(flag.get_name()));
        }
    }
}
