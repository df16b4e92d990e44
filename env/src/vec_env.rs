//! The interface between batched environments and learners: flat `f32` buffers, one row
//! per environment, so a learner can hand whole batches to its networks.

/// What one batched step returns.
#[derive(Debug, Clone, Default)]
pub struct StepOutput {
    /// Reward per environment.
    pub rewards: Vec<f32>,
    /// The episode ended after this step (failure or timeout); the environment has been
    /// reset and the next observation belongs to the new episode.
    pub dones: Vec<bool>,
    /// The episode ended by the time limit (the learner bootstraps the value).
    pub timeouts: Vec<bool>,
}

/// N environments stepped together.
pub trait VecEnv {
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Actor observation size.
    fn obs_dim(&self) -> usize;
    /// Privileged (critic) observation size.
    fn critic_obs_dim(&self) -> usize;
    /// Action size.
    fn act_dim(&self) -> usize;
    /// Resets every environment.
    fn reset_all(&mut self);
    /// Writes the current observations: `obs` is num_envs x obs_dim, `critic_obs`
    /// num_envs x critic_obs_dim, row-major.
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]);
    /// Applies `actions` (num_envs x act_dim) for one step, resetting finished episodes.
    fn step(&mut self, actions: &[f32]) -> StepOutput;
}
