//! Plots of an optimized gait library ([`plot_gaits`]), written to its work folder.
use crate::error::RetargetError;
use crate::library::{optimized_report, GaitRow, SolvedGait};
use chase_env::plot::{line_chart, Series};
use chase_env::provenance::write_atomic;
use chase_env::Robot;
use std::path::Path;

/// Writes the plots of an optimized library's work folder `work`: per gait, in
/// `gait-<speed>/`, the joint angles and pelvis height against the human's, the foot
/// heights, the ground reaction against the friction cone, the torques against their limits
/// (SVG) and the gait's table row (`summary.json`); for the library, step length, stride
/// time and peak torque against speed.
pub fn plot_gaits(
    robot: &Robot,
    solved: &[(SolvedGait, GaitRow)],
    work: &Path,
) -> Result<(), RetargetError> {
    let io = |p: &Path, e: std::io::Error| RetargetError::Io {
        path: p.to_path_buf(),
        source: e,
    };
    for (s, row) in solved {
        let dir = work.join(format!("gait-{:.2}", row.speed));
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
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
        )?;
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
        )?;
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
        )?;
        let mu = optimized_report(&s.gait)
            .map(|r| r.config.friction)
            .unwrap_or(0.7);
        // Per foot in contact: the stance foot's 4 corners, then (walking) the other's.
        let feet = s.gait.nodes.forces.first().map_or(1, |f| f.len() / 12);
        let foot_names = ["stance foot", "other foot"];
        let mut labels = vec![];
        for name in foot_names.iter().take(feet) {
            labels.push([
                format!("{name} normal"),
                format!("{name} tangential (sum of corners)"),
                format!("{name} cone limit mu * normal"),
            ]);
        }
        let mut curves: Vec<[Vec<(f64, f64)>; 3]> = vec![Default::default(); feet];
        for (tk, f) in t.iter().zip(&s.gait.nodes.forces) {
            for (fi, c3) in curves.iter_mut().enumerate() {
                let z: f64 = (0..4).map(|c| f[12 * fi + 3 * c + 2]).sum();
                let tan: f64 = (0..4)
                    .map(|c| (f[12 * fi + 3 * c].powi(2) + f[12 * fi + 3 * c + 1].powi(2)).sqrt())
                    .sum();
                c3[0].push((*tk, z));
                c3[1].push((*tk, tan));
                c3[2].push((*tk, mu * z));
            }
        }
        let force_series: Vec<Series> = curves
            .into_iter()
            .zip(&labels)
            .flat_map(|(c3, l)| {
                c3.into_iter()
                    .zip(l.iter())
                    .map(|(points, label)| Series { label, points })
            })
            .collect();
        line_chart(
            &dir.join("ground_forces.svg"),
            "ground reaction per foot vs friction cone",
            "t [s]",
            "N",
            &force_series,
        )?;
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
        )?;
        let summary = dir.join("summary.json");
        let json = serde_json::to_string_pretty(row).map_err(|e| RetargetError::Format {
            path: summary.clone(),
            message: e.to_string(),
        })?;
        write_atomic(&summary, json.as_bytes()).map_err(|e| io(&summary, e))?;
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
    )?;
    line_chart(
        &work.join("library_torque.svg"),
        "peak joint torque vs speed",
        "speed [m/s]",
        "N m",
        &[Series {
            label: "peak |torque|",
            points: pts(&|r| r.peak_torque),
        }],
    )?;
    Ok(())
}

/// Step length and period against speed for every gait of `lib`, walking and running
/// gaits as separate series (the whole-range library of `chase retarget merge`).
pub fn plot_library_steps(
    lib: &chase_env::gait::GaitLibrary,
    path: &Path,
) -> Result<(), RetargetError> {
    let pick = |walking: bool, f: &dyn Fn(&chase_env::gait::Gait) -> f64| {
        lib.gaits
            .iter()
            .filter(|g| g.is_walking() == walking)
            .map(|g| (g.speed, f(g)))
            .collect::<Vec<_>>()
    };
    let series = [
        ("walking: step length [m]", pick(true, &|g| g.step_length)),
        ("walking: period [s]", pick(true, &|g| g.period())),
        ("running: step length [m]", pick(false, &|g| g.step_length)),
        ("running: period [s]", pick(false, &|g| g.period())),
    ];
    let series: Vec<Series> = series
        .iter()
        .filter(|(_, p)| !p.is_empty())
        .map(|(label, points)| Series {
            label,
            points: points.clone(),
        })
        .collect();
    line_chart(
        path,
        "step length and period (two steps) vs speed",
        "speed [m/s]",
        "m, s",
        &series,
    )?;
    Ok(())
}
