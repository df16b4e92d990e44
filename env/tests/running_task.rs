//! The running task on a synthetic library (`chase_env::synthetic_gait`: no LAFAN data):
//! reset, observe and step stay finite, the step's output cache equals a fresh
//! computation, the mimic groups and the adjusted reference, and the lag termination.
use chase_env::synthetic_gait::synthetic_library;
use chase_env::task::{RunningTask, TaskConfig, ACTOR_OBS, CRITIC_OBS};
use chase_env::vec_env::VecEnv;
use chase_env::{DomainRandomization, Robot};
use std::sync::Arc;

/// Speeds of the three synthetic gaits (m/s).
const SPEEDS: [f64; 3] = [2.5, 3.0, 3.5];

fn task(envs: usize) -> RunningTask {
    task_with(
        envs,
        TaskConfig {
            slowest_reset_share: 0.0,
            ..TaskConfig::default()
        },
    )
}

fn task_with(envs: usize, cfg: TaskConfig) -> RunningTask {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &SPEEDS);
    lib.check(&robot, "synthetic").unwrap();
    RunningTask::new(
        Arc::new(robot),
        lib,
        cfg,
        envs,
        2,
        3,
        Some(DomainRandomization::default()),
    )
}

#[test]
fn reset_observe_step_without_nan() {
    let mut t = task(8);
    assert_eq!(
        (t.obs_dim(), t.critic_obs_dim(), t.act_dim()),
        (ACTOR_OBS, CRITIC_OBS, 21)
    );
    let n = t.num_envs();
    let (mut o, mut co) = (vec![0.0; n * ACTOR_OBS], vec![0.0; n * CRITIC_OBS]);
    t.observe(&mut o, &mut co);
    assert!(o.iter().chain(&co).all(|x| x.is_finite()));
    // Right after a reset on the reference the outputs sit on it: V is small. (Resets add
    // 3 cm of height, and a reset inside flight latches the last stance foot, which has
    // lifted.)
    let v = t.clf_values();
    println!("V after reset: {v:?}");
    assert!(v.iter().all(|&x| x.is_finite()));
    let median = {
        let mut s = v.clone();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    assert!(
        median < 2.0,
        "median V after a reset on the reference: {median}"
    );
    let out = t.step(&vec![0.0; n * 21]);
    println!(
        "reward terms after one zero-action step: {:?}",
        t.reward_terms()
    );
    assert!(out.rewards.iter().all(|r| r.is_finite()));
    let mut dones = 0;
    for _ in 0..150 {
        let out = t.step(&vec![0.0; n * 21]);
        dones += out.dones.iter().filter(|&&d| d).count();
        t.observe(&mut o, &mut co);
        assert!(o.iter().chain(&co).all(|x| x.is_finite()));
        assert!(out.rewards.iter().all(|r| r.is_finite()));
    }
    // Zero actions hold the default pose: a running robot falls and is reset.
    assert!(dones > 0, "no episode ended in 3 s of zero actions");
    // The outputs `step` caches for `observe` equal a fresh computation.
    t.step(&vec![0.1; n * 21]);
    t.observe(&mut o, &mut co);
    let (o1, co1) = (o.clone(), co.clone());
    t.clear_output_cache();
    t.observe(&mut o, &mut co);
    assert_eq!(co1, co, "cached and recomputed critic observations differ");
    // The actor noise is drawn per (env, step): identical too.
    assert_eq!(o1, o);
}

/// The mimic groups are 1 at zero error and fall with it; the adjusted reference turns
/// and shifts everything but the stance foot, and leaves it alone at zero command.
#[test]
fn mimic_groups_and_the_adjusted_reference() {
    use chase_env::gait::{FrameRef, Reference};
    use chase_env::task::{adjust_reference, mimic_errors};
    let zero = vec![(0.0, 0.0); chase_env::task::NUM_OUTPUTS];
    assert!(mimic_errors(&zero).iter().all(|z| *z == 0.0));
    let mut one = zero.clone();
    one[21] = (0.1, 0.0); // pelvis x
    let g = mimic_errors(&one);
    assert!((g[2] - 0.01).abs() < 1e-12 && g.iter().enumerate().all(|(i, z)| i == 2 || *z == 0.0));
    let frame = |x: f64| FrameRef {
        pos: [x, 0.1, 0.8],
        quat: [1.0, 0.0, 0.0, 0.0],
        lin_vel: [3.0, 0.0, 0.0],
        ang_vel: [0.0, 0.0, 0.0],
    };
    let r0 = Reference {
        joints: vec![0.0; 21],
        joint_vel: vec![0.0; 21],
        frames: (0..5).map(|i| frame(i as f64 * 0.1)).collect(),
        domain: 0,
        stance_down: true,
        stance: 0,
        mirrored: false,
    };
    let mut r = r0.clone();
    adjust_reference(&mut r, 0.0, 0.0, 0.2);
    assert_eq!(r, r0);
    adjust_reference(&mut r, 0.5, 0.3, 0.2);
    // Stance foot (frame 1) untouched, the pelvis shifted by vy tau and turned by wz tau.
    assert_eq!(r.frames[1], r0.frames[1]);
    let (s, c) = (0.06f64).sin_cos();
    assert!((r.frames[0].pos[1] - (s * 0.0 + c * 0.1 + 0.1)).abs() < 1e-12);
    assert!((r.frames[0].ang_vel[2] - 0.3).abs() < 1e-12);
    assert!((r.frames[0].quat[3] - (0.03f64).sin()).abs() < 1e-12);
}

/// A robot that does not run (zero actions hold the default pose) falls behind a fast
/// command: with `max_lag_m` the episode fails within a fraction of a second, long before
/// it would fall over.
#[test]
fn falling_behind_the_command_ends_the_episode() {
    let run = |max_lag_m: f64| -> usize {
        let cfg = TaskConfig {
            slowest_reset_share: 0.0,
            max_lag_m,
            ..TaskConfig::default()
        };
        let mut t = task_with(4, cfg);
        for i in 0..4 {
            t.set_command(i, [3.5, 0.0, 0.0]);
        }
        let (mut o, mut co) = (vec![0.0; 4 * ACTOR_OBS], vec![0.0; 4 * CRITIC_OBS]);
        let zero = vec![0.0f32; 4 * 21];
        // The first step at which each environment's episode ended.
        let mut first = [usize::MAX; 4];
        for k in 0..40 {
            t.observe(&mut o, &mut co);
            let done = t.step(&zero).dones;
            for (i, d) in done.iter().enumerate() {
                if *d && first[i] == usize::MAX {
                    first[i] = k;
                }
                // The evaluation's error measure.
                let e = t.tracking_error(i);
                assert!(e.is_finite() && e >= 0.0, "{e}");
            }
        }
        *first.iter().max().unwrap()
    };
    let with = run(0.1);
    let without = run(0.0);
    println!("all four episodes ended by step {with} with the lag limit, {without} without");
    assert!(with < 40, "an episode outlived 40 steps behind the command");
    assert!(with + 10 < without, "{with} / {without}");
}

/// The mirror of the lag limit: a robot that stands while commanded backwards is "ahead"
/// of its command by `|vx| t`; with `max_lead_m` the episode fails once that exceeds the
/// limit, and without it the lag integral stays floored at -0.5 m and nothing fires.
#[test]
fn running_ahead_of_the_command_ends_the_episode() {
    let run = |max_lead_m: f64| -> usize {
        let cfg = TaskConfig {
            slowest_reset_share: 0.0,
            max_lead_m,
            ..TaskConfig::default()
        };
        let mut t = task_with(2, cfg);
        let (mut o, mut co) = (vec![0.0; 2 * ACTOR_OBS], vec![0.0; 2 * CRITIC_OBS]);
        let zero = vec![0.0f32; 2 * 21];
        let mut first = usize::MAX;
        for k in 0..30 {
            for i in 0..2 {
                t.set_command(i, [-1.0, 0.0, 0.0]);
            }
            t.observe(&mut o, &mut co);
            if t.step(&zero).dones.iter().any(|d| *d) && first == usize::MAX {
                first = k;
            }
        }
        first
    };
    let with = run(0.1);
    let without = run(0.0);
    println!("first episode end: step {with} with the lead limit, {without} without");
    assert!(with < 10, "the lead limit did not fire: {with}");
    assert!(without > with + 10, "{with} / {without}");
}

/// In the heading-control groups the observed yaw-rate command is the heading P control's
/// `clip(-yaw)` (what the goal term tracks), not the drawn one; in the open-loop group it is
/// the drawn command.
#[test]
fn the_heading_controlled_yaw_rate_is_the_observed_command() {
    use chase_env::task::observations::{find_term, COMMAND_SCALE};
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "command_vx_vy_yaw_rate").unwrap();
    for (shares, heading) in [([0.0, 1.0, 0.0], true), ([1.0, 0.0, 0.0], false)] {
        let cfg = TaskConfig {
            slowest_reset_share: 0.0,
            command_shares: shares,
            ..TaskConfig::default()
        };
        let n = 6;
        let mut t = task_with(n, cfg.clone());
        let (mut obs, mut cobs) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * CRITIC_OBS]);
        let zero = vec![0.0f32; n * 21];
        let mut checked = 0;
        for _ in 0..10 {
            let out = t.step(&zero);
            t.observe(&mut obs, &mut cobs);
            for i in 0..n {
                if out.dones[i] {
                    continue;
                }
                let observed = obs[i * ACTOR_OBS + offset + 2] as f64 / COMMAND_SCALE;
                let yaw = chase_env::spatial::yaw_of(&t.sim().data(i).qpos()[3..7]);
                let heading_rate = (-yaw).clamp(cfg.wz[0], cfg.wz[1]);
                if heading {
                    assert!(
                        (observed - heading_rate).abs() < 1e-6,
                        "{observed} vs {heading_rate}"
                    );
                } else {
                    assert!((cfg.wz[0]..=cfg.wz[1]).contains(&observed));
                }
                checked += 1;
            }
        }
        assert!(checked > 20, "{checked}");
    }
}

/// A new command that picks a gait of another period carries the phase clock over: the
/// observed phase is the same just before and just after the switch, and then advances at
/// the new gait's rate (it used to jump to `(t + t0) / T_new`).
#[test]
fn a_gait_switch_carries_the_phase_over() {
    use chase_env::gait::GaitLibrary;
    use chase_env::gait::ReferenceType;
    use chase_env::synthetic_gait::{synthetic_gait, SyntheticGaitConfig};
    use chase_env::task::observations::find_term;
    let robot = Robot::load_default().unwrap();
    let slow = SyntheticGaitConfig {
        t_single: 0.25,
        t_flight: 0.15,
        single_support_intervals: 12,
        flight_intervals: 8,
        ..SyntheticGaitConfig::at_speed(2.0)
    };
    let gaits = vec![
        synthetic_gait(&robot, slow),
        synthetic_gait(&robot, SyntheticGaitConfig::at_speed(3.0)),
    ];
    let (t_slow, t_fast) = (gaits[0].period(), gaits[1].period());
    assert!((t_slow - t_fast).abs() > 0.1, "{t_slow} {t_fast}");
    let lib = GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        &robot,
        gaits,
        Default::default(),
    );
    let cfg = TaskConfig {
        slowest_reset_share: 0.0,
        ..TaskConfig::default()
    };
    let mut t = RunningTask::new(Arc::new(robot), lib, cfg, 1, 2, 3, None);
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "gait_phase_sin_cos").unwrap();
    let (mut o, mut co) = (vec![0.0; ACTOR_OBS], vec![0.0; CRITIC_OBS]);
    let phase = |o: &[f32]| {
        let (s, c) = (o[offset] as f64, o[offset + 1] as f64);
        s.atan2(c).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU
    };
    t.set_command(0, [2.0, 0.0, 0.0]);
    let zero = vec![0.0f32; 21];
    for _ in 0..5 {
        t.observe(&mut o, &mut co);
        assert!(!t.step(&zero).dones[0], "fell during the test");
    }
    t.observe(&mut o, &mut co);
    let before = phase(&o);
    t.set_command(0, [3.0, 0.0, 0.0]);
    t.observe(&mut o, &mut co);
    let after = phase(&o);
    println!(
        "phase {before:.4} -> {after:.4} at the switch (periods {t_slow:.3} -> {t_fast:.3} s)"
    );
    assert!((after - before).abs() < 1e-4, "{before} -> {after}");
    t.step(&zero);
    t.observe(&mut o, &mut co);
    let next = phase(&o);
    let rate = (next - after).rem_euclid(1.0);
    assert!(
        (rate - 0.02 / t_fast).abs() < 1e-4,
        "{rate} vs {}",
        0.02 / t_fast
    );
}

#[test]
fn standing_resets_start_at_rest_near_the_default_pose() {
    let mut t = task_with(
        6,
        TaskConfig {
            slowest_reset_share: 0.0,
            standing_reset_share: 1.0,
            ..TaskConfig::default()
        },
    );
    let robot = t.sim().robot().clone();
    for i in 0..t.num_envs() {
        let d = t.sim().data(i);
        assert!(d.qvel().iter().all(|&v| v == 0.0), "env {i} not at rest");
        let q = d.qpos();
        assert_eq!(q[..2], robot.default_qpos[..2], "env {i}: base moved");
        assert!(
            (q[2] - robot.default_qpos[2] - 0.03).abs() < 1e-12,
            "3 cm up"
        );
        assert_eq!(q[3..7], robot.default_qpos[3..7], "env {i}: base turned");
        for &a in &robot.qpos_adr {
            let off = (q[a] - robot.default_qpos[a]).abs();
            assert!(
                off <= chase_env::task::resets::STANDING_JOINT_NOISE,
                "joint offset {off}"
            );
        }
    }
    // Some joints are offset: the noise is drawn.
    let d = t.sim().data(0);
    assert!(robot
        .qpos_adr
        .iter()
        .any(|&a| d.qpos()[a] != robot.default_qpos[a]));
    // And a share outside [0, 1] is refused by key, not a panic.
    let bad = TaskConfig {
        standing_reset_share: 1.5,
        ..TaskConfig::default()
    };
    let (key, _) = bad.validate().unwrap_err();
    assert_eq!(key, "task.standing_reset_share");
    let _ = t.step(&vec![0.0; t.num_envs() * 21]);
}

/// With `vx_rate_limit` the observed forward command moves by at most `rate dt` per policy
/// step, and a transition reset starts it at the reset gait's speed; without the limit
/// the resampled commands step.
#[test]
fn a_rate_limited_forward_command_ramps() {
    use chase_env::task::observations::{find_term, COMMAND_SCALE};
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "command_vx_vy_yaw_rate").unwrap();
    let largest_change = |rate: Option<f64>| -> (f64, Vec<f64>) {
        let cfg = TaskConfig {
            slowest_reset_share: 1.0,
            resample_s: [0.1, 0.2],
            vx_rate_limit: rate,
            ..TaskConfig::default()
        };
        let n = 4;
        let mut t = task_with(n, cfg);
        let (mut obs, mut cobs) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * CRITIC_OBS]);
        let zero = vec![0.0f32; n * 21];
        t.observe(&mut obs, &mut cobs);
        let vx = |obs: &[f32], i: usize| obs[i * ACTOR_OBS + offset] as f64 / COMMAND_SCALE;
        let first: Vec<f64> = (0..n).map(|i| vx(&obs, i)).collect();
        let mut prev = first.clone();
        let mut largest = 0.0f64;
        for _ in 0..25 {
            let out = t.step(&zero);
            t.observe(&mut obs, &mut cobs);
            for (i, p) in prev.iter_mut().enumerate() {
                let now = vx(&obs, i);
                if !out.dones[i] {
                    largest = largest.max((now - *p).abs());
                }
                *p = now;
            }
        }
        (largest, first)
    };
    let dt = 0.02;
    let (limited, first) = largest_change(Some(1.0));
    let (stepped, _) = largest_change(None);
    println!("largest change per step: {limited} limited, {stepped} stepped");
    assert!(limited <= 1.0 * dt + 1e-4, "{limited}");
    assert!(limited > 0.5 * dt, "the command never ramped: {limited}");
    assert!(stepped > 0.1, "{stepped}");
    for v in first {
        assert!(
            (v - SPEEDS[0]).abs() < 1e-4,
            "reset command {v}, slowest gait {}",
            SPEEDS[0]
        );
    }
}

/// `zero_command_share` 1 makes every draw the zero command (at reset and on resample);
/// the default draws from the ranges.
#[test]
fn a_zero_command_share_draws_zero_commands() {
    use chase_env::task::commands::draw_velocity;
    use rand::SeedableRng;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
    let all_zero = TaskConfig {
        vx: [0.0, 1.1],
        zero_command_share: 1.0,
        ..TaskConfig::default()
    };
    let some = TaskConfig {
        zero_command_share: 0.3,
        ..all_zero.clone()
    };
    assert!((0..50).all(|_| draw_velocity(&all_zero, &mut rng) == [0.0; 3]));
    let zeros = (0..2000)
        .filter(|_| draw_velocity(&some, &mut rng) == [0.0; 3])
        .count();
    assert!(
        (450..750).contains(&zeros),
        "{zeros} of 2000 at a share of 0.3"
    );
    let none = TaskConfig {
        zero_command_share: 0.0,
        ..all_zero
    };
    assert!((0..50).all(|_| draw_velocity(&none, &mut rng) != [0.0; 3]));
}

/// `task.sidestep`: its share of the draws asks for a forward speed at the bottom of the
/// range and a lateral one of at least `vy_min` on either side, about as often as its
/// share says; a bad value is refused by its key.
#[test]
fn a_sidestep_share_draws_slow_forward_and_large_lateral_commands() {
    use chase_env::task::commands::draw_velocity;
    use chase_env::task::config::Sidestep;
    use rand::SeedableRng;
    let plain = TaskConfig {
        vx: [0.0, 1.1],
        vy: [-0.4, 0.4],
        ..TaskConfig::default()
    };
    let s = Sidestep {
        share: 1.0,
        vx_span: 0.2,
        vy_min: 0.2,
    };
    let all = TaskConfig {
        sidestep: Some(s),
        ..plain.clone()
    };
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let draws: Vec<_> = (0..400).map(|_| draw_velocity(&all, &mut rng)).collect();
    assert!(draws
        .iter()
        .all(|c| (0.0..=0.2).contains(&c[0]) && (0.2..=0.4).contains(&c[1].abs())));
    let left = draws.iter().filter(|c| c[1] > 0.0).count();
    assert!((150..250).contains(&left), "{left} of 400 to the left");
    let some = TaskConfig {
        sidestep: Some(Sidestep { share: 0.25, ..s }),
        ..plain.clone()
    };
    let steps = (0..2000)
        .map(|_| draw_velocity(&some, &mut rng))
        .filter(|c| c[0] <= 0.2 && c[1].abs() >= 0.2)
        .count();
    // 25 % sidesteps, plus the uniform draws that land there (18 % x 50 % of the rest).
    assert!((550..850).contains(&steps), "{steps} of 2000");
    for (key, bad) in [
        ("task.sidestep.share", Sidestep { share: 1.5, ..s }),
        (
            "task.sidestep.vx_span",
            Sidestep {
                vx_span: f64::NAN,
                ..s
            },
        ),
        ("task.sidestep.vy_min", Sidestep { vy_min: 0.4, ..s }),
    ] {
        let cfg = TaskConfig {
            sidestep: Some(bad),
            ..plain.clone()
        };
        assert_eq!(cfg.validate().unwrap_err().0, key);
    }
}

/// A task whose rewards `set` has changed (weight, sigma of one term) on 4 robots, each
/// sent `command`; the named term's total after one step.
fn goal_term_after_a_step(
    name: &str,
    command: [f64; 3],
    set: impl Fn(&mut chase_env::task::RewardConfig),
) -> f64 {
    let idx = chase_env::task::reward_term_names()
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("a {name} term"));
    let mut cfg = TaskConfig {
        slowest_reset_share: 0.0,
        ..TaskConfig::default()
    };
    set(&mut cfg.rewards);
    let mut t = task_with(4, cfg);
    for i in 0..4 {
        t.set_command(i, command);
    }
    let _ = t.step(&vec![0.0; 4 * 21]);
    t.reward_terms()[idx]
}

/// `term(weight, sigma)` pays less than half under `sigma` than under a very wide kernel,
/// and nothing at weight 0.
fn assert_narrows(term: impl Fn(f64, f64) -> f64, sigma: f64) {
    let (narrow, wide) = (term(1.0, sigma), term(1.0, 1e3));
    assert!(
        wide > 0.0 && narrow >= 0.0 && narrow < 0.5 * wide,
        "{narrow} vs {wide}"
    );
    assert_eq!(term(0.0, sigma), 0.0);
}

/// The narrow forward-speed goal term (`goal_forward`) is evaluated when weighted: it
/// pays less under a narrower kernel for the same state, and nothing at weight 0.
#[test]
fn the_forward_goal_term_narrows_with_its_sigma() {
    // A command 1 m/s off every synthetic gait's speed.
    let term = |weight: f64, sigma: f64| {
        goal_term_after_a_step("goal_forward", [1.5, 0.0, 0.0], |r| {
            r.goal_forward = weight;
            r.goal_forward_sigma = sigma;
        })
    };
    assert_narrows(term, 0.02);
}

/// The narrow lateral-speed goal term (`goal_lateral`) is evaluated when weighted: it
/// pays less under a narrower kernel for a lateral command the robot does not follow,
/// nothing at weight 0, and a scale that is not finite and positive is refused by key.
#[test]
fn the_lateral_goal_term_narrows_with_its_sigma() {
    // A full lateral command the synthetic gaits do not answer in one step.
    let term = |weight: f64, sigma: f64| {
        goal_term_after_a_step("goal_lateral", [1.0, 0.75, 0.0], |r| {
            r.goal_lateral = weight;
            r.goal_lateral_sigma = sigma;
        })
    };
    assert_narrows(term, 0.1);
    for sigma in [0.0, -0.1, f64::NAN] {
        let mut cfg = TaskConfig::default();
        cfg.rewards.goal_lateral_sigma = sigma;
        assert_eq!(
            cfg.validate().unwrap_err().0,
            "task.rewards.goal_lateral_sigma"
        );
    }
}

#[test]
fn the_actor_history_holds_the_frames_the_policy_saw() {
    let h = 2;
    let mut t = task_with(
        3,
        TaskConfig {
            slowest_reset_share: 0.0,
            actor_history: h,
            ..TaskConfig::default()
        },
    );
    let (n, a) = (t.num_envs(), ACTOR_OBS);
    let d = t.obs_dim();
    assert_eq!(d, a * (h + 1));
    let mut cobs = vec![0.0; n * CRITIC_OBS];
    let mut seen: Vec<Vec<f32>> = vec![];
    for _ in 0..4 {
        let mut o = vec![0.0; n * d];
        t.observe(&mut o, &mut cobs);
        // Observing again changes nothing: the history moves with the steps only.
        let mut again = vec![0.0; n * d];
        t.observe(&mut again, &mut cobs);
        assert_eq!(o, again);
        seen.push(o);
        let zero = vec![0.0f32; n * 21];
        let out = t.step(&zero);
        assert!(
            out.dones.iter().all(|&x| !x),
            "a reset within the test's steps"
        );
    }
    for i in 0..n {
        let frame = |k: usize, slot: usize| &seen[k][i * d + slot * a..i * d + (slot + 1) * a];
        // At the first step every slot is the first frame (with its noise).
        assert_eq!(frame(0, 1), frame(0, 0));
        assert_eq!(frame(0, 2), frame(0, 0));
        // Then the past slots are the earlier frames, newest first, the missing one the
        // oldest there is.
        assert_eq!(frame(1, 1), frame(0, 0));
        assert_eq!(frame(1, 2), frame(0, 0));
        assert_eq!(frame(2, 1), frame(1, 0));
        assert_eq!(frame(2, 2), frame(0, 0));
        assert_eq!(frame(3, 1), frame(2, 0));
        assert_eq!(frame(3, 2), frame(1, 0));
        assert_ne!(frame(3, 0), frame(2, 0));
    }
    // The history is part of the state a resume restores.
    let snap = t.snapshot();
    let mut o = vec![0.0; n * d];
    t.observe(&mut o, &mut cobs);
    let mut u = task_with(
        3,
        TaskConfig {
            slowest_reset_share: 0.0,
            actor_history: h,
            ..TaskConfig::default()
        },
    );
    let snap: chase_env::task::TaskSnapshot =
        serde_json::from_str(&serde_json::to_string(&snap).unwrap()).unwrap();
    u.restore(&snap).unwrap();
    let mut p = vec![0.0; n * d];
    u.observe(&mut p, &mut cobs);
    assert_eq!(o, p);
}

/// The weave group: the observed lateral and yaw-rate commands follow one pursuit, so they
/// share their sign, stay in the task's ranges, and flip when the target changes side
/// (every 0.3 s here); the target and its timer are part of the state a resume restores;
/// bad settings are refused by key.
#[test]
fn weaving_commands_pursue_a_target_that_changes_side() {
    use chase_env::task::observations::{find_term, COMMAND_SCALE};
    use chase_env::task::Weave;
    let weave = Weave {
        share: 1.0,
        offset_m: [1.0, 1.0],
        switch_s: [0.3, 0.3],
        lookahead_m: 3.0,
        heading_gain: 1.5,
    };
    let cfg = TaskConfig {
        slowest_reset_share: 0.0,
        weave: Some(weave),
        ..TaskConfig::default()
    };
    cfg.validate().unwrap();
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "command_vx_vy_yaw_rate").unwrap();
    let n = 4;
    let mut t = task_with(n, cfg.clone());
    let (mut obs, mut cobs) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * CRITIC_OBS]);
    let zero = vec![0.0f32; n * 21];
    let mut last_sign = vec![0.0f64; n];
    let (mut flips, mut checked) = (0, 0);
    for k in 0..40 {
        t.observe(&mut obs, &mut cobs);
        for i in 0..n {
            let c = |j: usize| obs[i * ACTOR_OBS + offset + j] as f64 / COMMAND_SCALE;
            let (vy, wz) = (c(1), c(2));
            assert!(
                vy * wz >= -1e-9,
                "step {k} env {i}: vy {vy} and wz {wz} differ in sign"
            );
            assert!(vy.abs() <= 0.75 + 1e-5 && wz.abs() <= 0.75 + 1e-5);
            let sign = wz.signum();
            if last_sign[i] != 0.0 && sign != last_sign[i] {
                flips += 1;
            }
            last_sign[i] = sign;
            checked += 1;
        }
        let out = t.step(&zero);
        for (sign, &done) in last_sign.iter_mut().zip(&out.dones) {
            if done {
                *sign = 0.0;
            }
        }
        if k == 20 {
            // A resume continues the weave exactly.
            let snap: chase_env::task::TaskSnapshot =
                serde_json::from_str(&serde_json::to_string(&t.snapshot()).unwrap()).unwrap();
            let mut u = task_with(n, cfg.clone());
            u.restore(&snap).unwrap();
            for _ in 0..10 {
                let (mut a, mut b) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * ACTOR_OBS]);
                t.observe(&mut a, &mut cobs);
                u.observe(&mut b, &mut cobs);
                assert_eq!(a, b);
                t.step(&zero);
                u.step(&zero);
            }
        }
    }
    // 0.8 s per env with a switch every 0.3 s: about 2 flips each.
    assert!(checked == 40 * n && flips >= n, "{flips} flips");
    for (bad, key) in [
        (
            Weave {
                share: 1.5,
                ..weave
            },
            "task.weave.share",
        ),
        (
            Weave {
                offset_m: [1.0, 0.5],
                ..weave
            },
            "task.weave.offset_m",
        ),
        (
            Weave {
                switch_s: [0.0, 0.5],
                ..weave
            },
            "task.weave.switch_s",
        ),
        (
            Weave {
                lookahead_m: 0.0,
                ..weave
            },
            "task.weave.lookahead_m",
        ),
        (
            Weave {
                heading_gain: f64::NAN,
                ..weave
            },
            "task.weave.heading_gain",
        ),
    ] {
        let e = TaskConfig {
            weave: Some(bad),
            ..cfg.clone()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.0, key, "{e:?}");
    }
}

/// The replay group hears its recording from a random sample on, clipped to the command
/// ranges, the forward command through the rate limit; when the sequence runs out the
/// episode draws commands again; a resume continues a replay exactly; a bad share, a
/// missing file and a bad recording are refused by name.
#[test]
fn a_replay_episode_hears_its_recording_then_draws_again() {
    use chase_env::task::observations::{find_term, COMMAND_SCALE};
    use chase_env::task::replay::CommandRecording;
    use chase_env::task::Replay;
    // Two sequences of 0.1 s samples; the second is clipped to vy, wz in +-0.75.
    let rec = CommandRecording {
        description: "test".into(),
        dt: 0.1,
        sequences: vec![
            vec![[2.5, 0.5, -0.5]; 3],
            vec![[3.0, -2.0, 2.0], [3.0, -2.0, 2.0]],
        ],
    };
    let expected = [[2.5, 0.5, -0.5], [3.0, -0.75, 0.75]];
    let cfg = TaskConfig {
        slowest_reset_share: 0.0,
        resample_s: [100.0, 101.0],
        replay: Some(Replay {
            share: 1.0,
            file: "unused here".into(),
        }),
        ..TaskConfig::default()
    };
    cfg.validate().unwrap();
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "command_vx_vy_yaw_rate").unwrap();
    let n = 6;
    let mut t = task_with(n, cfg.clone()).with_command_replay(rec.clone());
    let (mut obs, mut cobs) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * CRITIC_OBS]);
    let zero = vec![0.0f32; n * 21];
    let command = |obs: &[f32], i: usize| -> [f64; 3] {
        std::array::from_fn(|j| obs[i * ACTOR_OBS + offset + j] as f64 / COMMAND_SCALE)
    };
    let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4);
    t.observe(&mut obs, &mut cobs);
    for i in 0..n {
        let c = command(&obs, i);
        assert!(
            expected.iter().any(|&e| near(c, e)),
            "env {i} at the start: {c:?}"
        );
    }
    // Past 0.3 s every sequence has run out: the episodes draw their own commands.
    for _ in 0..16 {
        t.step(&zero);
    }
    t.observe(&mut obs, &mut cobs);
    for i in 0..n {
        let c = command(&obs, i);
        assert!(
            !expected.iter().any(|&e| near(c, e)),
            "env {i} still replays after its sequence: {c:?}"
        );
    }
    // A resume in the middle of a replay continues it exactly.
    let mut t = task_with(n, cfg.clone()).with_command_replay(rec.clone());
    t.step(&zero);
    let snap: chase_env::task::TaskSnapshot =
        serde_json::from_str(&serde_json::to_string(&t.snapshot()).unwrap()).unwrap();
    let mut u = task_with(n, cfg.clone()).with_command_replay(rec.clone());
    u.restore(&snap).unwrap();
    for _ in 0..10 {
        let (mut a, mut b) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * ACTOR_OBS]);
        t.observe(&mut a, &mut cobs);
        u.observe(&mut b, &mut cobs);
        assert_eq!(a, b);
        t.step(&zero);
        u.step(&zero);
    }
    // Refusals.
    let mut bad = cfg.clone();
    bad.replay.as_mut().unwrap().share = 1.5;
    assert_eq!(bad.validate().unwrap_err().0, "task.replay.share");
    let dir = std::env::temp_dir().join(format!("chase-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.json");
    let e = CommandRecording::load(&missing).unwrap_err().to_string();
    assert!(e.contains("missing.json"), "{e}");
    for (text, needle) in [
        ("{\"description\": \"x\", \"dt\": 0.1}", "sequences"),
        (
            "{\"description\": \"x\", \"dt\": 0.0, \"sequences\": [[[1, 0, 0]]]}",
            "dt must be",
        ),
        (
            "{\"description\": \"x\", \"dt\": 0.1, \"sequences\": [[]]}",
            "sequence 0 is empty",
        ),
        (
            "{\"description\": \"x\", \"dt\": 0.1, \"sequences\": [], \"extra\": 1}",
            "unknown field",
        ),
    ] {
        let path = dir.join("bad.json");
        std::fs::write(&path, text).unwrap();
        let e = CommandRecording::load(&path).unwrap_err().to_string();
        assert!(e.contains("bad.json") && e.contains(needle), "{text}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The self-penetration term (`self_penetration`) pays `weight` per metre of the robot's
/// own geoms pressed into each other: with both hips driven inward the legs press
/// together, and the term is at least as deep as the legs' clearance measured on its own
/// (`chase_env::clearance`); at weight 0 it is 0.
#[test]
fn the_self_penetration_term_is_as_deep_as_the_legs_press() {
    use chase_env::clearance::LegClearance;
    let idx = chase_env::task::reward_term_names()
        .iter()
        .position(|n| *n == "self_penetration")
        .expect("a self_penetration term");
    let run = |weight: f64| {
        let mut cfg = TaskConfig {
            slowest_reset_share: 0.0,
            ..TaskConfig::default()
        };
        cfg.rewards.self_penetration = weight;
        let mut t = task_with(4, cfg);
        let clearance = LegClearance::new(&Robot::load_default().unwrap());
        // Left hip roll (action 1) and right hip roll (action 7) toward their inward limits.
        let mut action = vec![0.0; 4 * 21];
        for i in 0..4 {
            action[i * 21 + 1] = -20.0;
            action[i * 21 + 7] = 20.0;
        }
        let (mut deepest, mut pressed) = (0.0_f64, 0.0_f64);
        for _ in 0..25 {
            let _ = t.step(&action);
            let term = t.reward_terms()[idx];
            let legs: f64 = t
                .leg_clearances(&clearance)
                .iter()
                .map(|c| (-c).max(0.0))
                .sum::<f64>()
                / 4.0;
            if legs > pressed {
                pressed = legs;
                deepest = term;
            }
        }
        (deepest, pressed)
    };
    let (term, legs) = run(-1.0);
    assert!(legs > 0.003, "the legs press {legs} m together");
    assert!(
        term <= -legs + 1e-6,
        "term {term} for legs pressed {legs} m"
    );
    assert_eq!(run(0.0).0, 0.0);
}

/// A drive (`task.drive`'s hook, the autonomy stack in training) reaches only the
/// environments it drives: each step they hear its command for their state, clipped to the
/// command ranges, with no resample over it; a reset starts a new drive.
#[test]
fn a_driven_environment_hears_its_drive_and_the_others_do_not() {
    use chase_env::task::drive::{CommandDrive, DriveState};
    use chase_env::task::observations::{find_term, COMMAND_SCALE};
    use std::sync::atomic::{AtomicUsize, Ordering};
    /// Drives the even environments: forward 3.0, lateral 2.0 (over the range), a yaw
    /// rate that grows with the episode time.
    struct Even {
        starts: AtomicUsize,
    }
    impl CommandDrive for Even {
        fn drives(&self, env: usize) -> bool {
            env.is_multiple_of(2)
        }
        fn start(&self, _: usize) {
            self.starts.fetch_add(1, Ordering::Relaxed);
        }
        fn command(&self, _: usize, state: &DriveState) -> [f64; 3] {
            assert!(state
                .pose
                .iter()
                .chain(&state.velocity)
                .all(|v| v.is_finite()));
            [3.0, 2.0, 0.1 * state.time]
        }
        fn restart(&self, _: u64) {}
    }
    let cfg = TaskConfig {
        slowest_reset_share: 0.0,
        resample_s: [0.1, 0.2],
        ..TaskConfig::default()
    };
    let n = 4;
    let drive = Arc::new(Even {
        starts: AtomicUsize::new(0),
    });
    let mut t = task_with(n, cfg).with_command_drive(drive.clone());
    assert_eq!(
        drive.starts.load(Ordering::Relaxed),
        2,
        "one drive per driven reset"
    );
    let (offset, _) = find_term(chase_env::task::ACTOR_TERMS, "command_vx_vy_yaw_rate").unwrap();
    let (mut obs, mut cobs) = (vec![0.0f32; n * ACTOR_OBS], vec![0.0f32; n * CRITIC_OBS]);
    let zero = vec![0.0f32; n * 21];
    let command = |obs: &[f32], i: usize| -> [f64; 3] {
        std::array::from_fn(|j| obs[i * ACTOR_OBS + offset + j] as f64 / COMMAND_SCALE)
    };
    // Past several resample times (0.1-0.2 s): the driven ones still hear the drive.
    for k in 1..=15 {
        t.step(&zero);
        t.observe(&mut obs, &mut cobs);
        let time = k as f64 * t.dt();
        for i in (0..n).step_by(2) {
            let c = command(&obs, i);
            let want = [3.0, 0.75, 0.1 * time];
            assert!(
                c.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-4),
                "env {i} at {time} s: {c:?}"
            );
        }
    }
    for i in (1..n).step_by(2) {
        let c = command(&obs, i);
        assert!((c[1] - 0.75).abs() > 1e-3, "env {i} heard the drive: {c:?}");
    }
}

/// With `task.actor_linear_velocity` the policy's input ends with the base's body-frame
/// linear velocity after its stacked frames: exact at noise 0 (the critic's first three
/// numbers, its noise-free copy), within the noise otherwise; the frames before it are
/// those of a task without it; a noise out of range is refused by key.
#[test]
fn the_actor_reads_the_linear_velocity_estimate_after_its_frames() {
    use chase_env::task::LinearVelocityObservation;
    let h = 1;
    let with = |noise: Option<f64>| {
        task_with(
            3,
            TaskConfig {
                slowest_reset_share: 0.0,
                actor_history: h,
                actor_linear_velocity: noise.map(|noise| LinearVelocityObservation {
                    noise,
                    error_integral_s: None,
                }),
                ..TaskConfig::default()
            },
        )
    };
    let (mut plain, mut exact, mut noisy) = (with(None), with(Some(0.0)), with(Some(0.2)));
    let (n, a) = (plain.num_envs(), ACTOR_OBS);
    let stacked = a * (h + 1);
    assert_eq!(plain.obs_dim(), stacked);
    assert_eq!(
        (exact.obs_dim(), noisy.obs_dim()),
        (stacked + 3, stacked + 3)
    );
    let zero = vec![0.0f32; n * 21];
    let mut spread = 0.0f32;
    for step in 0..6 {
        let obs = |t: &mut chase_env::task::RunningTask| {
            let mut o = vec![0.0; n * t.obs_dim()];
            let mut c = vec![0.0; n * CRITIC_OBS];
            t.observe(&mut o, &mut c);
            (o, c)
        };
        let ((po, _), (eo, ec), (no, _)) = (obs(&mut plain), obs(&mut exact), obs(&mut noisy));
        let d = stacked + 3;
        for i in 0..n {
            let (e, c) = (&eo[i * d..(i + 1) * d], &ec[i * CRITIC_OBS..]);
            assert_eq!(
                &e[..stacked],
                &po[i * stacked..(i + 1) * stacked],
                "step {step}"
            );
            assert_eq!(&no[i * d..i * d + stacked], &e[..stacked], "step {step}");
            assert_eq!(
                &e[stacked..],
                &c[..3],
                "the exact estimate is the critic's velocity"
            );
            for k in 0..3 {
                let err = no[i * d + stacked + k] - e[stacked + k];
                assert!(err.abs() <= 0.2 + 1e-6, "step {step}: noise {err}");
                spread = spread.max(err.abs());
            }
        }
        if step == 5 {
            // The robots move: the estimate is not a constant.
            assert!(
                eo[stacked..stacked + 3].iter().any(|v| v.abs() > 0.05),
                "{:?}",
                &eo[stacked..stacked + 3]
            );
        }
        for t in [&mut plain, &mut exact, &mut noisy] {
            let out = t.step(&zero);
            assert!(
                out.dones.iter().all(|&x| !x),
                "a reset within the test's steps"
            );
        }
    }
    assert!(
        spread > 0.02,
        "the noisy estimate carries its noise ({spread})"
    );
    for noise in [-0.1, 1.5, f64::NAN] {
        let cfg = TaskConfig {
            actor_linear_velocity: Some(LinearVelocityObservation {
                noise,
                error_integral_s: None,
            }),
            ..TaskConfig::default()
        };
        assert_eq!(
            cfg.validate().unwrap_err().0,
            "task.actor_linear_velocity.noise"
        );
    }
}

/// With `error_integral_s` two numbers follow the estimate: `5 zeta`, zeta starting at 0
/// after the reset and moving by `lambda zeta + (1 - lambda) (c - v)` with the command of
/// each step and the heading-frame velocity after it, which is what the export metadata
/// tells a client to compute; the frames and the estimate before it are unchanged; a time
/// constant out of range is refused by key.
#[test]
fn the_actor_reads_the_velocity_error_integral_after_the_estimate() {
    use chase_env::task::observations::velocity::ERROR_INTEGRAL_TERM;
    use chase_env::task::LinearVelocityObservation;
    let tau = 0.5;
    let with = |error_integral_s: Option<f64>| {
        task_with(
            3,
            TaskConfig {
                slowest_reset_share: 0.0,
                actor_linear_velocity: Some(LinearVelocityObservation {
                    noise: 0.0,
                    error_integral_s,
                }),
                ..TaskConfig::default()
            },
        )
    };
    let (mut plain, mut integral) = (with(None), with(Some(tau)));
    let n = integral.num_envs();
    assert_eq!(integral.obs_dim(), plain.obs_dim() + 2);
    let command = [2.0, 0.3, 0.0];
    for t in [&mut plain, &mut integral] {
        for i in 0..n {
            t.set_command(i, command);
        }
    }
    let lambda = (-integral.dt() / tau).exp();
    let mut zeta = vec![[0.0f64; 2]; n];
    let zero = vec![0.0f32; n * 21];
    let mut largest = 0.0f64;
    for step in 0..8 {
        let obs = |t: &mut chase_env::task::RunningTask| {
            let mut o = vec![0.0; n * t.obs_dim()];
            let mut c = vec![0.0; n * CRITIC_OBS];
            t.observe(&mut o, &mut c);
            o
        };
        let (po, io) = (obs(&mut plain), obs(&mut integral));
        let (dp, di) = (plain.obs_dim(), integral.obs_dim());
        for i in 0..n {
            let row = &io[i * di..(i + 1) * di];
            assert_eq!(&row[..dp], &po[i * dp..(i + 1) * dp], "step {step}");
            for k in 0..2 {
                let want = ERROR_INTEGRAL_TERM.2 * zeta[i][k];
                assert!(
                    (row[dp + k] as f64 - want).abs() < 1e-5,
                    "step {step} env {i}: observed {} against {want}",
                    row[dp + k]
                );
                largest = largest.max(want.abs());
            }
        }
        for t in [&mut plain, &mut integral] {
            let out = t.step(&zero);
            assert!(
                out.dones.iter().all(|&x| !x),
                "a reset within the test's steps"
            );
        }
        for (i, z) in zeta.iter_mut().enumerate() {
            let v = integral.base_velocity(i);
            for k in 0..2 {
                z[k] = lambda * z[k] + (1.0 - lambda) * (command[k] - v[k]);
            }
        }
    }
    assert!(largest > 0.05, "the integral moved ({largest})");
    for tau in [0.0, -1.0, 10.5, f64::NAN] {
        let cfg = TaskConfig {
            actor_linear_velocity: Some(LinearVelocityObservation {
                noise: 0.1,
                error_integral_s: Some(tau),
            }),
            ..TaskConfig::default()
        };
        assert_eq!(
            cfg.validate().unwrap_err().0,
            "task.actor_linear_velocity.error_integral_s"
        );
    }
}
