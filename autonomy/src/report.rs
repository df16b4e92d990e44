//! Figures of a course run: a top view (obstacles, occupancy, h, the path) and the
//! nominal vs sent velocity commands.
use crate::course::{Course, Obstacle};
use crate::runner::RunResult;
use chase_env::plot::PlotError;
use plotters::prelude::*;
use std::path::Path;

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes the top view of a recorded run to `path` (SVG).
#[allow(clippy::unnecessary_filter_map)]
pub fn top_view(path: &Path, course: &Course, run: &RunResult) -> Result<(), PlotError> {
    let xs: Vec<f64> = run.trace.iter().map(|s| s.pose.x).collect();
    let x_max = xs.iter().copied().fold(course.length, f64::max) + 1.0;
    let root = SVGBackend::new(path, (1400, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let title = format!(
        "{} at {:.1} m/s, safety {}: success {}, min clearance {:.2} m",
        course.name,
        run.speed,
        if run.safety { "on" } else { "off" },
        run.success,
        run.min_clearance
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(-1.0..x_max, -3.0..3.0)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .draw()
        .map_err(|e| err(path, e))?;
    // The safety function and occupancy of the last frame.
    if let Some((map, h)) = &run.snapshot {
        let n = map.frame.n;
        let res = map.frame.res;
        let vals = h.slice_values(0);
        let hmax = vals.iter().copied().fold(0.0f32, f32::max).max(1e-3) as f64;
        let cells = (0..n).flat_map(|j| (0..n).map(move |i| (i, j)));
        chart
            .draw_series(cells.filter_map(|(i, j)| {
                let v = vals[j * n + i] as f64;
                let (x, y) = map.frame.center(i, j);
                let color = if map.occupied[j * n + i] {
                    RGBColor(40, 40, 40)
                } else if v < 0.0 {
                    RGBColor(200, 120, 120)
                } else {
                    let t = (v / hmax).clamp(0.0, 1.0);
                    RGBColor((255.0 - 120.0 * t) as u8, (255.0 - 40.0 * t) as u8, 255)
                };
                Some(Rectangle::new(
                    [
                        (x - res / 2.0, y - res / 2.0),
                        (x + res / 2.0, y + res / 2.0),
                    ],
                    color.filled(),
                ))
            }))
            .map_err(|e| err(path, e))?;
    }
    for o in &course.obstacles {
        match *o {
            Obstacle::Post { x, y, radius } => {
                let pts: Vec<(f64, f64)> = (0..=24)
                    .map(|k| {
                        let a = k as f64 / 24.0 * std::f64::consts::TAU;
                        (x + radius * a.cos(), y + radius * a.sin())
                    })
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        pts,
                        RGBColor(200, 60, 40).filled(),
                    )))
                    .map_err(|e| err(path, e))?;
            }
            Obstacle::Wall {
                from,
                to,
                thickness,
            } => {
                let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
                let l = (dx * dx + dy * dy).sqrt().max(1e-9);
                let (nx, ny) = (-dy / l * thickness / 2.0, dx / l * thickness / 2.0);
                let pts = vec![
                    (from[0] + nx, from[1] + ny),
                    (to[0] + nx, to[1] + ny),
                    (to[0] - nx, to[1] - ny),
                    (from[0] - nx, from[1] - ny),
                ];
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        pts,
                        RGBColor(200, 60, 40).filled(),
                    )))
                    .map_err(|e| err(path, e))?;
            }
        }
    }
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, 0.0), (course.length, 0.0)],
            BLACK.mix(0.4).stroke_width(1),
        ))
        .map_err(|e| err(path, e))?
        .label("nominal path");
    chart
        .draw_series(LineSeries::new(
            run.trace.iter().map(|s| (s.pose.x, s.pose.y)),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| err(path, e))?
        .label("robot");
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// Writes the nominal and sent commands over time to `path` (SVG).
pub fn commands(path: &Path, run: &RunResult) -> Result<(), PlotError> {
    use chase_env::plot::{line_chart, Series};
    let s = |f: &dyn Fn(&crate::runner::TraceSample) -> f64| {
        run.trace.iter().map(|t| (t.t, f(t))).collect::<Vec<_>>()
    };
    line_chart(
        path,
        &format!(
            "commands at {:.1} m/s: nominal vs sent (body frame)",
            run.speed
        ),
        "time [s]",
        "[m/s] / [rad/s] / [m]",
        &[
            Series {
                label: "vx nominal",
                points: s(&|t| t.nominal.vx),
            },
            Series {
                label: "vx sent",
                points: s(&|t| t.sent.vx),
            },
            Series {
                label: "vy nominal",
                points: s(&|t| t.nominal.vy),
            },
            Series {
                label: "vy sent",
                points: s(&|t| t.sent.vy),
            },
            Series {
                label: "yaw rate sent",
                points: s(&|t| t.sent.wz),
            },
            Series {
                label: "h at robot",
                points: s(&|t| if t.h.is_finite() { t.h } else { 0.0 }),
            },
            Series {
                label: "true clearance (<=2)",
                points: s(&|t| t.clearance),
            },
        ],
    )
}

/// The recorded run as CSV text, one row per trace sample: time, true pose, the nominal
/// and sent body commands, the robot's achieved body velocity, the safety function and
/// the true clearance, and the detour's lateral target. The achieved velocity is the finite difference of the true pose to
/// the next sample, rotated into the body frame at the sample:
/// `v_body = R(-yaw_k) (p_{k+1} - p_k) / (t_{k+1} - t_k)`, `wz = wrap(yaw_{k+1} - yaw_k) / dt`
/// (empty in the last row).
pub fn trace_csv(run: &RunResult) -> String {
    let mut s = String::from(
        "t,x,y,yaw,nominal_vx,nominal_vy,nominal_wz,sent_vx,sent_vy,sent_wz,\
         achieved_vx,achieved_vy,achieved_wz,h,clearance,detour_offset\n",
    );
    let tr = &run.trace;
    for (k, p) in tr.iter().enumerate() {
        let achieved = tr.get(k + 1).and_then(|q| {
            let dt = q.t - p.t;
            (dt > 0.0).then(|| {
                let (dx, dy) = (q.pose.x - p.pose.x, q.pose.y - p.pose.y);
                let (sn, cs) = p.pose.yaw.sin_cos();
                let dyaw = (q.pose.yaw - p.pose.yaw + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                [
                    (cs * dx + sn * dy) / dt,
                    (-sn * dx + cs * dy) / dt,
                    dyaw / dt,
                ]
            })
        });
        let a = achieved.map_or_else(
            || ",,".to_string(),
            |a| format!("{:.4},{:.4},{:.4}", a[0], a[1], a[2]),
        );
        s.push_str(&format!(
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{a},{:.4},{:.4},{:.2}\n",
            p.t,
            p.pose.x,
            p.pose.y,
            p.pose.yaw,
            p.nominal.vx,
            p.nominal.vy,
            p.nominal.wz,
            p.sent.vx,
            p.sent.vy,
            p.sent.wz,
            p.h,
            p.clearance,
            p.detour_offset
        ));
    }
    s
}
