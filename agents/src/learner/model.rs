//! The asymmetric actor-critic: an actor MLP on the actor observation with a
//! state-independent log standard deviation, and a critic MLP on the privileged
//! observation. ELU activations (authors: hidden sizes [512, 256, 128]).
use crate::normalizer::Normalizer;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// Network sizes and the initial exploration noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorCriticConfig {
    /// Actor hidden layer sizes.
    pub actor_hidden: Vec<i64>,
    /// Critic hidden layer sizes.
    pub critic_hidden: Vec<i64>,
    /// Initial action standard deviation.
    pub init_std: f64,
    /// Scale of the actor's output-layer initial weights and biases relative to the
    /// default (1.0 = PyTorch's `nn.Linear` default, as the authors' rsl_rl has it; a small
    /// value starts the policy at the default pose).
    #[serde(default = "one")]
    pub actor_output_scale: f64,
    /// Normalize the actor's and the critic's inputs by the running mean and standard
    /// deviation of the rollouts' observations ([`crate::normalizer`], updated after each
    /// iteration's update). Off (the authors' setting) unless set.
    #[serde(default)]
    pub normalize_observations: bool,
}

fn one() -> f64 {
    1.0
}

impl Default for ActorCriticConfig {
    fn default() -> Self {
        ActorCriticConfig {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_std: 1.0,
            actor_output_scale: 1.0,
            normalize_observations: false,
        }
    }
}

/// PyTorch's `nn.Linear` default initialization, w, b ~ U(-k, k) with k = gain / sqrt(fan_in)
/// (gain 1 is PyTorch's; tch's own default draws the weights from U(+-sqrt(6 / fan_in)),
/// 2.45 times wider per layer, which made the initial actor's output and its sensitivity to
/// every Adam step so large that the KL-adaptive learning rate sat at its 1e-5 floor).
/// The values come from `rng`, not torch's process-wide generator, so a network is a
/// function of its seed alone whatever else runs in the process.
fn linear(p: nn::Path, input: i64, output: i64, gain: f64, rng: &mut Pcg64Mcg) -> nn::Linear {
    let k = gain / (input as f64).sqrt();
    let zero = nn::Init::Const(0.0);
    let layer = nn::linear(
        p,
        input,
        output,
        nn::LinearConfig {
            ws_init: zero,
            bs_init: Some(zero),
            bias: true,
        },
    );
    let mut draw = |n: i64| -> Vec<f32> {
        (0..n)
            .map(|_| rng.random_range(-k..=k) as f32)
            .collect::<Vec<_>>()
    };
    let w = Tensor::from_slice(&draw(input * output)).view([output, input]);
    let b = Tensor::from_slice(&draw(output));
    tch::no_grad(|| {
        let mut ws = layer.ws.shallow_clone();
        ws.copy_(&w);
        if let Some(bs) = &layer.bs {
            bs.shallow_clone().copy_(&b);
        }
    });
    layer
}

/// An ELU MLP; `output_gain` scales the last layer's initialization.
fn mlp(
    p: nn::Path,
    input: i64,
    hidden: &[i64],
    output: i64,
    output_gain: f64,
    rng: &mut Pcg64Mcg,
) -> nn::Sequential {
    let mut seq = nn::seq();
    let mut last = input;
    for (i, &h) in hidden.iter().enumerate() {
        seq = seq
            .add(linear(&p / format!("l{i}"), last, h, 1.0, rng))
            .add_fn(|x| x.elu());
        last = h;
    }
    seq.add(linear(&p / "out", last, output, output_gain, rng))
}

/// The networks (their parameters live in the caller's `VarStore`).
#[derive(Debug)]
pub struct ActorCritic {
    /// Actor: observation -> action mean.
    pub actor: nn::Sequential,
    /// Critic: privileged observation -> value.
    pub critic: nn::Sequential,
    /// log sigma per action dimension.
    pub log_std: Tensor,
    /// Sizes.
    pub obs_dim: i64,
    /// Privileged observation size.
    pub critic_obs_dim: i64,
    /// Action size.
    pub act_dim: i64,
    /// The actor's input statistics (with `normalize_observations`).
    pub actor_norm: Option<Normalizer>,
    /// The critic's input statistics (with `normalize_observations`).
    pub critic_norm: Option<Normalizer>,
}

impl ActorCritic {
    /// Builds the networks under `p`, initialized from `seed`.
    pub fn new(
        p: &nn::Path,
        obs_dim: i64,
        critic_obs_dim: i64,
        act_dim: i64,
        cfg: &ActorCriticConfig,
        seed: u64,
    ) -> ActorCritic {
        let rng = &mut Pcg64Mcg::seed_from_u64(seed);
        let actor = mlp(
            p / "actor",
            obs_dim,
            &cfg.actor_hidden,
            act_dim,
            cfg.actor_output_scale,
            rng,
        );
        let critic = mlp(
            p / "critic",
            critic_obs_dim,
            &cfg.critic_hidden,
            1,
            1.0,
            rng,
        );
        let log_std = p.var("log_std", &[act_dim], nn::Init::Const(cfg.init_std.ln()));
        let (actor_norm, critic_norm) = if cfg.normalize_observations {
            (
                Some(Normalizer::new(&(p / "actor_norm"), obs_dim)),
                Some(Normalizer::new(&(p / "critic_norm"), critic_obs_dim)),
            )
        } else {
            (None, None)
        };
        ActorCritic {
            actor_norm,
            critic_norm,
            actor,
            critic,
            log_std,
            obs_dim,
            critic_obs_dim,
            act_dim,
        }
    }

    /// Action mean for a batch of (raw) observations.
    pub fn mean(&self, obs: &Tensor) -> Tensor {
        match &self.actor_norm {
            Some(n) => self.actor.forward(&n.apply(obs)),
            None => self.actor.forward(obs),
        }
    }

    /// State values for a batch of (raw) privileged observations, shape `[batch]`.
    pub fn value(&self, critic_obs: &Tensor) -> Tensor {
        let v = match &self.critic_norm {
            Some(n) => self.critic.forward(&n.apply(critic_obs)),
            None => self.critic.forward(critic_obs),
        };
        v.squeeze_dim(-1)
    }

    /// Merges a rollout's observations into the input statistics (nothing without
    /// `normalize_observations`).
    pub fn update_normalizers(&mut self, obs: &Tensor, critic_obs: &Tensor) {
        if let Some(n) = self.actor_norm.as_mut() {
            n.update(obs);
        }
        if let Some(n) = self.critic_norm.as_mut() {
            n.update(critic_obs);
        }
    }

    /// Samples actions a = mu + sigma * noise, with `noise` standard normal and shaped like
    /// the actions: returns (action, log-probability, mean).
    pub fn act(&self, obs: &Tensor, noise: &Tensor) -> (Tensor, Tensor, Tensor) {
        let mean = self.mean(obs);
        let std = self.log_std.exp().expand_as(&mean);
        let action = &mean + &std * noise;
        let logp = gaussian_log_prob(&action, &mean, &self.log_std);
        (action, logp, mean)
    }

    /// Log-probability of `action` and the entropy, under the current policy.
    pub fn evaluate(&self, obs: &Tensor, action: &Tensor) -> (Tensor, Tensor, Tensor) {
        let mean = self.mean(obs);
        let logp = gaussian_log_prob(action, &mean, &self.log_std);
        // Entropy of a diagonal Gaussian: sum(log sigma) + d/2 (1 + log 2 pi).
        let d = self.act_dim as f64;
        let entropy =
            self.log_std.sum(Kind::Float) + 0.5 * d * (1.0 + (2.0 * std::f64::consts::PI).ln());
        (logp, entropy, mean)
    }
}

/// log N(a; mu, diag(sigma^2)) summed over the last dimension.
pub fn gaussian_log_prob(action: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let var = (log_std * 2.0).exp();
    let d = action.size().last().copied().unwrap_or(1) as f64;
    let sq = (action - mean).pow_tensor_scalar(2) / var;
    (sq.sum_dim_intlist(-1, false, Kind::Float) * -0.5)
        - log_std.sum(Kind::Float)
        - 0.5 * d * (2.0 * std::f64::consts::PI).ln()
}

/// Loads the networks saved at `path` into `vs`, where the actor's input layer
/// (`actor.l0.weight`, `[hidden, obs]`) may be wider than the saved one: the saved
/// columns fill the first ones and the new columns start at zero, so the widened actor
/// computes exactly what the saved one did (an actor given an observation history, the
/// task's `actor_history`, starts as the policy it fine-tunes, the new inputs weighted 0).
/// Every other variable must match in shape. Returns the number of new input columns (0:
/// a plain load).
pub fn load_widening_actor_input(
    vs: &mut nn::VarStore,
    path: &std::path::Path,
) -> Result<i64, String> {
    let saved: std::collections::HashMap<String, Tensor> = Tensor::load_multi(path)
        .map_err(|e| e.to_string())?
        .into_iter()
        .collect();
    let mut widened = 0;
    let mut vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    let missing: Vec<String> = names
        .iter()
        .filter(|n| !saved.contains_key(n.as_str()))
        .map(|n| n.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(format!("no saved tensor for {}", missing.join(", ")));
    }
    tch::no_grad(|| -> Result<(), String> {
        for (name, var) in vars.iter_mut() {
            let from = &saved[name];
            let (want, have) = (var.size(), from.size());
            if want == have {
                var.copy_(from);
            } else if name == "actor.l0.weight"
                && want.len() == 2
                && have.len() == 2
                && want[0] == have[0]
                && want[1] > have[1]
            {
                let _ = var.zero_();
                var.narrow(1, 0, have[1]).copy_(from);
                widened = want[1] - have[1];
            } else {
                return Err(format!(
                    "{name}: saved shape {have:?}, this network's {want:?}"
                ));
            }
        }
        Ok(())
    })?;
    Ok(widened)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every layer draws from PyTorch's U(+-1 / sqrt(fan_in)) (the last actor layer scaled),
    /// so a unit-normal observation gives a small initial action.
    #[test]
    fn initialization_matches_pytorch_bounds_and_scales_the_actor_output() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = ActorCriticConfig {
            actor_output_scale: 0.01,
            ..Default::default()
        };
        let ac = ActorCritic::new(&vs.root(), 74, 300, 21, &cfg, 5);
        for (name, t) in vs.variables() {
            if name.ends_with("log_std") {
                continue;
            }
            let fan_in = if name.contains("actor.l0") {
                74.0
            } else if name.contains("critic.l0") {
                300.0
            } else if name.contains(".l1") {
                512.0
            } else if name.contains(".l2") {
                256.0
            } else {
                128.0
            };
            let gain = if name.starts_with("actor.out") {
                0.01
            } else {
                1.0
            };
            let bound = gain / f64::sqrt(fan_in);
            let max = t.abs().max().double_value(&[]);
            assert!(max <= bound * (1.0 + 1e-6), "{name}: |w| {max} > {bound}");
            if t.numel() >= 20 {
                assert!(max > 0.5 * bound, "{name}: |w| {max} far inside {bound}");
            }
        }
        let obs = Tensor::randn([64, 74], (Kind::Float, tch::Device::Cpu));
        let mu = tch::no_grad(|| ac.mean(&obs)).abs().max().double_value(&[]);
        assert!(mu < 0.05, "initial action {mu}");
    }

    /// A widened actor computes what the saved one did on the saved inputs (to float
    /// rounding), whatever the new inputs hold; any other change of shape is refused.
    #[test]
    fn a_widened_actor_input_starts_as_the_saved_actor() {
        let dir = std::env::temp_dir().join(format!("chase-widen-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.ot");
        let cfg = ActorCriticConfig {
            actor_hidden: vec![32, 16],
            critic_hidden: vec![32, 16],
            ..Default::default()
        };
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let small = ActorCritic::new(&vs.root(), 10, 12, 3, &cfg, 1);
        vs.save(&path).unwrap();
        let mut wide_vs = nn::VarStore::new(tch::Device::Cpu);
        let wide = ActorCritic::new(&wide_vs.root(), 30, 12, 3, &cfg, 2);
        assert_eq!(load_widening_actor_input(&mut wide_vs, &path).unwrap(), 20);
        let x = Tensor::randn([5, 10], (Kind::Float, tch::Device::Cpu));
        let past = Tensor::randn([5, 20], (Kind::Float, tch::Device::Cpu));
        let stacked = Tensor::cat(&[&x, &past], 1);
        // (The wider product sums in another order: equal to float rounding.)
        let diff = tch::no_grad(|| (small.mean(&x) - wide.mean(&stacked)).abs().max());
        assert!(diff.double_value(&[]) < 1e-6, "{diff}");
        let c = Tensor::randn([5, 12], (Kind::Float, tch::Device::Cpu));
        let dv = tch::no_grad(|| (small.value(&c) - wide.value(&c)).abs().max());
        assert_eq!(dv.double_value(&[]), 0.0);
        // Another critic input is not a widening.
        let mut other_vs = nn::VarStore::new(tch::Device::Cpu);
        let _other = ActorCritic::new(&other_vs.root(), 30, 13, 3, &cfg, 2);
        let e = load_widening_actor_input(&mut other_vs, &path).unwrap_err();
        assert!(e.contains("critic.l0.weight"), "{e}");
        // The same shapes load as they are.
        let mut same_vs = nn::VarStore::new(tch::Device::Cpu);
        let _same = ActorCritic::new(&same_vs.root(), 10, 12, 3, &cfg, 3);
        assert_eq!(load_widening_actor_input(&mut same_vs, &path).unwrap(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
