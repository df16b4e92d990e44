//! Dispatch of `chase retarget ...` (the work lives in chase-retarget).
use crate::RetargetCommand;
use anyhow::{bail, Context, Result};
use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::provenance::write_atomic;
use chase_env::provenance::RunRecord;
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::library::{
    assemble, continuation, optimized_report, verify, GaitRow, SolvedGait,
};
use chase_retarget::reference::kinematic_gait;
use chase_retarget::stride::{
    detect_contacts, find_steps, step_in_range, ContactConfig, StepCandidate,
};
use chase_retarget::trajopt::{Formulation, TrajOptConfig};
use std::path::PathBuf;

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
        RetargetCommand::Optimize {
            clips,
            formulation,
            speeds,
            clip,
            frames,
            single_support,
            flight,
            max_iter,
            box_trust_region,
            effort_scale,
            degree,
            out,
            work,
        } => {
            let form = match formulation.as_str() {
                "dynamic" => Formulation::Dynamic,
                "kinematic" => Formulation::Kinematic,
                "posture" => Formulation::Posture,
                other => bail!("--formulation {other:?}: expected dynamic, kinematic or posture"),
            };
            anyhow::ensure!(!speeds.is_empty(), "--speeds: give at least one speed");
            for &v in &speeds {
                anyhow::ensure!(v > 0.0 && v.is_finite(), "--speeds: {v} must be > 0");
            }
            anyhow::ensure!(
                single_support >= 2 && flight >= 1,
                "--single-support must be >= 2 and --flight >= 1"
            );
            let dir = clip_folder(clips.as_deref())?;
            let robot = Robot::load_default()?;
            let c = Clip::load(&dir.join(&clip), &robot)?;
            let contacts = detect_contacts(&robot, &c, ContactConfig::default());
            let step = match frames {
                Some(range) => {
                    let (a, b) = parse_range(&range)?;
                    step_in_range(&robot, &c, &contacts, a, b)?
                }
                None => {
                    let fastest = speeds.iter().cloned().fold(f64::MIN, f64::max);
                    find_steps(&robot, &c, &contacts, 0.5)
                        .into_iter()
                        .filter(|s| (s.speed - fastest).abs() <= 0.15)
                        .min_by(|a, b| a.score.total_cmp(&b.score))
                        .with_context(|| {
                            format!("{clip}: no running step within 0.15 m/s of {fastest} m/s")
                        })?
                }
            };
            println!(
                "human step {}:{}-{} ({:.2} m/s, T_ss {:.3} s, T_fl {:.3} s, stance {})",
                clip,
                step.start,
                step.end,
                step.speed,
                step.t_single,
                step.t_flight,
                ["left", "right"][step.stance]
            );
            let config = TrajOptConfig {
                single_support_intervals: single_support,
                flight_intervals: flight,
                effort_scale,
                sqp: chase_retarget::sqp::SqpSettings {
                    max_iter,
                    l2_trust_region: !box_trust_region,
                    ..TrajOptConfig::default().sqp
                },
                ..TrajOptConfig::default()
            };
            let work =
                work.unwrap_or_else(|| PathBuf::from(format!("cache/retarget/{formulation}")));
            let out =
                out.unwrap_or_else(|| PathBuf::from(format!("cache/retarget/{formulation}.json")));
            let solved = continuation(
                &robot,
                &c,
                &step,
                &speeds,
                &config,
                form,
                degree,
                &work,
                |speed, log| {
                    if log.iter % 5 == 0 || log.accepted && log.violation < 1e-6 {
                        eprint!(
                            "\r  {speed:.2} m/s  it {:>3}  cost {:.3e}  violation {:.2e}  radius {:.1e}  {}   ",
                            log.iter,
                            log.cost,
                            log.violation,
                            log.trust_radius,
                            if log.accepted { "step" } else { "reject" }
                        );
                    }
                },
                |row| {
                    eprintln!();
                    print_row(row);
                },
            )
            .map_err(anyhow::Error::msg)?;
            let rows: Vec<GaitRow> = solved.iter().map(|(_, r)| r.clone()).collect();
            write_atomic(
                &work.join("summary.json"),
                serde_json::to_string_pretty(&rows)?.as_bytes(),
            )?;
            plot_gaits(&robot, &solved, &work)?;
            let failed: Vec<String> = rows
                .iter()
                .filter(|r| !r.converged)
                .map(|r| format!("{:.2}", r.speed))
                .collect();
            if !failed.is_empty() {
                println!(
                    "not converged (left out of the library): {} m/s",
                    failed.join(", ")
                );
            }
            let lib = assemble(
                &robot,
                form,
                solved,
                serde_json::to_value(RunRecord::new(
                    0,
                    serde_json::json!({"config": config, "speeds": speeds, "clip": clip,
                        "frames": [step.start, step.end], "degree": degree}),
                ))?,
            )
            .map_err(anyhow::Error::msg)?;
            lib.save(&out)?;
            println!(
                "wrote {} ({} gaits; plots and per-gait reports in {}; derived from LAFAN1: local only)",
                out.display(),
                lib.gaits.len(),
                work.display()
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
                // On the manifold (a quaternion is compared as a rotation, not by its
                // coordinates).
                let mut diff = vec![0.0; robot.model.nv()];
                mujoco_sys::differentiate_pos(&robot.model, &mut diff, 1.0, &m, qn);
                let periodicity = diff.iter().map(|a| a.abs()).fold(0.0, f64::max);
                let step = g.step_duration();
                let jump = g.boundary_jump(&robot.mirror, &partners);
                worst = worst.max(periodicity).max(jump);
                if let Some(rep) = optimized_report(g) {
                    // Optimized gaits: every constraint again, from the stored nodes.
                    let v = verify(&robot, &g.nodes, &rep);
                    println!(
                        "  {:.2} m/s: independent check (mj_inverse on the nodes): equality {:.1e} scaled (dynamics {:.1e} N m, stance {:.1e}, impact {:.1e}, periodicity {:.1e}, integration {:.1e}), inequality {:.1e}",
                        g.speed, v.max_equality_scaled(), v.dynamics, v.stance_foot, v.impact, v.periodicity, v.integration, v.max_inequality()
                    );
                    anyhow::ensure!(
                        v.max_equality_scaled() <= 1e-6 && v.max_inequality() <= 1e-6,
                        "{}: the {:.2} m/s gait violates its constraints: {v:?}",
                        library.display(),
                        g.speed
                    );
                }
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

fn parse_range(range: &str) -> Result<(usize, usize)> {
    range
        .split_once("..")
        .and_then(|(a, b)| {
            Some((
                a.parse::<usize>().ok()?,
                b.trim_start_matches('=').parse::<usize>().ok()?,
            ))
        })
        .with_context(|| format!("--frames {range:?}: expected FIRST..LAST"))
}

fn print_row(r: &GaitRow) {
    let v = &r.violations;
    println!(
        "{:>5.2} m/s  {:<13} {:>4} it {:>7.1} s  eq {:.1e} (dyn {:.1e} N m)  ineq {:.1e}  RMS vs human {:.3} rad / {:.3} m  peak torque {:.0} N m  fit {:.4} m / {:.4} rad  flight clearance {:.3} m",
        r.speed,
        match (r.resumed, r.converged, r.optimal) {
            (true, _, _) => "(resumed)",
            (_, true, true) => "converged",
            (_, true, false) => "feasible",
            _ => "NOT feasible",
        },
        r.iterations,
        r.seconds,
        v.max_equality_scaled(),
        v.dynamics,
        v.max_inequality(),
        r.rms_joint,
        r.rms_pelvis,
        r.peak_torque,
        r.fit_error.0,
        r.fit_error.1,
        r.flight_min_height
    );
}

/// Per-gait SVG plots and the library-wide plot.
fn plot_gaits(
    robot: &Robot,
    solved: &[(SolvedGait, GaitRow)],
    work: &std::path::Path,
) -> Result<()> {
    use chase_env::plot::{line_chart, Series};
    let err = |e: chase_env::plot::PlotError| anyhow::anyhow!(e);
    for (s, row) in solved {
        let dir = work.join(format!("gait-{:.2}", row.speed));
        std::fs::create_dir_all(&dir)?;
        let t = &s.gait.nodes.t;
        let names = [
            "left_knee_joint",
            "left_hip_pitch_joint",
            "right_knee_joint",
            "right_hip_pitch_joint",
        ];
        let mut series = vec![];
        let labels: Vec<(String, String)> = names
            .iter()
            .map(|n| (format!("{n} optimized"), format!("{n} human")))
            .collect();
        for (n, (lo, lh)) in names.iter().zip(&labels) {
            let Some(j) = robot.joint_names.iter().position(|x| x == n) else {
                continue;
            };
            let qa = robot.qpos_adr[j];
            series.push(Series {
                label: lo,
                points: t
                    .iter()
                    .zip(&s.gait.nodes.q)
                    .map(|(t, q)| (*t, q[qa]))
                    .collect(),
            });
            series.push(Series {
                label: lh,
                points: t
                    .iter()
                    .zip(&s.target.ref_q)
                    .map(|(t, q)| (*t, q[qa]))
                    .collect(),
            });
        }
        line_chart(
            &dir.join("joints.svg"),
            "joint angles: optimized vs human",
            "t [s]",
            "rad",
            &series,
        )
        .map_err(err)?;
        let pel = vec![
            Series {
                label: "optimized",
                points: t
                    .iter()
                    .zip(&s.gait.nodes.q)
                    .map(|(t, q)| (*t, q[2]))
                    .collect(),
            },
            Series {
                label: "human",
                points: t
                    .iter()
                    .zip(&s.target.ref_q)
                    .map(|(t, q)| (*t, q[2]))
                    .collect(),
            },
        ];
        line_chart(
            &dir.join("pelvis_height.svg"),
            "pelvis height",
            "t [s]",
            "m",
            &pel,
        )
        .map_err(err)?;
        let mut d = mujoco_sys::Data::new(&robot.model);
        let mut feet = [vec![], vec![]];
        for (tk, q) in t.iter().zip(&s.gait.nodes.q) {
            d.qpos_mut().copy_from_slice(q);
            d.kinematics_com(&robot.model);
            for (f, series) in feet.iter_mut().enumerate() {
                series.push((*tk, d.xpos()[3 * robot.foot_bodies[f] + 2]));
            }
        }
        let [fl, fr] = feet;
        line_chart(
            &dir.join("foot_heights.svg"),
            "foot heights (ankle-roll link origins)",
            "t [s]",
            "m",
            &[
                Series {
                    label: "left",
                    points: fl,
                },
                Series {
                    label: "right",
                    points: fr,
                },
            ],
        )
        .map_err(err)?;
        let mu = chase_retarget::library::optimized_report(&s.gait)
            .map(|r| r.config.friction)
            .unwrap_or(0.7);
        let (mut fz, mut ft, mut cone) = (vec![], vec![], vec![]);
        for (tk, f) in t.iter().zip(&s.gait.nodes.forces) {
            let z: f64 = (0..4).map(|c| f[3 * c + 2]).sum();
            let tan: f64 = (0..4)
                .map(|c| (f[3 * c].powi(2) + f[3 * c + 1].powi(2)).sqrt())
                .sum();
            fz.push((*tk, z));
            ft.push((*tk, tan));
            cone.push((*tk, mu * z));
        }
        line_chart(
            &dir.join("ground_forces.svg"),
            "stance-foot ground reaction vs friction cone",
            "t [s]",
            "N",
            &[
                Series {
                    label: "normal",
                    points: fz,
                },
                Series {
                    label: "tangential (sum of corners)",
                    points: ft,
                },
                Series {
                    label: "cone limit mu * normal",
                    points: cone,
                },
            ],
        )
        .map_err(err)?;
        let mut tq = vec![];
        let tl: Vec<String> = names.iter().map(|n| n.replace("_joint", "")).collect();
        let lim_label: Vec<String> = names
            .iter()
            .map(|n| format!("{} limit", n.replace("_joint", "")))
            .collect();
        for (i, n) in names.iter().enumerate() {
            let Some(j) = robot.joint_names.iter().position(|x| x == n) else {
                continue;
            };
            tq.push(Series {
                label: &tl[i],
                points: t
                    .iter()
                    .zip(&s.gait.nodes.u)
                    .map(|(t, u)| (*t, u[j]))
                    .collect(),
            });
            tq.push(Series {
                label: &lim_label[i],
                points: vec![
                    (t[0], robot.effort[j]),
                    (*t.last().unwrap_or(&0.0), robot.effort[j]),
                ],
            });
        }
        line_chart(
            &dir.join("torques.svg"),
            "joint torques vs limits",
            "t [s]",
            "N m",
            &tq,
        )
        .map_err(err)?;
        write_atomic(
            &dir.join("summary.json"),
            serde_json::to_string_pretty(row)?.as_bytes(),
        )?;
    }
    let pts = |f: &dyn Fn(&GaitRow) -> f64| {
        solved
            .iter()
            .map(|(_, r)| (r.speed, f(r)))
            .collect::<Vec<_>>()
    };
    line_chart(
        &work.join("library_step.svg"),
        "step length and stride time vs speed",
        "speed [m/s]",
        "m, s",
        &[
            Series {
                label: "step length [m]",
                points: pts(&|r| r.step_length),
            },
            Series {
                label: "stride time [s]",
                points: pts(&|r| 2.0 * r.step_time),
            },
        ],
    )
    .map_err(err)?;
    line_chart(
        &work.join("library_torque.svg"),
        "peak joint torque vs speed",
        "speed [m/s]",
        "N m",
        &[Series {
            label: "peak |torque|",
            points: pts(&|r| r.peak_torque),
        }],
    )
    .map_err(err)?;
    Ok(())
}
