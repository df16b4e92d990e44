//! The synthetic gait (the no-LAFAN fixture of the running-task tests): a valid library,
//! periodic under the mirror, continuous when evaluated, the stance foot planted and flat,
//! the swing foot above the floor, every joint inside its range.
use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::synthetic_gait::{synthetic_library, SyntheticGaitConfig, SyntheticRun};
use chase_env::Robot;
use mujoco_sys::Data;

/// Lowest geom point of each foot and the foot bodies' positions at configuration `q`.
fn feet(robot: &Robot, d: &mut Data, q: &[f64]) -> ([f64; 2], [[f64; 3]; 2]) {
    let m = &robot.model;
    d.qpos_mut().copy_from_slice(q);
    d.kinematics(m);
    let low = |side: usize| {
        robot.foot_geoms[side]
            .iter()
            .map(|&g| d.geom_xpos()[3 * g + 2] - m.geom_size()[3 * g])
            .fold(f64::INFINITY, f64::min)
    };
    let pos = |side: usize| {
        let b = robot.foot_bodies[side];
        [d.xpos()[3 * b], d.xpos()[3 * b + 1], d.xpos()[3 * b + 2]]
    };
    ([low(0), low(1)], [pos(0), pos(1)])
}

#[test]
fn the_library_is_valid_and_survives_a_round_trip() {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &[3.5, 2.5, 3.0]);
    lib.check(&robot, "synthetic").unwrap();
    assert_eq!(lib.reference_type, ReferenceType::KinematicRetarget);
    assert_eq!(lib.provenance["source"], "synthetic");
    let speeds: Vec<f64> = lib.gaits.iter().map(|g| g.speed).collect();
    for (s, want) in speeds.iter().zip([2.5, 3.0, 3.5]) {
        assert!((s - want).abs() < 1e-9, "{speeds:?}");
    }
    let path = std::env::temp_dir().join(format!("chase-synth-{}.json", std::process::id()));
    lib.save(&path).unwrap();
    assert_eq!(GaitLibrary::load(&path, &robot).unwrap(), lib);
    // The lookup is by speed: a speed its step does not make, a negative one and a second
    // gait at the same speed are refused by gait.
    for speed in [2.0, -1e308] {
        let mut bad = lib.clone();
        bad.gaits[0].speed = speed;
        let e = bad.check(&robot, "spoiled").unwrap_err().to_string();
        assert!(
            e.contains("gaits[0]: speed") && e.contains("spoiled"),
            "{e}"
        );
    }
    let mut twice = lib.clone();
    twice.gaits[1] = twice.gaits[0].clone();
    let e = twice.check(&robot, "spoiled").unwrap_err().to_string();
    assert!(e.contains("two gaits at 2.500"), "{e}");
    let _ = std::fs::remove_file(&path);
    for g in &lib.gaits {
        println!(
            "gait {:.2} m/s: step {:.3} m, fit error {:.2e} m / {:.2e} rad",
            g.speed, g.step_length, g.fit_error.0, g.fit_error.1
        );
        assert_eq!(g.report["source"], "synthetic");
        assert!(
            g.fit_error.0 < 0.01 && g.fit_error.1 < 0.02,
            "{:?}",
            g.fit_error
        );
        // Half-periodic under the mirror: q_N = Mirror(q_0) + L e_x, v_N = Mirror(v_0).
        let (q0, qn) = (&g.nodes.q[0], g.nodes.q.last().unwrap());
        let mut m = q0.clone();
        robot.mirror.qpos(q0, &mut m);
        m[0] += g.step_length;
        assert!(m.iter().zip(qn).all(|(a, b)| (a - b).abs() < 1e-12));
        let jump = g.boundary_jump(&robot.mirror, &lib.frame_partners());
        assert!(
            jump < 1e-6,
            "joint jump {jump} at a domain or half-stride boundary"
        );
        let all_finite = g
            .nodes
            .q
            .iter()
            .chain(&g.nodes.v)
            .flatten()
            .all(|x| x.is_finite());
        assert!(all_finite);
    }
}

#[test]
fn the_stance_foot_is_planted_and_the_swing_foot_clears_the_floor() {
    let robot = Robot::load_default().unwrap();
    let mut d = Data::new(&robot.model);
    for speed in [2.5, 3.0, 3.5] {
        let cfg = SyntheticGaitConfig::at_speed(speed);
        let run = SyntheticRun::new(&robot, cfg);
        let step = run.step_duration();
        let stance_speed = (run.qpos(cfg.t_single)[0] - run.qpos(0.0)[0]) / cfg.t_single;
        println!(
            "{speed} m/s: hip pitch {:.3} + {:.3} sin, pelvis at {stance_speed:.2} m/s in single support",
            run.hip_mean(),
            run.hip_amplitude()
        );
        let (_, start) = feet(&robot, &mut d, &run.qpos(0.0));
        let mut lowest_swing = f64::INFINITY;
        let mut lowest_flight = f64::INFINITY;
        // Two steps: left stance, then right stance (the mirror).
        for k in 0..=160 {
            let t = k as f64 / 80.0 * step;
            let q = run.qpos(t);
            for (i, &x) in robot.qpos_adr.iter().enumerate() {
                let [lo, hi] = robot.joint_range[i];
                assert!(
                    q[x] >= lo && q[x] <= hi,
                    "{speed} m/s, t {t:.3}: {} = {} outside [{lo}, {hi}]",
                    robot.joint_names[i],
                    q[x]
                );
            }
            let (low, pos) = feet(&robot, &mut d, &q);
            let ts = t % step;
            let stance = (t / step) as usize % 2;
            if ts < cfg.t_single && k < 160 {
                // The stance foot is where it touched down, flat on the floor.
                let p0 = if stance == 0 {
                    start[0]
                } else {
                    let (_, p) = feet(&robot, &mut d, &run.qpos(step));
                    p[1]
                };
                for i in 0..3 {
                    assert!(
                        (pos[stance][i] - p0[i]).abs() < 1e-9,
                        "{speed} m/s, t {t:.3}: stance foot moved"
                    );
                }
                assert!(
                    low[stance].abs() < 2e-3,
                    "{speed} m/s, t {t:.3}: sole at {low:?}"
                );
                lowest_swing = lowest_swing.min(low[1 - stance]);
            } else if ts > 0.0 {
                lowest_flight = lowest_flight.min(low[0].min(low[1]));
            }
        }
        println!(
            "  lowest swing sole {lowest_swing:.3} m, lowest sole in flight {lowest_flight:.4} m"
        );
        assert!(
            lowest_swing > 0.005,
            "{speed} m/s: swing foot at {lowest_swing}"
        );
        assert!(
            lowest_flight > -1e-3,
            "{speed} m/s: a foot below the floor in flight"
        );
    }
}

#[test]
fn velocities_are_the_derivative_of_the_configurations() {
    let robot = Robot::load_default().unwrap();
    let run = SyntheticRun::new(&robot, SyntheticGaitConfig::default());
    let m = &robot.model;
    let h = 1e-4;
    for k in 0..40 {
        let t = k as f64 * 0.0173;
        let v = run.qvel(t);
        let mut fd = vec![0.0; m.nv()];
        mujoco_sys::differentiate_pos(m, &mut fd, 2.0 * h, &run.qpos(t - h), &run.qpos(t + h));
        for i in 0..m.nv() {
            assert!(
                (v[i] - fd[i]).abs() < 0.01 * (1.0 + fd[i].abs()),
                "t {t}, dof {i}: {} vs {}",
                v[i],
                fd[i]
            );
        }
    }
    // The mean forward speed over a step is the gait's.
    let (a, b) = (run.qpos(0.05), run.qpos(0.05 + run.step_duration()));
    assert!(((b[0] - a[0]) / run.step_duration() - 3.0).abs() < 1e-9);
}
