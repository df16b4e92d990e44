//! The assembled G1: sizes, joint order, tables, and bad input.
use chase_env::config::{ConfigError, RobotConfig};
use chase_env::{Robot, RobotError};

const JOINTS: [&str; 21] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
];

#[test]
fn model_loads_with_documented_sizes_and_joint_order() {
    let robot = Robot::load_default().expect("robot");
    let m = &robot.model;
    assert_eq!((m.nq(), m.nv(), m.nu()), (28, 27, 21));
    assert_eq!(robot.joint_names, JOINTS);
    // Mesh-free: small enough for thousands of per-env copies.
    assert_eq!(m.nmesh(), 0);
    assert!(
        m.size_bytes() < 200_000,
        "model is {} bytes",
        m.size_bytes()
    );
    // 4 corner spheres per foot.
    assert_eq!(robot.foot_geoms[0].len(), 4);
    assert_eq!(robot.foot_geoms[1].len(), 4);
}

#[test]
fn lafan_columns_skip_the_welded_joints() {
    let robot = Robot::load_default().unwrap();
    assert_eq!(robot.source_joint_names.len(), 29);
    let expected: Vec<usize> = (0..13).chain(15..19).chain(22..26).collect();
    assert_eq!(robot.source_columns, expected);
    for (i, &c) in robot.source_columns.iter().enumerate() {
        assert_eq!(robot.source_joint_names[c], robot.joint_names[i]);
    }
}

#[test]
fn pd_gains_and_action_scales_follow_the_armature() {
    let robot = Robot::load_default().unwrap();
    let knee = robot
        .joint_names
        .iter()
        .position(|n| n == "left_knee_joint")
        .unwrap();
    let w = 2.0 * std::f64::consts::PI * 10.0;
    assert!((robot.kp[knee] - 0.025102 * w * w).abs() < 1e-9);
    assert!((robot.kd[knee] - 2.0 * 2.0 * 0.025102 * w).abs() < 1e-9);
    assert!((robot.action_scale[knee] - 0.125 * 139.0 / robot.kp[knee]).abs() < 1e-12);
    // The compiled servo carries the same gains and limit.
    let m = &robot.model;
    assert!((m.actuator_gainprm()[10 * knee] - robot.kp[knee]).abs() < 1e-9);
    assert!((m.actuator_biasprm()[10 * knee + 2] + robot.kd[knee]).abs() < 1e-9);
    assert_eq!(m.actuator_forcerange()[2 * knee + 1], 139.0);
    assert!((m.dof_armature()[robot.dof_adr[knee]] - 0.025102).abs() < 1e-12);
}

#[test]
fn capsule_feet_variant_builds() {
    let mut cfg = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    cfg.collision.feet = chase_env::config::FootCollision::Capsules;
    let robot = Robot::build(cfg).unwrap();
    assert_eq!(robot.foot_geoms[0].len(), 7);
}

#[test]
fn missing_model_file_is_named() {
    let mut cfg = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    cfg.model_file = "/nonexistent/g1.xml".into();
    let err = Robot::build(cfg).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/g1.xml"), "{err}");
}

#[test]
fn malformed_xml_reports_mujocos_message() {
    let dir = std::env::temp_dir().join(format!("chase-bad-xml-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.xml");
    std::fs::write(
        &path,
        "<mujoco><worldbody><body name='a'><geom type='sphere'</body></mujoco>",
    )
    .unwrap();
    let mut cfg = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    cfg.model_file = path.clone();
    let err = Robot::build(cfg).unwrap_err();
    assert!(matches!(err, RobotError::Mujoco(_)), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("bad.xml") && msg.to_lowercase().contains("error"),
        "{msg}"
    );
}

fn default_text() -> String {
    std::fs::read_to_string(RobotConfig::default_path()).unwrap()
}

#[test]
fn unknown_config_key_is_named() {
    let text = default_text().replace("[sim]\n", "[sim]\ntimestepp = 0.002\n");
    let err = RobotConfig::from_toml_str(&text).unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }));
    assert!(err.to_string().contains("timestepp"), "{err}");
}

#[test]
fn out_of_range_value_is_named() {
    let text = default_text().replace("timestep = 0.005", "timestep = -0.005");
    let err = RobotConfig::from_toml_str(&text).unwrap_err().to_string();
    assert!(err.contains("sim.timestep"), "{err}");
    let text = default_text().replace("armature = 0.025102", "armature = 0.0");
    let err = RobotConfig::from_toml_str(&text).unwrap_err().to_string();
    assert!(err.contains("pd.groups[1].armature"), "{err}");
}

#[test]
fn joint_in_no_motor_group_is_named() {
    let text = default_text().replace("\"waist_yaw_joint\"]", "]");
    let cfg = RobotConfig::from_toml_str(&text);
    let err = match cfg {
        Err(e) => e.to_string(),
        Ok(cfg) => Robot::build(cfg).unwrap_err().to_string(),
    };
    assert!(
        err.contains("waist_yaw_joint") || err.contains("pd.groups[3].joints"),
        "{err}"
    );
}

/// Every sim-to-sim variant builds, and its timestep divides the 50 Hz policy step.
#[test]
fn every_sim_to_sim_variant_builds() {
    let dir = chase_env::config::repo_root().join("configs/robot/sim2sim");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let robot = Robot::from_config_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let ratio = 0.02 / robot.model.timestep();
        assert!(
            (ratio - ratio.round()).abs() < 1e-9,
            "{}: {ratio}",
            p.display()
        );
        n += 1;
    }
    assert!(n >= 5);
}
