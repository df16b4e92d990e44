//! The learner knows only the `VecEnv` trait: no file under `agents/src/learner/` names the
//! running task or any other application.
use std::path::Path;

#[test]
fn the_learner_imports_no_task() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/learner");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        for forbidden in [
            "chase_env::task",
            "RunningTask",
            "crate::apps",
            "crate::train",
        ] {
            assert!(
                !text.contains(forbidden),
                "{} mentions {forbidden}",
                path.display()
            );
        }
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} learner files found");
}
