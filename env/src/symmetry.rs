//! Left-right symmetry of the actor observation and the action, as index permutations
//! with signs (`out[i] = sign[i] * x[perm[i]]`), for symmetry losses and augmentation.
//!
//! The mirror is the reflection across the robot's sagittal plane (`y -> -y`), the one
//! [`Mirror`] applies to configurations. On the actor observation:
//! base angular velocity (a pseudovector) `(wx, wy, wz) -> (-wx, wy, -wz)`; projected
//! gravity `(gx, gy, gz) -> (gx, -gy, gz)`; command `(vx, vy, wz) -> (vx, -vy, -wz)`;
//! joint positions, velocities and the previous action by the joint mirror (partner joint,
//! sign); the gait phase moves by half a cycle (the mirrored state is the other foot's
//! step), so `(sin 2 pi phi, cos 2 pi phi) -> (-sin, -cos)`.
use crate::mirror::Mirror;
use crate::task::observations::{MirrorRule, ObsTerm, ACTOR_TERMS};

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

/// The mirror of a table of observation terms, from each term's [`MirrorRule`] at its
/// offset; `None` if a term has no rule ([`MirrorRule::Undefined`]).
pub fn observation_mirror(terms: &[ObsTerm], mirror: &Mirror) -> Option<SignedPermutation> {
    let mut perm = vec![];
    let mut sign = vec![];
    let mut offset = 0;
    for t in terms {
        match t.mirror {
            MirrorRule::Signs(signs) => {
                assert_eq!(signs.len(), t.size, "term {}: one sign per value", t.name);
                perm.extend(offset..offset + t.size);
                sign.extend_from_slice(signs);
            }
            MirrorRule::Joints => {
                assert_eq!(
                    t.size,
                    mirror.joint_partner.len(),
                    "term {}: one value per joint",
                    t.name
                );
                perm.extend(mirror.joint_partner.iter().map(|&p| offset + p));
                sign.extend(mirror.joint_sign.iter().map(|&s| s as f32));
            }
            MirrorRule::Negate => {
                perm.extend(offset..offset + t.size);
                sign.extend(std::iter::repeat_n(-1.0, t.size));
            }
            MirrorRule::Swap => {
                assert_eq!(t.size, 2, "term {}: a swap has two values", t.name);
                perm.extend([offset + 1, offset]);
                sign.extend([1.0, 1.0]);
            }
            MirrorRule::Undefined => return None,
        }
        offset += t.size;
    }
    Some(SignedPermutation { perm, sign })
}

/// The mirror of the actor observation ([`ACTOR_TERMS`]).
pub fn actor_obs_mirror(mirror: &Mirror) -> SignedPermutation {
    observation_mirror(ACTOR_TERMS, mirror).expect("every actor term has a mirror rule")
}

/// The mirror of the stacked actor observation of `history` past frames
/// ([`crate::task::observations::history`]): each frame mirrors in place.
pub fn stacked_actor_obs_mirror(mirror: &Mirror, history: usize) -> SignedPermutation {
    let one = actor_obs_mirror(mirror);
    let a = one.perm.len();
    SignedPermutation {
        perm: (0..=history)
            .flat_map(|k| one.perm.iter().map(move |&p| k * a + p))
            .collect(),
        sign: (0..=history)
            .flat_map(|_| one.sign.iter().copied())
            .collect(),
    }
}

/// The mirror of the policy's whole input: the stacked frames
/// ([`stacked_actor_obs_mirror`]) and, when the actor observes it, the linear-velocity
/// estimate after them ([`crate::task::observations::velocity`]), mirrored as a vector, and
/// its error integral (the lateral error changes sign).
pub fn actor_input_mirror(
    mirror: &Mirror,
    history: usize,
    observed: Option<crate::task::LinearVelocityObservation>,
) -> SignedPermutation {
    let mut m = stacked_actor_obs_mirror(mirror, history);
    for term in crate::task::observations::velocity::tail_terms(observed) {
        let start = m.perm.len();
        m.perm.extend(start..start + term.mirror_signs.len());
        m.sign.extend(term.mirror_signs);
    }
    m
}
