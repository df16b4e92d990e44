//! The PD is real: running gains are too soft to stand for long, stiff gains stand, and
//! without PD the robot collapses at once.
use chase_env::config::RobotConfig;
use chase_env::standing::{hold_default_pose, model_without_pd};
use chase_env::Robot;

fn robot_with_gains(scale: f64) -> Robot {
    let mut cfg = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    cfg.pd.gain_scale = scale;
    Robot::build(cfg).unwrap()
}

/// Measured (chase sim --gain-scale S): 1x and 3x topple near 2 s, 10x and up stand.
const STANDING_GAIN_SCALE: f64 = 12.0;

#[test]
fn standing_gains_hold_the_default_pose_for_5_s() {
    let robot = robot_with_gains(STANDING_GAIN_SCALE);
    let tr = hold_default_pose(&robot, &robot.model, 5.0, 0.02);
    assert!(tr.finite);
    let min_z = tr.pelvis_z.iter().copied().fold(f64::MAX, f64::min);
    assert!(min_z > 0.7, "pelvis fell to {min_z}");
    assert!(*tr.pelvis_z.last().unwrap() > 0.75);
}

#[test]
fn running_gains_hold_at_least_1_s_then_topple() {
    let robot = robot_with_gains(1.0);
    let tr = hold_default_pose(&robot, &robot.model, 4.0, 0.02);
    assert!(tr.finite);
    let upto_1s = tr.time.iter().zip(&tr.pelvis_z).filter(|(t, _)| **t <= 1.0);
    assert!(upto_1s.map(|(_, z)| *z).fold(f64::MAX, f64::min) > 0.7);
    let fell = tr
        .fell_at
        .expect("running gains are too soft to stand unaided");
    assert!(fell > 1.0 && fell < 4.0, "fell at {fell}");
}

#[test]
fn without_pd_it_collapses_within_1_s() {
    let robot = robot_with_gains(1.0);
    let limp = model_without_pd(&robot);
    let tr = hold_default_pose(&robot, &limp, 1.0, 0.02);
    let fell = tr.fell_at.expect("a limp G1 cannot stand");
    assert!(fell < 1.0, "fell at {fell}");
}
