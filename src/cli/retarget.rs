//! `chase retarget ...`: dynamic retargeting of LAFAN-G1 clips (the work lives in
//! chase-retarget).
use anyhow::{bail, Context, Result};
use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::Robot;
use chase_retarget::check::check_library;
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::library::{
    assemble, continuation, human_step_for, pooled_step_near, step_pool, GaitRow, KINEMATIC_CLIPS,
};
use chase_retarget::plots::plot_gaits;
use chase_retarget::reference::kinematic_gait;
use chase_retarget::stride::{
    detect_contacts, find_steps_of, step_of_in_range, ContactConfig, GaitKind, StepCandidate,
};
use chase_retarget::trajopt::{Formulation, TrajOptConfig};
use clap::{Subcommand, ValueEnum};
use std::path::PathBuf;

/// Dynamic retargeting of LAFAN-G1 clips.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Command,
}

/// Which trajectory-optimization problem `retarget optimize` poses.
#[derive(Clone, Copy, ValueEnum)]
enum FormulationArg {
    /// Dynamics rows, human tracking cost (the method).
    Dynamic,
    /// No dynamics rows, human tracking cost.
    Kinematic,
    /// Dynamics rows, posture cost only (no human data).
    Posture,
}

impl FormulationArg {
    /// The flag's spelling (also the default file names).
    fn name(self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}

impl From<FormulationArg> for Formulation {
    fn from(f: FormulationArg) -> Formulation {
        match f {
            FormulationArg::Dynamic => Formulation::Dynamic,
            FormulationArg::Kinematic => Formulation::Kinematic,
            FormulationArg::Posture => Formulation::Posture,
        }
    }
}

/// Which kind of step (`--gait`).
#[derive(Clone, Copy, ValueEnum)]
enum GaitArg {
    /// Single support, flight, the other foot's touchdown.
    Running,
    /// Single support, the other foot's touchdown, double support.
    Walking,
}

impl From<GaitArg> for GaitKind {
    fn from(g: GaitArg) -> GaitKind {
        match g {
            GaitArg::Running => GaitKind::Running,
            GaitArg::Walking => GaitKind::Walking,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Contact timing and the most periodic running or walking steps of a clip (saved to
    /// the cache).
    Strides {
        /// Folder of the LAFAN-G1 clips (else CHASE_LAFAN_DIR, else ../shared/data/lafan1_g1).
        #[arg(long)]
        clips: Option<PathBuf>,
        /// Clip file name in that folder.
        #[arg(long, default_value = "sprint1_subject2.csv")]
        clip: String,
        /// Which steps: running (single support + flight) or walking (single support +
        /// double support).
        #[arg(long, value_enum, default_value = "running")]
        gait: GaitArg,
        /// Slowest step considered (m/s; default 2.5 running, 0.3 walking).
        #[arg(long)]
        min_speed: Option<f64>,
        /// Candidates printed.
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Evaluate the step starting in this frame range instead, e.g. 4836..4860.
        #[arg(long)]
        frames: Option<String>,
        /// Contact height threshold above the ground (m; default 0.03 running, 0.02
        /// walking).
        #[arg(long)]
        threshold: Option<f64>,
        /// A foot is down only below this horizontal speed (m/s; default none running,
        /// 0.4 walking).
        #[arg(long)]
        max_foot_speed: Option<f64>,
        /// Cache folder for derived data (never committed).
        #[arg(long, default_value = "cache/retarget")]
        cache: PathBuf,
    },
    /// The kinematic-retarget reference library: for each speed, the most periodic human
    /// step near it, made periodic by construction and fitted to Bezier outputs.
    Kinematic {
        /// Folder of the LAFAN-G1 clips (else CHASE_LAFAN_DIR, else ../shared/data/lafan1_g1).
        #[arg(long)]
        clips: Option<PathBuf>,
        /// Target speeds (m/s), comma separated.
        #[arg(long, default_value = "2.6,2.8,3.0,3.2,3.4,3.6", value_delimiter = ',')]
        speeds: Vec<f64>,
        /// Accept steps within this much of a target speed (m/s).
        #[arg(long, default_value_t = 0.1)]
        tolerance: f64,
        /// Bezier degree per domain.
        #[arg(long, default_value_t = 5)]
        degree: usize,
        /// Output library (local cache: derived from LAFAN1, never committed).
        #[arg(long, default_value = "cache/retarget/kinematic-retarget.json")]
        out: PathBuf,
    },
    /// Dynamically feasible gait library by hybrid trajectory optimization (SQP with
    /// clarabel), continued from the first speed to the last, resumable.
    Optimize {
        /// Folder of the LAFAN-G1 clips (else CHASE_LAFAN_DIR, else ../shared/data/lafan1_g1).
        #[arg(long)]
        clips: Option<PathBuf>,
        /// Problem to pose.
        #[arg(long, value_enum, default_value = "dynamic")]
        formulation: FormulationArg,
        /// Running (single support + flight; the running library) or walking (single
        /// support + the other foot's impact + double support; the walking library).
        #[arg(long, value_enum, default_value = "running")]
        gait: GaitArg,
        /// Speeds in continuation order (m/s), comma separated; each gait is warm-started
        /// from the solved one nearest in speed (default running
        /// 3.6,3.4,...,1.2; walking 0.6,0.8,1.0,0.4,0.2,0.0: up from the human step's
        /// speed, then down to stepping in place).
        #[arg(long, value_delimiter = ',')]
        speeds: Option<Vec<f64>>,
        /// Clip of the human step (default running sprint1_subject2.csv, walking
        /// walk1_subject1.csv).
        #[arg(long)]
        clip: Option<String>,
        /// Frame range of the human step, e.g. 4314..4323 (default: the most periodic
        /// step of the clip within 0.15 m/s of the first speed).
        #[arg(long)]
        frames: Option<String>,
        /// Intervals in single support. A rerun keeps a finished gait of the work folder
        /// only when every setting that shaped it (formulation, intervals, effort scale and
        /// the other problem settings, clip and frames) is the same; else it is solved again.
        #[arg(long, default_value_t = 10)]
        single_support: usize,
        /// Intervals in flight (running).
        #[arg(long, default_value_t = 5)]
        flight: usize,
        /// Intervals in double support (walking).
        #[arg(long, default_value_t = 4)]
        double_support: usize,
        /// Box (infinity-norm) trust region instead of the 2-norm one.
        #[arg(long)]
        box_trust_region: bool,
        /// The SQP's settings from before issue 12's speed-ups (SqpSettings::legacy), to
        /// reproduce older libraries and timings.
        #[arg(long)]
        legacy_solver: bool,
        /// Multiplier on the G1's torque limits (an ablation knob; 1 = the robot's).
        #[arg(long, default_value_t = 1.0)]
        effort_scale: f64,
        /// SQP iteration limit per gait.
        #[arg(long, default_value_t = 150)]
        max_iter: usize,
        /// Bezier degree per domain (default 6 running: degree 5, the authors', misses the
        /// 0.02 rad fit target on the optimized 2.6-3.0 m/s gaits by up to 0.004 rad; 8
        /// walking: its 0.57 s single support needs it, 6 gives 0.037 rad, 8 0.018 rad on
        /// the 0.6 m/s gait).
        #[arg(long)]
        degree: Option<usize>,
        /// Output library (default cache/retarget/<formulation>.json running,
        /// cache/retarget/walking-<formulation>.json walking; never committed).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Work folder of finished gaits, reports and plots (default
        /// cache/retarget/<formulation>/ or walking-<formulation>/); a rerun resumes from
        /// it.
        #[arg(long)]
        work: Option<PathBuf>,
    },
    /// One library from several (the walking and the running library): every gait of
    /// each, sorted by speed, for one lookup by commanded speed.
    Merge {
        /// The libraries to merge.
        #[arg(required = true, num_args = 2..)]
        libraries: Vec<PathBuf>,
        /// Output library (derived from LAFAN1: local only, never committed).
        #[arg(long, default_value = "cache/retarget/walking-running.json")]
        out: PathBuf,
    },
    /// Watch a gait: the library's reference for one speed replayed over a few two-step
    /// cycles (kinematically, from its nodes) as an MP4 and a PNG filmstrip.
    Video {
        /// The library file.
        library: PathBuf,
        /// The gait nearest this speed (m/s).
        #[arg(long)]
        speed: f64,
        /// Two-step cycles to replay.
        #[arg(long, default_value_t = 3)]
        cycles: usize,
        /// The video (.mp4; a FILE.filmstrip.png is written beside it).
        #[arg(long)]
        video: PathBuf,
    },
    /// Re-verify a gait library: format, joint order, periodicity of the nodes, continuity.
    Check {
        /// The library file.
        library: PathBuf,
    },
}

fn print_steps(steps: &[&StepCandidate], kind: GaitKind) {
    let (second, t_second) = match kind {
        GaitKind::Running => ("flight", "T_fl"),
        GaitKind::Walking => ("double", "T_ds"),
    };
    println!(
        "{:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7} {:>6} {:>6} {:>6}",
        "start",
        second,
        "end",
        "stance",
        "m/s",
        "L [m]",
        "T_ss",
        t_second,
        "joints",
        "dz",
        "tilt",
        "score"
    );
    for s in steps {
        println!(
            "{:>6} {:>6} {:>6} {:>6} {:>6.2} {:>6.3} {:>6.3} {:>6.3} {:>7.3} {:>6.3} {:>6.3} {:>6.3}",
            s.start,
            s.flight_start,
            s.end,
            ["left", "right"][s.stance],
            s.speed,
            s.length,
            s.t_single,
            s.t_flight + s.t_double,
            s.joint_rms,
            s.height_diff,
            s.tilt_diff,
            s.score
        );
    }
}

fn clip_folder(clips: Option<&std::path::Path>) -> Result<std::path::PathBuf> {
    let clips = clips.map(crate::cli::input);
    clip_dir(clips.as_deref()).with_context(|| {
        "no LAFAN-G1 clip folder: pass --clips DIR or set CHASE_LAFAN_DIR \
         (the clips come from the LAFAN1_Retargeting_Dataset, folder g1/)"
    })
}

/// Runs one retargeting verb.
pub fn run(args: Args) -> Result<()> {
    match args.which {
        Command::Kinematic {
            clips,
            speeds,
            tolerance,
            degree,
            out,
        } => {
            check_degree(degree)?;
            check_speeds(&speeds, false)?;
            anyhow::ensure!(
                tolerance.is_finite() && tolerance > 0.0,
                "--tolerance {tolerance}: must be > 0 m/s"
            );
            let dir = clip_folder(clips.as_deref())?;
            let robot = Robot::load_default()?;
            let pool = step_pool(&robot, &dir, &KINEMATIC_CLIPS)?;
            let mut gaits = vec![];
            println!(
                "{:>6} {:>22} {:>6} {:>6} {:>6} {:>8} {:>9} {:>9}",
                "target", "source", "m/s", "T_ss", "T_fl", "score", "fit [m]", "fit [rad]"
            );
            for &v in &speeds {
                anyhow::ensure!(v > 0.0, "speed {v}: must be > 0");
                let Some((clip, step)) = pooled_step_near(&pool, v, tolerance) else {
                    println!("{v:>6.2} no human step within {tolerance} m/s: skipped");
                    continue;
                };
                let g = kinematic_gait(&robot, clip, step, degree);
                println!(
                    "{:>6.2} {:>22} {:>6.2} {:>6.3} {:>6.3} {:>8.3} {:>9.4} {:>9.4}",
                    v,
                    format!(
                        "{}:{}-{}",
                        clip.path
                            .file_stem()
                            .and_then(|s| s.to_str())
                            .unwrap_or("?"),
                        step.start,
                        step.end
                    ),
                    g.speed,
                    step.t_single,
                    step.t_flight,
                    step.score,
                    g.fit_error.0,
                    g.fit_error.1
                );
                gaits.push(g);
            }
            anyhow::ensure!(!gaits.is_empty(), "no gait could be built");
            let lib = GaitLibrary::new(
                ReferenceType::KinematicRetarget,
                &robot,
                gaits,
                serde_json::to_value(RunRecord::new(
                    0,
                    serde_json::json!({"speeds": speeds, "tolerance": tolerance, "degree": degree}),
                ))?,
            );
            lib.save(&out)?;
            println!(
                "wrote {} ({} gaits; derived from LAFAN1: local only, never committed)",
                out.display(),
                lib.gaits.len()
            );
            Ok(())
        }
        Command::Optimize {
            clips,
            formulation,
            gait,
            speeds,
            clip,
            frames,
            single_support,
            flight,
            double_support,
            max_iter,
            box_trust_region,
            legacy_solver,
            effort_scale,
            degree,
            out,
            work,
        } => {
            let form = Formulation::from(formulation);
            let kind = GaitKind::from(gait);
            let walking = kind == GaitKind::Walking;
            let degree = degree.unwrap_or(if walking { 8 } else { 6 });
            let speeds = speeds.unwrap_or_else(|| {
                if walking {
                    vec![0.6, 0.8, 1.0, 0.4, 0.2, 0.0]
                } else {
                    (0..13)
                        .map(|i| 3.6 - 0.2 * i as f64)
                        .map(|v| (v * 10.0).round() / 10.0)
                        .collect()
                }
            });
            let clip = clip.unwrap_or_else(|| {
                if walking {
                    "walk1_subject1.csv"
                } else {
                    "sprint1_subject2.csv"
                }
                .to_string()
            });
            anyhow::ensure!(!speeds.is_empty(), "--speeds: give at least one speed");
            anyhow::ensure!(
                single_support >= 2 && flight >= 1 && double_support >= 1,
                "--single-support must be >= 2, --flight and --double-support >= 1"
            );
            check_degree(degree)?;
            check_speeds(&speeds, walking)?;
            anyhow::ensure!(
                effort_scale.is_finite() && effort_scale > 0.0 && effort_scale <= 10.0,
                "--effort-scale {effort_scale}: must be in (0, 10]"
            );
            let dir = clip_folder(clips.as_deref())?;
            let robot = Robot::load_default()?;
            let c = Clip::load(&dir.join(&clip), &robot)?;
            let contacts = detect_contacts(&robot, &c, ContactConfig::for_kind(kind));
            let step = match frames {
                Some(range) => {
                    let (a, b) = parse_range(&range, c.len())?;
                    step_of_in_range(&robot, &c, &contacts, a, b, kind)?
                }
                None => human_step_for(&robot, &c, &contacts, &speeds, kind)
                    .map_err(|e| anyhow::anyhow!("{clip}: {e}"))?,
            };
            println!(
                "human step {}:{}-{} ({:.2} m/s, T_ss {:.3} s, {} {:.3} s, stance {})",
                clip,
                step.start,
                step.end,
                step.speed,
                step.t_single,
                if walking { "T_ds" } else { "T_fl" },
                step.t_flight + step.t_double,
                ["left", "right"][step.stance]
            );
            let config = TrajOptConfig {
                gait: kind,
                single_support_intervals: single_support,
                flight_intervals: flight,
                double_support_intervals: double_support,
                effort_scale,
                sqp: chase_retarget::sqp::SqpSettings {
                    max_iter,
                    l2_trust_region: !box_trust_region,
                    ..if legacy_solver {
                        chase_retarget::sqp::SqpSettings::legacy()
                    } else {
                        TrajOptConfig::default().sqp
                    }
                },
                ..TrajOptConfig::default()
            };
            let name = if walking {
                format!("walking-{}", formulation.name())
            } else {
                formulation.name()
            };
            let work = work.unwrap_or_else(|| PathBuf::from(format!("cache/retarget/{name}")));
            let out = out.unwrap_or_else(|| PathBuf::from(format!("cache/retarget/{name}.json")));
            let solved = continuation(
                &robot,
                &c,
                &step,
                &speeds,
                &config,
                form,
                degree,
                &work,
                |speed, log| {
                    if log.iter % 5 == 0 || log.accepted && log.violation < 1e-6 {
                        eprint!(
                            "\r  {speed:.2} m/s  it {:>3}  cost {:.3e}  violation {:.2e}  radius {:.1e}  {}   ",
                            log.iter,
                            log.cost,
                            log.violation,
                            log.trust_radius,
                            if log.accepted { "step" } else { "reject" }
                        );
                    }
                },
                |row| {
                    eprintln!();
                    print_row(row);
                },
            )
            .map_err(anyhow::Error::msg)?;
            let rows: Vec<GaitRow> = solved.iter().map(|(_, r)| r.clone()).collect();
            write_atomic(
                &work.join("summary.json"),
                serde_json::to_string_pretty(&rows)?.as_bytes(),
            )?;
            plot_gaits(&robot, &solved, &work).map_err(anyhow::Error::msg)?;
            let failed: Vec<String> = rows
                .iter()
                .filter(|r| !r.converged)
                .map(|r| format!("{:.2}", r.speed))
                .collect();
            if !failed.is_empty() {
                println!(
                    "not converged (left out of the library): {} m/s",
                    failed.join(", ")
                );
            }
            let lib = assemble(
                &robot,
                form,
                solved,
                serde_json::to_value(RunRecord::new(
                    0,
                    serde_json::json!({"config": config, "speeds": speeds, "clip": clip,
                        "frames": [step.start, step.end], "degree": degree}),
                ))?,
            )
            .map_err(anyhow::Error::msg)?;
            lib.save(&out)?;
            println!(
                "wrote {} ({} gaits; plots and per-gait reports in {}; derived from LAFAN1: local only)",
                out.display(),
                lib.gaits.len(),
                work.display()
            );
            Ok(())
        }
        Command::Merge { libraries, out } => {
            let robot = Robot::load_default()?;
            // --out replaces an earlier gait library, never an input or another file.
            for path in &libraries {
                let same = match (std::fs::canonicalize(path), std::fs::canonicalize(&out)) {
                    (Ok(a), Ok(b)) => a == b,
                    _ => false,
                };
                anyhow::ensure!(
                    !same,
                    "--out {}: is one of the libraries to merge; not replaced",
                    out.display()
                );
            }
            if out.exists() {
                anyhow::ensure!(
                    out.is_file() && GaitLibrary::load(&out, &robot).is_ok(),
                    "--out {}: something that is not a gait library is there; not replaced",
                    out.display()
                );
            }
            let mut parts = vec![];
            for path in &libraries {
                parts.push((
                    path.display().to_string(),
                    GaitLibrary::load(&crate::cli::input(path), &robot)?,
                ));
            }
            let lib = GaitLibrary::merge(parts)?;
            lib.save(&out)?;
            let plot = out.with_extension("steps.svg");
            chase_retarget::plots::plot_library_steps(&lib, &plot)?;
            let speeds: Vec<String> = lib
                .gaits
                .iter()
                .map(|g| format!("{:.2}{}", g.speed, if g.is_walking() { "w" } else { "r" }))
                .collect();
            println!(
                "wrote {} ({} gaits: {} m/s; w walking, r running) and {}",
                out.display(),
                lib.gaits.len(),
                speeds.join(" "),
                plot.display()
            );
            Ok(())
        }
        Command::Video {
            library,
            speed,
            cycles,
            video,
        } => {
            anyhow::ensure!(
                speed.is_finite() && (0.0..=10.0).contains(&speed),
                "--speed {speed}: must be in [0, 10] m/s"
            );
            anyhow::ensure!(
                (1..=100).contains(&cycles),
                "--cycles {cycles}: must be in 1..=100"
            );
            let robot = Robot::load_default()?;
            let lib = GaitLibrary::load(&crate::cli::input(&library), &robot)?;
            let g = lib.nearest(speed);
            let cfg = chase_env::video::VideoConfig::default();
            let mut rec = chase_env::video::RobotVideo::new(&robot, &video, &cfg)?;
            let seconds = cycles as f64 * g.period();
            let frames = (seconds * cfg.fps).floor() as usize;
            for i in 0..=frames {
                let t = i as f64 / cfg.fps;
                let q = chase_retarget::replay::configuration_at(&robot, g, t);
                rec.capture(&q, t)?;
            }
            let v = rec.finish()?;
            println!(
                "{}: the {:.2} m/s {} gait (period {:.3} s, step {:.3} m), {} cycles: {} frames to {}{}",
                library.display(),
                g.speed,
                if g.is_walking() { "walking" } else { "running" },
                g.period(),
                g.step_length,
                cycles,
                v.frames,
                v.path.display(),
                v.filmstrip
                    .as_ref()
                    .map(|f| format!(" and {}", f.display()))
                    .unwrap_or_default()
            );
            Ok(())
        }
        Command::Check { library } => {
            let robot = Robot::load_default()?;
            let lib = GaitLibrary::load(&crate::cli::input(&library), &robot)?;
            println!(
                "{}: format {}, {:?}, {} gaits",
                library.display(),
                lib.format,
                lib.reference_type,
                lib.gaits.len()
            );
            check_library(&robot, &lib, &library, |g| {
                if let Some(v) = &g.constraints {
                    // Optimized gaits: every constraint again, from the stored nodes.
                    println!(
                        "  {:.2} m/s: independent check (mj_inverse on the nodes): equality {:.1e} scaled (dynamics {:.1e} N m, stance {:.1e}, impact {:.1e}, periodicity {:.1e}, integration {:.1e}), inequality {:.1e}",
                        g.speed, v.max_equality_scaled(), v.dynamics, v.stance_foot, v.impact, v.periodicity, v.integration, v.max_inequality()
                    );
                }
                println!(
                    "  {:.2} m/s: step {:.3} m in {:.3} s, periodicity error {:.1e}, largest joint jump at a boundary {:.1e} rad, fit {:.4} m / {:.4} rad, curves vs a fresh fit of every node {:.1e}",
                    g.speed, g.step_length, g.step_duration, g.periodicity, g.boundary_jump, g.fit_error.0, g.fit_error.1, g.curves.0
                );
            })?;
            println!("ok");
            Ok(())
        }
        Command::Strides {
            clips,
            clip,
            gait,
            min_speed,
            top,
            frames,
            threshold,
            max_foot_speed,
            cache,
        } => {
            let kind = GaitKind::from(gait);
            let min_speed = min_speed.unwrap_or(match kind {
                GaitKind::Running => 2.5,
                GaitKind::Walking => 0.3,
            });
            anyhow::ensure!(
                min_speed > 0.0 && min_speed.is_finite(),
                "--min-speed must be > 0, got {min_speed}"
            );
            // Flags first: a bad flag is named before any clip is looked for.
            let base = ContactConfig::for_kind(kind);
            let cfg = ContactConfig {
                threshold: threshold.unwrap_or(base.threshold),
                max_foot_speed: max_foot_speed.unwrap_or(base.max_foot_speed),
                ..base
            };
            anyhow::ensure!(
                cfg.threshold.is_finite() && cfg.threshold > 0.0 && cfg.threshold <= 0.5,
                "--threshold {}: must be in (0, 0.5] m",
                cfg.threshold
            );
            anyhow::ensure!(
                cfg.max_foot_speed > 0.0,
                "--max-foot-speed {}: must be > 0 m/s",
                cfg.max_foot_speed
            );
            let dir = clip_folder(clips.as_deref())?;
            let robot = Robot::load_default()?;
            let c = Clip::load(&dir.join(&clip), &robot)?;
            let contacts = detect_contacts(&robot, &c, cfg);
            println!(
                "{}: {} frames at {} fps, ground at {:.3} m, contact below +{} m and {} m/s",
                clip,
                c.len(),
                c.fps,
                contacts.ground,
                cfg.threshold,
                cfg.max_foot_speed
            );
            let steps = match frames {
                Some(range) => {
                    let (a, b) = parse_range(&range, c.len())?;
                    vec![step_of_in_range(&robot, &c, &contacts, a, b, kind)?]
                }
                None => find_steps_of(&robot, &c, &contacts, min_speed, kind),
            };
            if steps.is_empty() {
                let what = match kind {
                    GaitKind::Running => "running step (single support + flight)",
                    GaitKind::Walking => "walking step (single support + double support)",
                };
                bail!("{clip}: no {what} at >= {min_speed} m/s");
            }
            print_steps(&steps.iter().take(top).collect::<Vec<_>>(), kind);
            let out = cache.join(format!("strides-{}.json", clip.trim_end_matches(".csv")));
            write_atomic(
                &out,
                serde_json::to_string_pretty(&serde_json::json!({
                    "clip": dir.join(&clip), "contact": cfg, "ground": contacts.ground, "candidates": steps
                }))?
                .as_bytes(),
            )?;
            println!(
                "wrote {} candidates to {} (derived data: local cache, never committed)",
                steps.len(),
                out.display()
            );
            Ok(())
        }
    }
}

/// `FIRST..LAST` of a clip of `frames` frames: FIRST < LAST <= its last frame.
fn parse_range(range: &str, frames: usize) -> Result<(usize, usize)> {
    let (a, b) = range
        .split_once("..")
        .and_then(|(a, b)| {
            Some((
                a.parse::<usize>().ok()?,
                b.trim_start_matches('=').parse::<usize>().ok()?,
            ))
        })
        .with_context(|| format!("--frames {range:?}: expected FIRST..LAST"))?;
    anyhow::ensure!(
        a < b,
        "--frames {range}: FIRST ({a}) must be before LAST ({b})"
    );
    anyhow::ensure!(
        b < frames,
        "--frames {range}: past the clip's last frame {}",
        frames.saturating_sub(1)
    );
    Ok((a, b))
}

/// Bezier degrees the gait format holds (16 coefficients at most); below 3 a curve cannot
/// follow a step (degree 0 fitted with a 0.9 rad error).
fn check_degree(degree: usize) -> Result<()> {
    anyhow::ensure!(
        (3..=15).contains(&degree),
        "--degree {degree}: must be in 3..=15"
    );
    Ok(())
}

/// Speeds finite and in (0, 10] m/s ([0, 10] for walking: 0 is stepping in place).
fn check_speeds(speeds: &[f64], walking: bool) -> Result<()> {
    let (lo, range) = if walking {
        (0.0, "[0, 10]")
    } else {
        (f64::MIN_POSITIVE, "(0, 10]")
    };
    for &v in speeds {
        anyhow::ensure!(
            v.is_finite() && v >= lo && v <= 10.0,
            "--speeds {v}: each speed must be in {range} m/s"
        );
    }
    Ok(())
}

fn print_row(r: &GaitRow) {
    let v = &r.violations;
    let last = if r.double_support_min_force.is_finite() {
        format!(
            "double support: least foot force {:.0} N",
            r.double_support_min_force
        )
    } else {
        format!("flight clearance {:.3} m", r.flight_min_height)
    };
    println!(
        "{:>5.2} m/s  {:<13} {:>4} it {:>7.1} s  eq {:.1e} (dyn {:.1e} N m)  ineq {:.1e}  RMS vs human {:.3} rad / {:.3} m  peak torque {:.0} N m  fit {:.4} m / {:.4} rad  {}",
        r.speed,
        match (r.resumed, r.converged, r.optimal) {
            (true, _, _) => "(resumed)",
            (_, true, true) => "converged",
            (_, true, false) => "feasible",
            _ => "NOT feasible",
        },
        r.iterations,
        r.seconds,
        v.max_equality_scaled(),
        v.dynamics,
        v.max_inequality(),
        r.rms_joint,
        r.rms_pelvis,
        r.peak_torque,
        r.fit_error.0,
        r.fit_error.1,
        last
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_are_checked_against_the_clip() {
        assert_eq!(parse_range("4314..4323", 8194).unwrap(), (4314, 4323));
        assert_eq!(parse_range("1..=5", 10).unwrap(), (1, 5));
        let e = parse_range("10..5", 8194).unwrap_err().to_string();
        assert!(e.contains("FIRST (10) must be before LAST (5)"), "{e}");
        let e = parse_range("0..100000", 8194).unwrap_err().to_string();
        assert!(e.contains("past the clip's last frame 8193"), "{e}");
        assert!(parse_range("a..b", 10).is_err());
        assert!(check_degree(0).is_err() && check_degree(16).is_err());
        assert!(check_degree(5).is_ok());
        assert!(
            check_speeds(&[3.0, f64::NAN], false).is_err() && check_speeds(&[-1.0], false).is_err()
        );
    }

    #[test]
    fn formulation_flags_are_the_formulations_serde_names() {
        for f in FormulationArg::value_variants() {
            let serde = serde_json::to_value(Formulation::from(*f)).unwrap();
            assert_eq!(serde.as_str(), Some(f.name().as_str()));
        }
    }
}
