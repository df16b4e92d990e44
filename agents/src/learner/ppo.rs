//! PPO (clipped surrogate, clipped value loss, entropy bonus, adaptive learning rate on a KL
//! target, gradient-norm clipping), following the authors' RSL-RL settings by default.
use crate::adam::Adam;
use crate::model::{ActorCritic, ActorCriticConfig};
use crate::storage::RolloutStorage;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Kind, Tensor};

/// PPO settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Surrogate and value clip range.
    pub clip: f64,
    /// Clip the value loss around the rollout's values.
    pub clip_value: bool,
    /// Value loss coefficient.
    pub value_coef: f64,
    /// Entropy bonus coefficient.
    pub entropy_coef: f64,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Minibatches per pass.
    pub minibatches: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub lambda: f64,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Adapt the learning rate to keep the KL near `desired_kl`.
    pub adaptive_lr: bool,
    /// KL target.
    pub desired_kl: f64,
    /// Gradient norm clip.
    pub max_grad_norm: f64,
    /// Weight of the symmetry (mirror) loss `||mu(M_o o) - M_a mu(o)||^2` with the robot's
    /// left-right mirror (0 = off; needs [`Ppo::set_symmetry`]).
    #[serde(default)]
    pub symmetry_coef: f64,
    /// Symmetry data augmentation: every minibatch's policy loss also sees each sample
    /// mirrored, (M_o o, M_a a), with the sample's advantage and old log-probability (the
    /// mirror of an on-policy sample is on-policy for a symmetric policy). The critic
    /// trains on the samples as collected. Needs [`Ppo::set_symmetry`].
    #[serde(default)]
    pub symmetry_augmentation: bool,
    /// Bounds `[min, max]` on the action noise's standard deviation, applied to the
    /// learned `log_std` after every optimizer step and when networks are loaded:
    /// `sigma_j <- clamp(sigma_j, min, max)`. None (the authors' setting) leaves it free.
    /// With 6 k samples per iteration (the authors collect 98 k) the entropy bonus's
    /// constant gradient outweighs the surrogate's noisy one on `log_std`, and the noise
    /// grows all run long (measured: sigma 1.0 -> 1.8 over 4000 walking iterations); a
    /// bound keeps the training policy near the policy that is deployed (its mean).
    #[serde(default)]
    pub std_bounds: Option<[f64; 2]>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            clip: 0.2,
            clip_value: true,
            value_coef: 1.0,
            entropy_coef: 0.008,
            epochs: 5,
            minibatches: 4,
            gamma: 0.99,
            lambda: 0.95,
            learning_rate: 1e-3,
            adaptive_lr: true,
            desired_kl: 0.01,
            symmetry_coef: 0.0,
            symmetry_augmentation: false,
            max_grad_norm: 1.0,
            std_bounds: None,
        }
    }
}

/// Losses and statistics of one update (means over minibatches).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss.
    pub surrogate: f64,
    /// Value loss.
    pub value: f64,
    /// Policy entropy.
    pub entropy: f64,
    /// KL(old || new) estimate.
    pub kl: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Share of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// Symmetry loss (0 when off).
    pub symmetry: f64,
}

/// The learner: networks, optimizer and the adaptive learning rate.
pub struct Ppo {
    /// Settings.
    pub config: PpoConfig,
    /// Parameters.
    pub vs: nn::VarStore,
    /// Networks.
    pub model: ActorCritic,
    /// Adam (its state is part of a checkpoint).
    pub optimizer: Adam,
    /// Current learning rate.
    pub learning_rate: f64,
    /// Observation and action mirrors as (index, sign) tensors, for the symmetry loss.
    symmetry: Option<[Tensor; 4]>,
    /// Where the networks, the optimizer state and the update's tensors live.
    pub device: tch::Device,
}

impl Ppo {
    /// A new learner on the CPU, its networks initialized from seed 0.
    pub fn new(
        obs: i64,
        critic_obs: i64,
        act: i64,
        net: &ActorCriticConfig,
        config: PpoConfig,
    ) -> Ppo {
        Ppo::seeded(obs, critic_obs, act, net, config, 0)
    }

    /// A new learner on the CPU, its networks initialized from `seed`.
    pub fn seeded(
        obs: i64,
        critic_obs: i64,
        act: i64,
        net: &ActorCriticConfig,
        config: PpoConfig,
        seed: u64,
    ) -> Ppo {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let model = ActorCritic::new(&vs.root(), obs, critic_obs, act, net, seed);
        let optimizer = Adam::new(&vs);
        Ppo {
            symmetry: None,
            device: tch::Device::Cpu,
            learning_rate: config.learning_rate,
            config,
            vs,
            model,
            optimizer,
        }
    }

    /// Moves the networks, the optimizer's moments and the mirrors to `device` (they are
    /// created on the CPU with the same initialization whatever the device).
    pub fn to_device(&mut self, device: tch::Device) {
        if device == self.device {
            return;
        }
        self.vs.set_device(device);
        self.optimizer.to_device(device);
        if let Some(sym) = self.symmetry.as_mut() {
            for t in sym.iter_mut() {
                *t = t.to_device(device);
            }
        }
        self.device = device;
    }

    /// Sets the mirrors the symmetry loss uses: `out[i] = sign[i] * x[perm[i]]` for the
    /// actor observation and for the action.
    pub fn set_symmetry(
        &mut self,
        obs_perm: &[usize],
        obs_sign: &[f32],
        act_perm: &[usize],
        act_sign: &[f32],
    ) {
        let idx =
            |p: &[usize]| Tensor::from_slice(&p.iter().map(|&i| i as i64).collect::<Vec<_>>());
        let d = self.device;
        self.symmetry = Some([
            idx(obs_perm).to_device(d),
            Tensor::from_slice(obs_sign).to_device(d),
            idx(act_perm).to_device(d),
            Tensor::from_slice(act_sign).to_device(d),
        ]);
    }

    /// Clamps the action noise's standard deviation into [`PpoConfig::std_bounds`] (no-op
    /// when unbounded). Call after loading networks; [`Ppo::update`] calls it after every
    /// optimizer step.
    pub fn bound_std(&mut self) {
        if let Some([lo, hi]) = self.config.std_bounds {
            tch::no_grad(|| {
                let _ = self.model.log_std.clamp_(lo.ln(), hi.ln());
            });
        }
    }

    /// One PPO update on a filled rollout whose returns are computed; the minibatch
    /// permutations come from `rng`.
    pub fn update(&mut self, s: &RolloutStorage, rng: &mut impl rand::Rng) -> UpdateStats {
        let c = self.config.clone();
        let batch = s.rewards.numel() as i64;
        let flat = |t: &Tensor| {
            let size = t.size();
            let rest: Vec<i64> = size[2..].to_vec();
            let mut shape = vec![batch];
            shape.extend(rest);
            t.reshape(shape.as_slice())
        };
        let (obs, cobs, act) = (flat(&s.obs), flat(&s.critic_obs), flat(&s.actions));
        let (old_logp, old_mu, old_v) = (flat(&s.log_probs), flat(&s.means), flat(&s.values));
        let ret = flat(&s.returns);
        let adv = flat(&s.advantages);
        let adv = (&adv - adv.mean(Kind::Float)) / (adv.std(true) + 1e-8);
        let old_log_std = self.model.log_std.detach().copy();
        let mb = (batch / c.minibatches.max(1) as i64).max(1);
        let mut st = UpdateStats::default();
        let mut count = 0.0;
        for _ in 0..c.epochs {
            let mut order: Vec<i64> = (0..batch).collect();
            order.shuffle(rng);
            let perm = Tensor::from_slice(&order).to_device(self.device);
            for m in 0..c.minibatches as i64 {
                let idx = perm.narrow(0, m * mb, mb.min(batch - m * mb));
                let (o, co, a) = (
                    obs.index_select(0, &idx),
                    cobs.index_select(0, &idx),
                    act.index_select(0, &idx),
                );
                let (lp_old, mu_old, v_old) = (
                    old_logp.index_select(0, &idx),
                    old_mu.index_select(0, &idx),
                    old_v.index_select(0, &idx),
                );
                let (r, ad) = (ret.index_select(0, &idx), adv.index_select(0, &idx));
                let rows = o.size()[0];
                let (o_pi, a_pi, lp_pi, ad_pi) = match (c.symmetry_augmentation, &self.symmetry) {
                    (true, Some([op, os, ap, asg])) => (
                        Tensor::cat(&[&o, &(o.index_select(1, op) * os)], 0),
                        Tensor::cat(&[&a, &(a.index_select(1, ap) * asg)], 0),
                        Tensor::cat(&[&lp_old, &lp_old], 0),
                        Tensor::cat(&[&ad, &ad], 0),
                    ),
                    _ => (
                        o.shallow_clone(),
                        a.shallow_clone(),
                        lp_old.shallow_clone(),
                        ad.shallow_clone(),
                    ),
                };
                let (logp, entropy, mu_all) = self.model.evaluate(&o_pi, &a_pi);
                // The samples as collected (the first `rows`), for the KL and the mirror loss.
                let mu = mu_all.narrow(0, 0, rows);
                let value = self.model.value(&co);
                // KL between the old and new diagonal Gaussians, for the learning rate.
                let kl = tch::no_grad(|| {
                    let ls = self.model.log_std.detach();
                    let (s_old, s_new) = (old_log_std.exp(), ls.exp());
                    ((&ls - &old_log_std)
                        + (s_old.pow_tensor_scalar(2)
                            + (&mu_old - mu.detach()).pow_tensor_scalar(2))
                            / (s_new.pow_tensor_scalar(2) * 2.0)
                        - 0.5)
                        .sum_dim_intlist(-1, false, Kind::Float)
                        .mean(Kind::Float)
                        .double_value(&[])
                });
                if c.adaptive_lr {
                    if kl > 2.0 * c.desired_kl {
                        self.learning_rate = (self.learning_rate / 1.5).max(1e-5);
                    } else if kl < c.desired_kl / 2.0 && kl > 0.0 {
                        self.learning_rate = (self.learning_rate * 1.5).min(1e-2);
                    }
                }
                let ratio = (&logp - &lp_pi).exp();
                let s1 = &ratio * &ad_pi;
                let s2 = ratio.clamp(1.0 - c.clip, 1.0 + c.clip) * &ad_pi;
                let surrogate = -s1.minimum(&s2).mean(Kind::Float);
                let value_loss = if c.clip_value {
                    let clipped = &v_old + (&value - &v_old).clamp(-c.clip, c.clip);
                    (&value - &r)
                        .pow_tensor_scalar(2)
                        .maximum(&(clipped - &r).pow_tensor_scalar(2))
                        .mean(Kind::Float)
                } else {
                    (&value - &r).pow_tensor_scalar(2).mean(Kind::Float)
                };
                let mut loss = &surrogate + &value_loss * c.value_coef - &entropy * c.entropy_coef;
                if let (true, Some([op, os, ap, asg])) = (c.symmetry_coef > 0.0, &self.symmetry) {
                    let mirrored = self.model.mean(&(o.index_select(1, op) * os));
                    let target = (mu.index_select(1, ap) * asg).detach();
                    let sym = (mirrored - target).pow_tensor_scalar(2).mean(Kind::Float);
                    st.symmetry += sym.double_value(&[]);
                    loss += sym * c.symmetry_coef;
                }
                self.optimizer
                    .backward_step(&loss, self.learning_rate, c.max_grad_norm);
                self.bound_std();
                let clipped = tch::no_grad(|| {
                    (&ratio - 1.0)
                        .abs()
                        .gt(c.clip)
                        .to_kind(Kind::Float)
                        .mean(Kind::Float)
                        .double_value(&[])
                });
                st.surrogate += surrogate.double_value(&[]);
                st.value += value_loss.double_value(&[]);
                st.entropy += entropy.double_value(&[]);
                st.kl += kl;
                st.clip_fraction += clipped;
                count += 1.0;
            }
        }
        st.surrogate /= count;
        st.value /= count;
        st.entropy /= count;
        st.kl /= count;
        st.clip_fraction /= count;
        st.symmetry /= count;
        st.learning_rate = self.learning_rate;
        st
    }
}
