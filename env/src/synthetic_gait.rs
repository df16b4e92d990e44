//! A running gait written in code, for tests that must not need the LAFAN-G1 clips (licensed
//! data that never enters the repository).
//!
//! The motion is a kinematic sketch, not a dynamically feasible run, but it has the shape
//! the running task expects of a reference:
//!
//! - the joints move on smooth periodic curves over the two-step cycle: the hip pitch on a
//!   sinusoid (through its mean in mid-stance, most extended just after toe-off, most flexed
//!   late in swing), the knee on a periodic spline (flexing in single support to absorb
//!   the landing, folding deeply in swing, nearly straight before touchdown), the arms
//!   swinging against the legs, the waist yawing; the right side is the left side half a
//!   cycle later, mirrored, so the second half-stride is the mirror of the first;
//! - in single support the stance foot stays put, flat on the floor: the pelvis (upright,
//!   heading +x) is placed so that the foot does not move, and the ankle pitch cancels the
//!   hip and knee pitch;
//! - in flight the pelvis follows a cubic from lift-off to the next touchdown, matching
//!   position and velocity at both ends, raised by a 6 cm bump in the middle;
//! - the step ends at the other foot's touchdown in the mirrored first configuration
//!   moved forward by the step length, `q_N = Mirror(q_0) + L e_x` exactly;
//! - the mean hip pitch makes single support symmetric (the pelvis as high at toe-off as at
//!   touchdown) and the hip swing is sized so that the pelvis moves at the gait's mean speed
//!   in single support too, as far as the joint ranges allow.
//!
//! Velocities are central differences of the closed-form trajectory (on the configuration
//! manifold), so they are consistent with the configurations. The nodes are fitted by
//! [`fit_gait`] exactly as the kinematic retarget fits a human step. Libraries made here
//! have the reference type [`ReferenceType::KinematicRetarget`] and say `"synthetic"` in
//! their provenance and each gait's report. `env/tests/synthetic_gait.rs` checks these
//! properties (planted stance foot, swing foot above the floor, joints inside their ranges,
//! mirror periodicity, fit error).
use crate::gait::{fit_gait, Gait, GaitLibrary, Nodes, ReferenceType};
use crate::robot::Robot;
use mujoco_sys::{differentiate_pos, Data};
use serde::Serialize;
use std::f64::consts::TAU;

/// The settings of one synthetic gait.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SyntheticGaitConfig {
    /// Mean forward speed (m/s); the step length is `speed (t_single + t_flight)`.
    pub speed: f64,
    /// Single-support duration (s).
    pub t_single: f64,
    /// Flight duration (s).
    pub t_flight: f64,
    /// Node intervals in single support.
    pub single_support_intervals: usize,
    /// Node intervals in flight.
    pub flight_intervals: usize,
    /// Bezier degree of the outputs.
    pub degree: usize,
}

/// Step (half-stride) duration of [`SyntheticGaitConfig::at_speed`] (s).
pub const STEP_DURATION: f64 = 0.32;
/// Distance the pelvis covers in single support at most (m): single support shortens
/// and flight lengthens with speed, as in human running.
pub const STANCE_SWEEP: f64 = 0.45;
/// Node spacing of [`SyntheticGaitConfig::at_speed`] (s), about the policy step.
pub const NODE_SPACING: f64 = 0.02;

impl SyntheticGaitConfig {
    /// The settings for `speed`: steps of [`STEP_DURATION`], single support
    /// `min(0.2 s, STANCE_SWEEP / speed)`, nodes about [`NODE_SPACING`] apart, Bezier degree 7.
    pub fn at_speed(speed: f64) -> SyntheticGaitConfig {
        let t_single = (STANCE_SWEEP / speed).min(0.2);
        let t_flight = STEP_DURATION - t_single;
        let intervals = |t: f64| ((t / NODE_SPACING).round() as usize).max(2);
        SyntheticGaitConfig {
            speed,
            t_single,
            t_flight,
            single_support_intervals: intervals(t_single),
            flight_intervals: intervals(t_flight),
            degree: 7,
        }
    }
}

impl Default for SyntheticGaitConfig {
    /// [`SyntheticGaitConfig::at_speed`] 3 m/s.
    fn default() -> Self {
        SyntheticGaitConfig::at_speed(3.0)
    }
}

/// Joint angles keep this far inside their ranges (rad).
const RANGE_MARGIN: f64 = 0.02;
/// The hip swing amplitude is searched in [0, `HIP_MAX_AMPLITUDE`] (rad).
const HIP_MAX_AMPLITUDE: f64 = 0.9;
/// The knee's waypoints (rad) in single support, at fractions of it: flexing through
/// touchdown to absorb the landing, extending through toe-off.
const KNEE_STANCE: [(f64, f64); 3] = [(0.0, 0.35), (0.5, 0.85), (1.0, 0.35)];
/// The knee's waypoints (rad) in swing, at fractions of it (after toe-off, before the
/// touchdown at fraction 1): folding deeply, then reaching nearly straight just before
/// touchdown.
const KNEE_SWING: [(f64, f64); 4] = [(0.15, 0.9), (0.45, 1.6), (0.8, 1.0), (0.95, 0.45)];
/// Ankle pitch the foot relaxes to in mid-swing (rad).
const SWING_ANKLE: f64 = -0.3;
/// The ankle pitch keeps this far inside its range (rad).
const ANKLE_MARGIN: f64 = 0.05;
/// Sharpness of the ankle's soft clamp (1/rad).
const CLAMP_SHARPNESS: f64 = 40.0;
/// Shoulder pitch swing per rad of hip swing.
const ARM_SWING: f64 = 0.5;
/// Waist yaw amplitude (rad).
const WAIST_YAW: f64 = 0.08;
/// The pelvis rises this much above the cubic in mid-flight (m), so that neither foot dips
/// below the floor while the legs fold and reach.
const FLIGHT_RISE: f64 = 0.06;
/// Time step of the central differences (s).
const FD_STEP: f64 = 1e-6;

/// A synthetic run: the closed-form configuration at any time (the two-step cycle repeats,
/// moving forward by two step lengths). [`SyntheticRun::gait`] samples one step of it.
#[derive(Debug, Clone)]
pub struct SyntheticRun<'a> {
    robot: &'a Robot,
    config: SyntheticGaitConfig,
    /// Hip swing amplitude (rad).
    amplitude: f64,
    /// Mean hip pitch (rad).
    hip_mean: f64,
    /// Stance-foot body position of the first step's left stance (world).
    anchor: [f64; 3],
    /// Pelvis position and velocity at lift-off and at the step's end (touchdown).
    flight_ends: [([f64; 3], [f64; 3]); 2],
}

/// The knee angle at cycle phase `s` in [0, 1), single support on [0, d): a periodic
/// cubic Hermite spline through the waypoints with centred-difference slopes (C1).
fn knee_angle(s: f64, d: f64) -> f64 {
    // Waypoints over one cycle, then one either side for the wrap-around.
    let mut p: Vec<(f64, f64)> = KNEE_STANCE[..2]
        .iter()
        .map(|&(f, q)| (f * d, q))
        .chain(KNEE_STANCE[2..].iter().map(|&(_, q)| (d, q)))
        .chain(KNEE_SWING.iter().map(|&(f, q)| (d + f * (1.0 - d), q)))
        .collect();
    let n = p.len();
    let (first, last) = (p[0], p[n - 1]);
    p.insert(0, (last.0 - 1.0, last.1));
    p.push((first.0 + 1.0, first.1));
    p.push((p[2].0 + 1.0, p[2].1));
    let slope = |i: usize| (p[i + 1].1 - p[i - 1].1) / (p[i + 1].0 - p[i - 1].0);
    let i = (1..=n).rev().find(|&i| p[i].0 <= s).unwrap_or(1);
    let h = p[i + 1].0 - p[i].0;
    hermite(
        p[i].1,
        slope(i),
        p[i + 1].1,
        slope(i + 1),
        h,
        (s - p[i].0) / h,
    )
}

/// Smooth bump over swing: 0 in single support, sin^2 over the swing (phase in [0, 1)).
fn swing_weight(s: f64, d: f64) -> f64 {
    if s < d {
        0.0
    } else {
        (std::f64::consts::PI * (s - d) / (1.0 - d)).sin().powi(2)
    }
}

/// The largest x in [lo, hi] with `f(x)` (`f` true at `lo` and monotone), by bisection.
fn bisect(lo: f64, hi: f64, mut f: impl FnMut(f64) -> bool) -> f64 {
    if f(hi) {
        return hi;
    }
    let (mut lo, mut hi) = (lo, hi);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if f(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// `x` smoothly kept inside [lo, hi] (within 1e-5 of `x` when more than 0.2 inside).
fn soft_clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let softplus = |y: f64| {
        let k = CLAMP_SHARPNESS;
        (k * y).max(0.0) / k + (-(k * y).abs()).exp().ln_1p() / k
    };
    let x = lo + softplus(x - lo);
    hi - softplus(hi - x)
}

/// A root of `g` in [lo, hi], where `g` changes sign, by bisection (the end nearer to
/// zero if it does not).
fn root(lo: f64, hi: f64, mut g: impl FnMut(f64) -> f64) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    let (mut g_lo, g_hi) = (g(lo), g(hi));
    if g_lo * g_hi > 0.0 {
        return if g_lo.abs() < g_hi.abs() { lo } else { hi };
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        let g_mid = g(mid);
        if g_mid * g_lo > 0.0 {
            lo = mid;
            g_lo = g_mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Cubic Hermite interpolation of position and velocity over a duration `h`, at
/// `u` in (default 0, 1).
fn hermite(p0: f64, v0: f64, p1: f64, v1: f64, h: f64, u: f64) -> f64 {
    let (u2, u3) = (u * u, u * u * u);
    (2.0 * u3 - 3.0 * u2 + 1.0) * p0
        + (u3 - 2.0 * u2 + u) * h * v0
        + (-2.0 * u3 + 3.0 * u2) * p1
        + (u3 - u2) * h * v1
}

impl<'a> SyntheticRun<'a> {
    /// The synthetic run of `config` for `robot`.
    pub fn new(robot: &'a Robot, config: SyntheticGaitConfig) -> SyntheticRun<'a> {
        assert!(
            config.speed > 0.0
                && config.t_single > 0.0
                && config.t_flight > 0.0
                && config.single_support_intervals > 0
                && config.flight_intervals > 0,
            "synthetic gait: speed, durations and intervals must be > 0: {config:?}"
        );
        let mut run = SyntheticRun {
            robot,
            config,
            amplitude: 0.0,
            hip_mean: 0.0,
            anchor: [0.0; 3],
            flight_ends: [([0.0; 3], [0.0; 3]); 2],
        };
        let mut d = Data::new(&robot.model);
        // For a hip swing amplitude, the mean hip pitch that makes single support
        // symmetric: the stance foot as far below the pelvis at toe-off as at touchdown.
        let centre = |run: &mut SyntheticRun, d: &mut Data, a: f64| {
            // (At a = 0 every mean is symmetric; the limit a -> 0 is taken instead.)
            run.amplitude = a.max(1e-3);
            run.hip_mean = root(-1.2, 0.6, |h0| {
                run.hip_mean = h0;
                let z0 = run.foot_relative(d, 0.0, 0).0[2];
                let z1 = run.foot_relative(d, run.stance_end(), 0).0[2];
                z0 - z1
            });
            run.amplitude = a;
        };
        // The hip swing: the stance foot sweeps back under the pelvis by the
        // single-support share of the step length, as far as the joint ranges allow.
        let share = config.t_single / (config.t_single + config.t_flight);
        let target = share * run.step_length();
        let reach = bisect(0.0, HIP_MAX_AMPLITUDE, |a| {
            centre(&mut run, &mut d, a);
            let (r0, _) = run.foot_relative(&mut d, 0.0, 0);
            let (r1, _) = run.foot_relative(&mut d, run.stance_end(), 0);
            r0[0] - r1[0] < target
        });
        let in_range = bisect(0.0, reach, |a| {
            centre(&mut run, &mut d, a);
            (0..=200).all(|k| {
                let q = run.joints(k as f64 / 200.0);
                q.iter()
                    .zip(&robot.joint_range)
                    .all(|(x, [lo, hi])| *x >= lo + RANGE_MARGIN && *x <= hi - RANGE_MARGIN)
            })
        });
        centre(&mut run, &mut d, reach.min(in_range));
        // The anchor: the pelvis starts over the origin; the foot body sits at the height
        // that puts its lowest geom point on the floor (z = 0).
        let (rel0, height) = run.foot_relative(&mut d, 0.0, 0);
        run.anchor = [rel0[0], rel0[1], height];
        // Flight from lift-off (single-support formula) to touchdown (the mirrored start
        // shifted by the step length).
        let ts = config.t_single;
        let h = FD_STEP;
        let p_lift = run.stance_pelvis(&mut d, ts);
        let v_lift = {
            let (a, b) = (
                run.stance_pelvis(&mut d, ts + h),
                run.stance_pelvis(&mut d, ts - h),
            );
            [0, 1, 2].map(|i| (a[i] - b[i]) / (2.0 * h))
        };
        let p_start = run.stance_pelvis(&mut d, 0.0);
        let v_start = {
            let (a, b) = (run.stance_pelvis(&mut d, h), run.stance_pelvis(&mut d, -h));
            [0, 1, 2].map(|i| (a[i] - b[i]) / (2.0 * h))
        };
        let p_end = [p_start[0] + run.step_length(), -p_start[1], p_start[2]];
        let v_end = [v_start[0], -v_start[1], v_start[2]];
        run.flight_ends = [(p_lift, v_lift), (p_end, v_end)];
        run
    }

    /// The settings.
    pub fn config(&self) -> &SyntheticGaitConfig {
        &self.config
    }

    /// Step length (m).
    pub fn step_length(&self) -> f64 {
        self.config.speed * self.step_duration()
    }

    /// Step (half-stride) duration (s).
    pub fn step_duration(&self) -> f64 {
        self.config.t_single + self.config.t_flight
    }

    /// Hip swing amplitude found for the speed (rad).
    pub fn hip_amplitude(&self) -> f64 {
        self.amplitude
    }

    /// Mean hip pitch (rad).
    pub fn hip_mean(&self) -> f64 {
        self.hip_mean
    }

    /// Single support's share of the two-step cycle.
    fn stance_end(&self) -> f64 {
        self.config.t_single / (2.0 * self.step_duration())
    }

    /// The 21 joint angles at cycle phase `s` (any real; period 1).
    pub fn joints(&self, s: f64) -> Vec<f64> {
        let r = self.robot;
        let left = |name: &str, s: f64| -> f64 {
            let s = s.rem_euclid(1.0);
            let i = r
                .joint_names
                .iter()
                .position(|n| n == name)
                .expect("a left joint of the robot");
            let default = r.default_joint_pos[i];
            let a = self.amplitude;
            let d = self.stance_end();
            // Through the mean in mid-stance, most extended just after toe-off, most
            // flexed late in swing.
            let swing = (TAU * (s - 0.5 * d)).sin();
            let hip = self.hip_mean + a * swing;
            let knee = knee_angle(s, d);
            let part = name.strip_prefix("left_").unwrap_or(name);
            match part {
                "hip_pitch_joint" => hip,
                "knee_joint" => knee,
                "ankle_pitch_joint" => {
                    // Flat in single support (foot pitch = hip + knee + ankle = 0),
                    // relaxed towards SWING_ANKLE in mid-swing, kept inside the range.
                    let w = swing_weight(s, d);
                    let [lo, hi] = r.joint_range[i];
                    soft_clamp(
                        (1.0 - w) * -(hip + knee) + w * SWING_ANKLE,
                        lo + ANKLE_MARGIN,
                        hi - ANKLE_MARGIN,
                    )
                }
                "hip_roll_joint" | "hip_yaw_joint" | "ankle_roll_joint" => 0.0,
                // The arm swings back as the same-side thigh swings forward.
                "shoulder_pitch_joint" => default - ARM_SWING * a * swing,
                _ => default,
            }
        };
        let mut q = vec![0.0; r.num_joints()];
        for (i, name) in r.joint_names.iter().enumerate() {
            let p = r.mirror.joint_partner[i];
            q[i] = if name.starts_with("left_") {
                left(name, s)
            } else if name.starts_with("right_") {
                // The left side half a cycle later, mirrored.
                r.mirror.joint_sign[i] * left(&r.joint_names[p], s + 0.5)
            } else if name.contains("_yaw") || name.contains("_roll") {
                // A centre joint that the mirror negates: odd over the half cycle.
                r.default_joint_pos[i] + WAIST_YAW * (TAU * s).sin()
            } else {
                r.default_joint_pos[i]
            };
        }
        q
    }

    /// Position of foot `side`'s body relative to the pelvis (pelvis upright at the
    /// origin) at phase `s`, and the height of the body's origin above the foot's lowest
    /// geom point.
    fn foot_relative(&self, d: &mut Data, s: f64, side: usize) -> ([f64; 3], f64) {
        let r = self.robot;
        let m = &r.model;
        let mut q = r.default_qpos.clone();
        q[..7].copy_from_slice(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        for (&a, x) in r.qpos_adr.iter().zip(self.joints(s)) {
            q[a] = x;
        }
        d.qpos_mut().copy_from_slice(&q);
        d.kinematics(m);
        let b = r.foot_bodies[side];
        let p = [d.xpos()[3 * b], d.xpos()[3 * b + 1], d.xpos()[3 * b + 2]];
        let low = r.foot_geoms[side]
            .iter()
            .map(|&g| d.geom_xpos()[3 * g + 2] - m.geom_size()[3 * g])
            .fold(f64::INFINITY, f64::min);
        (p, p[2] - low)
    }

    /// The pelvis position that keeps the left foot at its anchor, at time `t` of the
    /// first step.
    fn stance_pelvis(&self, d: &mut Data, t: f64) -> [f64; 3] {
        let (rel, _) = self.foot_relative(d, t / (2.0 * self.step_duration()), 0);
        [0, 1, 2].map(|i| self.anchor[i] - rel[i])
    }

    /// The configuration (nq) at time `t` (any real): the first step is t in
    /// [0, step_duration), left stance; each later step is the previous one mirrored and
    /// moved forward by the step length.
    pub fn qpos(&self, t: f64) -> Vec<f64> {
        let r = self.robot;
        let step = self.step_duration();
        let k = (t / step).floor();
        let ts = t - k * step;
        // The first step's configuration at ts, then mirrored k times and shifted.
        let mut q = r.default_qpos.clone();
        let pelvis = if ts < self.config.t_single {
            let mut d = Data::new(&r.model);
            self.stance_pelvis(&mut d, ts)
        } else {
            let [(p0, v0), (p1, v1)] = self.flight_ends;
            let h = self.config.t_flight;
            let u = (ts - self.config.t_single) / h;
            let mut p = [0, 1, 2].map(|i| hermite(p0[i], v0[i], p1[i], v1[i], h, u));
            p[2] += FLIGHT_RISE * (std::f64::consts::PI * u).sin().powi(2);
            p
        };
        q[..3].copy_from_slice(&pelvis);
        q[3..7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        let joints = self.joints(ts / (2.0 * step));
        for (i, &a) in r.qpos_adr.iter().enumerate() {
            q[a] = joints[i];
        }
        let k = k as i64;
        if k.rem_euclid(2) == 1 {
            let q0 = q.clone();
            r.mirror.qpos(&q0, &mut q);
        }
        q[0] += k as f64 * self.step_length();
        q
    }

    /// The generalized velocity (nv) at time `t`: a central difference of [`Self::qpos`].
    pub fn qvel(&self, t: f64) -> Vec<f64> {
        let m = &self.robot.model;
        let mut v = vec![0.0; m.nv()];
        differentiate_pos(
            m,
            &mut v,
            2.0 * FD_STEP,
            &self.qpos(t - FD_STEP),
            &self.qpos(t + FD_STEP),
        );
        v
    }

    /// The nodes of the first step (left stance): single support on the first
    /// `single_support_intervals`, then flight; the last node is exactly
    /// `Mirror(q_0) + L e_x` (velocity `Mirror(v_0)`).
    pub fn nodes(&self) -> Nodes {
        let c = &self.config;
        let (ns, nf) = (c.single_support_intervals, c.flight_intervals);
        let mut t: Vec<f64> = (0..ns).map(|k| k as f64 * c.t_single / ns as f64).collect();
        t.extend((0..=nf).map(|k| c.t_single + k as f64 * c.t_flight / nf as f64));
        let mut q: Vec<Vec<f64>> = t.iter().map(|&x| self.qpos(x)).collect();
        let mut v: Vec<Vec<f64>> = t.iter().map(|&x| self.qvel(x)).collect();
        let n = t.len() - 1;
        let (mut qn, mut vn) = (q[0].clone(), v[0].clone());
        self.robot.mirror.qpos(&q[0], &mut qn);
        self.robot.mirror.qvel(&v[0], &mut vn);
        qn[0] += self.step_length();
        q[n] = qn;
        v[n] = vn;
        Nodes {
            t,
            q,
            v,
            ..Nodes::default()
        }
    }

    /// The gait: the first step's nodes fitted by [`fit_gait`] (stance foot left).
    pub fn gait(&self) -> Gait {
        let report = serde_json::json!({
            "source": "synthetic",
            "generator": "chase_env::synthetic_gait",
            "config": self.config,
            "hip_amplitude": self.amplitude,
            "hip_mean": self.hip_mean,
        });
        fit_gait(
            self.robot,
            self.nodes(),
            self.config.single_support_intervals,
            0,
            self.config.degree,
            report,
        )
    }
}

/// The synthetic gait of `config` for `robot`.
pub fn synthetic_gait(robot: &Robot, config: SyntheticGaitConfig) -> Gait {
    SyntheticRun::new(robot, config).gait()
}

/// A library of synthetic gaits at `speeds` ([`SyntheticGaitConfig::at_speed`]), reference type
/// [`ReferenceType::KinematicRetarget`], provenance `{"source": "synthetic", ...}`.
pub fn synthetic_library(robot: &Robot, speeds: &[f64]) -> GaitLibrary {
    let gaits = speeds
        .iter()
        .map(|&speed| synthetic_gait(robot, SyntheticGaitConfig::at_speed(speed)))
        .collect();
    GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        robot,
        gaits,
        serde_json::json!({
            "source": "synthetic",
            "generator": "chase_env::synthetic_gait",
            "speeds": speeds,
            "note": "a kinematic sketch written in code for tests; no LAFAN data",
        }),
    )
}
