//! Leg clearance: the smallest signed distance between the two legs' collision geoms
//! (negative: one leg inside the other), by `mj_geomDistance` over every (left, right)
//! pair. It is measured in any model, with or without self-collision, so a policy trained
//! where legs pass through each other shows it as negative clearance.
use crate::robot::{leg_of_geom, Robot};
use mujoco_sys::{Data, Model, ObjType};

/// The (left geom, right geom) pairs of a model's leg collision geoms.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LegClearance {
    pairs: Vec<(usize, usize)>,
}

/// Distances beyond this are reported as this (m): clearance is a near-contact measure.
pub const CLEARANCE_CAP_M: f64 = 0.10;

impl LegClearance {
    /// The pairs of `robot`'s model: every collision geom (contype or conaffinity set) of
    /// one leg against every one of the other.
    pub fn new(robot: &Robot) -> LegClearance {
        let m = &robot.model;
        let mut legs: [Vec<usize>; 2] = [vec![], vec![]];
        for g in 0..m.ngeom() {
            let collides = m.geom_contype()[g] != 0 || m.geom_conaffinity()[g] != 0;
            if let (true, Some(side)) = (collides, m.name(ObjType::Geom, g).and_then(leg_of_geom)) {
                legs[side].push(g);
            }
        }
        let pairs = legs[0]
            .iter()
            .flat_map(|&a| legs[1].iter().map(move |&b| (a, b)))
            .collect();
        LegClearance { pairs }
    }

    /// Number of geom pairs measured.
    pub fn num_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// The clearance of `data`'s current geom poses (m), capped at [`CLEARANCE_CAP_M`];
    /// the cap when the model has no leg geoms.
    pub fn measure(&self, model: &Model, data: &mut Data) -> f64 {
        self.pairs
            .iter()
            .map(|&(a, b)| data.geom_distance(model, a, b, CLEARANCE_CAP_M))
            .fold(CLEARANCE_CAP_M, f64::min)
    }
}

/// Per geom, the leg it belongs to (0 left, 1 right) when it is a leg collision geom:
/// reads how deep the two legs press into each other from the contacts MuJoCo found,
/// at no extra collision query (the training model has leg self-collision on, so a
/// press there is a contact).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LegContacts {
    side: Vec<Option<u8>>,
}

impl LegContacts {
    /// The leg geoms of `robot`'s model, chosen as [`LegClearance::new`] chooses them.
    pub fn new(robot: &Robot) -> LegContacts {
        let m = &robot.model;
        let side = (0..m.ngeom())
            .map(|g| {
                let collides = m.geom_contype()[g] != 0 || m.geom_conaffinity()[g] != 0;
                m.name(ObjType::Geom, g)
                    .and_then(leg_of_geom)
                    .filter(|_| collides)
                    .map(|s| s as u8)
            })
            .collect();
        LegContacts { side }
    }

    /// `max(0, max -dist)` over the contacts of `data` between a left-leg and a right-leg
    /// geom (m): 0 when none penetrates (or the model does not collide the legs).
    pub fn deepest_press(&self, data: &Data) -> f64 {
        let side = |g: i32| self.side.get(g as usize).copied().flatten();
        data.contacts()
            .iter()
            .filter(|c| matches!((side(c.geom[0]), side(c.geom[1])), (Some(a), Some(b)) if a != b))
            .map(|c| -c.dist)
            .fold(0.0, f64::max)
    }
}
