//! MuJoCo's log goes to stderr, not to `MUJOCO_LOG.TXT` in the working directory.
use mujoco_sys::{Data, Model};
use std::process::Command;

const BALL: &str = r#"
<mujoco>
  <worldbody>
    <body name="ball" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="0.5"/>
    </body>
  </worldbody>
</mujoco>"#;

/// An unstable step: a velocity beyond MuJoCo's bound makes it warn and reset the state.
#[test]
fn unstable_step_warns() {
    let m = Model::from_xml_string(BALL).unwrap();
    let mut d = Data::new(&m);
    d.qvel_mut()[0] = 1e20;
    d.step(&m);
    assert!(d.warning_count() > 0, "MuJoCo did not warn");
    assert_eq!(d.qvel()[0], 0.0, "the unstable state was not reset");
}

/// The same step in a fresh working directory (this test binary run again there, only
/// `unstable_step_warns`): the warning is on stderr with our prefix, and no log file
/// appears.
#[test]
fn warnings_go_to_stderr_and_no_log_file_is_written() {
    let dir = std::env::temp_dir().join(format!("mujoco-log-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "unstable_step_warns",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("1 passed"),
        "the step did not run:\n{stdout}"
    );
    assert!(
        stderr.contains("MuJoCo warning:") && stderr.contains("QVEL"),
        "no warning on stderr:\n{stderr}"
    );
    assert!(
        !dir.join("MUJOCO_LOG.TXT").exists(),
        "MuJoCo wrote MUJOCO_LOG.TXT in the working directory"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
