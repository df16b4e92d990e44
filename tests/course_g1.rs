//! The G1 on obstacle courses (`chase_agents::course_g1`): the committed running policy of
//! the headline campaign (1.1-3.7 m/s, yaw rate +-0.75 rad/s: it steers) driven through the
//! autonomy stack's runner in a scene that holds the course's
//! obstacles. It reaches the goal of an open course; it collides with a wall across its
//! path when the safety layer is off (a collision is any contact between any robot geom
//! and an obstacle); its lidar never sees its own body.
use chase_agents::course_g1::G1CourseRobot;
use chase_agents::policy_set::PolicySet;
use chase_autonomy::course::{Course, Obstacle, COURSE_FORMAT};
use chase_autonomy::course_robot::CourseRobot;
use chase_autonomy::lidar::Lidar;
use chase_autonomy::runner::{run_course_on, StackConfig};
use chase_env::config::repo_root;
use chase_env::{Robot, RobotConfig};
use rand::SeedableRng;

/// The headline set's running policy (the single-speed 3.6 m/s policies cannot steer:
/// they trained on yaw rates within +-0.05 rad/s). The session-3 `checkpoints/running`
/// follows about 3 % of a lateral command, drifted 1.03 m sideways over this 15 m course
/// and ran past its 0.75 m goal circle.
const POLICY: &str = "checkpoints/running-slew-std/policy.pt";
const SPEED: f64 = 3.0;

fn course(length: f64, obstacles: Vec<Obstacle>) -> Course {
    Course {
        format: COURSE_FORMAT,
        name: "test".into(),
        length,
        goal_radius: 0.75,
        obstacle_height: 1.6,
        obstacles,
    }
}

fn setup() -> (RobotConfig, PolicySet, StackConfig) {
    let config = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    let plain = Robot::build(config.clone()).unwrap();
    let set = PolicySet::load(&repo_root().join(POLICY), &plain).unwrap();
    let stack = StackConfig::load(&repo_root().join("configs/autonomy/g1.toml")).unwrap();
    (config, set, stack)
}

#[test]
fn the_g1_runs_an_open_course_to_its_goal() {
    let (config, set, stack) = setup();
    let c = course(15.0, vec![]);
    let mut robot = G1CourseRobot::new(&set, config, &c, SPEED, None, 0).unwrap();
    let (r, _) = run_course_on(&mut robot, &c, &stack, SPEED, false, 0, false, None).unwrap();
    assert!(!r.fell, "fell at {:.2} s", r.time);
    assert!(r.success, "{:?} after {:.2} s", r.failure, r.time);
    assert!(
        r.mean_speed > 2.5 && r.mean_speed < 3.5,
        "mean speed {:.2} m/s at a {SPEED} m/s command",
        r.mean_speed
    );
    // The legs are measured. (The -5 mm bar of a committed policy is the sim-to-sim
    // suite's; this campaign checkpoint dips to -8 mm here, which its README reports.)
    let leg = r.leg_clearance.expect("the G1 measures its legs");
    assert!(
        leg.is_finite() && leg > -0.02,
        "leg clearance {:.1} mm",
        1e3 * leg
    );
    assert!(r.stage_seconds.robot > 0.0);
}

#[test]
fn a_wall_across_the_path_is_a_collision_without_the_safety_layer() {
    let (config, set, stack) = setup();
    let wall = Obstacle::Wall {
        from: [4.0, -3.0],
        to: [4.0, 3.0],
        thickness: 0.2,
    };
    let c = course(10.0, vec![wall]);
    let mut robot = G1CourseRobot::new(&set, config, &c, SPEED, None, 0).unwrap();
    let (r, _) = run_course_on(&mut robot, &c, &stack, SPEED, false, 0, false, None).unwrap();
    assert!(r.collision_ticks > 0, "{r:?}");
    assert!(!r.success);
    assert!(r.min_clearance <= 0.0, "clearance {:.3}", r.min_clearance);
}

#[test]
fn the_lidar_sees_the_obstacles_and_not_the_robot() {
    let (config, set, stack) = setup();
    let post = Obstacle::Post {
        x: 3.0,
        y: 0.0,
        radius: 0.2,
    };
    let c = course(10.0, vec![post]);
    let mut robot = G1CourseRobot::new(&set, config, &c, SPEED, None, 0).unwrap();
    let mut lidar = Lidar::new(stack.lidar.clone());
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    let mut points = vec![];
    robot.scan(&mut lidar, &mut rng, &mut points);
    let above: Vec<&[f64; 3]> = points.iter().filter(|p| p[2] > 0.1).collect();
    assert!(!above.is_empty(), "no hit above the floor");
    for p in &above {
        // Every hit above the floor lies on the post (2.8 m ahead), none on the robot.
        let d = (p[0] - 3.0).hypot(p[1]) - 0.2;
        assert!(d.abs() < 0.1, "a hit {:?} off the post ({d:.3} m)", p);
    }
}
