//! The hybrid half-stride optimization: a small problem solves and passes the independent
//! check, derivatives agree with mjd_inverseFD, periodicity survives the library file,
//! the library evaluates continuously (on the human stride: LAFAN-G1), and bad input or a
//! failed solve writes no library (on the synthetic run's step: no LAFAN data).
mod common;

use chase_env::gait::GaitLibrary;
use chase_env::Robot;
use chase_retarget::clip::Clip;
use chase_retarget::library::{
    assemble, continuation, optimized_report, target_from_step, verify, GaitRow, SolvedGait,
};
use chase_retarget::stride::{detect_contacts, find_steps, ContactConfig, StepCandidate};
use chase_retarget::trajopt::{dynamics_model, Formulation, TrajOptConfig};
use mujoco_sys::{integrate_pos, Data};

fn human_step() -> (Robot, Clip, StepCandidate) {
    let robot = Robot::load_default().unwrap();
    let clip = common::lafan_clip(&robot, "sprint1_subject2.csv");
    let c = detect_contacts(&robot, &clip, ContactConfig::default());
    let step = find_steps(&robot, &clip, &c, 0.5)
        .into_iter()
        .filter(|s| (s.speed - 3.6).abs() <= 0.15)
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .expect("a human step within 0.15 m/s of 3.6 m/s in sprint1_subject2");
    (robot, clip, step)
}

/// Four single-support and two flight intervals.
fn small_config() -> TrajOptConfig {
    TrajOptConfig {
        single_support_intervals: 4,
        flight_intervals: 2,
        ..TrajOptConfig::default()
    }
}

fn solve_small(work: &std::path::Path, max_iter: usize) -> (Robot, Vec<(SolvedGait, GaitRow)>) {
    let (robot, clip, step) = human_step();
    let mut cfg = small_config();
    cfg.sqp.max_iter = max_iter;
    let solved = continuation(
        &robot,
        &clip,
        &step,
        &[3.6],
        &cfg,
        Formulation::Dynamic,
        5,
        work,
        |_, _| {},
        |_| {},
    )
    .unwrap();
    (robot, solved)
}

#[test]
#[ignore = "needs the LAFAN-G1 clips"]
fn a_small_half_stride_solves_and_passes_the_independent_check() {
    let work = std::env::temp_dir().join(format!("chase-trajopt-{}", std::process::id()));
    let (robot, solved) = solve_small(&work, 300);
    let (s, row) = &solved[0];
    let v = &row.violations;
    println!("{row:?}");
    assert!(row.converged, "did not converge: {row:?}");
    assert!(v.max_equality_scaled() <= 1e-6, "{v:?}");
    assert!(v.max_inequality() <= 1e-6, "{v:?}");
    // A real flight phase: no force after lift-off, both feet above the ground.
    let ns = small_config().single_support_intervals;
    for f in &s.gait.nodes.forces[ns..] {
        assert!(f.iter().all(|x| *x == 0.0));
    }
    // The stored file is whole and re-verifies the same.
    let again = chase_retarget::library::load_solved(&work.join("gait-3.60.json")).unwrap();
    let rep = optimized_report(&again.gait).unwrap();
    let v2 = verify(&robot, &again.gait.nodes, &rep);
    assert!(v2.max_equality_scaled() <= 1e-6 && v2.max_inequality() <= 1e-6);

    // Periodicity and continuity survive the library file.
    let lib = assemble(
        &robot,
        Formulation::Dynamic,
        solved.clone(),
        serde_json::Value::Null,
    )
    .unwrap();
    let path = work.join("lib.json");
    lib.save(&path).unwrap();
    let loaded = GaitLibrary::load(&path, &robot).unwrap();
    let g = &loaded.gaits[0];
    let rep = optimized_report(g).unwrap();
    let v3 = verify(&robot, &g.nodes, &rep);
    assert!(v3.periodicity <= 1e-6, "{v3:?}");
    let jump = g.boundary_jump(&robot.mirror, &loaded.frame_partners());
    assert!(
        jump < 1e-6,
        "joint jump {jump} at a domain or half-stride boundary"
    );
    let _ = std::fs::remove_dir_all(&work);
}

/// Two SQP iterations do not converge: the gait is reported, and no library is assembled.
/// (On the synthetic run's step: no LAFAN data needed.)
#[test]
fn a_failed_solve_writes_no_library() {
    let work = std::env::temp_dir().join(format!("chase-trajopt-fail-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let robot = Robot::load_default().unwrap();
    let (clip, step) = common::synthetic_step(&robot, 3.0);
    let mut cfg = small_config();
    cfg.sqp.max_iter = 2;
    let solved = continuation(
        &robot,
        &clip,
        &step,
        &[3.0],
        &cfg,
        Formulation::Dynamic,
        5,
        &work,
        |_, _| {},
        |_| {},
    )
    .unwrap();
    assert!(!solved[0].1.converged);
    // The unconverged gait is kept in the work folder, to be solved again.
    assert!(work.join("gait-3.00.json").is_file());
    let err = assemble(
        &robot,
        Formulation::Dynamic,
        solved,
        serde_json::Value::Null,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("no gait converged"), "{err}");
    let _ = std::fs::remove_dir_all(&work);
}

/// (On the synthetic run's step: no LAFAN data needed.)
#[test]
fn speeds_must_be_positive() {
    let robot = Robot::load_default().unwrap();
    let (clip, step) = common::synthetic_step(&robot, 3.0);
    let work = std::env::temp_dir().join(format!("chase-trajopt-speed-{}", std::process::id()));
    for bad in [0.0, -1.0, f64::NAN] {
        let err = continuation(
            &robot,
            &clip,
            &step,
            &[bad],
            &small_config(),
            Formulation::Dynamic,
            5,
            &work,
            |_, _| {},
            |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("> 0 for running"), "{err}");
    }
    assert!(!work.join("gait-0.00.json").exists());
    let _ = std::fs::remove_dir_all(&work);
    let _ = target_from_step;
}

/// Central differences of `mj_inverse` agree with `mjd_inverseFD` (the derivatives the
/// optimizer uses) on a random state.
#[test]
fn finite_differences_agree_with_mjd_inverse_fd() {
    let robot = Robot::load_default().unwrap();
    let m = dynamics_model(&robot);
    let mut d = Data::new(&m);
    let nv = m.nv();
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut q = robot.default_qpos.clone();
    let dq: Vec<f64> = (0..nv).map(|_| 0.2 * rnd()).collect();
    integrate_pos(&m, &mut q, &dq, 1.0);
    let v: Vec<f64> = (0..nv).map(|_| 2.0 * rnd()).collect();
    let a: Vec<f64> = (0..nv).map(|_| 10.0 * rnd()).collect();
    let id = |d: &mut Data, q: &[f64], v: &[f64], a: &[f64]| {
        d.qpos_mut().copy_from_slice(q);
        d.qvel_mut().copy_from_slice(v);
        d.qacc_mut().copy_from_slice(a);
        d.inverse(&m);
        d.qfrc_inverse().to_vec()
    };
    d.qpos_mut().copy_from_slice(&q);
    d.qvel_mut().copy_from_slice(&v);
    d.qacc_mut().copy_from_slice(&a);
    let nv2 = nv * nv;
    let (mut dfdq, mut dfdv, mut dfda) = (vec![0.0; nv2], vec![0.0; nv2], vec![0.0; nv2]);
    d.inverse_fd(
        &m,
        1e-6,
        false,
        Some(&mut dfdq),
        Some(&mut dfdv),
        Some(&mut dfda),
    );
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for j in 0..nv {
        let mut e = vec![0.0; nv];
        e[j] = eps;
        let (mut qp, mut qm) = (q.clone(), q.clone());
        integrate_pos(&m, &mut qp, &e, 1.0);
        integrate_pos(&m, &mut qm, &e, -1.0);
        let (mut vp, mut vm) = (v.clone(), v.clone());
        vp[j] += eps;
        vm[j] -= eps;
        let (mut ap, mut am) = (a.clone(), a.clone());
        ap[j] += eps;
        am[j] -= eps;
        let fq = (id(&mut d, &qp, &v, &a), id(&mut d, &qm, &v, &a));
        let fv = (id(&mut d, &q, &vp, &a), id(&mut d, &q, &vm, &a));
        let fa = (id(&mut d, &q, &v, &ap), id(&mut d, &q, &v, &am));
        for i in 0..nv {
            // mjd_inverseFD's transposed layout: entry (j, i) is d f_i / d x_j.
            for (fd, mj) in [
                ((fq.0[i] - fq.1[i]) / (2.0 * eps), dfdq[j * nv + i]),
                ((fv.0[i] - fv.1[i]) / (2.0 * eps), dfdv[j * nv + i]),
                ((fa.0[i] - fa.1[i]) / (2.0 * eps), dfda[j * nv + i]),
            ] {
                worst = worst.max((fd - mj).abs() / (1.0 + fd.abs()));
            }
        }
    }
    println!("largest relative difference: {worst:.2e}");
    assert!(
        worst < 1e-4,
        "finite differences disagree with mjd_inverseFD: {worst:.2e}"
    );
}
