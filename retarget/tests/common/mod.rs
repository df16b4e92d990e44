//! The LAFAN-G1 clips for the tests that need them. Those tests are
//! `#[ignore = "needs the LAFAN-G1 clips"]`: `cargo test` lists them as ignored, and
//! `cargo test -- --include-ignored` (what `scripts/test` runs when it finds the clips)
//! runs them. Run without the clips they fail, naming what is missing; they never pass
//! silently.
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};

/// Clip `name` (e.g. "sprint1_subject2.csv") from the LAFAN-G1 folder (`CHASE_LAFAN_DIR`,
/// else `../shared/data/lafan1_g1`); panics with the reason when it cannot be read.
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
