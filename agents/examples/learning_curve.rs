//! Redraws `learning_curve.svg` of a run folder from its `metrics.csv`:
//! `cargo run --release -p chase-agents --example learning_curve -- RUN`.
fn main() {
    let run = std::env::args().nth(1).expect("usage: learning_curve RUN");
    chase_agents::train::learning_curve(std::path::Path::new(&run)).unwrap();
    println!("wrote {run}/learning_curve.svg");
}
