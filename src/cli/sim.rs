//! `chase sim`: the G1 holding its default pose.
use anyhow::{Context, Result};
use chase_env::config::RobotConfig;
use chase_env::provenance::{write_atomic, RunRecord};
use chase_env::{plot, standing, Robot};
use std::path::PathBuf;

/// Simulate the G1 holding its default pose; print and plot what it did.
#[derive(clap::Args)]
pub struct Args {
    /// Robot config.
    /// Relative to the working directory; the default falls back to the repository root's
    /// file when the working directory has none.
    #[arg(long, default_value = crate::cli::ROBOT)]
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
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        robot: robot_path,
        seconds,
        gain_scale,
        out,
    } = args;
    crate::cli::output_folder(&out)?;
    let robot_path = crate::cli::input_or_default(&robot_path, crate::cli::ROBOT);
    let mut cfg = RobotConfig::load(&robot_path)?;
    anyhow::ensure!(
        seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0,
        "--seconds {seconds}: must be in (0, 3600]"
    );
    anyhow::ensure!(
        gain_scale.is_finite() && gain_scale > 0.0 && gain_scale <= 1000.0,
        "--gain-scale {gain_scale}: must be in (0, 1000]"
    );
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
