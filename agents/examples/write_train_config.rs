//! Prints the default training config (the source of configs/train/running_kinematic.toml).
fn main() {
    print!(
        "{}",
        toml::to_string_pretty(&chase_agents::train::TrainConfig::default()).unwrap()
    );
}
