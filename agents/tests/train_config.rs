//! Training configs: a typo, bad command shares or an unknown reward are named, and every
//! committed config under configs/train loads.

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
    let _ = std::fs::remove_dir_all(&dir);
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

#[test]
fn devices_are_parsed_and_a_missing_cuda_device_is_refused() {
    use chase_agents::train::parse_device;
    assert_eq!(parse_device("cpu").unwrap(), tch::Device::Cpu);
    for bad in ["gpu", "cuda:x", "cuda:-1", ""] {
        let e = parse_device(bad).unwrap_err();
        assert!(e.contains("expected cpu, cuda or cuda:N"), "{bad}: {e}");
    }
    let count = tch::Cuda::device_count();
    match parse_device("cuda") {
        Ok(d) => assert!(count > 0 && d == tch::Device::Cuda(0)),
        Err(e) => assert!(count == 0 && e.contains("sees 0 CUDA device"), "{e}"),
    }
    // One past the last device is refused whatever the machine.
    let past = format!("cuda:{count}");
    assert!(parse_device(&past).unwrap_err().contains("CUDA device"));
}

/// `[randomization]` sets the domain randomization's ranges; absent, a run draws the
/// authors' ranges; a bad range, an unknown key or a table with `randomize = false` is
/// refused by its key.
#[test]
fn the_randomization_table_is_read_and_checked() {
    use chase_agents::train::TrainConfig;
    let dir = std::env::temp_dir().join(format!("chase-traincfg-dr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(
        chase_env::config::repo_root().join("configs/train/running_kinematic.toml"),
    )
    .unwrap();
    let base = TrainConfig::load(
        &chase_env::config::repo_root().join("configs/train/running_kinematic.toml"),
    )
    .unwrap();
    assert_eq!(
        base.domain_randomization(),
        Some(chase_env::DomainRandomization::default())
    );
    let table = "\n[randomization]\nfoot_friction = [0.6, 1.6]\ntorso_mass_scale = [0.85, 1.15]\n\
        torso_com_offset_xy = 0.05\ntorso_com_offset_z = 0.01\njoint_frictionloss = [0.0, 0.0]\n\
        joint_damping = [0.0, 0.0]\narmature_scale = [0.95, 1.05]\nkp_scale = [0.9, 1.1]\n\
        kd_scale = [0.9, 1.1]\n\n[randomization.push]\nenabled = true\ninterval = [10.0, 15.0]\n\
        max_velocity = 0.75\n";
    let load = |name: &str, body: String| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        TrainConfig::load(&p)
    };
    let c = load("dr.toml", format!("{text}{table}")).unwrap();
    let dr = c.domain_randomization().unwrap();
    assert_eq!(dr.foot_friction, [0.6, 1.6]);
    assert_eq!(dr.kd_scale, [0.9, 1.1]);
    let e = load(
        "dr-bad.toml",
        format!("{text}{}", table.replace("[0.6, 1.6]", "[1.6, 0.6]")),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("dr-bad.toml") && e.contains("randomization.foot_friction"),
        "{e}"
    );
    let e = load(
        "dr-typo.toml",
        format!("{text}{}", table.replace("kp_scale", "kp_scal")),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("kp_scal"), "{e}");
    let e = load(
        "dr-off.toml",
        format!(
            "{}{table}",
            text.replace("randomize = true", "randomize = false")
        ),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("key `randomization`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
