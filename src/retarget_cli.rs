//! Dispatch of `chase retarget ...` (the work lives in chase-retarget).
use crate::RetargetCommand;
use anyhow::{bail, Context, Result};
use chase_env::provenance::write_atomic;
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::stride::{
    detect_contacts, find_steps, step_in_range, ContactConfig, StepCandidate,
};

fn print_steps(steps: &[&StepCandidate]) {
    println!(
        "{:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7} {:>6} {:>6} {:>6}",
        "start",
        "flight",
        "end",
        "stance",
        "m/s",
        "L [m]",
        "T_ss",
        "T_fl",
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
            s.t_flight,
            s.joint_rms,
            s.height_diff,
            s.tilt_diff,
            s.score
        );
    }
}

pub fn run(cmd: RetargetCommand) -> Result<()> {
    match cmd {
        RetargetCommand::Strides {
            clips,
            clip,
            min_speed,
            top,
            frames,
            threshold,
            cache,
        } => {
            anyhow::ensure!(min_speed > 0.0, "--min-speed must be > 0, got {min_speed}");
            let Some(dir) = clip_dir(clips.as_deref()) else {
                bail!(
                    "no LAFAN-G1 clip folder: pass --clips DIR or set CHASE_LAFAN_DIR \
                     (the clips come from the LAFAN1_Retargeting_Dataset, folder g1/)"
                );
            };
            let robot = Robot::load_default()?;
            let c = Clip::load(&dir.join(&clip), &robot)?;
            let cfg = ContactConfig {
                threshold,
                ..ContactConfig::default()
            };
            let contacts = detect_contacts(&robot, &c, cfg);
            println!(
                "{}: {} frames at {} fps, ground at {:.3} m, contact below +{threshold} m",
                clip,
                c.len(),
                c.fps,
                contacts.ground
            );
            let steps = match frames {
                Some(range) => {
                    let (a, b) = range
                        .split_once("..")
                        .and_then(|(a, b)| {
                            Some((
                                a.parse::<usize>().ok()?,
                                b.trim_start_matches('=').parse::<usize>().ok()?,
                            ))
                        })
                        .with_context(|| format!("--frames {range:?}: expected FIRST..LAST"))?;
                    vec![step_in_range(&robot, &c, &contacts, a, b)?]
                }
                None => find_steps(&robot, &c, &contacts, min_speed),
            };
            if steps.is_empty() {
                bail!("{clip}: no running step at >= {min_speed} m/s");
            }
            print_steps(&steps.iter().take(top).collect::<Vec<_>>());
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
