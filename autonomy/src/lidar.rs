//! A simulated lidar by `mj_multiRay`: a Mid-360-like pattern (360 degrees of azimuth x a
//! fan of elevations) or a 2-D ring, range-limited, with Gaussian range noise; the robot's
//! own body is excluded.
use mujoco_sys::{Data, Model};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Lidar settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LidarConfig {
    /// Azimuth samples over 360 degrees.
    pub azimuths: usize,
    /// Elevations (degrees), evenly spaced over this range; one value gives a 2-D ring.
    pub elevation_deg: [f64; 2],
    /// Number of elevations.
    pub elevations: usize,
    /// Largest range (m).
    pub max_range: f64,
    /// Range noise standard deviation (m).
    pub noise_std: f64,
    /// Frame rate (Hz).
    pub rate_hz: f64,
}

impl Default for LidarConfig {
    /// A Mid-360-like pattern: 360 x 16 rays over -7..52 degrees, 10 m, 2 cm noise, 10 Hz.
    fn default() -> Self {
        LidarConfig {
            azimuths: 360,
            elevation_deg: [-7.0, 52.0],
            elevations: 16,
            max_range: 10.0,
            noise_std: 0.02,
            rate_hz: 10.0,
        }
    }
}

impl LidarConfig {
    /// A 2-D ring of `azimuths` horizontal rays.
    pub fn planar(azimuths: usize) -> LidarConfig {
        LidarConfig {
            azimuths,
            elevation_deg: [0.0, 0.0],
            elevations: 1,
            ..LidarConfig::default()
        }
    }
}

/// The lidar with its ray directions in the sensor frame.
#[derive(Debug, Clone)]
pub struct Lidar {
    /// Settings.
    pub config: LidarConfig,
    dirs_local: Vec<[f64; 3]>,
    dirs_world: Vec<f64>,
    dist: Vec<f64>,
    geom: Vec<i32>,
}

impl Lidar {
    /// Builds the ray pattern.
    pub fn new(config: LidarConfig) -> Lidar {
        let mut dirs = vec![];
        for e in 0..config.elevations {
            let el = if config.elevations == 1 {
                config.elevation_deg[0]
            } else {
                config.elevation_deg[0]
                    + (config.elevation_deg[1] - config.elevation_deg[0]) * e as f64
                        / (config.elevations - 1) as f64
            }
            .to_radians();
            for a in 0..config.azimuths {
                let az = 2.0 * std::f64::consts::PI * a as f64 / config.azimuths as f64;
                dirs.push([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]);
            }
        }
        let n = dirs.len();
        Lidar {
            config,
            dirs_local: dirs,
            dirs_world: vec![0.0; 3 * n],
            dist: vec![0.0; n],
            geom: vec![0; n],
        }
    }

    /// Rays per frame.
    pub fn num_rays(&self) -> usize {
        self.dirs_local.len()
    }

    /// Casts one frame from `origin` with sensor orientation `rot` (row-major 3x3,
    /// sensor-to-world), skipping `exclude_body`; returns the world points of the hits.
    /// Needs `kinematics` on `data` first.
    #[allow(clippy::too_many_arguments)]
    pub fn scan(
        &mut self,
        model: &Model,
        data: &mut Data,
        origin: [f64; 3],
        rot: [f64; 9],
        exclude_body: i32,
        rng: &mut impl Rng,
        out: &mut Vec<[f64; 3]>,
    ) {
        self.scan_groups(model, data, origin, rot, None, exclude_body, rng, out);
    }

    /// [`Lidar::scan`] seeing only the geoms of the visual groups `groups` flags (all when
    /// `None`): a robot of many bodies keeps its own geoms out of the scan by group.
    #[allow(clippy::too_many_arguments)]
    pub fn scan_groups(
        &mut self,
        model: &Model,
        data: &mut Data,
        origin: [f64; 3],
        rot: [f64; 9],
        groups: Option<[u8; 6]>,
        exclude_body: i32,
        rng: &mut impl Rng,
        out: &mut Vec<[f64; 3]>,
    ) {
        for (k, d) in self.dirs_local.iter().enumerate() {
            for r in 0..3 {
                self.dirs_world[3 * k + r] =
                    rot[3 * r] * d[0] + rot[3 * r + 1] * d[1] + rot[3 * r + 2] * d[2];
            }
        }
        data.multi_ray(
            model,
            origin,
            &self.dirs_world,
            groups,
            true,
            exclude_body,
            &mut self.geom,
            &mut self.dist,
            self.config.max_range,
        );
        out.clear();
        let normal = rand_distr_normal(self.config.noise_std);
        for k in 0..self.dist.len() {
            let d = self.dist[k];
            if d < 0.0 || d > self.config.max_range {
                continue;
            }
            let d = d + normal(rng);
            out.push([
                origin[0] + d * self.dirs_world[3 * k],
                origin[1] + d * self.dirs_world[3 * k + 1],
                origin[2] + d * self.dirs_world[3 * k + 2],
            ]);
        }
    }
}

/// A N(0, std^2) sampler by the Box-Muller transform.
fn rand_distr_normal<R: Rng>(std: f64) -> impl Fn(&mut R) -> f64 {
    move |rng: &mut R| {
        if std == 0.0 {
            return 0.0;
        }
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random();
        std * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}
