//! Writes the nine training configs of the paper's Table I (velocity-tracking ablation) to
//! configs/train/table1/: reward (CLF, mimic) x reference (kinematic retarget, dynamic
//! optimization) x velocity method (adjust, goal, goal + adjust, 3x goal + adjust), the
//! columns the paper reports. Run from the repo root:
//! `cargo run --release -p chase-agents --example write_table1_configs`.
use chase_agents::train::TrainConfig;
use std::path::PathBuf;

fn main() {
    let columns = [
        ("clf", "kinematic", "goal-adjust"),
        ("clf", "kinematic", "3goal-adjust"),
        ("clf", "dynamic", "adjust"),
        ("clf", "dynamic", "goal-adjust"),
        ("clf", "dynamic", "goal"),
        ("mimic", "dynamic", "goal-adjust"),
        ("mimic", "dynamic", "3goal-adjust"),
        ("mimic", "kinematic", "goal-adjust"),
        ("mimic", "kinematic", "3goal-adjust"),
    ];
    let dir = PathBuf::from("configs/train/table1");
    std::fs::create_dir_all(&dir).unwrap();
    for (reward, reference, method) in columns {
        let mut c = TrainConfig {
            library: PathBuf::from(match reference {
                // The human step as is: the kinematic-retarget reference type.
                "kinematic" => "cache/retarget/kinematic-retarget.json",
                // The method: chase retarget optimize (dynamic optimization of human data).
                _ => "cache/retarget/dynamic.json",
            }),
            ..TrainConfig::default()
        };
        let r = &mut c.task.rewards;
        if reward == "mimic" {
            // Ten groups at 1.5 each replace the CLF terms (same total weight, 15).
            r.clf_tracking = 0.0;
            r.clf_decay = 0.0;
            r.mimic = 1.5;
        }
        let (goal, adjust) = match method {
            "adjust" => (0.0, true),
            "goal" => (1.0, false),
            "goal-adjust" => (1.0, true),
            _ => (3.0, true),
        };
        r.goal_velocity = goal;
        r.goal_yaw_rate = goal;
        c.task.adjust_reference = adjust;
        let name = format!("{reward}-{reference}-{method}.toml");
        let text = format!(
            "# Table I column: {reward} reward, {reference} reference, {method}.\n\
             # Written by cargo run --release -p chase-agents --example write_table1_configs\n{}",
            toml::to_string_pretty(&c).unwrap()
        );
        std::fs::write(dir.join(&name), text).unwrap();
        println!("{}", dir.join(name).display());
    }
}
