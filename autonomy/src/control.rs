//! The layered command: forward speed feed-forward, heading P control to the path's
//! heading, and P control of the lateral offset from the path, on odometry sampled at
//! 10 Hz with noise and latency (the paper's outdoor runs used lidar odometry).
use crate::geometry::{wrap_angle, BodyCommand, Pose2};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// A polyline path.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Path {
    /// Waypoints (x, y).
    pub points: Vec<[f64; 2]>,
}

/// Where a pose is relative to the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathFrame {
    /// Heading of the closest segment.
    pub heading: f64,
    /// Signed lateral offset (left of the path positive, m).
    pub lateral: f64,
    /// Distance along the path (m).
    pub along: f64,
    /// Total length (m).
    pub length: f64,
}

impl Path {
    /// A straight path from (0, 0) along +x.
    pub fn straight(length: f64) -> Path {
        Path {
            points: vec![[0.0, 0.0], [length, 0.0]],
        }
    }

    /// Projects (x, y) onto the closest segment.
    pub fn locate(&self, x: f64, y: f64) -> PathFrame {
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
        let mut s0 = 0.0;
        for w in self.points.windows(2) {
            let (ax, ay, bx, by) = (w[0][0], w[0][1], w[1][0], w[1][1]);
            let (dx, dy) = (bx - ax, by - ay);
            let len = (dx * dx + dy * dy).sqrt().max(1e-12);
            let t = (((x - ax) * dx + (y - ay) * dy) / (len * len)).clamp(0.0, 1.0);
            let (px, py) = (ax + t * dx, ay + t * dy);
            let d = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
            if d < best.0 - 1e-12 {
                let lateral = (dx * (y - ay) - dy * (x - ax)) / len;
                best = (d, dy.atan2(dx), lateral, s0 + t * len);
            }
            s0 += len;
        }
        PathFrame {
            heading: best.1,
            lateral: best.2,
            along: best.3,
            length: s0,
        }
    }
}

/// Gains and odometry model of the layered controller.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LayeredConfig {
    /// Heading gain (1/s).
    pub heading_gain: f64,
    /// Lateral-offset gain (1/s).
    pub lateral_gain: f64,
    /// Pure-pursuit look-ahead (m); 0 keeps the heading on the path and corrects the
    /// offset by lateral velocity. With `L > 0` the robot heads for the point `L` ahead on
    /// the offset line, `psi_d = psi_path + atan2(-(e - offset), L)`, and moves along its
    /// heading at the commanded speed (`vx = speed cos(psi_d - psi)`, `vy = speed
    /// sin(psi_d - psi)`, `wz = k_psi (psi_d - psi)`; `lateral_gain` unused): a robot that
    /// follows lateral commands poorly turns where a single integrator would sidestep.
    pub pursuit_lookahead: f64,
    /// Odometry rate (Hz).
    pub odometry_hz: f64,
    /// Odometry latency (s).
    pub odometry_latency: f64,
    /// Odometry position noise (m, std).
    pub odometry_pos_noise: f64,
    /// Odometry heading noise (rad, std).
    pub odometry_yaw_noise: f64,
    /// For a robot driven by a policy set (the G1 with `--policy`): how long the forward
    /// command must stay below the set's switch down before the set hands the robot to
    /// its slower policy (s; it sets the set's `switch.down_hold_s`). This stack brakes
    /// for a wall and accelerates again within a second or two, and a handover to walking
    /// inside such a brake hands the robot back to running moments later. None: the
    /// set's own hold (default); the stand-in ignores it.
    #[serde(default)]
    pub gait_switch_hold_s: Option<f64>,
    /// The forward speed's cap on the final approach ([`GoalApproach`]); None: the
    /// course speed to the goal (default).
    #[serde(default)]
    pub goal_approach: Option<GoalApproach>,
}

/// The forward speed's cap on the final approach to the goal region: the smaller of a
/// braking profile and the speed at which the arc to the goal lies inside the turning
/// envelope.
///
/// - Braking: `v_brake(d) = sqrt(v_arrive^2 + 2 a d)`, with `d` the odometry's distance to
///   the goal, so that a robot braking at `a` from the course speed reaches the goal at
///   `v_arrive`.
/// - Turning: the circle tangent to the heading through the goal has radius
///   `R = d / (2 |sin e|)` (`e` the bearing error; `R = d / 2` once the goal is abeam or
///   behind). Running it at `v` takes the yaw rate `v / R`; within a share `s` of the
///   limits (`|wz| <= wz_max`, `|wz| v <= a_turn`, [`VelocityLimits`]) the speed is at most
///   `v_arc = min(s wz_max R, sqrt(s a_turn R))`.
///
/// A robot that turns late (the G1's yaw answer lags its command by about 0.5 s, and at
/// 3 m/s it turns at most about 1.5 m/s^2) otherwise passes beside the goal region and
/// has to come back round to it.
///
/// [`VelocityLimits`]: crate::geometry::VelocityLimits
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GoalApproach {
    /// Speed at the goal, `v_arrive` (m/s, > 0).
    pub arrival_speed: f64,
    /// Braking rate of the profile, `a` (m/s^2, > 0).
    pub decel: f64,
    /// Share `s` of the turning limits the arc to the goal may use (in (0, 1]; 0: no
    /// turning cap).
    pub turn_share: f64,
}

impl GoalApproach {
    /// `min(speed, v_brake(d), v_arc(d, e))` at distance `distance` (m) from the goal and
    /// bearing error `bearing_error` (rad), within `limits`.
    pub fn cap(
        &self,
        speed: f64,
        distance: f64,
        bearing_error: f64,
        limits: &crate::geometry::VelocityLimits,
    ) -> f64 {
        let d = distance.max(0.0);
        let brake = (self.arrival_speed.powi(2) + 2.0 * self.decel * d).sqrt();
        let mut v = speed.min(brake);
        if self.turn_share > 0.0 {
            let sin = if bearing_error.abs() >= std::f64::consts::FRAC_PI_2 {
                1.0
            } else {
                bearing_error.sin().abs()
            };
            if sin > 0.0 {
                let r = d / (2.0 * sin);
                v = v.min(self.turn_share * limits.wz * r);
                if limits.turn_accel > 0.0 {
                    v = v.min((self.turn_share * limits.turn_accel * r).sqrt());
                }
            }
        }
        v
    }

    /// Refuses a profile that would stop the robot short of the goal or never brake.
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [("arrival_speed", self.arrival_speed), ("decel", self.decel)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        if !(self.turn_share >= 0.0 && self.turn_share <= 1.0) {
            return Err(format!(
                "turn_share must be in [0, 1] (0: off), got {}",
                self.turn_share
            ));
        }
        Ok(())
    }
}

impl Default for LayeredConfig {
    fn default() -> Self {
        LayeredConfig {
            heading_gain: 1.5,
            lateral_gain: 1.0,
            pursuit_lookahead: 0.0,
            odometry_hz: 10.0,
            odometry_latency: 0.05,
            odometry_pos_noise: 0.02,
            odometry_yaw_noise: 0.01,
            gait_switch_hold_s: None,
            goal_approach: None,
        }
    }
}

/// The controller with its odometry buffer.
#[derive(Debug, Clone)]
pub struct LayeredController {
    /// Settings.
    pub config: LayeredConfig,
    /// The path to follow.
    pub path: Path,
    pending: VecDeque<(f64, Pose2)>,
    odometry: Option<Pose2>,
    next_sample: f64,
}

fn gauss(rng: &mut impl Rng, std: f64) -> f64 {
    if std == 0.0 {
        return 0.0;
    }
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    std * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl LayeredController {
    /// A controller for `path`.
    pub fn new(config: LayeredConfig, path: Path) -> LayeredController {
        LayeredController {
            config,
            path,
            pending: VecDeque::new(),
            odometry: None,
            next_sample: 0.0,
        }
    }

    /// Feeds the true pose at time `t`; odometry samples it at its rate, adds noise, and
    /// releases it after the latency.
    pub fn observe(&mut self, t: f64, truth: Pose2, rng: &mut impl Rng) {
        if t + 1e-9 >= self.next_sample {
            let noisy = Pose2 {
                x: truth.x + gauss(rng, self.config.odometry_pos_noise),
                y: truth.y + gauss(rng, self.config.odometry_pos_noise),
                yaw: truth.yaw + gauss(rng, self.config.odometry_yaw_noise),
            };
            self.pending
                .push_back((t + self.config.odometry_latency, noisy));
            self.next_sample += 1.0 / self.config.odometry_hz;
        }
        while let Some(&(ready, pose)) = self.pending.front() {
            if ready > t + 1e-9 {
                break;
            }
            self.odometry = Some(pose);
            self.pending.pop_front();
        }
    }

    /// The latest released odometry pose.
    pub fn odometry(&self) -> Option<Pose2> {
        self.odometry
    }

    /// The nominal body-frame command at speed `speed` from the latest odometry, holding
    /// the lateral offset `offset` from the path.
    pub fn command(&self, speed: f64, offset: f64) -> BodyCommand {
        let Some(p) = self.odometry else {
            return BodyCommand::default();
        };
        let f = self.path.locate(p.x, p.y);
        let lookahead = self.config.pursuit_lookahead;
        if lookahead > 0.0 {
            let rel = wrap_angle(f.heading + (-(f.lateral - offset)).atan2(lookahead) - p.yaw);
            return BodyCommand {
                vx: speed * rel.cos(),
                vy: speed * rel.sin(),
                wz: self.config.heading_gain * rel,
            };
        }
        let wz = self.config.heading_gain * wrap_angle(f.heading - p.yaw);
        // Lateral correction is along the path normal; express it in the body frame.
        let v_norm = -self.config.lateral_gain * (f.lateral - offset);
        let rel = wrap_angle(f.heading - p.yaw);
        BodyCommand {
            vx: speed * rel.cos() - v_norm * rel.sin(),
            vy: speed * rel.sin() + v_norm * rel.cos(),
            wz,
        }
    }
}

/// A local detour on the safety function: when the path ahead is blocked, pick the
/// lateral offset whose straight line ahead keeps the largest h. This is the layer a
/// global planner would own; it lets "straight ahead" commands get around walls that a
/// CBF alone can only stop in front of.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetourConfig {
    /// Use detours.
    pub enabled: bool,
    /// Look-ahead distance (m).
    pub lookahead: f64,
    /// Largest lateral offset from the path considered (m).
    pub max_offset: f64,
    /// Spacing of the candidate offsets (m).
    pub step: f64,
    /// Keep the current target while its score is at least this share of the best.
    pub hysteresis: f64,
    /// Keep the current target while its score is at least this share of the best, when
    /// the best lies on the other side of the path: a smaller share than `hysteresis`
    /// commits the robot to the side it chose. A flip of side reverses the lateral
    /// command at once (from +2 m to -2 m of offset the layered command saturates both
    /// ways), and the G1's stack flipped and flipped back within half a second beside a
    /// post as the map filled in, steering the robot into the post it was passing
    /// (`chase course run --policy checkpoints/headline --speed 2.0 --seed 17`). None (the
    /// default): `hysteresis` for either side.
    #[serde(default)]
    pub side_hysteresis: Option<f64>,
    /// Look-ahead time (s): at a nominal speed `v` the look-ahead distance is
    /// `max(lookahead, lookahead_s v)`, so that a faster robot starts its detour as many
    /// seconds ahead (0 = the fixed distance; default 0). The map must see that far.
    #[serde(default)]
    pub lookahead_s: f64,
    /// The final approach (the last `2 lookahead` m of the path, where the robot heads for
    /// the goal itself instead of the detour's line) takes over only while the straight
    /// line from the robot to the goal is clear: h along it, as far as the map reaches,
    /// stays above this value. Until then the detour keeps steering, so that an obstacle
    /// between the robot and the goal is passed on the detour's side rather than met head
    /// on and left to the safety layer. 0: the final approach takes over at once (the
    /// behaviour before; default).
    #[serde(default)]
    pub goal_line_h: f64,
}

impl Default for DetourConfig {
    fn default() -> Self {
        DetourConfig {
            enabled: true,
            lookahead: 2.5,
            max_offset: 2.0,
            step: 0.1,
            hysteresis: 0.8,
            side_hysteresis: None,
            lookahead_s: 0.0,
            goal_line_h: 0.0,
        }
    }
}

/// Chooses a lateral offset of the path from h.
#[derive(Debug, Clone)]
pub struct Detour {
    /// Settings.
    pub config: DetourConfig,
    /// Current lateral target relative to the path (m).
    pub offset: f64,
    /// Look-ahead distance in use (m).
    pub distance: f64,
}

impl Detour {
    /// No offset yet, looking the fixed distance ahead.
    pub fn new(config: DetourConfig) -> Detour {
        Detour::for_speed(config, 0.0)
    }

    /// No offset yet, looking `max(lookahead, lookahead_s speed)` ahead.
    pub fn for_speed(config: DetourConfig, speed: f64) -> Detour {
        let distance = config.lookahead.max(config.lookahead_s * speed);
        Detour {
            config,
            offset: 0.0,
            distance,
        }
    }

    /// Updates the offset from the pose relative to the path and h (a function of the
    /// along/lateral path coordinates); returns it.
    pub fn update(&mut self, along: f64, lateral: f64, h: impl Fn(f64, f64) -> f64) -> f64 {
        if !self.config.enabled {
            return 0.0;
        }
        let (c, distance) = (&self.config, self.distance);
        let score = |target: f64| {
            let mut m = f64::INFINITY;
            for k in 1..=10 {
                let s = k as f64 / 10.0;
                let lat = lateral + (target - lateral) * (s / 0.4).min(1.0);
                m = m.min(h(along + s * distance, lat));
            }
            m
        };
        let n = (c.max_offset / c.step).round() as i64;
        let mut best = (f64::NEG_INFINITY, 0.0);
        for k in -n..=n {
            let t = k as f64 * c.step;
            let s = score(t) - 1e-3 * t.abs();
            if s > best.0 {
                best = (s, t);
            }
        }
        let keep_path = score(0.0);
        let keep_current = score(self.offset);
        let keep_share = match c.side_hysteresis {
            Some(side) if self.offset * best.1 < 0.0 => side,
            _ => c.hysteresis,
        };
        self.offset = if keep_path >= c.hysteresis * best.0 && keep_path > 0.2 {
            0.0
        } else if keep_current >= keep_share * best.0 && keep_current > 0.0 {
            self.offset
        } else {
            best.1
        };
        self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The goal approach's cap: the braking profile straight ahead, the arc's speed off
    /// it (the arc at the capped speed asks at most the share of the turning envelope),
    /// the tightest arc once the goal is abeam or behind, and the course speed far out.
    #[test]
    fn the_goal_approach_caps_by_braking_and_by_the_arc_to_the_goal() {
        let limits = crate::geometry::VelocityLimits {
            vx: [0.0, 3.5],
            vy: 0.75,
            wz: 0.75,
            turn_accel: 1.5,
        };
        let g = GoalApproach {
            arrival_speed: 1.5,
            decel: 1.0,
            turn_share: 0.7,
        };
        assert!((g.cap(3.0, 2.0, 0.0, &limits) - 2.5).abs() < 1e-12);
        assert_eq!(g.cap(3.0, 30.0, 0.0, &limits), 3.0);
        assert!((g.cap(3.0, 0.0, 0.0, &limits) - 1.5).abs() < 1e-12);
        for (d, e) in [(2.0, 0.5), (6.0, 0.3), (6.0, -0.1), (1.0, 2.5), (3.0, -1.7)] {
            let v = g.cap(3.0, d, e, &limits);
            let sin = if f64::abs(e) >= std::f64::consts::FRAC_PI_2 {
                1.0
            } else {
                f64::abs(f64::sin(e))
            };
            let r = d / (2.0 * sin);
            assert!(v / r <= 0.7 * limits.wz_max(v) + 1e-9, "d {d} e {e}: v {v}");
            assert!(v <= g.cap(3.0, d, 0.0, &limits));
        }
        // 2 m off at 0.5 rad: R = 2.086 m, the yaw-rate limit binds (0.7 * 0.75 * R).
        let v = g.cap(3.0, 2.0, 0.5, &limits);
        assert!((v - 0.7 * 0.75 * 1.0 / f64::sin(0.5)).abs() < 1e-9, "{v}");
        // Behind: R = d / 2 whatever the error.
        assert_eq!(
            g.cap(3.0, 1.0, 2.0, &limits),
            g.cap(3.0, 1.0, -3.0, &limits)
        );
        let off = GoalApproach {
            turn_share: 0.0,
            ..g
        };
        assert_eq!(
            off.cap(3.0, 2.0, 1.0, &limits),
            off.cap(3.0, 2.0, 0.0, &limits)
        );
        for bad in [
            GoalApproach {
                arrival_speed: 0.0,
                ..g
            },
            GoalApproach {
                decel: f64::NAN,
                ..g
            },
            GoalApproach {
                turn_share: 1.5,
                ..g
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
        assert!(g.check().is_ok());
    }

    /// A noise-free controller on the straight path whose odometry reads `pose`.
    fn at(pose: Pose2, pursuit: f64) -> LayeredController {
        let config = LayeredConfig {
            pursuit_lookahead: pursuit,
            odometry_pos_noise: 0.0,
            odometry_yaw_noise: 0.0,
            odometry_latency: 0.0,
            ..LayeredConfig::default()
        };
        let mut c = LayeredController::new(config, Path::straight(20.0));
        c.observe(0.0, pose, &mut rand_pcg::Pcg64Mcg::seed_from_u64(0));
        c
    }

    #[test]
    fn the_detour_looks_as_many_seconds_ahead_at_any_speed() {
        let c = DetourConfig {
            lookahead: 4.0,
            lookahead_s: 2.0,
            ..DetourConfig::default()
        };
        assert_eq!(Detour::for_speed(c.clone(), 1.0).distance, 4.0);
        assert_eq!(Detour::for_speed(c.clone(), 3.0).distance, 6.0);
        assert_eq!(Detour::new(c.clone()).distance, 4.0);
        // A wall 5 m ahead across the path, open 1 m to the left: seen at 3 m/s
        // (6 m ahead), not at 1 m/s (4 m).
        let h = |along: f64, lat: f64| {
            if along > 5.0 && lat < 0.8 {
                -1.0
            } else {
                1.0
            }
        };
        let mut fast = Detour::for_speed(c.clone(), 3.0);
        assert!(fast.update(0.0, 0.0, h) >= 0.8);
        let mut slow = Detour::new(c);
        assert_eq!(slow.update(0.0, 0.0, h), 0.0);
    }

    #[test]
    fn the_side_hysteresis_keeps_a_detour_on_the_side_it_chose() {
        // An obstacle 2 m ahead on the path; its right side is clearer (h 1.0) than its
        // left (0.6), and the detour already passes it on the left (+1 m).
        let h = |along: f64, lat: f64| {
            if lat.abs() < 0.5 && along > 2.0 {
                -1.0
            } else if lat >= 0.0 {
                0.6
            } else {
                1.0
            }
        };
        let c = DetourConfig {
            lookahead: 4.0,
            ..DetourConfig::default()
        };
        let mut both = Detour::new(c.clone());
        both.offset = 1.0;
        // 0.6 is under 0.8 of the right side's 1.0: without a side hysteresis it flips.
        assert!(both.update(0.0, 0.0, h) < 0.0);
        let mut committed = Detour::new(DetourConfig {
            side_hysteresis: Some(0.5),
            ..c
        });
        committed.offset = 1.0;
        assert_eq!(committed.update(0.0, 0.0, h), 1.0);
        // A side that closes is left all the same.
        let closed = |along: f64, lat: f64| if lat >= 0.0 { -0.2 } else { h(along, lat) };
        assert!(committed.update(0.0, 0.0, closed) < 0.0);
    }

    #[test]
    fn pursuit_turns_toward_the_offset_line_where_lateral_control_sidesteps() {
        // 1 m left of the path, heading along it, at 2 m/s.
        let pose = Pose2 {
            x: 3.0,
            y: 1.0,
            yaw: 0.0,
        };
        let lateral = at(pose, 0.0).command(2.0, 0.0);
        assert!(lateral.wz.abs() < 1e-12 && lateral.vy < -0.5, "{lateral:?}");
        let pursuit = at(pose, 2.0).command(2.0, 0.0);
        let rel = (-1.0f64).atan2(2.0);
        assert!((pursuit.wz - 1.5 * rel).abs() < 1e-9, "{pursuit:?}");
        assert!((pursuit.vx - 2.0 * rel.cos()).abs() < 1e-9);
        assert!((pursuit.vx.hypot(pursuit.vy) - 2.0).abs() < 1e-9);
        // On the offset line and along it: straight ahead.
        let on_line = at(pose, 2.0).command(2.0, 1.0);
        assert!(on_line.wz.abs() < 1e-12 && (on_line.vx - 2.0).abs() < 1e-12);
    }
}
