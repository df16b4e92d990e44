//! Policy sets: `policies.toml` loads two exported policies, refuses a range outside what a
//! policy trained on, and the start/stop runner switches between them at the set's
//! thresholds (with hysteresis) as the schedule's command crosses them. The policies are
//! untrained networks with hand-written metadata: this tests the plumbing, not walking.
use chase_agents::export::{export, Deployment, PolicyMetadata, RunningStart, TrainedGait};
use chase_agents::policy_set::PolicySet;
use chase_agents::startstop::{parse_schedule, run_startstop, Start};
use chase_agents::{ActorCriticConfig, Ppo, PpoConfig};
use chase_env::Robot;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("chase-policy-set-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// An untrained policy that claims to have trained on forward commands `vx` with one gait
/// at `speed` (period `period`, phase 0 on `foot`).
fn policy(robot: &Robot, path: &Path, vx: [f64; 2], speed: f64, period: f64, foot: &str) {
    policy_on(robot, path, vx, &[(speed, period)], foot);
}

/// An untrained policy that claims to have trained on forward commands `vx` with the gaits
/// `gaits` (speed, period; phase 0 on `foot`).
fn policy_on(robot: &Robot, path: &Path, vx: [f64; 2], gaits: &[(f64, f64)], foot: &str) {
    let (speed, _) = gaits[0];
    let net = ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: 0.01,
        normalize_observations: false,
    };
    let mut ppo = Ppo::new(74, 10, 21, &net, PpoConfig::default());
    let mut meta = PolicyMetadata::for_robot(robot, 0.02, gaits.to_vec(), "{}");
    meta.deployment = Some(Deployment {
        gaits: gaits
            .iter()
            .map(|&(speed, period)| TrainedGait {
                speed,
                period,
                phase_zero_touchdown: foot.into(),
            })
            .collect(),
        command_ranges: [vx, [0.0, 0.0], [0.0, 0.0]],
        robot_config: serde_json::json!({}),
        library: "test".into(),
        running_starts: vec![RunningStart {
            speed,
            phase: 0.0,
            qpos: robot.default_qpos.clone(),
            qvel: vec![0.0; robot.model.nv()],
        }],
        ..Deployment::for_robot(robot)
    });
    export(&mut ppo.vs, &ppo.model, &meta, path).unwrap();
}

fn set_file(dir: &Path, walking_hi: f64) -> PathBuf {
    let path = dir.join("policies.toml");
    std::fs::write(
        &path,
        format!(
            "[[policy]]\nname = \"walking\"\npath = \"walking.pt\"\nvx = [0.0, {walking_hi}]\n\
             [[policy]]\nname = \"running\"\npath = \"running.pt\"\nvx = [1.1, 3.7]\n\
             [switch]\nup = [1.2]\ndown = [1.0]\n"
        ),
    )
    .unwrap();
    path
}

/// A walking (0-1.1 m/s, one 1.0 m/s gait) and a running (1.1-3.7 m/s, one 2.0 m/s gait)
/// policy in their own folder under the tests' one (each test removes its folder at the
/// end, and the others run beside it).
fn walking_and_running(robot: &Robot, name: &str) -> PathBuf {
    let d = dir().join(name);
    std::fs::create_dir_all(&d).unwrap();
    policy(robot, &d.join("walking.pt"), [0.0, 1.1], 1.0, 1.5, "left");
    policy(robot, &d.join("running.pt"), [1.1, 3.7], 2.0, 0.6, "right");
    d
}

/// Two robots run `schedule` from a running start.
fn run_from_a_run(
    set: &PolicySet,
    robot: Robot,
    schedule: &str,
) -> chase_agents::startstop::StartStopResult {
    let schedule = parse_schedule(schedule).unwrap();
    run_startstop(
        set,
        Arc::new(robot),
        &schedule,
        Start::Running,
        2,
        None,
        1,
        0,
    )
    .unwrap()
}

#[test]
fn a_set_switches_at_its_thresholds() {
    let robot = Robot::load_default().unwrap();
    let d = walking_and_running(&robot, "switch");
    // A range beyond what the walking policy trained on is refused by key.
    set_file(&d, 1.5);
    let err = PolicySet::load(&d, &robot).unwrap_err().to_string();
    assert!(
        err.contains("policy[0].vx") && err.contains("trained on"),
        "{err}"
    );
    set_file(&d, 1.1);
    let set = PolicySet::load(&d, &robot).unwrap();
    assert_eq!(set.entries.len(), 2);
    // Each entry's file is found beside policies.toml; one file is a set of itself.
    assert_eq!(set.policy_path(1), d.join("running.pt"));
    assert_eq!(set.policy_path(set.initial(0.5)), d.join("walking.pt"));
    let single = PolicySet::load(&d.join("running.pt"), &robot).unwrap();
    assert_eq!(single.policy_path(0), d.join("running.pt"));
    // 0.5 (walking) -> 1.15 (between walking's top and the switch up: still walking)
    // -> 2.0 (running) -> 1.05 (above the switch down: still running) -> 0.5 (walking).
    let r = run_from_a_run(&set, robot, "0.5:2.2,1.15:2.2,2.0:2.2,1.05:2.2,0.5:2.2");
    let names: Vec<&str> = r.segments.iter().map(|s| s.policy.as_str()).collect();
    assert_eq!(
        names,
        ["walking", "walking", "running", "running", "walking"],
        "{names:?}"
    );
    assert_eq!(r.switches, 2);
    // The trace records the active policy per step, following the same pattern.
    assert_eq!(r.trace.first().unwrap().3, 0);
    assert!(r.trace.iter().any(|p| p.3 == 1));
    assert_eq!(r.trace.last().unwrap().3, 0);
    // A schedule outside the set's range is refused by segment.
    let far = parse_schedule("0.5:3,5.0:3").unwrap();
    let robot = Robot::load_default().unwrap();
    let err = run_startstop(&set, Arc::new(robot), &far, Start::Running, 2, None, 1, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("segment 1"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_schedules_are_named() {
    for (text, needle) in [
        ("1.0", "expected [~]VX[/VY/WZ]:SECONDS"),
        ("a:3", "not a number"),
        ("-1:3", "[0, 10]"),
        ("1:0.05", "[0.1, 600]"),
        ("nan:3", "[0, 10]"),
        ("~nan:3", "[0, 10]"),
        ("1/0.5:3", "expected VX or VX/VY/WZ"),
        ("1/x/0:3", "lateral command \"x\" is not a number"),
        ("1/2.5/0:3", "lateral command 2.5 must be in [-2, 2]"),
        ("1/0/-5:3", "yaw-rate command -5 must be in [-4, 4]"),
        ("1/0/nan:3", "yaw-rate command NaN"),
    ] {
        let e = parse_schedule(text).unwrap_err().to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
    // `~` marks a ramp; the default schedule is the headline issue's protocol.
    let s = parse_schedule(chase_agents::startstop::DEFAULT_SCHEDULE).unwrap();
    let ramps: Vec<bool> = s.iter().map(|g| g.ramp).collect();
    assert_eq!(ramps, [false, true, false, true, false]);
    assert_eq!((s[1].vx, s[1].seconds), (3.2, 4.0));
    assert!(s.iter().all(|g| g.vy == 0.0 && g.wz == 0.0));
    // A segment may hold a lateral and a yaw-rate command, for a tenth of a second up.
    let s = parse_schedule("3:2, ~1.1/-0.75/0.5:0.6").unwrap();
    assert_eq!(
        (s[1].vx, s[1].vy, s[1].wz, s[1].seconds),
        (1.1, -0.75, 0.5, 0.6)
    );
    assert!(s[1].ramp && !s[0].ramp);
}

#[test]
fn a_standing_start_ramps_and_reports_the_targets() {
    let robot = Robot::load_default().unwrap();
    let d = dir().join("standing");
    std::fs::create_dir_all(&d).unwrap();
    policy(&robot, &d.join("walking.pt"), [0.0, 1.1], 0.5, 1.5, "left");
    let set = PolicySet::load(&d.join("walking.pt"), &robot).unwrap();
    let schedule = parse_schedule("0:1.5,~1.0:2,1.0:2").unwrap();
    let r = run_startstop(
        &set,
        Arc::new(robot),
        &schedule,
        Start::Standing,
        2,
        None,
        1,
        0,
    )
    .unwrap();
    assert_eq!(r.start, Start::Standing);
    // The ramp climbs linearly from 0 to 1 m/s in the trace, then holds.
    let ramp: Vec<f64> = r.trace.iter().map(|p| p.1).collect();
    let steps = ramp.len();
    assert_eq!(steps, 275, "1.5 + 2 + 2 s at 50 Hz");
    assert!(ramp[..75].iter().all(|&v| v == 0.0));
    assert!((ramp[75 + 49] - 0.5).abs() < 1e-9, "{}", ramp[124]);
    assert!(ramp[175..].iter().all(|&v| v == 1.0));
    // An untrained network cannot walk: it misses the targets, and says so.
    assert!(!r.meets_targets);
    assert!(
        r.segments[1].settled_error_max.is_none(),
        "a ramp has no settled error"
    );
    // A leading ramp starts from 0 m/s; a hold no longer than the settling time measures
    // nothing (it does not pass untested).
    let robot = Robot::load_default().unwrap();
    let schedule = parse_schedule("~1.0:2,1.0:1").unwrap();
    let r = run_startstop(
        &set,
        Arc::new(robot),
        &schedule,
        Start::Standing,
        2,
        None,
        1,
        0,
    )
    .unwrap();
    assert!(
        r.trace[0].1 > 0.0 && r.trace[0].1 < 0.02,
        "{}",
        r.trace[0].1
    );
    assert!(r.segments[1].settled_error_max.is_none());
    let _ = std::fs::remove_dir_all(&d);
}

/// Table I starts a policy on the slowest gait inside its forward command range: a running
/// policy (1.1-3.7 m/s) that also trained resets on the 1.0 m/s walking gait starts on the
/// 1.2 m/s gait, not on the walking one (where a 1.0 m/s command is outside what it saw);
/// a policy over the whole range starts on the walking gait.
#[test]
fn table_one_starts_inside_the_command_range() {
    let robot = Robot::load_default().unwrap();
    let d = dir().join("start-gait");
    std::fs::create_dir_all(&d).unwrap();
    let lib = chase_env::synthetic_gait::synthetic_library(&robot, &[1.0, 1.2, 2.0]);
    let lib_path = d.join("lib.json");
    lib.save(&lib_path).unwrap();
    let gaits: Vec<(f64, f64)> = lib.gaits.iter().map(|g| (g.speed, g.period())).collect();
    let start = |vx: [f64; 2]| {
        let path = d.join(format!("p-{}.pt", vx[0]));
        policy_on(&robot, &path, vx, &gaits, "right");
        let p = chase_agents::export::Policy::load(&path, &robot).unwrap();
        chase_agents::eval::start_gait_speed(&p, &path, &lib, &lib_path).unwrap()
    };
    assert!((start([1.1, 3.7]) - 1.2).abs() < 1e-9);
    assert!((start([0.0, 3.7]) - 1.0).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(&d);
}

/// With `down_hold_s` a brief dip of the command below the switch down keeps the running
/// policy; a command that stays down hands over once the hold has passed.
#[test]
fn a_down_hold_keeps_the_running_policy_through_a_dip() {
    let robot = Robot::load_default().unwrap();
    let d = walking_and_running(&robot, "hold");
    let path = set_file(&d, 1.1);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, format!("{text}down_hold_s = [1.5]\n")).unwrap();
    let set = PolicySet::load(&d, &robot).unwrap();
    let r = run_from_a_run(&set, robot, "2.0:2.2,0.5:1.0,2.0:2.2,0.5:2.2");
    let names: Vec<&str> = r.segments.iter().map(|s| s.policy.as_str()).collect();
    assert_eq!(
        names,
        ["running", "running", "running", "walking"],
        "{names:?}"
    );
    assert_eq!(r.switches, 1);
    // The handover came about 1.5 s into the last segment, not at its start.
    let dt = set.policies[0].metadata.policy_dt;
    let first_walking = r.trace.iter().position(|p| p.3 == 0).unwrap();
    let last_start = ((2.2 + 1.0 + 2.2) / dt).round() as usize;
    let wait = (first_walking - last_start) as f64 * dt;
    assert!(
        (1.4..1.7).contains(&wait),
        "handed over {wait} s into the segment"
    );
    let _ = std::fs::remove_dir_all(&d);
}
