//! Bad input at the command line gets a one-line error that names the flag, file or key, a
//! non-zero exit, and no panic; nothing is written where it was refused.
use std::path::PathBuf;
use std::process::Command;

const POLICY: &str = "checkpoints/running-36-honest/policy.pt";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `chase args` in the repository root; returns (success, stderr).
fn chase(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_chase"))
        .args(args)
        .current_dir(root())
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("the chase binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `chase args` in the repository root; returns (success, stdout, stderr).
fn chase_out(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_chase"))
        .args(args)
        .current_dir(root())
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("the chase binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn refused(args: &[&str], needle: &str) {
    let (ok, err) = chase(args);
    assert!(!ok, "chase {args:?} succeeded");
    assert!(!err.contains("panicked"), "chase {args:?} panicked:\n{err}");
    assert!(
        err.contains(needle),
        "chase {args:?}: {err:?} does not name {needle:?}"
    );
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chase-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn bad_numbers_are_named() {
    refused(&["sim", "--seconds=-1"], "--seconds -1");
    refused(&["sim", "--seconds=inf"], "--seconds inf");
    refused(&["sim", "--gain-scale=nan"], "--gain-scale NaN");
    for speed in ["nan", "inf", "1e30", "-1", "0"] {
        refused(
            &[
                "play",
                POLICY,
                &format!("--speed={speed}"),
                "--seconds",
                "1",
            ],
            "speed",
        );
    }
    // Outside the command range the policy trained on (3.52-3.7 m/s), before any library.
    refused(
        &["play", POLICY, "--speed=9", "--seconds", "1"],
        "trained on forward commands",
    );
    refused(&["eval", "target", POLICY, "--threads", "0"], "--threads 0");
    refused(
        &["eval", "target", POLICY, "--seconds=1e9"],
        "--seconds 1e9",
    );
    refused(&["eval", "deployed", POLICY, "--envs", "0"], "--envs 0");
    refused(&["eval", "deployed", POLICY, "--speed=nan"], "speed NaN");
    for f in ["0", "-1", "nan", "11"] {
        refused(
            &["eval", "deployed", POLICY, &format!("--foot-friction={f}")],
            &format!("--foot-friction {}", f.parse::<f64>().unwrap()),
        );
    }
}

#[test]
fn bad_training_settings_are_named_and_nothing_is_written() {
    let dir = temp("train");
    let base =
        std::fs::read_to_string(root().join("configs/train/running_36_honest.toml")).unwrap();
    for (from, to, key) in [
        (
            "learning_rate = 0.001",
            "learning_rate = 0.0",
            "ppo.learning_rate",
        ),
        (
            "learning_rate = 0.001",
            "learning_rate = nan",
            "ppo.learning_rate",
        ),
        ("epochs = 3", "epochs = 0", "ppo.epochs"),
        // Not range-checked on its own: refused as NaN before run.json could hold a null.
        (
            "command_shares = [\n    0.2,",
            "command_shares = [\n    nan,",
            "task.command_shares[0]`: must be finite, got NaN",
        ),
        ("minibatches = 4", "minibatches = 100000", "ppo.minibatches"),
        ("gamma = 0.99", "gamma = 2.0", "ppo.gamma"),
        ("init_std = 1.0", "init_std = 0.0", "network.init_std"),
        (
            "clf_sigma = 642.8304",
            "clf_sigma = 0.0",
            "task.rewards.clf_sigma",
        ),
        (
            "min_pelvis_height = 0.25",
            "min_pelvis_height = 5.0",
            "task.min_pelvis_height",
        ),
        (
            "\n[task.rewards]",
            "\n[task.replay]\nshare = 0.3\nfile = \"no/such/commands.json\"\n[task.rewards]",
            "task.replay.file: command recording",
        ),
        (
            "\n[task.rewards]",
            "\n[task.replay]\nshare = 1.5\nfile = \"no/such/commands.json\"\n[task.rewards]",
            "task.replay.share",
        ),
        (
            "\n[network]",
            "\n[stack_drive]\nshare = 0.25\nstack = \"no/such/stack.toml\"\nspeed = [2.0, 3.0]\n[network]",
            "stack_drive.stack: config",
        ),
        (
            "\n[network]",
            "\n[stack_drive]\nshare = 0.25\nstack = \"configs/autonomy/g1.toml\"\nspeed = [2.0, 5.0]\n[network]",
            "stack_drive.speed`: must be [lo, hi] with 0 < lo <= hi <= 3.5",
        ),
        (
            "\n[network]",
            "\n[stack_drive]\nshare = 0.001\nstack = \"configs/autonomy/g1.toml\"\nspeed = [2.0, 3.0]\n[network]",
            "drives none of the",
        ),
    ] {
        assert!(base.contains(from), "the config has no {from:?}");
        let cfg = dir.join("bad.toml");
        std::fs::write(&cfg, base.replace(from, to)).unwrap();
        let out = dir.join("run");
        refused(
            &[
                "train",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            key,
        );
        assert!(
            !out.exists(),
            "{key}: a refused config wrote {}",
            out.display()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_existing_run_is_not_overwritten() {
    let dir = temp("existing");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("run.json"), "{}").unwrap();
    std::fs::write(run.join("metrics.csv"), "kept\n").unwrap();
    refused(
        &[
            "train",
            "configs/train/running_36_honest.toml",
            "--out",
            run.to_str().unwrap(),
        ],
        "--force",
    );
    // `--until` off the config's checkpoint schedule or past its last iteration is refused
    // by flag before `--force` moves the old run aside (running_36_honest.toml checkpoints
    // every 50 of its iterations).
    for (until, says) in [
        ("75", "--until 75 is off the checkpoint schedule (every 50"),
        ("0", "--until 0: outside the run's iterations"),
        ("1000000", "--until 1000000: outside the run's iterations"),
    ] {
        let run = run.to_str().unwrap();
        let config = "configs/train/running_36_honest.toml";
        refused(
            &["train", config, "--out", run, "--force", "--until", until],
            says,
        );
    }
    assert_eq!(
        std::fs::read_to_string(run.join("metrics.csv")).unwrap(),
        "kept\n"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Session 18's sweep: files the user did not name as outputs (a robot config, a training
/// run's run.json, an input library, a run moved aside by --force) are never replaced,
/// and flag values that ran on NaN are refused by name.
#[test]
fn files_the_user_did_not_name_as_outputs_are_kept() {
    let dir = temp("kept");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let keep = |p: &std::path::Path, text: &str| std::fs::write(p, text).unwrap();
    let kept = |p: &std::path::Path, text: &str| {
        assert_eq!(
            std::fs::read_to_string(p).unwrap(),
            text,
            "{} changed",
            p.display()
        )
    };
    // A training run's folder: its run.json is its config.
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    keep(&run.join("run.json"), "{\"config\": 1}");
    keep(&run.join("checkpoint.json"), "{}");
    for args in [
        vec![
            "course",
            "run",
            "--seed",
            "1",
            "--kind",
            "posts",
            "--out",
            &s(&run),
        ],
        vec!["sim", "--seconds", "0.1", "--out", &s(&run)],
        vec![
            "bench",
            "sim",
            "--envs",
            "1",
            "--seconds",
            "0.1",
            "--reps",
            "1",
            "--out",
            &s(&run),
        ],
    ] {
        refused(&args, "holds a training run (checkpoint.json)");
    }
    let samples = s(&run.join("run.json"));
    refused(
        &[
            "export",
            &s(&run),
            "--out",
            &s(&dir.join("p.pt")),
            "--samples",
            &samples,
        ],
        "not an earlier samples file",
    );
    kept(&run.join("run.json"), "{\"config\": 1}");
    // --xml replaces a scene, not a config.
    let toml = dir.join("robot.toml");
    keep(&toml, "kept");
    refused(&["robot", "--xml", &s(&toml)], "not an .xml");
    kept(&toml, "kept");
    // merge --out: never an input, never a file that is not a library.
    let input = dir.join("a.json");
    keep(&input, "{}");
    let other = s(&dir.join("b.json"));
    refused(
        &["retarget", "merge", &other, &s(&input), "--out", &s(&input)],
        "is one of the libraries to merge",
    );
    let text = dir.join("notes.txt");
    keep(&text, "notes");
    refused(
        &["retarget", "merge", &other, &s(&input), "--out", &s(&text)],
        "not a gait library",
    );
    kept(&input, "{}");
    kept(&text, "notes");
    // --force moves a run aside only once every flag is good.
    let old = dir.join("old");
    std::fs::create_dir_all(&old).unwrap();
    keep(&old.join("run.json"), "{}");
    for (flag, value) in [("--iterations", "0"), ("--device", "bogus")] {
        refused(
            &[
                "train",
                "configs/train/running_36_honest.toml",
                "--force",
                flag,
                value,
                "--out",
                &s(&old),
            ],
            flag,
        );
        kept(&old.join("run.json"), "{}");
    }
    let aside = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .contains("replaced")
        })
        .count();
    assert_eq!(aside, 0, "a refused --force moved the run aside");
    // Values that ran on NaN or past the stack's limits.
    refused(
        &[
            "eval",
            "startstop",
            POLICY,
            "--schedule",
            "0:1",
            "--out",
            &s(&dir.join("ss")),
        ],
        "must last more than 1 s",
    );
    refused(
        &[
            "course",
            "run",
            "--speed",
            "1e308",
            "--out",
            &s(&dir.join("c")),
        ],
        "--speed 1e308",
    );
    let course = dir.join("tall.toml");
    let (ok, err) = chase(&[
        "course",
        "write",
        &s(&course),
        "--kind",
        "posts",
        "--seed",
        "1",
    ]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&course).unwrap();
    let tall = text.replace("obstacle_height = 1.6", "obstacle_height = 1e20");
    assert_ne!(tall, text, "the course file has no obstacle_height line");
    keep(&course, &tall);
    refused(
        &[
            "course",
            "run",
            "--course",
            &s(&course),
            "--out",
            &s(&dir.join("c")),
        ],
        "obstacle_height in (0, 10]",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn atomic_writes_replace_only_regular_files_and_leave_no_temporaries() {
    let dir = temp("atomic");
    let target = dir.join("out.json");
    chase_env::provenance::write_atomic(&target, b"one").unwrap();
    chase_env::provenance::write_atomic(&target, b"two").unwrap();
    assert_eq!(std::fs::read(&target).unwrap(), b"two");
    // A directory where the file should go is refused and left as it is.
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    let e = chase_env::provenance::write_atomic(&blocked, b"x").unwrap_err();
    assert!(e.to_string().contains("not a regular file"), "{e}");
    assert!(blocked.is_dir());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporaries left: {leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_walled_in_goal_is_reported_as_a_failure_with_its_reason() {
    let dir = temp("walled");
    let (h, cx) = (2.0, 10.0);
    let mut text = String::from(
        "format = 1\nname = \"walled-in\"\nlength = 10.0\ngoal_radius = 0.5\nobstacle_height = 1.0\n",
    );
    for (from, to) in [
        ([cx - h, h], [cx + h, h]),
        ([cx - h, -h], [cx + h, -h]),
        ([cx + h, -h], [cx + h, h]),
        ([cx - h, -h], [cx - h, h]),
    ] {
        text.push_str(&format!(
            "\n[[obstacles]]\nkind = \"wall\"\nfrom = {from:?}\nto = {to:?}\nthickness = 0.2\n"
        ));
    }
    let course = dir.join("walled.toml");
    std::fs::write(&course, text).unwrap();
    let out = dir.join("out");
    let (ok, stdout, stderr) = chase_out(&[
        "course",
        "run",
        "--course",
        course.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("success false: goal unreachable"),
        "{stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["result"]["success"], false);
    assert_eq!(summary["result"]["failure"], "goal unreachable");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn retarget_flags_are_checked_before_any_work() {
    refused(
        &["retarget", "strides", "--threshold", "nan"],
        "--threshold NaN",
    );
    refused(
        &["retarget", "kinematic", "--degree", "0"],
        "--degree 0: must be in 3..=15",
    );
    refused(
        &["retarget", "optimize", "--effort-scale=-1"],
        "--effort-scale -1",
    );
}

#[test]
fn a_robot_config_with_a_joint_in_two_groups_or_a_default_outside_its_range_is_refused() {
    let dir = temp("robot");
    let base = std::fs::read_to_string(root().join("configs/robot/g1.toml")).unwrap();
    let model = root().join(".deps/mjlab/mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml");
    let base = base.replace(
        "model_file = \".deps/mjlab/mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml\"",
        &format!("model_file = {:?}", model.display().to_string()),
    );
    assert!(base.contains(&model.display().to_string()));
    for (from, to, needle) in [
        (
            "joints = [\"left_hip_pitch_joint\", ",
            "joints = [\"left_knee_joint\", \"left_hip_pitch_joint\", ",
            "key `pd.groups[1].joints`: \"left_knee_joint\" is already in pd.groups[0]",
        ),
        (
            "left_knee_joint = 0.46",
            "left_knee_joint = 100.0",
            "default_pose.left_knee_joint: 100 rad is outside the joint range",
        ),
    ] {
        assert!(base.contains(from), "g1.toml has no {from:?}");
        let cfg = dir.join("robot.toml");
        std::fs::write(&cfg, base.replace(from, to)).unwrap();
        let xml = dir.join("scene.xml");
        refused(
            &[
                "robot",
                "--robot",
                cfg.to_str().unwrap(),
                "--xml",
                xml.to_str().unwrap(),
            ],
            needle,
        );
        let (_, err) = chase(&[
            "robot",
            "--robot",
            cfg.to_str().unwrap(),
            "--xml",
            xml.to_str().unwrap(),
        ]);
        assert!(err.contains(cfg.to_str().unwrap()), "{err}");
        assert!(!xml.exists());
    }
    // The base itself loads.
    let cfg = dir.join("robot.toml");
    std::fs::write(&cfg, &base).unwrap();
    let (ok, err) = chase(&[
        "robot",
        "--robot",
        cfg.to_str().unwrap(),
        "--xml",
        dir.join("scene.xml").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `chase args` in `dir`; returns (success, stderr).
fn chase_in(dir: &std::path::Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_chase"))
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_BACKTRACE")
        .env_remove("CHASE_ROOT")
        .output()
        .expect("the chase binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn relative_paths_resolve_against_the_working_directory() {
    let dir = temp("cwd");
    // A config given relative to the working directory is the one read: its unknown key
    // is reported with its path there.
    std::fs::write(dir.join("tiny.toml"), "no_such_key = 1\n").unwrap();
    let (ok, err) = chase_in(&dir, &["train", "tiny.toml", "--out", "run"]);
    assert!(!ok, "a config with an unknown key trained");
    assert!(
        err.contains(&format!("{}", dir.join("tiny.toml").display()))
            && err.contains("no_such_key"),
        "{err}"
    );
    // A missing one is named as typed, against the working directory (not the build's
    // repository root).
    let (ok, err) = chase_in(&dir, &["train", "missing.toml"]);
    assert!(!ok);
    assert!(
        err.contains(&format!("{}", dir.join("missing.toml").display())),
        "{err}"
    );
    assert!(
        !err.contains(&format!("{}", root().join("missing.toml").display())),
        "{err}"
    );
    // Also when the repository root has a file of that name: a typed path never falls back.
    let (ok, err) = chase_in(&dir, &["robot", "--robot", "Cargo.toml"]);
    assert!(!ok);
    assert!(
        err.contains(&format!("{}", dir.join("Cargo.toml").display())),
        "{err}"
    );
    assert!(!dir.join("run").exists(), "a refused run left a folder");
}

#[test]
fn default_inputs_fall_back_to_the_repository_root_and_outputs_stay_here() {
    let dir = temp("cwd-default");
    // No configs/robot/g1.toml here: the default robot config is the repository's; the
    // scene goes where it was asked, under the working directory.
    let (ok, err) = chase_in(&dir, &["robot", "--xml", "scene/g1.xml"]);
    assert!(ok, "{err}");
    assert!(dir.join("scene/g1.xml").is_file());
    assert!(!root().join("scene/g1.xml").exists());
    // A working directory with its own configs/robot/g1.toml: that one is read.
    std::fs::create_dir_all(dir.join("configs/robot")).unwrap();
    std::fs::write(dir.join("configs/robot/g1.toml"), "bogus_key = 1\n").unwrap();
    let (ok, err) = chase_in(&dir, &["robot", "--xml", "scene/g1.xml"]);
    assert!(!ok, "the working directory's robot config was not read");
    assert!(
        err.contains(&format!("{}", dir.join("configs/robot/g1.toml").display())),
        "{err}"
    );
}

#[test]
fn paths_inside_a_config_are_named_against_the_working_directory_when_missing() {
    let dir = temp("cwd-config");
    let committed =
        std::fs::read_to_string(root().join("configs/train/running_kinematic.toml")).unwrap();
    let mut cfg: toml::Table = committed.parse().unwrap();
    cfg.insert("library".into(), "lib/none.json".into());
    std::fs::write(dir.join("mine.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    let (ok, err) = chase_in(&dir, &["train", "mine.toml", "--out", "run"]);
    assert!(!ok, "trained without a library");
    assert!(
        err.contains(&format!("{}", dir.join("lib/none.json").display())),
        "{err}"
    );
    // The committed config's own robot (configs/robot/g1.toml, relative) was found from
    // here: the run got as far as the library.
    assert!(!err.contains("g1.toml"), "{err}");
}

/// A training config whose gait library is missing is refused before anything is written:
/// no run folder is left behind.
#[test]
fn a_missing_library_leaves_no_run_folder() {
    let dir = temp("missing-library");
    let cfg = dir.join("train.toml");
    let text = std::fs::read_to_string(root().join("configs/train/running_36_honest.toml"))
        .unwrap()
        .replace(
            "library = \"cache/retarget/dynamic.json\"",
            "library = \"no/such/library.json\"",
        );
    assert!(text.contains("no/such/library.json"));
    std::fs::write(&cfg, text).unwrap();
    let out = dir.join("run");
    refused(
        &[
            "train",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "library.json",
    );
    assert!(!out.exists(), "a run folder was written");
}

/// `chase course bench --first-seed N` runs the courses N..N+SEEDS (the stand-in here) and
/// records the first seed; a range past the last seed is refused by its flags.
#[test]
fn a_course_bench_starts_at_its_first_seed() {
    let dir = temp("bench-first-seed");
    let out = dir.join("bench");
    let (ok, _, stderr) = chase_out(&[
        "course",
        "bench",
        "--seeds",
        "2",
        "--first-seed",
        "7",
        "--speeds",
        "2.0",
        "--kind",
        "posts",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("seed 7:") && stderr.contains("seed 8:") && !stderr.contains("seed 0:"),
        "{stderr}"
    );
    let bench: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("course_bench.json")).unwrap())
            .unwrap();
    assert_eq!(
        (bench["first_seed"].as_u64(), bench["seeds"].as_u64()),
        (Some(7), Some(2))
    );
    refused(
        &[
            "course",
            "bench",
            "--seeds",
            "2",
            "--first-seed",
            "18446744073709551615",
        ],
        "--first-seed",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// With `RUST_BACKTRACE=1` in the environment an error still prints as its `Error:` line
/// with the causes and no backtrace, and exits 1.
#[test]
fn an_error_prints_no_backtrace_even_with_rust_backtrace_set() {
    let out = Command::new(env!("CARGO_BIN_EXE_chase"))
        .args([
            "train",
            "configs/train/no-such-config.toml",
            "--out",
            "/nonexistent/x",
        ])
        .current_dir(root())
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("the chase binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.starts_with("Error: "), "{stderr}");
    assert!(stderr.contains("no-such-config.toml"), "{stderr}");
    assert!(!stderr.to_lowercase().contains("backtrace"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
}

/// Session 17's bad-input probe: values that hung, panicked or wrote NaN are refused by
/// key or flag before any work, an unusable `--out` costs nothing, and files that are not
/// the command's own kind are not replaced.
#[test]
fn stack_values_that_hung_or_wrote_nan_are_refused_by_key_and_other_files_are_kept() {
    let d = temp("probe17");
    let stack = std::fs::read_to_string(root().join("configs/autonomy/stack.toml")).unwrap();
    for (line, value, key) in [
        ("step = ", "1e308", "detour.step"),
        ("blur_sigma_cells = ", "1e308", "map.blur_sigma_cells"),
        ("control_hz = ", "1e308", "control_hz"),
        ("sigma = ", "-1.0", "filter.sigma"),
    ] {
        let spoiled: String = stack
            .lines()
            .map(|l| {
                if l.starts_with(line) {
                    format!("{line}{value}")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        assert_ne!(spoiled, stack, "{line} is in stack.toml");
        let cfg = d.join(format!("{key}.toml"));
        std::fs::write(&cfg, spoiled).unwrap();
        let out = d.join(format!("out-{key}"));
        refused(
            &[
                "course",
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            key,
        );
    }
    refused(&["course", "bench", "--seeds", "0"], "--seeds");
    let run = d.join("run");
    refused(
        &[
            "train",
            "configs/train/running_brake2.toml",
            "--device",
            "bogus",
            "--out",
            run.to_str().unwrap(),
        ],
        "--device \"bogus\"",
    );
    assert!(!run.exists(), "a refused run wrote {}", run.display());
    refused(&["bench", "sim", "--seconds", "0"], "--seconds");
    refused(&["bench", "sim", "--decimation", "1000000"], "--decimation");
    // An --out that is a file is refused before the run, and the file is kept.
    let file = d.join("a-file");
    std::fs::write(&file, "keep me").unwrap();
    refused(
        &[
            "course",
            "run",
            "--seed",
            "1",
            "--out",
            file.to_str().unwrap(),
        ],
        "--out",
    );
    refused(
        &[
            "export",
            "checkpoints/running-brake2",
            "--out",
            file.to_str().unwrap(),
        ],
        "not replaced",
    );
    refused(&["course", "write", file.to_str().unwrap()], "not replaced");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

/// Refused, naming `needle`, within a minute (where running the work before the check took
/// many), and `out` not made.
fn refused_at_once(args: &[&str], needle: &str, out: &std::path::Path) {
    let started = std::time::Instant::now();
    refused(args, needle);
    assert!(!out.exists(), "{} was made", out.display());
    assert!(started.elapsed().as_secs() < 60, "{:?}", started.elapsed());
}

/// Session 20's audit: checks that ran after minutes of work now run first, a refused
/// resume leaves its folder byte for byte, and outputs never land on inputs.
#[test]
fn the_session_20_audit_is_refused_up_front_and_keeps_its_inputs() {
    let dir = temp("audit20");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    // A finished run (800 of 800): refused before metrics.csv is touched.
    let run = dir.join("finished");
    std::fs::create_dir_all(&run).unwrap();
    for f in ["run.json", "checkpoint.json", "metrics.csv"] {
        std::fs::copy(
            root().join("checkpoints/running-brake2").join(f),
            run.join(f),
        )
        .unwrap();
    }
    let metrics = std::fs::read(run.join("metrics.csv")).unwrap();
    refused(
        &["train", "--resume", &s(&run)],
        "is complete: at iteration 800, its config plans 800",
    );
    assert_eq!(std::fs::read(run.join("metrics.csv")).unwrap(), metrics);
    // A folder with a model but no run.json is a run too.
    let half = dir.join("half");
    std::fs::create_dir_all(&half).unwrap();
    std::fs::write(half.join("model.ot"), "kept").unwrap();
    refused(
        &[
            "train",
            "configs/train/running_36_honest.toml",
            "--out",
            &s(&half),
        ],
        "holds a run (model.ot)",
    );
    assert_eq!(
        std::fs::read_to_string(half.join("model.ot")).unwrap(),
        "kept"
    );
    // Table I checks every speed before the first one runs, sim-to-sim every variant's
    // timestep against the policy before the training row: refused in seconds and before
    // any library is read, where the work before the check (4096 robots on one thread)
    // took many minutes.
    let out = dir.join("eval");
    let variants = dir.join("variants");
    std::fs::create_dir_all(&variants).unwrap();
    let g1 = s(&root().join("configs/robot/g1.toml"));
    for (name, timestep) in [("a-fine", 0.001), ("z-odd", 0.003)] {
        let text = format!("base = {g1:?}\n[sim]\ntimestep = {timestep}\n");
        std::fs::write(variants.join(format!("{name}.toml")), text).unwrap();
    }
    let (out_arg, variants_arg) = (s(&out), s(&variants));
    let policy = "checkpoints/running-brake2/policy.pt";
    // No library is read before these checks (a fresh clone has none built).
    let no_library = s(&dir.join("no-library.json"));
    let library = no_library.as_str();
    for (protocol, args, needle) in [
        (
            "velocity",
            ["--speeds", "2.0,9", "--trials", "4096"],
            "speed 9".to_string(),
        ),
        (
            "sim2sim",
            ["--envs", "4096", "--variants", &variants_arg],
            "z-odd.toml: physics timestep 0.003 s does not divide".to_string(),
        ),
    ] {
        let mut all = vec![
            "eval",
            protocol,
            policy,
            "--library",
            library,
            "--threads",
            "1",
        ];
        all.extend(args);
        all.extend(["--out", &out_arg]);
        refused_at_once(&all, &needle, &out);
    }
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    refused(
        &[
            "eval",
            "sim2sim",
            "checkpoints/running-brake2/policy.pt",
            "--variants",
            &s(&empty),
            "--out",
            &s(&out),
        ],
        "holds no robot config",
    );
    // The course bench's count is bounded (it wrapped past u64 before).
    refused(
        &[
            "course",
            "bench",
            "--seeds",
            "18446744073709551615",
            "--out",
            &s(&out),
        ],
        "--seeds: 1 to 100000",
    );
    // Export: the samples never overwrite the policy, and a policy is a .pt.
    // The same file by two spellings, neither there yet.
    let same = s(&dir.join("same.pt"));
    let spelled = format!("{}/./sub/../same.pt", s(&dir));
    refused(
        &[
            "export",
            "checkpoints/running-brake2",
            "--out",
            &same,
            "--samples",
            &spelled,
        ],
        "the same file as the policy",
    );
    refused(
        &[
            "export",
            "checkpoints/running-brake2",
            "--out",
            &s(&dir.join("p.json")),
        ],
        "TorchScript .pt",
    );
    // A retargeting bench warm start names its flag and value.
    refused(
        &["bench", "retarget", "--warm", "a:3.4", "--out", &s(&out)],
        "--warm a:3.4: \"a\" is not a speed",
    );
    // A course read from the output folder is not rewritten (its comments stay).
    let course_dir = dir.join("course");
    let (ok, err) = chase(&[
        "course",
        "write",
        &s(&course_dir.join("course.toml")),
        "--seed",
        "1",
    ]);
    assert!(ok, "{err}");
    let course = course_dir.join("course.toml");
    let text = format!("# my notes\n{}", std::fs::read_to_string(&course).unwrap());
    std::fs::write(&course, &text).unwrap();
    let (ok, err) = chase(&[
        "course",
        "run",
        "--course",
        &s(&course),
        "--out",
        &s(&course_dir),
    ]);
    assert!(ok, "{err}");
    assert_eq!(std::fs::read_to_string(&course).unwrap(), text);
    assert!(course_dir.join("summary.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Table I's `--velocity-noise` (the linear-velocity estimate's noise for a policy that
/// reads one) out of range is refused by flag before any output folder or library.
#[test]
fn a_velocity_noise_out_of_range_is_refused_by_flag() {
    let dir = temp("velocity-noise");
    let out = dir.join("eval");
    let out_arg = out.to_str().unwrap().to_string();
    let no_library = dir.join("no-library.json");
    for noise in ["-0.1", "1.5", "NaN"] {
        let flag = format!("--velocity-noise={noise}");
        refused_at_once(
            &[
                "eval",
                "velocity",
                "checkpoints/running-brake2/policy.pt",
                "--library",
                no_library.to_str().unwrap(),
                &flag,
                "--out",
                &out_arg,
            ],
            "--velocity-noise",
            &out,
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
