//! `chase play`: an exported policy on the G1 in MuJoCo.
use anyhow::Result;
use chase_agents::play::{play, PlaySample};
use chase_env::plot;
use chase_env::provenance::write_atomic;
use std::path::PathBuf;

/// Run an exported policy on the G1 in MuJoCo; plot commanded vs achieved velocity.
#[derive(clap::Args)]
pub struct Args {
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
}

/// Plays the policy, plots and writes its log.
pub fn run(args: Args) -> Result<()> {
    let Args {
        policy,
        library,
        speed,
        seconds,
        ramp,
        out,
    } = args;
    let log = play(
        &policy,
        &chase_env::config::resolve(&library),
        speed,
        seconds,
        ramp,
    )?;
    let last = log.last().copied();
    std::fs::create_dir_all(&out)?;
    let pts = |f: &dyn Fn(&PlaySample) -> f64| log.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>();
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
        Some(s) => println!(
            "ran {:.2} s (of {seconds}); last: commanded {:.2} m/s, achieved {:.2} m/s, pelvis {:.2} m; wrote {}/velocity.svg, play.json",
            s.t,
            s.command[0],
            s.achieved[0],
            s.pelvis_z,
            out.display()
        ),
        None => println!("no steps"),
    }
    Ok(())
}
