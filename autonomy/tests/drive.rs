//! The stack as a training drive (`chase_autonomy::drive`): a robot that moves exactly as
//! the drive commands (the stand-in's motion, at the policy's 50 Hz), started anywhere and
//! facing anywhere, runs the drive's course to its goal without touching an obstacle; one
//! that ignores it hits one; the driven environments spread over the batch; a restart
//! begins the same courses again.
use chase_autonomy::course::CourseKind;
use chase_autonomy::drive::{StackDrive, StackDriveConfig};
use chase_autonomy::runner::StackConfig;
use chase_env::task::drive::{CommandDrive, DriveState};

fn g1_stack() -> StackConfig {
    let path = chase_env::config::resolve(std::path::Path::new("configs/autonomy/g1.toml"));
    StackConfig::load(&path).unwrap()
}

fn config(share: f64) -> StackDriveConfig {
    StackDriveConfig {
        share,
        stack: "configs/autonomy/g1.toml".into(),
        speed: [2.0, 2.0],
        kind: CourseKind::Mixed,
    }
}

/// Exact planar integration of a body-frame twist over `dt` from world pose `p`.
fn integrate(p: [f64; 3], [vx, vy, wz]: [f64; 3], dt: f64) -> [f64; 3] {
    let (dx, dy) = if wz.abs() < 1e-9 {
        (vx * dt, vy * dt)
    } else {
        let (s, c) = (wz * dt).sin_cos();
        (
            (vx * s - vy * (1.0 - c)) / wz,
            (vx * (1.0 - c) + vy * s) / wz,
        )
    };
    let (sy, cy) = p[2].sin_cos();
    [
        p[0] + cy * dx - sy * dy,
        p[1] + sy * dx + cy * dy,
        p[2] + wz * dt,
    ]
}

/// Runs environment 0 of `drive` as a robot that moves exactly as commanded from `start`
/// until its first course ends or `seconds` pass; returns the commands it heard.
fn follow(drive: &StackDrive, start: [f64; 3], seconds: f64) -> Vec<[f64; 3]> {
    let dt = 0.02;
    let (mut pose, mut velocity, mut heard) = (start, [0.0; 3], vec![]);
    drive.start(0);
    let before = drive.outcomes();
    let mut t = 0.0;
    while t < seconds && drive.outcomes().goals == before.goals {
        let c = drive.command(
            0,
            &DriveState {
                time: t,
                pose,
                velocity,
            },
        );
        heard.push(c);
        pose = integrate(pose, c, dt);
        velocity = c;
        t += dt;
        let o = drive.outcomes();
        if o.collisions + o.timeouts > before.collisions + before.timeouts {
            break;
        }
    }
    heard
}

#[test]
fn a_robot_that_follows_the_drive_reaches_its_goal_from_any_start() {
    for (start, seed) in [([0.0, 0.0, 0.0], 1), ([12.0, -40.0, 2.3], 7)] {
        let drive = StackDrive::new(config(1.0), g1_stack(), 1, 0.02, seed).unwrap();
        let heard = follow(&drive, start, 60.0);
        let o = drive.outcomes();
        assert_eq!((o.goals, o.collisions, o.timeouts), (1, 0, 0), "{o:?}");
        // The stack steered and braked: not one command all along.
        let first = heard[0];
        assert!(heard
            .iter()
            .any(|c| (c[1] - first[1]).abs() > 0.1 || (c[2] - first[2]).abs() > 0.1));
        assert!(heard.iter().any(|c| c[0] < 1.9), "never slowed down");
        // A restart under the same epoch begins the same course: the same commands.
        drive.restart(0);
        assert!(
            follow(&drive, start, 60.0) == heard,
            "another course after the restart"
        );
        assert_eq!(drive.outcomes().goals, 2);
    }
}

#[test]
fn a_robot_that_ignores_the_drive_ends_its_course_at_an_obstacle() {
    // Straight on at 2 m/s whatever it hears: a mixed course has a wall or posts on the
    // path, and the shadow touches one.
    let drive = StackDrive::new(config(1.0), g1_stack(), 1, 0.02, 3).unwrap();
    let (mut pose, dt) = ([0.0, 0.0, 0.0], 0.02);
    drive.start(0);
    for k in 0..2000 {
        let state = DriveState {
            time: k as f64 * dt,
            pose,
            velocity: [2.0, 0.0, 0.0],
        };
        drive.command(0, &state);
        pose = integrate(pose, [2.0, 0.0, 0.0], dt);
        if drive.outcomes().collisions > 0 {
            break;
        }
    }
    let o = drive.outcomes();
    assert_eq!((o.collisions, o.goals), (1, 0), "{o:?}");
}

#[test]
fn the_driven_environments_spread_over_the_batch() {
    let c = config(0.25);
    let driven: Vec<usize> = (0..16).filter(|&i| c.drives(i)).collect();
    assert_eq!(driven, [3, 7, 11, 15]);
    assert!((0..10).all(|i| config(1.0).drives(i)));
    let stack = g1_stack();
    assert!(config(0.25).check(&stack, 4).is_ok());
    assert_eq!(config(0.0).check(&stack, 4).unwrap_err().0, "share");
    // 0.25 of 3 environments is none of them.
    assert_eq!(config(0.25).check(&stack, 3).unwrap_err().0, "share");
    let fast = StackDriveConfig {
        speed: [2.0, 4.0],
        ..config(0.5)
    };
    assert_eq!(fast.check(&stack, 4).unwrap_err().0, "speed");
    // 100 Hz control over a 30 Hz policy: the shadow's clock would drift.
    assert!(StackDrive::new(config(1.0), stack.clone(), 1, 1.0 / 30.0, 1).is_err());
    assert!(StackDrive::new(config(1.0), stack, 1, 0.02, 1).is_ok());
}
