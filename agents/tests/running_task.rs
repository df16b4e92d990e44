//! The running task under PPO, on a synthetic one-gait library (`chase_env::synthetic_gait`:
//! no LAFAN data): a short training run writes its metrics and checkpoint, a resumed run
//! continues bit for bit, a policy is refused a gait it was not trained on, and the
//! learning-target protocol runs an exported policy.
use chase_env::gait::GaitLibrary;
use chase_env::synthetic_gait::synthetic_library;
use chase_env::Robot;

/// The robot and a one-gait synthetic library at 3 m/s.
fn one_gait_library() -> (Robot, GaitLibrary) {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &[3.0]);
    lib.check(&robot, "synthetic").unwrap();
    (robot, lib)
}

/// An empty folder of this process for test `name`.
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("chase-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A tiny run on the one-gait library, saved into `dir`: 8 robots, 8 steps, `iterations`.
fn tiny_run(dir: &std::path::Path, iterations: usize) -> chase_agents::train::TrainConfig {
    let (_, lib) = one_gait_library();
    let lib_path = dir.join("lib.json");
    lib.save(&lib_path).unwrap();
    chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 8,
        steps_per_env: 8,
        iterations,
        checkpoint_every: 1,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: false,
        },
        ..Default::default()
    }
}

#[test]
fn a_short_training_run_writes_metrics_and_a_checkpoint() {
    let out = fresh_dir("train");
    let cfg = tiny_run(&out, 2);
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
            && out.join("reward_terms.svg").is_file()
            && out.join("robot.json").is_file()
    );
    // One column per declared reward term.
    let header = csv.lines().next().unwrap();
    for name in chase_env::task::reward_term_names() {
        assert!(
            header.split(',').any(|c| c == name),
            "{name} not in {header}"
        );
    }
    // The export carries a deployment record, and the file runs from it alone.
    let policy_path = out.join("policy.pt");
    let (meta, agreement) = chase_agents::play::export_run(&out, &policy_path).unwrap();
    chase_agents::export::check_agreement(&agreement, &policy_path).unwrap();
    assert_eq!(
        (meta.format, meta.observation_history),
        (chase_agents::export::METADATA_FORMAT, 0)
    );
    assert!(
        meta.observation_tail.is_empty()
            && meta.linear_velocity_noise.is_none()
            && meta.velocity_error_integral_s.is_none(),
        "a run without the estimate has no tail, no estimate noise and no integral"
    );
    let dep = meta.deployment.as_ref().unwrap();
    let robot = std::sync::Arc::new(chase_env::Robot::load_default().unwrap());
    assert_eq!(dep.gaits.len(), 1);
    assert_eq!(dep.running_starts[0].qpos.len(), robot.model.nq());
    assert_eq!(dep.qpos_joint_names.len() + 7, robot.model.nq());
    assert_eq!(dep.effort_limit, robot.effort);
    // And a training record: the checkpoint it is and the commits.
    let tr = meta.training.as_ref().expect("a training record");
    let ck: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap())
            .unwrap();
    assert_eq!(tr.iteration as u64, ck["iteration"].as_u64().unwrap());
    assert_eq!(tr.samples, ck["samples"].as_u64().unwrap());
    assert!(tr.iteration > 0 && !tr.trained_at_commit.is_empty());
    let policy = chase_agents::export::Policy::load(&policy_path, &robot).unwrap();
    assert_eq!(policy.metadata, meta);
    let r = chase_agents::deploy::run_deployed(
        &policy,
        robot.clone(),
        dep.gaits[0].speed,
        2,
        6.0,
        None,
        1,
        0,
    )
    .unwrap();
    assert_eq!(r.envs, 2);
    assert!(r.leg_clearance.samples > 0 && r.leg_clearance.min_m.is_finite());
    let _ = std::fs::remove_dir_all(&out);
}

/// Trains a one-iteration run in `NAME-base`, then fine-tunes it in `NAME` with `change`
/// applied to its config; returns both folders and what the fine-tune said.
fn fine_tune_a_tiny_run(
    name: &str,
    change: impl FnOnce(&mut chase_agents::train::TrainConfig),
) -> (std::path::PathBuf, std::path::PathBuf, Vec<String>) {
    let base = fresh_dir(&format!("{name}-base"));
    let cfg = tiny_run(&base, 1);
    chase_agents::train::train(&cfg, &base, false, |_| {}).unwrap();
    let out = fresh_dir(name);
    let mut cfg = cfg.clone();
    cfg.init_from = Some(base.clone());
    change(&mut cfg);
    let said = std::cell::RefCell::new(vec![]);
    chase_agents::train::train(&cfg, &out, false, |m| said.borrow_mut().push(m.to_string()))
        .unwrap();
    (base, out, said.into_inner())
}

/// A run with an observation history fine-tunes a run without one (its actor's input
/// widened, the new weights 0), exports a policy whose metadata says how many frames it
/// reads, and that file runs from its metadata alone.
#[test]
fn a_policy_with_an_observation_history_trains_exports_and_deploys() {
    let (base, out, said) = fine_tune_a_tiny_run("history", |cfg| cfg.task.actor_history = 2);
    assert!(
        said.iter().any(|m| m.contains("widened by 148")),
        "{said:?}"
    );
    let policy_path = out.join("policy.pt");
    let (meta, agreement) = chase_agents::play::export_run(&out, &policy_path).unwrap();
    chase_agents::export::check_agreement(&agreement, &policy_path).unwrap();
    let frame = chase_env::task::ACTOR_OBS;
    assert_eq!((meta.observation_history, meta.obs_dim()), (2, 3 * frame));
    let robot = std::sync::Arc::new(chase_env::Robot::load_default().unwrap());
    let policy = chase_agents::export::Policy::load(&policy_path, &robot).unwrap();
    let speed = meta.deployment.as_ref().unwrap().gaits[0].speed;
    let r = chase_agents::deploy::run_deployed(&policy, robot, speed, 2, 6.0, None, 1, 0).unwrap();
    assert!(r.leg_clearance.samples > 0);
    let _ = std::fs::remove_dir_all(&base);
    let _ = std::fs::remove_dir_all(&out);
}

/// 4 iterations straight, and 2 + a resume for 2 more, with domain randomization,
/// pushes and observation normalization on: the resumed iterations log the same numbers to the last digit (the
/// environments, their randomization and RNGs, the episode statistics, the networks and
/// their input statistics, Adam and the random streams are all restored).
#[test]
fn a_resumed_run_continues_bit_for_bit() {
    resumes_bit_for_bit("resume", None);
}

/// With half the robots driven by the G1's autonomy stack on virtual courses (closed loop,
/// `[stack_drive]`), a resumed run is still the straight run: the drives restart at each
/// checkpoint in both (and without that restart at the resume it is not: the drives'
/// commands reach the robots).
#[test]
fn a_run_driven_by_the_stack_resumes_bit_for_bit() {
    let drive = chase_autonomy::drive::StackDriveConfig {
        share: 0.5,
        stack: "configs/autonomy/g1.toml".into(),
        speed: [2.5, 2.5],
        kind: chase_autonomy::course::CourseKind::Mixed,
    };
    let root = resumes_bit_for_bit("resume-drive", Some(drive.clone()));
    let saved = root.join("split").join(chase_agents::train::STACK_FILE);
    assert!(saved.is_file(), "the run keeps the stack it drove with");
    let _ = std::fs::remove_dir_all(&root);
    // A share out of range and speeds past the stack's forward limit are refused by key.
    let (_, lib) = one_gait_library();
    let dir = fresh_dir("drive-bad");
    let lib_path = dir.join("lib.json");
    lib.save(&lib_path).unwrap();
    for (bad, key) in [
        (
            chase_autonomy::drive::StackDriveConfig {
                share: 1.5,
                ..drive.clone()
            },
            "stack_drive.share",
        ),
        (
            chase_autonomy::drive::StackDriveConfig {
                speed: [2.0, 9.0],
                ..drive.clone()
            },
            "stack_drive.speed",
        ),
    ] {
        let cfg = chase_agents::train::TrainConfig {
            library: lib_path.clone(),
            stack_drive: Some(bad),
            ..Default::default()
        };
        let out = dir.join("run");
        let e = chase_agents::train::train(&cfg, &out, false, |_| {}).unwrap_err();
        assert!(e.to_string().contains(key), "{e}");
        assert!(!out.exists(), "a refused config writes no run folder");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run of 4 iterations against the same run stopped after 2 and resumed; returns the
/// root folder of both (removed when `drive` is None).
fn resumes_bit_for_bit(
    name: &str,
    drive: Option<chase_autonomy::drive::StackDriveConfig>,
) -> std::path::PathBuf {
    let (_, lib) = one_gait_library();
    let root = fresh_dir(name);
    let lib_path = root.join("lib.json");
    lib.save(&lib_path).unwrap();
    let driven = drive.is_some();
    let cfg = chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 6,
        steps_per_env: 40,
        iterations: 4,
        checkpoint_every: 2,
        threads: 2,
        randomize: true,
        stack_drive: drive,
        // With the input statistics on, so that they too resume exactly.
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: true,
        },
        ..Default::default()
    };
    let straight = chase_agents::train::train(&cfg, &root.join("straight"), false, |_| {}).unwrap();
    // Stopped by `--until` at the checkpoint of iteration 2, the config untouched.
    let split = root.join("split");
    let first = chase_agents::train::train_until(&cfg, &split, false, Some(2), |_| {}).unwrap();
    assert_eq!(first.len(), 2);
    assert!(split.join("env_state.json").is_file());
    // Not past where the run stands, and not off its checkpoint schedule.
    for (n, says) in [
        (2, "at iteration 2 already"),
        (3, "off the checkpoint schedule"),
    ] {
        let e = chase_agents::train::train_until(&cfg, &split, true, Some(n), |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("--until {n}")) && e.contains(says),
            "{e}"
        );
    }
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
    if !driven {
        let _ = std::fs::remove_dir_all(&root);
    }
    root
}

/// A policy is refused a library whose gait for the commanded speed it never trained on.
#[test]
fn a_policy_is_refused_a_gait_it_was_not_trained_on() {
    let (robot, lib) = one_gait_library();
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
    let (robot, lib) = one_gait_library();
    let (speed, period) = (lib.gaits[0].speed, lib.gaits[0].period());
    let out = fresh_dir("target");
    let lib_path = out.join("lib.json");
    lib.save(&lib_path).unwrap();
    let net = chase_agents::ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: 0.01,
        normalize_observations: false,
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
    let _ = std::fs::remove_dir_all(&out);
}

/// `chase bench train`'s breakdown: every part of collection is measured, and the parts
/// the runner times add up to no more than the collection time they split (the rest is
/// the clock and the device copies).
#[test]
fn the_training_bench_splits_collection_into_its_parts() {
    let dir = fresh_dir("bench-train");
    let cfg = tiny_run(&dir, 1);
    let rows = chase_agents::bench::bench_train(&cfg, &[1, 2], 2).unwrap();
    assert_eq!(rows.iter().map(|r| r.threads).collect::<Vec<_>>(), [1, 2]);
    for r in &rows {
        let m = r.micros_per_sample;
        let parts = [m.env_step, m.inference, m.observe, m.storage, m.returns];
        assert!(
            parts
                .iter()
                .chain([&m.physics_alone, &m.learning])
                .all(|&x| x > 0.0),
            "{m:?}"
        );
        let collect_us = 1e6 / r.collect_sps;
        let sum: f64 = parts.iter().sum();
        assert!(
            sum <= collect_us * 1.001,
            "parts {sum} us > collection {collect_us} us"
        );
        assert!(
            sum >= 0.8 * collect_us,
            "parts {sum} us cover little of {collect_us} us"
        );
        let total_us = 1e6 / r.total_sps;
        assert!(
            (total_us - collect_us - m.learning).abs() < 1e-6 * total_us,
            "{r:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run whose actor reads the linear-velocity estimate fine-tunes a run without it (three
/// input columns more, weighted 0), exports a policy whose metadata names the tail
/// (format 4) and the estimate's training noise (format 5), Table I draws the estimate
/// with that noise unless told otherwise, and the deployed protocols run it from its
/// metadata alone.
#[test]
fn a_policy_reading_the_linear_velocity_trains_exports_and_deploys() {
    let (base, out, said) = fine_tune_a_tiny_run("velocity", |cfg| {
        cfg.task.actor_linear_velocity = Some(chase_env::task::LinearVelocityObservation {
            noise: 0.1,
            error_integral_s: None,
        })
    });
    assert!(said.iter().any(|m| m.contains("widened by 3")), "{said:?}");
    let policy_path = out.join("policy.pt");
    let (meta, agreement) = chase_agents::play::export_run(&out, &policy_path).unwrap();
    chase_agents::export::check_agreement(&agreement, &policy_path).unwrap();
    let frame = chase_env::task::ACTOR_OBS;
    assert_eq!(meta.format, chase_agents::export::METADATA_FORMAT);
    assert_eq!(meta.velocity_error_integral_s, None);
    assert_eq!(meta.linear_velocity_noise, Some(0.1));
    assert_eq!(meta.obs_dim(), frame + 3);
    assert_eq!(
        meta.observation_tail,
        chase_agents::export::linear_velocity_tail()
    );
    let robot = std::sync::Arc::new(chase_env::Robot::load_default().unwrap());
    let policy = chase_agents::export::Policy::load(&policy_path, &robot).unwrap();
    assert!(policy.metadata.observes_linear_velocity());
    let speed = meta.deployment.as_ref().unwrap().gaits[0].speed;
    let r = chase_agents::deploy::run_deployed(&policy, robot.clone(), speed, 2, 6.0, None, 1, 0)
        .unwrap();
    assert!(r.leg_clearance.samples > 0);
    // Table I keeps the policy's own training noise on the estimate, or the flag's.
    let lib = base.join("lib.json");
    let robot_config = chase_env::config::RobotConfig::default_path();
    for (flag, drawn) in [(None, 0.1), (Some(0.0), 0.0)] {
        let r = chase_agents::eval::velocity_tracking(
            &policy_path,
            &lib,
            &robot_config,
            &[speed],
            1,
            1,
            0,
            flag,
        )
        .unwrap();
        assert_eq!(
            r[0].velocity_noise,
            Some(drawn),
            "--velocity-noise {flag:?}"
        );
    }
    // A noise outside its range, or one without the estimate, is refused by name; an
    // export before format 5 trained with the protocol's amplitude.
    let mut loud = meta.clone();
    loud.linear_velocity_noise = Some(1.5);
    let e = loud.check(&robot, "loud.pt").unwrap_err().to_string();
    assert!(e.contains("linear_velocity_noise = 1.5"), "{e}");
    let mut blind = meta.clone();
    blind.observation_tail.clear();
    let e = blind.check(&robot, "blind.pt").unwrap_err().to_string();
    assert!(e.contains("linear_velocity_noise without"), "{e}");
    let mut before = meta.clone();
    (before.format, before.linear_velocity_noise) = (4, None);
    assert_eq!(
        before.training_velocity_noise(),
        chase_env::task::config::PROTOCOL_VELOCITY_NOISE
    );
    // A tail this chase does not know is refused by name.
    let mut odd = meta.clone();
    odd.observation_tail = vec![("base_height".into(), 1, 1.0)];
    let e = odd.check(&robot, "odd.pt").unwrap_err().to_string();
    assert!(e.contains("observation_tail"), "{e}");
    let _ = std::fs::remove_dir_all(&base);
    let _ = std::fs::remove_dir_all(&out);
}

/// A run whose actor reads the velocity error integral fine-tunes a run without the tail
/// (five columns more, weighted 0), exports format 6 with the integral's term and time
/// constant, and the deployed robots compute the integral as the metadata says: `zeta_0 =
/// 0`, then `lambda zeta + (1 - lambda) (c - v)` with the last step's command and the
/// heading-frame velocity at each step. A term without its time constant, or one out of
/// range, is refused by name.
#[test]
fn a_policy_reading_the_velocity_error_integral_trains_exports_and_deploys() {
    let tau = 0.8;
    let (base, out, said) = fine_tune_a_tiny_run("integral", |cfg| {
        cfg.task.actor_linear_velocity = Some(chase_env::task::LinearVelocityObservation {
            noise: 0.1,
            error_integral_s: Some(tau),
        })
    });
    assert!(said.iter().any(|m| m.contains("widened by 5")), "{said:?}");
    let policy_path = out.join("policy.pt");
    let (meta, agreement) = chase_agents::play::export_run(&out, &policy_path).unwrap();
    chase_agents::export::check_agreement(&agreement, &policy_path).unwrap();
    assert_eq!(meta.format, 6);
    assert_eq!(meta.velocity_error_integral_s, Some(tau));
    assert_eq!(meta.obs_dim(), chase_env::task::ACTOR_OBS + 5);
    let names: Vec<&str> = meta.observation_tail.iter().map(|t| t.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "base_linear_velocity_body",
            "velocity_error_integral_heading"
        ]
    );
    let robot = std::sync::Arc::new(chase_env::Robot::load_default().unwrap());
    let policy = chase_agents::export::Policy::load(&policy_path, &robot).unwrap();
    let speed = meta.deployment.as_ref().unwrap().gaits[0].speed;
    // The deployed integral, step by step, against the recurrence.
    let start = chase_agents::deploy::DeployStart::new(&policy, &robot, speed).unwrap();
    let envs = 2;
    let mut sim = start.sim(robot.clone(), envs, 1, 0, None);
    let policies = std::slice::from_ref(&policy);
    let mut buffers =
        chase_agents::deploy::PolicyStep::for_policies(envs, robot.num_joints(), policies);
    let command = [speed + 0.4, 0.2, 0.0];
    let lambda = (-meta.policy_dt / tau).exp();
    let mut zeta = vec![[0.0f64; 2]; envs];
    let mut largest = 0.0f64;
    for k in 0..10 {
        for (i, z) in zeta.iter_mut().enumerate().filter(|_| k > 0) {
            let d = sim.data(i);
            let yaw = chase_env::spatial::yaw_of(&d.qpos()[3..7]);
            let v = chase_env::spatial::heading_velocity(yaw, d.qvel());
            for c in 0..2 {
                z[c] = lambda * z[c] + (1.0 - lambda) * (command[c] - v[c]);
            }
        }
        buffers.step(&policy, &robot, &mut sim, command, 0.0);
        for (i, want) in zeta.iter().enumerate() {
            let got = buffers.error_integral(0, i).unwrap();
            for c in 0..2 {
                assert!(
                    (got[c] - want[c]).abs() < 1e-12,
                    "step {k}: {got:?} against {want:?}"
                );
                largest = largest.max(want[c].abs());
            }
        }
    }
    assert!(largest > 0.02, "the integral moved ({largest})");
    let r = chase_agents::deploy::run_deployed(&policy, robot.clone(), speed, 2, 6.0, None, 1, 0)
        .unwrap();
    assert!(r.leg_clearance.samples > 0);
    // The tail and its time constant come together, and the constant is in range.
    let mut untimed = meta.clone();
    untimed.velocity_error_integral_s = None;
    let e = untimed.check(&robot, "untimed.pt").unwrap_err().to_string();
    assert!(e.contains("observation_tail"), "{e}");
    let mut slow = meta.clone();
    slow.velocity_error_integral_s = Some(60.0);
    let e = slow.check(&robot, "slow.pt").unwrap_err().to_string();
    assert!(e.contains("velocity_error_integral_s = 60"), "{e}");
    let mut blind = meta.clone();
    blind.observation_tail.clear();
    blind.linear_velocity_noise = None;
    let e = blind.check(&robot, "blind.pt").unwrap_err().to_string();
    assert!(e.contains("velocity_error_integral_s without"), "{e}");
    let _ = std::fs::remove_dir_all(&base);
    let _ = std::fs::remove_dir_all(&out);
}
