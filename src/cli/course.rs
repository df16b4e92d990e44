//! `chase course ...`: obstacle courses with the autonomy stack (the work lives in
//! chase-autonomy).
use anyhow::{Context, Result};
use chase_autonomy::bench::{course_bench, follow_path, sor_error, zigzag_path};
use chase_autonomy::course::{Course, CourseKind};
use chase_autonomy::report;
use chase_autonomy::runner::{run_course_video, StackConfig};
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::video::VideoConfig;
use clap::{Subcommand, ValueEnum};
use std::path::{Path, PathBuf};

/// Obstacle courses with the autonomy stack (kinematic stand-in robot).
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
        /// Stack config.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::STACK)]
        config: PathBuf,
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
        /// Seeds per speed.
        #[arg(long, default_value_t = 50)]
        seeds: u64,
        /// Nominal speeds (m/s), comma separated.
        #[arg(long, default_value = "2.0,3.0", value_delimiter = ',')]
        speeds: Vec<f64>,
        /// Kind of generated course.
        #[arg(long, value_enum, default_value = "mixed")]
        kind: Kind,
        /// Stack config.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::STACK)]
        config: PathBuf,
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

fn load_stack(path: &Path) -> Result<StackConfig> {
    Ok(StackConfig::load(&crate::cli::input_or_default(
        path,
        crate::cli::STACK,
    ))?)
}

fn one_core<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("rayon pool")
        .install(f)
}

/// Runs one course, the course benchmark, or writes a course.
pub fn run(args: Args) -> Result<()> {
    match args.which {
        Command::Write { kind, seed, file } => {
            let c = Course::generate(kind.into(), seed);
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
            config,
            out,
            video,
        } => {
            anyhow::ensure!(
                speed > 0.0 && speed.is_finite(),
                "--speed must be > 0, got {speed}"
            );
            let stack = load_stack(&config)?;
            let c = match course {
                Some(p) => Course::load(&crate::cli::input(&p))?,
                None => Course::generate(kind.into(), seed),
            };
            let video_cfg = course_video_config();
            let started = std::time::Instant::now();
            let (r, video) = one_core(|| {
                run_course_video(
                    &c,
                    &stack,
                    speed,
                    !no_safety,
                    seed,
                    true,
                    video.as_deref().map(|p| (p, &video_cfg)),
                )
            })?;
            let wall = started.elapsed().as_secs_f64();
            let s = &r.stage_seconds;
            let frames = (r.sim_time * stack.lidar.rate_hz).ceil().max(1.0);
            let ticks = (r.sim_time * stack.control_hz).round().max(1.0);
            println!(
                "{}: success {}{} (goal {}, collision ticks {}), min clearance {:.3} m, min h {:.3}, mean speed {:.2} m/s, mean deviation {:.3}, {:.1} s",
                c.name, r.success, r.failure.as_deref().map(|f| format!(": {f}")).unwrap_or_default(), r.reached_goal, r.collision_ticks, r.min_clearance, r.min_h, r.mean_speed, r.mean_deviation, r.time
            );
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
                crate::cli::play::print_video(v, ticks_ms, "control tick (stack + stand-in)");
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
            write_atomic(&out.join("course.toml"), c.to_toml().as_bytes())?;
            write_atomic(
                &out.join("summary.json"),
                serde_json::to_string_pretty(
                    &serde_json::json!({"result": r, "sor_error": sor, "video": video}),
                )?
                .as_bytes(),
            )?;
            RunRecord::new(seed, serde_json::to_value(&stack)?).write(&out)?;
            println!(
                "wrote {}/top_view.svg, commands.svg, course.toml, summary.json, run.json",
                out.display()
            );
            Ok(())
        }
        Command::Bench {
            seeds,
            speeds,
            kind,
            config,
            out,
        } => {
            let stack = load_stack(&config)?;
            let kind = CourseKind::from(kind);
            let started = std::time::Instant::now();
            let total = seeds as usize * speeds.len();
            let done = std::sync::atomic::AtomicUsize::new(0);
            let summary = one_core(|| {
                course_bench(&stack, &speeds, seeds, kind, |line| {
                    let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    let el = started.elapsed().as_secs_f64();
                    eprintln!(
                        "[{d}/{total}, ETA {:.0} s] {line}",
                        el / d as f64 * (total - d) as f64
                    );
                })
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
                serde_json::to_string_pretty(&serde_json::json!({"kind": kind, "seeds": seeds, "speeds": summary, "path_following": path_result}))?.as_bytes(),
            )?;
            RunRecord::new(0, serde_json::to_value(&stack)?).write(&out)?;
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
