//! Exported policies: same actions as the training actor, metadata inside the file, and a
//! refusal of the wrong robot.
use chase_agents::export::{export, read_metadata, Policy, PolicyMetadata};
use chase_agents::{ActorCriticConfig, Ppo, PpoConfig};
use chase_env::Robot;
use tch::nn::Module;
use tch::{Kind, Tensor};

fn setup() -> (Robot, Ppo, PolicyMetadata) {
    tch::manual_seed(3);
    let robot = Robot::load_default().unwrap();
    let net = ActorCriticConfig {
        actor_hidden: vec![64, 32],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: 1.0,
        normalize_observations: false,
    };
    let ppo = Ppo::new(74, 10, 21, &net, PpoConfig::default());
    let meta = PolicyMetadata::for_robot(&robot, 0.02, vec![(3.0, 0.6)], "{}");
    (robot, ppo, meta)
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("chase-export-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn exported_policy_matches_the_actor_mean() {
    let (robot, mut ppo, meta) = setup();
    let path = tmp("policy.pt");
    export(&mut ppo.vs, &ppo.model, &meta, &path).unwrap();
    assert_eq!(read_metadata(&path).unwrap(), meta);
    let policy = Policy::load(&path, &robot).unwrap();
    let obs = Tensor::randn([16, 74], (Kind::Float, tch::Device::Cpu));
    let want = tch::no_grad(|| ppo.model.mean(&obs));
    let mut flat = vec![0.0f32; 16 * 74];
    obs.copy_data(&mut flat, 16 * 74);
    let got = policy.act(&flat);
    let mut want_v = vec![0.0f32; 16 * 21];
    want.copy_data(&mut want_v, 16 * 21);
    let worst = got
        .iter()
        .zip(&want_v)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference {worst}");
}

/// With observation normalization, the export takes the raw observation: the trace
/// carries the input statistics, and it acts as the training actor on raw inputs, not as
/// the bare network.
#[test]
fn an_exported_policy_carries_its_input_statistics() {
    let (robot, _, meta) = setup();
    let net = ActorCriticConfig {
        actor_hidden: vec![64, 32],
        critic_hidden: vec![16],
        normalize_observations: true,
        ..Default::default()
    };
    let mut ppo = Ppo::new(74, 10, 21, &net, PpoConfig::default());
    let scale = Tensor::linspace(0.1, 20.0, 74, (Kind::Float, tch::Device::Cpu));
    let seen = Tensor::randn([500, 74], (Kind::Float, tch::Device::Cpu)) * &scale + 3.0;
    ppo.model.update_normalizers(
        &seen,
        &Tensor::zeros([500, 10], (Kind::Float, tch::Device::Cpu)),
    );
    let path = tmp("normalized.pt");
    export(&mut ppo.vs, &ppo.model, &meta, &path).unwrap();
    let policy = Policy::load(&path, &robot).unwrap();
    let obs = Tensor::randn([8, 74], (Kind::Float, tch::Device::Cpu)) * &scale + 3.0;
    let mut flat = vec![0.0f32; 8 * 74];
    obs.copy_data(&mut flat, 8 * 74);
    let got = Tensor::from_slice(&policy.act(&flat)).view([8, 21]);
    let want = tch::no_grad(|| ppo.model.mean(&obs));
    let bare = tch::no_grad(|| ppo.model.actor.forward(&obs));
    let worst = (&got - &want).abs().max().double_value(&[]);
    assert!(worst < 1e-5, "largest difference {worst}");
    let apart = (&got - &bare).abs().max().double_value(&[]);
    assert!(apart > 1e-2, "the export ignored the statistics ({apart})");
}

#[test]
fn a_policy_for_another_joint_order_is_refused_by_name() {
    let (robot, mut ppo, mut meta) = setup();
    meta.joint_names.swap(3, 9);
    let path = tmp("swapped.pt");
    export(&mut ppo.vs, &ppo.model, &meta, &path).unwrap();
    let err = Policy::load(&path, &robot)
        .err()
        .expect("must refuse")
        .to_string();
    assert!(
        err.contains("joint order") && err.contains("left_knee_joint"),
        "{err}"
    );
}

#[test]
fn a_corrupt_file_is_an_error_not_a_crash() {
    let (robot, _, _) = setup();
    let path = tmp("corrupt.pt");
    std::fs::write(&path, b"not a torchscript archive").unwrap();
    let err = Policy::load(&path, &robot)
        .err()
        .expect("must fail")
        .to_string();
    assert!(err.contains("corrupt.pt"), "{err}");
}

/// A policy whose TorchScript code is garbage (metadata intact): libtorch's error, which
/// carries some 20 C++ stack frames, is reported on one line.
#[test]
fn a_libtorch_error_is_one_line() {
    use std::io::Write;
    let (robot, mut ppo, meta) = setup();
    let good = tmp("good_for_corruption.pt");
    export(&mut ppo.vs, &ppo.model, &meta, &good).unwrap();
    let bad = tmp("corrupt_pickle.pt");
    let mut zin = zip::ZipArchive::new(std::fs::File::open(&good).unwrap()).unwrap();
    let mut zout = zip::ZipWriter::new(std::fs::File::create(&bad).unwrap());
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let mut corrupted = 0;
    for i in 0..zin.len() {
        let f = zin.by_index_raw(i).unwrap();
        let name = f.name().to_string();
        if name.ends_with("data.pkl") {
            drop(f);
            zout.start_file(name, opts).unwrap();
            zout.write_all(&b"garbage".repeat(10)).unwrap();
            corrupted += 1;
        } else {
            zout.raw_copy_file(f).unwrap();
        }
    }
    zout.finish().unwrap();
    assert!(corrupted > 0);
    let e = match Policy::load(&bad, &robot) {
        Ok(_) => panic!("a corrupt policy loaded"),
        Err(e) => e.to_string(),
    };
    assert!(!e.contains('\n') && !e.contains("frame #"), "{e}");
    assert!(e.contains("corrupt_pickle.pt"), "{e}");
}

/// A module that passes every metadata check but cannot drive the robot is refused when
/// it loads, not in the middle of a run: a forward that fails on the metadata's
/// observation size, an output that is not one action per joint, non-finite actions.
#[test]
fn a_module_that_cannot_drive_the_robot_is_refused_at_load() {
    let (robot, _, meta) = setup();
    let net = |scale: f64| ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        init_std: 1.0,
        actor_output_scale: scale,
        normalize_observations: false,
    };
    for (name, obs, actions, scale, wanted) in [
        (
            "narrow_input.pt",
            60,
            21,
            1.0,
            "its forward fails on zero observations of 74",
        ),
        (
            "few_actions.pt",
            74,
            5,
            1.0,
            "returns shape [2, 5] for 2 observations",
        ),
        ("inf_actions.pt", 74, 21, 1e300, "non-finite actions"),
    ] {
        let mut ppo = Ppo::new(obs, 10, actions, &net(scale), PpoConfig::default());
        let path = tmp(name);
        export(&mut ppo.vs, &ppo.model, &meta, &path).unwrap();
        let e = match Policy::load(&path, &robot) {
            Ok(_) => panic!("{name} loaded"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(wanted) && e.contains(name), "{name}: {e}");
    }
}
