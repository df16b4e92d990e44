//! Range checks of a training config, each naming its key and the allowed range: a value a
//! run cannot learn from (a zero or negative learning rate, NaN, gamma 2, zero epochs, a
//! scale of 0 that divides) is refused before anything is written.
use crate::train::TrainConfig;

/// A value outside its range: (dotted key, what is allowed and what was given).
pub type Invalid = (String, String);

fn check(ok: bool, key: &str, allowed: &str, got: impl std::fmt::Display) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err((key.to_string(), format!("must be {allowed}, got {got}")))
    }
}

/// The most iterations a run may ask for (the config's `iterations`, `chase train
/// --iterations`).
pub const MAX_ITERATIONS: usize = 10_000_000;

/// `lo <= x <= hi`, finite.
fn within(x: f64, lo: f64, hi: f64, key: &str) -> Result<(), Invalid> {
    check(
        x.is_finite() && x >= lo && x <= hi,
        key,
        &format!("in [{lo}, {hi}]"),
        x,
    )
}

/// `0 < x <= hi`, finite.
fn positive(x: f64, hi: f64, key: &str) -> Result<(), Invalid> {
    check(
        x.is_finite() && x > 0.0 && x <= hi,
        key,
        &format!("in (0, {hi}]"),
        x,
    )
}

/// `lo <= n <= hi`.
fn count(n: usize, lo: usize, hi: usize, key: &str) -> Result<(), Invalid> {
    check(n >= lo && n <= hi, key, &format!("in [{lo}, {hi}]"), n)
}

/// Checks every numeric setting of `c` (the task's own checks included).
pub fn validate(c: &TrainConfig) -> Result<(), Invalid> {
    // Every value exactly in run.json: JSON would write a NaN as null.
    if let Some((key, value)) = chase_env::provenance::first_non_finite(c) {
        return Err((key, format!("must be finite, got {value}")));
    }
    count(c.num_envs, 1, 65_536, "num_envs")?;
    count(c.steps_per_env, 1, 10_000, "steps_per_env")?;
    count(c.iterations, 1, MAX_ITERATIONS, "iterations")?;
    count(c.checkpoint_every, 1, 10_000_000, "checkpoint_every")?;
    count(c.threads, 1, 256, "threads")?;
    crate::train::parse_device(&c.device).map_err(|m| ("device".to_string(), m))?;
    c.task.validate()?;
    if let Some(dr) = &c.randomization {
        check(
            c.randomize,
            "randomization",
            "absent when randomize = false",
            "a [randomization] table",
        )?;
        dr.validate(std::path::Path::new("<config>"))
            .map_err(|e| match e {
                chase_env::config::ConfigError::Invalid { key, message, .. } => {
                    (format!("randomization.{key}"), message)
                }
                other => ("randomization".to_string(), other.to_string()),
            })?;
    }
    let t = &c.task;
    // At least a second: shorter episodes end before the first resample and teach a
    // policy nothing but its start (0.001 s trained on 0.02 s episodes).
    within(t.episode_s, 1.0, 3600.0, "task.episode_s")?;
    within(t.min_pelvis_height, 0.0, 1.0, "task.min_pelvis_height")?;
    within(t.slowest_reset_share, 0.0, 1.0, "task.slowest_reset_share")?;
    count(t.decimation, 1, 1000, "task.decimation")?;
    for (k, &a) in t.noise.iter().enumerate() {
        within(a, 0.0, 10.0, &format!("task.noise[{k}]"))?;
    }
    let r = &t.rewards;
    for (key, w) in [
        ("clf_tracking", r.clf_tracking),
        ("clf_decay", r.clf_decay),
        ("goal_velocity", r.goal_velocity),
        ("goal_yaw_rate", r.goal_yaw_rate),
        ("contact_position", r.contact_position),
        ("contact_velocity", r.contact_velocity),
        ("torque_l2", r.torque_l2),
        ("action_rate", r.action_rate),
        ("torque_limit", r.torque_limit),
        ("joint_limit", r.joint_limit),
        ("undesired_contact", r.undesired_contact),
        ("self_penetration", r.self_penetration),
        ("goal_forward", r.goal_forward),
        ("goal_lateral", r.goal_lateral),
        ("mimic", r.mimic),
    ] {
        within(w, -1e6, 1e6, &format!("task.rewards.{key}"))?;
    }
    for (key, s) in [
        ("clf_sigma", r.clf_sigma),
        ("clf_decay_scale", r.clf_decay_scale),
        ("goal_sigma", r.goal_sigma),
        ("contact_pos_sigma", r.contact_pos_sigma),
        ("contact_vel_sigma", r.contact_vel_sigma),
    ] {
        positive(s, 1e9, &format!("task.rewards.{key}"))?;
    }
    within(r.clf_alpha, 0.0, 1e3, "task.rewards.clf_alpha")?;
    within(r.goal_filter_s, 0.0, 60.0, "task.rewards.goal_filter_s")?;
    for (k, &s) in r.mimic_sigma.iter().enumerate() {
        positive(s, 1e9, &format!("task.rewards.mimic_sigma[{k}]"))?;
    }
    let n = &c.network;
    for (key, layers) in [
        ("network.actor_hidden", &n.actor_hidden),
        ("network.critic_hidden", &n.critic_hidden),
    ] {
        check(
            layers.len() <= 16 && layers.iter().all(|&w| (1..=8192).contains(&w)),
            key,
            "at most 16 layers of 1 to 8192 units",
            format!("{layers:?}"),
        )?;
    }
    positive(n.init_std, 100.0, "network.init_std")?;
    positive(n.actor_output_scale, 100.0, "network.actor_output_scale")?;
    let p = &c.ppo;
    positive(p.clip, 10.0, "ppo.clip")?;
    within(p.value_coef, 0.0, 1e3, "ppo.value_coef")?;
    within(p.entropy_coef, -1e3, 1e3, "ppo.entropy_coef")?;
    count(p.epochs, 1, 1000, "ppo.epochs")?;
    let batch = c.num_envs * c.steps_per_env;
    count(
        p.minibatches,
        1,
        batch,
        "ppo.minibatches (at most num_envs x steps_per_env)",
    )?;
    positive(p.gamma, 1.0, "ppo.gamma")?;
    within(p.lambda, 0.0, 1.0, "ppo.lambda")?;
    positive(p.learning_rate, 1.0, "ppo.learning_rate")?;
    positive(p.desired_kl, 10.0, "ppo.desired_kl")?;
    positive(p.max_grad_norm, 1e6, "ppo.max_grad_norm")?;
    within(p.symmetry_coef, 0.0, 1e3, "ppo.symmetry_coef")?;
    if let Some([lo, hi]) = p.std_bounds {
        positive(lo, 100.0, "ppo.std_bounds[0]")?;
        positive(hi, 100.0, "ppo.std_bounds[1]")?;
        check(
            lo <= hi,
            "ppo.std_bounds",
            "[min, max] with min <= max",
            format!("[{lo}, {hi}]"),
        )?;
    }
    Ok(())
}
