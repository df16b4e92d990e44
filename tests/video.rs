//! `chase play --video`: a tiny policy trained and exported here (on a gait written in
//! code, so no clips or gait library are needed) plays for a second; the MP4 is read back
//! by ffprobe with the frame count `video.json` reports, 30 fps of simulated time, and the
//! filmstrip is beside it. Bad `--video` paths are refused before anything runs.
use std::path::{Path, PathBuf};
use std::process::Command;

fn chase() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_chase"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("RUST_BACKTRACE");
    c
}

fn ok(c: &mut Command) -> String {
    let out = c.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{c:?}: {text}");
    text
}

fn tiny_policy(dir: &Path) -> (PathBuf, PathBuf) {
    let robot = chase_env::Robot::load_default().unwrap();
    let lib = chase_env::synthetic_gait::synthetic_library(&robot, &[3.0]);
    let lib_path = dir.join("lib.json");
    lib.save(&lib_path).unwrap();
    let cfg = chase_agents::train::TrainConfig {
        library: lib_path.clone(),
        num_envs: 4,
        steps_per_env: 4,
        iterations: 1,
        threads: 1,
        network: chase_agents::ActorCriticConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: false,
        },
        ..Default::default()
    };
    let cfg_path = dir.join("train.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg).unwrap()).unwrap();
    let run = dir.join("run");
    let policy = dir.join("policy.pt");
    ok(chase().args([
        "train",
        cfg_path.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]));
    ok(chase().args([
        "export",
        run.to_str().unwrap(),
        "--out",
        policy.to_str().unwrap(),
    ]));
    (policy, lib_path)
}

#[test]
fn play_writes_a_video_ffprobe_reads_and_refuses_bad_paths() {
    let dir = std::env::temp_dir().join(format!("chase-play-video-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (policy, lib) = tiny_policy(&dir);
    let play = |video: &Path, out: &Path| {
        let mut c = chase();
        c.args([
            "play",
            policy.to_str().unwrap(),
            "--library",
            lib.to_str().unwrap(),
        ])
        .args(["--speed", "3.0", "--ramp", "0", "--seconds", "1"])
        .args([
            "--out",
            out.to_str().unwrap(),
            "--video",
            video.to_str().unwrap(),
        ]);
        c
    };
    for (bad, needle) in [
        (dir.join("run.avi"), ".mp4"),
        (PathBuf::from("/proc/chase-no/run.mp4"), "/proc/chase-no"),
    ] {
        let out = play(&bad, &dir.join("refused")).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad:?} accepted");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains("--video") && err.contains(needle), "{err}");
        assert!(!dir.join("refused").exists());
    }

    let video = dir.join("clips/play.mp4");
    let out = dir.join("play");
    let text = ok(&mut play(&video, &out));
    assert!(text.contains("video cost"), "{text}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("video.json")).unwrap()).unwrap();
    let frames = summary["video"]["frames"].as_u64().unwrap() as usize;
    // The untrained policy may fall early; the frames are those of the simulated time
    // before it did, at 30 fps, the first frame at t = 0.
    let log: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("play.json")).unwrap()).unwrap();
    let steps = log.len();
    let fell = steps < 50;
    let last_t = if fell {
        steps
            .checked_sub(2)
            .map_or(0.0, |i| log[i]["t"].as_f64().unwrap())
    } else {
        log[steps - 1]["t"].as_f64().unwrap()
    };
    assert_eq!(
        frames,
        (last_t * 30.0 + 1e-6).floor() as usize + 1,
        "{log:?}"
    );
    assert!(std::fs::metadata(&video).unwrap().len() > 1000);
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=nb_read_frames,width,height,r_frame_rate",
        ])
        .args(["-of", "csv=p=0"])
        .arg(&video)
        .output()
        .expect("ffprobe runs (scripts/setup installs ffmpeg)");
    let probed = String::from_utf8_lossy(&probe.stdout).trim().to_string();
    assert_eq!(probed, format!("640,360,30/1,{frames}"));
    assert!(dir.join("clips/play.filmstrip.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `chase retarget video`: a gait's reference replayed for one two-step cycle is one frame
/// per 1/30 s of it (ffprobe's count), with the filmstrip beside it; a speed out of range
/// is refused by flag.
#[test]
fn a_gait_replays_as_a_video() {
    let dir = std::env::temp_dir().join(format!("chase-gait-video-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let robot = chase_env::Robot::load_default().unwrap();
    let lib = chase_env::synthetic_gait::synthetic_library(&robot, &[3.0]);
    let lib_path = dir.join("lib.json");
    lib.save(&lib_path).unwrap();
    let video = dir.join("gait.mp4");
    ok(chase().args(["retarget", "video"]).arg(&lib_path).args([
        "--speed",
        "3.0",
        "--cycles",
        "1",
        "--video",
        video.to_str().unwrap(),
    ]));
    let frames = (lib.gaits[0].period() * 30.0).floor() as usize + 1;
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=nb_read_frames"])
        .args(["-of", "csv=p=0"])
        .arg(&video)
        .output()
        .expect("ffprobe runs (scripts/setup installs ffmpeg)");
    let probed = String::from_utf8_lossy(&probe.stdout).trim().to_string();
    assert_eq!(probed, frames.to_string());
    assert!(dir.join("gait.filmstrip.png").is_file());
    let out = chase()
        .args(["retarget", "video"])
        .arg(&lib_path)
        .args(["--speed", "nan", "--video"])
        .arg(dir.join("x.mp4"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--speed"));
    let _ = std::fs::remove_dir_all(&dir);
}
