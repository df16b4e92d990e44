//! `run_course_video`: a short course rendered with its obstacles and lidar hits; the run
//! is the same as without video, and the MP4 holds one frame per 1/30 s of the run.
use chase_autonomy::course::{Course, Obstacle, COURSE_FORMAT};
use chase_autonomy::runner::{run_course, run_course_video, StackConfig};
use chase_env::video::VideoConfig;
use std::process::Command;

#[test]
fn a_course_video_has_a_frame_per_thirtieth_and_changes_nothing() {
    let c = Course {
        format: COURSE_FORMAT,
        name: "video".into(),
        length: 5.0,
        goal_radius: 0.5,
        obstacle_height: 1.6,
        obstacles: vec![Obstacle::Post {
            x: 3.0,
            y: 0.1,
            radius: 0.2,
        }],
    };
    let stack = StackConfig::default();
    let dir = std::env::temp_dir().join(format!("chase-course-video-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("course.mp4");
    let cfg = VideoConfig {
        width: 320,
        height: 180,
        ..VideoConfig::default()
    };
    let (with, video) =
        run_course_video(&c, &stack, 2.0, true, 0, false, Some((&path, &cfg))).unwrap();
    let without = run_course(&c, &stack, 2.0, true, 0, false).unwrap();
    assert_eq!(with.time, without.time);
    assert_eq!(with.min_clearance, without.min_clearance);
    let v = video.unwrap();
    assert_eq!(v.frames, (with.time * 30.0 + 1e-6).floor() as usize + 1);
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(&path)
        .output()
        .expect("ffprobe runs (scripts/setup installs ffmpeg)");
    let n: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    assert_eq!(n, v.frames);
    assert!(v.filmstrip.unwrap().is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
