//! The offscreen renderer (EGL + MuJoCo's mjr/mjv): a small scene renders, is lit and not
//! uniform, follows a tracked body, draws markers, and refuses bad options.
use mujoco_sys::{Camera, Data, Marker, MarkerShape, Model, ObjType, RenderOptions, Renderer};

const XML: &str = r#"<mujoco>
  <worldbody>
    <light pos="0 0 3"/>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.4 0.5 0.4 1"/>
    <body name="box" pos="0 0 0.3">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.2 0.2 0.2" rgba="0.9 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>"#;

fn options() -> RenderOptions {
    RenderOptions {
        width: 160,
        height: 90,
        ..RenderOptions::default()
    }
}

/// Share of pixels that are clearly red (the box).
fn red_share(rgb: &[u8]) -> f64 {
    let red = rgb
        .chunks_exact(3)
        .filter(|p| p[0] > 120 && p[1] < 80 && p[2] < 80)
        .count();
    red as f64 / (rgb.len() / 3) as f64
}

#[test]
fn renders_a_lit_scene_that_follows_the_body() {
    let model = Model::from_xml_string(XML).unwrap();
    let mut data = Data::new(&model);
    data.forward(&model);
    let mut r = Renderer::new(&model, options()).unwrap();
    assert!(!r.description().is_empty());
    let body = model.require_id(ObjType::Body, "box").unwrap();
    let fixed = Camera::Free {
        lookat: [0.0, 0.0, 0.3],
        distance: 2.0,
        azimuth: 90.0,
        elevation: -20.0,
    };
    let (f0, _) = r.render(&model, &mut data, &fixed, &[]).unwrap();
    assert_eq!(f0.rgb.len(), 160 * 90 * 3);
    let (lo, hi) = f0
        .rgb
        .iter()
        .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!(hi - lo > 60, "image nearly uniform: {lo}..{hi}");
    let red0 = red_share(&f0.rgb);
    assert!(red0 > 0.02, "the box is not visible ({red0})");

    // Moved 3 m along x: out of a fixed camera's view, still in a tracking camera's.
    data.qpos_mut()[0] = 3.0;
    data.forward(&model);
    let (f1, _) = r.render(&model, &mut data, &fixed, &[]).unwrap();
    assert!(
        red_share(&f1.rgb) < 0.2 * red0,
        "fixed camera still sees the box"
    );
    let track = Camera::Tracking {
        body,
        distance: 2.0,
        azimuth: 90.0,
        elevation: -20.0,
    };
    let (f2, _) = r.render(&model, &mut data, &track, &[]).unwrap();
    assert!(
        red_share(&f2.rgb) > 0.5 * red0,
        "tracking camera lost the box"
    );

    // A blue marker sphere in front of the box.
    let marker = Marker {
        shape: MarkerShape::Sphere,
        size: [0.15, 0.0, 0.0],
        pos: [3.0, -0.4, 0.3],
        mat: Marker::IDENTITY,
        rgba: [0.1, 0.2, 1.0, 1.0],
    };
    let (f3, drawn) = r.render(&model, &mut data, &track, &[marker]).unwrap();
    assert_eq!(drawn, 1);
    let blue = f3
        .rgb
        .chunks_exact(3)
        .filter(|p| p[2] > 120 && p[0] < 80)
        .count();
    assert!(blue > 50, "marker not drawn ({blue} blue pixels)");
}

#[test]
fn refuses_bad_options_and_foreign_models() {
    let model = Model::from_xml_string(XML).unwrap();
    let bad = RenderOptions {
        width: 0,
        ..options()
    };
    assert!(Renderer::new(&model, bad).is_err());
    let mut r = Renderer::new(&model, options()).unwrap();
    let other = Model::from_xml_string("<mujoco><worldbody/></mujoco>").unwrap();
    let mut d = Data::new(&other);
    let cam = Camera::Tracking {
        body: 0,
        distance: 1.0,
        azimuth: 0.0,
        elevation: 0.0,
    };
    let err = r.render(&other, &mut d, &cam, &[]).unwrap_err();
    assert!(err.to_string().contains("layout"), "{err}");
    let mut data = Data::new(&model);
    let far = Camera::Tracking {
        body: 99,
        distance: 1.0,
        azimuth: 0.0,
        elevation: 0.0,
    };
    assert!(r.render(&model, &mut data, &far, &[]).is_err());
}
