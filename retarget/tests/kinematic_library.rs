//! The kinematic-retarget library: periodic by construction, continuous when evaluated,
//! and the same after a save/load round trip; from the human stride (LAFAN-G1) and from a
//! step of the synthetic run (no LAFAN data).
mod common;

use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::Robot;
use chase_retarget::reference::kinematic_gait;
use chase_retarget::stride::{detect_contacts, find_steps, ContactConfig};

/// A two-gait kinematic-retarget library from the best human strides above 2.5 m/s.
fn library() -> (Robot, GaitLibrary) {
    let robot = Robot::load_default().unwrap();
    let clip = common::lafan_clip(&robot, "sprint1_subject2.csv");
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    let steps = find_steps(&robot, &clip, &c, 2.5);
    let gaits = steps
        .iter()
        .take(2)
        .map(|s| kinematic_gait(&robot, &clip, s, 5))
        .collect::<Vec<_>>();

    let lib = GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        &robot,
        gaits,
        serde_json::Value::Null,
    );
    (robot, lib)
}

/// A kinematic-retarget library of the synthetic run's best step at 3 m/s (Bezier degree
/// 7, as `chase_env::synthetic_gait` uses: its knee spline turns more sharply than a
/// human knee).
fn synthetic_library() -> (Robot, GaitLibrary) {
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

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn periodic_by_construction_and_after_loading() {
    let (robot, lib) = library();
    periodic_and_round_trip(&robot, &lib, "human");
}

#[test]
fn periodic_by_construction_and_after_loading_synthetic() {
    let (robot, lib) = synthetic_library();
    periodic_and_round_trip(&robot, &lib, "synthetic");
}

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn evaluation_is_continuous_across_domains_and_the_half_stride() {
    let (robot, lib) = library();
    continuous(&robot, &lib);
}

#[test]
fn evaluation_is_continuous_across_domains_and_the_half_stride_synthetic() {
    let (robot, lib) = synthetic_library();
    continuous(&robot, &lib);
}

fn periodic_and_round_trip(robot: &Robot, lib: &GaitLibrary, name: &str) {
    let path = std::env::temp_dir().join(format!("chase-lib-{name}-{}.json", std::process::id()));
    lib.save(&path).unwrap();
    let loaded = GaitLibrary::load(&path, robot).unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        loaded == *lib,
        "the library changed in the save/load round trip"
    );
    for g in &loaded.gaits {
        let (q0, qn) = (&g.nodes.q[0], g.nodes.q.last().unwrap());
        let mut m = q0.clone();
        robot.mirror.qpos(q0, &mut m);
        m[0] += g.step_length;
        for i in 0..m.len() {
            assert!(
                (m[i] - qn[i]).abs() < 1e-9,
                "coordinate {i}: {} vs {}",
                m[i],
                qn[i]
            );
        }
        println!(
            "gait {:.2} m/s: fit error {:.4} m / {:.4} rad",
            g.speed, g.fit_error.0, g.fit_error.1
        );
        assert!(
            g.fit_error.0 < 0.01 && g.fit_error.1 < 0.02,
            "{:?}",
            g.fit_error
        );
    }
}

fn continuous(robot: &Robot, lib: &GaitLibrary) {
    let partners = lib.frame_partners();
    let g = lib.nearest(3.0);
    let step = g.step_duration();
    let boundaries = [
        g.domains[0].duration / g.period(),
        step / g.period(),
        (step + g.domains[0].duration) / g.period(),
    ];
    for (k, &phi) in boundaries.iter().enumerate() {
        let a = g.eval(phi - 1e-9, &robot.mirror, &partners);
        let b = g.eval(phi + 1e-9, &robot.mirror, &partners);
        for j in 0..a.joints.len() {
            assert!(
                (a.joints[j] - b.joints[j]).abs() < 1e-6,
                "boundary {k}, joint {j}: {} vs {}",
                a.joints[j],
                b.joints[j]
            );
        }
        if k != 1 {
            // Within a step the stance frame is fixed, so the frame outputs are continuous.
            for f in 0..a.frames.len() {
                for i in 0..3 {
                    assert!((a.frames[f].pos[i] - b.frames[f].pos[i]).abs() < 1e-6);
                }
            }
        } else {
            // At touchdown the stance foot switches; the pelvis height stays.
            assert!((a.frames[0].pos[2] - b.frames[0].pos[2]).abs() < 0.02);
            assert!(b.mirrored && !a.mirrored && a.stance != b.stance);
        }
    }
    // Phase wraps: 1.0 is 0.0.
    assert_eq!(
        g.eval(1.0, &robot.mirror, &partners).joints,
        g.eval(0.0, &robot.mirror, &partners).joints
    );
}
