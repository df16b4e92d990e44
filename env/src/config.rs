//! Typed configuration of the robot and the simulator, read from TOML.
//!
//! Every struct rejects unknown keys, and [`RobotConfig::validate`] checks ranges, so a
//! typo or a bad value is an error that names the file and the key.
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Errors of reading or checking a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("config {path}: {source}")]
    Io {
        /// File path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type (toml names the line and key).
    #[error("config {path}: {message}")]
    Parse {
        /// File path.
        path: PathBuf,
        /// toml's message, with line, column and key.
        message: String,
    },
    /// A value outside its valid range.
    #[error("config {path}: key `{key}`: {message}")]
    Invalid {
        /// File path (or `<memory>`).
        path: PathBuf,
        /// Dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// `v` as a reader would write it in a message: `1e308`, not three hundred digits, and
/// `1e-6` for the very small.
pub fn short_number(v: f64) -> String {
    if v.is_finite() && (v.abs() >= 1e6 || (v != 0.0 && v.abs() < 1e-4)) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Reads a TOML file into `T`, naming the file in any error.
pub fn load_toml<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_toml(&text, path)
}

/// Parses TOML text into `T`; `origin` names the source in errors.
pub fn parse_toml<T: for<'de> Deserialize<'de>>(
    text: &str,
    origin: &Path,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: origin.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// The dotted key (`contact.corner_xy[0][0]`) and value of the first NaN or infinite number
/// in a TOML document, if any. TOML writes `nan` and `inf` as floats, and no config value of
/// chase may be one, so every config loader refuses them here, whatever the key.
pub fn first_non_finite(table: &toml::Table) -> Option<(String, f64)> {
    fn walk(v: &toml::Value, key: &mut String) -> Option<(String, f64)> {
        match v {
            toml::Value::Float(x) if !x.is_finite() => Some((key.clone(), *x)),
            toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
                let n = key.len();
                if !key.is_empty() {
                    key.push('.');
                }
                key.push_str(k);
                let r = walk(v, key);
                key.truncate(n);
                r
            }),
            toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, v)| {
                let n = key.len();
                key.push_str(&format!("[{i}]"));
                let r = walk(v, key);
                key.truncate(n);
                r
            }),
            _ => None,
        }
    }
    walk(&toml::Value::Table(table.clone()), &mut String::new())
}

/// [`first_non_finite`] as a [`ConfigError::Invalid`] naming the file and key.
fn check_finite(table: &toml::Table, path: &Path) -> Result<(), ConfigError> {
    match first_non_finite(table) {
        Some((key, v)) => Err(ConfigError::Invalid {
            path: path.to_path_buf(),
            key,
            message: format!("{v} is not a finite number"),
        }),
        None => Ok(()),
    }
}

/// A TOML file as a table with its `base` chain merged in (at most 8 deep).
fn load_overlay(path: &Path, depth: usize) -> Result<toml::Table, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut table: toml::Table = parse_toml(&text, path)?;
    let Some(base) = table.remove("base") else {
        return Ok(table);
    };
    let invalid = |message: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        key: "base".into(),
        message,
    };
    let base = base
        .as_str()
        .ok_or_else(|| invalid("must be a path string".into()))?;
    if depth >= 8 {
        return Err(invalid("more than 8 nested bases (a cycle?)".into()));
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    // The base must be a file: "" or a folder named the overlay's folder (an I/O error
    // on a directory, naming neither the overlay nor its key).
    if !base_path.is_file() {
        return Err(invalid(format!(
            "{base:?} ({}) is not a file",
            base_path.display()
        )));
    }
    let mut merged = load_overlay(&base_path, depth + 1)?;
    merge_tables(&mut merged, table);
    Ok(merged)
}

/// Merges `over` into `base`: tables key by key, any other value replaced.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Root of the repository (where `configs/` and `.deps/` live).
pub fn repo_root() -> PathBuf {
    if let Some(dir) = std::env::var_os("CHASE_ROOT") {
        return PathBuf::from(dir);
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("env crate sits in the workspace")
        .to_path_buf()
}

/// Resolves a path written inside a config file or a run record (`library = ...`,
/// `robot = ...`, `model_file = ...`): absolute as is; relative, the working directory's
/// file when it has one, else the repository root's, so the committed configs and
/// checkpoints work from any working directory and a library written by `chase retarget`
/// in the working directory is found. When neither has the file the path is named against
/// the working directory. (A robot config's `base = ...` overlay is relative to the file
/// that names it, not resolved here.)
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_absolute() {
        return path.to_path_buf();
    }
    let here = in_working_dir(path);
    if here.exists() {
        return here;
    }
    let root = repo_root().join(path);
    if root.exists() {
        root
    } else {
        here
    }
}

/// The one rule for every path given on the command line (a config, library, robot
/// config, course, policy or run folder). Absolute as is; relative, against the working
/// directory, as a shell user expects, and made absolute so an error names the file that
/// was looked for. `default` is the flag's default value: when `given` is that default
/// (left out, or typed as is) and the working directory has no such file, the repository
/// root's is taken instead, so `chase train` with no arguments works from any folder. Any
/// other path never falls back.
pub fn cli_path(given: &Path, default: Option<&str>) -> PathBuf {
    if given.is_absolute() {
        return given.to_path_buf();
    }
    let here = in_working_dir(given);
    if default.is_some_and(|d| Path::new(d) == given) && !here.exists() {
        let root = repo_root().join(given);
        if root.exists() {
            return root;
        }
    }
    here
}

/// `path` against the working directory (unchanged if the working directory is unknown).
fn in_working_dir(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// The robot: which file, which joints, PD, pose, collision set and simulator options.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The upstream MJCF (mjlab's 29-DoF G1).
    pub model_file: PathBuf,
    /// Joints removed from the tree.
    pub welded_joints: Vec<String>,
    /// Drop the visual mesh geoms and mesh assets.
    pub strip_visual_meshes: bool,
    /// Keep the upstream model's sensors (IMU, accelerometer, subtree momentum). They cost
    /// time every step; observations are computed from the state without them.
    pub keep_sensors: bool,
    /// Body perturbed by torso mass / CoM randomization.
    pub torso_body: String,
    /// Pelvis height of the default pose (m).
    pub base_height: f64,
    /// Joint PD.
    pub pd: PdConfig,
    /// Default joint angles (rad) by joint name; unlisted joints are 0.
    pub default_pose: BTreeMap<String, f64>,
    /// Contact geometry.
    pub collision: CollisionConfig,
    /// Simulator options.
    pub sim: SimOptions,
}

/// Joint PD from armature, natural frequency and damping ratio.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PdConfig {
    /// f in K = A (2 pi f)^2 (Hz).
    pub natural_frequency_hz: f64,
    /// zeta in D = 2 zeta A (2 pi f).
    pub damping_ratio: f64,
    /// Multiplies K and D.
    pub gain_scale: f64,
    /// s = factor * effort / K.
    pub action_scale_factor: f64,
    /// Motor groups.
    pub groups: Vec<MotorGroup>,
}

/// Joints that share one motor type.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MotorGroup {
    /// Label.
    pub name: String,
    /// Joint names.
    pub joints: Vec<String>,
    /// Reflected rotor inertia (kg m^2).
    pub armature: f64,
    /// Effort limit (N m).
    pub effort: f64,
    /// Velocity limit (rad/s).
    pub velocity_limit: f64,
}

/// Foot collision model.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FootCollision {
    /// Four spheres per sole.
    CornerSpheres,
    /// mjlab's seven capsules per sole.
    Capsules,
}

/// Which robot geoms collide with each other (the floor and obstacles always collide with
/// every robot collision geom).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SelfCollision {
    /// None: robot geoms touch only the world (the model before self-collision).
    #[default]
    None,
    /// Each leg's geoms (hip, thigh, shin, knee brace, foot) against the other leg's.
    Legs,
    /// mjlab's `FULL_COLLISION`: every robot collision geom against every other (MuJoCo
    /// drops parent-child pairs), condim 1 off the feet.
    All,
}

/// The largest accepted `collision.foot_friction` (the range is `(0, MAX_FOOT_FRICTION]`).
pub const MAX_FOOT_FRICTION: f64 = 10.0;

/// Contact geometry of the robot.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CollisionConfig {
    /// Foot model.
    pub feet: FootCollision,
    /// Sole corners (x, y) in the ankle-roll frame, for `corner-spheres`.
    pub corner_xy: Vec<[f64; 2]>,
    /// Corner sphere centre height in the ankle-roll frame.
    pub corner_z: f64,
    /// Corner sphere radius.
    pub corner_radius: f64,
    /// Sliding friction of the feet (they have contact priority over the floor).
    pub foot_friction: f64,
    /// Keep the non-foot collision geoms as frictionless floor contacts.
    pub fall_contacts: bool,
    /// Robot-robot contacts (default none). With corner-sphere feet, mjlab's seven foot
    /// capsules are kept as self-collision-only geoms, so a foot has its volume against the
    /// other leg.
    #[serde(default)]
    pub self_collision: SelfCollision,
}

/// Numerical integrator (`mjtIntegrator`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Semi-implicit Euler.
    Euler,
    /// Runge-Kutta 4.
    Rk4,
    /// Implicit in velocity, full derivatives.
    Implicit,
    /// Implicit in velocity without the Coriolis terms (cheap, stable with stiff damping).
    Implicitfast,
}

/// Constraint solver (`mjtSolver`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// Projected Gauss-Seidel.
    Pgs,
    /// Conjugate gradient.
    Cg,
    /// Newton.
    Newton,
}

/// Friction cone (`mjtCone`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Cone {
    /// Pyramidal approximation.
    Pyramidal,
    /// Exact elliptic cone.
    Elliptic,
}

/// Simulator options that the sim-to-sim suite varies.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimOptions {
    /// Physics timestep (s).
    pub timestep: f64,
    /// Integrator.
    pub integrator: Integrator,
    /// Constraint solver.
    pub solver: Solver,
    /// Maximum solver iterations.
    pub iterations: i32,
    /// Maximum line-search iterations.
    pub ls_iterations: i32,
    /// Friction cone.
    pub cone: Cone,
    /// Ratio of frictional to normal constraint impedance.
    pub impratio: f64,
}

impl RobotConfig {
    /// The default robot, `configs/robot/g1.toml`.
    pub fn default_path() -> PathBuf {
        repo_root().join("configs/robot/g1.toml")
    }

    /// Reads and validates a robot config. A file with a top-level `base = "other.toml"`
    /// (relative to the file) is an overlay: its tables are merged key by key over the
    /// base's (a value in the overlay replaces the base's), so a variant states only what it
    /// changes.
    pub fn load(path: &Path) -> Result<RobotConfig, ConfigError> {
        let table = load_overlay(path, 0)?;
        check_finite(&table, path)?;
        let cfg = RobotConfig::deserialize(toml::Value::Table(table)).map_err(|e| {
            // A file without a base is its own document: parsed from its text, the error
            // points at the line and column (a merged overlay has no text to point into).
            let from_text = std::fs::read_to_string(path)
                .ok()
                .filter(|t| {
                    !parse_toml::<toml::Table>(t, path).is_ok_and(|t| t.contains_key("base"))
                })
                .and_then(|t| toml::from_str::<RobotConfig>(&t).err());
            ConfigError::Parse {
                path: path.to_path_buf(),
                message: from_text
                    .map(|e| e.to_string())
                    .unwrap_or_else(|| e.to_string())
                    .trim_end()
                    .to_string(),
            }
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Parses and validates a robot config from text.
    pub fn from_toml_str(text: &str) -> Result<RobotConfig, ConfigError> {
        let origin = Path::new("<memory>");
        let cfg: RobotConfig = parse_toml(text, origin)?;
        check_finite(&parse_toml(text, origin)?, origin)?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// The model file after `CHASE_G1_XML` and root resolution.
    pub fn model_path(&self) -> PathBuf {
        match std::env::var_os("CHASE_G1_XML") {
            Some(p) => PathBuf::from(p),
            None => resolve(&self.model_file),
        }
    }

    /// Checks every range; the error names the key.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: key.to_string(),
            message,
        };
        // Each number is positive and below a bound no robot of this kind comes near (a
        // 1e308 gain is an inf stiffness, a 1e308 base height a robot out of the world).
        let within = |key: &str, v: f64, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(bad(key, format!("must be in (0, {hi}], got {v:e}")))
            }
        };
        within("base_height", self.base_height, 5.0)?;
        within(
            "pd.natural_frequency_hz",
            self.pd.natural_frequency_hz,
            100.0,
        )?;
        within("pd.damping_ratio", self.pd.damping_ratio, 100.0)?;
        within("pd.gain_scale", self.pd.gain_scale, 100.0)?;
        within("pd.action_scale_factor", self.pd.action_scale_factor, 100.0)?;
        if self.pd.groups.is_empty() {
            return Err(bad(
                "pd.groups",
                "at least one motor group is needed".into(),
            ));
        }
        for (i, g) in self.pd.groups.iter().enumerate() {
            within(&format!("pd.groups[{i}].armature"), g.armature, 10.0)?;
            within(&format!("pd.groups[{i}].effort"), g.effort, 1e4)?;
            within(
                &format!("pd.groups[{i}].velocity_limit"),
                g.velocity_limit,
                1e3,
            )?;
            if g.joints.is_empty() {
                return Err(bad(&format!("pd.groups[{i}].joints"), "empty".into()));
            }
            for j in &g.joints {
                let first = self
                    .pd
                    .groups
                    .iter()
                    .position(|h| h.joints.contains(j))
                    .unwrap_or(i);
                let twice = g.joints.iter().filter(|x| *x == j).count() > 1;
                if first != i || twice {
                    return Err(bad(
                        &format!("pd.groups[{i}].joints"),
                        format!(
                            "{j:?} is already in pd.groups[{first}] ({}): every joint is in exactly one group",
                            self.pd.groups[first].name
                        ),
                    ));
                }
            }
        }
        for (name, v) in &self.default_pose {
            if !v.is_finite() {
                return Err(bad(
                    &format!("default_pose.{name}"),
                    format!("not finite: {v}"),
                ));
            }
            if !self.pd.groups.iter().any(|g| g.joints.contains(name)) {
                return Err(bad(
                    &format!("default_pose.{name}"),
                    "not a joint of any pd.groups (a typo?)".into(),
                ));
            }
        }
        let c = &self.collision;
        if c.feet == FootCollision::CornerSpheres && c.corner_xy.len() < 3 {
            return Err(bad(
                "collision.corner_xy",
                "needs at least 3 corners".into(),
            ));
        }
        within("collision.corner_radius", c.corner_radius, 0.2)?;
        within(
            "collision.foot_friction",
            c.foot_friction,
            MAX_FOOT_FRICTION,
        )?;
        self.sim
            .validate()
            .map_err(|(k, m)| bad(&format!("sim.{k}"), m))?;
        Ok(())
    }
}

impl SimOptions {
    /// Checks ranges; on error returns (key, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        // Below 10 us a second of simulation is over 100 000 steps (a run that never ends).
        if !(self.timestep.is_finite() && self.timestep >= 1e-5 && self.timestep <= 0.05) {
            return Err((
                "timestep".into(),
                format!("must lie in [1e-5, 0.05] s, got {:e}", self.timestep),
            ));
        }
        if self.iterations > 10_000 || self.ls_iterations > 10_000 {
            return Err((
                "iterations".into(),
                format!(
                    "iterations and ls_iterations must be at most 10000, got {} and {}",
                    self.iterations, self.ls_iterations
                ),
            ));
        }
        if self.iterations < 1 {
            return Err((
                "iterations".into(),
                format!("must be >= 1, got {}", self.iterations),
            ));
        }
        if self.ls_iterations < 1 {
            return Err((
                "ls_iterations".into(),
                format!("must be >= 1, got {}", self.ls_iterations),
            ));
        }
        if !(self.impratio.is_finite() && self.impratio >= 1.0) {
            return Err((
                "impratio".into(),
                format!("must be >= 1, got {}", self.impratio),
            ));
        }
        Ok(())
    }
}
