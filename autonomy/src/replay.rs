//! The browser view of a course run: one self-contained HTML page (no network, no files
//! beside it) that replays the recorded trajectory from above.
//!
//! The page holds the run as JSON (`<script type="application/json" id="run">`): the
//! course (length, goal radius, obstacles as the course file writes them) and the trace
//! (time, true pose, nominal and sent body commands, h at the true pose, true clearance,
//! 10 samples a second). A small script draws the obstacles, the path so far, the robot's
//! footprint at its heading and the sent command as an arrow, with a time slider, play /
//! pause, a playback rate and the sent vs nominal commands on a strip chart under it. The
//! pose between two samples is interpolated linearly (the heading along the short way).
use crate::course::Course;
use crate::runner::RunResult;

/// The run as the page's JSON: `{"course": {...}, "run": {...}, "columns": [...],
/// "trace": [[t, x, y, yaw, nominal vx, vy, wz, sent vx, vy, wz, h, clearance], ...]}`,
/// with non-finite values (h before the first map) as `null`.
pub fn replay_json(course: &Course, run: &RunResult, footprint: f64) -> serde_json::Value {
    let num = |v: f64| {
        if v.is_finite() {
            serde_json::Value::from((v * 1e4).round() / 1e4)
        } else {
            serde_json::Value::Null
        }
    };
    let trace: Vec<serde_json::Value> = run
        .trace
        .iter()
        .map(|s| {
            serde_json::Value::Array(
                [
                    s.t,
                    s.pose.x,
                    s.pose.y,
                    s.pose.yaw,
                    s.nominal.vx,
                    s.nominal.vy,
                    s.nominal.wz,
                    s.sent.vx,
                    s.sent.vy,
                    s.sent.wz,
                    s.h,
                    s.clearance,
                ]
                .into_iter()
                .map(num)
                .collect(),
            )
        })
        .collect();
    serde_json::json!({
        "course": {
            "name": course.name,
            "length": course.length,
            "goal_radius": course.goal_radius,
            "obstacles": course.obstacles,
        },
        "run": {
            "speed": run.speed,
            "safety": run.safety,
            "success": run.success,
            "failure": run.failure,
            "fell": run.fell,
            "time": run.time,
            "mean_speed": run.mean_speed,
            "min_clearance": num(run.min_clearance),
            "leg_clearance": run.leg_clearance.map(num),
            "footprint": footprint,
        },
        "columns": ["t", "x", "y", "yaw", "nominal_vx", "nominal_vy", "nominal_wz",
                    "sent_vx", "sent_vy", "sent_wz", "h", "clearance"],
        "trace": trace,
    })
}

/// The page: `replay_json` inside the viewer. `footprint` is the robot's footprint
/// diameter drawn (m). The JSON is escaped so that no string in it (a course name) can
/// close the script element.
pub fn replay_html(course: &Course, run: &RunResult, footprint: f64) -> String {
    let data = replay_json(course, run, footprint)
        .to_string()
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026");
    let title = html_escape(&format!(
        "{} at {:.1} m/s: {}",
        course.name,
        run.speed,
        match (&run.failure, run.success) {
            (_, true) => "success".to_string(),
            (Some(f), false) => f.clone(),
            (None, false) => "failure".to_string(),
        }
    ));
    PAGE.replace("{{TITLE}}", &title).replace("{{DATA}}", &data)
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const PAGE: &str = r##"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{{TITLE}}</title>
<style>
body { font: 14px sans-serif; margin: 12px; color: #222; }
canvas { border: 1px solid #bbb; display: block; margin: 6px 0; }
#bar { display: flex; gap: 10px; align-items: center; }
#time { flex: 1; }
#info { font-family: monospace; white-space: pre; }
</style></head>
<body>
<h3>{{TITLE}}</h3>
<div id="bar"><button id="play">play</button>
<select id="rate"><option value="0.5">0.5x</option><option value="1" selected>1x</option>
<option value="2">2x</option><option value="4">4x</option></select>
<input id="time" type="range" min="0" max="1000" value="0"></div>
<canvas id="top" width="1200" height="360"></canvas>
<canvas id="cmd" width="1200" height="240"></canvas>
<div id="info"></div>
<script type="application/json" id="run">{{DATA}}</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("run").textContent);
const T = D.trace, C = D.course, R = D.run;
const t0 = T.length ? T[0][0] : 0, t1 = T.length ? T[T.length - 1][0] : 1;
const top = document.getElementById("top"), g = top.getContext("2d");
const cmd = document.getElementById("cmd"), q = cmd.getContext("2d");
const slider = document.getElementById("time"), info = document.getElementById("info");
let xmin = -1, xmax = C.length + 1, ymin = -3, ymax = 3;
for (const s of T) { xmin = Math.min(xmin, s[1] - 1); xmax = Math.max(xmax, s[1] + 1);
  ymin = Math.min(ymin, s[2] - 1); ymax = Math.max(ymax, s[2] + 1); }
const scale = Math.min(top.width / (xmax - xmin), top.height / (ymax - ymin));
const px = x => (x - xmin) * scale, py = y => top.height - (y - ymin) * scale;
function at(t) {
  if (!T.length) return null;
  let k = 0;
  while (k + 1 < T.length && T[k + 1][0] <= t) k++;
  const a = T[k], b = T[Math.min(k + 1, T.length - 1)];
  const f = b[0] > a[0] ? Math.min(Math.max((t - a[0]) / (b[0] - a[0]), 0), 1) : 0;
  const dyaw = Math.atan2(Math.sin(b[3] - a[3]), Math.cos(b[3] - a[3]));
  return { k, x: a[1] + f * (b[1] - a[1]), y: a[2] + f * (b[2] - a[2]), yaw: a[3] + f * dyaw, s: a };
}
function drawTop(p) {
  g.clearRect(0, 0, top.width, top.height);
  g.strokeStyle = "#ddd"; g.lineWidth = 1;
  for (let x = Math.ceil(xmin); x <= xmax; x++) { g.beginPath(); g.moveTo(px(x), 0); g.lineTo(px(x), top.height); g.stroke(); }
  for (let y = Math.ceil(ymin); y <= ymax; y++) { g.beginPath(); g.moveTo(0, py(y)); g.lineTo(top.width, py(y)); g.stroke(); }
  g.fillStyle = "#444"; g.strokeStyle = "#444";
  for (const o of C.obstacles) {
    if (o.kind === "post") { g.beginPath(); g.arc(px(o.x), py(o.y), o.radius * scale, 0, 2 * Math.PI); g.fill(); }
    else if (o.kind === "wall") { g.lineWidth = Math.max(o.thickness * scale, 1); g.lineCap = "butt";
      g.beginPath(); g.moveTo(px(o.from[0]), py(o.from[1])); g.lineTo(px(o.to[0]), py(o.to[1])); g.stroke(); }
  }
  g.strokeStyle = "#2a2"; g.lineWidth = 2; g.beginPath();
  g.arc(px(C.length), py(0), C.goal_radius * scale, 0, 2 * Math.PI); g.stroke();
  g.setLineDash([6, 6]); g.strokeStyle = "#999"; g.lineWidth = 1; g.beginPath();
  g.moveTo(px(0), py(0)); g.lineTo(px(C.length), py(0)); g.stroke(); g.setLineDash([]);
  if (!p) return;
  g.strokeStyle = "#1f5fbf"; g.lineWidth = 2; g.beginPath();
  for (let i = 0; i <= p.k; i++) { const s = T[i]; i ? g.lineTo(px(s[1]), py(s[2])) : g.moveTo(px(s[1]), py(s[2])); }
  g.lineTo(px(p.x), py(p.y)); g.stroke();
  const r = 0.5 * R.footprint * scale;
  g.fillStyle = "rgba(31,95,191,0.35)"; g.beginPath(); g.arc(px(p.x), py(p.y), r, 0, 2 * Math.PI); g.fill();
  const c = Math.cos(p.yaw), s = Math.sin(p.yaw);
  g.strokeStyle = "#000"; g.lineWidth = 2; g.beginPath(); g.moveTo(px(p.x), py(p.y));
  g.lineTo(px(p.x + 0.6 * c), py(p.y + 0.6 * s)); g.stroke();
  const vx = p.s[7], vy = p.s[8];
  g.strokeStyle = "#d33"; g.beginPath(); g.moveTo(px(p.x), py(p.y));
  g.lineTo(px(p.x + 0.5 * (c * vx - s * vy)), py(p.y + 0.5 * (s * vx + c * vy))); g.stroke();
}
function drawCmd(t) {
  q.clearRect(0, 0, cmd.width, cmd.height);
  const rows = [["vx [m/s]", 4, 7, -0.5, 4.0], ["vy [m/s]", 5, 8, -1, 1], ["wz [rad/s]", 6, 9, -1.6, 1.6]];
  const h = cmd.height / rows.length, L = 80, W = cmd.width - L - 10;
  const tx = tt => L + (tt - t0) / Math.max(t1 - t0, 1e-9) * W;
  rows.forEach(([name, n, s, lo, hi], i) => {
    const y = v => i * h + h - 6 - (v - lo) / (hi - lo) * (h - 12);
    q.fillStyle = "#222"; q.fillText(name, 4, i * h + h / 2);
    q.strokeStyle = "#ddd"; q.beginPath(); q.moveTo(L, y(0)); q.lineTo(L + W, y(0)); q.stroke();
    for (const [col, color] of [[n, "#999"], [s, "#d33"]]) {
      q.strokeStyle = color; q.lineWidth = 1.5; q.beginPath();
      T.forEach((r, k) => { const Y = y(Math.min(Math.max(r[col], lo), hi)); k ? q.lineTo(tx(r[0]), Y) : q.moveTo(tx(r[0]), Y); });
      q.stroke();
    }
  });
  q.strokeStyle = "#000"; q.beginPath(); q.moveTo(tx(t), 0); q.lineTo(tx(t), cmd.height); q.stroke();
  q.fillStyle = "#999"; q.fillText("nominal", L + W - 120, 12); q.fillStyle = "#d33"; q.fillText("sent", L + W - 50, 12);
}
let t = t0, playing = false, last = null;
function show() {
  const p = at(t); drawTop(p); drawCmd(t);
  slider.value = Math.round(1000 * (t - t0) / Math.max(t1 - t0, 1e-9));
  const s = p ? p.s : null, f = v => v === null ? "  -  " : v.toFixed(2);
  info.textContent = `t ${t.toFixed(2)} s` + (s ? `   pose (${f(p.x)}, ${f(p.y)}, ${f(p.yaw)})   sent (${f(s[7])}, ${f(s[8])}, ${f(s[9])})   nominal (${f(s[4])}, ${f(s[5])}, ${f(s[6])})   h ${f(s[10])}   clearance ${f(s[11])} m` : "") +
    `\nresult: ${R.success ? "success" : (R.failure || "failure")}, ${R.time.toFixed(1)} s, mean speed ${R.mean_speed.toFixed(2)} m/s, safety ${R.safety ? "on" : "off"}`;
}
function frame(now) {
  if (!playing) return;
  if (last !== null) t = Math.min(t + (now - last) / 1000 * Number(document.getElementById("rate").value), t1);
  last = now; show();
  if (t >= t1) { playing = false; document.getElementById("play").textContent = "play"; return; }
  requestAnimationFrame(frame);
}
document.getElementById("play").onclick = e => {
  playing = !playing; e.target.textContent = playing ? "pause" : "play";
  if (playing) { if (t >= t1) t = t0; last = null; requestAnimationFrame(frame); }
};
slider.oninput = () => { t = t0 + slider.value / 1000 * (t1 - t0); show(); };
show();
</script></body></html>
"##;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::Obstacle;
    use crate::geometry::{BodyCommand, Pose2};
    use crate::runner::TraceSample;

    #[test]
    fn the_replay_page_holds_the_run_and_cannot_be_closed_by_a_name() {
        let course = Course {
            format: crate::course::COURSE_FORMAT,
            name: "a </script><b>course".into(),
            length: 10.0,
            goal_radius: 0.5,
            obstacle_height: 1.5,
            obstacles: vec![
                Obstacle::Post {
                    x: 4.0,
                    y: 0.5,
                    radius: 0.3,
                },
                Obstacle::Wall {
                    from: [7.0, -2.0],
                    to: [7.0, 0.2],
                    thickness: 0.2,
                },
            ],
        };
        let trace: Vec<TraceSample> = (0..30)
            .map(|k| TraceSample {
                t: 0.1 * k as f64,
                pose: Pose2 {
                    x: 0.2 * k as f64,
                    y: 0.0,
                    yaw: 0.0,
                },
                nominal: BodyCommand {
                    vx: 2.0,
                    vy: 0.0,
                    wz: 0.0,
                },
                sent: BodyCommand {
                    vx: 1.5,
                    vy: 0.1,
                    wz: 0.0,
                },
                h: if k == 0 { f64::NAN } else { 1.0 },
                clearance: 0.4,
                detour_offset: if k >= 20 { -1.5 } else { 0.0 },
            })
            .collect();
        let run = RunResult {
            course: course.name.clone(),
            speed: 3.0,
            safety: true,
            success: false,
            reached_goal: false,
            fell: true,
            leg_clearance: Some(0.02),
            failure: Some("fall".into()),
            collision_ticks: 0,
            min_clearance: 0.4,
            min_h: 1.0,
            mean_speed: 1.9,
            mean_deviation: 0.1,
            time: 2.9,
            sim_time: 2.9,
            stage_seconds: Default::default(),
            sor_max_sweeps: 0,
            sor_final_update: 0.0,
            mpc_failures: 0,
            trace,
            snapshot: None,
        };
        let page = replay_html(&course, &run, 0.55);
        assert_eq!(page.matches("</script>").count(), 2, "{page}");
        let start = page.find(r#"id="run">"#).unwrap() + r#"id="run">"#.len();
        let end = start + page[start..].find("</script>").unwrap();
        let v: serde_json::Value = serde_json::from_str(&page[start..end]).unwrap();
        assert_eq!(v["trace"].as_array().unwrap().len(), 30);
        assert_eq!(v["trace"][0][10], serde_json::Value::Null);
        assert_eq!(v["trace"][29][1], 5.8);
        assert_eq!(v["course"]["name"], "a </script><b>course");
        assert_eq!(v["course"]["obstacles"][1]["kind"], "wall");
        assert_eq!(v["columns"].as_array().unwrap().len(), 12);
        // The CSV of the same run: the achieved velocity is the pose's finite difference
        // (0.2 m per 0.1 s), the last row has none, the detour's target is the last column.
        let csv = crate::report::trace_csv(&run);
        let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 31);
        assert_eq!(rows[0].last(), Some(&"detour_offset"));
        assert!(rows.iter().all(|r| r.len() == rows[0].len()));
        assert_eq!(rows[1][10], "2.0000");
        assert_eq!((rows[20][15], rows[21][15]), ("0.00", "-1.50"));
        assert_eq!(rows[30][10], "");
        assert!(page.contains("<title>a &lt;/script&gt;&lt;b&gt;course at"));
    }
}
