//! The stack's parts against the real MuJoCo scene and the real clarabel solver.
use chase_autonomy::bench::{follow_path, zigzag_path};
use chase_autonomy::command::VelocityDriven;
use chase_autonomy::course::{Course, KinematicRobot, Obstacle, COURSE_FORMAT};
use chase_autonomy::geometry::{BodyCommand, Pose2};
use chase_autonomy::lidar::Lidar;
use chase_autonomy::map::OccupancyMap;
use chase_autonomy::mpc::{CbfMpc, ResponseModel};
use chase_autonomy::poisson::{Forcing, PoissonSafety};
use chase_autonomy::runner::{run_course, StackConfig};
use rand::SeedableRng;

fn course(obstacles: Vec<Obstacle>, length: f64) -> Course {
    Course {
        format: COURSE_FORMAT,
        name: "test".into(),
        length,
        goal_radius: 0.5,
        obstacle_height: 1.6,
        obstacles,
    }
}

/// The G1 stack config's text (`configs/autonomy/g1.toml`).
fn g1_text() -> String {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/autonomy/g1.toml"
    ))
    .unwrap()
}

/// The error of g1.toml with the value of its one `key = ...` line replaced by `bad` (the
/// old value left behind a comment mark).
fn g1_refusal(key: &str, bad: &str) -> String {
    let text = g1_text().replace(&format!("{key} = "), &format!("{key} = {bad} #"));
    StackConfig::parse(&text, "g1.toml")
        .unwrap_err()
        .to_string()
}

/// Lidar frames folded into a map with the robot at the origin.
fn sensed_map(c: &Course, frames: usize) -> (OccupancyMap, KinematicRobot) {
    let stack = StackConfig::default();
    let mut robot = KinematicRobot::new(c).unwrap();
    let mut lidar = Lidar::new(stack.lidar.clone());
    let mut map = OccupancyMap::new(stack.map.clone(), 0.0, 0.0).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
    let mut pts = vec![];
    for _ in 0..frames {
        let (o, r) = robot.scene.lidar_frame();
        lidar.scan(
            &robot.scene.model,
            &mut robot.scene.data,
            o,
            r,
            robot.scene.body as i32,
            &mut rng,
            &mut pts,
        );
        map.update(&pts, 0.1);
    }
    (map, robot)
}

#[test]
fn a_post_in_mujoco_appears_in_the_map_at_its_cells() {
    let c = course(
        vec![Obstacle::Post {
            x: 2.0,
            y: 0.5,
            radius: 0.3,
        }],
        10.0,
    );
    let (map, _) = sensed_map(&c, 5);
    // The visible face of the post is occupied.
    assert!(map.is_occupied_at(1.72, 0.5) || map.is_occupied_at(1.75, 0.45));
    let n = map.frame.n;
    let mut count = 0;
    for j in 0..n {
        for i in 0..n {
            if map.occupied[j * n + i] {
                count += 1;
                let (x, y) = map.frame.center(i, j);
                let d = c.obstacles[0].distance(x, y);
                assert!(
                    d < 0.25,
                    "occupied cell ({x:.2}, {y:.2}) is {d:.2} m from the post"
                );
            }
        }
    }
    assert!(count >= 5, "only {count} occupied cells");
    assert!(!map.is_occupied_at(2.0, -1.5));
}

#[test]
fn mpc_returns_the_nominal_command_without_obstacles() {
    let c = course(vec![], 10.0);
    let (map, _) = sensed_map(&c, 2);
    let stack = StackConfig::default();
    let mut h = PoissonSafety::new(stack.poisson.clone(), map.frame);
    h.solve(&map, Forcing::AverageFlux);
    let mut mpc = CbfMpc::new(stack.mpc.clone());
    let nominal = BodyCommand {
        vx: 1.0,
        vy: 0.1,
        wz: 0.0,
    };
    let out = mpc.solve(&h, Pose2::default(), nominal);
    assert!(out.solved);
    let u = nominal.to_world(0.0);
    for r in 0..3 {
        assert!((out.u0[r] - u[r]).abs() < 1e-3, "{:?} vs {u:?}", out.u0);
    }
}

#[test]
fn mpc_slows_or_turns_in_front_of_a_wall_and_keeps_h_nonnegative() {
    let h = wall_across(1.2);
    let stack = StackConfig::default();
    assert!(h.value(0.0, 0.0, 0.0) > 0.0);
    let mut mpc = CbfMpc::new(stack.mpc.clone());
    let nominal = BodyCommand {
        vx: 3.0,
        vy: 0.0,
        wz: 0.0,
    };
    let mut out = mpc.solve(&h, Pose2::default(), nominal);
    for _ in 0..5 {
        out = mpc.solve(&h, Pose2::default(), nominal);
    }
    println!("{out:?}");
    assert!(out.solved);
    assert!(out.u0[0] < 2.0, "did not slow down: {:?}", out.u0);
    assert!(
        out.min_h_pred >= -0.02,
        "h along the horizon {}",
        out.min_h_pred
    );
}

/// `h` solved for `obstacles` on a 10 m course, sensed from the origin.
fn sensed_safety(obstacles: Vec<Obstacle>) -> PoissonSafety {
    let (map, _) = sensed_map(&course(obstacles, 10.0), 5);
    let mut h = PoissonSafety::new(StackConfig::default().poisson.clone(), map.frame);
    h.solve(&map, Forcing::AverageFlux);
    h
}

/// `h` solved for a 6 m wall across the path at `x`, sensed from the origin.
fn wall_across(x: f64) -> PoissonSafety {
    sensed_safety(vec![Obstacle::Wall {
        from: [x, -3.0],
        to: [x, 3.0],
        thickness: 0.2,
    }])
}

#[test]
fn a_lagging_robot_is_braked_harder_than_one_that_answers_at_once() {
    // The same pose and nominal, 2 m/s toward a wall: a robot that already moves at 2 m/s
    // and answers with a 0.5 s lag coasts toward the wall, so the MPC commands a lower
    // forward speed for it than for the immediate single integrator.
    let h = wall_across(2.0);
    let nominal = BodyCommand {
        vx: 2.0,
        vy: 0.0,
        wz: 0.0,
    };
    let mut cfg = StackConfig::default().mpc;
    let mut immediate = CbfMpc::new(cfg.clone());
    cfg.response = ResponseModel {
        gains: [1.0, 1.0, 1.0],
        lag_s: 0.5,
    };
    let mut lagging = CbfMpc::new(cfg);
    let start = Pose2::default();
    let cruise = BodyCommand {
        vx: 2.0,
        ..BodyCommand::default()
    };
    for _ in 0..1000 {
        lagging.observe_sent(cruise, 0.0, 0.01);
    }
    let v = lagging.model_velocity();
    assert!((v[0] - 2.0).abs() < 1e-3, "model velocity {v:?}");
    let (mut a, mut b) = (
        immediate.solve(&h, start, nominal),
        lagging.solve(&h, start, nominal),
    );
    for _ in 0..3 {
        a = immediate.solve(&h, start, nominal);
        b = lagging.solve(&h, start, nominal);
    }
    println!("immediate {a:?}\nlagging {b:?}");
    assert!(a.solved && b.solved);
    assert!(
        b.u0[0] < a.u0[0] - 0.2,
        "the lag-aware MPC must brake harder: {} vs {}",
        b.u0[0],
        a.u0[0]
    );
}

#[test]
fn the_identity_response_model_is_the_single_integrator() {
    // gains 1 and no lag: the model velocity is the last command itself.
    let mut mpc = CbfMpc::new(StackConfig::default().mpc);
    let u = BodyCommand {
        vx: 1.5,
        vy: -0.3,
        wz: 0.2,
    };
    mpc.observe_sent(u, 0.7, 0.01);
    let w = u.to_world(0.7);
    let v = mpc.model_velocity();
    for r in 0..3 {
        assert!((v[r] - w[r]).abs() < 1e-12, "{v:?} vs {w:?}");
    }
    // A lateral gain of 0.5 at heading 90 degrees halves the world-x component.
    let m = ResponseModel {
        gains: [1.0, 0.5, 1.0],
        lag_s: 0.0,
    };
    let g = m.world_gain(std::f64::consts::FRAC_PI_2);
    assert!((g[0][0] - 0.5).abs() < 1e-12 && (g[1][1] - 1.0).abs() < 1e-12);
    assert!(m.check().is_ok());
    assert!(ResponseModel {
        gains: [1.0, 0.0, 1.0],
        lag_s: 0.0
    }
    .check()
    .is_err());
}

#[test]
fn an_infeasible_start_still_returns_a_command() {
    let c = course(
        vec![Obstacle::Post {
            x: 0.9,
            y: 0.0,
            radius: 0.3,
        }],
        10.0,
    );
    let (map, _) = sensed_map(&c, 5);
    let stack = StackConfig::default();
    let mut h = PoissonSafety::new(stack.poisson.clone(), map.frame);
    h.solve(&map, Forcing::AverageFlux);
    // Start inside the inflated obstacle (h < 0) with velocity limits too tight to raise h
    // at the CBF's rate: the CBF rows cannot hold, only the slack makes the QP feasible.
    let start = Pose2 {
        x: 0.65,
        y: 0.0,
        yaw: 0.0,
    };
    assert!(h.value(start.x, start.y, start.yaw) < -0.3);
    let mut cfg = stack.mpc.clone();
    cfg.limits = chase_autonomy::geometry::VelocityLimits {
        vx: [-0.01, 0.01],
        vy: 0.01,
        wz: 0.01,
        turn_accel: 0.0,
    };
    let mut mpc = CbfMpc::new(cfg);
    let out = mpc.solve(
        &h,
        start,
        BodyCommand {
            vx: 2.0,
            vy: 0.0,
            wz: 0.0,
        },
    );
    println!("{out:?}");
    assert!(out.u0.iter().all(|x| x.is_finite()));
    assert!(out.solved, "the slack keeps the QP feasible");
    assert!(
        out.max_slack > 1e-6,
        "the slack must be what made it feasible"
    );
}

/// A 12 m course with a post near the line at 4 m and a wall across most of it at 8 m.
fn post_and_wall() -> Course {
    course(
        vec![
            Obstacle::Post {
                x: 4.0,
                y: 0.1,
                radius: 0.2,
            },
            Obstacle::Wall {
                from: [8.0, -5.0],
                to: [8.0, 0.3],
                thickness: 0.2,
            },
        ],
        12.0,
    )
}

#[test]
fn a_short_course_runs_end_to_end_and_collides_without_the_safety_layer() {
    let c = post_and_wall();
    let stack = StackConfig::default();
    let on = run_course(&c, &stack, 2.0, true, 0, false).unwrap();
    println!(
        "on: success {} clearance {:.3} min h {:.3}",
        on.success, on.min_clearance, on.min_h
    );
    assert!(on.success && on.collision_ticks == 0 && on.min_clearance > 0.0);
    let off = run_course(&c, &stack, 2.0, false, 0, false).unwrap();
    assert!(off.collision_ticks > 0, "the unfiltered run must collide");
}

#[test]
fn the_kinematic_stand_in_moves_exactly_with_the_command() {
    let c = course(vec![], 10.0);
    let mut r = KinematicRobot::new(&c).unwrap();
    r.command(BodyCommand {
        vx: 1.0,
        vy: 0.0,
        wz: 0.5,
    });
    for _ in 0..100 {
        r.advance(0.01);
    }
    // A circle of radius 2 m: after 1 s the heading is 0.5 rad.
    let p = r.pose();
    assert!((p.yaw - 0.5).abs() < 1e-12);
    assert!(
        (p.x - 2.0 * 0.5f64.sin()).abs() < 1e-9 && (p.y - 2.0 * (1.0 - 0.5f64.cos())).abs() < 1e-9
    );
}

#[test]
fn p_control_follows_a_250_m_zigzag_path() {
    let r = follow_path(&StackConfig::default(), zigzag_path(7), 3.0, 7).unwrap();
    println!("{r:?}");
    assert!(r.finished && (r.length - 250.0).abs() < 1.0);
    assert!(r.max_lateral < 0.6, "{r:?}");
}

#[test]
fn bad_course_input_is_named() {
    let c = course(
        vec![Obstacle::Post {
            x: 0.3,
            y: 0.0,
            radius: 0.2,
        }],
        10.0,
    );
    let err = Course::parse(&c.to_toml(), "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.toml") && err.contains("obstacles[0] overlaps the start"),
        "{err}"
    );
    let text = course(vec![], 10.0)
        .to_toml()
        .replace("goal_radius", "goal_radious");
    let err = Course::parse(&text, "typo.toml").unwrap_err().to_string();
    assert!(err.contains("goal_radious"), "{err}");
    let stack =
        std::fs::read_to_string(chase_env::config::repo_root().join("configs/autonomy/stack.toml"))
            .unwrap();
    let err = StackConfig::parse(
        &stack.replace("resolution = 0.1", "resolution = 0.0"),
        "stack.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("map.resolution"), "{err}");
    let err = StackConfig::parse(&stack.replace("[lidar]", "[lidar]\nfov = 3"), "stack.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("fov"), "{err}");
}

/// Four walls around (cx, 0), half size `h`; `door` leaves a 1.2 m gap in the near wall.
fn box_around(cx: f64, h: f64, door: bool) -> Vec<Obstacle> {
    let wall = |from: [f64; 2], to: [f64; 2]| Obstacle::Wall {
        from,
        to,
        thickness: 0.2,
    };
    let mut w = vec![
        wall([cx - h, h], [cx + h, h]),
        wall([cx - h, -h], [cx + h, -h]),
        wall([cx + h, -h], [cx + h, h]),
    ];
    if door {
        w.push(wall([cx - h, -h], [cx - h, -0.6]));
        w.push(wall([cx - h, 0.6], [cx - h, h]));
    } else {
        w.push(wall([cx - h, -h], [cx - h, h]));
    }
    w
}

#[test]
fn a_walled_in_goal_is_a_failure_with_its_reason() {
    let mut walled = course(box_around(10.0, 2.0, false), 10.0);
    walled.goal_radius = 0.5;
    assert!(!walled.goal_reachable());
    let with_door = course(box_around(10.0, 2.0, true), 10.0);
    assert!(with_door.goal_reachable());
    assert!(course(vec![], 10.0).goal_reachable());
    let stack = StackConfig::default();
    let r = run_course(&walled, &stack, 2.0, true, 0, false).unwrap();
    assert!(!r.success && !r.reached_goal, "{r:?}");
    assert_eq!(r.failure.as_deref(), Some("goal unreachable"));
    // Passing the goal's distance along the path beside the box is not reaching it.
    let p = walled.length;
    assert!(r.time > p / 2.0, "ended at {:.1} s", r.time);
}

#[test]
fn an_open_course_succeeds_with_no_failure_reason() {
    let c = course(vec![], 10.0);
    let r = run_course(&c, &StackConfig::default(), 2.0, true, 0, false).unwrap();
    assert!(r.success && r.reached_goal && r.failure.is_none(), "{r:?}");
}

#[test]
fn a_course_with_a_non_finite_or_far_obstacle_is_refused_by_key() {
    let text = |x: &str| {
        format!(
            "format = 1\nname = \"t\"\nlength = 10.0\ngoal_radius = 0.5\nobstacle_height = 1.0\n\n[[obstacles]]\nkind = \"post\"\nx = {x}\ny = 0.0\nradius = 0.2\n"
        )
    };
    assert!(Course::parse(&text("5.0"), "c.toml").is_ok());
    for x in ["nan", "inf", "1e9"] {
        let e = Course::parse(&text(x), "c.toml").unwrap_err().to_string();
        assert!(
            e.contains("c.toml") && e.contains("obstacles[0].x"),
            "{x}: {e}"
        );
    }
    // A wall of no length (MuJoCo cannot build it) and a goal region wider than the
    // course (success at the start) are refused by what they are.
    let wall = "format = 1\nname = \"t\"\nlength = 10.0\ngoal_radius = 0.5\nobstacle_height = 1.0\n\n[[obstacles]]\nkind = \"wall\"\nfrom = [5.0, 1.0]\nto = [5.0, 1.0]\nthickness = 0.2\n";
    let e = Course::parse(wall, "c.toml").unwrap_err().to_string();
    assert!(
        e.contains("c.toml") && e.contains("obstacles[0]: a wall"),
        "{e}"
    );
    let wide = text("5.0").replace("goal_radius = 0.5", "goal_radius = 1e308");
    let e = Course::parse(&wide, "c.toml").unwrap_err().to_string();
    assert!(e.contains("goal_radius"), "{e}");
}

#[test]
fn a_map_too_large_to_allocate_is_refused_by_key() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/autonomy/stack.toml"
    ))
    .unwrap();
    assert!(text.contains("size_m = 8.0"));
    StackConfig::parse(&text, "stack.toml").unwrap();
    let e = StackConfig::parse(
        &text.replace("size_m = 8.0", "size_m = 10000.0"),
        "stack.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("stack.toml") && e.contains("map.size_m") && e.contains("at most 1000"),
        "{e}"
    );
}

/// With the turning envelope the MPC's yaw rate stays within `turn_accel / v` in open
/// space, at the nominal's speed and, while the lag still carries a run, after a brake.
#[test]
fn the_mpc_turns_within_the_turning_envelope() {
    let c = course(vec![], 10.0);
    let (map, _) = sensed_map(&c, 2);
    let stack = StackConfig::default();
    let mut h = PoissonSafety::new(stack.poisson.clone(), map.frame);
    h.solve(&map, Forcing::AverageFlux);
    let mut cfg = stack.mpc.clone();
    cfg.limits.wz = 0.75;
    cfg.limits.turn_accel = 1.5;
    cfg.response.lag_s = 0.5;
    let run = BodyCommand {
        vx: 3.0,
        vy: 0.0,
        wz: 0.75,
    };
    let mut mpc = CbfMpc::new(cfg.clone());
    let out = mpc.solve(&h, Pose2::default(), run);
    assert!(out.solved);
    assert!((out.u0[2] - 0.5).abs() < 1e-3, "{:?}", out.u0);
    // The same MPC after 3 s at 3 m/s: a brake to 0.5 m/s still turns at 0.5 rad/s.
    for _ in 0..300 {
        mpc.observe_sent(BodyCommand { wz: 0.0, ..run }, 0.0, 0.01);
    }
    let brake = BodyCommand { vx: 0.5, ..run };
    let out = mpc.solve(&h, Pose2::default(), brake);
    assert!(out.solved && out.u0[2] <= 0.5 + 1e-3, "{:?}", out.u0);
    // Standing still the brake turns at the yaw-rate limit.
    let mut still = CbfMpc::new(cfg.clone());
    let out = still.solve(&h, Pose2::default(), brake);
    assert!((out.u0[2] - 0.75).abs() < 1e-2, "{:?}", out.u0);
    // Without the envelope the run turns at 0.75.
    cfg.limits.turn_accel = 0.0;
    let out = CbfMpc::new(cfg).solve(&h, Pose2::default(), run);
    assert!((out.u0[2] - 0.75).abs() < 1e-2, "{:?}", out.u0);
    let text = g1_text();
    let e = StackConfig::parse(&text.replace("turn_accel = ", "turn_accel = -1"), "g1.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("mpc.limits"), "{e}");
}

/// The G1 config asks the policy set for a hold on its switch down; a negative,
/// non-finite or endless (over 10 s) hold is refused by key, and a config without the key
/// has none.
#[test]
fn the_gait_switch_hold_is_read_and_checked() {
    let text = g1_text();
    let g1 = StackConfig::parse(&text, "g1.toml").unwrap();
    assert_eq!(g1.control.gait_switch_hold_s, Some(1.5));
    for bad in ["-1.0", "nan", "1e300"] {
        let e = StackConfig::parse(
            &text.replace(
                "gait_switch_hold_s = 1.5",
                &format!("gait_switch_hold_s = {bad}"),
            ),
            "g1.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("control.gait_switch_hold_s"), "{e}");
    }
    let without = text.replace("gait_switch_hold_s = 1.5\n", "");
    assert_eq!(
        StackConfig::parse(&without, "g1.toml")
            .unwrap()
            .control
            .gait_switch_hold_s,
        None
    );
}

/// `filter.vx_accel_limit` bounds how fast the sent forward command rises (the trace holds
/// every tenth tick: 0.1 s apart) while its falls pass at once, and the same course still
/// runs without a collision; without the limit the command rises faster somewhere.
#[test]
fn the_forward_rise_limit_bounds_the_sent_command() {
    let c = post_and_wall();
    let largest = |limit: f64| {
        let mut stack = StackConfig::default();
        stack.filter.vx_accel_limit = limit;
        let r = run_course(&c, &stack, 2.0, true, 0, true).unwrap();
        let (mut rise, mut fall) = (0.0f64, 0.0f64);
        for w in r.trace.windows(2) {
            let d = w[1].sent.vx - w[0].sent.vx;
            rise = rise.max(d);
            fall = fall.max(-d);
        }
        (rise, fall, r.collision_ticks)
    };
    let (rise, fall, collisions) = largest(0.5);
    let (free_rise, _, _) = largest(0.0);
    println!("largest rise {rise:.3} (unlimited {free_rise:.3}), fall {fall:.3} per 0.1 s");
    assert!(rise <= 0.5 * 0.1 + 1e-9, "{rise}");
    assert!(free_rise > 0.5 * 0.1, "{free_rise}");
    assert!(fall > rise, "the falls were limited too: {fall} vs {rise}");
    assert_eq!(collisions, 0);
}

#[test]
fn the_braking_limit_holds_the_approach_to_what_the_robot_can_shed() {
    // Without a braking limit the bound is the linear rho h; with a = 1 m/s^2 far from
    // obstacles it is h - dt sqrt(2 a h): an approach of sqrt(2 a h) m/s at most.
    let mut cfg = StackConfig::default().mpc;
    let rho = (-cfg.cbf_rate * cfg.dt).exp();
    for h in [-0.3, 0.1, 2.0, 8.0] {
        let (b, slope) = cfg.cbf_bound().next(h);
        assert!((b - rho * h).abs() < 1e-12 && (slope - rho).abs() < 1e-12);
    }
    cfg.braking_decel = 1.0;
    let bound = cfg.cbf_bound();
    let h_star = 2.0 * cfg.dt * cfg.dt / (1.0 - rho).powi(2);
    for h in [-0.3, 0.1, 0.5 * h_star] {
        assert!((bound.next(h).0 - rho * h).abs() < 1e-12, "h {h}");
    }
    for h in [1.2 * h_star, 4.0] {
        let (b, slope) = bound.next(h);
        let approach = (h - b) / cfg.dt;
        assert!(
            (approach - (2.0 * h).sqrt()).abs() < 1e-9,
            "h {h}: {approach}"
        );
        assert!(b > rho * h && slope > rho && slope < 1.0);
        // The slope is the derivative of the bound.
        let e = 1e-6;
        let num = (bound.next(h + e).0 - bound.next(h - e).0) / (2.0 * e);
        assert!((num - slope).abs() < 1e-6);
    }
    assert_eq!(chase_autonomy::mpc::class_k(4.0, 2.0, 1.0), 8f64.sqrt());
    assert_eq!(chase_autonomy::mpc::class_k(0.2, 2.0, 1.0), 0.4);
    assert_eq!(chase_autonomy::mpc::class_k(-0.2, 2.0, 1.0), -0.4);
}

/// With `control.goal_approach` the sent forward command on the final approach stays under
/// `sqrt(v_arrive^2 + 2 a d)` (d the true distance to the goal, plus the odometry's lag and
/// noise), the open course still reaches its goal, and later than without the profile;
/// the G1 config carries a profile, and a zero or non-finite one is refused by key.
#[test]
fn the_goal_approach_brakes_into_the_goal_region() {
    use chase_autonomy::control::GoalApproach;
    let c = course(vec![], 30.0);
    let mut stack = StackConfig::default();
    let free = run_course(&c, &stack, 3.0, true, 0, true).unwrap();
    let g = GoalApproach {
        arrival_speed: 1.0,
        decel: 1.0,
        turn_share: 0.0,
    };
    stack.control.goal_approach = Some(g);
    let braked = run_course(&c, &stack, 3.0, true, 0, true).unwrap();
    assert!(
        free.success && braked.success,
        "{:?} {:?}",
        free.failure,
        braked.failure
    );
    let mut near_goal = 0;
    for s in &braked.trace {
        let d = (s.pose.x - c.length).hypot(s.pose.y);
        // One odometry period at the sent speed, plus the noise, of slack.
        assert!(
            s.sent.vx <= g.cap(3.0, d + 0.35, 0.0, &stack.mpc.limits) + 1e-3,
            "at {:.2} m from the goal: {}",
            d,
            s.sent.vx
        );
        near_goal += usize::from(d < 2.0);
    }
    assert!(near_goal > 0);
    let last = braked.trace.last().unwrap();
    // Within the goal radius plus one trace period (0.3 m at 3 m/s) and the odometry slack.
    let arrival = g.cap(3.0, c.goal_radius + 0.3 + 0.35, 0.0, &stack.mpc.limits);
    assert!(
        last.sent.vx <= arrival + 1e-3,
        "arrived at {}",
        last.sent.vx
    );
    assert!(free.trace.last().unwrap().sent.vx > 2.9);
    assert!(
        braked.time > free.time + 0.2,
        "{} vs {}",
        braked.time,
        free.time
    );
    let text = g1_text();
    let g1 = StackConfig::parse(&text, "g1.toml").unwrap();
    assert!(g1.control.goal_approach.is_some());
    for bad in ["0.0", "nan"] {
        let e = g1_refusal("arrival_speed", bad);
        assert!(
            e.contains("control.goal_approach") && e.contains("arrival_speed"),
            "{e}"
        );
    }
}

/// With `detour.goal_line_h` the final approach waits for a clear line to the goal: on a
/// course whose last wall stands across the straight line to the goal, the nominal command
/// keeps the detour's side until the robot is past the wall's end, where without it the
/// final approach turns the robot back toward the goal, into the wall, and leaves the
/// rest to the safety layer (more deviation from the nominal command, a lower h). The G1
/// config waits, and a negative or non-finite threshold is refused by key.
#[test]
fn the_final_approach_waits_for_a_clear_line_to_the_goal() {
    let c = course(
        vec![Obstacle::Wall {
            from: [9.0, -5.0],
            to: [9.0, 0.4],
            thickness: 0.2,
        }],
        12.0,
    );
    let mut stack = StackConfig::default();
    let before = run_course(&c, &stack, 2.0, true, 0, true).unwrap();
    stack.detour.goal_line_h = 0.2;
    let waits = run_course(&c, &stack, 2.0, true, 0, true).unwrap();
    assert!(before.success && waits.success);
    // The final approach starts 2 lookaheads (5 m) before the goal, 2 m before the wall.
    let zone = |r: &chase_autonomy::runner::RunResult| {
        let s: Vec<_> = r
            .trace
            .iter()
            .filter(|s| (7.2..8.6).contains(&s.pose.x))
            .collect();
        assert!(!s.is_empty());
        s.iter().map(|s| s.nominal.wz).sum::<f64>() / s.len() as f64
    };
    let (wz_before, wz_waits) = (zone(&before), zone(&waits));
    println!(
        "nominal yaw rate before the wall: {wz_before:.3} / {wz_waits:.3}; deviation {:.3} / {:.3}; min h {:.3} / {:.3}",
        before.mean_deviation, waits.mean_deviation, before.min_h, waits.min_h
    );
    assert!(wz_waits > wz_before, "the detour kept its side");
    assert!(
        waits.mean_deviation < 0.5 * before.mean_deviation,
        "the safety layer steered as much"
    );
    assert!(
        waits.min_h > before.min_h + 0.2,
        "it passed the wall as close"
    );
    let text = g1_text();
    let g1 = StackConfig::parse(&text, "g1.toml").unwrap();
    assert!(g1.detour.goal_line_h > 0.0);
    for bad in ["-1.0", "nan"] {
        let e = g1_refusal("goal_line_h", bad);
        assert!(e.contains("detour.goal_line_h"), "{e}");
    }
}

#[test]
fn at_the_forward_floor_the_mpc_steers_round_a_post_it_would_brake_for() {
    // A post 1.6 m ahead, a little left of the path, and a robot running at 2 m/s under
    // a 0.5 s lag: without the floor the plan brakes; a running policy that cannot go
    // below 1.1 m/s (the set's running range) is planned round the post instead.
    let h = sensed_safety(vec![Obstacle::Post {
        x: 1.6,
        y: 0.1,
        radius: 0.2,
    }]);
    let nominal = BodyCommand {
        vx: 2.0,
        ..BodyCommand::default()
    };
    let mut cfg = StackConfig::default().mpc;
    cfg.response = ResponseModel {
        gains: [1.0, 0.7, 0.9],
        lag_s: 0.5,
    };
    let plan = |floor_on: bool| {
        let mut mpc = CbfMpc::new(chase_autonomy::mpc::MpcConfig {
            plan_at_forward_floor: floor_on,
            ..cfg.clone()
        });
        mpc.set_forward_floor(1.1);
        for _ in 0..200 {
            mpc.observe_sent(nominal, 0.0, 0.01);
        }
        let mut out = mpc.solve(&h, Pose2::default(), nominal);
        for _ in 0..3 {
            out = mpc.solve(&h, Pose2::default(), nominal);
        }
        assert!(out.solved, "{out:?}");
        // A brake to a stop is heard at the floor.
        let mut after = CbfMpc::new(mpc.config.clone());
        after.set_forward_floor(1.1);
        for _ in 0..500 {
            after.observe_sent(BodyCommand::default(), 0.0, 0.01);
        }
        (out.u0, after.model_forward_speed(0.0))
    };
    let (braked, stopped) = plan(false);
    let (steered, floored) = plan(true);
    println!(
        "without the floor {braked:?} (stops at {stopped}), with it {steered:?} (at {floored})"
    );
    assert!(
        braked[0] < 1.1,
        "without the floor the plan brakes: {braked:?}"
    );
    assert!(stopped.abs() < 1e-3, "{stopped}");
    assert!(steered[0] >= 1.1 - 1e-4, "at the floor: {steered:?}");
    assert!(
        steered[1] < -0.1 || steered[2] < -0.1,
        "round the post's right side: {steered:?}"
    );
    assert!((floored - 1.1).abs() < 1e-3, "{floored}");
    // The floor is ignored unless the config asks for it.
    let mut off = CbfMpc::new(cfg);
    off.set_forward_floor(1.1);
    assert_eq!(off.forward_range()[0], 0.0);
}

#[test]
fn the_g1_stack_plans_at_the_floor_and_commits_to_a_side_and_refuses_a_bad_share() {
    let g1 = StackConfig::parse(&g1_text(), "g1.toml").unwrap();
    assert!(g1.mpc.plan_at_forward_floor);
    assert_eq!(g1.detour.side_hysteresis, Some(0.5));
    for bad in ["-0.5", "nan", "1000.0"] {
        let e = g1_refusal("side_hysteresis", bad);
        assert!(e.contains("detour.side_hysteresis"), "{e}");
    }
    let e = StackConfig::parse(
        &g1_text().replace("plan_at_forward_floor = true", "plan_at_forward_floor = 1"),
        "g1.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("plan_at_forward_floor"), "{e}");
}
