//! Domain randomization: per-environment model parameters drawn at
//! reset, and velocity pushes during the episode.
//!
//! Parameters are always written from the nominal model, so repeated draws never compound.
use crate::config::{parse_toml, ConfigError};
use crate::robot::Robot;
use mujoco_sys::Model;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Ranges of the randomized quantities. `[lo, hi]` draws uniformly; `[1, 1]` (scales) or
/// `[0, 0]` (additions) switches a term off.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DomainRandomization {
    /// Sliding friction of the foot geoms (they win contact priority over the floor).
    pub foot_friction: [f64; 2],
    /// Multiplier of the torso mass.
    pub torso_mass_scale: [f64; 2],
    /// Torso centre-of-mass offset, uniform in +-this along x and y (m).
    pub torso_com_offset_xy: f64,
    /// Torso centre-of-mass offset, uniform in +-this along z (m).
    pub torso_com_offset_z: f64,
    /// Joint dry friction added to every actuated joint (N m). Each joint adds one
    /// constraint row per step: measure before widening (see `chase bench sim`).
    pub joint_frictionloss: [f64; 2],
    /// Joint viscous damping added to every actuated joint (N m s / rad).
    pub joint_damping: [f64; 2],
    /// Multiplier of each joint's armature.
    pub armature_scale: [f64; 2],
    /// Multiplier of each joint's PD stiffness.
    pub kp_scale: [f64; 2],
    /// Multiplier of each joint's PD damping.
    pub kd_scale: [f64; 2],
    /// Velocity pushes.
    pub push: PushConfig,
}

/// Pushes: every `interval` seconds (drawn uniformly), add a uniform random planar
/// velocity in +-`max_velocity` to the base.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PushConfig {
    /// Whether pushes happen.
    pub enabled: bool,
    /// Time between pushes (s).
    pub interval: [f64; 2],
    /// Largest added velocity along x and y (m/s).
    pub max_velocity: f64,
}

/// One draw of the randomized parameters for one environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomizationSample {
    /// Foot sliding friction.
    pub foot_friction: f64,
    /// Torso mass multiplier.
    pub torso_mass_scale: f64,
    /// Torso com offset (m).
    pub torso_com_offset: [f64; 3],
    /// Added friction loss per actuated joint.
    pub joint_frictionloss: Vec<f64>,
    /// Added damping per actuated joint.
    pub joint_damping: Vec<f64>,
    /// Armature multiplier per actuated joint.
    pub armature_scale: Vec<f64>,
    /// Kp multiplier per actuated joint.
    pub kp_scale: Vec<f64>,
    /// Kd multiplier per actuated joint.
    pub kd_scale: Vec<f64>,
}

fn uniform(rng: &mut impl Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

impl Default for DomainRandomization {
    /// The authors' ranges (joint friction off until its cost is accepted).
    fn default() -> Self {
        DomainRandomization {
            foot_friction: [0.3, 1.6],
            torso_mass_scale: [0.85, 1.15],
            torso_com_offset_xy: 0.05,
            torso_com_offset_z: 0.01,
            joint_frictionloss: [0.0, 0.0],
            joint_damping: [0.0, 0.0],
            armature_scale: [0.95, 1.05],
            kp_scale: [0.9, 1.1],
            kd_scale: [0.9, 1.1],
            push: PushConfig {
                enabled: true,
                interval: [10.0, 15.0],
                max_velocity: 0.75,
            },
        }
    }
}

impl DomainRandomization {
    /// Reads and validates a randomization config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let dr: Self = parse_toml(&text, path)?;
        dr.validate(path)?;
        Ok(dr)
    }

    /// Checks that every range is ordered and physical; the error names the key.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: key.into(),
            message,
        };
        let ranges = [
            ("foot_friction", self.foot_friction, 0.0),
            ("torso_mass_scale", self.torso_mass_scale, 0.0),
            ("joint_frictionloss", self.joint_frictionloss, 0.0),
            ("joint_damping", self.joint_damping, 0.0),
            ("armature_scale", self.armature_scale, 0.0),
            ("kp_scale", self.kp_scale, 0.0),
            ("kd_scale", self.kd_scale, 0.0),
            ("push.interval", self.push.interval, 0.0),
        ];
        for (key, r, min) in ranges {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] && r[0] >= min) {
                return Err(bad(
                    key,
                    format!("need {min} <= lo <= hi, got [{}, {}]", r[0], r[1]),
                ));
            }
        }
        for s in [
            "foot_friction",
            "torso_mass_scale",
            "armature_scale",
            "kp_scale",
            "kd_scale",
        ] {
            let r = ranges.iter().find(|x| x.0 == s).unwrap().1;
            if r[0] <= 0.0 {
                return Err(bad(
                    s,
                    format!("must stay positive, got lower bound {}", r[0]),
                ));
            }
        }
        if self.push.enabled && self.push.interval[0] <= 0.0 {
            return Err(bad("push.interval", "must be positive".into()));
        }
        for (key, v) in [
            ("torso_com_offset_xy", self.torso_com_offset_xy),
            ("torso_com_offset_z", self.torso_com_offset_z),
            ("push.max_velocity", self.push.max_velocity),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, format!("must be >= 0, got {v}")));
            }
        }
        Ok(())
    }

    /// Draws one sample for a robot with `n` actuated joints.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> RandomizationSample {
        let xy = self.torso_com_offset_xy;
        let z = self.torso_com_offset_z;
        RandomizationSample {
            foot_friction: uniform(rng, self.foot_friction),
            torso_mass_scale: uniform(rng, self.torso_mass_scale),
            torso_com_offset: [
                uniform(rng, [-xy, xy]),
                uniform(rng, [-xy, xy]),
                uniform(rng, [-z, z]),
            ],
            joint_frictionloss: (0..n)
                .map(|_| uniform(rng, self.joint_frictionloss))
                .collect(),
            joint_damping: (0..n).map(|_| uniform(rng, self.joint_damping)).collect(),
            armature_scale: (0..n).map(|_| uniform(rng, self.armature_scale)).collect(),
            kp_scale: (0..n).map(|_| uniform(rng, self.kp_scale)).collect(),
            kd_scale: (0..n).map(|_| uniform(rng, self.kd_scale)).collect(),
        }
    }

    /// Draws the time until the next push (s).
    pub fn next_push_interval(&self, rng: &mut impl Rng) -> f64 {
        uniform(rng, self.push.interval)
    }
}

impl RandomizationSample {
    /// Writes this sample into `model`, starting from the nominal values of `robot.model`.
    pub fn apply(&self, robot: &Robot, model: &mut Model) {
        let nominal = &robot.model;
        for side in &robot.foot_geoms {
            for &g in side {
                model.geom_friction_mut()[3 * g] = self.foot_friction;
            }
        }
        let t = robot.torso_body;
        model.body_mass_mut()[t] = nominal.body_mass()[t] * self.torso_mass_scale;
        // Inertia scales with mass for a uniformly scaled density.
        for k in 0..3 {
            model.body_inertia_mut()[3 * t + k] =
                nominal.body_inertia()[3 * t + k] * self.torso_mass_scale;
            model.body_ipos_mut()[3 * t + k] =
                nominal.body_ipos()[3 * t + k] + self.torso_com_offset[k];
        }
        for (j, &dof) in robot.dof_adr.iter().enumerate() {
            model.dof_frictionloss_mut()[dof] =
                nominal.dof_frictionloss()[dof] + self.joint_frictionloss[j];
            model.dof_damping_mut()[dof] = nominal.dof_damping()[dof] + self.joint_damping[j];
            model.dof_armature_mut()[dof] = nominal.dof_armature()[dof] * self.armature_scale[j];
            let ng = mujoco_sys::ffi::mjNGAIN as usize;
            let nb = mujoco_sys::ffi::mjNBIAS as usize;
            let kp = robot.kp[j] * self.kp_scale[j];
            let kd = robot.kd[j] * self.kd_scale[j];
            model.actuator_gainprm_mut()[ng * j] = kp;
            model.actuator_biasprm_mut()[nb * j + 1] = -kp;
            model.actuator_biasprm_mut()[nb * j + 2] = -kd;
        }
    }
}
