//! Prints the stance-foot and clearance outputs per node of a solved gait in a work folder:
//! `cargo run --release -p chase-retarget --example inspect_gait -- cache/retarget/dynamic/gait-3.60.json`.
use chase_env::Robot;
use chase_retarget::library::{load_solved, optimized_report};
use chase_retarget::trajopt::{dynamics_model, kinematic_outputs, FootGeometry};
use mujoco_sys::Data;

fn main() {
    let path = std::env::args().nth(1).expect("path of a gait-*.json");
    let robot = Robot::load_default().expect("robot");
    let s = load_solved(std::path::Path::new(&path)).expect("solved gait");
    let rep = optimized_report(&s.gait).expect("report");
    let m = dynamics_model(&robot);
    let mut d = Data::new(&m);
    let geo = FootGeometry::of(&robot);
    println!(
        "z_flat {:.4} radius {:.4} stance {:?} yaw {:.3}",
        geo.z_flat, geo.radius, rep.stance_pos, rep.stance_yaw
    );
    let which = std::env::args().nth(2).unwrap_or_default();
    let qs = if which == "human" {
        &s.target.ref_q
    } else {
        &s.gait.nodes.q
    };
    for (k, q) in qs.iter().enumerate() {
        let y = kinematic_outputs(
            &robot,
            &m,
            &mut d,
            &geo,
            q,
            rep.stance,
            &rep.stance_pos,
            rep.stance_yaw,
            s.target.other_foot_target(),
        );
        println!(
            "k {k:>2}: stance dp [{:+.4} {:+.4} {:+.4}] drot [{:+.4} {:+.4} {:+.4}] swing z [{:.3} {:.3} {:.3} {:.3}] stance z [{:.3} {:.3} {:.3} {:.3}] sep {:.3}",
            y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9], y[10], y[11], y[12], y[13], y[14]
        );
    }
}
