//! `chase export` and `chase play`: a trained checkpoint to a self-describing TorchScript
//! file, and that file driving the G1 in MuJoCo under commanded velocities.
use crate::export::{export, fnv_hash, Policy, PolicyMetadata};
use crate::train::{TrainConfig, TrainError};
use crate::Ppo;
use chase_env::gait::GaitLibrary;
use chase_env::task::{RunningTask, ACTOR_OBS, CRITIC_OBS};
use chase_env::vec_env::VecEnv;
use chase_env::video::{RobotVideo, VideoConfig};
use chase_env::Robot;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// What `export_run` checked: the exported file against the in-training actor mean.
#[derive(Debug, Clone, Serialize)]
pub struct ExportAgreement {
    /// Observation rows compared (running-task observations from a short rollout).
    pub rows: usize,
    /// Largest |exported(obs) - actor_mean(obs)| over all rows and joints.
    pub max_abs_diff: f64,
    /// The observations, row-major (rows x obs_dim).
    pub observations: Vec<f32>,
    /// The in-training actor means, row-major (rows x act_dim).
    pub actor_mean: Vec<f32>,
}

/// Exports the checkpoint of the run in `run_dir` (its `run.json` config and `model.ot`),
/// loads the file back through [`Policy::load`] and compares its actions with the
/// in-training actor mean on `rows` observations of the running task (16 robots stepped by
/// the actor mean from reference resets, domain randomization off).
///
/// The file is written and checked under a staged name next to `out` and moved into place
/// only when it reloads and agrees within [`crate::export::MAX_ACTION_DIFF`]: a failed export
/// or check leaves `out` as it was (and no staged file).
pub fn export_run(
    run_dir: &Path,
    out: &Path,
) -> Result<(PolicyMetadata, ExportAgreement), TrainError> {
    export_run_within(run_dir, out, crate::export::MAX_ACTION_DIFF)
}

/// [`export_run`] with the largest accepted action difference `limit`.
pub fn export_run_within(
    run_dir: &Path,
    out: &Path,
    limit: f64,
) -> Result<(PolicyMetadata, ExportAgreement), TrainError> {
    if let Ok(m) = std::fs::symlink_metadata(out) {
        if !m.file_type().is_file() {
            return Err(TrainError::Refused(format!(
                "{} exists and is not a regular file",
                out.display()
            )));
        }
    }
    // The folder of `out` is made if missing (as every other output of the CLI).
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(TrainError::io(parent))?;
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let staged = out.with_file_name(format!(".{name}.{}.staged.pt", std::process::id()));
    let result = export_checked(run_dir, &staged, out, limit);
    let result = result.and_then(|r| {
        std::fs::File::open(&staged)
            .and_then(|f| f.sync_all())
            .map_err(TrainError::io(&staged))?;
        std::fs::rename(&staged, out).map_err(TrainError::io(out))?;
        Ok(r)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&staged);
        let _ = std::fs::remove_file(staged.with_extension("pt.tmp"));
    }
    result
}

/// Exports to `staged`, reloads it and checks its agreement (errors name `out`).
fn export_checked(
    run_dir: &Path,
    staged: &Path,
    out: &Path,
    limit: f64,
) -> Result<(PolicyMetadata, ExportAgreement), TrainError> {
    let run_json = run_dir.join("run.json");
    let text = std::fs::read_to_string(&run_json).map_err(TrainError::io(&run_json))?;
    let record: serde_json::Value =
        serde_json::from_str(&text).map_err(TrainError::format(&run_json))?;
    let cfg: TrainConfig = serde_json::from_value(record["config"].clone())
        .map_err(|e| TrainError::format(&run_json)(format!("config: {e}")))?;
    let robot = crate::train::run_robot(run_dir, &cfg)?;
    let lib = GaitLibrary::load(&chase_env::config::resolve(&cfg.library), &robot)?;
    let obs_dim = chase_env::task::observations::velocity::actor_input_size(
        ACTOR_OBS,
        cfg.task.actor_history,
        cfg.task.actor_linear_velocity,
    );
    let mut ppo = Ppo::new(
        obs_dim as i64,
        CRITIC_OBS as i64,
        robot.num_joints() as i64,
        &cfg.network,
        cfg.ppo.clone(),
    );
    let model = run_dir.join("model.ot");
    ppo.vs.load(&model).map_err(TrainError::torch(&model))?;
    let trained = trained_gaits(&lib, &cfg.task);
    let periods = trained
        .iter()
        .map(|&k| (lib.gaits[k].speed, lib.gaits[k].period()))
        .collect();
    let config_json =
        serde_json::to_string(&record["config"]).map_err(TrainError::format(&run_json))?;
    let mut meta = PolicyMetadata::for_robot(
        &robot,
        robot.model.timestep() * cfg.task.decimation as f64,
        periods,
        &config_json,
    );
    meta.config_hash = fnv_hash(&config_json);
    meta.format = crate::export::METADATA_FORMAT;
    meta.observation_history = cfg.task.actor_history;
    if let Some(v) = cfg.task.actor_linear_velocity {
        meta.observation_tail = crate::export::observation_tail(Some(v));
        meta.linear_velocity_noise = Some(v.noise);
        meta.velocity_error_integral_s = v.error_integral_s;
    }
    meta.deployment = Some(deployment(&robot, &lib, &trained, &cfg)?);
    meta.training = Some(training_record(run_dir, &record, &cfg)?);
    export(&mut ppo.vs, &ppo.model, &meta, staged)?;
    let policy = Policy::load(staged, &robot)?;
    let (envs, steps) = (16, 8);
    let mut env = RunningTask::new(Arc::new(robot), lib, cfg.task.clone(), envs, 1, 11, None);
    env.reset_all();
    let (mut obs, mut critic) = (
        vec![0.0f32; envs * obs_dim],
        vec![0.0f32; envs * CRITIC_OBS],
    );
    let mut agreement = ExportAgreement {
        rows: 0,
        max_abs_diff: 0.0,
        observations: vec![],
        actor_mean: vec![],
    };
    for _ in 0..steps {
        env.observe(&mut obs, &mut critic);
        let x = tch::Tensor::from_slice(&obs).view([envs as i64, obs_dim as i64]);
        let mean = tch::no_grad(|| ppo.model.mean(&x));
        let len = mean.numel();
        let mut want = vec![0.0f32; len];
        mean.copy_data(&mut want, len);
        let got = policy.act(&obs);
        for (a, b) in got.iter().zip(&want) {
            agreement.max_abs_diff = agreement.max_abs_diff.max((a - b).abs() as f64);
        }
        agreement.rows += envs;
        agreement.observations.extend_from_slice(&obs);
        agreement.actor_mean.extend_from_slice(&want);
        env.step(&want);
    }
    crate::export::check_agreement_within(&agreement, out, limit)?;
    Ok((meta, agreement))
}

/// The training record of the run in `run_dir` (its `run.json` as `record`, its
/// `checkpoint.json` for the iteration and samples).
fn training_record(
    run_dir: &Path,
    record: &serde_json::Value,
    cfg: &TrainConfig,
) -> Result<crate::export::TrainingRecord, TrainError> {
    let path = run_dir.join("checkpoint.json");
    let text = std::fs::read_to_string(&path).map_err(TrainError::io(&path))?;
    let ck: serde_json::Value = serde_json::from_str(&text).map_err(TrainError::format(&path))?;
    let here = chase_env::provenance::RunRecord::new(0, serde_json::Value::Null);
    let name = run_dir
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| run_dir.display().to_string());
    Ok(crate::export::TrainingRecord {
        run: name,
        iteration: ck["iteration"].as_u64().unwrap_or(0) as usize,
        samples: ck["samples"].as_u64().unwrap_or(0),
        seed: cfg.seed,
        command: record["command"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default(),
        trained_at_commit: record["git_commit"]
            .as_str()
            .unwrap_or("unknown")
            .to_string(),
        exported_at_commit: here.git_commit,
    })
}

/// The gaits of `lib` a run with `task` trained on: the nearest gait of every forward
/// command in the task's range, and the gait its transition resets start on (the slowest,
/// or the one nearest `reset_gait_speed`) when it has them.
pub fn trained_gaits(lib: &GaitLibrary, task: &chase_env::task::TaskConfig) -> Vec<usize> {
    let mut used = std::collections::BTreeSet::new();
    let n = 1000;
    for k in 0..=n {
        let v = task.vx[0] + (task.vx[1] - task.vx[0]) * k as f64 / n as f64;
        let g = lib.nearest(v);
        if let Some(i) = lib.gaits.iter().position(|x| std::ptr::eq(x, g)) {
            used.insert(i);
        }
    }
    if task.slowest_reset_share > 0.0 && !lib.gaits.is_empty() {
        let reset = match task.reset_gait_speed {
            Some(v) => {
                let g = lib.nearest(v);
                lib.gaits
                    .iter()
                    .position(|x| std::ptr::eq(x, g))
                    .unwrap_or(0)
            }
            None => 0,
        };
        used.insert(reset);
    }
    used.into_iter().collect()
}

/// The joints of `qpos[7..]` in order (the free joint first is skipped).
fn qpos_joint_names(robot: &Robot) -> Vec<String> {
    let m = &robot.model;
    let mut named: Vec<(usize, String)> = robot
        .joint_names
        .iter()
        .zip(&robot.qpos_adr)
        .map(|(n, &a)| (a, n.clone()))
        .collect();
    named.sort();
    debug_assert_eq!(named.len() + 7, m.nq());
    named.into_iter().map(|(_, n)| n).collect()
}

/// The deployment record of a policy trained with `cfg` on the gaits `trained` of `lib`.
fn deployment(
    robot: &Robot,
    lib: &GaitLibrary,
    trained: &[usize],
    cfg: &TrainConfig,
) -> Result<crate::export::Deployment, TrainError> {
    use crate::export::{Deployment, RunningStart, TrainedGait};
    let foot = |stance: usize| if stance == 0 { "left" } else { "right" }.to_string();
    let gaits = trained
        .iter()
        .map(|&k| {
            let g = &lib.gaits[k];
            TrainedGait {
                speed: g.speed,
                period: g.period(),
                phase_zero_touchdown: foot(g.stance),
            }
        })
        .collect();
    let running_starts = trained
        .iter()
        .map(|&k| {
            let g = &lib.gaits[k];
            let mut qpos = g.nodes.q[0].clone();
            qpos[0] = 0.0;
            qpos[1] = 0.0;
            qpos[2] += 0.03;
            RunningStart {
                speed: g.speed,
                phase: (g.nodes.t[0] / g.period()).rem_euclid(1.0),
                qpos,
                qvel: g.nodes.v[0].clone(),
            }
        })
        .collect();
    let t = &cfg.task;
    Ok(Deployment {
        gaits,
        command_ranges: [t.vx, t.vy, t.wz],
        robot_config: serde_json::to_value(&robot.config)
            .map_err(|e| TrainError::Refused(format!("robot config: {e}")))?,
        library: format!("{} ({:?})", cfg.library.display(), lib.reference_type),
        running_starts,
        qpos_joint_names: qpos_joint_names(robot),
        ..Deployment::for_robot(robot)
    })
}

/// One logged sample of a play run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PlaySample {
    /// Time (s).
    pub t: f64,
    /// Commanded (vx, vy, yaw rate).
    pub command: [f64; 3],
    /// Achieved (vx, vy, yaw rate) in the heading frame.
    pub achieved: [f64; 3],
    /// Pelvis height (m).
    pub pelvis_z: f64,
}

/// A play run: the log and, with a video, what it holds and cost.
#[derive(Debug, Clone, Serialize)]
pub struct PlayRun {
    /// One sample per policy step.
    pub log: Vec<PlaySample>,
    /// The video, if one was asked for.
    pub video: Option<chase_env::video::VideoSummary>,
    /// Wall time per policy step of the simulation and the policy (ms), without rendering.
    pub sim_ms_per_step: f64,
}

/// Runs `policy_path` on one G1 for `seconds` with the forward speed ramped from 0.3 `speed`
/// to `speed` over `ramp_s` seconds (0: `speed` from the start, the robot reset on its
/// gait), using `library` for the phase clock; stops at the first fall. With `video`, the
/// run is rendered at `video.1.fps` of simulated time into the MP4 `video.0` and its
/// filmstrip (from a render copy of the robot; the simulation is unchanged).
pub fn play(
    policy_path: &Path,
    library: &Path,
    speed: f64,
    seconds: f64,
    ramp_s: f64,
    video: Option<(&Path, &VideoConfig)>,
) -> Result<PlayRun, TrainError> {
    crate::eval::check_run_size(1, seconds, 1)?;
    if !(ramp_s.is_finite() && (0.0..=3600.0).contains(&ramp_s)) {
        return Err(TrainError::Refused(format!(
            "--ramp {ramp_s}: must be in [0, 3600]"
        )));
    }
    if let Some((path, _)) = video {
        chase_env::video::prepare_output(path)?;
    }
    let robot = Arc::new(Robot::load_default()?);
    let (policy, lib) = crate::eval::policy_and_library(policy_path, library, &robot, &[speed])?;
    // The first command, and the gait the robot starts on: 30 % of the speed, but never
    // under the policy's forward command range (a running policy trained on 1.1-3.7 m/s
    // hears no 0.45 m/s).
    let lo = policy
        .metadata
        .deployment
        .as_ref()
        .map_or(0.0, |d| d.command_ranges[0][0]);
    let v_start = if ramp_s > 0.0 {
        (0.3 * speed).max(lo).min(speed)
    } else {
        speed
    };
    let cfg = chase_env::task::TaskConfig {
        vx: [v_start, v_start + 1e-6],
        slowest_reset_share: 0.0,
        episode_s: seconds + 1.0,
        actor_history: policy.metadata.observation_history,
        actor_linear_velocity: policy
            .metadata
            .velocity_observation(policy.metadata.training_velocity_noise()),
        ..Default::default()
    };
    let mut env = RunningTask::new(robot.clone(), lib, cfg, 1, 1, 7, None);
    let mut recorder = match video {
        Some((path, vcfg)) => {
            let mut r = RobotVideo::new(&robot, path, vcfg)?;
            r.capture(env.sim().data(0).qpos(), 0.0)?;
            Some(r)
        }
        None => None,
    };
    let (mut obs, mut cobs) = (vec![0.0f32; env.obs_dim()], vec![0.0f32; CRITIC_OBS]);
    let dt = env.dt();
    let mut log = vec![];
    let steps = (seconds / dt).round() as usize;
    let mut sim_s = 0.0;
    for k in 0..steps {
        let t = k as f64 * dt;
        let ramp = if ramp_s > 0.0 {
            (t / ramp_s).clamp(0.3, 1.0)
        } else {
            1.0
        };
        let cmd = [(speed * ramp).max(v_start), 0.0, 0.0];
        let t0 = Instant::now();
        env.set_command(0, cmd);
        env.observe(&mut obs, &mut cobs);
        let a = policy.act(&obs);
        let out = env.step(&a);
        sim_s += t0.elapsed().as_secs_f64();
        log.push(PlaySample {
            t: t + dt,
            command: cmd,
            achieved: env.base_velocity(0),
            pelvis_z: env.sim().data(0).qpos()[2],
        });
        if out.dones[0] {
            // The step that ended the episode has reset the robot: the video stops on the
            // last frame before it.
            break;
        }
        if let Some(r) = recorder.as_mut() {
            r.capture(env.sim().data(0).qpos(), t + dt)?;
        }
    }
    let video = recorder.map(RobotVideo::finish).transpose()?;
    Ok(PlayRun {
        sim_ms_per_step: 1e3 * sim_s / log.len().max(1) as f64,
        log,
        video,
    })
}
