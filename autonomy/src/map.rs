//! Robot-centred occupancy map with a confidence filter and hysteresis.
//!
//! The grid is aligned with the world axes and its origin snaps to whole cells around the
//! robot, so following the robot is an exact integer shift of the confidence grid (no
//! interpolation blur). Each frame: points in the height band mark hit cells; the hit map
//! is blurred with an (unnormalized) Gaussian, v; a cell with v > `seen_threshold` gains
//! confidence c += (1 - exp(-beta_up v dt)) (1 - c), any other decays c *= exp(-beta_down dt);
//! a cell is occupied when c >= `occupied_on`, and stays occupied while c >= `occupied_off`.
use serde::{Deserialize, Serialize};

/// Map settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    /// Side length of the square map (m).
    pub size_m: f64,
    /// Cell size (m).
    pub resolution: f64,
    /// Points with z in this band mark cells (m).
    pub height_band: [f64; 2],
    /// Gaussian blur sigma (cells); the kernel spans +-2 sigma.
    pub blur_sigma_cells: f64,
    /// Blurred hit value above which a cell counts as seen occupied.
    pub seen_threshold: f64,
    /// Confidence growth rate (1/s).
    pub beta_up: f64,
    /// Confidence decay rate (1/s).
    pub beta_down: f64,
    /// Confidence to become occupied.
    pub occupied_on: f64,
    /// Confidence to stay occupied.
    pub occupied_off: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            size_m: 8.0,
            resolution: 0.1,
            height_band: [0.05, 1.6],
            blur_sigma_cells: 1.0,
            seen_threshold: 1.0,
            beta_up: 4.0,
            beta_down: 4.0,
            occupied_on: 85.0 / 127.0,
            occupied_off: 64.0 / 127.0,
        }
    }
}

/// Errors of the autonomy configuration.
#[derive(Debug, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ConfigValueError {
    /// Dotted key.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

/// Largest Gaussian blur sigma (cells).
pub const MAX_BLUR_SIGMA_CELLS: f64 = 10.0;

/// Largest map side in cells (a million cells; the Poisson grid is as large per slice).
pub const MAX_CELLS_PER_SIDE: usize = 1000;

impl MapConfig {
    /// Checks ranges (the error names the key); a map of more than [`MAX_CELLS_PER_SIDE`] cells a side is refused
    /// before anything is allocated.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        let bad = |key: &str, message: String| ConfigValueError {
            key: format!("map.{key}"),
            message,
        };
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(bad(
                "resolution",
                format!("must be > 0, got {}", self.resolution),
            ));
        }
        if !(self.size_m.is_finite() && self.size_m >= 10.0 * self.resolution) {
            return Err(bad(
                "size_m",
                format!("must span at least 10 cells, got {}", self.size_m),
            ));
        }
        let cells = self.size_m / self.resolution;
        if cells > MAX_CELLS_PER_SIDE as f64 {
            return Err(bad(
                "size_m",
                format!(
                    "{} m at {} m cells is {cells:.0} cells a side, at most {MAX_CELLS_PER_SIDE}",
                    self.size_m, self.resolution
                ),
            ));
        }
        if self.height_band[0] >= self.height_band[1] {
            return Err(bad(
                "height_band",
                "lower bound must be below the upper".into(),
            ));
        }
        if !(0.0 < self.occupied_off
            && self.occupied_off <= self.occupied_on
            && self.occupied_on < 1.0)
        {
            return Err(bad(
                "occupied_on",
                "need 0 < occupied_off <= occupied_on < 1".into(),
            ));
        }
        // The blur kernel spans +-2 sigma cells: a bound keeps it a few dozen taps.
        if !(0.0..=MAX_BLUR_SIGMA_CELLS).contains(&self.blur_sigma_cells) {
            return Err(bad(
                "blur_sigma_cells",
                format!(
                    "must be in [0, {MAX_BLUR_SIGMA_CELLS}], got {}",
                    self.blur_sigma_cells
                ),
            ));
        }
        for (key, rate) in [("beta_up", self.beta_up), ("beta_down", self.beta_down)] {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(bad(key, format!("must be finite and > 0, got {rate}")));
            }
        }
        Ok(())
    }

    /// Cells per side (rounded to an even number, which the red-black solver needs).
    pub fn cells(&self) -> usize {
        ((self.size_m / self.resolution).round() as usize).div_ceil(2) * 2
    }
}

/// A square grid placed in the world: cell (i, j) has its centre at
/// (origin.0 + i res, origin.1 + j res); storage is row-major in j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFrame {
    /// Cells per side.
    pub n: usize,
    /// Cell size (m).
    pub res: f64,
    /// Integer cell coordinates of cell (0, 0) in the world lattice.
    pub origin_cell: (i64, i64),
}

impl GridFrame {
    /// World position of the centre of cell (i, j).
    pub fn center(&self, i: usize, j: usize) -> (f64, f64) {
        (
            (self.origin_cell.0 + i as i64) as f64 * self.res,
            (self.origin_cell.1 + j as i64) as f64 * self.res,
        )
    }
    /// Fractional cell coordinates of a world point.
    pub fn to_cell(&self, x: f64, y: f64) -> (f64, f64) {
        (
            x / self.res - self.origin_cell.0 as f64,
            y / self.res - self.origin_cell.1 as f64,
        )
    }
    /// The frame centred on (x, y).
    pub fn centred(n: usize, res: f64, x: f64, y: f64) -> GridFrame {
        let half = (n / 2) as i64;
        GridFrame {
            n,
            res,
            origin_cell: (
                (x / res).round() as i64 - half,
                (y / res).round() as i64 - half,
            ),
        }
    }
}

/// An n x n row-major grid moved by whole cells: cell (i, j) of the result is cell
/// (i + di, j + dj) of `old`, default where that falls outside.
pub fn shift_grid<T: Copy + Default>(old: &[T], n: usize, di: i64, dj: i64) -> Vec<T> {
    let mut out = vec![T::default(); n * n];
    for j in 0..n {
        let oj = j as i64 + dj;
        if oj < 0 || oj >= n as i64 {
            continue;
        }
        for i in 0..n {
            let oi = i as i64 + di;
            if oi >= 0 && oi < n as i64 {
                out[j * n + i] = old[oj as usize * n + oi as usize];
            }
        }
    }
    out
}

/// The occupancy map.
#[derive(Debug, Clone)]
pub struct OccupancyMap {
    /// Settings.
    pub config: MapConfig,
    /// Where the grid is.
    pub frame: GridFrame,
    /// Confidence per cell, in [0, 1].
    pub confidence: Vec<f32>,
    /// Occupancy per cell.
    pub occupied: Vec<bool>,
    hits: Vec<f32>,
    blur_tmp: Vec<f32>,
    kernel: Vec<f32>,
}

impl OccupancyMap {
    /// An empty map centred on (x, y).
    pub fn new(config: MapConfig, x: f64, y: f64) -> Result<OccupancyMap, ConfigValueError> {
        config.validate()?;
        let n = config.cells();
        let r = (2.0 * config.blur_sigma_cells).ceil() as i64;
        let kernel = (-r..=r)
            .map(|k| {
                if config.blur_sigma_cells == 0.0 {
                    1.0
                } else {
                    (-(k * k) as f64 / (2.0 * config.blur_sigma_cells.powi(2))).exp() as f32
                }
            })
            .collect();
        Ok(OccupancyMap {
            frame: GridFrame::centred(n, config.resolution, x, y),
            confidence: vec![0.0; n * n],
            occupied: vec![false; n * n],
            hits: vec![0.0; n * n],
            blur_tmp: vec![0.0; n * n],
            kernel,
            config,
        })
    }

    /// Moves the grid to stay centred on (x, y): an integer shift of the confidence.
    pub fn recentre(&mut self, x: f64, y: f64) {
        let n = self.frame.n;
        let new = GridFrame::centred(n, self.frame.res, x, y);
        let (di, dj) = (
            new.origin_cell.0 - self.frame.origin_cell.0,
            new.origin_cell.1 - self.frame.origin_cell.1,
        );
        if di == 0 && dj == 0 {
            return;
        }
        self.confidence = shift_grid(&self.confidence, n, di, dj);
        self.occupied = shift_grid(&self.occupied, n, di, dj);
        self.frame = new;
    }

    /// Folds one lidar frame (world points) taken over `dt` seconds into the map.
    pub fn update(&mut self, points: &[[f64; 3]], dt: f64) {
        let n = self.frame.n;
        self.hits.iter_mut().for_each(|h| *h = 0.0);
        let [zlo, zhi] = self.config.height_band;
        for p in points {
            if p[2] <= zlo || p[2] >= zhi {
                continue;
            }
            let (ci, cj) = self.frame.to_cell(p[0], p[1]);
            let (i, j) = (ci.round(), cj.round());
            if i >= 0.0 && j >= 0.0 && (i as usize) < n && (j as usize) < n {
                self.hits[j as usize * n + i as usize] = 1.0;
            }
        }
        self.blur();
        let decay = (-self.config.beta_down * dt).exp() as f32;
        for k in 0..n * n {
            let v = self.hits[k];
            let c = &mut self.confidence[k];
            if v as f64 > self.config.seen_threshold {
                *c += (1.0 - (-self.config.beta_up * v as f64 * dt).exp() as f32) * (1.0 - *c);
            } else {
                *c *= decay;
            }
            let c = *c as f64;
            self.occupied[k] =
                c >= self.config.occupied_on || (self.occupied[k] && c >= self.config.occupied_off);
        }
    }

    /// Separable blur of `hits` in place (unnormalized kernel: an isolated hit gives 1 at
    /// its own cell, a solid row of hits gives about sqrt(2 pi) sigma).
    fn blur(&mut self) {
        let n = self.frame.n;
        let r = (self.kernel.len() / 2) as i64;
        for j in 0..n {
            for i in 0..n {
                let mut s = 0.0;
                for (k, w) in self.kernel.iter().enumerate() {
                    let ii = i as i64 + k as i64 - r;
                    if ii >= 0 && ii < n as i64 {
                        s += w * self.hits[j * n + ii as usize];
                    }
                }
                self.blur_tmp[j * n + i] = s;
            }
        }
        for j in 0..n {
            for i in 0..n {
                let mut s = 0.0;
                for (k, w) in self.kernel.iter().enumerate() {
                    let jj = j as i64 + k as i64 - r;
                    if jj >= 0 && jj < n as i64 {
                        s += w * self.blur_tmp[jj as usize * n + i];
                    }
                }
                self.hits[j * n + i] = s;
            }
        }
    }

    /// Whether the cell holding world point (x, y) is occupied (false off the grid).
    pub fn is_occupied_at(&self, x: f64, y: f64) -> bool {
        let (ci, cj) = self.frame.to_cell(x, y);
        let (i, j) = (ci.round(), cj.round());
        let n = self.frame.n as f64;
        i >= 0.0
            && j >= 0.0
            && i < n
            && j < n
            && self.occupied[j as usize * self.frame.n + i as usize]
    }
}
