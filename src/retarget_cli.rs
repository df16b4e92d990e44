//! Dispatch of `chase retarget ...` (the work lives in chase-retarget).
use crate::RetargetCommand;
use anyhow::{bail, Context, Result};
use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::provenance::write_atomic;
use chase_env::provenance::RunRecord;
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::reference::kinematic_gait;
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

fn clip_folder(clips: Option<&std::path::Path>) -> Result<std::path::PathBuf> {
    clip_dir(clips).with_context(|| {
        "no LAFAN-G1 clip folder: pass --clips DIR or set CHASE_LAFAN_DIR \
         (the clips come from the LAFAN1_Retargeting_Dataset, folder g1/)"
    })
}

pub fn run(cmd: RetargetCommand) -> Result<()> {
    match cmd {
        RetargetCommand::Kinematic {
            clips,
            speeds,
            tolerance,
            degree,
            out,
        } => {
            let dir = clip_folder(clips.as_deref())?;
            let robot = Robot::load_default()?;
            let mut pool = vec![];
            for name in ["sprint1_subject2.csv", "run1_subject2.csv"] {
                let c = Clip::load(&dir.join(name), &robot)?;
                let contacts = detect_contacts(&robot, &c, ContactConfig::default());
                let steps = find_steps(&robot, &c, &contacts, 0.5);
                pool.push((c, steps));
            }
            let mut gaits = vec![];
            println!(
                "{:>6} {:>22} {:>6} {:>6} {:>6} {:>8} {:>9} {:>9}",
                "target", "source", "m/s", "T_ss", "T_fl", "score", "fit [m]", "fit [rad]"
            );
            for &v in &speeds {
                anyhow::ensure!(v > 0.0, "speed {v}: must be > 0");
                let best = pool
                    .iter()
                    .flat_map(|(c, steps)| steps.iter().map(move |s| (c, s)))
                    .filter(|(_, s)| (s.speed - v).abs() <= tolerance)
                    .min_by(|a, b| a.1.score.total_cmp(&b.1.score));
                let Some((clip, step)) = best else {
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
        RetargetCommand::Check { library } => {
            let robot = Robot::load_default()?;
            let lib = GaitLibrary::load(&library, &robot)?;
            let partners = lib.frame_partners();
            println!(
                "{}: format {}, {:?}, {} gaits",
                library.display(),
                lib.format,
                lib.reference_type,
                lib.gaits.len()
            );
            let mut worst = 0.0f64;
            for g in &lib.gaits {
                let (q0, qn) = (
                    &g.nodes.q[0],
                    g.nodes.q.last().context("gait without nodes")?,
                );
                let mut m = q0.clone();
                robot.mirror.qpos(q0, &mut m);
                m[0] += g.step_length;
                let periodicity = m
                    .iter()
                    .zip(qn)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let mut jump = 0.0f64;
                let step = g.step_duration();
                for phi in [
                    g.domains[0].duration / g.period(),
                    step / g.period(),
                    1.0 - 1e-12,
                ] {
                    let (a, b) = (
                        g.eval(phi - 1e-9, &robot.mirror, &partners),
                        g.eval(phi + 1e-9, &robot.mirror, &partners),
                    );
                    jump = jump.max(
                        a.joints
                            .iter()
                            .zip(&b.joints)
                            .map(|(x, y)| (x - y).abs())
                            .fold(0.0, f64::max),
                    );
                }
                worst = worst.max(periodicity).max(jump);
                println!(
                    "  {:.2} m/s: step {:.3} m in {:.3} s, periodicity error {:.1e}, largest joint jump at a boundary {:.1e} rad, fit {:.4} m / {:.4} rad",
                    g.speed, g.step_length, step, periodicity, jump, g.fit_error.0, g.fit_error.1
                );
            }
            anyhow::ensure!(
                worst < 1e-6,
                "{}: periodicity or continuity violated by {worst:.2e}",
                library.display()
            );
            println!("ok");
            Ok(())
        }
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
            let dir = clip_folder(clips.as_deref())?;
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
