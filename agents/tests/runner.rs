#![allow(clippy::needless_range_loop)]
//! The runner on a small batched control problem: a 1-D point mass driven to the origin.
use chase_agents::{ActorCriticConfig, Ppo, PpoConfig, Runner};
use chase_env::vec_env::{StepOutput, VecEnv};

/// x'' = u, dt = 0.05; reward -(x^2 + 0.1 v^2 + 0.01 u^2); 60-step episodes (timeout);
/// |x| > 4 ends the episode as a failure.
struct PointMass {
    x: Vec<f32>,
    v: Vec<f32>,
    t: Vec<u32>,
    seed: u64,
}

impl PointMass {
    fn new(n: usize) -> PointMass {
        PointMass {
            x: vec![0.0; n],
            v: vec![0.0; n],
            t: vec![0; n],
            seed: 1,
        }
    }
    fn rand(&mut self) -> f32 {
        // xorshift, deterministic
        self.seed ^= self.seed << 13;
        self.seed ^= self.seed >> 7;
        self.seed ^= self.seed << 17;
        (self.seed % 10_000) as f32 / 10_000.0
    }
    fn reset(&mut self, i: usize) {
        self.x[i] = 4.0 * self.rand() - 2.0;
        self.v[i] = 0.0;
        self.t[i] = 0;
    }
}

impl VecEnv for PointMass {
    fn num_envs(&self) -> usize {
        self.x.len()
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn critic_obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn reset_all(&mut self) {
        for i in 0..self.num_envs() {
            self.reset(i);
        }
    }
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        for i in 0..self.num_envs() {
            obs[2 * i] = self.x[i];
            obs[2 * i + 1] = self.v[i];
        }
        critic_obs.copy_from_slice(obs);
    }
    fn step(&mut self, actions: &[f32]) -> StepOutput {
        let n = self.num_envs();
        let mut out = StepOutput {
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
        };
        for i in 0..n {
            let u = actions[i].clamp(-5.0, 5.0);
            self.v[i] += 0.05 * u;
            self.x[i] += 0.05 * self.v[i];
            self.t[i] += 1;
            out.rewards[i] = -(self.x[i].powi(2) + 0.1 * self.v[i].powi(2) + 0.01 * u * u);
            let fail = self.x[i].abs() > 4.0;
            let timeout = self.t[i] >= 60;
            if fail || timeout {
                out.dones[i] = true;
                out.timeouts[i] = timeout && !fail;
                self.reset(i);
            }
        }
        out
    }
}

#[test]
fn the_runner_improves_the_return_on_a_point_mass() {
    tch::manual_seed(1);
    let mut env = PointMass::new(128);
    let net = ActorCriticConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let mut ppo = Ppo::new(2, 2, 1, &net, PpoConfig::default());
    let mut runner = Runner::new(&mut env, 24);
    let first = runner.iterate(&mut env, &mut ppo);
    let mut last = first;
    for _ in 0..60 {
        last = runner.iterate(&mut env, &mut ppo);
    }
    println!(
        "mean reward {:.3} -> {:.3}; collect {:.0} samples/s, learn {:.0} samples/s, lr {:.2e}",
        first.mean_reward,
        last.mean_reward,
        last.collect_sps,
        last.learn_sps,
        last.update.learning_rate
    );
    assert_eq!(last.samples, 61 * 128 * 24);
    assert!(
        last.mean_reward > 0.5 * first.mean_reward,
        "{} vs {}",
        last.mean_reward,
        first.mean_reward
    );
    assert!(last.update.kl.is_finite() && last.update.value.is_finite());
}
