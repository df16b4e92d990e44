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

/// A key the format does not have (a typo, or a file from other code) is refused by name,
/// in the library's records; the free-form provenance still takes any key.
#[test]
fn unknown_keys_are_refused() {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &[3.0]);
    let dir = std::env::temp_dir().join(format!("chase-lib-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("lib.json");
    let mut v = serde_json::to_value(&lib).unwrap();
    v["gaits"][0]["domains"][0]["durations"] = serde_json::json!(0.1);
    std::fs::write(&path, v.to_string()).unwrap();
    let err = chase_env::gait::GaitLibrary::load(&path, &robot)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("durations") && err.contains("lib.json"),
        "{err}"
    );
    let mut v = serde_json::to_value(&lib).unwrap();
    v["provenance"]["anything"] = serde_json::json!(1);
    std::fs::write(&path, v.to_string()).unwrap();
    chase_env::gait::GaitLibrary::load(&path, &robot).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
