//! The batched core: deterministic whatever the thread count, exact resets, and a domain
//! randomization that stays in its ranges and changes the physics.
use chase_env::{BatchConfig, BatchedSim, DomainRandomization, Robot};
use std::sync::Arc;

fn sim(threads: usize, seed: u64, dr: Option<DomainRandomization>) -> BatchedSim {
    let robot = Arc::new(Robot::load_default().unwrap());
    BatchedSim::new(
        robot,
        BatchConfig {
            num_envs: 6,
            decimation: 4,
            threads,
            seed,
        },
        dr,
    )
}

/// Joint targets that differ per env and step, so every env does something different.
fn targets(sim: &BatchedSim, k: usize) -> Vec<f64> {
    let r = sim.robot();
    (0..sim.num_envs())
        .flat_map(|i| {
            r.default_joint_pos
                .iter()
                .enumerate()
                .map(move |(j, q)| q + 0.2 * ((k as f64) * 0.1 + i as f64 + j as f64).sin())
        })
        .collect()
}

fn run(sim: &mut BatchedSim, steps: usize) -> Vec<Vec<f64>> {
    for k in 0..steps {
        let t = targets(sim, k);
        sim.step(&t);
    }
    (0..sim.num_envs())
        .map(|i| [sim.data(i).qpos(), sim.data(i).qvel()].concat())
        .collect()
}

fn fast_pushes() -> DomainRandomization {
    let mut dr = DomainRandomization::default();
    dr.push.interval = [0.2, 0.4];
    dr.joint_frictionloss = [0.0, 0.2];
    dr
}

#[test]
fn same_seed_same_result_on_1_and_2_threads() {
    let a = run(&mut sim(1, 42, Some(fast_pushes())), 60);
    let b = run(&mut sim(2, 42, Some(fast_pushes())), 60);
    // Bit for bit.
    assert_eq!(a, b);
    let c = run(&mut sim(2, 43, Some(fast_pushes())), 60);
    assert_ne!(a, c, "another seed must give another result");
}

#[test]
fn reset_restores_a_state_exactly() {
    let mut s = sim(2, 1, None);
    run(&mut s, 10);
    let q: Vec<f64> = s.data(0).qpos().to_vec();
    let v: Vec<f64> = s.data(0).qvel().to_vec();
    let first = {
        let mut s2 = sim(1, 1, None);
        s2.reset(0, &q, &v);
        run(&mut s2, 5)[0].clone()
    };
    s.reset(0, &q, &v);
    assert_eq!(s.data(0).qpos(), &q[..]);
    assert_eq!(s.data(0).qvel(), &v[..]);
    assert_eq!(s.data(0).time(), 0.0);
    let again = run(&mut s, 5)[0].clone();
    assert_eq!(first, again);
}

#[test]
fn randomization_draws_inside_its_ranges_and_changes_the_simulation() {
    let dr = DomainRandomization::default();
    let mut s = sim(2, 5, Some(dr.clone()));
    let robot = s.robot().clone();
    let mut frictions = vec![];
    for i in 0..s.num_envs() {
        let smp = s.env(i).sample.clone().expect("drawn at reset");
        assert!((dr.foot_friction[0]..=dr.foot_friction[1]).contains(&smp.foot_friction));
        assert!((dr.torso_mass_scale[0]..=dr.torso_mass_scale[1]).contains(&smp.torso_mass_scale));
        assert!(smp.torso_com_offset[0].abs() <= dr.torso_com_offset_xy);
        assert!(smp.torso_com_offset[2].abs() <= dr.torso_com_offset_z);
        for j in 0..robot.num_joints() {
            assert!((dr.kp_scale[0]..=dr.kp_scale[1]).contains(&smp.kp_scale[j]));
            assert!((dr.armature_scale[0]..=dr.armature_scale[1]).contains(&smp.armature_scale[j]));
        }
        // The draw reached the model this env simulates with.
        let m = s.model(i);
        let t = robot.torso_body;
        let expected = robot.model.body_mass()[t] * smp.torso_mass_scale;
        assert!((m.body_mass()[t] - expected).abs() < 1e-12);
        let g = robot.foot_geoms[0][0];
        assert_eq!(m.geom_friction()[3 * g], smp.foot_friction);
        frictions.push(smp.foot_friction);
    }
    // Draws differ between envs.
    assert!(frictions.windows(2).any(|w| w[0] != w[1]));
    // And the physics differs from the nominal model.
    let nominal = run(&mut sim(2, 5, None), 50);
    let randomized = run(&mut s, 50);
    assert_ne!(nominal, randomized);
}

#[test]
fn pushes_happen_on_schedule() {
    let mut s = sim(2, 9, Some(fast_pushes()));
    run(&mut s, 50); // 1 s of simulation, pushes every 0.2-0.4 s
    for i in 0..s.num_envs() {
        let n = s.env(i).pushes;
        assert!((2..=5).contains(&n), "env {i}: {n} pushes");
    }
}

#[test]
fn bad_randomization_ranges_are_named() {
    let dr = DomainRandomization {
        kp_scale: [1.1, 0.9],
        ..Default::default()
    };
    let err = dr
        .validate(std::path::Path::new("dr.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("kp_scale") && err.contains("dr.toml"), "{err}");
}

/// A snapshot taken mid-run and restored into a fresh batch (other seed, so its own draws
/// differ) continues exactly as the original does, randomization and pushes included.
#[test]
fn a_restored_snapshot_continues_bit_for_bit() {
    let mut a = sim(2, 42, Some(fast_pushes()));
    run(&mut a, 30);
    let snap = a.snapshot();
    let json = serde_json::to_string(&snap).unwrap();
    let want = {
        for k in 30..90 {
            let t = targets(&a, k);
            a.step(&t);
        }
        (0..a.num_envs())
            .map(|i| [a.data(i).qpos(), a.data(i).qvel()].concat())
            .collect::<Vec<_>>()
    };
    let mut b = sim(1, 7, Some(fast_pushes()));
    b.restore(&serde_json::from_str::<Vec<chase_env::batch::EnvSnapshot>>(&json).unwrap())
        .unwrap();
    for k in 30..90 {
        let t = targets(&b, k);
        b.step(&t);
    }
    let got: Vec<Vec<f64>> = (0..b.num_envs())
        .map(|i| [b.data(i).qpos(), b.data(i).qvel()].concat())
        .collect();
    assert_eq!(want, got);
    assert!(
        b.restore(&snap[..3]).is_err(),
        "a wrong count must be refused"
    );
}
