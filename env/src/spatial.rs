//! Rotation math shared by the task, the gait library and the retargeting: unit
//! quaternions in MuJoCo's w-first order `[w, x, y, z]`, the heading (yaw) frame, and the
//! box-minus of the CLF orientation outputs.
//!
//! The functions are written out on plain arrays (no conversions in the hot loops of the
//! task) and tested against nalgebra's `UnitQuaternion` as the reference implementation
//! (`env/tests/spatial.rs`).

/// Hamilton product `a b` of w-first quaternions.
#[inline]
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Conjugate (the inverse of a unit quaternion).
#[inline]
pub fn quat_conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// The rotation vector of a unit quaternion, `Log(q)` (the box-minus against the
/// identity, short way round; first order `2 (x, y, z)` below `|v| < 1e-12`).
#[inline]
pub fn quat_log(q: &[f64; 4]) -> [f64; 3] {
    let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let (w, v) = (s * q[0], [s * q[1], s * q[2], s * q[3]]);
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n < 1e-12 {
        return [2.0 * v[0], 2.0 * v[1], 2.0 * v[2]];
    }
    let k = 2.0 * n.atan2(w) / n;
    [k * v[0], k * v[1], k * v[2]]
}

/// The pure heading rotation `q_z(yaw) = (cos yaw/2, 0, 0, sin yaw/2)`.
#[inline]
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [c, 0.0, 0.0, s]
}

/// Box-minus of unit quaternions, `act [-] des = Log(des^-1 act)`: the rotation vector
/// (axis times angle, angle in [0, pi]) that takes `des` to `act` in `des`'s frame. The
/// double cover is resolved by taking the short way (`w >= 0`); near the identity the
/// first-order `2 (x, y, z)` is used.
#[inline]
pub fn box_minus(act: [f64; 4], des: [f64; 4]) -> [f64; 3] {
    let inv = [des[0], -des[1], -des[2], -des[3]];
    let mut d = quat_mul(inv, act);
    if d[0] < 0.0 {
        d.iter_mut().for_each(|x| *x = -*x);
    }
    let s = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    if s < 1e-9 {
        return [2.0 * d[1], 2.0 * d[2], 2.0 * d[3]];
    }
    let angle = 2.0 * s.atan2(d[0]);
    [angle * d[1] / s, angle * d[2] / s, angle * d[3] / s]
}

/// Heading (yaw) of a w-first quaternion: the z-y-x Euler yaw
/// `atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))`.
#[inline]
pub fn yaw_of(q: &[f64]) -> f64 {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Roll of a w-first quaternion: the z-y-x Euler roll
/// `atan2(2 (w x + y z), 1 - 2 (x^2 + y^2))`.
#[inline]
pub fn roll_of(q: &[f64]) -> f64 {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y))
}

/// Gravity's direction in the body frame, `R(q)^T (0, 0, -1)`: the projected-gravity
/// observation of legged-robot RL.
#[inline]
pub fn projected_gravity(q: [f64; 4]) -> [f64; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    [
        -(2.0 * (x * z - w * y)),
        -(2.0 * (y * z + w * x)),
        -(1.0 - 2.0 * (x * x + y * y)),
    ]
}

/// The rotation matrix `R(q)` of a unit w-first quaternion, row-major.
#[inline]
pub fn rotation_matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// A world vector in the body frame of orientation `q`: `R(q)^T u`.
#[inline]
pub fn rotate_to_body(q: [f64; 4], u: [f64; 3]) -> [f64; 3] {
    let m = rotation_matrix(q);
    [
        m[0][0] * u[0] + m[1][0] * u[1] + m[2][0] * u[2],
        m[0][1] * u[0] + m[1][1] * u[1] + m[2][1] * u[2],
        m[0][2] * u[0] + m[1][2] * u[1] + m[2][2] * u[2],
    ]
}

/// A heading frame: the world turned by `yaw` about z. Vectors and orientations are
/// expressed in it by `R_z(yaw)^T` and `q_z(-yaw) (.)`, the frame of the latched stance
/// foot and of the heading-frame velocity commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawFrame {
    s: f64,
    c: f64,
    hs: f64,
    hc: f64,
}

impl YawFrame {
    /// The frame of heading `yaw` (rad).
    #[inline]
    pub fn new(yaw: f64) -> YawFrame {
        let (s, c) = yaw.sin_cos();
        let (hs, hc) = (-yaw / 2.0).sin_cos();
        YawFrame { s, c, hs, hc }
    }

    /// A world vector in this frame: `R_z(yaw)^T v`.
    #[inline]
    pub fn to_local(&self, v: [f64; 3]) -> [f64; 3] {
        let (s, c) = (self.s, self.c);
        [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
    }

    /// A world orientation in this frame: `q_z(-yaw) x` (left-multiplication by the
    /// inverse heading, written out for a pure-z rotation).
    #[inline]
    pub fn quat_to_local(&self, x: &[f64]) -> [f64; 4] {
        let (hs, hc) = (self.hs, self.hc);
        [
            hc * x[0] - hs * x[3],
            hc * x[1] - hs * x[2],
            hc * x[2] + hs * x[1],
            hc * x[3] + hs * x[0],
        ]
    }
}

/// The planar velocity `(v_x, v_y)` of a world velocity in the heading frame of `yaw`,
/// and nothing else: the quantity the velocity commands are tracked in.
#[inline]
pub fn heading_velocity(yaw: f64, v: &[f64]) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}
