//! The observation and action mirrors: involutions, and consistent with the robot's mirror.
use chase_env::symmetry::{action_mirror, actor_obs_mirror};
use chase_env::task::ACTOR_OBS;
use chase_env::Robot;

fn rand_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
        })
        .collect()
}

#[test]
fn the_mirrors_are_involutions() {
    let robot = Robot::load_default().unwrap();
    for (map, n) in [
        (actor_obs_mirror(&robot.mirror), ACTOR_OBS),
        (action_mirror(&robot.mirror), robot.num_joints()),
    ] {
        let x = rand_vec(n, 7);
        let (mut y, mut z) = (vec![0.0; n], vec![0.0; n]);
        map.apply(&x, &mut y);
        map.apply(&y, &mut z);
        assert_eq!(x, z);
        assert_ne!(x, y, "a mirror that changes nothing");
    }
}

#[test]
fn the_mirrors_agree_with_the_robot_mirror() {
    let robot = Robot::load_default().unwrap();
    let nj = robot.num_joints();
    // Actions and every joint block of the observation: the robot's joint mirror.
    let x = rand_vec(nj, 3);
    let mut by_map = vec![0.0; nj];
    action_mirror(&robot.mirror).apply(&x, &mut by_map);
    let x64: Vec<f64> = x.iter().map(|v| *v as f64).collect();
    let mut by_robot = vec![0.0; nj];
    robot.mirror.joints(&x64, &mut by_robot);
    for j in 0..nj {
        assert!((by_map[j] as f64 - by_robot[j]).abs() < 1e-6);
    }
    // Base angular velocity: the qvel mirror's rotational part.
    let obs = rand_vec(ACTOR_OBS, 11);
    let mut m = vec![0.0; ACTOR_OBS];
    actor_obs_mirror(&robot.mirror).apply(&obs, &mut m);
    let mut v = vec![0.0; robot.model.nv()];
    v[3..6].copy_from_slice(&[obs[0] as f64, obs[1] as f64, obs[2] as f64]);
    let mut vm = v.clone();
    robot.mirror.qvel(&v, &mut vm);
    for i in 0..3 {
        assert!((m[i] as f64 - vm[3 + i]).abs() < 1e-6);
    }
    // Joint positions (relative to the symmetric default pose) in slots 9..30.
    for j in 0..nj {
        let src = robot.mirror.joint_partner[j];
        assert_eq!(m[9 + j], robot.mirror.joint_sign[j] as f32 * obs[9 + src]);
    }
    // Half a gait cycle on the phase.
    assert_eq!((m[72], m[73]), (-obs[72], -obs[73]));
}

#[test]
fn a_stacked_observation_mirrors_frame_by_frame() {
    let robot = Robot::load_default().unwrap();
    let one = actor_obs_mirror(&robot.mirror);
    let stacked = chase_env::symmetry::stacked_actor_obs_mirror(&robot.mirror, 3);
    let x = rand_vec(4 * ACTOR_OBS, 5);
    let mut y = vec![0.0; 4 * ACTOR_OBS];
    stacked.apply(&x, &mut y);
    for k in 0..4 {
        let frame = &x[k * ACTOR_OBS..(k + 1) * ACTOR_OBS];
        let mut m = vec![0.0; ACTOR_OBS];
        one.apply(frame, &mut m);
        assert_eq!(&y[k * ACTOR_OBS..(k + 1) * ACTOR_OBS], &m[..]);
    }
    let mut z = vec![0.0; 4 * ACTOR_OBS];
    stacked.apply(&y, &mut z);
    assert_eq!(x, z);
}

/// The policy's whole input with the linear-velocity estimate (and its error integral):
/// the frames mirror as stacked frames, the estimate as a vector (its lateral component
/// changes sign), the integral's lateral error too, and the mirror is its own inverse.
#[test]
fn the_linear_velocity_estimate_mirrors_as_a_vector() {
    use chase_env::task::LinearVelocityObservation;
    let robot = Robot::load_default().unwrap();
    let stacked = chase_env::symmetry::stacked_actor_obs_mirror(&robot.mirror, 1);
    let with = |error_integral_s| {
        Some(LinearVelocityObservation {
            noise: 0.1,
            error_integral_s,
        })
    };
    let plain = chase_env::symmetry::actor_input_mirror(&robot.mirror, 1, None);
    assert_eq!(plain.perm, stacked.perm);
    let d = 2 * ACTOR_OBS;
    for (observed, tail) in [(with(None), 3), (with(Some(1.0)), 5)] {
        let whole = chase_env::symmetry::actor_input_mirror(&robot.mirror, 1, observed);
        let x = rand_vec(d + tail, 9);
        let mut y = vec![0.0; d + tail];
        whole.apply(&x, &mut y);
        let mut head = vec![0.0; d];
        stacked.apply(&x[..d], &mut head);
        assert_eq!(&y[..d], &head[..]);
        assert_eq!(&y[d..d + 3], &[x[d], -x[d + 1], x[d + 2]]);
        if tail == 5 {
            assert_eq!(&y[d + 3..], &[x[d + 3], -x[d + 4]]);
        }
        let mut z = vec![0.0; d + tail];
        whole.apply(&y, &mut z);
        assert_eq!(x, z);
    }
}
