//! The safe layer against the real MuJoCo library.
use mujoco_sys::{Data, Model, ObjType, StateSig};

const PENDULUM: &str = r#"
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="arm" pos="0 0 1">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom name="bob" type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="1"/>
    </body>
    <body name="ball" pos="0.3 0 2">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="0.5"/>
    </body>
  </worldbody>
  <actuator><motor name="m" joint="hinge"/></actuator>
</mujoco>"#;

#[test]
fn version_matches_headers() {
    mujoco_sys::check_version().unwrap();
    assert!(mujoco_sys::version_string().starts_with('3'));
}

#[test]
fn loads_from_string_and_looks_up_names() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    assert_eq!((m.nq(), m.nv(), m.nu()), (8, 7, 1));
    let arm = m.require_id(ObjType::Body, "arm").unwrap();
    assert_eq!(m.name(ObjType::Body, arm), Some("arm"));
    assert_eq!(m.id(ObjType::Joint, "hinge"), Some(0));
    let err = m.require_id(ObjType::Geom, "nope").unwrap_err().to_string();
    assert!(err.contains("geom") && err.contains("nope"), "{err}");
}

#[test]
fn malformed_xml_returns_mujocos_message() {
    let err =
        Model::from_xml_string("<mujoco><worldbody><geom type='bogus'/></worldbody></mujoco>")
            .unwrap_err()
            .to_string();
    assert!(
        err.contains("bogus") || err.to_lowercase().contains("invalid"),
        "{err}"
    );
    let err = Model::from_xml_file("/no/such/model.xml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("/no/such/model.xml"), "{err}");
}

#[test]
fn model_is_send_sync_and_data_is_send() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Model>();
    send::<Data>();
}

#[test]
fn state_roundtrip_reproduces_a_step_bit_for_bit() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    let mut d = Data::new(&m);
    d.ctrl_mut()[0] = 0.3;
    for _ in 0..50 {
        d.step(&m);
    }
    let n = Data::state_size(&m, StateSig::INTEGRATION);
    let mut s = vec![0.0; n];
    d.get_state(&m, StateSig::INTEGRATION, &mut s);
    for _ in 0..20 {
        d.step(&m);
    }
    let after: Vec<f64> = d.qpos().to_vec();
    d.set_state(&m, StateSig::INTEGRATION, &s);
    for _ in 0..20 {
        d.step(&m);
    }
    assert_eq!(d.qpos(), &after[..]);
}

#[test]
fn inverse_dynamics_inverts_forward_dynamics() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    let mut d = Data::new(&m);
    d.qpos_mut()[0] = 0.4;
    d.qvel_mut()[0] = -0.7;
    d.ctrl_mut()[0] = 1.5;
    d.forward(&m);
    // Forward: M qacc = tau + qfrc_passive - bias (no contact: ball is in the air).
    d.inverse(&m);
    let total = d.qfrc_inverse()[0];
    let applied = d.qfrc_actuator()[0];
    assert!((total - applied).abs() < 1e-6, "{total} vs {applied}");
    // Derivative of inverse dynamics w.r.t. qacc is the mass matrix.
    let nv = m.nv();
    let mut dfda = vec![0.0; nv * nv];
    d.inverse_fd(&m, 1e-6, false, None, None, Some(&mut dfda));
    let mut full = vec![0.0; nv * nv];
    d.forward(&m);
    d.full_m(&m, &mut full);
    for i in 0..nv * nv {
        assert!(
            (dfda[i] - full[i]).abs() < 1e-4,
            "entry {i}: {} vs {}",
            dfda[i],
            full[i]
        );
    }
}

#[test]
fn rays_hit_the_floor_and_skip_the_excluded_body() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    let mut d = Data::new(&m);
    d.kinematics(&m);
    let dirs = [0.0, 0.0, -1.0, 1.0, 0.0, 0.0];
    let (mut geom, mut dist) = ([0i32; 2], [0.0; 2]);
    d.multi_ray(
        &m,
        [0.0, 0.0, 0.5],
        &dirs,
        None,
        true,
        -1,
        &mut geom,
        &mut dist,
        10.0,
    );
    assert!((dist[0] - 0.5).abs() < 1e-9);
    assert_eq!(geom[0], m.id(ObjType::Geom, "floor").unwrap() as i32);
    assert_eq!(dist[1], -1.0);
}

#[test]
#[should_panic(expected = "another layout")]
fn data_refuses_a_model_of_another_layout() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    let other = Model::from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='1'/></body></worldbody></mujoco>",
    )
    .unwrap();
    let mut d = Data::new(&m);
    d.step(&other);
}

#[test]
fn a_cloned_model_with_other_parameters_drives_the_same_data() {
    let m = Model::from_xml_string(PENDULUM).unwrap();
    let mut heavy = m.clone();
    let arm = m.require_id(ObjType::Body, "arm").unwrap();
    heavy.body_mass_mut()[arm] *= 2.0;
    assert_eq!(m.body_mass()[arm] * 2.0, heavy.body_mass()[arm]);
    let mut d = Data::new(&m);
    d.step(&heavy);
}
