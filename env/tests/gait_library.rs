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
