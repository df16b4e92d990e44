//! PPO's parts against closed forms, and a learning check on a contextual bandit.
use chase_agents::model::gaussian_log_prob;
use chase_agents::{ActorCriticConfig, Ppo, PpoConfig, RolloutStorage};
use tch::{Kind, Tensor};

#[test]
fn gaussian_log_prob_matches_the_closed_form() {
    let a = Tensor::from_slice(&[0.5f32, -1.0]).view([1, 2]);
    let mu = Tensor::from_slice(&[0.0f32, 0.0]).view([1, 2]);
    let ls = Tensor::from_slice(&[0.0f32, (2.0f32).ln()]);
    let lp = gaussian_log_prob(&a, &mu, &ls).double_value(&[0]);
    let exact = -0.5 * (0.25 + 0.25) - (2.0f64).ln() - (2.0 * std::f64::consts::PI).ln();
    assert!((lp - exact).abs() < 1e-5, "{lp} vs {exact}");
}

#[test]
fn gae_with_a_failure_and_a_timeout() {
    // One env, three steps: r = 1 each; V = 0.5, 0.6, 0.7; step 1 times out; last V = 0.8.
    let mut s = RolloutStorage::new(3, 1, 1, 1, 1);
    let z = Tensor::zeros([1, 1], (Kind::Float, tch::Device::Cpu));
    let one = Tensor::ones([1], (Kind::Float, tch::Device::Cpu));
    for (t, v) in [0.5f32, 0.6, 0.7].iter().enumerate() {
        let done = if t == 1 { 1.0f32 } else { 0.0 };
        let val = Tensor::from_slice(&[*v]);
        let d = Tensor::from_slice(&[done]);
        s.push(&z, &z, &z, &one, &z, &val, &one, &d, &d);
    }
    let (g, l) = (0.9, 0.8);
    s.compute_returns(&Tensor::from_slice(&[0.8f32]), g, l);
    // Step 2: delta = 1 + 0.9*0.8 - 0.7.
    let d2 = 1.0 + g * 0.8 - 0.7;
    // Step 1 (timeout): reward bootstrapped with its own value, next value cut.
    let d1 = 1.0 + g * 0.6 - 0.6;
    // Step 0: continues into step 1.
    let d0 = 1.0 + g * 0.6 - 0.5;
    let a = [d0 + g * l * d1, d1, d2];
    for (t, want) in a.iter().enumerate() {
        let got = s.advantages.double_value(&[t as i64, 0]);
        assert!((got - want).abs() < 1e-5, "step {t}: {got} vs {want}");
    }
}

/// The rollout's values computed in one batch after it is stored are the per-step ones.
#[test]
fn batched_values_equal_the_per_step_values() {
    tch::manual_seed(3);
    let net = ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16, 8],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let ppo = Ppo::new(2, 5, 1, &net, PpoConfig::default());
    let (steps, envs) = (4, 6);
    let (mut per_step, mut batched) = (
        RolloutStorage::new(steps, envs, 2, 5, 1),
        RolloutStorage::new(steps, envs, 2, 5, 1),
    );
    let cpu = (Kind::Float, tch::Device::Cpu);
    for _ in 0..steps {
        let (o, co) = (Tensor::randn([envs, 2], cpu), Tensor::randn([envs, 5], cpu));
        let (a, z) = (Tensor::zeros([envs, 1], cpu), Tensor::zeros([envs], cpu));
        let v = tch::no_grad(|| ppo.model.value(&co));
        per_step.push(&o, &co, &a, &z, &a, &v, &z, &z, &z);
        batched.push(&o, &co, &a, &z, &a, &z, &z, &z, &z);
    }
    batched.values_from(|co| ppo.model.value(co));
    let diff = (&per_step.values - &batched.values)
        .abs()
        .max()
        .double_value(&[]);
    assert!(diff < 1e-6, "{diff}");
    assert!(per_step.values.abs().max().double_value(&[]) > 0.0);
}

#[test]
fn ppo_learns_a_contextual_bandit() {
    tch::manual_seed(0);
    let (envs, steps) = (512, 8);
    let net = ActorCriticConfig {
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let mut ppo = Ppo::new(
        1,
        1,
        1,
        &net,
        PpoConfig {
            entropy_coef: 0.0,
            ..PpoConfig::default()
        },
    );
    let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(1);
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..40 {
        let mut s = RolloutStorage::new(steps, envs, 1, 1, 1);
        let mut total = 0.0;
        for _ in 0..steps {
            let x = Tensor::rand([envs, 1], (Kind::Float, tch::Device::Cpu)) * 2.0 - 1.0;
            let (a, lp, mu, v) = tch::no_grad(|| {
                let (a, lp, mu) = ppo.model.act(&x, &x.randn_like());
                (a, lp, mu, ppo.model.value(&x))
            });
            let r = -(&a - &x * 2.0).pow_tensor_scalar(2).squeeze_dim(-1);
            total += r.mean(Kind::Float).double_value(&[]);
            let done = Tensor::ones([envs], (Kind::Float, tch::Device::Cpu));
            let timeout = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
            s.push(&x, &x, &a, &lp, &mu, &v, &r, &done, &timeout);
        }
        s.compute_returns(
            &Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu)),
            0.99,
            0.95,
        );
        ppo.update(&s, &mut rng);
        last = total / steps as f64;
        first.get_or_insert(last);
    }
    let first = first.unwrap();
    println!("mean reward {first:.3} -> {last:.3}");
    // The start depends on the random initialization (the tests of this binary share
    // torch's global generator, in parallel), but the exploration noise alone (sigma = 1)
    // costs 1 per step, so the start is below -0.9 whatever the draw.
    assert!(first < -0.9, "start {first}");
    assert!(last > -0.4, "did not learn: {last}");
}

#[test]
fn adam_state_survives_a_save_and_load() {
    tch::manual_seed(5);
    let net = ActorCriticConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let mut a = Ppo::new(3, 3, 2, &net, PpoConfig::default());
    let x = Tensor::randn([16, 3], (Kind::Float, tch::Device::Cpu));
    for _ in 0..3 {
        let loss = a.model.mean(&x).pow_tensor_scalar(2).sum(Kind::Float)
            + a.model.value(&x).sum(Kind::Float);
        a.optimizer.backward_step(&loss, 1e-2, 1.0);
    }
    let path = std::env::temp_dir().join(format!("chase-adam-{}.ot", std::process::id()));
    let state = a.optimizer.state();
    let named: Vec<(&str, &Tensor)> = state.iter().map(|(n, t)| (n.as_str(), t)).collect();
    Tensor::save_multi(&named, &path).unwrap();
    let mut b = Ppo::new(3, 3, 2, &net, PpoConfig::default());
    b.optimizer
        .load_state(&Tensor::load_multi(&path).unwrap())
        .unwrap();
    let sb = b.optimizer.state();
    assert_eq!(sb.len(), state.len());
    for ((n1, t1), (n2, t2)) in state.iter().zip(&sb) {
        assert_eq!(n1, n2);
        assert!(t1.equal(t2), "{n1} differs");
    }
    assert_eq!(b.optimizer.t, 3);
}

/// With zero advantages, the symmetry loss alone makes the actor odd under the mirror
/// x -> -x, a -> -a.
#[test]
fn the_symmetry_loss_makes_the_policy_mirror_symmetric() {
    let net = ActorCriticConfig {
        actor_hidden: vec![16, 16],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let mut ppo = Ppo::new(
        1,
        1,
        1,
        &net,
        PpoConfig {
            entropy_coef: 0.0,
            adaptive_lr: false,
            symmetry_coef: 1.0,
            ..PpoConfig::default()
        },
    );
    ppo.set_symmetry(&[0], &[-1.0], &[0], &[-1.0]);
    let xs = Tensor::from_slice(&[0.25f32, 0.5, 1.0]).reshape([3, 1]);
    let asym = |ppo: &Ppo| {
        tch::no_grad(|| {
            (ppo.model.mean(&xs) + ppo.model.mean(&(-&xs)))
                .abs()
                .max()
                .double_value(&[])
        })
    };
    // Push the initial actor off symmetry with a bias.
    tch::no_grad(|| {
        for (name, mut p) in ppo.vs.variables() {
            if name.contains("bias") && name.contains("actor") {
                let _ = p.fill_(1.0);
            }
        }
    });
    let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(2);
    let before = asym(&ppo);
    let envs = 128;
    for _ in 0..10 {
        let mut s = RolloutStorage::new(4, envs, 1, 1, 1);
        for _ in 0..4 {
            let x = Tensor::rand([envs, 1], (Kind::Float, tch::Device::Cpu)) * 2.0 - 1.0;
            let (a, lp, mu, v) = tch::no_grad(|| {
                let (a, lp, mu) = ppo.model.act(&x, &x.randn_like());
                (a, lp, mu, ppo.model.value(&x))
            });
            let r = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
            let done = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
            s.push(&x, &x, &a, &lp, &mu, &v, &r, &done, &done);
        }
        s.compute_returns(
            &Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu)),
            0.99,
            0.95,
        );
        let st = ppo.update(&s, &mut rng);
        assert!(st.symmetry.is_finite());
    }
    let after = asym(&ppo);
    println!("max |mu(x) + mu(-x)|: {before:.4} -> {after:.4}");
    // (The networks are drawn from the learner's seed and the updates from `rng`, so this
    // is one fixed run: 0.55 -> 0.076.)
    assert!(
        before > 0.4,
        "the bias did not break the symmetry: {before}"
    );
    assert!(after < 0.2 * before, "not symmetric: {before} -> {after}");
}

/// Symmetry augmentation: trained on x in (0, 1] only, for r = -(a - 2x)^2, the policy also
/// acts right on the mirrored contexts x in [-1, 0) it never saw.
#[test]
fn symmetry_augmentation_teaches_the_mirrored_half() {
    let (envs, steps) = (256, 8);
    let net = ActorCriticConfig {
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let run = |augment: bool| {
        let mut ppo = Ppo::seeded(
            1,
            1,
            1,
            &net,
            PpoConfig {
                entropy_coef: 0.0,
                symmetry_augmentation: augment,
                ..PpoConfig::default()
            },
            4,
        );
        ppo.set_symmetry(&[0], &[-1.0], &[0], &[-1.0]);
        let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(3);
        for _ in 0..40 {
            let mut s = RolloutStorage::new(steps, envs, 1, 1, 1);
            for _ in 0..steps {
                let u: Vec<f32> = (0..envs)
                    .map(|_| rand::Rng::random::<f32>(&mut rng))
                    .collect();
                let x = 1.0 - Tensor::from_slice(&u).view([envs, 1]);
                let noise = chase_agents::runner::standard_normals(&mut rng, envs as usize);
                let noise = Tensor::from_slice(&noise).view([envs, 1]);
                let (a, lp, mu, v) = tch::no_grad(|| {
                    let (a, lp, mu) = ppo.model.act(&x, &noise);
                    (a, lp, mu, ppo.model.value(&x))
                });
                let r = -(&a - &x * 2.0).pow_tensor_scalar(2).squeeze_dim(-1);
                let done = Tensor::ones([envs], (Kind::Float, tch::Device::Cpu));
                let timeout = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
                s.push(&x, &x, &a, &lp, &mu, &v, &r, &done, &timeout);
            }
            s.compute_returns(
                &Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu)),
                0.99,
                0.95,
            );
            ppo.update(&s, &mut rng);
        }
        let xs = Tensor::from_slice(&[-1.0f32, -0.75, -0.5, -0.25]).reshape([4, 1]);
        tch::no_grad(|| {
            (ppo.model.mean(&xs) - &xs * 2.0)
                .abs()
                .max()
                .double_value(&[])
        })
    };
    let (with, without) = (run(true), run(false));
    println!("largest |mu(x) - 2x| on x < 0: {with:.3} augmented, {without:.3} not");
    assert!(with < 0.3, "augmented: {with}");
    assert!(
        without > 2.0 * with,
        "the unseen half learned without the mirror: {without}"
    );
}

/// A pure entropy bonus grows the action noise without end; `std_bounds` holds it inside
/// its bounds through the updates, and `bound_std` pulls a loaded noise into them.
#[test]
fn std_bounds_hold_the_action_noise() {
    let net = ActorCriticConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let run = |bounds: Option<[f64; 2]>| {
        tch::manual_seed(3);
        let mut ppo = Ppo::new(
            2,
            2,
            2,
            &net,
            PpoConfig {
                entropy_coef: 10.0,
                learning_rate: 0.05,
                adaptive_lr: false,
                std_bounds: bounds,
                ..PpoConfig::default()
            },
        );
        let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(1);
        let (envs, steps) = (16, 4);
        for _ in 0..10 {
            let mut s = RolloutStorage::new(steps, envs, 2, 2, 2);
            for _ in 0..steps {
                let x = Tensor::randn([envs, 2], (Kind::Float, tch::Device::Cpu));
                let (a, lp, mu, v) = tch::no_grad(|| {
                    let (a, lp, mu) = ppo.model.act(&x, &x.randn_like());
                    (a, lp, mu, ppo.model.value(&x))
                });
                let r = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
                let zero = Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu));
                s.push(&x, &x, &a, &lp, &mu, &v, &r, &zero, &zero);
            }
            s.compute_returns(
                &Tensor::zeros([envs], (Kind::Float, tch::Device::Cpu)),
                0.99,
                0.95,
            );
            ppo.update(&s, &mut rng);
        }
        let std: Vec<f64> = Vec::<f32>::try_from(ppo.model.log_std.exp())
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect();
        (ppo, std)
    };
    let (_, free) = run(None);
    assert!(free.iter().all(|&s| s > 1.5), "unbounded noise {free:?}");
    let (mut ppo, held) = run(Some([0.3, 1.2]));
    assert!(
        held.iter().all(|&s| (s - 1.2).abs() < 1e-5),
        "bounded noise {held:?}"
    );
    tch::no_grad(|| {
        let _ = ppo.model.log_std.fill_(3.0f64.ln());
    });
    ppo.bound_std();
    let loaded = ppo.model.log_std.exp().double_value(&[0]);
    assert!((loaded - 1.2).abs() < 1e-5, "loaded noise {loaded}");
}
