//! The range of every number in a stack config ([`crate::runner::StackConfig`]), checked
//! before anything is allocated or run: each key has a closed or half-open interval of
//! values the stack handles (a sizing key such as `lidar.azimuths` or `detour.step` also
//! has a bound that keeps one frame's work finite and small), and the first value outside
//! its interval is refused by its dotted key. The intervals are wide: they exclude what
//! cannot work (a zero step, a negative noise, a weight of 0 that makes the MPC's QP
//! singular), not what is merely unusual.
use crate::runner::StackConfig;

/// One value's admissible interval; `open_lo` excludes the lower end.
struct Range {
    key: String,
    value: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
}

impl Range {
    fn check(&self) -> Result<(), (String, String)> {
        let v = self.value;
        let above = if self.open_lo {
            v > self.lo
        } else {
            v >= self.lo
        };
        if v.is_finite() && above && v <= self.hi {
            return Ok(());
        }
        let lo = if self.open_lo { "(" } else { "[" };
        Err((
            self.key.clone(),
            format!(
                "must be in {lo}{}, {}], got {}",
                self.lo,
                self.hi,
                chase_env::config::short_number(v)
            ),
        ))
    }
}

fn closed(key: &str, value: f64, lo: f64, hi: f64) -> Range {
    Range {
        key: key.to_string(),
        value,
        lo,
        hi,
        open_lo: false,
    }
}

fn above(key: &str, value: f64, lo: f64, hi: f64) -> Range {
    Range {
        open_lo: true,
        ..closed(key, value, lo, hi)
    }
}

/// Largest number of lidar rays a frame casts (`azimuths x elevations`).
pub const MAX_RAYS: usize = 100_000;
/// Largest number of detour candidates a side (`max_offset / step`).
pub const MAX_DETOUR_CANDIDATES: f64 = 1000.0;

/// The first value of `c` outside its range, as (dotted key, message).
pub fn check(c: &StackConfig) -> Result<(), (String, String)> {
    let (l, m, p, mpc, f, ctl, d) = (
        &c.lidar, &c.map, &c.poisson, &c.mpc, &c.filter, &c.control, &c.detour,
    );
    let mut ranges = vec![
        above("control_hz", c.control_hz, 0.0, 1000.0),
        closed("lidar.azimuths", l.azimuths as f64, 1.0, 4096.0),
        closed("lidar.elevations", l.elevations as f64, 1.0, 128.0),
        closed("lidar.elevation_deg[0]", l.elevation_deg[0], -90.0, 90.0),
        closed(
            "lidar.elevation_deg[1]",
            l.elevation_deg[1],
            l.elevation_deg[0],
            90.0,
        ),
        above("lidar.max_range", l.max_range, 0.0, 200.0),
        closed("lidar.noise_std", l.noise_std, 0.0, 1.0),
        above("lidar.rate_hz", l.rate_hz, 0.0, c.control_hz),
        closed("map.height_band[0]", m.height_band[0], -10.0, 10.0),
        closed("map.height_band[1]", m.height_band[1], -10.0, 10.0),
        closed(
            "map.blur_sigma_cells",
            m.blur_sigma_cells,
            0.0,
            crate::map::MAX_BLUR_SIGMA_CELLS,
        ),
        closed("map.seen_threshold", m.seen_threshold, 0.0, 1e3),
        above("map.beta_up", m.beta_up, 0.0, 1e3),
        above("map.beta_down", m.beta_down, 0.0, 1e3),
        above("poisson.footprint_length", p.footprint_length, 0.0, 5.0),
        above("poisson.footprint_width", p.footprint_width, 0.0, 5.0),
        closed("poisson.inflation", p.inflation, 1.0, 10.0),
        closed("poisson.max_sweeps", p.max_sweeps as f64, 1.0, 10_000.0),
        above("poisson.tolerance", p.tolerance, 0.0, 1.0),
        closed("poisson.gradient_cells", p.gradient_cells as f64, 1.0, 50.0),
        closed("mpc.steps", mpc.steps as f64, 1.0, 100.0),
        above("mpc.dt", mpc.dt, 0.0, 1.0),
        above("mpc.cbf_rate", mpc.cbf_rate, 0.0, 100.0),
        above("mpc.slack_penalty", mpc.slack_penalty, 0.0, 1e9),
        closed("mpc.sqp_iterations", mpc.sqp_iterations as f64, 1.0, 20.0),
        closed("mpc.response.lag_s", mpc.response.lag_s, 0.0, 10.0),
        closed("mpc.limits.vx[0]", mpc.limits.vx[0], -20.0, 20.0),
        closed("mpc.limits.vx[1]", mpc.limits.vx[1], mpc.limits.vx[0], 20.0),
        closed("mpc.limits.vy", mpc.limits.vy, 0.0, 10.0),
        closed("mpc.limits.wz", mpc.limits.wz, 0.0, 10.0),
        closed("mpc.limits.turn_accel", mpc.limits.turn_accel, 0.0, 50.0),
        above("filter.sigma", f.sigma, 0.0, 100.0),
        above("filter.rate", f.rate, 0.0, 100.0),
        closed("filter.lowpass_rad_s", f.lowpass_rad_s, 0.0, 1e3),
        closed("control.heading_gain", ctl.heading_gain, 0.0, 100.0),
        closed("control.lateral_gain", ctl.lateral_gain, 0.0, 100.0),
        above("control.odometry_hz", ctl.odometry_hz, 0.0, c.control_hz),
        closed("control.odometry_latency", ctl.odometry_latency, 0.0, 10.0),
        closed(
            "control.odometry_pos_noise",
            ctl.odometry_pos_noise,
            0.0,
            10.0,
        ),
        closed(
            "control.odometry_yaw_noise",
            ctl.odometry_yaw_noise,
            0.0,
            3.2,
        ),
        above("detour.lookahead", d.lookahead, 0.0, 100.0),
        closed("detour.max_offset", d.max_offset, 0.0, 50.0),
        closed("detour.hysteresis", d.hysteresis, 0.0, 100.0),
    ];
    if let Some(side) = d.side_hysteresis {
        ranges.push(closed("detour.side_hysteresis", side, 0.0, 100.0));
    }
    for (k, w) in mpc.weights.iter().enumerate() {
        ranges.push(above(&format!("mpc.weights[{k}]"), *w, 0.0, 1e6));
    }
    for (k, g) in mpc.response.gains.iter().enumerate() {
        ranges.push(above(&format!("mpc.response.gains[{k}]"), *g, 0.0, 10.0));
    }
    // A detour step small enough to need more than MAX_DETOUR_CANDIDATES candidates a side.
    ranges.push(above(
        "detour.step",
        d.step,
        d.max_offset / MAX_DETOUR_CANDIDATES,
        50.0,
    ));
    for r in &ranges {
        r.check()?;
    }
    let rays = l.azimuths * l.elevations;
    if rays > MAX_RAYS {
        return Err((
            "lidar.azimuths".into(),
            format!(
                "{} x {} elevations is {rays} rays a frame, at most {MAX_RAYS}",
                l.azimuths, l.elevations
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A change that spoils one value of a config.
    type Spoil = Box<dyn Fn(&mut StackConfig)>;

    #[test]
    fn the_defaults_pass_and_each_bad_value_is_refused_by_its_key() {
        let ok = StackConfig::default();
        assert_eq!(check(&ok), Ok(()));
        let cases: Vec<(&str, Spoil)> = vec![
            (
                "map.blur_sigma_cells",
                Box::new(|c| c.map.blur_sigma_cells = 1e308),
            ),
            ("detour.step", Box::new(|c| c.detour.step = 0.0)),
            (
                "detour.max_offset",
                Box::new(|c| c.detour.max_offset = 1e308),
            ),
            ("control_hz", Box::new(|c| c.control_hz = 1e308)),
            ("lidar.azimuths", Box::new(|c| c.lidar.azimuths = 100_000)),
            ("mpc.weights[0]", Box::new(|c| c.mpc.weights[0] = 0.0)),
            (
                "mpc.response.gains[1]",
                Box::new(|c| c.mpc.response.gains[1] = 1e308),
            ),
            ("filter.sigma", Box::new(|c| c.filter.sigma = -1.0)),
            ("filter.rate", Box::new(|c| c.filter.rate = 1e308)),
            (
                "control.odometry_yaw_noise",
                Box::new(|c| c.control.odometry_yaw_noise = 1e308),
            ),
            ("lidar.noise_std", Box::new(|c| c.lidar.noise_std = -1.0)),
            (
                "lidar.elevation_deg[1]",
                Box::new(|c| c.lidar.elevation_deg[1] = 1e308),
            ),
            (
                "map.seen_threshold",
                Box::new(|c| c.map.seen_threshold = -1.0),
            ),
            (
                "poisson.tolerance",
                Box::new(|c| c.poisson.tolerance = -1.0),
            ),
            ("poisson.max_sweeps", Box::new(|c| c.poisson.max_sweeps = 0)),
            (
                "control.odometry_latency",
                Box::new(|c| c.control.odometry_latency = -1.0),
            ),
            (
                "control.heading_gain",
                Box::new(|c| c.control.heading_gain = -1.0),
            ),
            ("mpc.dt", Box::new(|c| c.mpc.dt = 0.0)),
            ("lidar.rate_hz", Box::new(|c| c.lidar.rate_hz = 0.0)),
            ("lidar.max_range", Box::new(|c| c.lidar.max_range = 0.0)),
            ("lidar.elevations", Box::new(|c| c.lidar.elevations = 0)),
            (
                "lidar.azimuths",
                Box::new(|c| {
                    c.lidar.azimuths = 1000;
                    c.lidar.elevations = 128;
                }),
            ),
        ];
        for (key, spoil) in cases {
            let mut c = ok.clone();
            spoil(&mut c);
            let (got, message) = check(&c).unwrap_err();
            assert_eq!(got, key, "{message}");
            assert!(!message.contains("00000000"), "{message}");
        }
    }
}
