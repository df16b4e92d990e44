//! The library checker (`chase retarget check`): re-verifies a stored gait library from
//! its nodes alone: periodicity of the nodes (the last node is the mirrored first one,
//! moved one step forward, compared on the manifold), continuity of the outputs at the
//! domain boundaries, the Bezier curves against a fresh fit of every node (interior nodes
//! included, for every reference type) and the stored fit error, and, for optimized gaits,
//! every constraint of the optimization again ([`verify`]). A gait whose nodes have the
//! wrong shape is refused by name before anything indexes them.
use crate::library::{optimized_report, second_domain, verify, Violations};
use crate::stride::GaitKind;
use chase_env::bezier::Bezier;
use chase_env::gait::{fit_gait_with, Gait, GaitLibrary, SecondDomain, OUTPUT_FRAMES};
use chase_env::Robot;
use std::path::Path;

/// Largest accepted violation: periodicity, boundary jump, scaled equality and inequality.
pub const TOLERANCE: f64 = 1e-6;

/// Largest accepted difference between a stored curve and the fit of its nodes, at the
/// nodes and half-way between them, and between the stored and the recomputed fit error.
pub const CURVE_TOLERANCE: f64 = 1e-6;

/// Errors of [`check_library`].
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// A gait holds no nodes.
    #[error("gait without nodes")]
    NoNodes,
    /// A gait of the wrong shape ([`check_gait`] on its own; the library check names it).
    #[error("malformed gait: {0}")]
    Shape(String),
    /// A gait's nodes, domains or report have the wrong shape (named before use).
    #[error("{library}: gaits[{index}] ({speed:.2} m/s): {message}")]
    Malformed {
        /// Library file.
        library: String,
        /// Index of the gait.
        index: usize,
        /// The gait's speed (m/s).
        speed: f64,
        /// What is wrong.
        message: String,
    },
    /// A stored curve is not the fit of the stored nodes (a node or a coefficient changed).
    #[error("{library}: gaits[{index}] ({speed:.2} m/s): {curve} differs from the fit of the nodes by {difference:.2e} (tolerance {CURVE_TOLERANCE:.0e})")]
    Curves {
        /// Library file.
        library: String,
        /// Index of the gait.
        index: usize,
        /// The gait's speed (m/s).
        speed: f64,
        /// Which curve (domain, output, component).
        curve: String,
        /// Largest difference at the nodes and between them.
        difference: f64,
    },
    /// The stored fit error is not the error of the fit of the stored nodes.
    #[error("{library}: gaits[{index}] ({speed:.2} m/s): stored fit error {stored:?} (m, rad), but the nodes fit to {recomputed:?} (tolerance {CURVE_TOLERANCE:.0e})")]
    FitError {
        /// Library file.
        library: String,
        /// Index of the gait.
        index: usize,
        /// The gait's speed (m/s).
        speed: f64,
        /// What the library says.
        stored: (f64, f64),
        /// What the fit of its nodes gives.
        recomputed: (f64, f64),
    },
    /// The library's output frames are not the ones curves are fitted for.
    #[error("{library}: frames {frames:?} are not the output frames {OUTPUT_FRAMES:?}")]
    Frames {
        /// Library file.
        library: String,
        /// The library's frames.
        frames: Vec<String>,
    },
    /// An optimized gait violates a constraint of its optimization.
    #[error("{library}: the {speed:.2} m/s gait violates its constraints: {violations:?}")]
    Constraints {
        /// Library file.
        library: String,
        /// The gait's speed (m/s).
        speed: f64,
        /// What the independent check found.
        violations: Violations,
    },
    /// Periodicity or continuity is violated.
    #[error("{library}: periodicity or continuity violated by {worst:.2e}")]
    Periodicity {
        /// Library file.
        library: String,
        /// The largest periodicity error or boundary jump.
        worst: f64,
    },
}

/// What the check found on one gait.
#[derive(Debug, Clone)]
pub struct GaitCheck {
    /// Speed (m/s).
    pub speed: f64,
    /// Step length (m).
    pub step_length: f64,
    /// Step duration (s).
    pub step_duration: f64,
    /// Largest |difference| (on the manifold, one tangent vector) between the last node
    /// and the mirrored first node moved one step forward.
    pub periodicity: f64,
    /// Largest joint jump at a domain boundary (rad).
    pub boundary_jump: f64,
    /// Bezier fit error (m, rad).
    pub fit_error: (f64, f64),
    /// Optimized gaits: the constraints recomputed from the stored nodes.
    pub constraints: Option<Violations>,
    /// Largest difference between a stored curve and the fit of the nodes, and which
    /// curve it is.
    pub curves: (f64, String),
    /// The fit error of the nodes, recomputed (m, rad).
    pub refit_error: (f64, f64),
}

impl GaitCheck {
    /// Whether the recomputed constraints (if any) hold within [`TOLERANCE`].
    pub fn constraints_hold(&self) -> bool {
        self.constraints
            .as_ref()
            .is_none_or(|v| v.max_equality_scaled() <= TOLERANCE && v.max_inequality() <= TOLERANCE)
    }
}

/// Checks one gait of a library; `partners` is the library's
/// [`GaitLibrary::frame_partners`].
pub fn check_gait(robot: &Robot, gait: &Gait, partners: &[usize]) -> Result<GaitCheck, CheckError> {
    let g = gait;
    let (q0, qn) = (
        g.nodes.q.first().ok_or(CheckError::NoNodes)?,
        g.nodes.q.last().ok_or(CheckError::NoNodes)?,
    );
    let mut m = q0.clone();
    robot.mirror.qpos(q0, &mut m);
    m[0] += g.step_length;
    // On the manifold (a quaternion is compared as a rotation, not by its coordinates).
    let mut diff = vec![0.0; robot.model.nv()];
    mujoco_sys::differentiate_pos(&robot.model, &mut diff, 1.0, &m, qn);
    let periodicity = diff.iter().map(|a| a.abs()).fold(0.0, f64::max);
    check_shape(robot, g).map_err(CheckError::Shape)?;
    let (curves, refit_error) = curves_against_nodes(robot, g).map_err(CheckError::Shape)?;
    Ok(GaitCheck {
        speed: g.speed,
        step_length: g.step_length,
        step_duration: g.step_duration(),
        periodicity,
        boundary_jump: g.boundary_jump(&robot.mirror, partners),
        fit_error: g.fit_error,
        constraints: optimized_report(g).map(|rep| verify(robot, &g.nodes, &rep)),
        curves,
        refit_error,
    })
}

/// Checks the shapes every later step indexes: node counts and sizes, finite values,
/// increasing times, the domain boundary at a node, curve degrees, and for optimized gaits
/// the accelerations, torques, forces, impact and stance of the report.
pub fn check_shape(robot: &Robot, g: &Gait) -> Result<(), String> {
    let m = &robot.model;
    let (nq, nv, nj) = (m.nq(), m.nv(), robot.num_joints());
    let nodes = &g.nodes;
    let n = nodes.t.len();
    if n < 3 {
        return Err(format!("{n} nodes (need at least 3)"));
    }
    if nodes.q.len() != n || nodes.v.len() != n {
        return Err(format!(
            "{} times, {} configurations, {} velocities (must be equal)",
            n,
            nodes.q.len(),
            nodes.v.len()
        ));
    }
    let rows = |name: &str, rows: &[Vec<f64>], count: usize, size: usize| {
        if rows.len() < count {
            return Err(format!(
                "nodes.{name} has {} rows, need {count}",
                rows.len()
            ));
        }
        for (k, r) in rows.iter().enumerate() {
            if r.len() != size {
                return Err(format!(
                    "nodes.{name}[{k}] has {} of {size} entries",
                    r.len()
                ));
            }
            if let Some(i) = r.iter().position(|x| !x.is_finite()) {
                return Err(format!("nodes.{name}[{k}][{i}] is {}", r[i]));
            }
        }
        Ok(())
    };
    rows("q", &nodes.q, n, nq)?;
    rows("v", &nodes.v, n, nv)?;
    if nodes
        .t
        .windows(2)
        .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
        || !nodes.t.iter().all(|t| t.is_finite())
    {
        return Err("nodes.t is not finite and strictly increasing".into());
    }
    if g.stance > 1 {
        return Err(format!("stance {} (0 left, 1 right)", g.stance));
    }
    if !(g.speed.is_finite() && g.step_length.is_finite()) {
        return Err("speed and step_length must be finite".into());
    }
    if g.domains.len() != 2 {
        return Err(format!(
            "{} domains (single support, then flight or double support)",
            g.domains.len()
        ));
    }
    split_node(g)?;
    for (di, d) in g.domains.iter().enumerate() {
        for c in curves_of(d) {
            let deg = c.1.coeffs.len();
            if !(2..=16).contains(&deg) || c.1.coeffs.iter().any(|x| !x.is_finite()) {
                return Err(format!(
                    "domain {di} {}: {deg} coefficients (need 2 to 16, finite)",
                    c.0
                ));
            }
        }
    }
    if let Some(rep) = optimized_report(g) {
        let ns = rep.config.single_support_intervals;
        if rep.stance > 1 || ns + 1 >= n {
            return Err(format!(
                "report: stance {} and {ns} single-support intervals for {n} nodes",
                rep.stance
            ));
        }
        rows("a", &nodes.a, n - 1, nv)?;
        rows("u", &nodes.u, n - 1, nj)?;
        match rep.config.gait {
            GaitKind::Running => rows("forces", &nodes.forces, ns, 12)?,
            GaitKind::Walking => {
                // Both feet's corners on every interval; the stance foot's impulse too.
                rows("forces", &nodes.forces, n - 1, 24)?;
                if rep.impulse_stance.len() != 6 {
                    return Err(format!(
                        "report: impulse_stance has {} of 6 entries (walking)",
                        rep.impulse_stance.len()
                    ));
                }
            }
        }
        if rep.v_plus.len() != nv || rep.impulse.len() != 6 {
            return Err(format!(
                "report: v_plus has {} of {nv} entries, impulse {} of 6",
                rep.v_plus.len(),
                rep.impulse.len()
            ));
        }
    }
    Ok(())
}

/// The node where the first domain ends (flight begins).
fn split_node(g: &Gait) -> Result<usize, String> {
    let t = &g.nodes.t;
    let d0 = g.domains[0].duration;
    let split = t
        .iter()
        .position(|&x| (x - t[0] - d0).abs() <= 1e-9 * d0.abs().max(1.0))
        .ok_or_else(|| format!("the first domain ({d0} s) does not end at a node"))?;
    if split == 0 || split + 1 >= t.len() {
        return Err(format!(
            "the domains split the nodes at {split} of {}",
            t.len()
        ));
    }
    Ok(split)
}

/// Every curve of a domain with its name.
fn curves_of(d: &chase_env::gait::Domain) -> Vec<(String, &Bezier)> {
    let mut out: Vec<(String, &Bezier)> = vec![];
    for (j, c) in d.joints.iter().enumerate() {
        out.push((format!("joints[{j}]"), c));
    }
    for (j, c) in d.joint_vel.iter().enumerate() {
        out.push((format!("joint_vel[{j}]"), c));
    }
    for (f, fc) in d.frames.iter().enumerate() {
        for (name, cs) in [
            ("pos", &fc.pos),
            ("quat", &fc.quat),
            ("lin_vel", &fc.lin_vel),
            ("ang_vel", &fc.ang_vel),
        ] {
            for (i, c) in cs.iter().enumerate() {
                out.push((format!("frames[{f}].{name}[{i}]"), c));
            }
        }
    }
    out
}

/// The largest curve difference with the curve's name, and the recomputed fit error.
pub type CurveFindings = ((f64, String), (f64, f64));

/// Fits the gait's nodes again (same split, stance and degree) and compares every stored
/// curve with the fit at each node and half-way between nodes; returns the largest
/// difference with the curve's name, and the recomputed fit error. Needs [`check_shape`].
pub fn curves_against_nodes(robot: &Robot, g: &Gait) -> Result<CurveFindings, String> {
    let split = split_node(g)?;
    let degree = g
        .domains
        .iter()
        .flat_map(curves_of)
        .map(|c| c.1.degree())
        .max()
        .unwrap_or(1);
    // A walking gait's double support starts from the post-impact velocity of its report.
    let second = match optimized_report(g) {
        Some(rep) if g.is_walking() => second_domain(rep.config.gait, &rep.v_plus),
        None if g.is_walking() => return Err("a walking gait without its report".into()),
        _ => SecondDomain::flight(),
    };
    let refit = fit_gait_with(
        robot,
        g.nodes.clone(),
        split,
        g.stance,
        degree,
        serde_json::Value::Null,
        second,
    );
    let t = &g.nodes.t;
    let bounds = [(0, split), (split, t.len() - 1)];
    let mut worst = (0.0f64, String::new());
    for (di, ((stored, fresh), (a, b))) in
        g.domains.iter().zip(&refit.domains).zip(bounds).enumerate()
    {
        let (cs, cf) = (curves_of(stored), curves_of(fresh));
        if cs.len() != cf.len() {
            return Err(format!(
                "domain {di} has {} curves, the fit {}",
                cs.len(),
                cf.len()
            ));
        }
        let span = t[b] - t[a];
        let mut taus = vec![];
        for k in a..=b {
            taus.push((t[k] - t[a]) / span);
            if k < b {
                taus.push((0.5 * (t[k] + t[k + 1]) - t[a]) / span);
            }
        }
        for ((name, s), (_, f)) in cs.iter().zip(&cf) {
            let d = taus
                .iter()
                .map(|&tau| (s.eval(tau) - f.eval(tau)).abs())
                .fold(0.0, f64::max);
            if d > worst.0 || d.is_nan() {
                worst = (d, format!("domain {di} ({}) {name}", stored.name));
            }
        }
    }
    Ok((worst, refit.fit_error))
}

/// Checks every gait of `lib` (read from `path`, which names it in errors) in order;
/// `on_gait` sees each gait's findings before they are judged. Fails on the first
/// optimized gait whose constraints do not hold, else when the largest periodicity error or
/// boundary jump exceeds [`TOLERANCE`]; returns that largest error.
pub fn check_library(
    robot: &Robot,
    lib: &GaitLibrary,
    path: &Path,
    mut on_gait: impl FnMut(&GaitCheck),
) -> Result<f64, CheckError> {
    let library = path.display().to_string();
    if lib.frames != OUTPUT_FRAMES {
        return Err(CheckError::Frames {
            library,
            frames: lib.frames.clone(),
        });
    }
    let partners = lib.frame_partners();
    let mut worst = 0.0f64;
    for (index, g) in lib.gaits.iter().enumerate() {
        let malformed = |message: String| CheckError::Malformed {
            library: library.clone(),
            index,
            speed: g.speed,
            message,
        };
        check_shape(robot, g).map_err(malformed)?;
        let c = check_gait(robot, g, &partners)?;
        on_gait(&c);
        if c.curves.0.is_nan() || c.curves.0 > CURVE_TOLERANCE {
            return Err(CheckError::Curves {
                library,
                index,
                speed: g.speed,
                curve: c.curves.1,
                difference: c.curves.0,
            });
        }
        let (s, r) = (g.fit_error, c.refit_error);
        if !((s.0 - r.0).abs() <= CURVE_TOLERANCE && (s.1 - r.1).abs() <= CURVE_TOLERANCE) {
            return Err(CheckError::FitError {
                library,
                index,
                speed: g.speed,
                stored: s,
                recomputed: r,
            });
        }
        worst = worst.max(c.periodicity).max(c.boundary_jump);
        if !c.constraints_hold() {
            return Err(CheckError::Constraints {
                library: path.display().to_string(),
                speed: c.speed,
                violations: c.constraints.unwrap_or_default(),
            });
        }
    }
    if worst >= TOLERANCE {
        return Err(CheckError::Periodicity {
            library: path.display().to_string(),
            worst,
        });
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gait_check(constraints: Option<Violations>) -> GaitCheck {
        GaitCheck {
            speed: 3.0,
            step_length: 0.9,
            step_duration: 0.3,
            periodicity: 0.0,
            boundary_jump: 0.0,
            fit_error: (0.0, 0.0),
            constraints,
            curves: (0.0, String::new()),
            refit_error: (0.0, 0.0),
        }
    }

    #[test]
    fn constraints_are_judged_only_when_recomputed() {
        assert!(gait_check(None).constraints_hold());
        assert!(gait_check(Some(Violations::default())).constraints_hold());
        let torque = Violations {
            torque: 1e-3,
            ..Violations::default()
        };
        assert!(!gait_check(Some(torque)).constraints_hold());
        let dynamics = Violations {
            dynamics: 1e-4,
            ..Violations::default()
        };
        assert!(!gait_check(Some(dynamics)).constraints_hold());
    }
}
