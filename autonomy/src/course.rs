//! Obstacle courses: a versioned TOML format, seeded generation, and the MuJoCo scene with
//! the kinematic stand-in robot.
use crate::command::VelocityDriven;
use crate::course_robot::CourseRobot;
use crate::geometry::{BodyCommand, Pose2};
use crate::lidar::Lidar;
use chase_env::video::{Recorder, VideoConfig, VideoError, VideoSummary};
use mujoco_sys::{Data, Marker, Model, ObjType};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::Path as FsPath;

/// Course file format version written by this code.
pub const COURSE_FORMAT: u32 = 1;

/// One obstacle.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Obstacle {
    /// A vertical cylinder.
    Post {
        /// Centre x (m).
        x: f64,
        /// Centre y (m).
        y: f64,
        /// Radius (m).
        radius: f64,
    },
    /// A straight wall segment (a box).
    Wall {
        /// One end (x, y).
        from: [f64; 2],
        /// The other end (x, y).
        to: [f64; 2],
        /// Thickness (m).
        thickness: f64,
    },
}

/// A course: start at the origin heading +x, goal at (length, 0).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Course {
    /// Format version.
    pub format: u32,
    /// Label.
    pub name: String,
    /// Distance to the goal along +x (m).
    pub length: f64,
    /// The goal counts as reached within this distance (m).
    pub goal_radius: f64,
    /// Obstacle height (m).
    pub obstacle_height: f64,
    /// The obstacles.
    pub obstacles: Vec<Obstacle>,
}

/// Errors of reading or checking a course.
#[derive(Debug, thiserror::Error)]
pub enum CourseError {
    /// Cannot read the file.
    #[error("course {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// TOML syntax, unknown key, wrong type (toml names line and key).
    #[error("course {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// toml's message.
        message: String,
    },
    /// A value that makes no course.
    #[error("course {path}: {message}")]
    Invalid {
        /// File.
        path: String,
        /// What is wrong, naming the key or obstacle.
        message: String,
    },
}

/// Largest obstacle coordinate and course length accepted (m).
pub const MAX_COORDINATE: f64 = 1000.0;
/// Shortest wall (m): MuJoCo cannot build a box of zero length.
pub const MIN_WALL_LENGTH: f64 = 0.01;
/// The tallest obstacle a course may ask for (m). The obstacles are MuJoCo boxes and
/// cylinders of this height: at 1e308 m the robot ran through a post and the run reported
/// success, at 1e20 m the measured clearance was already wrong.
pub const MAX_OBSTACLE_HEIGHT: f64 = 10.0;

/// Radius of the start area that must stay free (m).
pub const START_CLEARANCE: f64 = 0.6;

/// Kinds of generated courses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CourseKind {
    /// Scattered posts.
    Posts,
    /// Posts across the path, alternating sides.
    Slalom,
    /// A wall across the path with a gap.
    Gap,
    /// A wall blocking the path from one side.
    Wall,
    /// One of each, in a random order.
    Mixed,
}

impl Obstacle {
    /// Distance from (x, y) to the obstacle's surface (negative inside), in the plane.
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        match *self {
            Obstacle::Post {
                x: cx,
                y: cy,
                radius,
            } => ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - radius,
            Obstacle::Wall {
                from,
                to,
                thickness,
            } => {
                let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
                let len2 = (dx * dx + dy * dy).max(1e-12);
                let t = (((x - from[0]) * dx + (y - from[1]) * dy) / len2).clamp(0.0, 1.0);
                let (px, py) = (from[0] + t * dx, from[1] + t * dy);
                ((x - px).powi(2) + (y - py).powi(2)).sqrt() - thickness / 2.0
            }
        }
    }
}

impl Course {
    /// Reads and checks a course file.
    pub fn load(path: &FsPath) -> Result<Course, CourseError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CourseError::Io {
            path: p.clone(),
            source,
        })?;
        Course::parse(&text, &p)
    }

    /// Parses and checks course text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Course, CourseError> {
        let c: Course = toml::from_str(text).map_err(|e| CourseError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        // The text parsed as a course, so it parses as a table.
        if let Ok(table) = toml::from_str::<toml::Table>(text) {
            if let Some((key, v)) = chase_env::config::first_non_finite(&table) {
                return Err(CourseError::Invalid {
                    path: origin.to_string(),
                    message: format!("key `{key}`: {v} is not a finite number"),
                });
            }
        }
        c.validate(origin)?;
        Ok(c)
    }

    /// Checks the course: positive sizes, a free start and goal.
    pub fn validate(&self, origin: &str) -> Result<(), CourseError> {
        let bad = |message: String| CourseError::Invalid {
            path: origin.to_string(),
            message,
        };
        if self.format != COURSE_FORMAT {
            return Err(bad(format!(
                "format {} is not supported (expected {COURSE_FORMAT})",
                self.format
            )));
        }
        if !(self.length.is_finite() && self.length > 1.0) {
            return Err(bad(format!("length must be > 1 m, got {}", self.length)));
        }
        if self.length > MAX_COORDINATE {
            return Err(bad(format!(
                "length must be <= {MAX_COORDINATE} m, got {}",
                self.length
            )));
        }
        if !(self.goal_radius.is_finite()
            && self.goal_radius > 0.0
            && self.goal_radius < 0.5 * self.length
            && self.obstacle_height.is_finite()
            && self.obstacle_height > 0.0
            && self.obstacle_height <= MAX_OBSTACLE_HEIGHT)
        {
            return Err(bad(format!(
                "goal_radius must be in (0, length / 2) and obstacle_height in (0, {MAX_OBSTACLE_HEIGHT}], got {:?} and {:?}",
                self.goal_radius, self.obstacle_height
            )));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let coords: Vec<(&str, f64)> = match o {
                Obstacle::Post { x, y, .. } => vec![("x", *x), ("y", *y)],
                Obstacle::Wall { from, to, .. } => vec![
                    ("from[0]", from[0]),
                    ("from[1]", from[1]),
                    ("to[0]", to[0]),
                    ("to[1]", to[1]),
                ],
            };
            for (key, v) in coords {
                if !(v.is_finite() && v.abs() <= MAX_COORDINATE) {
                    return Err(bad(format!(
                        "obstacles[{i}].{key}: must be finite and within +-{MAX_COORDINATE} m, got {v}"
                    )));
                }
            }
            let size = match o {
                Obstacle::Post { radius, .. } => *radius,
                Obstacle::Wall { thickness, .. } => *thickness,
            };
            if !(size.is_finite() && size > 0.0 && size <= MAX_COORDINATE) {
                return Err(bad(format!(
                    "obstacles[{i}]: radius/thickness must be in (0, {MAX_COORDINATE}] m, got {size}"
                )));
            }
            if let Obstacle::Wall { from, to, .. } = o {
                let len = (to[0] - from[0]).hypot(to[1] - from[1]);
                if len < MIN_WALL_LENGTH {
                    return Err(bad(format!(
                        "obstacles[{i}]: a wall from {from:?} to {to:?} is {len:.3} m long, at least {MIN_WALL_LENGTH} m"
                    )));
                }
            }
            let d = o.distance(0.0, 0.0);
            if d < START_CLEARANCE {
                return Err(bad(format!(
                    "obstacles[{i}] overlaps the start: {d:.2} m from the origin, need {START_CLEARANCE} m"
                )));
            }
            if o.distance(self.length, 0.0) < 0.0 {
                return Err(bad(format!("obstacles[{i}] covers the goal")));
            }
        }
        Ok(())
    }

    /// Whether the stand-in body (its half width as clearance) can get from the start into
    /// the goal region through the free plane: a flood fill over a grid around the course
    /// and its obstacles. A walled-in goal is unreachable.
    pub fn goal_reachable(&self) -> bool {
        let margin = 2.0;
        let (mut x0, mut x1, mut y0, mut y1) = (-margin, self.length + margin, -margin, margin);
        for o in &self.obstacles {
            let pts = match *o {
                Obstacle::Post { x, y, radius } => {
                    vec![[x - radius, y - radius], [x + radius, y + radius]]
                }
                Obstacle::Wall {
                    from,
                    to,
                    thickness,
                } => vec![
                    [from[0] - thickness, from[1] - thickness],
                    [from[0] + thickness, from[1] + thickness],
                    [to[0] - thickness, to[1] - thickness],
                    [to[0] + thickness, to[1] + thickness],
                ],
            };
            for [x, y] in pts {
                x0 = x0.min(x - margin);
                x1 = x1.max(x + margin);
                y0 = y0.min(y - margin);
                y1 = y1.max(y + margin);
            }
        }
        // At most about four million cells, at most 5 cm each way.
        let cell = 0.05f64.max(((x1 - x0) * (y1 - y0) / 4.0e6).sqrt());
        let nx = ((x1 - x0) / cell).ceil() as usize + 1;
        let ny = ((y1 - y0) / cell).ceil() as usize + 1;
        let centre = |i: usize, j: usize| (x0 + i as f64 * cell, y0 + j as f64 * cell);
        // Lenient by one cell, so a passage as wide as the body is never called closed.
        let free = |x: f64, y: f64| {
            self.obstacles
                .iter()
                .all(|o| o.distance(x, y) > BODY_HALF_WIDTH - cell)
        };
        let index = |x: f64, y: f64| {
            (
                ((x - x0) / cell).round() as usize,
                ((y - y0) / cell).round() as usize,
            )
        };
        let mut seen = vec![false; nx * ny];
        let (si, sj) = index(0.0, 0.0);
        let mut stack = vec![(si, sj)];
        seen[sj * nx + si] = true;
        while let Some((i, j)) = stack.pop() {
            let (x, y) = centre(i, j);
            if (x - self.length).hypot(y) <= self.goal_radius {
                return true;
            }
            let neighbours = [
                (i.wrapping_sub(1), j),
                (i + 1, j),
                (i, j.wrapping_sub(1)),
                (i, j + 1),
            ];
            for (a, b) in neighbours {
                if a < nx && b < ny && !seen[b * nx + a] {
                    seen[b * nx + a] = true;
                    let (x, y) = centre(a, b);
                    if free(x, y) {
                        stack.push((a, b));
                    }
                }
            }
        }
        false
    }

    /// Writes the course as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("course serializes")
    }

    /// A seeded course of `kind`, 30 m long.
    pub fn generate(kind: CourseKind, seed: u64) -> Course {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0xC0_5E);
        let mut obstacles = vec![];
        let kinds = match kind {
            CourseKind::Mixed => {
                let mut k = vec![
                    CourseKind::Posts,
                    CourseKind::Slalom,
                    CourseKind::Gap,
                    CourseKind::Wall,
                ];
                for i in (1..k.len()).rev() {
                    k.swap(i, rng.random_range(0..=i));
                }
                k
            }
            k => vec![k; 2],
        };
        let mut x = 5.0;
        for k in kinds {
            x = add_feature(k, x, &mut rng, &mut obstacles) + 2.5;
        }
        Course {
            format: COURSE_FORMAT,
            name: format!("{kind:?}-{seed}").to_lowercase(),
            length: x.max(20.0) + 3.0,
            goal_radius: 0.5,
            obstacle_height: 1.6,
            obstacles,
        }
    }
}

/// Adds one feature starting at `x`; returns where it ends.
fn add_feature(kind: CourseKind, x: f64, rng: &mut impl Rng, out: &mut Vec<Obstacle>) -> f64 {
    match kind {
        CourseKind::Posts => {
            let mut xe = x;
            for _ in 0..4 {
                xe += rng.random_range(1.5..2.5);
                out.push(Obstacle::Post {
                    x: xe,
                    y: rng.random_range(-1.0..1.0),
                    radius: rng.random_range(0.1..0.25),
                });
            }
            xe
        }
        CourseKind::Slalom => {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let spacing = rng.random_range(3.0..4.0);
            for k in 0..3 {
                let s = if k % 2 == 0 { side } else { -side };
                out.push(Obstacle::Post {
                    x: x + spacing * (k as f64 + 0.5),
                    y: s * rng.random_range(0.2..0.4),
                    radius: 0.15,
                });
            }
            x + spacing * 3.0
        }
        CourseKind::Gap => {
            let xw = x + 1.0;
            // Offset so that the straight path is blocked: the robot has to find the gap.
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let centre = side * rng.random_range(0.9..1.4);
            let width = rng.random_range(1.6..2.0);
            out.push(Obstacle::Wall {
                from: [xw, -5.0],
                to: [xw, centre - width / 2.0],
                thickness: 0.2,
            });
            out.push(Obstacle::Wall {
                from: [xw, centre + width / 2.0],
                to: [xw, 5.0],
                thickness: 0.2,
            });
            xw + 1.0
        }
        CourseKind::Wall => {
            let xw = x + 1.0;
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let end = rng.random_range(0.2..0.6);
            out.push(Obstacle::Wall {
                from: [xw, -side * 5.0],
                to: [xw, side * end],
                thickness: 0.2,
            });
            xw + 1.0
        }
        CourseKind::Mixed => unreachable!("expanded by the caller"),
    }
}

/// Footprint of the stand-in body: an ellipsoid with these semi-axes (m).
pub const BODY_HALF_LENGTH: f64 = 0.2;
/// Half width of the stand-in body (m).
pub const BODY_HALF_WIDTH: f64 = 0.275;
/// Height of the lidar above the floor (m).
pub const LIDAR_HEIGHT: f64 = 1.2;

/// The scene: floor, obstacles, and the stand-in robot on planar joints.
pub fn scene_xml(course: &Course) -> String {
    let mut geoms = String::new();
    let h = course.obstacle_height;
    for (i, o) in course.obstacles.iter().enumerate() {
        match o {
            Obstacle::Post { x, y, radius } => geoms.push_str(&format!(
                "    <geom name=\"obstacle{i}\" type=\"cylinder\" pos=\"{x} {y} {}\" size=\"{radius} {}\" rgba=\"0.8 0.3 0.2 1\"/>\n",
                h / 2.0,
                h / 2.0
            )),
            Obstacle::Wall { from, to, thickness } => {
                let (cx, cy) = ((from[0] + to[0]) / 2.0, (from[1] + to[1]) / 2.0);
                let len = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2)).sqrt();
                let yaw = (to[1] - from[1]).atan2(to[0] - from[0]);
                geoms.push_str(&format!(
                    "    <geom name=\"obstacle{i}\" type=\"box\" pos=\"{cx} {cy} {}\" euler=\"0 0 {yaw}\" size=\"{} {} {}\" rgba=\"0.8 0.3 0.2 1\"/>\n",
                    h / 2.0,
                    len / 2.0,
                    thickness / 2.0,
                    h / 2.0
                ));
            }
        }
    }
    format!(
        r#"<mujoco model="course">
  <compiler angle="radian"/>
  <option gravity="0 0 0" timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1" contype="0" conaffinity="0"/>
{geoms}    <body name="robot">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="robot" type="ellipsoid" size="{BODY_HALF_LENGTH} {BODY_HALF_WIDTH} 0.6" pos="0 0 0.65" rgba="0.2 0.4 0.9 1"/>
      <site name="lidar" pos="0 0 {LIDAR_HEIGHT}"/>
    </body>
  </worldbody>
</mujoco>"#
    )
}

/// The stand-in's scene and body: a body that moves exactly with the commanded planar
/// velocity, its lidar site, the course's obstacles. [`KinematicRobot`] is this with a
/// video; alone it is the shadow a training drive places where the G1 is
/// ([`crate::drive`]).
pub struct StandInScene {
    /// The scene.
    pub model: Model,
    /// Its state (qpos = x, y, yaw).
    pub data: Data,
    /// Robot body id.
    pub body: usize,
    /// Robot geom id.
    pub geom: usize,
    /// Lidar site id.
    pub lidar_site: usize,
    /// Obstacle geom ids.
    pub obstacle_geoms: Vec<usize>,
    cmd: BodyCommand,
}

impl StandInScene {
    /// Builds the scene of `course` with the robot at the origin.
    pub fn new(course: &Course) -> Result<StandInScene, mujoco_sys::Error> {
        let model = Model::from_xml_string(&scene_xml(course))?;
        let mut data = Data::new(&model);
        data.forward(&model);
        let obstacle_geoms = (0..course.obstacles.len())
            .map(|i| model.require_id(ObjType::Geom, &format!("obstacle{i}")))
            .collect::<Result<_, _>>()?;
        Ok(StandInScene {
            body: model.require_id(ObjType::Body, "robot")?,
            geom: model.require_id(ObjType::Geom, "robot")?,
            lidar_site: model.require_id(ObjType::Site, "lidar")?,
            obstacle_geoms,
            model,
            data,
            cmd: BodyCommand::default(),
        })
    }

    /// Number of MuJoCo contacts between the robot and an obstacle.
    pub fn obstacle_contacts(&self) -> usize {
        self.data
            .contacts()
            .iter()
            .filter(|c| {
                let (a, b) = (c.geom[0] as usize, c.geom[1] as usize);
                (a == self.geom && self.obstacle_geoms.contains(&b))
                    || (b == self.geom && self.obstacle_geoms.contains(&a))
            })
            .count()
    }

    /// Smallest true distance between the robot body and any obstacle (m), searched up to
    /// `within`.
    pub fn obstacle_distance(&mut self, within: f64) -> f64 {
        let mut best = within;
        for &g in &self.obstacle_geoms {
            best = best.min(self.data.geom_distance(&self.model, self.geom, g, within));
        }
        best
    }

    /// Puts the body at `pose` moving with the body-frame `velocity` at time `time`
    /// (contacts and the lidar site follow): the shadow of another robot.
    pub fn place(&mut self, pose: Pose2, velocity: BodyCommand, time: f64) {
        self.cmd = velocity;
        self.data
            .qpos_mut()
            .copy_from_slice(&[pose.x, pose.y, pose.yaw]);
        let v = velocity.to_world(pose.yaw);
        self.data.qvel_mut().copy_from_slice(&v);
        self.data.set_time(time);
        self.data.forward(&self.model);
    }

    /// Lidar origin and orientation (row-major, sensor to world).
    pub fn lidar_frame(&self) -> ([f64; 3], [f64; 9]) {
        let s = self.lidar_site;
        let p = &self.data.site_xpos()[3 * s..3 * s + 3];
        let r = &self.data.site_xmat()[9 * s..9 * s + 9];
        ([p[0], p[1], p[2]], r.try_into().unwrap())
    }

    /// Casts one frame of `lidar` from the site, the body excluded.
    pub fn scan(
        &mut self,
        lidar: &mut Lidar,
        rng: &mut rand_pcg::Pcg64Mcg,
        out: &mut Vec<[f64; 3]>,
    ) {
        let (origin, rot) = self.lidar_frame();
        let body = self.body as i32;
        lidar.scan(&self.model, &mut self.data, origin, rot, body, rng, out);
    }
}

impl VelocityDriven for StandInScene {
    fn command(&mut self, cmd: BodyCommand) {
        self.cmd = cmd;
    }

    fn advance(&mut self, dt: f64) {
        let yaw = self.data.qpos()[2];
        // Exact integration of a constant body-frame twist over dt.
        let w = self.cmd.wz;
        let (dx, dy) = if w.abs() < 1e-9 {
            (self.cmd.vx * dt, self.cmd.vy * dt)
        } else {
            let (s, c) = (w * dt).sin_cos();
            (
                (self.cmd.vx * s - self.cmd.vy * (1.0 - c)) / w,
                (self.cmd.vx * (1.0 - c) + self.cmd.vy * s) / w,
            )
        };
        let (sy, cy) = yaw.sin_cos();
        let q = self.data.qpos_mut();
        q[0] += cy * dx - sy * dy;
        q[1] += sy * dx + cy * dy;
        q[2] += w * dt;
        let v = self.cmd.to_world(yaw);
        self.data.qvel_mut().copy_from_slice(&v);
        let t = self.data.time();
        self.data.set_time(t + dt);
        self.data.forward(&self.model);
    }

    fn pose(&self) -> Pose2 {
        let q = self.data.qpos();
        Pose2 {
            x: q[0],
            y: q[1],
            yaw: q[2],
        }
    }

    fn velocity(&self) -> BodyCommand {
        self.cmd
    }

    fn time(&self) -> f64 {
        self.data.time()
    }
}

/// The kinematic stand-in on a course: its [`StandInScene`] and a video of the run.
pub struct KinematicRobot {
    /// The scene and body.
    pub scene: StandInScene,
    video: Option<Recorder>,
}

impl KinematicRobot {
    /// Builds the scene of `course` with the robot at the origin.
    pub fn new(course: &Course) -> Result<KinematicRobot, mujoco_sys::Error> {
        Ok(KinematicRobot {
            scene: StandInScene::new(course)?,
            video: None,
        })
    }
}

impl CourseRobot for KinematicRobot {
    fn scan(&mut self, lidar: &mut Lidar, rng: &mut rand_pcg::Pcg64Mcg, out: &mut Vec<[f64; 3]>) {
        self.scene.scan(lidar, rng, out);
    }

    fn obstacle_contacts(&self) -> usize {
        self.scene.obstacle_contacts()
    }

    fn clearance(&mut self, within: f64) -> f64 {
        self.scene.obstacle_distance(within)
    }

    fn start_video(&mut self, path: &FsPath, cfg: &VideoConfig) -> Result<(), VideoError> {
        let s = &self.scene;
        self.video = Some(Recorder::new(&s.model, s.body, path, cfg)?);
        Ok(())
    }

    fn capture(&mut self, markers: &[Marker]) -> Result<(), VideoError> {
        let s = &mut self.scene;
        let t = s.data.time();
        if let Some(r) = self.video.as_mut().filter(|r| r.due(t)) {
            r.capture(&s.model, &mut s.data, t, markers)?;
        }
        Ok(())
    }

    fn finish_video(&mut self) -> Result<Option<VideoSummary>, VideoError> {
        self.video.take().map(Recorder::finish).transpose()
    }
}

impl VelocityDriven for KinematicRobot {
    fn command(&mut self, cmd: BodyCommand) {
        self.scene.command(cmd);
    }

    fn advance(&mut self, dt: f64) {
        self.scene.advance(dt);
    }

    fn pose(&self) -> Pose2 {
        self.scene.pose()
    }

    fn velocity(&self) -> BodyCommand {
        self.scene.velocity()
    }

    fn time(&self) -> f64 {
        self.scene.time()
    }
}
