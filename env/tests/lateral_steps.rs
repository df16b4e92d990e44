//! The non-crossing lateral steps of the adjust method (`task.lateral_steps`) on a
//! synthetic gait: at a full lateral command the trailing foot lands no more than
//! `trail_shift_max_m` closer to the stance foot (the uniform shift lands it 0.225 m
//! closer, across it), each step starts where the last one ended, and the hip roll of the
//! leading leg opens with its step.
use chase_env::gait::Reference;
use chase_env::synthetic_gait::synthetic_library;
use chase_env::task::lateral::RollJoints;
use chase_env::task::outputs::reference_at;
use chase_env::task::{LateralSteps, TaskConfig};
use chase_env::Robot;

const STEPS: LateralSteps = LateralSteps {
    trail_shift_max_m: 0.04,
    hip_roll: true,
};

struct Setup {
    robot: Robot,
    lib: chase_env::gait::GaitLibrary,
    roll: RollJoints,
}

fn setup() -> Setup {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &[3.0]);
    let roll = RollJoints::of(&robot).expect("the G1 has hip and ankle roll joints");
    Setup { robot, lib, roll }
}

impl Setup {
    fn at(&self, phi: f64, steps: Option<LateralSteps>, vy: f64) -> Reference {
        let cfg = TaskConfig {
            adjust_reference: true,
            lateral_steps: steps,
            ..TaskConfig::default()
        };
        let partners = self.lib.frame_partners();
        reference_at(
            &self.lib.gaits[0],
            phi,
            &self.robot.mirror,
            &partners,
            &cfg,
            [3.0, vy, 0.0],
            Some(&self.roll),
        )
    }
}

/// Lateral position of the swing foot over the stance foot at the end of the step that
/// ends at phase `phi_end` (stance-frame y; + is left).
fn landing_y(s: &Setup, phi_end: f64, steps: Option<LateralSteps>, vy: f64) -> f64 {
    let r = s.at(phi_end - 1e-9, steps, vy);
    r.frames[1 + (1 - r.stance)].pos[1]
}

#[test]
fn the_trailing_foot_never_lands_across_the_stance_foot() {
    let s = setup();
    let vy = 0.75;
    let u = vy * s.lib.gaits[0].step_duration();
    for phi_end in [0.5, 1.0] {
        let r = s.at(phi_end - 1e-9, None, 0.0);
        let swing_left = r.stance == 1;
        let nominal = landing_y(&s, phi_end, None, 0.0);
        let uniform = landing_y(&s, phi_end, Some(STEPS), 0.0);
        assert!((uniform - nominal).abs() < 1e-12, "no command, no shift");
        let old = {
            let cfg = s.at(phi_end - 1e-9, None, vy);
            cfg.frames[1 + (1 - cfg.stance)].pos[1]
        };
        let new = landing_y(&s, phi_end, Some(STEPS), vy);
        // Moving left (+y): the left foot leads, the right foot trails.
        if swing_left {
            assert!(
                (new - nominal - (2.0 * u - 0.04)).abs() < 1e-9,
                "{new} {nominal}"
            );
        } else {
            assert!((old - nominal - u).abs() < 1e-9);
            assert!((new - nominal - 0.04).abs() < 1e-9, "{new} {nominal}");
            assert!(
                new.abs() > 0.5 * nominal.abs(),
                "the trailing foot stays its side"
            );
        }
    }
}

#[test]
fn each_step_starts_where_the_last_ended() {
    let s = setup();
    let mismatch = |steps: Option<LateralSteps>, vy: f64, phi: f64| -> [f64; 2] {
        let a = s.at(phi - 1e-9, steps, vy);
        let b = s.at(phi + 1e-9, steps, vy);
        let land = a.frames[1 + (1 - a.stance)].pos;
        let old_stance = a.frames[1 + a.stance].pos;
        [
            // Pelvis, and the old stance foot now swinging, re-expressed over the new
            // stance foot.
            a.frames[0].pos[1] - land[1] - b.frames[0].pos[1],
            old_stance[1] - land[1] - b.frames[1 + (1 - b.stance)].pos[1],
        ]
    };
    for phi in [0.5, 1.0] {
        let base = mismatch(None, 0.0, phi);
        let steps = mismatch(Some(STEPS), 0.75, phi);
        for k in 0..2 {
            assert!(
                (steps[k] - base[k]).abs() < 1e-6,
                "phi {phi}: {steps:?} vs {base:?}"
            );
        }
    }
}

#[test]
fn the_leading_hip_opens_with_its_step() {
    let s = setup();
    // Phase 0.5 ends a step; take the step whose swing foot is the left one.
    let phi = [0.5 - 1e-6, 1.0 - 1e-6]
        .into_iter()
        .find(|&p| s.at(p, None, 0.0).stance == 1)
        .unwrap();
    let base = s.at(phi, None, 0.75);
    let open = s.at(phi, Some(STEPS), 0.75);
    let hip = s.roll.hip[0];
    let ankle = s.roll.ankle[0];
    assert!(
        open.joints[hip] > base.joints[hip] + 0.1,
        "left hip roll opens (+)"
    );
    assert!(
        open.joints[ankle] <= base.joints[ankle],
        "the ankle rolls back"
    );
    let [lo, hi] = s.roll.ankle_range[0];
    assert!((lo..=hi).contains(&open.joints[ankle]));
    let off = LateralSteps {
        hip_roll: false,
        ..STEPS
    };
    assert_eq!(s.at(phi, Some(off), 0.75).joints, base.joints);
}

/// Bad settings are refused by key: a negative or NaN shift, lateral steps without the
/// adjust method, and a non-positive goal kernel.
#[test]
fn bad_lateral_and_goal_settings_are_refused_by_key() {
    let with = |c: f64, adjust: bool| TaskConfig {
        adjust_reference: adjust,
        lateral_steps: Some(LateralSteps {
            trail_shift_max_m: c,
            hip_roll: true,
        }),
        ..TaskConfig::default()
    };
    with(0.04, true).validate().unwrap();
    for c in [-0.01, f64::NAN, f64::INFINITY] {
        let (key, _) = with(c, true).validate().unwrap_err();
        assert_eq!(key, "task.lateral_steps.trail_shift_max_m");
    }
    assert_eq!(
        with(0.04, false).validate().unwrap_err().0,
        "task.lateral_steps"
    );
    let mut bad = TaskConfig::default();
    bad.rewards.goal_forward_sigma = 0.0;
    assert_eq!(
        bad.validate().unwrap_err().0,
        "task.rewards.goal_forward_sigma"
    );
    let table = "trail_shift_max_m = 0.04\nhip_roll = true\n";
    assert_eq!(toml::from_str::<LateralSteps>(table).unwrap(), STEPS);
    let extra = format!("{table}width = 1.0\n");
    assert!(
        toml::from_str::<LateralSteps>(&extra).is_err(),
        "unknown keys are refused"
    );
}
