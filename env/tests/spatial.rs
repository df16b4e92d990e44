//! The rotation math of `chase_env::spatial` against nalgebra's `UnitQuaternion`.
use chase_env::spatial::{
    box_minus, heading_velocity, projected_gravity, quat_mul, roll_of, rotate_to_body, yaw_of,
    YawFrame,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn na(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// A spread of unit quaternions (both hemispheres, near the identity, near pi).
fn samples() -> Vec<[f64; 4]> {
    let mut out = vec![[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    for k in 0..40 {
        let t = k as f64;
        let axis = Vector3::new((0.7 * t).sin(), (1.3 * t).cos(), 0.3 + (0.4 * t).sin());
        let angle = -3.1 + 6.2 * ((k * 7) % 40) as f64 / 39.0;
        let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
        out.push(wxyz(&q));
    }
    out.push(wxyz(&UnitQuaternion::from_euler_angles(0.0, 0.0, 1e-12)));
    out
}

/// |a - b| modulo a full turn.
fn angle_gap(a: f64, b: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    ((a - b + PI).rem_euclid(TAU) - PI).abs()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn products_rotations_and_gravity_match_nalgebra() {
    let qs = samples();
    for (a, b) in qs.iter().zip(qs.iter().rev()) {
        let want = wxyz(&(na(*a) * na(*b)));
        assert!(close(&quat_mul(*a, *b), &want, 1e-12), "{a:?} {b:?}");
        let u = [0.3, -1.2, 2.5];
        let body = na(*a).inverse_transform_vector(&Vector3::from(u));
        assert!(close(&rotate_to_body(*a, u), body.as_slice(), 1e-12));
        let g = na(*a).inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
        assert!(close(&projected_gravity(*a), g.as_slice(), 1e-12));
    }
}

#[test]
fn box_minus_is_the_log_of_the_relative_rotation() {
    let qs = samples();
    for (act, des) in qs.iter().zip(qs.iter().skip(3)) {
        let rel = na(*des).inverse() * na(*act);
        let want = rel.scaled_axis();
        let got = box_minus(*act, *des);
        assert!(close(&got, want.as_slice(), 1e-9), "{got:?} vs {want:?}");
        // Exp of the result takes des to act (up to the double cover).
        let back = na(*des) * UnitQuaternion::from_scaled_axis(Vector3::from(got));
        assert!(back.angle_to(&na(*act)) < 1e-9);
    }
    assert_eq!(
        box_minus([1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]),
        [0.0; 3]
    );
}

#[test]
fn yaw_roll_and_the_heading_frame_match_euler_angles() {
    for q in samples() {
        let (roll, _pitch, yaw) = na(q).euler_angles();
        assert!(angle_gap(yaw_of(&q), yaw) < 1e-9, "{q:?}");
        assert!(angle_gap(roll_of(&q), roll) < 1e-9, "{q:?}");
        let f = YawFrame::new(yaw);
        let heading = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        let v = [1.5, -0.4, 0.2];
        let want = heading.inverse_transform_vector(&Vector3::from(v));
        assert!(close(&f.to_local(v), want.as_slice(), 1e-12));
        assert!(close(
            &heading_velocity(yaw, &v),
            &want.as_slice()[..2],
            1e-12
        ));
        let local = wxyz(&(heading.inverse() * na(q)));
        assert!(close(&f.quat_to_local(&q), &local, 1e-12));
        // The heading frame of q's own yaw leaves no yaw.
        assert!(yaw_of(&f.quat_to_local(&q)).abs() < 1e-9);
    }
}
