//! `chase bench ...`: throughput of training and of the simulator.
use anyhow::Result;
use chase_env::bench::{sim_bench, SimBenchConfig};
use chase_env::config::RobotConfig;
use chase_env::provenance::{write_atomic, RunRecord};
use clap::Subcommand;
use std::path::PathBuf;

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
    }
}

fn train(config: PathBuf, iterations: usize, out: PathBuf) -> Result<()> {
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
    anyhow::ensure!(
        reps >= 1 && envs >= 1 && decimation >= 1,
        "--reps, --envs and --decimation must be >= 1"
    );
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
