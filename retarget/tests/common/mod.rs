//! The LAFAN-G1 clips for the tests that need them. Those tests are
//! `#[ignore = "needs the LAFAN-G1 clips"]`: `cargo test` lists them as ignored, and
//! `cargo test -- --include-ignored` (what `scripts/test` runs when it finds the clips)
//! runs them. Run without the clips they fail, naming what is missing; they never pass
//! silently.
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};

/// Clip `name` (e.g. "sprint1_subject2.csv") from the LAFAN-G1 folder (`CHASE_LAFAN_DIR`,
/// else `../shared/data/lafan1_g1`); panics with the reason when it cannot be read.
#[allow(dead_code)]
pub fn lafan_clip(robot: &Robot, name: &str) -> Clip {
    let Some(dir) = clip_dir(None) else {
        panic!(
            "this test needs the LAFAN-G1 clips: set CHASE_LAFAN_DIR to the folder of \
             {name} (the g1/ folder of the LAFAN1_Retargeting_Dataset), or put them in \
             ../shared/data/lafan1_g1"
        );
    };
    Clip::load(&dir.join(name), robot).unwrap_or_else(|e| {
        panic!("this test needs the LAFAN-G1 clip {name} (CHASE_LAFAN_DIR or ../shared/data/lafan1_g1): {e}")
    })
}

/// Frames per second of [`synthetic_clip`]: a whole number of frames per synthetic step
/// (0.32 s), so the clip is exactly periodic in frames.
#[allow(dead_code)]
pub const SYNTHETIC_FPS: f64 = 50.0;

/// A clip that needs no LAFAN data: 3 s of the synthetic run at `speed`
/// (`chase_env::synthetic_gait`), sampled at [`SYNTHETIC_FPS`] from 0.05 s on (so the clip
/// starts inside a step).
#[allow(dead_code)]
pub fn synthetic_clip(robot: &Robot, speed: f64) -> Clip {
    use chase_env::synthetic_gait::{SyntheticGaitConfig, SyntheticRun};
    let run = SyntheticRun::new(robot, SyntheticGaitConfig::at_speed(speed));
    let frames = (3.0 * SYNTHETIC_FPS) as usize;
    Clip {
        path: format!("synthetic-{speed}").into(),
        fps: SYNTHETIC_FPS,
        qpos: (0..frames)
            .map(|k| run.qpos(0.05 + k as f64 / SYNTHETIC_FPS))
            .collect(),
    }
}

/// Contact detection for [`synthetic_clip`]: its stance foot is exactly on the floor, so a
/// 1 cm threshold (the human clips need 3 cm).
#[allow(dead_code)]
pub fn synthetic_contacts() -> chase_retarget::stride::ContactConfig {
    chase_retarget::stride::ContactConfig {
        threshold: 0.01,
        ..Default::default()
    }
}

/// The best-scoring step of [`synthetic_clip`] at `speed`, with the clip.
#[allow(dead_code)]
pub fn synthetic_step(robot: &Robot, speed: f64) -> (Clip, chase_retarget::stride::StepCandidate) {
    use chase_retarget::stride::{detect_contacts, find_steps};
    let clip = synthetic_clip(robot, speed);
    let c = detect_contacts(robot, &clip, synthetic_contacts());
    let step = find_steps(robot, &clip, &c, 0.5)
        .into_iter()
        .next()
        .expect("the stride search finds steps in the synthetic run");
    (clip, step)
}
