//! The reflection: forward kinematics of Mirror(q) equals the y-reflection of the mirror
//! bodies at q, for every body; mirroring twice is the identity.
use chase_env::Robot;
use mujoco_sys::{Data, ObjType};
use rand::{Rng, SeedableRng};

fn random_q(robot: &Robot, rng: &mut impl Rng) -> Vec<f64> {
    let mut q = robot.default_qpos.clone();
    q[0] = rng.random_range(-1.0..1.0);
    q[1] = rng.random_range(-1.0..1.0);
    q[2] = rng.random_range(0.5..1.0);
    let mut quat: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
    let n = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
    quat.iter_mut().for_each(|x| *x /= n);
    q[3..7].copy_from_slice(&quat);
    for (j, &a) in robot.qpos_adr.iter().enumerate() {
        let [lo, hi] = robot.joint_range[j];
        q[a] = rng.random_range(lo..hi);
    }
    q
}

#[test]
fn mirrored_kinematics_is_the_reflection_for_every_body() {
    let robot = Robot::load_default().unwrap();
    let m = &robot.model;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    let (mut d, mut dm) = (Data::new(m), Data::new(m));
    let mut qm = vec![0.0; m.nq()];
    for _ in 0..20 {
        let q = random_q(&robot, &mut rng);
        robot.mirror.qpos(&q, &mut qm);
        d.qpos_mut().copy_from_slice(&q);
        dm.qpos_mut().copy_from_slice(&qm);
        d.kinematics(m);
        dm.kinematics(m);
        for b in 1..m.nbody() {
            let p = robot.mirror.body_partner[b];
            let (x, xm) = (&d.xpos()[3 * p..3 * p + 3], &dm.xpos()[3 * b..3 * b + 3]);
            let name = m.name(ObjType::Body, b).unwrap();
            // The upstream model is symmetric to 1e-5 m (shoulder offsets 0.10022 vs 0.10021).
            assert!((xm[0] - x[0]).abs() < 1e-4, "{name} x");
            assert!((xm[1] + x[1]).abs() < 1e-4, "{name} y");
            assert!((xm[2] - x[2]).abs() < 1e-4, "{name} z");
            // Orientation: S R S with S = diag(1, -1, 1), i.e. quat (w, -x, y, -z) up to sign.
            let (r, rm) = (&d.xquat()[4 * p..4 * p + 4], &dm.xquat()[4 * b..4 * b + 4]);
            let refl = [r[0], -r[1], r[2], -r[3]];
            let dot: f64 = refl.iter().zip(rm).map(|(a, b)| a * b).sum();
            assert!(
                dot.abs() > 1.0 - 1e-6,
                "{name} orientation, |dot| = {}",
                dot.abs()
            );
        }
    }
}

#[test]
fn mirror_twice_is_identity() {
    let robot = Robot::load_default().unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let q = random_q(&robot, &mut rng);
    let (mut q1, mut q2) = (q.clone(), q.clone());
    robot.mirror.qpos(&q, &mut q1);
    robot.mirror.qpos(&q1, &mut q2);
    assert_eq!(q, q2);
    assert_ne!(q, q1);
    let v: Vec<f64> = (0..robot.model.nv())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let (mut v1, mut v2) = (v.clone(), v.clone());
    robot.mirror.qvel(&v, &mut v1);
    robot.mirror.qvel(&v1, &mut v2);
    assert_eq!(v, v2);
    let a: Vec<f64> = (0..21).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (mut a1, mut a2) = (a.clone(), a.clone());
    robot.mirror.joints(&a, &mut a1);
    robot.mirror.joints(&a1, &mut a2);
    assert_eq!(a, a2);
}

#[test]
fn mirrored_velocity_matches_mirrored_motion() {
    // Differentiating a mirrored pair of configurations gives the mirrored velocity.
    let robot = Robot::load_default().unwrap();
    let m = &robot.model;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
    let q = random_q(&robot, &mut rng);
    let v: Vec<f64> = (0..m.nv()).map(|_| rng.random_range(-1.0..1.0)).collect();
    let dt = 1e-6;
    let mut q2 = q.clone();
    mujoco_sys::integrate_pos(m, &mut q2, &v, dt);
    let (mut qm, mut q2m) = (q.clone(), q.clone());
    robot.mirror.qpos(&q, &mut qm);
    robot.mirror.qpos(&q2, &mut q2m);
    let mut vm_fd = vec![0.0; m.nv()];
    mujoco_sys::differentiate_pos(m, &mut vm_fd, dt, &qm, &q2m);
    let mut vm = vec![0.0; m.nv()];
    robot.mirror.qvel(&v, &mut vm);
    for i in 0..m.nv() {
        assert!(
            (vm[i] - vm_fd[i]).abs() < 1e-5,
            "dof {i}: {} vs {}",
            vm[i],
            vm_fd[i]
        );
    }
}
