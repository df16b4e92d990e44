//! Left-right symmetry of the actor observation and the action, as index permutations
//! with signs (`out[i] = sign[i] * x[perm[i]]`), for symmetry losses and augmentation.
//!
//! The mirror is the reflection across the robot's sagittal plane (`y -> -y`), the one
//! [`Mirror`] applies to configurations. On the actor observation (DESIGN.md section 4):
//! base angular velocity (a pseudovector) `(wx, wy, wz) -> (-wx, wy, -wz)`; projected
//! gravity `(gx, gy, gz) -> (gx, -gy, gz)`; command `(vx, vy, wz) -> (vx, -vy, -wz)`;
//! joint positions, velocities and the previous action by the joint mirror (partner joint,
//! sign); the gait phase moves by half a cycle (the mirrored state is the other foot's
//! step), so `(sin 2 pi phi, cos 2 pi phi) -> (-sin, -cos)`.
use crate::mirror::Mirror;
use crate::task::ACTOR_OBS;

/// A signed permutation.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedPermutation {
    /// Source index of each output.
    pub perm: Vec<usize>,
    /// Sign of each output.
    pub sign: Vec<f32>,
}

impl SignedPermutation {
    /// `out[i] = sign[i] * x[perm[i]]`.
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        for (o, (&p, &s)) in out.iter_mut().zip(self.perm.iter().zip(&self.sign)) {
            *o = s * x[p];
        }
    }
}

/// The mirror of the 21 joint-indexed entries (partner joint, sign).
pub fn action_mirror(mirror: &Mirror) -> SignedPermutation {
    let n = mirror.joint_partner.len();
    SignedPermutation {
        perm: mirror.joint_partner.clone(),
        sign: (0..n).map(|i| mirror.joint_sign[i] as f32).collect(),
    }
}

/// The mirror of the 74-dimensional actor observation.
pub fn actor_obs_mirror(mirror: &Mirror) -> SignedPermutation {
    let nj = mirror.joint_partner.len();
    let mut perm = vec![];
    let mut sign = vec![];
    let mut push = |p: usize, s: f32| {
        perm.push(p);
        sign.push(s);
    };
    for (i, s) in [-1.0, 1.0, -1.0].into_iter().enumerate() {
        push(i, s);
    }
    for (i, s) in [1.0, -1.0, 1.0].into_iter().enumerate() {
        push(3 + i, s);
    }
    for (i, s) in [1.0, -1.0, -1.0].into_iter().enumerate() {
        push(6 + i, s);
    }
    for block in 0..3 {
        let base = 9 + block * nj;
        for j in 0..nj {
            push(base + mirror.joint_partner[j], mirror.joint_sign[j] as f32);
        }
    }
    let phase = 9 + 3 * nj;
    push(phase, -1.0);
    push(phase + 1, -1.0);
    assert_eq!(perm.len(), ACTOR_OBS, "actor observation layout changed");
    SignedPermutation { perm, sign }
}
