//! Sweeps simulator settings against a 1 ms reference on the squat motion (see
//! `chase_env::agreement`). `cargo run --release -p chase-env --example agreement_sweep`
use chase_env::agreement::{compare, track_squat};
use chase_env::config::{FootCollision, Integrator, RobotConfig};
use chase_env::Robot;
fn main() {
    let base = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    let make = |dt: f64, integ: Integrator, feet: FootCollision, gain: f64| {
        let mut c = base.clone();
        c.sim.timestep = dt;
        c.sim.integrator = integ;
        c.collision.feet = feet;
        c.pd.gain_scale = gain;
        Robot::build(c).unwrap()
    };
    for (gain, gravity, amp) in [(1.0, false, 0.3), (12.0, true, 0.25)] {
        for feet in [FootCollision::CornerSpheres, FootCollision::Capsules] {
            let reference = track_squat(
                &make(0.001, Integrator::Implicitfast, feet, gain),
                4.0,
                amp,
                1.0,
                gravity,
            );
            for (dt, integ) in [
                (0.002, Integrator::Implicitfast),
                (0.004, Integrator::Implicitfast),
                (0.005, Integrator::Implicitfast),
                (0.005, Integrator::Euler),
                (0.02 / 3.0, Integrator::Implicitfast),
                (0.01, Integrator::Implicitfast),
            ] {
                let t = track_squat(&make(dt, integ, feet, gain), 4.0, amp, 1.0, gravity);
                let a = compare(&t, &reference);
                println!(
                    "gain {gain:>4} gravity {gravity:<5} feet {feet:?} dt {dt:.4} {integ:?}: rms {:.4} max {:.4} pelvis {:.4} finite {}",
                    a.rms_joint, a.max_joint, a.max_pelvis, t.finite
                );
            }
        }
    }
    let r = track_squat(
        &make(
            0.001,
            Integrator::Implicitfast,
            FootCollision::Capsules,
            12.0,
        ),
        4.0,
        0.25,
        1.0,
        true,
    );
    let t = track_squat(
        &make(
            0.005,
            Integrator::Implicitfast,
            FootCollision::CornerSpheres,
            12.0,
        ),
        4.0,
        0.25,
        1.0,
        true,
    );
    let a = compare(&t, &r);
    println!(
        "spheres 5 ms vs capsules 1 ms: rms {:.4} max {:.4} pelvis {:.4}",
        a.rms_joint, a.max_joint, a.max_pelvis
    );
}
