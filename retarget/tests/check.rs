//! `chase retarget check` re-checks every node and every curve: a kinematic gait with an
//! interior node moved, or any gait with a Bezier coefficient moved, fails; a gait whose
//! nodes have the wrong shape is refused by name (no panic).
mod common;

use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::Robot;
use chase_retarget::check::{check_library, CheckError};
use chase_retarget::library::{OptimizedReport, Violations};
use chase_retarget::reference::kinematic_gait;
use chase_retarget::sqp::SqpReport;
use chase_retarget::trajopt::{Formulation, TrajOptConfig};
use std::path::Path;

/// A one-gait kinematic-retarget library of the synthetic run's best step (no LAFAN data).
fn library() -> (Robot, GaitLibrary) {
    let robot = Robot::load_default().unwrap();
    let (clip, step) = common::synthetic_step(&robot, 3.0);
    let gaits = vec![kinematic_gait(&robot, &clip, &step, 7)];
    let lib = GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        &robot,
        gaits,
        serde_json::Value::Null,
    );
    (robot, lib)
}

fn check(robot: &Robot, lib: &GaitLibrary) -> Result<f64, CheckError> {
    check_library(robot, lib, Path::new("lib.json"), |_| {})
}

#[test]
fn an_untouched_library_passes() {
    let (robot, lib) = library();
    check(&robot, &lib).unwrap();
}

#[test]
fn an_interior_node_moved_by_a_tenth_of_a_radian_fails() {
    let (robot, lib) = library();
    let n = lib.gaits[0].nodes.q.len();
    for k in [1, n / 2, n - 2] {
        let mut bad = lib.clone();
        let j = robot.qpos_adr[3];
        bad.gaits[0].nodes.q[k][j] += 0.1;
        let e = check(&robot, &bad).unwrap_err();
        assert!(matches!(e, CheckError::Curves { .. }), "node {k}: {e}");
        assert!(e.to_string().contains("lib.json"), "{e}");
    }
}

#[test]
fn a_bezier_coefficient_moved_by_a_tenth_fails() {
    let (robot, lib) = library();
    let d = &lib.gaits[0].domains;
    for (domain, dom) in d.iter().enumerate() {
        let deg = dom.joints[0].coeffs.len();
        for i in [0, deg / 2, deg - 1] {
            let mut bad = lib.clone();
            bad.gaits[0].domains[domain].joints[0].coeffs[i] += 0.1;
            let e = check(&robot, &bad).unwrap_err();
            assert!(
                e.to_string().contains("joints[0]"),
                "domain {domain} coefficient {i}: {e}"
            );
        }
        // A frame curve too, and a velocity curve.
        let mut bad = lib.clone();
        bad.gaits[0].domains[domain].frames[1].pos[2].coeffs[1] += 0.1;
        assert!(check(&robot, &bad).is_err());
        let mut bad = lib.clone();
        bad.gaits[0].domains[domain].joint_vel[2].coeffs[1] += 0.1;
        assert!(check(&robot, &bad).is_err());
    }
}

#[test]
fn a_stored_fit_error_that_is_not_the_fit_of_the_nodes_fails() {
    let (robot, lib) = library();
    let mut bad = lib.clone();
    bad.gaits[0].fit_error.1 = 0.0;
    let e = check(&robot, &bad).unwrap_err();
    assert!(matches!(e, CheckError::FitError { .. }), "{e}");
}

/// The synthetic gait dressed as an optimized one: its report parses as an
/// [`OptimizedReport`], so the checker recomputes its constraints from the nodes.
fn dynamic_library() -> (Robot, GaitLibrary) {
    let (robot, mut lib) = library();
    let g = &mut lib.gaits[0];
    let n = g.nodes.t.len();
    let (nv, nj) = (robot.model.nv(), robot.num_joints());
    let split = g
        .nodes
        .t
        .iter()
        .position(|&t| t >= g.domains[0].duration - 1e-12)
        .unwrap();
    let config = TrajOptConfig {
        single_support_intervals: split,
        ..TrajOptConfig::default()
    };
    let rep = OptimizedReport {
        formulation: Formulation::Dynamic,
        config,
        speed: g.speed,
        t_single: g.domains[0].duration,
        t_flight: g.domains[1].duration,
        t_double: 0.0,
        stance: g.stance,
        stance_pos: [0.0; 3],
        stance_yaw: 0.0,
        v_plus: vec![0.0; nv],
        impulse: vec![0.0; 6],
        impulse_stance: vec![],
        sqp: SqpReport {
            converged: true,
            reason: "test".into(),
            iterations: 0,
            cost: 0.0,
            violation: 0.0,
            seconds: 0.0,
            eval_seconds: 0.0,
            qp_seconds: 0.0,
            qp_setup_seconds: 0.0,
            qp_solves: 0,
            qp_iterations: 0,
            log: vec![],
        },
        violations: Violations::default(),
        rms_joint_vs_human: 0.0,
        rms_pelvis_vs_human: 0.0,
        source: serde_json::Value::Null,
    };
    g.report = serde_json::to_value(rep).unwrap();
    g.nodes.a = vec![vec![0.0; nv]; n - 1];
    g.nodes.u = vec![vec![0.0; nj]; n - 1];
    g.nodes.forces = vec![vec![0.0; 12]; split];
    lib.reference_type = ReferenceType::DynamicHuman;
    (robot, lib)
}

#[test]
fn malformed_dynamic_nodes_are_named_not_a_panic() {
    let (robot, lib) = dynamic_library();
    // Well shaped: the checker runs to its verdict (these nodes violate the dynamics).
    let e = check(&robot, &lib).unwrap_err();
    assert!(matches!(e, CheckError::Constraints { .. }), "{e}");
    let mut short_q = lib.clone();
    short_q.gaits[0].nodes.q[2].truncate(20);
    let e = check(&robot, &short_q).unwrap_err().to_string();
    assert!(
        e.contains("lib.json") && e.contains("nodes.q[2] has 20 of 28 entries"),
        "{e}"
    );
    let mut short_u = lib.clone();
    short_u.gaits[0].nodes.u.truncate(3);
    let e = check(&robot, &short_u).unwrap_err().to_string();
    assert!(e.contains("nodes.u has 3 rows"), "{e}");
    let mut nan = lib.clone();
    nan.gaits[0].nodes.v[1][0] = f64::NAN;
    let e = check(&robot, &nan).unwrap_err().to_string();
    assert!(e.contains("nodes.v[1][0] is NaN"), "{e}");
    let mut no_forces = lib.clone();
    no_forces.gaits[0].nodes.forces.clear();
    let e = check(&robot, &no_forces).unwrap_err().to_string();
    assert!(e.contains("nodes.forces"), "{e}");
    let mut few = lib;
    few.gaits[0].nodes.t.truncate(4);
    let e = check(&robot, &few).unwrap_err().to_string();
    assert!(e.contains("must be equal"), "{e}");
}

#[test]
fn a_resume_keeps_a_gait_only_under_the_settings_it_was_solved_with() {
    use chase_retarget::library::{optimized_report, same_settings};
    let (_, lib) = dynamic_library();
    let rep = optimized_report(&lib.gaits[0]).unwrap();
    let config = rep.config.clone();
    let source = serde_json::json!(null);
    assert!(same_settings(&rep, Formulation::Dynamic, &config, &source));
    let mut longer = config.clone();
    longer.sqp.max_iter += 50;
    assert!(same_settings(&rep, Formulation::Dynamic, &longer, &source));
    let mut weaker = config.clone();
    weaker.effort_scale = 0.5;
    assert!(!same_settings(&rep, Formulation::Dynamic, &weaker, &source));
    let mut friction = config.clone();
    friction.friction = 0.5;
    assert!(!same_settings(
        &rep,
        Formulation::Dynamic,
        &friction,
        &source
    ));
    assert!(!same_settings(&rep, Formulation::Posture, &config, &source));
    // Another clip or other frames of it.
    let mut rep = rep;
    rep.source = serde_json::json!({"clip": "/a/sprint1_subject2.csv", "frames": [4314, 4323]});
    let same = serde_json::json!({"clip": "/b/../b/sprint1_subject2.csv", "frames": [4314, 4323]});
    assert!(same_settings(&rep, Formulation::Dynamic, &config, &same));
    let frames = serde_json::json!({"clip": "/a/sprint1_subject2.csv", "frames": [4314, 4324]});
    assert!(!same_settings(&rep, Formulation::Dynamic, &config, &frames));
    let clip = serde_json::json!({"clip": "/a/run1_subject2.csv", "frames": [4314, 4323]});
    assert!(!same_settings(&rep, Formulation::Dynamic, &config, &clip));
}
