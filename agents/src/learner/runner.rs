//! The on-policy training loop: collect a rollout with batched inference, compute GAE,
//! update, log. Works with any `VecEnv`.
use crate::ppo::{Ppo, UpdateStats};
use crate::storage::RolloutStorage;
use chase_env::vec_env::VecEnv;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use std::time::Instant;
use tch::{Kind, Tensor};

/// Statistics of one iteration.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct IterationStats {
    /// Iteration index (from 0).
    pub iteration: usize,
    /// Samples collected so far.
    pub samples: u64,
    /// Mean reward per step in this rollout.
    pub mean_reward: f64,
    /// Mean return of the episodes that ended in this rollout (NaN if none).
    pub mean_episode_return: f64,
    /// Mean length (steps) of the episodes that ended in this rollout (NaN if none).
    pub mean_episode_length: f64,
    /// Collection samples per second.
    pub collect_sps: f64,
    /// Learning samples per second.
    pub learn_sps: f64,
    /// The update's losses.
    pub update: UpdateStats,
}

/// Where collection's wall time went, summed over iterations (seconds; `chase bench
/// train` reports it per sample).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct CollectionTimes {
    /// The actor's forward pass and the action draw (inference threads).
    pub inference_s: f64,
    /// `VecEnv::step`: the physics and the task's rewards, terminations and resets.
    pub env_step_s: f64,
    /// `VecEnv::observe`.
    pub observe_s: f64,
    /// The rollout storage, episode bookkeeping and tensor copies.
    pub storage_s: f64,
    /// The critic's values of the whole rollout and GAE, after the last step.
    pub returns_s: f64,
}

impl std::ops::AddAssign for CollectionTimes {
    fn add_assign(&mut self, o: CollectionTimes) {
        self.inference_s += o.inference_s;
        self.env_step_s += o.env_step_s;
        self.observe_s += o.observe_s;
        self.storage_s += o.storage_s;
        self.returns_s += o.returns_s;
    }
}

/// Trains `ppo` on `env` with `steps` per environment per iteration.
pub struct Runner {
    /// Steps per environment per iteration.
    pub steps: usize,
    storage: RolloutStorage,
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    /// Return so far of each environment's current episode.
    pub episode_return: Vec<f64>,
    /// Steps so far of each environment's current episode.
    pub episode_length: Vec<u64>,
    /// Iterations done.
    pub iteration: usize,
    /// Samples collected.
    pub samples: u64,
    /// libtorch threads for inference during collection (1: with more, libgomp's workers
    /// spin between forward calls on the cores the environments step on; `chase bench
    /// train` measures both). Learning uses the threads set before `iterate`.
    pub inference_threads: usize,
    /// Seed of the per-iteration random streams (action noise, minibatch order): iteration
    /// k draws from `Pcg64Mcg(seed, k)` alone, so a resumed run draws what it would have.
    pub seed: u64,
    /// Collection's wall time by part, summed over the iterations since it was last reset.
    pub times: CollectionTimes,
}

/// The random stream of iteration `iteration` under `seed`.
pub fn iteration_rng(seed: u64, iteration: usize) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed ^ (iteration as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// `n` standard normal draws (Box-Muller).
pub fn standard_normals(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        out.push((r * c) as f32);
        out.push((r * s) as f32);
    }
    out.truncate(n);
    out
}

fn tensor(data: &[f32], rows: usize, cols: usize) -> Tensor {
    Tensor::from_slice(data).view([rows as i64, cols as i64])
}

impl Runner {
    /// A runner for `env` whose learner is on the CPU.
    pub fn new(env: &mut dyn VecEnv, steps: usize) -> Runner {
        Runner::with_device(env, steps, tch::Device::Cpu)
    }

    /// A runner for `env` whose learner (and so the rollout storage) is on `device`: each
    /// step's observations go there for inference and the actions come back.
    pub fn with_device(env: &mut dyn VecEnv, steps: usize, device: tch::Device) -> Runner {
        let n = env.num_envs();
        env.reset_all();
        Runner {
            steps,
            storage: RolloutStorage::on(
                steps as i64,
                n as i64,
                env.obs_dim() as i64,
                env.critic_obs_dim() as i64,
                env.act_dim() as i64,
                device,
            ),
            obs: vec![0.0; n * env.obs_dim()],
            critic_obs: vec![0.0; n * env.critic_obs_dim()],
            episode_return: vec![0.0; n],
            episode_length: vec![0; n],
            iteration: 0,
            samples: 0,
            seed: 0,
            inference_threads: 1,
            times: CollectionTimes::default(),
        }
    }

    /// One iteration: rollout, returns, update.
    pub fn iterate(&mut self, env: &mut dyn VecEnv, ppo: &mut Ppo) -> IterationStats {
        let n = env.num_envs();
        let (od, cd, ad) = (env.obs_dim(), env.critic_obs_dim(), env.act_dim());
        let t0 = Instant::now();
        // Inference runs on one libtorch thread during collection: with more, libgomp's
        // workers spin after every forward call on the cores the environments' rayon
        // threads are stepping on.
        let torch_threads = tch::get_num_threads();
        tch::set_num_threads(self.inference_threads.max(1) as i32);
        self.storage.clear();
        let (mut reward_sum, mut ended_return, mut ended_len, mut ended) = (0.0, 0.0, 0.0, 0usize);
        let mut actions = vec![0.0f32; n * ad];
        let mut rng = iteration_rng(self.seed, self.iteration);
        let dev = ppo.device;
        let no_values = Tensor::zeros([n as i64], (Kind::Float, dev));
        assert_eq!(
            self.storage.rewards.device(),
            dev,
            "the runner's storage and the learner are on different devices"
        );
        let mut lap = Instant::now();
        let mut clock = |slot: &mut f64| {
            let now = Instant::now();
            *slot += (now - lap).as_secs_f64();
            lap = now;
        };
        for _ in 0..self.steps {
            env.observe(&mut self.obs, &mut self.critic_obs);
            clock(&mut self.times.observe_s);
            let (o, co) = (
                tensor(&self.obs, n, od).to_device(dev),
                tensor(&self.critic_obs, n, cd).to_device(dev),
            );
            let noise = tensor(&standard_normals(&mut rng, n * ad), n, ad).to_device(dev);
            let (a, lp, mu) = tch::no_grad(|| ppo.model.act(&o, &noise));
            a.to_kind(Kind::Float)
                .to_device(tch::Device::Cpu)
                .copy_data(&mut actions, n * ad);
            clock(&mut self.times.inference_s);
            let out = env.step(&actions);
            clock(&mut self.times.env_step_s);
            let r = Tensor::from_slice(&out.rewards).to_device(dev);
            let d = Tensor::from_slice(
                &out.dones
                    .iter()
                    .map(|&b| b as u8 as f32)
                    .collect::<Vec<_>>(),
            )
            .to_device(dev);
            let to = Tensor::from_slice(
                &out.timeouts
                    .iter()
                    .map(|&b| b as u8 as f32)
                    .collect::<Vec<_>>(),
            )
            .to_device(dev);
            // The values come after the rollout, in one batch (`values_from`).
            self.storage
                .push(&o, &co, &a, &lp, &mu, &no_values, &r, &d, &to);
            for i in 0..n {
                reward_sum += out.rewards[i] as f64;
                self.episode_return[i] += out.rewards[i] as f64;
                self.episode_length[i] += 1;
                if out.dones[i] {
                    ended += 1;
                    ended_return += self.episode_return[i];
                    ended_len += self.episode_length[i] as f64;
                    self.episode_return[i] = 0.0;
                    self.episode_length[i] = 0;
                }
            }
            clock(&mut self.times.storage_s);
        }
        // The critic's values of the whole rollout in one batch, on every thread.
        tch::set_num_threads(torch_threads);
        self.storage.values_from(|co| ppo.model.value(co));
        env.observe(&mut self.obs, &mut self.critic_obs);
        let last_v = tch::no_grad(|| {
            ppo.model
                .value(&tensor(&self.critic_obs, n, cd).to_device(dev))
        });
        self.storage
            .compute_returns(&last_v, ppo.config.gamma, ppo.config.lambda);
        clock(&mut self.times.returns_s);
        let collect = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let update = ppo.update(&self.storage, &mut rng);
        // The input statistics move after the update, so that collection and update of
        // one iteration see the same normalization (the probability ratios are exact).
        ppo.model
            .update_normalizers(&self.storage.obs, &self.storage.critic_obs);
        let learn = t1.elapsed().as_secs_f64();
        let batch = (n * self.steps) as f64;
        self.samples += batch as u64;
        let stats = IterationStats {
            iteration: self.iteration,
            samples: self.samples,
            mean_reward: reward_sum / batch,
            mean_episode_return: if ended > 0 {
                ended_return / ended as f64
            } else {
                f64::NAN
            },
            mean_episode_length: if ended > 0 {
                ended_len / ended as f64
            } else {
                f64::NAN
            },
            collect_sps: batch / collect.max(1e-12),
            learn_sps: batch / learn.max(1e-12),
            update,
        };
        self.iteration += 1;
        stats
    }
}
