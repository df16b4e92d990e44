//! Contact timing and the search for the most periodic running or walking step.
//!
//! A running step (half-stride) runs from the touchdown of foot A, through single support
//! on A and a flight phase, to the touchdown of foot B. A walking step runs from the
//! lift-off of foot B, through single support on A, B's touchdown and double support, to
//! A's lift-off. Either way the first domain is single support on the stance foot A, and
//! the gait is half-periodic: the state at the step's end, mirrored left-right in the
//! heading frame and shifted back by the step length, should equal the state at its start.
//! The score measures how far it is (the paper's mirrored-state measure).
use crate::clip::Clip;
use chase_env::Robot;
use mujoco_sys::Data;
use serde::{Deserialize, Serialize};

/// Which kind of step: the second domain of the half-stride.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitKind {
    /// Single support, then flight; the other foot's impact ends the step.
    #[default]
    Running,
    /// Single support, the other foot's impact, then double support; the stance foot's
    /// lift-off ends the step.
    Walking,
}

impl GaitKind {
    /// The name of the second domain ("flight" or "double_support").
    pub fn second_domain(self) -> &'static str {
        match self {
            GaitKind::Running => "flight",
            GaitKind::Walking => "double_support",
        }
    }
}

/// Contact detection settings.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ContactConfig {
    /// A foot is in contact when its lowest point is within this height above the clip's
    /// ground level (m).
    pub threshold: f64,
    /// Percentile of the lowest-foot heights taken as the ground level.
    pub ground_percentile: f64,
    /// A foot is in contact only while its horizontal speed (the foot body's, by central
    /// differences) is below this (m/s; infinity = height alone). A walking swing foot
    /// skims the ground for a good part of the swing, so height alone calls it down.
    pub max_foot_speed: f64,
}

impl Default for ContactConfig {
    fn default() -> Self {
        ContactConfig {
            threshold: 0.03,
            ground_percentile: 0.02,
            max_foot_speed: f64::INFINITY,
        }
    }
}

impl ContactConfig {
    /// The detection for walking clips: 2 cm above the ground and slower than 0.4 m/s
    /// (on `walk1_subject1.csv` height alone gives 0.13-0.17 s of single support in a
    /// 0.5 s step at 1.3 m/s, where a human has about 0.38 s).
    pub fn walking() -> Self {
        ContactConfig {
            threshold: 0.02,
            max_foot_speed: 0.4,
            ..ContactConfig::default()
        }
    }

    /// The default detection for steps of `kind`.
    pub fn for_kind(kind: GaitKind) -> Self {
        match kind {
            GaitKind::Running => ContactConfig::default(),
            GaitKind::Walking => ContactConfig::walking(),
        }
    }
}

/// Per-frame contact state of the left and right foot, with the heights it came from.
#[derive(Debug, Clone, Serialize)]
pub struct Contacts {
    /// Left, right in contact per frame.
    pub contact: Vec<[bool; 2]>,
    /// Lowest point of each foot per frame (m).
    pub foot_height: Vec<[f64; 2]>,
    /// Ground level used (m).
    pub ground: f64,
}

/// Foot heights (lowest contact-geom point of each foot) by forward kinematics.
pub fn foot_heights(robot: &Robot, clip: &Clip) -> Vec<[f64; 2]> {
    foot_kinematics(robot, clip).0
}

/// Per frame: the foot heights (as [`foot_heights`]) and the horizontal speed of each foot
/// body (central differences; one-sided at the clip's ends) (m, m/s).
pub fn foot_kinematics(robot: &Robot, clip: &Clip) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let m = &robot.model;
    let mut d = Data::new(m);
    let mut xy: Vec<[[f64; 2]; 2]> = vec![];
    let heights = clip
        .qpos
        .iter()
        .map(|q| {
            d.qpos_mut().copy_from_slice(q);
            d.kinematics(m);
            let low = |side: usize| {
                robot.foot_geoms[side]
                    .iter()
                    .map(|&g| d.geom_xpos()[3 * g + 2] - m.geom_size()[3 * g])
                    .fold(f64::INFINITY, f64::min)
            };
            let at = |side: usize| {
                let b = robot.foot_bodies[side];
                [d.xpos()[3 * b], d.xpos()[3 * b + 1]]
            };
            xy.push([at(0), at(1)]);
            [low(0), low(1)]
        })
        .collect();
    let n = xy.len();
    let speeds = (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            let dt = (b - a).max(1) as f64 / clip.fps;
            let sp = |s: usize| {
                let (p, q) = (xy[a][s], xy[b][s]);
                ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt() / dt
            };
            [sp(0), sp(1)]
        })
        .collect();
    (heights, speeds)
}

/// Contact states from foot heights.
pub fn detect_contacts(robot: &Robot, clip: &Clip, cfg: ContactConfig) -> Contacts {
    let (foot_height, foot_speed) = foot_kinematics(robot, clip);
    let mut lows: Vec<f64> = foot_height.iter().map(|h| h[0].min(h[1])).collect();
    lows.sort_by(f64::total_cmp);
    let idx = ((lows.len() as f64 * cfg.ground_percentile) as usize).min(lows.len() - 1);
    let ground = lows[idx];
    let down = |h: f64, v: f64| h < ground + cfg.threshold && v < cfg.max_foot_speed;
    let contact = foot_height
        .iter()
        .zip(&foot_speed)
        .map(|(h, v)| [down(h[0], v[0]), down(h[1], v[1])])
        .collect();
    Contacts {
        contact,
        foot_height,
        ground,
    }
}

/// A candidate step.
#[derive(Debug, Clone, Serialize)]
pub struct StepCandidate {
    /// Running or walking.
    pub kind: GaitKind,
    /// First frame of single support: the stance foot's touchdown (running) or the other
    /// foot's lift-off (walking).
    pub start: usize,
    /// First frame of the second domain: flight (running) or double support, the other
    /// foot's touchdown (walking).
    pub flight_start: usize,
    /// Last frame of the step: the other foot's touchdown (running) or the stance foot's
    /// lift-off (walking).
    pub end: usize,
    /// Stance foot: 0 left, 1 right.
    pub stance: usize,
    /// Average planar speed (m/s).
    pub speed: f64,
    /// Step length (m).
    pub length: f64,
    /// Heading of the step (rad).
    pub heading: f64,
    /// Single-support duration (s).
    pub t_single: f64,
    /// Flight duration (s); 0 for a walking step.
    pub t_flight: f64,
    /// Double-support duration (s); 0 for a running step.
    pub t_double: f64,
    /// RMS joint difference start vs mirrored end (rad).
    pub joint_rms: f64,
    /// Pelvis height difference (m).
    pub height_diff: f64,
    /// Roll and pitch difference in the heading frame (rad).
    pub tilt_diff: f64,
    /// RMS of the mirrored velocity difference in the heading frame (joint rad/s and
    /// base m/s, rad/s mixed).
    pub velocity_rms: f64,
    /// Combined score (lower is more periodic).
    pub score: f64,
}

/// Errors of the stride search.
#[derive(Debug, thiserror::Error)]
pub enum StrideError {
    /// The frame range holds no step of the asked kind.
    #[error("frames {first}..={last}: {message}")]
    NoStep {
        /// First frame.
        first: usize,
        /// Last frame.
        last: usize,
        /// What was found instead.
        message: String,
    },
}

/// Rotates a configuration and velocity about z by `-heading` (into the heading frame).
pub fn to_heading_frame(q: &[f64], v: &[f64], heading: f64) -> (Vec<f64>, Vec<f64>) {
    let f = chase_env::spatial::YawFrame::new(heading);
    let mut q2 = q.to_vec();
    let p = f.to_local([q[0], q[1], 0.0]);
    q2[..2].copy_from_slice(&p[..2]);
    // Left-multiply the quaternion by the inverse heading.
    q2[3..7].copy_from_slice(&f.quat_to_local(&q[3..7]));
    let mut v2 = v.to_vec();
    let u = f.to_local([v[0], v[1], 0.0]);
    v2[..2].copy_from_slice(&u[..2]);
    (q2, v2)
}

/// Roll and pitch of a w-first quaternion.
fn roll_pitch(q: &[f64]) -> (f64, f64) {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let roll = chase_env::spatial::roll_of(q);
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Scores the step of `kind` from `start` to `end` with stance foot `stance` and its
/// second domain starting at `flight_start`.
#[allow(clippy::too_many_arguments)]
pub fn score_step(
    robot: &Robot,
    clip: &Clip,
    vel: &[Vec<f64>],
    kind: GaitKind,
    start: usize,
    flight_start: usize,
    end: usize,
    stance: usize,
) -> StepCandidate {
    let dt = 1.0 / clip.fps;
    let (q0, q1) = (&clip.qpos[start], &clip.qpos[end]);
    let (dx, dy) = (q1[0] - q0[0], q1[1] - q0[1]);
    let heading = dy.atan2(dx);
    let length = (dx * dx + dy * dy).sqrt();
    let duration = (end - start) as f64 * dt;
    let (a, va) = to_heading_frame(q0, &vel[start], heading);
    let (b, vb) = to_heading_frame(q1, &vel[end], heading);
    let mut bm = b.clone();
    let mut vbm = vb.clone();
    robot.mirror.qpos(&b, &mut bm);
    robot.mirror.qvel(&vb, &mut vbm);
    let n = robot.num_joints();
    let joint_rms = (robot
        .qpos_adr
        .iter()
        .map(|&i| (a[i] - bm[i]).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let height_diff = (a[2] - bm[2]).abs();
    let (ra, pa) = roll_pitch(&a[3..7]);
    let (rb, pb) = roll_pitch(&bm[3..7]);
    let tilt_diff = ((ra - rb).powi(2) + (pa - pb).powi(2)).sqrt();
    let nv = va.len();
    let velocity_rms = ((0..nv)
        .filter(|&i| i != 5)
        .map(|i| (va[i] - vbm[i]).powi(2))
        .sum::<f64>()
        / (nv - 1) as f64)
        .sqrt();
    let score = joint_rms + 2.0 * height_diff + tilt_diff + 0.05 * velocity_rms;
    let t_second = (end - flight_start) as f64 * dt;
    let (t_flight, t_double) = match kind {
        GaitKind::Running => (t_second, 0.0),
        GaitKind::Walking => (0.0, t_second),
    };
    StepCandidate {
        kind,
        start,
        flight_start,
        end,
        stance,
        speed: length / duration,
        length,
        heading,
        t_single: (flight_start - start) as f64 * dt,
        t_flight,
        t_double,
        joint_rms,
        height_diff,
        tilt_diff,
        velocity_rms,
        score,
    }
}

/// Parses the phases starting at a touchdown `start` of `stance`: single support (only the
/// stance foot down), then flight (no foot down), ending at the other foot's touchdown.
/// Returns (flight_start, end).
fn step_from(
    contacts: &Contacts,
    start: usize,
    stance: usize,
    last: usize,
) -> Result<(usize, usize), String> {
    let other = 1 - stance;
    let c = &contacts.contact;
    let mut k = start;
    while k <= last && c[k][stance] && !c[k][other] {
        k += 1;
    }
    if k == start {
        return Err("no single support at the start".into());
    }
    if k > last {
        return Err("single support runs to the end of the range".into());
    }
    if c[k][other] {
        return Err("double support instead of flight: walking, not running".into());
    }
    let flight_start = k;
    while k <= last && !c[k][0] && !c[k][1] {
        k += 1;
    }
    if k > last {
        return Err("flight runs to the end of the range".into());
    }
    if !c[k][other] || c[k][stance] {
        return Err("the stance foot lands again before the other foot".into());
    }
    Ok((flight_start, k))
}

/// Parses the phases of a walking step starting at a lift-off `start` of the other foot:
/// single support on `stance`, the other foot's touchdown, double support, ending at the
/// stance foot's lift-off (the first frame with only the other foot down). Returns
/// (double_support_start, end).
fn walking_step_from(
    contacts: &Contacts,
    start: usize,
    stance: usize,
    last: usize,
) -> Result<(usize, usize), String> {
    let other = 1 - stance;
    let c = &contacts.contact;
    let mut k = start;
    while k <= last && c[k][stance] && !c[k][other] {
        k += 1;
    }
    if k == start {
        return Err("no single support at the start".into());
    }
    if k > last {
        return Err("single support runs to the end of the range".into());
    }
    if !c[k][other] {
        return Err("flight instead of double support: running, not walking".into());
    }
    if !c[k][stance] {
        return Err("the stance foot lifts off as the other foot lands: no double support".into());
    }
    let double_start = k;
    while k <= last && c[k][stance] && c[k][other] {
        k += 1;
    }
    if k > last {
        return Err("double support runs to the end of the range".into());
    }
    if !c[k][other] {
        return Err("both feet lift off together after double support".into());
    }
    Ok((double_start, k))
}

/// Whether frame `t` starts a step of `kind` with stance foot `stance`: the stance foot's
/// touchdown (running) or the other foot's lift-off with the stance foot down (walking).
fn starts_step(c: &[[bool; 2]], t: usize, stance: usize, kind: GaitKind) -> bool {
    let other = 1 - stance;
    match kind {
        GaitKind::Running => c[t][stance] && !c[t - 1][stance],
        GaitKind::Walking => c[t][stance] && c[t - 1][other] && !c[t][other],
    }
}

/// The phases of the step of `kind` from `start`: (second domain start, end).
fn parse_step(
    contacts: &Contacts,
    start: usize,
    stance: usize,
    last: usize,
    kind: GaitKind,
) -> Result<(usize, usize), String> {
    match kind {
        GaitKind::Running => step_from(contacts, start, stance, last),
        GaitKind::Walking => walking_step_from(contacts, start, stance, last),
    }
}

/// Every running step in the clip whose average speed is at least `min_speed`, best score
/// first.
pub fn find_steps(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    min_speed: f64,
) -> Vec<StepCandidate> {
    find_steps_of(robot, clip, contacts, min_speed, GaitKind::Running)
}

/// Every step of `kind` in the clip whose average speed is at least `min_speed`, best score
/// first.
pub fn find_steps_of(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    min_speed: f64,
    kind: GaitKind,
) -> Vec<StepCandidate> {
    let vel = clip.velocities(robot);
    let c = &contacts.contact;
    let mut out = vec![];
    for t in 1..clip.len() {
        for stance in 0..2 {
            if starts_step(c, t, stance, kind) {
                if let Ok((fs, end)) = parse_step(contacts, t, stance, clip.len() - 1, kind) {
                    let cand = score_step(robot, clip, &vel, kind, t, fs, end, stance);
                    if cand.speed >= min_speed {
                        out.push(cand);
                    }
                }
            }
        }
    }
    out.sort_by(|a, b| a.score.total_cmp(&b.score));
    out
}

/// The running step that starts at the first touchdown inside `first..=last` (a
/// user-given range).
pub fn step_in_range(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    first: usize,
    last: usize,
) -> Result<StepCandidate, StrideError> {
    step_of_in_range(robot, clip, contacts, first, last, GaitKind::Running)
}

/// The step of `kind` that starts at the first touchdown (running) or lift-off (walking)
/// inside `first..=last` (a user-given range).
pub fn step_of_in_range(
    robot: &Robot,
    clip: &Clip,
    contacts: &Contacts,
    first: usize,
    last: usize,
    kind: GaitKind,
) -> Result<StepCandidate, StrideError> {
    let c = &contacts.contact;
    let event = match kind {
        GaitKind::Running => "touchdown",
        GaitKind::Walking => "lift-off",
    };
    let mut why = format!("no {event} in the range");
    for t in first.max(1)..=last.min(clip.len() - 1) {
        for stance in 0..2 {
            if starts_step(c, t, stance, kind) {
                match parse_step(contacts, t, stance, last.min(clip.len() - 1), kind) {
                    Ok((fs, end)) => {
                        let vel = clip.velocities(robot);
                        return Ok(score_step(robot, clip, &vel, kind, t, fs, end, stance));
                    }
                    Err(e) => why = format!("{event} at frame {t}: {e}"),
                }
            }
        }
    }
    let shape = match kind {
        GaitKind::Running => "single support + flight",
        GaitKind::Walking => "single support + double support",
    };
    Err(StrideError::NoStep {
        first,
        last,
        message: format!("no {shape} step ({why})"),
    })
}
