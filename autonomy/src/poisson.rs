//! The Poisson safety function h(x, y, yaw) on the occupancy grid.
//!
//! For each of `yaw_slices` headings psi_q = q pi / Q (the robot footprint is an ellipse,
//! symmetric under a half turn, so [0, pi) covers every heading), the occupied cells are
//! inflated by the footprint rotated to psi_q (a Minkowski sum), and
//!
//!   Laplacian(h) = f  on the grid,   h = 0 on free cells touching the inflated obstacles
//!                                    and on the map border.
//!
//! With the "average flux" forcing f = -P / A_free on free cells and +P_c / A_c on
//! occupied cells (P: length of the Dirichlet boundary, A: area), the divergence theorem
//! makes the mean outward slope on the boundary 1, so h reads as a smooth distance in
//! metres; by the maximum principle h > 0 in free space and h < 0 inside obstacles.
//! The 5-point discretization is solved by red-black SOR, warm-started from the previous
//! frame's solution shifted with the map; slices are independent and run in parallel.
use crate::map::{GridFrame, OccupancyMap};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The band along the grid's edge (m) where h is held down by the border's h = 0 (it
/// rises from the edge at about 1 m/m, like the distance it stands for): the detour and
/// the final approach's goal line look no further than this inside the edge.
pub const BORDER_BAND_M: f64 = 1.0;

/// Solver settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoissonConfig {
    /// Yaw slices over [0, pi).
    pub yaw_slices: usize,
    /// Footprint length along the robot's x (m).
    pub footprint_length: f64,
    /// Footprint width along the robot's y (m).
    pub footprint_width: f64,
    /// Inflation of the footprint ellipse's semi-axes.
    pub inflation: f64,
    /// SOR relaxation factor.
    pub omega: f64,
    /// Most sweeps per solve.
    pub max_sweeps: usize,
    /// Stop when the RMS update of a sweep falls below this (m).
    pub tolerance: f64,
    /// Half-width in cells of the central differences for the x-y gradient.
    pub gradient_cells: usize,
}

impl Default for PoissonConfig {
    fn default() -> Self {
        PoissonConfig {
            yaw_slices: 6,
            footprint_length: 0.4,
            footprint_width: 0.55,
            inflation: 1.35,
            omega: 1.9,
            max_sweeps: 30,
            tolerance: 1e-4,
            gradient_cells: 2,
        }
    }
}

/// How the right-hand side f is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Forcing {
    /// f = -P/A_free in free space, +P_c/A_c in obstacles (h in metres).
    AverageFlux,
    /// A constant f in free space (and -f in obstacles), for tests against closed forms.
    Constant(f64),
}

/// Statistics of the last solve.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SolveStats {
    /// Largest number of sweeps any slice needed.
    pub max_sweeps: usize,
    /// Largest final RMS sweep update over the slices (m).
    pub final_update: f64,
}

/// One yaw slice in red-black layout: cell (i, j) with (i + j) even is red and lives at
/// `red[j * n/2 + i/2]`, the others at `black[j * n/2 + i/2]`. Each colour's row is then a
/// contiguous run whose neighbours are contiguous runs of the other colour, so the SOR
/// inner loop vectorizes. `mask` is 0 on Dirichlet cells, 1 elsewhere; `rhs` = res^2 f / 4.
#[derive(Debug, Clone)]
struct Slice {
    red: Vec<f32>,
    black: Vec<f32>,
    mask_red: Vec<f32>,
    mask_black: Vec<f32>,
    rhs_red: Vec<f32>,
    rhs_black: Vec<f32>,
}

impl Slice {
    fn new(n: usize) -> Slice {
        let h = n * n / 2;
        Slice {
            red: vec![0.0; h],
            black: vec![0.0; h],
            mask_red: vec![0.0; h],
            mask_black: vec![0.0; h],
            rhs_red: vec![0.0; h],
            rhs_black: vec![0.0; h],
        }
    }
    #[inline]
    fn get(&self, n: usize, i: usize, j: usize) -> f32 {
        let k = j * (n / 2) + i / 2;
        if (i + j).is_multiple_of(2) {
            self.red[k]
        } else {
            self.black[k]
        }
    }
    fn to_full(&self, n: usize) -> Vec<f32> {
        let mut out = vec![0.0; n * n];
        for j in 0..n {
            for i in 0..n {
                out[j * n + i] = self.get(n, i, j);
            }
        }
        out
    }
    fn set_full(&mut self, n: usize, full: &[f32]) {
        for j in 0..n {
            for i in 0..n {
                let k = j * (n / 2) + i / 2;
                if (i + j).is_multiple_of(2) {
                    self.red[k] = full[j * n + i];
                } else {
                    self.black[k] = full[j * n + i];
                }
            }
        }
    }
}

/// The safety function over all slices.
#[derive(Debug, Clone)]
pub struct PoissonSafety {
    /// Settings.
    pub config: PoissonConfig,
    /// Grid placement of the current solution.
    pub frame: GridFrame,
    slices: Vec<Slice>,
    stencils: Vec<Vec<(i32, i32)>>,
    /// Statistics of the last solve.
    pub stats: SolveStats,
}

fn ellipse_stencil(a: f64, b: f64, psi: f64, res: f64) -> Vec<(i32, i32)> {
    let r = (a.max(b) / res).ceil() as i32 + 1;
    let (s, c) = psi.sin_cos();
    let mut out = vec![];
    for dj in -r..=r {
        for di in -r..=r {
            let (x, y) = (di as f64 * res, dj as f64 * res);
            // Into the robot frame.
            let (xr, yr) = (c * x + s * y, -s * x + c * y);
            if (xr / a).powi(2) + (yr / b).powi(2) <= 1.0 {
                out.push((di, dj));
            }
        }
    }
    out
}

impl PoissonSafety {
    /// A solver for maps with `frame`'s size.
    pub fn new(config: PoissonConfig, frame: GridFrame) -> PoissonSafety {
        let n2 = frame.n * frame.n;
        let a = config.inflation * config.footprint_length / 2.0;
        let b = config.inflation * config.footprint_width / 2.0;
        let q = config.yaw_slices.max(1);
        let stencils = (0..q)
            .map(|k| ellipse_stencil(a, b, k as f64 * std::f64::consts::PI / q as f64, frame.res))
            .collect();
        assert!(
            frame.n.is_multiple_of(2) && frame.n >= 4,
            "the grid needs an even number of cells per side"
        );
        let _ = n2;
        PoissonSafety {
            slices: vec![Slice::new(frame.n); q],
            config,
            frame,
            stencils,
            stats: SolveStats::default(),
        }
    }

    /// Solves for the map's current occupancy, warm-started from the last solution.
    pub fn solve(&mut self, map: &OccupancyMap, forcing: Forcing) -> SolveStats {
        self.shift_to(map.frame);
        let n = self.frame.n;
        let res = self.frame.res as f32;
        let cfg = &self.config;
        let occ = &map.occupied;
        let results: Vec<(usize, f64)> = self
            .slices
            .par_iter_mut()
            .zip(self.stencils.par_iter())
            .map(|(slice, stencil)| {
                let inflated = dilate(occ, n, stencil);
                setup_slice(slice, &inflated, n, res, forcing);
                sor(
                    slice,
                    n,
                    res,
                    cfg.omega as f32,
                    cfg.max_sweeps,
                    cfg.tolerance,
                )
            })
            .collect();
        self.stats = SolveStats {
            max_sweeps: results.iter().map(|r| r.0).max().unwrap_or(0),
            final_update: results.iter().map(|r| r.1).fold(0.0, f64::max),
        };
        self.stats
    }

    /// Moves the stored solutions with the map (integer shift), so the next solve starts
    /// from the last one where the two overlap.
    fn shift_to(&mut self, frame: GridFrame) {
        let (di, dj) = (
            frame.origin_cell.0 - self.frame.origin_cell.0,
            frame.origin_cell.1 - self.frame.origin_cell.1,
        );
        let n = frame.n;
        if (di, dj) != (0, 0) {
            for s in &mut self.slices {
                let new = crate::map::shift_grid(&s.to_full(n), n, di, dj);
                s.set_full(n, &new);
            }
        }
        self.frame = frame;
    }

    /// Number of yaw slices.
    pub fn num_slices(&self) -> usize {
        self.slices.len()
    }

    /// h on the grid of slice `q` (row-major in j).
    pub fn slice_values(&self, q: usize) -> Vec<f32> {
        self.slices[q].to_full(self.frame.n)
    }

    fn cell_value(&self, q: usize, i: i64, j: i64) -> f64 {
        let n = self.frame.n as i64;
        let (ic, jc) = (i.clamp(0, n - 1), j.clamp(0, n - 1));
        self.slices[q].get(self.frame.n, ic as usize, jc as usize) as f64
    }

    fn bilinear(&self, q: usize, ci: f64, cj: f64) -> f64 {
        let (i0, j0) = (ci.floor(), cj.floor());
        let (ti, tj) = (ci - i0, cj - j0);
        let (i0, j0) = (i0 as i64, j0 as i64);
        let v00 = self.cell_value(q, i0, j0);
        let v10 = self.cell_value(q, i0 + 1, j0);
        let v01 = self.cell_value(q, i0, j0 + 1);
        let v11 = self.cell_value(q, i0 + 1, j0 + 1);
        (1.0 - tj) * ((1.0 - ti) * v00 + ti * v10) + tj * ((1.0 - ti) * v01 + ti * v11)
    }

    /// h at a world pose, interpolated in (x, y, yaw); off the grid, minus the distance to it.
    pub fn value(&self, x: f64, y: f64, yaw: f64) -> f64 {
        let (ci, cj) = self.frame.to_cell(x, y);
        let n = self.frame.n as f64;
        let off = (-ci).max(ci - (n - 1.0)).max(-cj).max(cj - (n - 1.0));
        if off > 0.0 {
            return -off * self.frame.res;
        }
        let q = self.slices.len();
        let s = wrap_pi(yaw) / std::f64::consts::PI * q as f64;
        let q0 = s.floor();
        let t = s - q0;
        let q0 = (q0 as i64).rem_euclid(q as i64) as usize;
        let q1 = (q0 + 1) % q;
        (1.0 - t) * self.bilinear(q0, ci, cj) + t * self.bilinear(q1, ci, cj)
    }

    /// Whether (x, y) lies at least [`BORDER_BAND_M`] inside the grid's edge, where h
    /// tells of the obstacles rather than of the border's h = 0.
    pub fn in_reach(&self, x: f64, y: f64) -> bool {
        let (ci, cj) = self.frame.to_cell(x, y);
        let band = BORDER_BAND_M / self.frame.res;
        let hi = self.frame.n as f64 - 1.0 - band;
        ci >= band && cj >= band && ci <= hi && cj <= hi
    }

    /// The smallest h on the segment from `a` to `b` at heading `yaw`, sampled every grid
    /// cell from `a` and only as far as the map reaches ([`PoissonSafety::in_reach`]: past
    /// it h falls to the border's 0, and off the grid [`PoissonSafety::value`] reads
    /// negative); `INFINITY` when no sample is in reach.
    pub fn min_along(&self, a: [f64; 2], b: [f64; 2], yaw: f64) -> f64 {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        let steps = (len / self.frame.res).ceil().max(1.0) as usize;
        let mut m = f64::INFINITY;
        for k in 0..=steps {
            let s = k as f64 / steps as f64;
            let (x, y) = (a[0] + s * dx, a[1] + s * dy);
            if !self.in_reach(x, y) {
                break;
            }
            m = m.min(self.value(x, y, yaw));
        }
        m
    }

    /// h and its gradient (dh/dx, dh/dy, dh/dyaw) at a world pose; central differences of
    /// +-`gradient_cells` cells in x, y and of one slice in yaw.
    pub fn value_and_gradient(&self, x: f64, y: f64, yaw: f64) -> (f64, [f64; 3]) {
        let h = self.value(x, y, yaw);
        let d = self.config.gradient_cells.max(1) as f64 * self.frame.res;
        let dpsi = std::f64::consts::PI / self.slices.len() as f64;
        let gx = (self.value(x + d, y, yaw) - self.value(x - d, y, yaw)) / (2.0 * d);
        let gy = (self.value(x, y + d, yaw) - self.value(x, y - d, yaw)) / (2.0 * d);
        let gpsi = (self.value(x, y, yaw + dpsi) - self.value(x, y, yaw - dpsi)) / (2.0 * dpsi);
        (h, [gx, gy, gpsi])
    }
}

/// Maps a heading onto [0, pi) (the footprint's half-turn symmetry).
fn wrap_pi(a: f64) -> f64 {
    a.rem_euclid(std::f64::consts::PI)
}

fn dilate(occ: &[bool], n: usize, stencil: &[(i32, i32)]) -> Vec<bool> {
    let mut out = vec![false; n * n];
    for j in 0..n {
        for i in 0..n {
            if !occ[j * n + i] {
                continue;
            }
            for &(di, dj) in stencil {
                let (ii, jj) = (i as i64 + di as i64, j as i64 + dj as i64);
                if ii >= 0 && jj >= 0 && (ii as usize) < n && (jj as usize) < n {
                    out[jj as usize * n + ii as usize] = true;
                }
            }
        }
    }
    out
}

fn setup_slice(s: &mut Slice, inflated: &[bool], n: usize, res: f32, forcing: Forcing) {
    // Cells within one cell (8-neighbourhood) of an inflated cell: a separable 3x3 dilation.
    let mut rows = vec![false; n * n];
    for j in 0..n {
        for i in 0..n {
            let k = j * n + i;
            rows[k] = inflated[k] || (i > 0 && inflated[k - 1]) || (i + 1 < n && inflated[k + 1]);
        }
    }
    let mut dirichlet = vec![false; n * n];
    let (mut boundary_cells, mut free_cells, mut occ_cells) = (0usize, 0usize, 0usize);
    for j in 0..n {
        for i in 0..n {
            let k = j * n + i;
            let near = rows[k] || (j > 0 && rows[k - n]) || (j + 1 < n && rows[k + n]);
            let border = i == 0 || j == 0 || i == n - 1 || j == n - 1;
            let touches = !inflated[k] && near;
            dirichlet[k] = border || touches;
            if touches {
                boundary_cells += 1;
            }
            if !dirichlet[k] {
                if inflated[k] {
                    occ_cells += 1;
                } else {
                    free_cells += 1;
                }
            }
        }
    }
    let (f_free, f_occ) = match forcing {
        Forcing::Constant(f) => (f as f32, -f as f32),
        Forcing::AverageFlux => {
            let a = res * res;
            let perimeter = boundary_cells as f32 * res + 4.0 * (n as f32 - 1.0) * res;
            let obstacle_perimeter = boundary_cells as f32 * res;
            (
                -perimeter / (free_cells.max(1) as f32 * a),
                if occ_cells > 0 {
                    obstacle_perimeter / (occ_cells as f32 * a)
                } else {
                    0.0
                },
            )
        }
    };
    let w = n / 2;
    for j in 0..n {
        for i in 0..n {
            let k = j * n + i;
            let f = if dirichlet[k] {
                0.0
            } else if inflated[k] {
                f_occ
            } else {
                f_free
            };
            let m = if dirichlet[k] { 0.0 } else { 1.0 };
            let kk = j * w + i / 2;
            if (i + j).is_multiple_of(2) {
                s.mask_red[kk] = m;
                s.rhs_red[kk] = 0.25 * res * res * f;
                if dirichlet[k] {
                    s.red[kk] = 0.0;
                }
            } else {
                s.mask_black[kk] = m;
                s.rhs_black[kk] = 0.25 * res * res * f;
                if dirichlet[k] {
                    s.black[kk] = 0.0;
                }
            }
        }
    }
}

/// Relaxes one colour's row j: `dst` cells take their four neighbours from `src`.
/// `p` is the column offset of `dst`'s cells in this row (cell i = 2r + p). Written as
/// zipped slices without a reduction so that the compiler vectorizes it; with `track`, the
/// squared updates are summed as well (used every few sweeps for the stopping test).
#[allow(clippy::too_many_arguments)]
#[inline]
fn relax_row(
    dst: &mut [f32],
    src: &[f32],
    mask: &[f32],
    rhs: &[f32],
    j: usize,
    w: usize,
    p: usize,
    omega: f32,
    track: bool,
) -> f64 {
    let row = j * w;
    let up = &src[row + w..row + 2 * w];
    let down = &src[row - w..row];
    let mid = &src[row..row + w];
    let d = &mut dst[row..row + w];
    let m = &mask[row..row + w];
    let q = &rhs[row..row + w];
    // p = 0: cells r = 1..w, west = mid[r-1], east = mid[r]; p = 1: r = 0..w-1, west =
    // mid[r], east = mid[r+1].
    let (r0, r1) = if p == 0 { (1, w) } else { (0, w - 1) };
    // The same neighbour runs for both offsets; only the range of cells differs.
    let (west, east) = (&mid[0..w - 1], &mid[1..w]);
    let it = d[r0..r1]
        .iter_mut()
        .zip(&m[r0..r1])
        .zip(&q[r0..r1])
        .zip(&up[r0..r1])
        .zip(&down[r0..r1])
        .zip(west.iter().zip(east));
    if track {
        let mut sq = 0.0f64;
        for (((((h, m), q), u), dn), (we, ea)) in it {
            let delta = m * omega * (0.25 * (we + ea + u + dn) - q - *h);
            *h += delta;
            sq += (delta * delta) as f64;
        }
        sq
    } else {
        for (((((h, m), q), u), dn), (we, ea)) in it {
            *h += m * omega * (0.25 * (we + ea + u + dn) - q - *h);
        }
        0.0
    }
}

/// Red-black SOR; returns (sweeps used, final RMS update).
fn sor(
    s: &mut Slice,
    n: usize,
    _res: f32,
    omega: f32,
    max_sweeps: usize,
    tol: f64,
) -> (usize, f64) {
    let w = n / 2;
    let mut last = f64::INFINITY;
    for sweep in 1..=max_sweeps {
        // The stopping test every 5 sweeps and on the last one.
        let track = sweep % 5 == 0 || sweep == max_sweeps;
        let mut sq = 0.0f64;
        for j in 1..n - 1 {
            // Red cells of row j start at column j % 2.
            sq += relax_row(
                &mut s.red,
                &s.black,
                &s.mask_red,
                &s.rhs_red,
                j,
                w,
                j % 2,
                omega,
                track,
            );
        }
        for j in 1..n - 1 {
            sq += relax_row(
                &mut s.black,
                &s.red,
                &s.mask_black,
                &s.rhs_black,
                j,
                w,
                (j + 1) % 2,
                omega,
                track,
            );
        }
        if track {
            last = (sq / (n * n) as f64).sqrt();
            if last < tol {
                return (sweep, last);
            }
        }
    }
    (max_sweeps, last)
}
