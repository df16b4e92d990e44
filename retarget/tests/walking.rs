//! Walking gaits: the step search finds single support + double support in the walking
//! clip and names what it finds instead elsewhere; a small walking half-step solves,
//! passes the independent check with real double support, and round-trips through the
//! library file as a walking gait (LAFAN-G1 clips).
mod common;

use chase_env::gait::GaitLibrary;
use chase_env::Robot;
use chase_retarget::library::{assemble, continuation, human_step_for, optimized_report, verify};
use chase_retarget::stride::{
    detect_contacts, find_steps_of, step_of_in_range, ContactConfig, GaitKind,
};
use chase_retarget::trajopt::{Formulation, TrajOptConfig};

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn the_walking_clip_has_walking_steps_and_no_running_ones() {
    let robot = Robot::load_default().unwrap();
    let walk = common::lafan_clip(&robot, "walk1_subject1.csv");
    let c = detect_contacts(&robot, &walk, ContactConfig::walking());
    let steps = find_steps_of(&robot, &walk, &c, 0.3, GaitKind::Walking);
    assert!(steps.len() > 20, "{} walking steps", steps.len());
    let best = &steps[0];
    println!("best walking step: {best:?}");
    assert_eq!(best.kind, GaitKind::Walking);
    // A human walking step: most of it single support, a real double support, no flight.
    assert!(best.t_single > 0.3 && best.t_double > 0.05 && best.t_flight == 0.0);
    assert!(best.t_single > best.t_double);
    assert!(best.start < best.flight_start && best.flight_start < best.end);
    assert!(best.speed > 0.3 && best.speed < 1.5, "{}", best.speed);
    // The same clip has no running step at running speeds.
    let rc = detect_contacts(&robot, &walk, ContactConfig::default());
    assert!(find_steps_of(&robot, &walk, &rc, 2.5, GaitKind::Running).is_empty());
    // A sprint has no double support: asked for a walking step in a running range, the
    // search says what it found.
    let sprint = common::lafan_clip(&robot, "sprint1_subject2.csv");
    let sc = detect_contacts(&robot, &sprint, ContactConfig::default());
    let err = step_of_in_range(&robot, &sprint, &sc, 4300, 4340, GaitKind::Walking)
        .unwrap_err()
        .to_string();
    assert!(err.contains("single support + double support"), "{err}");
}

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn a_small_walking_step_solves_with_real_double_support() {
    let robot = Robot::load_default().unwrap();
    let clip = common::lafan_clip(&robot, "walk1_subject1.csv");
    let contacts = detect_contacts(&robot, &clip, ContactConfig::walking());
    let step = human_step_for(&robot, &clip, &contacts, &[0.6], GaitKind::Walking).unwrap();
    let cfg = TrajOptConfig {
        gait: GaitKind::Walking,
        single_support_intervals: 5,
        double_support_intervals: 2,
        ..TrajOptConfig::default()
    };
    // A running problem refuses the walking step.
    let work = std::env::temp_dir().join(format!("chase-walking-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let err = continuation(
        &robot,
        &clip,
        &step,
        &[0.6],
        &TrajOptConfig::default(),
        Formulation::Dynamic,
        6,
        &work,
        |_, _| {},
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("walking step but the problem is running"),
        "{err}"
    );
    let solved = continuation(
        &robot,
        &clip,
        &step,
        &[0.6],
        &cfg,
        Formulation::Dynamic,
        6,
        &work,
        |_, _| {},
        |_| {},
    )
    .unwrap();
    let (s, row) = &solved[0];
    println!("{row:?}");
    assert!(row.converged, "did not converge: {row:?}");
    let v = &row.violations;
    assert!(
        v.max_equality_scaled() <= 1e-6 && v.max_inequality() <= 1e-6,
        "{v:?}"
    );
    // Real double support: every double-support interval has both feet loaded.
    assert!(row.double_support_min_force >= 20.0 - 1e-6, "{row:?}");
    let ns = cfg.single_support_intervals;
    for f in &s.gait.nodes.forces[..ns] {
        assert!(
            f[12..].iter().all(|x| *x == 0.0),
            "swing-foot force in single support"
        );
    }
    // The stored gait re-verifies from its nodes, and the library keeps it a walking gait.
    let rep = optimized_report(&s.gait).unwrap();
    let again = verify(&robot, &s.gait.nodes, &rep);
    assert!(again.max_equality_scaled() <= 1e-6 && again.max_inequality() <= 1e-6);
    let lib = assemble(
        &robot,
        Formulation::Dynamic,
        solved.clone(),
        serde_json::Value::Null,
    )
    .unwrap();
    let path = work.join("walking.json");
    lib.save(&path).unwrap();
    let loaded = GaitLibrary::load(&path, &robot).unwrap();
    let g = &loaded.gaits[0];
    assert!(g.is_walking());
    assert_eq!(g.domains[1].name, "double_support");
    // The stance foot stays down through double support (the contact rewards read this).
    let partners = loaded.frame_partners();
    let late = g.domains[0].duration / g.period() + 0.5 * g.domains[1].duration / g.period();
    let r = g.eval(late, &robot.mirror, &partners);
    assert_eq!(r.domain, 1);
    assert!(r.stance_down);
    let jump = g.boundary_jump(&robot.mirror, &partners);
    assert!(jump < 1e-6, "joint jump {jump}");
    let _ = std::fs::remove_dir_all(&work);
}
