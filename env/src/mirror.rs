//! Left-right reflection of the G1, derived from joint and body names.
//!
//! The sagittal reflection S = diag(1, -1, 1) maps a configuration q to Mirror(q):
//! left and right joints swap; roll and yaw joints change sign (their axes are x and z,
//! which S reverses as pseudo-vectors); base position (x, y, z) -> (x, -y, z); base
//! quaternion (w, x, y, z) -> (w, -x, y, -z); base linear velocity y -> -y (world frame);
//! base angular velocity (x, y, z) -> (-x, y, -z) (body frame).
//! Forward kinematics then satisfies p_b(Mirror(q)) = S p_{mirror(b)}(q) for every body b.
use mujoco_sys::{Model, ObjType};

/// The reflection as index permutations and signs.
#[derive(Debug, Clone, PartialEq)]
pub struct Mirror {
    /// For actuated joint i, the joint whose value it takes.
    pub joint_partner: Vec<usize>,
    /// Sign applied to that value (-1 for roll and yaw joints).
    pub joint_sign: Vec<f64>,
    /// For body b, its mirror body.
    pub body_partner: Vec<usize>,
    qpos_adr: Vec<usize>,
    dof_adr: Vec<usize>,
}

/// The name of the mirror element: `left_*` <-> `right_*`, others unchanged.
pub fn mirror_name(name: &str) -> String {
    if let Some(rest) = name.strip_prefix("left_") {
        format!("right_{rest}")
    } else if let Some(rest) = name.strip_prefix("right_") {
        format!("left_{rest}")
    } else {
        name.to_string()
    }
}

/// -1 for joints whose axis is x or z (roll, yaw), +1 for y (pitch, knee, elbow).
pub fn mirror_sign(joint_name: &str) -> f64 {
    if joint_name.contains("_roll") || joint_name.contains("_yaw") {
        -1.0
    } else {
        1.0
    }
}

impl Mirror {
    /// Builds the reflection for the actuated joints of `model`.
    pub fn from_model(
        model: &Model,
        joint_names: &[String],
        qpos_adr: &[usize],
        dof_adr: &[usize],
    ) -> Result<Mirror, crate::robot::RobotError> {
        let mut joint_partner = Vec::new();
        for name in joint_names {
            let partner = mirror_name(name);
            let idx = joint_names
                .iter()
                .position(|n| *n == partner)
                .ok_or_else(|| {
                    crate::robot::RobotError::Mismatch(format!(
                        "mirror: joint {name:?} has no partner {partner:?}"
                    ))
                })?;
            joint_partner.push(idx);
        }
        let joint_sign = joint_names.iter().map(|n| mirror_sign(n)).collect();
        let mut body_partner = Vec::new();
        for b in 0..model.nbody() {
            let name = model.name(ObjType::Body, b).unwrap_or("");
            let partner = mirror_name(name);
            body_partner.push(model.id(ObjType::Body, &partner).unwrap_or(b));
        }
        Ok(Mirror {
            joint_partner,
            joint_sign,
            body_partner,
            qpos_adr: qpos_adr.to_vec(),
            dof_adr: dof_adr.to_vec(),
        })
    }

    /// Mirror of a vector over the actuated joints (angles, rates, actions, torques).
    pub fn joints(&self, x: &[f64], out: &mut [f64]) {
        for (i, (&p, &s)) in self.joint_partner.iter().zip(&self.joint_sign).enumerate() {
            out[i] = s * x[p];
        }
    }

    /// Mirror of a full configuration (nq).
    pub fn qpos(&self, q: &[f64], out: &mut [f64]) {
        out[0] = q[0];
        out[1] = -q[1];
        out[2] = q[2];
        out[3] = q[3];
        out[4] = -q[4];
        out[5] = q[5];
        out[6] = -q[6];
        for (i, (&p, &s)) in self.joint_partner.iter().zip(&self.joint_sign).enumerate() {
            out[self.qpos_adr[i]] = s * q[self.qpos_adr[p]];
        }
    }

    /// Mirror of a generalized velocity (nv): world linear, body angular, joint rates.
    pub fn qvel(&self, v: &[f64], out: &mut [f64]) {
        out[0] = v[0];
        out[1] = -v[1];
        out[2] = v[2];
        out[3] = -v[3];
        out[4] = v[4];
        out[5] = -v[5];
        for (i, (&p, &s)) in self.joint_partner.iter().zip(&self.joint_sign).enumerate() {
            out[self.dof_adr[i]] = s * v[self.dof_adr[p]];
        }
    }
}
