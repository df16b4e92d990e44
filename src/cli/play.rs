//! `chase play`: an exported policy on the G1 in MuJoCo.
use anyhow::Result;
use chase_agents::play::{play, PlaySample};
use chase_env::plot;
use chase_env::provenance::write_atomic;
use chase_env::video::VideoConfig;
use std::path::PathBuf;

/// Run an exported policy on the G1 in MuJoCo; plot commanded vs achieved velocity.
#[derive(clap::Args)]
pub struct Args {
    /// Exported policy (.pt), or a policy set (a folder with policies.toml: the policy
    /// whose range holds --speed plays), relative to the working directory.
    policy: PathBuf,
    /// Gait library for the phase clock.
    /// Relative to the working directory; the default falls back to the repository root's
    /// file when the working directory has none.
    #[arg(long, default_value = crate::cli::LIBRARY)]
    library: PathBuf,
    /// Forward speed after the ramp (m/s).
    #[arg(long, default_value_t = 3.0)]
    speed: f64,
    /// Seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Ramp from 0.3 x speed (or the policy's lowest forward command, if higher) over this
    /// many seconds (0: the speed from the start; for a single-speed policy).
    #[arg(long, default_value_t = 3.0)]
    ramp: f64,
    /// Output folder.
    #[arg(long, default_value = "runs/play")]
    out: PathBuf,
    /// Also render the run to this MP4 (640x360, 30 fps of simulated time, a camera
    /// tracking the pelvis from the side-rear) and a PNG filmstrip beside it
    /// (FILE.filmstrip.png). Needs ffmpeg.
    #[arg(long, value_name = "FILE.mp4")]
    video: Option<PathBuf>,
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
        video,
    } = args;
    crate::cli::output_folder(&out)?;
    let video_cfg = VideoConfig::default();
    let run = play(
        &crate::cli::eval::policy_for(&policy, speed, &chase_env::RobotConfig::default_path())?,
        &crate::cli::input_or_default(&library, crate::cli::LIBRARY),
        speed,
        seconds,
        ramp,
        video.as_deref().map(|p| (p, &video_cfg)),
    )?;
    let log = run.log;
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
    if let Some(v) = &run.video {
        write_atomic(
            &out.join("video.json"),
            serde_json::to_string_pretty(&serde_json::json!({
                "video": v,
                "sim_ms_per_step": run.sim_ms_per_step,
            }))?
            .as_bytes(),
        )?;
        print_video(v, run.sim_ms_per_step, "policy step (simulation + policy)");
    }
    Ok(())
}

/// Prints what a video holds and what it cost against the simulation.
pub fn print_video(v: &chase_env::video::VideoSummary, sim_ms_per_step: f64, step: &str) {
    println!("{}", video_lines(v, sim_ms_per_step, step));
}

/// What a video holds and what it cost against a simulation step of `sim_ms_per_step`.
pub fn video_lines(v: &chase_env::video::VideoSummary, sim_ms_per_step: f64, step: &str) -> String {
    format!(
        "video: {} ({} frames, {}x{} at {} fps, {:.2} s){}\n\
         video cost: render {:.1} ms/frame + encode hand-off {:.1} ms/frame; {step} {:.2} ms \
         (render / step = {:.1}x); {}",
        v.path.display(),
        v.frames,
        v.width,
        v.height,
        v.fps,
        v.seconds,
        match &v.filmstrip {
            Some(f) => format!(", filmstrip {}", f.display()),
            None => String::new(),
        },
        v.render_ms_per_frame,
        v.encode_ms_per_frame,
        sim_ms_per_step,
        v.render_ms_per_frame / sim_ms_per_step.max(1e-9),
        v.renderer
    )
}
