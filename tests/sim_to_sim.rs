//! The chosen simulator settings (configs/robot/g1.toml: 5 ms, implicitfast, 4 corner
//! spheres per foot, 4 substeps per 50 Hz policy step) against a 1 ms reference on a
//! PD-tracked squat with arm swing.
//!
//! Tolerance: the RMS joint-angle difference must stay below 0.01 rad, the amplitude of
//! the joint-position noise the policy is trained with, so the
//! discretization error is smaller than what the policy already treats as noise.
use chase_env::agreement::{compare, track_squat, Agreement};
use chase_env::config::{FootCollision, Integrator, RobotConfig};
use chase_env::Robot;

fn robot(f: impl FnOnce(&mut RobotConfig)) -> Robot {
    let mut c = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    f(&mut c);
    Robot::build(c).unwrap()
}

fn agreement(gain: f64, gravity: bool, f: impl FnOnce(&mut RobotConfig)) -> Agreement {
    let chosen = robot(|c| {
        c.pd.gain_scale = gain;
        f(c)
    });
    let reference = robot(|c| {
        c.pd.gain_scale = gain;
        c.sim.timestep = 0.001;
        c.collision.feet = FootCollision::Capsules;
    });
    let a = track_squat(&chosen, 4.0, 0.25, 1.0, gravity);
    let b = track_squat(&reference, 4.0, 0.25, 1.0, gravity);
    assert!(b.finite);
    compare(&a, &b)
}

#[test]
fn chosen_settings_agree_with_1ms_capsule_reference_in_contact() {
    // Standing gains, so the squat runs 4 s on the feet without falling.
    let a = agreement(12.0, true, |_| {});
    println!("chosen vs 1 ms capsules, in contact: {a:?}");
    assert!(a.rms_joint < 0.01, "{a:?}");
    assert!(a.max_joint < 0.1, "{a:?}");
    assert!(a.max_pelvis < 0.1, "{a:?}");
}

#[test]
fn chosen_settings_agree_in_flight_with_running_gains() {
    let a = agreement(1.0, false, |_| {});
    println!("chosen vs 1 ms, running gains, no gravity: {a:?}");
    assert!(a.rms_joint < 0.002, "{a:?}");
    assert!(a.max_joint < 0.01, "{a:?}");
}

#[test]
fn explicit_euler_at_5ms_fails_the_same_check() {
    // The check can fail: semi-implicit Euler cannot integrate the stiff servo damping at
    // 5 ms and the robot falls.
    let a = agreement(12.0, true, |c| c.sim.integrator = Integrator::Euler);
    println!("euler 5 ms: {a:?}");
    assert!(a.rms_joint > 0.01, "{a:?}");
}
