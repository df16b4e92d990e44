//! Rollout storage and generalized advantage estimation.
use tch::{Kind, Tensor};

/// One iteration's rollout: `steps` x `envs` transitions.
#[derive(Debug)]
pub struct RolloutStorage {
    /// Actor observations, shape `[T, N, obs]`.
    pub obs: Tensor,
    /// Privileged observations, shape `[T, N, critic_obs]`.
    pub critic_obs: Tensor,
    /// Actions, shape `[T, N, act]`.
    pub actions: Tensor,
    /// Log-probabilities of the actions, shape `[T, N]`.
    pub log_probs: Tensor,
    /// Action means [T, N, act] (for the KL estimate).
    pub means: Tensor,
    /// Rewards, shape `[T, N]`.
    pub rewards: Tensor,
    /// Episode ended after this step (failure or timeout), shape `[T, N]`.
    pub dones: Tensor,
    /// Episode ended by the time limit [T, N] (bootstrapped, not a failure).
    pub timeouts: Tensor,
    /// Values of the critic, shape `[T, N]`.
    pub values: Tensor,
    /// Returns after `compute_returns`, shape `[T, N]`.
    pub returns: Tensor,
    /// Advantages after `compute_returns`, shape `[T, N]`.
    pub advantages: Tensor,
    step: i64,
}

impl RolloutStorage {
    /// Empty storage on the CPU.
    pub fn new(steps: i64, envs: i64, obs: i64, critic_obs: i64, act: i64) -> RolloutStorage {
        RolloutStorage::on(steps, envs, obs, critic_obs, act, tch::Device::Cpu)
    }

    /// Empty storage on `device`.
    pub fn on(
        steps: i64,
        envs: i64,
        obs: i64,
        critic_obs: i64,
        act: i64,
        device: tch::Device,
    ) -> RolloutStorage {
        let z = |s: &[i64]| Tensor::zeros(s, (Kind::Float, device));
        RolloutStorage {
            obs: z(&[steps, envs, obs]),
            critic_obs: z(&[steps, envs, critic_obs]),
            actions: z(&[steps, envs, act]),
            log_probs: z(&[steps, envs]),
            means: z(&[steps, envs, act]),
            rewards: z(&[steps, envs]),
            dones: z(&[steps, envs]),
            timeouts: z(&[steps, envs]),
            values: z(&[steps, envs]),
            returns: z(&[steps, envs]),
            advantages: z(&[steps, envs]),
            step: 0,
        }
    }

    /// Steps per rollout.
    pub fn steps(&self) -> i64 {
        self.rewards.size()[0]
    }

    /// Number of steps stored so far.
    pub fn len(&self) -> i64 {
        self.step
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.step == 0
    }

    /// Stores one step for all environments. `values` are the critic's values of the step,
    /// or anything (zeros) when [`RolloutStorage::values_from`] computes them for the whole
    /// rollout once it is stored.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        obs: &Tensor,
        critic_obs: &Tensor,
        actions: &Tensor,
        log_probs: &Tensor,
        means: &Tensor,
        values: &Tensor,
        rewards: &Tensor,
        dones: &Tensor,
        timeouts: &Tensor,
    ) {
        assert!(self.step < self.steps(), "rollout storage is full");
        let t = self.step;
        self.obs.get(t).copy_(obs);
        self.critic_obs.get(t).copy_(critic_obs);
        self.actions.get(t).copy_(actions);
        self.log_probs.get(t).copy_(log_probs);
        self.means.get(t).copy_(means);
        self.values.get(t).copy_(values);
        self.rewards.get(t).copy_(rewards);
        self.dones.get(t).copy_(dones);
        self.timeouts.get(t).copy_(timeouts);
        self.step += 1;
    }

    /// The values of every stored step in one batch, `V = value(critic_obs)` over the
    /// `T N` privileged observations (`value` maps `[T N, critic_obs]` to `[T N]`). The
    /// critic does not change during a rollout, so this is the per-step value of
    /// [`RolloutStorage::push`] computed as one large product instead of `T` small ones.
    pub fn values_from(&mut self, value: impl Fn(&Tensor) -> Tensor) {
        let _guard = tch::no_grad_guard();
        let size = self.critic_obs.size();
        let flat = self.critic_obs.view([size[0] * size[1], size[2]]);
        self.values.copy_(&value(&flat).view([size[0], size[1]]));
    }

    /// Clears for the next rollout.
    pub fn clear(&mut self) {
        self.step = 0;
    }

    /// GAE(lambda) with timeout bootstrapping:
    /// ```text
    /// r'_t    = r_t + gamma V(s_t) [timeout_t]          (the episode would have gone on)
    /// delta_t = r'_t + gamma (1 - done_t) V(s_{t+1}) - V(s_t)
    /// A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},   R_t = A_t + V(s_t)
    /// ```
    /// `last_values` is V of the state after the last step. (As in rsl_rl, the value of the
    /// state where a timeout happened stands in for the value of the truncated next state.)
    pub fn compute_returns(&mut self, last_values: &Tensor, gamma: f64, lambda: f64) {
        let _guard = tch::no_grad_guard();
        let n = self.steps();
        let rewards = &self.rewards + &self.values * &self.timeouts * gamma;
        let mut next_adv = Tensor::zeros_like(last_values);
        let mut next_value = last_values.shallow_clone();
        for t in (0..n).rev() {
            let not_done = 1.0 - self.dones.get(t);
            let v = self.values.get(t);
            let delta = rewards.get(t) + &next_value * &not_done * gamma - &v;
            let adv = delta + &next_adv * &not_done * (gamma * lambda);
            self.advantages.get(t).copy_(&adv);
            self.returns.get(t).copy_(&(&adv + &v));
            next_adv = adv;
            next_value = v;
        }
    }
}
