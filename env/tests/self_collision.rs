//! Self-collision and leg clearance: the training model's legs collide with each other, the
//! model without self-collision lets them pass, and the clearance measure sees both; robot
//! config overlays (`base = ...`) are the base with their changes.
use chase_env::clearance::{LegClearance, LegContacts};
use chase_env::config::RobotConfig;
use chase_env::robot::{SELF_CONTACT_BIT, WORLD_CONTACT_BIT};
use chase_env::{Robot, SelfCollision};
use mujoco_sys::{Data, ObjType};

fn robot(self_collision: SelfCollision) -> Robot {
    let mut cfg = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    cfg.collision.self_collision = self_collision;
    Robot::build(cfg).unwrap()
}

/// The default pose, then the left hip rolled by `roll` (negative: toward the right leg).
fn pose(r: &Robot, roll: f64) -> Data {
    let mut d = Data::new(&r.model);
    let q = d.qpos_mut();
    q[2] = r.config.base_height;
    q[3] = 1.0;
    for (j, &a) in r.qpos_adr.iter().enumerate() {
        q[a] = r.default_joint_pos[j];
    }
    let j = r
        .joint_names
        .iter()
        .position(|n| n == "left_hip_roll_joint")
        .unwrap();
    d.qpos_mut()[r.qpos_adr[j]] += roll;
    d.forward(&r.model);
    d
}

/// Contacts between a left-leg geom and a right-leg geom.
fn leg_contacts(r: &Robot, d: &Data) -> usize {
    let leg = |g: i32| {
        r.model
            .name(ObjType::Geom, g as usize)
            .and_then(chase_env::robot::leg_of_geom)
    };
    d.contacts()
        .iter()
        .filter(|c| matches!((leg(c.geom[0]), leg(c.geom[1])), (Some(a), Some(b)) if a != b))
        .count()
}

#[test]
fn crossed_legs_collide_only_with_self_collision_on() {
    for (mode, collide) in [
        (SelfCollision::None, false),
        (SelfCollision::Legs, true),
        (SelfCollision::All, true),
    ] {
        let r = robot(mode);
        let clearance = LegClearance::new(&r);
        assert!(clearance.num_pairs() > 0, "{mode:?}");
        let mut apart = pose(&r, 0.0);
        let c0 = clearance.measure(&r.model, &mut apart);
        assert!(c0 > 0.0, "{mode:?}: default pose clearance {c0}");
        assert_eq!(leg_contacts(&r, &apart), 0, "{mode:?}");
        let mut crossed = pose(&r, -0.6);
        let c1 = clearance.measure(&r.model, &mut crossed);
        assert!(c1 < -0.01, "{mode:?}: crossed clearance {c1}");
        assert_eq!(leg_contacts(&r, &crossed) > 0, collide, "{mode:?}");
        // The contacts' depth (what `task.max_leg_press_m` ends an episode on) sees the
        // press where the legs collide, about as deep as the clearance says; none apart.
        let press = LegContacts::new(&r);
        assert_eq!(press.deepest_press(&apart), 0.0, "{mode:?}");
        let depth = press.deepest_press(&crossed);
        if collide {
            assert!(
                depth > 0.01 && (depth + c1).abs() < 0.01,
                "{mode:?}: press {depth}, clearance {c1}"
            );
        } else {
            assert_eq!(depth, 0.0, "{mode:?}");
        }
    }
}

#[test]
fn self_collision_keeps_the_floor_contacts_and_the_foot_volume() {
    let none = robot(SelfCollision::None);
    let all = robot(SelfCollision::All);
    // The floor-contact foot geoms are the same four corner spheres per foot.
    assert_eq!(none.foot_geoms[0].len(), 4);
    assert_eq!(all.foot_geoms[0].len(), 4);
    let m = &all.model;
    let mut self_only = 0;
    for g in 0..m.ngeom() {
        let name = m.name(ObjType::Geom, g).unwrap_or("");
        if name.starts_with("left_foot") && name.ends_with("_collision") {
            // The capsules: against the other leg, not the floor.
            assert_eq!(m.geom_conaffinity()[g] & WORLD_CONTACT_BIT, 0, "{name}");
            assert_ne!(m.geom_contype()[g] & SELF_CONTACT_BIT, 0, "{name}");
            self_only += 1;
        }
    }
    assert_eq!(self_only, 7);
    // Same masses: the kept capsules carry none.
    let total = |r: &Robot| r.model.body_mass().iter().sum::<f64>();
    assert!((total(&none) - total(&all)).abs() < 1e-9);
}

#[test]
fn an_overlay_is_its_base_with_its_changes() {
    let dir = std::env::temp_dir().join(format!("chase-overlay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = RobotConfig::default_path();
    let over = dir.join("over.toml");
    std::fs::write(
        &over,
        format!(
            "base = {:?}\n[sim]\ntimestep = 0.002\n",
            base.display().to_string()
        ),
    )
    .unwrap();
    let a = RobotConfig::load(&base).unwrap();
    let mut b = RobotConfig::load(&over).unwrap();
    assert_eq!(b.sim.timestep, 0.002);
    b.sim.timestep = a.sim.timestep;
    assert_eq!(a, b);
    // An unknown key in the overlay is named.
    std::fs::write(
        &over,
        format!(
            "base = {:?}\n[sim]\ntimestepp = 1\n",
            base.display().to_string()
        ),
    )
    .unwrap();
    let e = RobotConfig::load(&over).unwrap_err().to_string();
    assert!(e.contains("timestepp") && e.contains("over.toml"), "{e}");
    // A cycle is refused.
    std::fs::write(&over, "base = \"over.toml\"\n").unwrap();
    let e = RobotConfig::load(&over).unwrap_err().to_string();
    assert!(e.contains("base"), "{e}");
    // A base that is no file (empty: the overlay's own folder) is named by the key.
    std::fs::write(&over, "base = \"\"\n").unwrap();
    let e = RobotConfig::load(&over).unwrap_err().to_string();
    assert!(
        e.contains("key `base`") && e.contains("is not a file"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
