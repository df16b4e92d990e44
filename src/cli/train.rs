//! `chase train`: PPO on the running task.
use anyhow::Result;
use chase_agents::train::{check_until, run_config, train_until, TrainConfig};
use chase_agents::validate::MAX_ITERATIONS;
use std::path::PathBuf;

/// Train the running policy with PPO (config: configs/train/*.toml).
#[derive(clap::Args)]
pub struct Args {
    /// Training config.
    /// Relative to the working directory; the default falls back to the repository root's
    /// file when the working directory has none.
    #[arg(default_value = crate::cli::TRAIN_CONFIG)]
    config: PathBuf,
    /// Override the number of iterations.
    #[arg(long)]
    iterations: Option<usize>,
    /// Output folder (default runs/train-<unix time>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this folder from its last checkpoint (its own config; relative
    /// to the working directory).
    #[arg(long, conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// Where the networks learn: cpu, cuda or cuda:N (overrides the config's `device`; the
    /// environments step on the CPU either way).
    #[arg(long)]
    device: Option<String>,
    /// Start afresh in an --out folder that holds a run: the old run is moved aside to
    /// `<out>.replaced-<unix time>` first (never deleted).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Stop after the checkpoint of this iteration (a multiple of the config's
    /// `checkpoint_every`, or its last iteration), so that a later --resume continues bit
    /// for bit; the run's config is not changed (a run extended by --iterations resumes
    /// with the same --iterations).
    #[arg(long)]
    until: Option<usize>,
}

/// Trains (or resumes) a run and prints where it went.
pub fn run(args: Args) -> Result<()> {
    // Every flag is checked before anything on disk moves: a refused command leaves a run
    // where it was.
    let device = match &args.device {
        // A flag's error names the flag, not a config file.
        Some(d) => {
            chase_agents::train::parse_device(d).map_err(|e| anyhow::anyhow!("--device {e}"))?;
            Some(d.clone())
        }
        None => None,
    };
    if let Some(n) = args.iterations {
        anyhow::ensure!(
            (1..=MAX_ITERATIONS).contains(&n),
            "--iterations must be in [1, {MAX_ITERATIONS}], got {n}"
        );
    }
    let (mut cfg, out, resuming) = match args.resume {
        Some(run) => {
            let cfg = run_config(&crate::cli::input(&run))?;
            (cfg, run, true)
        }
        None => {
            let mut cfg = TrainConfig::load(&crate::cli::input_or_default(
                &args.config,
                crate::cli::TRAIN_CONFIG,
            ))?;
            // --iterations and --until are checked before --force moves a run aside.
            if let Some(n) = args.iterations {
                cfg.iterations = n;
            }
            if let Some(n) = args.until {
                check_until(&cfg, n)?;
            }
            let out = args.out.unwrap_or_else(|| {
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                PathBuf::from(format!("runs/train-{t}"))
            });
            let marker = chase_agents::train::RUN_MARKERS
                .into_iter()
                .find(|f| out.join(f).exists());
            if let Some(file) = marker {
                if !args.force {
                    anyhow::bail!(
                        "--out {} holds a run ({file}): --resume it, choose another --out, or pass --force to move it aside",
                        out.display()
                    );
                }
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                let aside = PathBuf::from(format!("{}.replaced-{t}", out.display()));
                // A run another process trains is not moved from under it.
                let _held = chase_agents::train::lock_run_folder(&out)?;
                std::fs::rename(&out, &aside).map_err(|e| {
                    anyhow::anyhow!(
                        "--force: cannot move {} to {}: {e}",
                        out.display(),
                        aside.display()
                    )
                })?;
                eprintln!("moved the run in {} to {}", out.display(), aside.display());
            }
            (cfg, out, false)
        }
    };
    if let Some(d) = device {
        cfg.device = d;
    }
    if let Some(n) = args.iterations {
        cfg.iterations = n;
    }
    // SIGINT (Ctrl-C) stops at the end of the current iteration with a checkpoint and the
    // curve; a second one exits at once (the last checkpoint stays intact).
    ctrlc::set_handler(|| {
        if chase_agents::train::request_stop() {
            eprintln!("second interrupt: exiting without a final checkpoint");
            std::process::exit(130);
        }
        eprintln!(
            "interrupt: stopping after this iteration with a checkpoint (again to exit at once)"
        );
    })
    .map_err(|e| anyhow::anyhow!("cannot install the SIGINT handler: {e}"))?;
    let stats = train_until(&cfg, &out, resuming, args.until, |line| eprintln!("{line}"))?;
    let last = stats.last().map(|s| s.mean_reward).unwrap_or(f64::NAN);
    println!(
        "trained {} iterations, last reward/step {last:.4}; wrote {}/metrics.csv, learning_curve.svg, model.ot, run.json",
        stats.len(),
        out.display()
    );
    Ok(())
}
