//! A checkpoint is whole or absent: the record of `checkpoint.json` (file hashes) verifies a
//! resume, a committed checkpoint whose renames were cut short is rolled forward, staged
//! files of an uncommitted one are dropped, and a torn checkpoint is refused by name.
use chase_agents::checkpoint::{recover, staged, FILES};
use chase_env::synthetic_gait::synthetic_library;
use chase_env::Robot;

fn trained_run(name: &str) -> std::path::PathBuf {
    trained_run_seeded(name, 1).0
}

fn trained_run_seeded(
    name: &str,
    seed: u64,
) -> (std::path::PathBuf, chase_agents::train::TrainConfig) {
    let robot = Robot::load_default().unwrap();
    let lib = synthetic_library(&robot, &[3.0]);
    let out = std::env::temp_dir().join(format!("chase-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let lib_path = out.join("lib.json");
    lib.save(&lib_path).unwrap();
    let cfg = chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 4,
        steps_per_env: 4,
        iterations: 2,
        checkpoint_every: 1,
        threads: 1,
        seed,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: false,
        },
        ..Default::default()
    };
    chase_agents::train::train(&cfg, &out, false, |_| {}).unwrap();
    (out, cfg)
}

#[test]
fn a_checkpoint_is_verified_rolled_forward_or_refused() {
    let out = trained_run("verify");
    let info = recover(&out).unwrap();
    assert_eq!(info.iteration, 2);
    assert_eq!(info.files.len(), FILES.len());
    let model = out.join("model.ot");
    let good = std::fs::read(&model).unwrap();

    // Killed after the commit, before the rename of model.ot: rolled forward.
    std::fs::write(staged(&out, "model.ot"), &good).unwrap();
    std::fs::write(&model, b"the previous iteration's model").unwrap();
    recover(&out).unwrap();
    assert_eq!(std::fs::read(&model).unwrap(), good);
    assert!(!staged(&out, "model.ot").exists());

    // Killed while staging the next checkpoint (before its commit): the staged file goes,
    // the checkpoint in place stays.
    std::fs::write(staged(&out, "adam.ot"), b"half written").unwrap();
    recover(&out).unwrap();
    assert!(!staged(&out, "adam.ot").exists());

    // A file that matches neither: refused, by name.
    std::fs::write(&model, b"garbage").unwrap();
    let e = recover(&out).unwrap_err().to_string();
    assert!(e.contains("model.ot") && e.contains("torn"), "{e}");
    let mut cfg = chase_agents::train::run_config(&out).unwrap();
    // Extended by one iteration (a finished run is refused as complete first).
    cfg.iterations = 3;
    let e = chase_agents::train::train(&cfg, &out, true, |_| {})
        .expect_err("a torn checkpoint does not resume")
        .to_string();
    assert!(e.contains("torn"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_resume_refuses_the_checkpoint_of_a_run_with_another_seed() {
    let (mine, mut cfg) = trained_run_seeded("seed-mine", 1);
    let (other, _) = trained_run_seeded("seed-other", 2);
    // The whole checkpoint of the other run (its hashes match its files).
    for f in ["model.ot", "adam.ot", "env_state.json", "checkpoint.json"] {
        std::fs::copy(other.join(f), mine.join(f)).unwrap();
    }
    cfg.iterations = 3;
    let e = chase_agents::train::train(&cfg, &mine, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("env_state.json") && e.contains("seed 2") && e.contains("seed is 1"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&mine);
    let _ = std::fs::remove_dir_all(&other);
}

#[test]
fn an_export_that_fails_its_check_leaves_nothing_at_the_destination() {
    let out = trained_run("export");
    let dest = out.join("policy.pt");
    std::fs::write(&dest, b"the previous export").unwrap();
    // No action difference is accepted: the check fails after the reload.
    let e = chase_agents::play::export_run_within(&out, &dest, -1.0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("policy.pt") && e.contains("nothing written there"),
        "{e}"
    );
    assert_eq!(std::fs::read(&dest).unwrap(), b"the previous export");
    let fresh = out.join("fresh.pt");
    assert!(chase_agents::play::export_run_within(&out, &fresh, -1.0).is_err());
    assert!(!fresh.exists());
    let leftovers: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("staged") || n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // Within the real limit it is moved into place and loads.
    chase_agents::play::export_run(&out, &fresh).unwrap();
    let robot = Robot::load_default().unwrap();
    chase_agents::export::Policy::load(&fresh, &robot).unwrap();
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_folder_is_written_by_one_process_at_a_time() {
    let (out, mut cfg) = trained_run_seeded("locked", 1);
    cfg.iterations = 3;
    // Another trainer holds the folder: a resume is refused and changes nothing.
    let held = chase_agents::train::lock_run_folder(&out).unwrap();
    let metrics = std::fs::read(out.join("metrics.csv")).unwrap();
    let e = chase_agents::train::train(&cfg, &out, true, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("another `chase train`"), "{e}");
    assert_eq!(std::fs::read(out.join("metrics.csv")).unwrap(), metrics);
    // Released (as at that process's exit), the same resume runs.
    drop(held);
    let more = chase_agents::train::train(&cfg, &out, true, |_| {}).unwrap();
    assert_eq!(more.len(), 1);
    let _ = std::fs::remove_dir_all(&out);
}
