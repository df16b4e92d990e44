//! `chase bench ...`: throughput of training and of the simulator, and retargeting solve
//! times (the legacy solver settings against the current ones, in one run).
use anyhow::{Context, Result};
use chase_env::bench::{sim_bench, SimBenchConfig};
use chase_env::config::RobotConfig;
use chase_env::provenance::{write_atomic, RunRecord};
use chase_retarget::library::{
    gait_file, load_solved, optimize_gait, optimized_report, SolvedGait,
};
use chase_retarget::sqp::SqpSettings;
use chase_retarget::trajopt::TrajOptConfig;
use clap::Subcommand;
use std::path::PathBuf;
use std::time::Instant;

/// Benchmarks.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Command,
}

#[derive(Subcommand)]
enum Command {
    /// End-to-end PPO throughput on the running task (collection, learning; 1 and 2 threads).
    Train {
        /// Training config (network sizes, envs, steps).
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(default_value = crate::cli::TRAIN_CONFIG)]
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
        /// Relative to the working directory; the default falls back to the repository
        /// root's file when the working directory has none.
        #[arg(long, default_value = crate::cli::ROBOT)]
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
    /// Half-stride solves with the legacy SQP settings and the current ones, interleaved
    /// in one run: time, SQP and clarabel iterations, and the independent check.
    Retarget {
        /// Work folder of a solved library (its `gait-<speed>.json` files). Relative to the
        /// working directory; the default falls back to the repository root's folder when
        /// the working directory has none.
        #[arg(long, default_value = "cache/retarget/dynamic")]
        library: PathBuf,
        /// Warm-started cases FROM:TO (TO's target from FROM's trajectory).
        #[arg(long, value_delimiter = ',', default_value = "3.60:3.40")]
        warm: Vec<String>,
        /// Speeds also solved from scratch (the kinematic homotopy first, as the
        /// library's first gait), on their stored targets.
        #[arg(long, value_delimiter = ',')]
        cold: Vec<f64>,
        /// JSON merged into the current settings (SqpSettings fields), e.g.
        /// '{"qp":{"tol_feas":1e-8}}'.
        #[arg(long)]
        new: Option<String>,
        /// JSON merged into the legacy settings.
        #[arg(long)]
        old: Option<String>,
        /// Solve with the current settings only.
        #[arg(long)]
        new_only: bool,
        /// Output folder for the JSON report.
        #[arg(long, default_value = "runs/bench-retarget")]
        out: PathBuf,
    },
}

/// Runs `chase bench train` or `chase bench sim`.
pub fn run(args: Args) -> Result<()> {
    match args.which {
        Command::Train {
            config,
            iterations,
            out,
        } => train(config, iterations, out),
        Command::Sim {
            robot,
            envs,
            decimation,
            seconds,
            reps,
            out,
        } => sim(robot, envs, decimation, seconds, reps, out),
        Command::Retarget {
            library,
            warm,
            cold,
            new,
            old,
            new_only,
            out,
        } => retarget(library, warm, cold, new, old, new_only, out),
    }
}

/// `value` with `patch`'s keys written over it, recursively.
fn merge(value: &mut serde_json::Value, patch: &serde_json::Value) {
    match (value, patch) {
        (serde_json::Value::Object(v), serde_json::Value::Object(p)) => {
            for (k, x) in p {
                merge(v.entry(k.clone()).or_insert(serde_json::Value::Null), x);
            }
        }
        (v, p) => *v = p.clone(),
    }
}

/// `base` with the JSON `patch` merged in.
/// `flag` names the option the patch came from in an error.
fn patched(base: SqpSettings, patch: Option<&str>, flag: &str) -> Result<SqpSettings> {
    let Some(patch) = patch else {
        return Ok(base);
    };
    let mut v = serde_json::to_value(base)?;
    merge(
        &mut v,
        &serde_json::from_str(patch)
            .with_context(|| format!("{flag} {patch}: not a JSON object of settings"))?,
    );
    serde_json::from_value(v).with_context(|| format!("{flag} {patch}: not valid settings"))
}

/// One solve of the retargeting bench.
#[derive(serde::Serialize)]
struct RetargetRow {
    case: String,
    settings: &'static str,
    seconds: f64,
    converged: bool,
    reason: String,
    sqp_iterations: usize,
    qp_solves: usize,
    qp_iterations: usize,
    qp_seconds: f64,
    qp_setup_seconds: f64,
    eval_seconds: f64,
    equality_scaled: f64,
    inequality: f64,
    rms_joint: f64,
    /// The SQP's per-iteration log.
    log: Vec<chase_retarget::sqp::IterationLog>,
}

fn retarget(
    library: PathBuf,
    warm: Vec<String>,
    cold: Vec<f64>,
    new: Option<String>,
    old: Option<String>,
    new_only: bool,
    out: PathBuf,
) -> Result<()> {
    crate::cli::output_folder(&out)?;
    let robot = chase_env::Robot::load_default()?;
    let library = crate::cli::input_or_default(&library, "cache/retarget/dynamic");
    let load = |speed: f64| -> Result<SolvedGait> {
        let path = gait_file(&library, speed);
        load_solved(&path).with_context(|| format!("{}: no solved gait", path.display()))
    };
    // (case name, target gait, warm-start gait)
    let mut cases: Vec<(String, SolvedGait, Option<SolvedGait>)> = vec![];
    for w in &warm {
        let (from, to) = w
            .split_once(':')
            .with_context(|| format!("--warm {w}: expected FROM:TO"))?;
        let speed = |x: &str| -> Result<f64> {
            x.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .with_context(|| format!("--warm {w}: {x:?} is not a speed > 0 (m/s)"))
        };
        let (from, to) = (speed(from)?, speed(to)?);
        cases.push((
            format!("{to:.2} m/s from {from:.2}"),
            load(to)?,
            Some(load(from)?),
        ));
    }
    for &v in &cold {
        cases.push((format!("{v:.2} m/s from scratch"), load(v)?, None));
    }
    anyhow::ensure!(!cases.is_empty(), "nothing to solve: give --warm or --cold");
    let mut variants = vec![];
    if !new_only {
        variants.push((
            "old",
            patched(SqpSettings::legacy(), old.as_deref(), "--old")?,
        ));
    }
    variants.push((
        "new",
        patched(SqpSettings::default(), new.as_deref(), "--new")?,
    ));
    let mut rows = vec![];
    println!(
        "{:<22} {:<4} {:>8} {:>5} {:>6} {:>6} {:>8} {:>8} {:>8} {:>9} {:>9} {:>8}",
        "case",
        "set",
        "time [s]",
        "SQP",
        "QPs",
        "IPM",
        "QP [s]",
        "setup",
        "eval",
        "eq",
        "ineq",
        "rms"
    );
    for (case, target, from) in &cases {
        let stored = optimized_report(&target.gait)
            .with_context(|| format!("{case}: the target gait has no optimizer report"))?;
        for (name, sqp) in &variants {
            let config = TrajOptConfig {
                sqp: SqpSettings {
                    max_iter: stored.config.sqp.max_iter,
                    ..sqp.clone()
                },
                ..stored.config.clone()
            };
            let t = Instant::now();
            let (solved, rep) = optimize_gait(
                &robot,
                &config,
                stored.formulation,
                target.target.clone(),
                from.as_ref().map(|g| (&g.trajectory, g.target.speed)),
                serde_json::Value::Null,
                6,
                |_| {},
            );
            let seconds = t.elapsed().as_secs_f64();
            let r = optimized_report(&solved.gait).context("the solved gait's report")?;
            let row = RetargetRow {
                case: case.clone(),
                settings: name,
                seconds,
                converged: rep.converged,
                reason: rep.reason.clone(),
                sqp_iterations: rep.iterations,
                qp_solves: rep.qp_solves,
                qp_iterations: rep.qp_iterations,
                qp_seconds: rep.qp_seconds,
                qp_setup_seconds: rep.qp_setup_seconds,
                eval_seconds: rep.eval_seconds,
                equality_scaled: r.violations.max_equality_scaled(),
                inequality: r.violations.max_inequality(),
                rms_joint: r.rms_joint_vs_human,
                log: rep.log.clone(),
            };
            println!(
                "{:<22} {:<4} {:>8.1} {:>5} {:>6} {:>6} {:>8.1} {:>8.2} {:>8.1} {:>9.1e} {:>9.1e} {:>8.4}{}",
                row.case,
                row.settings,
                row.seconds,
                row.sqp_iterations,
                row.qp_solves,
                row.qp_iterations,
                row.qp_seconds,
                row.qp_setup_seconds,
                row.eval_seconds,
                row.equality_scaled,
                row.inequality,
                row.rms_joint,
                if row.converged { "" } else { "  (not converged)" }
            );
            rows.push(row);
        }
        if let [.., o, n] = &rows[..] {
            if o.case == n.case && o.settings == "old" {
                println!(
                    "{:<22} old/new: time {:.2}x, QP time {:.2}x, SQP iterations {:.2}x, IPM iterations {:.2}x",
                    case,
                    o.seconds / n.seconds,
                    o.qp_seconds / n.qp_seconds,
                    o.sqp_iterations as f64 / n.sqp_iterations as f64,
                    o.qp_iterations as f64 / n.qp_iterations as f64
                );
            }
        }
    }
    std::fs::create_dir_all(&out)?;
    let settings: Vec<_> = variants
        .iter()
        .map(|(n, s)| serde_json::json!({"name": n, "sqp": s}))
        .collect();
    write_atomic(
        &out.join("bench_retarget.json"),
        serde_json::to_string_pretty(&serde_json::json!({"settings": settings, "rows": rows}))?
            .as_bytes(),
    )?;
    println!("wrote {}/bench_retarget.json", out.display());
    Ok(())
}

fn train(config: PathBuf, iterations: usize, out: PathBuf) -> Result<()> {
    anyhow::ensure!(
        (1..=10_000).contains(&iterations),
        "--iterations must be in [1, 10000], got {iterations}"
    );
    crate::cli::output_folder(&out)?;
    let cfg = chase_agents::train::TrainConfig::load(&crate::cli::input_or_default(
        &config,
        crate::cli::TRAIN_CONFIG,
    ))?;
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
        "end to end / physics: {:.2} (1 thread), {:.2} (2 threads)",
        rows[0].total_sps / rows[0].physics_sps,
        rows[1].total_sps / rows[1].physics_sps
    );
    println!(
        "{:>7} {:>14} {:>9} {:>10} {:>8} {:>8} {:>8} {:>9}   [us per sample]",
        "threads",
        "physics alone",
        "env step",
        "inference",
        "observe",
        "storage",
        "returns",
        "learning"
    );
    for r in &rows {
        let m = r.micros_per_sample;
        println!(
            "{:>7} {:>14.1} {:>9.1} {:>10.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1}",
            r.threads,
            m.physics_alone,
            m.env_step,
            m.inference,
            m.observe,
            m.storage,
            m.returns,
            m.learning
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
        serde_json::to_string_pretty(&serde_json::json!({"rows": rows, "iterations": iterations}))?
            .as_bytes(),
    )?;
    RunRecord::new(cfg.seed, serde_json::to_value(&cfg)?).write(&out)?;
    println!("wrote {}/bench_train.json", out.display());
    Ok(())
}

fn sim(
    robot_path: PathBuf,
    envs: usize,
    decimation: usize,
    seconds: f64,
    reps: usize,
    out: PathBuf,
) -> Result<()> {
    for (flag, v, hi) in [
        ("--reps", reps, 1000),
        ("--envs", envs, 4096),
        ("--decimation", decimation, 100),
    ] {
        anyhow::ensure!(
            (1..=hi).contains(&v),
            "{flag} must be in [1, {hi}], got {v}"
        );
    }
    // As the protocols' floor: under one step the per-step figures divided by zero.
    let min = chase_agents::eval::MIN_RUN_SECONDS;
    anyhow::ensure!(
        seconds.is_finite() && (min..=3600.0).contains(&seconds),
        "--seconds must be in [{min}, 3600], got {seconds}"
    );
    crate::cli::output_folder(&out)?;
    let robot_path = crate::cli::input_or_default(&robot_path, crate::cli::ROBOT);
    let mut cfg = RobotConfig::load(&robot_path)?;
    cfg.sim.timestep = 0.02 / decimation as f64;
    cfg.validate(&robot_path)?;
    let bc = SimBenchConfig {
        num_envs: envs,
        decimation,
        seconds,
        episode_s: 2.0,
    };
    let report = sim_bench(&cfg, &bc, reps, |done, left| {
        eprintln!("[bench] repetition {done}/{reps} done, about {left:.0} s left");
    })?;
    println!(
        "{:<40} {:>7} {:>3} {:>3} {:>12} {:>11} {:>8} {:>8} {:>8}",
        "row", "dt", "dec", "thr", "phys st/s", "policy st/s", "us/step", "contacts", "RTF"
    );
    for r in &report.rows {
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
    // Through a JSON value, so the keys print sorted, as they always have.
    let ratios = serde_json::to_value(&report.ratios)?;
    println!("ratios: {}", serde_json::to_string_pretty(&ratios)?);
    std::fs::create_dir_all(&out)?;
    write_atomic(
        &out.join("bench_sim.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "config": bc, "repetitions": reps, "rows": report.rows, "ratios": ratios
        }))?
        .as_bytes(),
    )?;
    RunRecord::new(1, serde_json::to_value(&cfg)?).write(&out)?;
    println!("wrote {}/bench_sim.json", out.display());
    Ok(())
}
