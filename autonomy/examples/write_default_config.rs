//! Prints the default stack configuration as TOML (the source of configs/autonomy/stack.toml).
fn main() {
    print!(
        "{}",
        toml::to_string_pretty(&chase_autonomy::runner::StackConfig::default()).unwrap()
    );
}
