//! SIGKILL at random points of a training run that checkpoints every iteration, then
//! `--resume`, again and again: the run still ends with the same `metrics.csv` as one
//! that was never interrupted, number for number. `CHASE_KILLS` sets the number of kills
//! tried (default 10, about 15 s; the run is 20 iterations per kill, so `CHASE_KILLS=50`
//! kills a 1000-iteration run about 50 times).
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn chase() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_chase"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("RUST_BACKTRACE");
    c
}

fn setup(dir: &Path, iterations: usize) -> PathBuf {
    let robot = chase_env::Robot::load_default().unwrap();
    let lib = chase_env::synthetic_gait::synthetic_library(&robot, &[3.0]);
    let lib_path = dir.join("lib.json");
    lib.save(&lib_path).unwrap();
    let cfg = chase_agents::train::TrainConfig {
        library: lib_path,
        num_envs: 8,
        steps_per_env: 8,
        iterations,
        checkpoint_every: 1,
        threads: 1,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: false,
        },
        ..Default::default()
    };
    let path = dir.join("train.toml");
    std::fs::write(&path, toml::to_string(&cfg).unwrap()).unwrap();
    path
}

/// The iteration of `run`'s checkpoint.
fn iteration(run: &Path) -> Option<usize> {
    let text = std::fs::read_to_string(run.join("checkpoint.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["iteration"].as_u64().map(|i| i as usize)
}

/// The logged numbers of a run, without the timing columns (samples/s vary).
fn numbers(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !header[i].ends_with("_sps"))
        .collect();
    text.lines()
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| c[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

#[test]
fn killed_runs_resume_bit_for_bit() {
    let kills: usize = std::env::var("CHASE_KILLS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let iterations = 20 * kills.max(10);
    let dir = std::env::temp_dir().join(format!("chase-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = setup(&dir, iterations);
    let straight = dir.join("straight");
    let t0 = Instant::now();
    let ok = chase()
        .args([
            "train",
            cfg.to_str().unwrap(),
            "--out",
            straight.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let full = t0.elapsed();

    let killed = dir.join("killed");
    let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    // Each kill waits for the checkpoint to pass a random iteration ahead of the last
    // one, then a random few milliseconds more, so it lands inside an iteration. Waiting
    // on the run's own progress, not on the clock of the straight run, keeps the kills
    // spread over the run on a loaded machine too (CI runs this beside other tests: a
    // clock-timed first kill once landed at iteration 163 of 200 and the resume ended
    // the run before the second).
    let per_kill = (iterations / kills).max(1) as u64;
    let mut done = false;
    let mut at: Vec<usize> = vec![];
    for k in 0..kills {
        let mut c = chase();
        if k == 0 {
            c.args([
                "train",
                cfg.to_str().unwrap(),
                "--out",
                killed.to_str().unwrap(),
            ]);
        } else {
            c.args(["train", "--resume", killed.to_str().unwrap()]);
        }
        let mut child = c
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let last = at.last().copied().unwrap_or(0);
        let target = last + 1 + (next() % per_kill) as usize;
        let started = Instant::now();
        let mut exited = false;
        loop {
            if child.try_wait().unwrap().is_some() {
                exited = true;
                break;
            }
            if iteration(&killed).is_some_and(|it| it >= target) {
                break;
            }
            assert!(
                started.elapsed() < full * 10 + std::time::Duration::from_secs(60),
                "the run made no progress to iteration {target}"
            );
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        if exited {
            done = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(next() % 20));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        if let Some(it) = iteration(&killed) {
            at.push(it);
        }
        if !killed.join("checkpoint.json").exists() {
            // Killed before the first checkpoint: start again.
            let _ = std::fs::remove_dir_all(&killed);
        }
    }
    // A kill after the last checkpoint (while the curve was drawn) left a complete run,
    // which a resume now refuses: there is nothing left to run.
    if !done && iteration(&killed) != Some(iterations) {
        let mut c = chase();
        if killed.join("checkpoint.json").exists() {
            c.args(["train", "--resume", killed.to_str().unwrap()]);
        } else {
            let _ = std::fs::remove_dir_all(&killed);
            c.args([
                "train",
                cfg.to_str().unwrap(),
                "--out",
                killed.to_str().unwrap(),
            ]);
        }
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    eprintln!(
        "killed {} times; the checkpoint after each kill: {at:?}",
        at.len()
    );
    assert!(
        at.windows(2).any(|w| w[1] > w[0]),
        "no kill landed between two checkpoints: {at:?}"
    );
    let (a, b) = (numbers(&straight), numbers(&killed));
    assert_eq!(a.len(), iterations + 1, "every iteration and the header");
    assert_eq!(a, b, "the killed-and-resumed run logged other numbers");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGINT (Ctrl-C) stops a run at the end of its iteration with a checkpoint of that
/// iteration (none is due by the config) and the curve; `--resume` then ends with the same
/// numbers as a run never interrupted.
#[test]
fn an_interrupted_run_checkpoints_and_resumes_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("chase-sigint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let iterations = 60;
    let cfg = setup(&dir, iterations);
    // No checkpoint is due before the end: the one after the interrupt is the interrupt's.
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("checkpoint_every = 1", "checkpoint_every = 1000");
    assert!(text.contains("checkpoint_every = 1000"));
    std::fs::write(&cfg, text).unwrap();
    let straight = dir.join("straight");
    let ok = chase()
        .args(["train", cfg.to_str().unwrap(), "--out"])
        .arg(&straight)
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );

    let run = dir.join("run");
    let child = chase()
        .args(["train", cfg.to_str().unwrap(), "--out"])
        .arg(&run)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupt once a few iterations are logged.
    let t0 = Instant::now();
    loop {
        let rows = std::fs::read_to_string(run.join("metrics.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows > 4 {
            break;
        }
        assert!(t0.elapsed().as_secs() < 120, "the run logged nothing");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(130),
        "an interrupted run exits 130 (SIGINT's code): {err}"
    );
    assert!(
        err.contains("interrupted: checkpoint of iteration"),
        "{err}"
    );
    let at = iteration(&run).expect("a checkpoint after the interrupt");
    assert!(
        at < iterations,
        "the run finished before the interrupt ({at})"
    );
    assert_eq!(
        numbers(&run).len(),
        at + 1,
        "the curve ends at the checkpoint"
    );
    assert!(run.join("learning_curve.svg").is_file());
    let ok = chase()
        .args(["train", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(numbers(&run), numbers(&straight), "interrupted at {at}");
    let _ = std::fs::remove_dir_all(&dir);
}
