//! The library checker (`chase retarget check`): re-verifies a stored gait library from
//! its nodes alone: periodicity of the nodes (the last node is the mirrored first one,
//! moved one step forward, compared on the manifold), continuity of the outputs at the
//! domain boundaries and, for optimized gaits, every constraint of the optimization again
//! ([`verify`]).
use crate::library::{optimized_report, verify, Violations};
use chase_env::gait::{Gait, GaitLibrary};
use chase_env::Robot;
use std::path::Path;

/// Largest accepted violation: periodicity, boundary jump, scaled equality and inequality.
pub const TOLERANCE: f64 = 1e-6;

/// Errors of [`check_library`].
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// A gait holds no nodes.
    #[error("gait without nodes")]
    NoNodes,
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
    Ok(GaitCheck {
        speed: g.speed,
        step_length: g.step_length,
        step_duration: g.step_duration(),
        periodicity,
        boundary_jump: g.boundary_jump(&robot.mirror, partners),
        fit_error: g.fit_error,
        constraints: optimized_report(g).map(|rep| verify(robot, &g.nodes, &rep)),
    })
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
    let partners = lib.frame_partners();
    let mut worst = 0.0f64;
    for g in &lib.gaits {
        let c = check_gait(robot, g, &partners)?;
        on_gait(&c);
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
