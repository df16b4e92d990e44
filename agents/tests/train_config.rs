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
