//! Directional finite-difference check of every Jacobian block of the half-stride problem:
//! `cargo run --release -p chase-retarget --example check_jacobians`.
#![allow(clippy::needless_range_loop)]
use chase_env::Robot;
use chase_retarget::clip::{clip_dir, Clip};
use chase_retarget::library::target_from_step;
use chase_retarget::sqp::{Evaluation, Problem, Triplets};
use chase_retarget::stride::{detect_contacts, find_steps, ContactConfig};
use chase_retarget::trajopt::{Formulation, HalfStrideProblem, TrajOptConfig};

fn main() {
    let robot = Robot::load_default().expect("robot");
    let dir = clip_dir(None).expect("clips");
    let clip = Clip::load(&dir.join("sprint1_subject2.csv"), &robot).expect("clip");
    let contacts = detect_contacts(&robot, &clip, ContactConfig::default());
    let step = find_steps(&robot, &clip, &contacts, 0.5)
        .into_iter()
        .filter(|s| (s.speed - 3.6).abs() < 0.15)
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .expect("step");
    let cfg = TrajOptConfig {
        single_support_intervals: 4,
        flight_intervals: 2,
        ..TrajOptConfig::default()
    };
    let target = target_from_step(&robot, &clip, &step, 3.6, &cfg);
    let p = HalfStrideProblem::new(&robot, cfg, Formulation::Dynamic, target);
    let x = p.initial_guess(None);
    let e = p.evaluate(&x, true);
    let n = p.tangent_dim();
    let scale = p.var_scale();
    let mut worst: Vec<(f64, usize, &str)> = vec![];
    // Blocks by their variable scale: 0.05 dq, 0.5 v, 10 a and u, 50 f, 5 impulse.
    for (trial, block) in [0.05, 0.5, 10.0, 50.0, 5.0].into_iter().enumerate() {
        let dir: Vec<f64> = (0..n)
            .map(|i| {
                if scale[i] == block {
                    scale[i] * (((i * 7919 + trial * 104729) % 1000) as f64 / 500.0 - 1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let mut block_err = 0.0f64;
        let eps = 1e-5;
        let xp = p.retract(&x, &dir.iter().map(|d| d * eps).collect::<Vec<_>>());
        let xm = p.retract(&x, &dir.iter().map(|d| -d * eps).collect::<Vec<_>>());
        let (ep, em) = (p.evaluate(&xp, false), p.evaluate(&xm, false));
        let check = |name: &'static str,
                     vals: fn(&Evaluation) -> &Vec<f64>,
                     jac: &Triplets,
                     worst: &mut Vec<(f64, usize, &'static str)>| {
            let mut jd = vec![0.0; vals(&e).len()];
            jac.mul_add(&dir, &mut jd);
            for i in 0..jd.len() {
                let fd = (vals(&ep)[i] - vals(&em)[i]) / (2.0 * eps);
                let err = (fd - jd[i]).abs();
                if err > 1e-6 {
                    worst.push((err, i, name));
                }
            }
        };
        check("eq", |e| &e.eq, &e.eq_jac, &mut worst);
        check("ineq", |e| &e.ineq, &e.ineq_jac, &mut worst);
        for w in &worst {
            block_err = block_err.max(w.0);
        }
        println!(
            "block scale {block}: max abs error {block_err:.2e} over {} rows",
            worst.len()
        );
        worst.clear();
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!(
        "{} rows with absolute error > 1e-6 (of {} eq, {} ineq)",
        worst.len(),
        e.eq.len(),
        e.ineq.len()
    );
    for w in worst.iter().take(30) {
        println!("{:?}", w);
    }
}
