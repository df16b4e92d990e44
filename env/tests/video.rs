//! Video of the G1: the render copy (visual meshes kept) matches the simulation's joints,
//! its frames show the robot and change when it moves, and a recorded clip is an MP4 that
//! ffprobe reads with the frame count written, with its filmstrip beside it.
use chase_env::video::{check_same_joints, filmstrip_path, RobotVideo, VideoConfig, VideoError};
use chase_env::{Robot, RobotConfig};
use mujoco_sys::{Camera, Data, Model, RenderOptions, Renderer};
use std::path::{Path, PathBuf};
use std::process::Command;

fn render_robot() -> (Robot, Robot) {
    let sim = Robot::load_default().unwrap();
    let mut config = RobotConfig::load(&RobotConfig::default_path()).unwrap();
    config.strip_visual_meshes = false;
    (sim, Robot::build(config).unwrap())
}

/// Share of pixels whose colour differs by more than 30 (sum over channels).
fn changed(a: &[u8], b: &[u8]) -> f64 {
    let n = a
        .chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(p, q)| {
            p.iter()
                .zip(q.iter())
                .map(|(&x, &y)| (x as i32 - y as i32).abs())
                .sum::<i32>()
                > 30
        })
        .count();
    n as f64 / (a.len() / 3) as f64
}

#[test]
fn the_render_copy_shows_the_g1_and_its_motion() {
    let (sim, render) = render_robot();
    assert!(render.model.nmesh() > 0, "the render model has no meshes");
    assert!(render.model.ngeom() > sim.model.ngeom());
    check_same_joints(&sim.model, &render.model).unwrap();
    let other = Model::from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>",
    )
    .unwrap();
    let err = check_same_joints(&sim.model, &other).unwrap_err();
    assert!(matches!(err, VideoError::Layout(_)), "{err}");

    let m = &render.model;
    let mut d = Data::new(m);
    let mut r = Renderer::new(
        m,
        RenderOptions {
            width: 320,
            height: 180,
            ..RenderOptions::default()
        },
    )
    .unwrap();
    let cam = Camera::Free {
        lookat: [0.0, 0.0, 0.6],
        distance: 2.5,
        azimuth: 90.0,
        elevation: -10.0,
    };
    let mut shot = |qpos: &[f64]| {
        d.qpos_mut().copy_from_slice(qpos);
        d.forward(m);
        r.render(m, &mut d, &cam, &[]).unwrap().0.rgb
    };
    let standing = shot(&sim.default_qpos);
    let (lo, hi) = standing
        .iter()
        .fold((255u8, 0u8), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(hi - lo > 100, "nearly uniform image: {lo}..{hi}");
    let mut away = sim.default_qpos.clone();
    away[0] = 100.0;
    let robot_share = changed(&standing, &shot(&away));
    assert!(
        robot_share > 0.03,
        "the robot covers only {:.3} of the image",
        robot_share
    );
    // Bend the left knee and hip: the leg's pixels move.
    let mut bent = sim.default_qpos.clone();
    for (name, angle) in [("left_hip_pitch_joint", -1.0), ("left_knee_joint", 1.5)] {
        let j = sim.joint_names.iter().position(|n| n == name).unwrap();
        bent[sim.qpos_adr[j]] = angle;
    }
    let leg_share = changed(&standing, &shot(&bent));
    assert!(
        leg_share > 0.002 && leg_share < robot_share,
        "bending a leg changed {leg_share:.4} of the image (robot {robot_share:.3})"
    );
}

fn ffprobe_frames(path: &Path) -> usize {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=nb_read_frames,width,height,r_frame_rate",
        ])
        .args(["-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("ffprobe runs (scripts/setup installs ffmpeg)");
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert!(out.status.success(), "ffprobe: {text}");
    let f: Vec<&str> = text.split(',').collect();
    assert_eq!(&f[..3], ["320", "180", "30/1"], "{text}");
    f[3].parse().unwrap()
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chase-video-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn a_recorded_clip_is_an_mp4_with_its_frames_and_a_filmstrip() {
    let sim = Robot::load_default().unwrap();
    let dir = temp("clip");
    let path = dir.join("clip.mp4");
    let cfg = VideoConfig {
        width: 320,
        height: 180,
        filmstrip_frames: 4,
        ..VideoConfig::default()
    };
    let mut v = RobotVideo::new(&sim, &path, &cfg).unwrap();
    let mut q = sim.default_qpos.clone();
    // 0.3 s of "simulation" at 50 Hz: frames at 0, 1/30, ..., 9/30.
    for k in 0..=15 {
        let t = k as f64 * 0.02;
        q[0] = 0.5 * t;
        assert!(v.capture(&q, t).unwrap() <= 1);
    }
    assert_eq!(v.frames(), 10);
    let s = v.finish().unwrap();
    assert_eq!(s.frames, 10);
    assert!(s.render_ms_per_frame > 0.0);
    assert_eq!(ffprobe_frames(&path), 10);
    let strip = filmstrip_path(&path);
    assert_eq!(s.filmstrip.as_deref(), Some(strip.as_path()));
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&strip).unwrap(),
    ));
    let info = decoder.read_info().unwrap().info().clone();
    // 4 half-size frames in a row with 4-pixel gutters.
    assert_eq!((info.width, info.height), (4 * 160 + 5 * 4, 90 + 2 * 4));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_outputs_and_a_missing_encoder_are_named() {
    let sim = Robot::load_default().unwrap();
    let dir = temp("bad");
    let err = RobotVideo::new(&sim, &dir.join("run.gif"), &VideoConfig::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("--video") && err.contains(".mp4"), "{err}");
    let cfg = VideoConfig {
        ffmpeg: PathBuf::from("/nonexistent/ffmpeg"),
        ..VideoConfig::default()
    };
    let err = RobotVideo::new(&sim, &dir.join("run.mp4"), &cfg).unwrap_err();
    assert!(matches!(err, VideoError::FfmpegMissing { .. }), "{err}");
    assert!(err.to_string().contains("ffmpeg"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
