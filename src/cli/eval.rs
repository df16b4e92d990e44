//! `chase eval ...`: the evaluation protocols of an exported policy.
use crate::cli::{input, input_or_default};
use anyhow::Result;
use chase_agents::{eval, sim2sim};
use chase_env::provenance::RunRecord;
use clap::Subcommand;
use std::path::{Path, PathBuf};

/// Evaluation protocols of an exported policy.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The issue-4 learning target: robots with the training randomization (pushes too),
    /// one forward speed commanded for a whole episode; mean episode length, and the
    /// forward speed of the robots still up over the last 5 s.
    Target {
        /// Exported policy (.pt), or a policy set (a folder with policies.toml: the policy
        /// whose range holds the speed runs), relative to the working directory.
        policy: PathBuf,
        /// Gait library the policy tracks.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::LIBRARY)]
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
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::ROBOT)]
        robot: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-target")]
        out: PathBuf,
    },
    /// An exported policy from its file alone, as an outside client runs it: the metadata's
    /// PD law, phase clock and running start, no gait library; the Table I randomization;
    /// falls, forward speed over the last 5 s and leg clearance.
    Deployed {
        /// Exported policy (.pt, metadata format 2), or a policy set (a folder with
        /// policies.toml: the policy whose range holds --speed runs).
        policy: PathBuf,
        /// Robot config (the training physics or a sim-to-sim variant).
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::ROBOT)]
        robot: PathBuf,
        /// Replace the robot config's foot friction (`collision.foot_friction`, in (0, 10]):
        /// the floor the policy runs on (the training draws U(0.3, 1.6); g1.toml's 0.6 is
        /// the floor of Table I).
        #[arg(long)]
        foot_friction: Option<f64>,
        /// Commanded forward speed (m/s).
        #[arg(long, default_value_t = 3.6)]
        speed: f64,
        /// Robots.
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Seconds.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also render the first robot (until it falls) to this MP4 and a PNG filmstrip
        /// beside it (FILE.filmstrip.png). Needs ffmpeg.
        #[arg(long, value_name = "FILE.mp4")]
        video: Option<PathBuf>,
    },
    /// Start, stop and switch: a policy set (a folder with policies.toml, or one exported
    /// policy) run from its files alone through a schedule of forward-speed commands, the
    /// walking / running switch with its hysteresis inside; per segment the forward speed
    /// over its second half, falls, switches and leg clearance; startstop.json and
    /// startstop.svg (commanded vs achieved speed).
    Startstop {
        /// Policy set folder (policies.toml), policies.toml itself, or one exported policy.
        policy: PathBuf,
        /// Commands as [~]VX[/VY/WZ]:SECONDS,... (m/s, rad/s, s; `~`: a linear ramp to VX
        /// over SECONDS from the previous segment's speed, else VX held; VY and WZ, when
        /// given, held over the segment). The default is the headline protocol: 0 for 2 s,
        /// a ramp to 3.2 m/s over 4 s, 4 s held, a ramp to 0 over 4 s, 4 s held.
        #[arg(long, default_value = chase_agents::startstop::DEFAULT_SCHEDULE)]
        schedule: String,
        /// Start from the default standing pose at rest, or on the first policy's running
        /// start.
        #[arg(long, value_enum, default_value = "standing")]
        start: StartFlag,
        /// Robot config (the training physics or a sim-to-sim variant). Relative to the
        /// working directory; the default falls back to the repository root's file when the
        /// working directory has none.
        #[arg(long, default_value = crate::cli::ROBOT)]
        robot: PathBuf,
        /// Robots (Table I randomization).
        #[arg(long, default_value_t = 50)]
        envs: usize,
        /// Threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-startstop")]
        out: PathBuf,
    },
    /// Sim-to-sim: the learning-target protocol on the training robot and on each variant
    /// in a folder (finer timestep, RK4, elliptic cones, CG, capsule feet), one table.
    Sim2sim {
        /// Exported policy (.pt), or a policy set (a folder with policies.toml: the policy
        /// whose range holds the speed runs), relative to the working directory.
        policy: PathBuf,
        /// Gait library the policy tracks.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::LIBRARY)]
        library: PathBuf,
        /// Folder of robot-config variants.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::SIM2SIM)]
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
        /// Exported policy (.pt), or a policy set (a folder with policies.toml: the policy
        /// whose range holds the speed runs), relative to the working directory.
        policy: PathBuf,
        /// Gait library the policy tracks.
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::LIBRARY)]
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
        /// Exported policy (.pt), or a policy set (a folder with policies.toml: the policy
        /// whose range holds the speed runs), relative to the working directory.
        policy: PathBuf,
        /// Gait library for the phase clock (the one the policy trained with).
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::LIBRARY)]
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
        /// Robot config (the training physics or a sim-to-sim variant such as
        /// configs/robot/sim2sim/mjlab-full-collision.toml). Relative to the working
        /// directory; the default falls back to the repository root's file when the working
        /// directory has none.
        #[arg(long, default_value = crate::cli::ROBOT)]
        robot: PathBuf,
        /// Noise of the linear-velocity estimate (m/s, U(-a, a) per component and step) for
        /// a policy that reads one (export format 4, `observation_tail`); the other
        /// observation terms keep their training noise. Default: each policy's own training
        /// amplitude as its export records it (format 5), 0.2 for an earlier export.
        /// Ignored by a policy without it.
        #[arg(long)]
        velocity_noise: Option<f64>,
        /// Output folder.
        #[arg(long, default_value = "runs/eval-velocity")]
        out: PathBuf,
    },
}

/// `--start` of `chase eval startstop`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum StartFlag {
    /// The default standing pose at rest.
    Standing,
    /// The first policy's running start.
    Running,
}

impl From<StartFlag> for chase_agents::startstop::Start {
    fn from(s: StartFlag) -> Self {
        match s {
            StartFlag::Standing => chase_agents::startstop::Start::Standing,
            StartFlag::Running => chase_agents::startstop::Start::Running,
        }
    }
}

/// The exported policy that runs `speed` for `policy`, one file or a policy set (its
/// policy whose range holds the speed, else the nearest range's).
///
/// One file passes through unread (the protocol loads and checks it, format-1 metadata
/// included); a set is loaded for the robot of `robot` (a protocol's `--robot`).
pub fn policy_for(policy: &Path, speed: f64, robot: &Path) -> Result<PathBuf> {
    let path = input(policy);
    let is_set = path.is_dir() || path.extension().is_some_and(|e| e == "toml");
    if !is_set {
        return Ok(path);
    }
    let robot = chase_env::Robot::from_config_file(robot)?;
    let set = chase_agents::policy_set::PolicySet::load(&path, &robot)?;
    Ok(set.policy_path(set.initial(speed)))
}

/// Runs one protocol, prints its table and writes its report.
pub fn run(args: Args) -> Result<()> {
    match args.which {
        Command::Startstop {
            policy,
            schedule,
            start,
            robot,
            envs,
            threads,
            seed,
            out,
        } => {
            crate::cli::output_folder(&out)?;
            let segments = chase_agents::startstop::parse_schedule(&schedule)?;
            let robot = std::sync::Arc::new(chase_env::Robot::from_config_file(
                &input_or_default(&robot, crate::cli::ROBOT),
            )?);
            let set = chase_agents::policy_set::PolicySet::load(&input(&policy), &robot)?;
            let dr = eval::table1_randomization(&robot);
            let r = chase_agents::startstop::run_startstop(
                &set,
                robot,
                &segments,
                start.into(),
                envs,
                Some(dr),
                threads,
                seed,
            )?;
            println!(
                "{:>8} {:>6} {:>10} {:>15} {:>9} {:>14} {:>6}",
                "vx", "s", "policy", "speed 2nd half", "|error|", "settled max", "falls"
            );
            for s in &r.segments {
                let vx = if s.segment.ramp {
                    format!("~{:.2}", s.segment.vx)
                } else {
                    format!("{:.2}", s.segment.vx)
                };
                println!(
                    "{:>8} {:>6.1} {:>10} {:>7.3} +- {:<5.3} {:>9.3} {:>14} {:>6}",
                    vx,
                    s.segment.seconds,
                    s.policy,
                    s.speed.mean,
                    s.speed.std,
                    s.mean_error,
                    match (s.settled_error_max, s.segment.ramp) {
                        (Some(e), _) => format!("{e:.3}"),
                        (None, true) => "ramp".into(),
                        (None, false) => "none up".into(),
                    },
                    s.falls
                );
            }
            println!(
                "{} robots from {:?}, {} fell, {} policy switches; last {:.0} s: net speed max {:.3} m/s (mean speed max {:.3}); leg clearance min {:.1} mm, {:.1} % of robot-steps below -5 mm; targets (no fall, settled <= 0.2, final net < 0.1): {}",
                r.envs,
                r.start,
                r.falls,
                r.switches,
                chase_agents::startstop::FINAL_S,
                r.final_net_speed_max,
                r.final_speed_max,
                1e3 * r.leg_clearance.min_m,
                100.0 * r.leg_clearance.share_below_5mm,
                if r.meets_targets { "met" } else { "missed" }
            );
            std::fs::create_dir_all(&out)?;
            let json = out.join("startstop.json");
            chase_env::provenance::write_atomic(
                &json,
                serde_json::to_string_pretty(&serde_json::json!({
                    "result": r,
                    "run": RunRecord::new(seed, serde_json::json!({
                        "policy": policy, "schedule": schedule, "start": r.start, "envs": envs,
                    })),
                }))?
                .as_bytes(),
            )?;
            let commanded: Vec<(f64, f64)> = r.trace.iter().map(|p| (p.0, p.1)).collect();
            let achieved: Vec<(f64, f64)> = r.trace.iter().map(|p| (p.0, p.2)).collect();
            let active: Vec<(f64, f64)> = r.trace.iter().map(|p| (p.0, p.3 as f64)).collect();
            chase_env::plot::line_chart(
                &out.join("startstop.svg"),
                "start, stop and switch: forward speed",
                "t [s]",
                "m/s (policy index)",
                &[
                    chase_env::plot::Series {
                        label: "commanded",
                        points: commanded,
                    },
                    chase_env::plot::Series {
                        label: "achieved (mean of the robots up)",
                        points: achieved,
                    },
                    chase_env::plot::Series {
                        label: "active policy (index)",
                        points: active,
                    },
                ],
            )?;
            println!("wrote {} and startstop.svg", json.display());
            Ok(())
        }
        Command::Deployed {
            policy,
            robot,
            foot_friction,
            speed,
            envs,
            seconds,
            threads,
            seed,
            video,
        } => {
            let robot_path = input_or_default(&robot, crate::cli::ROBOT);
            let robot = std::sync::Arc::new(match foot_friction {
                None => chase_env::Robot::from_config_file(&robot_path)?,
                Some(f) => {
                    let most = chase_env::config::MAX_FOOT_FRICTION;
                    anyhow::ensure!(
                        f.is_finite() && f > 0.0 && f <= most,
                        "--foot-friction {f}: must be in (0, {most}]"
                    );
                    let mut cfg = chase_env::config::RobotConfig::load(&robot_path)?;
                    cfg.collision.foot_friction = f;
                    chase_env::Robot::build(cfg)?
                }
            });
            // One exported policy, or a policy set: its policy for the commanded speed.
            let mut set = chase_agents::policy_set::PolicySet::load(&input(&policy), &robot)?;
            let p = set.policies.swap_remove(set.initial(speed));
            let dr = eval::table1_randomization(&robot);
            let video_cfg = chase_env::video::VideoConfig::default();
            let started = std::time::Instant::now();
            let (r, video) = chase_agents::deploy::run_deployed_video(
                &p,
                robot,
                speed,
                envs,
                seconds,
                Some(dr),
                threads,
                seed,
                video.as_deref().map(|v| (v, &video_cfg)),
            )?;
            let wall = started.elapsed().as_secs_f64();
            println!("{}", serde_json::to_string_pretty(&r)?);
            if let Some(v) = &video {
                // The JSON above stays the whole of stdout; the video's lines go to stderr.
                let steps = (seconds / p.metadata.policy_dt).round().max(1.0);
                let video_s =
                    1e-3 * (v.render_ms_per_frame + v.encode_ms_per_frame) * v.frames as f64;
                let step_ms = 1e3 * (wall - video_s) / steps;
                eprintln!(
                    "{}",
                    crate::cli::play::video_lines(
                        v,
                        step_ms,
                        &format!("policy step of {envs} robots")
                    )
                );
            }
            Ok(())
        }
        Command::Target {
            policy,
            library,
            speed,
            envs,
            seconds,
            threads,
            seed,
            robot,
            out,
        } => {
            crate::cli::output_folder(&out)?;
            let r = eval::running_target(
                &policy_for(&policy, speed, &input_or_default(&robot, crate::cli::ROBOT))?,
                &input_or_default(&library, crate::cli::LIBRARY),
                &input_or_default(&robot, crate::cli::ROBOT),
                speed,
                envs,
                seconds,
                threads,
                seed,
            )?;
            println!(
                "{:.2} m/s, {} robots, {:.0} s, training randomization: mean episode {:.2} s, {} up at the end; \
                 their forward speed over the last {:.0} s {:.3} +- {:.3} m/s (mean |error| {:.3}); \
                 leg clearance min {:.1} mm, {:.1} % of robot-steps below -5 mm",
                r.speed,
                r.envs,
                r.seconds,
                r.mean_episode_s,
                r.survivors,
                r.window_s,
                r.final_speed.mean,
                r.final_speed.std,
                r.final_speed_error,
                r.leg_clearance.min_m * 1e3,
                r.leg_clearance.share_below_5mm * 100.0
            );
            let record = RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "speed": speed, "envs": envs, "seconds": seconds}),
            );
            eval::write_running_target(&r, &record, &out)?;
            println!("wrote {}", out.join("running_target.json").display());
            Ok(())
        }
        Command::Sim2sim {
            policy,
            library,
            variants,
            speed,
            envs,
            seconds,
            threads,
            seed,
            out,
        } => {
            crate::cli::output_folder(&out)?;
            let configs = sim2sim::variants(&input_or_default(&variants, crate::cli::SIM2SIM))?;
            println!(
                "{:<22} {:>9} {:>13} {:>6} {:>22} {:>10} {:>11}",
                "physics",
                "dt [ms]",
                "episode [s]",
                "up",
                "speed, last 5 s",
                "|error|",
                "clear [mm]"
            );
            let rows = sim2sim::sim2sim(
                &policy_for(&policy, speed, &chase_env::RobotConfig::default_path())?,
                &input_or_default(&library, crate::cli::LIBRARY),
                &configs,
                speed,
                envs,
                seconds,
                threads,
                seed,
                |row| {
                    let r = &row.result;
                    println!(
                        "{:<22} {:>9.1} {:>13.2} {:>3}/{:<2} {:>13.3} +- {:<5.3} {:>10.3} {:>11.1}",
                        row.physics,
                        row.timestep * 1e3,
                        r.mean_episode_s,
                        r.survivors,
                        r.envs,
                        r.final_speed.mean,
                        r.final_speed.std,
                        r.final_speed_error,
                        r.leg_clearance.min_m * 1e3
                    );
                },
            )?;
            let record = RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "variants": variants, "speed": speed, "envs": envs, "seconds": seconds}),
            );
            sim2sim::write_sim2sim(&rows, &record, speed, &out)?;
            println!("wrote {}", out.join("sim2sim.json").display());
            Ok(())
        }
        Command::Tracking {
            policy,
            library,
            speed,
            envs,
            seconds,
            threads,
            seed,
        } => {
            let r = eval::reference_tracking(
                &policy_for(&policy, speed, &chase_env::RobotConfig::default_path())?,
                &input_or_default(&library, crate::cli::LIBRARY),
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
        Command::Velocity {
            policy,
            library,
            robot,
            speeds,
            trials,
            threads,
            seed,
            velocity_noise,
            out,
        } => {
            if let Some(a) = velocity_noise {
                eval::check_velocity_noise(a)?;
            }
            crate::cli::output_folder(&out)?;
            anyhow::ensure!(trials > 0, "--trials must be >= 1");
            // Each speed on the policy of the set that runs it (one file: that policy),
            // every speed checked before the first one runs.
            let robot_path = input_or_default(&robot, crate::cli::ROBOT);
            let library_path = input_or_default(&library, crate::cli::LIBRARY);
            let runs = speeds
                .iter()
                .map(|&v| Ok((policy_for(&policy, v, &robot_path)?, v)))
                .collect::<Result<Vec<_>>>()?;
            eval::check_velocity_tracking(&runs, &library_path, &robot_path, trials)?;
            let mut res = vec![];
            for &v in &speeds {
                res.extend(eval::velocity_tracking(
                    &policy_for(&policy, v, &input_or_default(&robot, crate::cli::ROBOT))?,
                    &input_or_default(&library, crate::cli::LIBRARY),
                    &input_or_default(&robot, crate::cli::ROBOT),
                    &[v],
                    trials,
                    threads,
                    seed,
                    velocity_noise,
                )?);
            }
            println!(
                "{:>6} {:>16} {:>16} {:>16} {:>9} {:>10} {:>14} {:>15}",
                "speed",
                "e_vx [m/s]",
                "e_vy [m/s]",
                "e_wz [rad/s]",
                "failures",
                "vx 4-6 s",
                "clearance [mm]",
                "fell in r/s/l/y"
            );
            for r in &res {
                println!(
                    "{:>6.2} {:>7.3} +- {:<6.3} {:>7.3} +- {:<6.3} {:>7.3} +- {:<6.3} {:>5}/{:<3} {:>10.2} {:>14.1} {:>15}",
                    r.speed, r.e_vx.mean, r.e_vx.std, r.e_vy.mean, r.e_vy.std, r.e_wz.mean,
                    r.e_wz.std, r.failures, r.trials, r.vx_4_6s, r.leg_clearance.min_m * 1e3,
                    {
                        let f = r.failures_by_segment;
                        format!("{}/{}/{}/{}", f.ramp, f.straight, f.lateral, f.yaw)
                    }
                );
            }
            println!("fell in: ramp 0-3 s / straight 3-6 s / lateral 6-10 s / yaw 10-14 s");
            println!(
                "step gains: mean avg/command over each 2 s step (a perfect follower: about 0.78, the {}-step average's own lag); settled: its last {} s",
                eval::WINDOW,
                eval::SETTLED_S
            );
            for r in &res {
                let g = r.step_gains;
                println!(
                    "{:.2} m/s: the lateral steps followed at {:.2} of the command ({:.2} settled), the yaw-rate steps at {:.2} ({:.2} settled); sideways slip in the turns {:+.3} m/s",
                    r.speed, g.vy, g.vy_settled, g.wz, g.wz_settled, g.turn_slip
                );
            }
            println!("errors by segment, e_vx / e_vy / e_wz: straight 3-6 s | lateral 6-10 s | yaw 10-14 s");
            for r in &res {
                let b = r.errors_by_segment;
                let f =
                    |a: eval::AxisErrors| format!("{:.3} / {:.3} / {:.3}", a.e_vx, a.e_vy, a.e_wz);
                println!(
                    "{:.2} m/s: {} | {} | {}",
                    r.speed,
                    f(b.straight),
                    f(b.lateral),
                    f(b.yaw)
                );
            }
            let record = RunRecord::new(
                seed,
                serde_json::json!({"policy": policy, "library": library, "robot": robot, "speeds": speeds, "trials": trials, "velocity_noise": velocity_noise}),
            );
            eval::write_velocity_tracking(&res, &record, &out)?;
            println!("wrote {}", out.join("velocity_tracking.json").display());
            Ok(())
        }
    }
}
