//! The running task on the kinematic-retarget library (it lives in chase-env; its test is
//! here because building a library needs the clip loader).
use chase_env::gait::{GaitLibrary, ReferenceType};
use chase_env::task::{RunningTask, TaskConfig, ACTOR_OBS, CRITIC_OBS};
use chase_env::vec_env::VecEnv;
use chase_env::{DomainRandomization, Robot};
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::reference::kinematic_gait;
use chase_retarget::stride::{detect_contacts, find_steps, ContactConfig};
use std::sync::Arc;

/// The robot and a one-gait kinematic-retarget library from the human stride, or None
/// (with a note) when the LAFAN-G1 clips are not found.
fn one_gait_library() -> Option<(Robot, GaitLibrary)> {
    let Some(dir) = clip_dir(None) else {
        eprintln!("LAFAN-G1 clips not found (set CHASE_LAFAN_DIR): skipped");
        return None;
    };
    let robot = Robot::load_default().unwrap();
    let clip = Clip::load(&dir.join("sprint1_subject2.csv"), &robot).unwrap();
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    let steps = find_steps(&robot, &clip, &c, 2.5);
    let gaits = vec![kinematic_gait(&robot, &clip, &steps[0], 5)];
    let lib = GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        &robot,
        gaits,
        serde_json::Value::Null,
    );
    Some((robot, lib))
}

fn task(envs: usize) -> Option<RunningTask> {
    task_with(
        envs,
        TaskConfig {
            slowest_reset_share: 0.0,
            ..TaskConfig::default()
        },
    )
}

fn task_with(envs: usize, cfg: TaskConfig) -> Option<RunningTask> {
    let dir = clip_dir(None)?;
    let robot = Robot::load_default().unwrap();
    let clip = Clip::load(&dir.join("sprint1_subject2.csv"), &robot).ok()?;
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    let steps = find_steps(&robot, &clip, &c, 2.5);
    let gaits: Vec<_> = steps
        .iter()
        .take(3)
        .map(|s| kinematic_gait(&robot, &clip, s, 5))
        .collect();
    let lib = GaitLibrary::new(
        ReferenceType::KinematicRetarget,
        &robot,
        gaits,
        serde_json::Value::Null,
    );
    Some(RunningTask::new(
        Arc::new(robot),
        lib,
        cfg,
        envs,
        2,
        3,
        Some(DomainRandomization::default()),
    ))
}

#[test]
fn reset_observe_step_without_nan() {
    let Some(mut t) = task(8) else {
        eprintln!("LAFAN-G1 clips not found (set CHASE_LAFAN_DIR): skipped");
        return;
    };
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

#[test]
fn a_short_training_run_writes_metrics_and_a_checkpoint() {
    let Some((_, lib)) = one_gait_library() else {
        return;
    };
    let out = std::env::temp_dir().join(format!("chase-train-{}", std::process::id()));
    let lib_path = out.join("lib.json");
    lib.save(&lib_path).unwrap();
    let cfg = chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 8,
        steps_per_env: 8,
        iterations: 2,
        checkpoint_every: 1,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            init_std: 1.0,
            actor_output_scale: 1.0,
        },
        ..Default::default()
    };
    let stats = chase_agents::train::train(&cfg, &out, false, |_| {}).unwrap();
    assert_eq!(stats.len(), 2);
    assert!(stats
        .iter()
        .all(|s| s.mean_reward.is_finite() && s.update.value.is_finite()));
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
    assert!(
        out.join("model.ot").is_file()
            && out.join("run.json").is_file()
            && out.join("learning_curve.svg").is_file()
    );
}

/// 4 iterations straight, and 2 + a resume for 2 more, with domain randomization and
/// pushes on: the resumed iterations log the same numbers to the last digit (the
/// environments, their randomization and RNGs, the episode statistics, the networks, Adam
/// and the random streams are all restored).
#[test]
fn a_resumed_run_continues_bit_for_bit() {
    let Some((_, lib)) = one_gait_library() else {
        return;
    };
    let root = std::env::temp_dir().join(format!("chase-resume-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let lib_path = root.join("lib.json");
    lib.save(&lib_path).unwrap();
    let mut cfg = chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 6,
        steps_per_env: 40,
        iterations: 4,
        checkpoint_every: 2,
        threads: 2,
        randomize: true,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            init_std: 1.0,
            actor_output_scale: 1.0,
        },
        ..Default::default()
    };
    let straight = chase_agents::train::train(&cfg, &root.join("straight"), false, |_| {}).unwrap();
    cfg.iterations = 2;
    let split = root.join("split");
    chase_agents::train::train(&cfg, &split, false, |_| {}).unwrap();
    assert!(split.join("env_state.json").is_file());
    cfg.iterations = 4;
    let resumed = chase_agents::train::train(&cfg, &split, true, |_| {}).unwrap();
    assert_eq!(resumed.len(), 2);
    // 40 steps of 6 robots with the untrained policy: some episodes ended.
    assert!(straight.iter().any(|s| s.mean_episode_length.is_finite()));
    let key = |s: &chase_agents::runner::IterationStats| {
        let u = s.update;
        format!(
            "{} {} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e}",
            s.iteration,
            s.samples,
            s.mean_reward,
            s.mean_episode_return,
            s.mean_episode_length,
            u.surrogate,
            u.value,
            u.entropy,
            u.kl,
            u.learning_rate
        )
    };
    for (a, b) in straight[2..].iter().zip(&resumed) {
        assert_eq!(key(a), key(b));
    }
    // metrics.csv holds each iteration once.
    let csv = std::fs::read_to_string(split.join("metrics.csv")).unwrap();
    let its: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(its, ["0", "1", "2", "3"]);
}

/// A policy is refused a library whose gait for the commanded speed it never trained on.
#[test]
fn a_policy_is_refused_a_gait_it_was_not_trained_on() {
    let Some((robot, lib)) = one_gait_library() else {
        return;
    };
    let (speed, period) = (lib.gaits[0].speed, lib.gaits[0].period());
    let mut meta =
        chase_agents::export::PolicyMetadata::for_robot(&robot, 0.02, vec![(speed, period)], "{}");
    meta.check_gait(&lib, "lib.json", speed, "p.pt").unwrap();
    meta.gait_periods = vec![(speed + 0.4, period)];
    let e = meta
        .check_gait(&lib, "lib.json", speed, "p.pt")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("lib.json") && e.contains("p.pt") && e.contains("--library"),
        "{e}"
    );
    meta.gait_periods = vec![(speed, period * 1.1)];
    assert!(meta.check_gait(&lib, "lib.json", speed, "p.pt").is_err());
}

/// The learning-target protocol runs an exported (untrained) policy end to end: every
/// robot is accounted for, the trace covers the episode, and a bad robot config is named.
#[test]
fn the_learning_target_protocol_runs_an_exported_policy() {
    let Some((robot, lib)) = one_gait_library() else {
        return;
    };
    let (speed, period) = (lib.gaits[0].speed, lib.gaits[0].period());
    let out = std::env::temp_dir().join(format!("chase-target-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let lib_path = out.join("lib.json");
    lib.save(&lib_path).unwrap();
    let net = chase_agents::ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: 0.01,
    };
    let mut ppo = chase_agents::Ppo::new(
        chase_env::task::ACTOR_OBS as i64,
        chase_env::task::CRITIC_OBS as i64,
        21,
        &net,
        Default::default(),
    );
    let meta =
        chase_agents::export::PolicyMetadata::for_robot(&robot, 0.02, vec![(speed, period)], "{}");
    let policy = out.join("policy.pt");
    chase_agents::export::export(&mut ppo.vs, &ppo.model, &meta, &policy).unwrap();
    let robot_cfg = chase_env::config::RobotConfig::default_path();
    let r = chase_agents::eval::running_target(&policy, &lib_path, &robot_cfg, speed, 3, 6.0, 1, 0)
        .unwrap();
    assert_eq!(r.trace.len(), 300);
    assert!(r.mean_episode_s > 0.0 && r.mean_episode_s <= 6.0);
    // The robots up never increase, and end at the survivors.
    assert!(r.trace.windows(2).all(|w| w[1].2 <= w[0].2) && r.trace[0].2 <= 3);
    assert_eq!(r.trace.last().unwrap().2, r.survivors);
    // An untrained policy does not run 6 s at the human's speed.
    assert!(r.mean_episode_s < 6.0, "{r:?}");
    let e = chase_agents::eval::running_target(
        &policy,
        &lib_path,
        std::path::Path::new("configs/robot/none.toml"),
        speed,
        3,
        6.0,
        1,
        0,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("none.toml"), "{e}");
}

#[test]
fn bad_training_configs_are_named() {
    let dir = std::env::temp_dir().join(format!("chase-traincfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(
        chase_env::config::repo_root().join("configs/train/running_kinematic.toml"),
    )
    .unwrap();
    let p = dir.join("typo.toml");
    std::fs::write(&p, text.replace("num_envs =", "num_env =")).unwrap();
    let e = chase_agents::train::TrainConfig::load(&p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("typo.toml") && e.contains("num_env"), "{e}");
    let p = dir.join("shares.toml");
    std::fs::write(&p, text.replace("    0.55,\n]", "    0.65,\n]")).unwrap();
    let e = chase_agents::train::TrainConfig::load(&p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("task.command_shares"), "{e}");
    let p = dir.join("reward.toml");
    std::fs::write(&p, text.replace("clf_tracking =", "clf_trackin =")).unwrap();
    let e = chase_agents::train::TrainConfig::load(&p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("clf_trackin"),
        "an unknown reward name must be named: {e}"
    );
}

#[test]
fn every_committed_training_config_loads() {
    let root = chase_env::config::repo_root().join("configs/train");
    let mut paths = vec![];
    for dir in [root.clone(), root.join("table1")] {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().and_then(|x| x.to_str()) == Some("toml") {
                paths.push(p);
            }
        }
    }
    assert!(paths.len() >= 11, "{paths:?}");
    for p in &paths {
        let c = chase_agents::train::TrainConfig::load(p).unwrap();
        if p.to_string_lossy().contains("mimic") {
            assert!(c.task.rewards.mimic > 0.0 && c.task.rewards.clf_tracking == 0.0);
        }
    }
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
    let run = |max_lag_m: f64| -> Option<usize> {
        let cfg = TaskConfig {
            slowest_reset_share: 0.0,
            max_lag_m,
            ..TaskConfig::default()
        };
        let mut t = task_with(4, cfg)?;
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
        Some(*first.iter().max().unwrap())
    };
    let Some(with) = run(0.1) else {
        eprintln!("LAFAN-G1 clips not found (set CHASE_LAFAN_DIR): skipped");
        return;
    };
    let without = run(0.0).unwrap();
    println!("all four episodes ended by step {with} with the lag limit, {without} without");
    assert!(with + 10 < without, "{with} / {without}");
}
