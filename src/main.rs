//! The `chase` command line: argument parsing and dispatch only.
use anyhow::{Context, Result};
use chase_env::bench::{self, SimBenchConfig, SimBenchRow};
use chase_env::config::{FootCollision, RobotConfig};
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::{plot, standing, DomainRandomization, Robot};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;

mod course_cli;
mod retarget_cli;

#[derive(Parser)]
#[command(
    name = "chase",
    version,
    about = "Fast, controllable humanoid running on CPU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate the G1 holding its default pose; print and plot what it did.
    Sim {
        /// Robot config.
        #[arg(long, default_value_os_t = RobotConfig::default_path())]
        robot: PathBuf,
        /// Simulated seconds.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Multiplier of the PD gains (1 = running gains, which topple after about 2 s;
        /// 10 or more stands, measured).
        #[arg(long, default_value_t = 12.0)]
        gain_scale: f64,
        /// Output folder.
        #[arg(long, default_value = "runs/sim")]
        out: PathBuf,
    },
    /// Print the robot's joint table and write the assembled scene MJCF.
    Robot {
        /// Robot config.
        #[arg(long, default_value_os_t = RobotConfig::default_path())]
        robot: PathBuf,
        /// Where to write the scene XML.
        #[arg(long, default_value = "runs/robot/g1_scene.xml")]
        xml: PathBuf,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
    /// Dynamic retargeting of LAFAN-G1 clips.
    Retarget {
        #[command(subcommand)]
        which: RetargetCommand,
    },
    /// Train the running policy with PPO (config: configs/train/*.toml).
    Train {
        /// Training config.
        #[arg(default_value = "configs/train/running_kinematic.toml")]
        config: PathBuf,
        /// Override the number of iterations.
        #[arg(long)]
        iterations: Option<usize>,
        /// Output folder (default runs/train-<unix time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue the run in this folder from its last checkpoint (its own config).
        #[arg(long, conflicts_with = "out")]
        resume: Option<PathBuf>,
    },
    /// Export a training run's checkpoint as self-describing TorchScript.
    Export {
        /// The run folder (holds run.json and model.ot).
        run: PathBuf,
        /// Output file (default RUN/policy.pt).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write the compared observations and in-training actor means as JSON (what
        /// `scripts/check_policy_python` feeds to Python's `torch.jit.load`).
        #[arg(long)]
        samples: Option<PathBuf>,
    },
    /// Run an exported policy on the G1 in MuJoCo; plot commanded vs achieved velocity.
    Play {
        /// Exported policy (.pt).
        policy: PathBuf,
        /// Gait library for the phase clock.
        #[arg(long, default_value = "cache/retarget/dynamic.json")]
        library: PathBuf,
        /// Forward speed after the ramp (m/s).
        #[arg(long, default_value_t = 3.0)]
        speed: f64,
        /// Seconds.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Ramp from 0.3 x speed over this many seconds (0: the speed from the start; for a
        /// single-speed policy).
        #[arg(long, default_value_t = 3.0)]
        ramp: f64,
        /// Output folder.
        #[arg(long, default_value = "runs/play")]
        out: PathBuf,
    },
    /// Evaluation protocols of an exported policy (DESIGN.md section 6).
    Eval {
        #[command(subcommand)]
        which: EvalCommand,
    },
    /// Obstacle courses with the autonomy stack (kinematic stand-in robot).
    Course {
        #[command(subcommand)]
        which: CourseCommand,
    },
}

#[derive(Subcommand)]
enum RetargetCommand {
    /// Contact timing and the most periodic running steps of a clip (saved to the cache).
    Strides {
        /// Folder of the LAFAN-G1 clips (else CHASE_LAFAN_DIR, else ../shared/data/lafan1_g1).
        #[arg(long)]
        clips: Option<PathBuf>,
        /// Clip file name in that folder.
        #[arg(long, default_value = "sprint1_subject2.csv")]
        clip: String,
        /// Slowest step considered (m/s).
        #[arg(long, default_value_t = 2.5)]
        min_speed: f64,
        /// Candidates printed.
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Evaluate the step starting in this frame range instead, e.g. 4836..4860.
        #[arg(long)]
        frames: Option<String>,
        /// Contact height threshold above the ground (m).
        #[arg(long, default_value_t = 0.03)]
        threshold: f64,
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
        /// dynamic (the method), kinematic (no dynamics rows) or posture (no human data).
        #[arg(long, default_value = "dynamic")]
        formulation: String,
        /// Speeds in continuation order (m/s), comma separated.
        #[arg(
            long,
            default_value = "3.6,3.4,3.2,3.0,2.8,2.6,2.4,2.2,2.0,1.8,1.6,1.4,1.2",
            value_delimiter = ','
        )]
        speeds: Vec<f64>,
        /// Clip of the human step.
        #[arg(long, default_value = "sprint1_subject2.csv")]
        clip: String,
        /// Frame range of the human step, e.g. 4314..4323 (default: the most periodic
        /// step of the clip within 0.15 m/s of the fastest speed).
        #[arg(long)]
        frames: Option<String>,
        /// Intervals in single support.
        #[arg(long, default_value_t = 10)]
        single_support: usize,
        /// Intervals in flight.
        #[arg(long, default_value_t = 5)]
        flight: usize,
        /// Box (infinity-norm) trust region instead of the 2-norm one.
        #[arg(long)]
        box_trust_region: bool,
        /// Multiplier on the G1's torque limits (an ablation knob; 1 = the robot's).
        #[arg(long, default_value_t = 1.0)]
        effort_scale: f64,
        /// SQP iteration limit per gait.
        #[arg(long, default_value_t = 150)]
        max_iter: usize,
        /// Bezier degree per domain (6: degree 5, the authors', misses the 0.02 rad fit
        /// target on the optimized 2.6-3.0 m/s gaits by up to 0.004 rad).
        #[arg(long, default_value_t = 6)]
        degree: usize,
        /// Output library (default cache/retarget/<formulation>.json; never committed).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Work folder of finished gaits, reports and plots (default
        /// cache/retarget/<formulation>/); a rerun resumes from it.
        #[arg(long)]
        work: Option<PathBuf>,
    },
    /// Re-verify a gait library: format, joint order, periodicity of the nodes, continuity.
    Check {
        /// The library file.
        library: PathBuf,
    },
}

#[derive(Subcommand)]
enum EvalCommand {
    /// The issue-4 learning target: robots with the training randomization (pushes too),
    /// one forward speed commanded for a whole episode; mean episode length, and the
    /// forward speed of the robots still up over the last 5 s.
    Target {
        /// Exported policy (.pt).
        policy: PathBuf,
        /// Gait library the policy tracks.
        #[arg(long, default_value = "cache/retarget/dynamic.json")]
        library: PathBuf,
        /// Commanded forward speed (m/s).
        #[arg(long, default_value_t = 3.6)]
        speed: f64,
        /// Robots.
        #[arg(long, default_value_t = 64)]
        envs: usize,
        /// Episode length (s).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Robot config (a sim-to-sim variant: `configs/robot/sim2sim/*.toml`).
        #[arg(long, default_value = "configs/robot/g1.toml")]
        robot: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-target")]
        out: PathBuf,
    },
    /// Sim-to-sim: the learning-target protocol on the training robot and on each variant
    /// in a folder (finer timestep, RK4, elliptic cones, CG, capsule feet), one table.
    Sim2sim {
        /// Exported policy (.pt).
        policy: PathBuf,
        /// Gait library the policy tracks.
        #[arg(long, default_value = "cache/retarget/dynamic.json")]
        library: PathBuf,
        /// Folder of robot-config variants.
        #[arg(long, default_value = "configs/robot/sim2sim")]
        variants: PathBuf,
        /// Commanded forward speed (m/s).
        #[arg(long, default_value_t = 3.6)]
        speed: f64,
        /// Robots per variant.
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Episode length (s).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-sim2sim")]
        out: PathBuf,
    },
    /// The paper's Fig. 3 reference-tracking protocol: robots with the training domain
    /// randomization, a few seconds at the training speed; mean time-averaged squared
    /// output error and failures.
    Tracking {
        /// Exported policy (.pt).
        policy: PathBuf,
        /// Gait library the policy tracks.
        #[arg(long, default_value = "cache/retarget/dynamic.json")]
        library: PathBuf,
        /// Forward speed (m/s).
        #[arg(long, default_value_t = 3.6)]
        speed: f64,
        /// Robots.
        #[arg(long, default_value_t = 200)]
        envs: usize,
        /// Seconds.
        #[arg(long, default_value_t = 7.0)]
        seconds: f64,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// The paper's Table I velocity-tracking protocol in MuJoCo (ramp, lateral and yaw-rate
    /// steps, randomized torso and damping); e_vx, e_vy, e_yaw-rate and failures per speed.
    Velocity {
        /// Exported policy (.pt).
        policy: PathBuf,
        /// Gait library for the phase clock (the one the policy trained with).
        #[arg(long, default_value = "cache/retarget/dynamic.json")]
        library: PathBuf,
        /// Target speeds (m/s).
        #[arg(long, default_value = "1.4,2.0,2.6,3.2", value_delimiter = ',')]
        speeds: Vec<f64>,
        /// Trials (robots) per speed.
        #[arg(long, default_value_t = 50)]
        trials: usize,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed of the randomization.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-velocity")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum CourseCommand {
    /// Run one course; write a JSON summary and SVG plots.
    Run {
        /// A course file (TOML); else one is generated from --kind and --seed.
        #[arg(long)]
        course: Option<PathBuf>,
        /// Kind of generated course: posts, slalom, gap, wall, mixed.
        #[arg(long, default_value = "mixed")]
        kind: String,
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
        #[arg(long, default_value = "configs/autonomy/stack.toml")]
        config: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "runs/course")]
        out: PathBuf,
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
        #[arg(long, default_value = "mixed")]
        kind: String,
        /// Stack config.
        #[arg(long, default_value = "configs/autonomy/stack.toml")]
        config: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "runs/course-bench")]
        out: PathBuf,
    },
    /// Write a generated course to a TOML file.
    Write {
        /// Kind: posts, slalom, gap, wall, mixed.
        #[arg(long, default_value = "mixed")]
        kind: String,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Destination file.
        file: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// End-to-end PPO throughput on the running task (collection, learning; 1 and 2 threads).
    Train {
        /// Training config (network sizes, envs, steps).
        #[arg(default_value = "configs/train/running_kinematic.toml")]
        config: PathBuf,
        /// Measured iterations per thread count (after one warm-up).
        #[arg(long, default_value_t = 5)]
        iterations: usize,
        /// Output folder.
        #[arg(long, default_value = "runs/bench-train")]
        out: PathBuf,
    },
    /// Raw mj_step vs the batched environment (1 and 2 threads), chosen vs full collision.
    Sim {
        /// Robot config.
        #[arg(long, default_value_os_t = RobotConfig::default_path())]
        robot: PathBuf,
        /// Environments in the batch.
        #[arg(long, default_value_t = 64)]
        envs: usize,
        /// Physics steps per 50 Hz policy step (timestep = 0.02 / decimation).
        #[arg(long, default_value_t = 4)]
        decimation: usize,
        /// Simulated seconds per environment per row.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Interleaved repetitions per row (the median is reported).
        #[arg(long, default_value_t = 5)]
        reps: usize,
        /// Output folder for the JSON report.
        #[arg(long, default_value = "runs/bench-sim")]
        out: PathBuf,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Sim {
            robot,
            seconds,
            gain_scale,
            out,
        } => run_sim(robot, seconds, gain_scale, out),
        Command::Robot { robot, xml } => run_robot(robot, xml),
        Command::Bench {
            which:
                BenchCommand::Sim {
                    robot,
                    envs,
                    decimation,
                    seconds,
                    reps,
                    out,
                },
        } => run_bench_sim(robot, envs, decimation, seconds, reps, out),
        Command::Course { which } => course_cli::run(which),
        Command::Bench {
            which:
                BenchCommand::Train {
                    config,
                    iterations,
                    out,
                },
        } => {
            let cfg = chase_agents::train::TrainConfig::load(&chase_env::config::resolve(&config))?;
            let rows = chase_agents::bench::bench_train(&cfg, &[1, 2], iterations)?;
            println!(
                "{:>7} {:>6} {:>15} {:>22} {:>14} {:>12} {:>12} {:>16}",
                "threads",
                "envs",
                "physics [1/s]",
                "collect, old [1/s]",
                "collect [1/s]",
                "learn [1/s]",
                "total [1/s]",
                "collect/physics"
            );
            for r in &rows {
                println!(
                    "{:>7} {:>6} {:>15.0} {:>22.0} {:>14.0} {:>12.0} {:>12.0} {:>16.2}",
                    r.threads,
                    r.num_envs,
                    r.physics_sps,
                    r.collect_sps_all_threads,
                    r.collect_sps,
                    r.learn_sps,
                    r.total_sps,
                    r.collect_sps / r.physics_sps
                );
            }
            println!(
                "collection, 1 inference thread / all threads: {:.2}x (1 thread), {:.2}x (2 threads)",
                rows[0].collect_sps / rows[0].collect_sps_all_threads,
                rows[1].collect_sps / rows[1].collect_sps_all_threads
            );
            println!(
                "2 threads / 1 thread: {:.2}x total",
                rows[1].total_sps / rows[0].total_sps
            );
            std::fs::create_dir_all(&out)?;
            write_atomic(
                &out.join("bench_train.json"),
                serde_json::to_string_pretty(
                    &serde_json::json!({"rows": rows, "iterations": iterations}),
                )?
                .as_bytes(),
            )?;
            RunRecord::new(cfg.seed, serde_json::to_value(&cfg)?).write(&out)?;
            println!("wrote {}/bench_train.json", out.display());
            Ok(())
        }
        Command::Retarget { which } => retarget_cli::run(which),
        Command::Export { run, out, samples } => {
            let out = out.unwrap_or_else(|| run.join("policy.pt"));
            let (meta, agreement) = chase_agents::play::export_run(&run, &out)?;
            println!(
                "wrote {} ({} joints, {} observations, config {}); reloaded, its actions on {} \
                 running-task observations differ from the training actor mean by at most {:.1e}",
                out.display(),
                meta.joint_names.len(),
                meta.obs_dim(),
                meta.config_hash,
                agreement.rows,
                agreement.max_abs_diff
            );
            if agreement.max_abs_diff > 1e-5 {
                anyhow::bail!(
                    "{}: exported actions differ from the actor mean by {:.2e} (> 1e-5)",
                    out.display(),
                    agreement.max_abs_diff
                );
            }
            if let Some(path) = samples {
                write_atomic(&path, serde_json::to_string(&agreement)?.as_bytes())?;
                println!("wrote {}", path.display());
            }
            Ok(())
        }
        Command::Eval {
            which:
                EvalCommand::Target {
                    policy,
                    library,
                    speed,
                    envs,
                    seconds,
                    threads,
                    seed,
                    robot,
                    out,
                },
        } => {
            let r = chase_agents::eval::running_target(
                &policy,
                &chase_env::config::resolve(&library),
                &chase_env::config::resolve(&robot),
                speed,
                envs,
                seconds,
                threads,
                seed,
            )?;
            println!(
                "{:.2} m/s, {} robots, {:.0} s, training randomization: mean episode {:.2} s, {} up at the end; \
                 their forward speed over the last {:.0} s {:.3} +- {:.3} m/s (mean |error| {:.3})",
                r.speed,
                r.envs,
                r.seconds,
                r.mean_episode_s,
                r.survivors,
                r.window_s,
                r.final_speed.mean,
                r.final_speed.std,
                r.final_speed_error
            );
            let record = chase_env::provenance::RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "speed": speed, "envs": envs, "seconds": seconds}),
            );
            chase_agents::eval::write_running_target(&r, &record, &out)
                .map_err(anyhow::Error::msg)?;
            println!("wrote {}", out.join("running_target.json").display());
            Ok(())
        }
        Command::Eval {
            which:
                EvalCommand::Sim2sim {
                    policy,
                    library,
                    variants,
                    speed,
                    envs,
                    seconds,
                    threads,
                    seed,
                    out,
                },
        } => {
            let dir = chase_env::config::resolve(&variants);
            let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
                .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().and_then(|x| x.to_str()) == Some("toml"))
                .collect();
            found.sort();
            let configs: Vec<(String, PathBuf)> = std::iter::once((
                "training (g1.toml)".to_string(),
                chase_env::config::RobotConfig::default_path(),
            ))
            .chain(found.into_iter().map(|p| {
                let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("?");
                (name.to_string(), p)
            }))
            .collect();
            println!(
                "{:<22} {:>9} {:>13} {:>6} {:>22} {:>10}",
                "physics", "dt [ms]", "episode [s]", "up", "speed, last 5 s", "|error|"
            );
            let mut rows = vec![];
            let mut series = vec![];
            for (name, c) in &configs {
                let dt = chase_env::config::RobotConfig::load(c)?.sim.timestep;
                let r = chase_agents::eval::running_target(
                    &policy,
                    &chase_env::config::resolve(&library),
                    c,
                    speed,
                    envs,
                    seconds,
                    threads,
                    seed,
                )?;
                println!(
                    "{:<22} {:>9.1} {:>13.2} {:>3}/{:<2} {:>13.3} +- {:<5.3} {:>10.3}",
                    name,
                    dt * 1e3,
                    r.mean_episode_s,
                    r.survivors,
                    r.envs,
                    r.final_speed.mean,
                    r.final_speed.std,
                    r.final_speed_error
                );
                series.push((
                    name.clone(),
                    r.trace
                        .iter()
                        .filter(|s| s.2 > 0)
                        .map(|s| (s.0, s.1))
                        .collect::<Vec<_>>(),
                ));
                rows.push(
                    serde_json::json!({"physics": name, "config": c, "timestep": dt, "result": r}),
                );
            }
            std::fs::create_dir_all(&out)?;
            let record = chase_env::provenance::RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "variants": variants, "speed": speed, "envs": envs, "seconds": seconds}),
            );
            write_atomic(
                &out.join("sim2sim.json"),
                serde_json::to_string_pretty(&serde_json::json!({"run": record, "rows": rows}))?
                    .as_bytes(),
            )?;
            let plotted: Vec<plot::Series> = series
                .iter()
                .map(|(label, points)| plot::Series {
                    label,
                    points: points.clone(),
                })
                .collect();
            plot::line_chart(
                &out.join("sim2sim.svg"),
                &format!("sim-to-sim at {speed} m/s: mean forward speed of the robots up"),
                "time (s)",
                "forward speed (m/s)",
                &plotted,
            )
            .map_err(anyhow::Error::msg)?;
            println!("wrote {}", out.join("sim2sim.json").display());
            Ok(())
        }
        Command::Eval {
            which:
                EvalCommand::Tracking {
                    policy,
                    library,
                    speed,
                    envs,
                    seconds,
                    threads,
                    seed,
                },
        } => {
            let r = chase_agents::eval::reference_tracking(
                &policy,
                &chase_env::config::resolve(&library),
                speed,
                envs,
                seconds,
                threads,
                seed,
            )?;
            println!(
                "{:.2} m/s, {} robots, {:.1} s: squared output error {:.4} +- {:.4}, {} fell",
                r.speed, r.envs, seconds, r.error.mean, r.error.std, r.failures
            );
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
        Command::Eval {
            which:
                EvalCommand::Velocity {
                    policy,
                    library,
                    speeds,
                    trials,
                    threads,
                    seed,
                    out,
                },
        } => {
            anyhow::ensure!(trials > 0, "--trials must be >= 1");
            let res = chase_agents::eval::velocity_tracking(
                &policy,
                &chase_env::config::resolve(&library),
                &speeds,
                trials,
                threads,
                seed,
            )?;
            // The paper's best column (goal + CLF + dynamic library), e_vx in m/s.
            let paper = [(1.4, 0.139), (2.0, 0.104), (2.6, 0.081), (3.2, 0.076)];
            println!(
                "{:>6} {:>16} {:>16} {:>16} {:>9} {:>10}",
                "speed", "e_vx [m/s]", "e_vy [m/s]", "e_wz [rad/s]", "failures", "vx 4-6 s"
            );
            for r in &res {
                println!(
                    "{:>6.2} {:>7.3} +- {:<6.3} {:>7.3} +- {:<6.3} {:>7.3} +- {:<6.3} {:>5}/{:<3} {:>10.2}",
                    r.speed, r.e_vx.mean, r.e_vx.std, r.e_vy.mean, r.e_vy.std, r.e_wz.mean,
                    r.e_wz.std, r.failures, r.trials, r.vx_4_6s
                );
            }
            std::fs::create_dir_all(&out)?;
            let record = chase_env::provenance::RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "speeds": speeds, "trials": trials}),
            );
            chase_env::provenance::write_atomic(
                &out.join("velocity_tracking.json"),
                serde_json::to_string_pretty(&serde_json::json!({"run": record, "results": res}))?
                    .as_bytes(),
            )?;
            let ours: Vec<(f64, f64)> = res.iter().map(|r| (r.speed, r.e_vx.mean)).collect();
            plot::line_chart(
                &out.join("e_vx.svg"),
                "forward-velocity tracking error (Table I protocol)",
                "target speed [m/s]",
                "e_vx [m/s]",
                &[
                    plot::Series {
                        label: "this policy",
                        points: ours,
                    },
                    plot::Series {
                        label: "paper, best column",
                        points: paper.to_vec(),
                    },
                ],
            )
            .map_err(anyhow::Error::msg)?;
            println!("wrote {}", out.join("velocity_tracking.json").display());
            Ok(())
        }
        Command::Play {
            policy,
            library,
            speed,
            seconds,
            ramp,
            out,
        } => {
            let log = chase_agents::play::play(
                &policy,
                &chase_env::config::resolve(&library),
                speed,
                seconds,
                ramp,
            )?;
            let last = log.last().copied();
            std::fs::create_dir_all(&out)?;
            let pts = |f: &dyn Fn(&chase_agents::play::PlaySample) -> f64| {
                log.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>()
            };
            plot::line_chart(
                &out.join("velocity.svg"),
                &format!("{}: commanded vs achieved", policy.display()),
                "time [s]",
                "[m/s] / [m]",
                &[
                    plot::Series {
                        label: "vx commanded",
                        points: pts(&|s| s.command[0]),
                    },
                    plot::Series {
                        label: "vx achieved",
                        points: pts(&|s| s.achieved[0]),
                    },
                    plot::Series {
                        label: "vy achieved",
                        points: pts(&|s| s.achieved[1]),
                    },
                    plot::Series {
                        label: "pelvis height",
                        points: pts(&|s| s.pelvis_z),
                    },
                ],
            )
            .map_err(anyhow::Error::msg)?;
            write_atomic(
                &out.join("play.json"),
                serde_json::to_string(&log)?.as_bytes(),
            )?;
            match last {
                Some(s) => println!("ran {:.2} s (of {seconds}); last: commanded {:.2} m/s, achieved {:.2} m/s, pelvis {:.2} m; wrote {}/velocity.svg, play.json", s.t, s.command[0], s.achieved[0], s.pelvis_z, out.display()),
                None => println!("no steps"),
            }
            Ok(())
        }
        Command::Train {
            config,
            iterations,
            out,
            resume,
        } => {
            let (mut cfg, out, resuming) = match resume {
                Some(run) => (chase_agents::train::run_config(&run)?, run, true),
                None => {
                    let cfg = chase_agents::train::TrainConfig::load(&chase_env::config::resolve(
                        &config,
                    ))?;
                    let out = out.unwrap_or_else(|| {
                        let t = std::time::SystemTime::now()
                            .duration_since(std::time::UNIX_EPOCH)
                            .map(|d| d.as_secs())
                            .unwrap_or(0);
                        PathBuf::from(format!("runs/train-{t}"))
                    });
                    (cfg, out, false)
                }
            };
            if let Some(n) = iterations {
                cfg.iterations = n;
            }
            let stats =
                chase_agents::train::train(&cfg, &out, resuming, |line| eprintln!("{line}"))?;
            let last = stats.last().map(|s| s.mean_reward).unwrap_or(f64::NAN);
            println!("trained {} iterations, last reward/step {last:.4}; wrote {}/metrics.csv, learning_curve.svg, model.ot, run.json", stats.len(), out.display());
            Ok(())
        }
    }
}

fn run_sim(robot_path: PathBuf, seconds: f64, gain_scale: f64, out: PathBuf) -> Result<()> {
    let mut cfg = RobotConfig::load(&robot_path)?;
    cfg.pd.gain_scale = gain_scale;
    cfg.validate(&robot_path)?;
    let robot = Robot::build(cfg.clone())?;
    println!(
        "G1: nq {} nv {} nu {}, timestep {} s, MuJoCo {}",
        robot.model.nq(),
        robot.model.nv(),
        robot.model.nu(),
        robot.model.timestep(),
        mujoco_sys::version_string()
    );
    let tr = standing::hold_default_pose(&robot, &robot.model, seconds, 0.02);
    println!(
        "{:>6} {:>9} {:>12} {:>8}",
        "t [s]", "pelvis z", "max |dq|", "contacts"
    );
    for k in (0..tr.time.len()).step_by(25) {
        println!(
            "{:>6.2} {:>9.3} {:>12.4} {:>8}",
            tr.time[k], tr.pelvis_z[k], tr.max_joint_error[k], tr.contacts[k]
        );
    }
    match tr.fell_at {
        Some(t) => println!("fell (pelvis < {} m) at {t:.2} s", standing::FALL_HEIGHT),
        None => println!("stood {seconds} s with gain scale {gain_scale}"),
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let pts = |ys: &[f64]| tr.time.iter().copied().zip(ys.iter().copied()).collect();
    plot::line_chart(
        &out.join("pelvis_height.svg"),
        &format!("G1 holding its default pose (PD gains x{gain_scale})"),
        "time [s]",
        "[m] / [rad]",
        &[
            plot::Series {
                label: "pelvis height [m]",
                points: pts(&tr.pelvis_z),
            },
            plot::Series {
                label: "max joint error [rad]",
                points: pts(&tr.max_joint_error),
            },
        ],
    )
    .map_err(anyhow::Error::msg)?;
    write_atomic(
        &out.join("trace.json"),
        serde_json::to_string(&tr)?.as_bytes(),
    )?;
    RunRecord::new(0, serde_json::to_value(&cfg)?).write(&out)?;
    println!(
        "wrote {}/pelvis_height.svg, trace.json, run.json",
        out.display()
    );
    Ok(())
}

fn run_robot(robot_path: PathBuf, xml: PathBuf) -> Result<()> {
    let robot = Robot::from_config_file(&robot_path)?;
    println!(
        "{:>3} {:<28} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6}",
        "#", "joint", "default", "K", "D", "effort", "scale", "mirror"
    );
    for (i, n) in robot.joint_names.iter().enumerate() {
        let p = robot.mirror.joint_partner[i];
        println!(
            "{:>3} {:<28} {:>8.3} {:>8.3} {:>8.3} {:>7.1} {:>7.4} {:>+3}{:>3}",
            i,
            n,
            robot.default_joint_pos[i],
            robot.kp[i],
            robot.kd[i],
            robot.effort[i],
            robot.action_scale[i],
            robot.mirror.joint_sign[i] as i32,
            p
        );
    }
    println!(
        "model: {} kB, {} geoms, feet {:?}",
        robot.model.size_bytes() / 1024,
        robot.model.ngeom(),
        robot.foot_geoms
    );
    write_atomic(&xml, robot.xml.as_bytes())?;
    println!("wrote {}", xml.display());
    Ok(())
}

fn named(mut row: SimBenchRow, name: &str) -> SimBenchRow {
    row.name = name.to_string();
    row
}

fn run_bench_sim(
    robot_path: PathBuf,
    envs: usize,
    decimation: usize,
    seconds: f64,
    reps: usize,
    out: PathBuf,
) -> Result<()> {
    anyhow::ensure!(
        reps >= 1 && envs >= 1 && decimation >= 1,
        "--reps, --envs and --decimation must be >= 1"
    );
    let mut cfg = RobotConfig::load(&robot_path)?;
    cfg.sim.timestep = 0.02 / decimation as f64;
    cfg.validate(&robot_path)?;
    let bc = SimBenchConfig {
        num_envs: envs,
        decimation,
        seconds,
        episode_s: 2.0,
    };
    let mut capsules = cfg.clone();
    capsules.collision.feet = FootCollision::Capsules;
    let chosen = Arc::new(Robot::build(cfg.clone())?);
    let capsules = Arc::new(Robot::build(capsules)?);
    let friction = DomainRandomization {
        joint_frictionloss: [0.0, 0.3],
        ..Default::default()
    };
    type Job<'a> = Box<dyn Fn() -> SimBenchRow + 'a>;
    let jobs: Vec<Job> = vec![
        Box::new(|| named(bench::raw_mj_step(&chosen, &bc), "chosen: raw mj_step")),
        Box::new(|| bench::batched(&chosen, &bc, 1, None, "chosen: env")),
        Box::new(|| bench::batched(&chosen, &bc, 2, None, "chosen: env")),
        Box::new(|| {
            bench::batched(
                &chosen,
                &bc,
                2,
                Some(DomainRandomization::default()),
                "chosen: env + DR",
            )
        }),
        Box::new(|| {
            bench::batched(
                &chosen,
                &bc,
                2,
                Some(friction.clone()),
                "chosen: env + DR + joint friction",
            )
        }),
        Box::new(|| {
            named(
                bench::raw_mj_step(&capsules, &bc),
                "mjlab capsule feet: raw mj_step",
            )
        }),
        Box::new(|| bench::batched(&capsules, &bc, 1, None, "mjlab capsule feet: env")),
        Box::new(|| bench::batched(&capsules, &bc, 2, None, "mjlab capsule feet: env")),
    ];
    // Interleaved repetitions, median per row: this VM's speed drifts by +-20 % over
    // seconds, so back-to-back rows would compare different machine states.
    let mut runs: Vec<Vec<SimBenchRow>> = vec![Vec::new(); jobs.len()];
    for rep in 0..reps {
        let t0 = std::time::Instant::now();
        for (i, job) in jobs.iter().enumerate() {
            runs[i].push(job());
        }
        let left = t0.elapsed().as_secs_f64() * (reps - rep - 1) as f64;
        eprintln!(
            "[bench] repetition {}/{reps} done, about {left:.0} s left",
            rep + 1
        );
    }
    let rows: Vec<SimBenchRow> = runs
        .into_iter()
        .map(|mut r| {
            r.sort_by(|a, b| a.physics_steps_per_s.total_cmp(&b.physics_steps_per_s));
            r.swap_remove(r.len() / 2)
        })
        .collect();
    println!(
        "{:<40} {:>7} {:>3} {:>3} {:>12} {:>11} {:>8} {:>8} {:>8}",
        "row", "dt", "dec", "thr", "phys st/s", "policy st/s", "us/step", "contacts", "RTF"
    );
    for r in &rows {
        println!(
            "{:<40} {:>7.4} {:>3} {:>3} {:>12.0} {:>11.0} {:>8.2} {:>8.1} {:>8.0}",
            r.name,
            r.timestep,
            r.decimation,
            r.threads,
            r.physics_steps_per_s,
            r.policy_steps_per_s,
            r.us_per_physics_step,
            r.mean_contacts,
            r.real_time_factor
        );
    }
    let ratio = |a: usize, b: usize| rows[a].physics_steps_per_s / rows[b].physics_steps_per_s;
    let ratios = serde_json::json!({
        "chosen_env1_over_raw": ratio(1, 0),
        "chosen_env2_over_env1": ratio(2, 1),
        "chosen_envDR_over_env2": ratio(3, 2),
        "chosen_envDRfriction_over_envDR": ratio(4, 3),
        "capsules_env1_over_raw": ratio(6, 5),
        "capsules_env2_over_env1": ratio(7, 6),
        "chosen_raw_over_capsules_raw": ratio(0, 5),
    });
    println!("ratios: {}", serde_json::to_string_pretty(&ratios)?);
    std::fs::create_dir_all(&out)?;
    write_atomic(
        &out.join("bench_sim.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({"config": bc, "repetitions": reps, "rows": rows, "ratios": ratios}),
        )?
        .as_bytes(),
    )?;
    RunRecord::new(1, serde_json::to_value(&cfg)?).write(&out)?;
    println!("wrote {}/bench_sim.json", out.display());
    Ok(())
}
