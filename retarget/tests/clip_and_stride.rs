//! Clip loading and stride extraction, on written files, on the synthetic run (no LAFAN
//! data) and on the real LAFAN-G1 clips.
mod common;

use chase_env::Robot;
use chase_retarget::clip::{Clip, ClipError};
use chase_retarget::stride::{detect_contacts, find_steps, step_in_range, ContactConfig};
use std::path::PathBuf;

fn tmp(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("chase-clip-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn row(x: f64) -> String {
    let mut f = vec![x, 0.0, 0.78, 0.0, 0.0, 0.0, 1.0];
    f.extend(std::iter::repeat_n(0.1, 29));
    f.iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

#[test]
fn loads_rows_maps_joints_and_converts_the_quaternion() {
    let robot = Robot::load_default().unwrap();
    let p = tmp("ok.csv", &format!("{}\r\n{}\r\n", row(0.0), row(0.1)));
    let clip = Clip::load(&p, &robot).unwrap();
    assert_eq!(clip.len(), 2);
    assert_eq!(&clip.qpos[0][3..7], &[1.0, 0.0, 0.0, 0.0]);
    assert!(clip.qpos[0][7..].iter().all(|&q| q == 0.1));
    // Constant velocity is recovered exactly: 0.1 m per frame at 30 fps.
    let v = clip.velocities(&robot);
    assert!((v[0][0] - 3.0).abs() < 1e-9 && (v[1][0] - 3.0).abs() < 1e-9);
}

#[test]
fn bad_rows_are_named_by_file_and_line() {
    let robot = Robot::load_default().unwrap();
    let short = tmp("short.csv", &format!("{}\n{}\n1,2,3\n", row(0.0), row(0.1)));
    let e = Clip::load(&short, &robot).unwrap_err().to_string();
    assert!(
        e.contains("short.csv") && e.contains("line 3") && e.contains("3 columns"),
        "{e}"
    );
    let nan = tmp("nan.csv", &row(0.0).replacen("0.78", "NaN", 1));
    let e = Clip::load(&nan, &robot).unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("column 2"), "{e}");
    let quat = tmp("quat.csv", &row(0.0).replacen(",1,", ",0.5,", 1));
    let e = Clip::load(&quat, &robot).unwrap_err().to_string();
    assert!(e.contains("norm"), "{e}");
    let e = Clip::load(std::path::Path::new("/no/such/clip.csv"), &robot).unwrap_err();
    assert!(matches!(e, ClipError::Io { .. }) && e.to_string().contains("/no/such/clip.csv"));
}

fn real_clip(name: &str) -> (Robot, Clip) {
    let robot = Robot::load_default().unwrap();
    let clip = common::lafan_clip(&robot, name);
    (robot, clip)
}

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn the_sprint_clip_has_periodic_running_steps() {
    let (robot, clip) = real_clip("sprint1_subject2.csv");
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    // The retarget's feet float about a centimetre above the floor.
    assert!(c.ground.abs() < 0.03, "ground {}", c.ground);
    let steps = find_steps(&robot, &clip, &c, 2.5);
    assert!(steps.len() > 20);
    let best = &steps[0];
    assert!(best.t_flight > 0.0 && best.t_single > 0.0 && best.speed >= 2.5);
    assert!(steps.windows(2).all(|w| w[0].score <= w[1].score));
    // The README's hand-picked stride near 3.5 m/s.
    let s = step_in_range(&robot, &clip, &c, 4836, 4860).unwrap();
    assert!((s.speed - 3.5).abs() < 0.5, "{s:?}");
    assert!(s.t_flight > 0.0);
}

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn a_walking_range_has_no_flight_phase() {
    let (robot, clip) = real_clip("walk1_subject1.csv");
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    let e = step_in_range(&robot, &clip, &c, 1000, 1100)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no single support + flight"), "{e}");
}

/// The stride search on the synthetic run, whose steps are known: every step found
/// alternates the stance foot, runs at the gait's speed over its step length and lasts
/// one step, with single support at least as long as the foot is down; and the run is
/// periodic under the mirror, so the best score is 0.
#[test]
fn the_stride_search_recovers_the_synthetic_steps() {
    use chase_env::synthetic_gait::SyntheticGaitConfig;
    let robot = Robot::load_default().unwrap();
    let cfg = SyntheticGaitConfig::at_speed(3.0);
    let step_s = cfg.t_single + cfg.t_flight;
    let clip = common::synthetic_clip(&robot, 3.0);
    let c = detect_contacts(&robot, &clip, common::synthetic_contacts());
    assert!(c.ground.abs() < 1e-3, "ground {}", c.ground);
    let mut steps = find_steps(&robot, &clip, &c, 0.5);
    // 3 s of 0.32 s steps, the first and last cut off by the clip's ends.
    assert!(steps.len() >= 7, "{} steps", steps.len());
    let frame = 1.0 / clip.fps;
    for s in &steps {
        assert!((s.speed - 3.0).abs() < 1e-6, "{s:?}");
        assert!((s.length - 3.0 * step_s).abs() < 1e-6, "{s:?}");
        assert!((s.t_single + s.t_flight - step_s).abs() < 1e-9, "{s:?}");
        assert!(
            s.t_single >= cfg.t_single - frame && s.t_flight > 0.0,
            "{s:?}"
        );
        assert!(s.heading.abs() < 1e-9, "{s:?}");
    }
    assert!(steps[0].score < 1e-6, "{:?}", steps[0]);
    steps.sort_by_key(|s| s.start);
    for w in steps.windows(2) {
        assert_eq!(w[0].end, w[1].start, "consecutive steps");
        assert_ne!(w[0].stance, w[1].stance, "alternating feet");
    }
}
