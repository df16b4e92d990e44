//! Gait-library checks on a synthetic library (`chase_env::synthetic_gait`: no LAFAN data).
use chase_env::synthetic_gait::synthetic_library;
use chase_env::Robot;

#[test]
fn a_library_for_another_joint_order_is_refused() {
    let robot = Robot::load_default().unwrap();
    let mut lib = synthetic_library(&robot, &[3.0]);
    lib.check(&robot, "lib.json").unwrap();
    lib.joint_names.swap(0, 1);
    let err = lib.check(&robot, "lib.json").unwrap_err().to_string();
    assert!(
        err.contains("lib.json") && err.contains("joint names"),
        "{err}"
    );
}

/// Two libraries merge into one lookup sorted by speed; a shared speed or another joint
/// order is refused, naming the part.
#[test]
fn libraries_merge_into_one_lookup() {
    let robot = Robot::load_default().unwrap();
    let fast = synthetic_library(&robot, &[3.0]);
    let slow = synthetic_library(&robot, &[1.0, 2.0]);
    let merged = chase_env::gait::GaitLibrary::merge(vec![
        ("fast.json".into(), fast.clone()),
        ("slow.json".into(), slow.clone()),
    ])
    .unwrap();
    merged.check(&robot, "merged").unwrap();
    let speeds: Vec<f64> = merged.gaits.iter().map(|g| g.speed).collect();
    assert!(speeds.windows(2).all(|w| w[0] < w[1]), "{speeds:?}");
    assert_eq!(speeds.len(), 3);
    assert!((merged.nearest(1.1).speed - slow.gaits[0].speed).abs() < 1e-12);
    let twice = chase_env::gait::GaitLibrary::merge(vec![
        ("a.json".into(), fast.clone()),
        ("b.json".into(), fast.clone()),
    ])
    .unwrap_err()
    .to_string();
    assert!(twice.contains("two gaits at"), "{twice}");
    let mut other = slow.clone();
    other.joint_names.swap(0, 1);
    let err = chase_env::gait::GaitLibrary::merge(vec![
        ("fast.json".into(), fast),
        ("other.json".into(), other),
    ])
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("other.json") && err.contains("fast.json"),
        "{err}"
    );
}
