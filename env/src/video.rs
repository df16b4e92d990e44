//! Video of a run: frames rendered by MuJoCo's own renderer ([`mujoco_sys::Renderer`],
//! offscreen EGL), sampled at a fixed rate of simulated time, encoded to H.264 MP4 by
//! `ffmpeg` (raw RGB frames on its stdin), and a PNG filmstrip of evenly spaced frames
//! beside the video (`FILE.filmstrip.png`).
//!
//! - [`Recorder`] renders any model (a course scene, a test scene) with a tracking camera.
//! - [`RobotVideo`] renders the G1 from a copy of the model that keeps mjlab's visual
//!   meshes (the simulation model strips them): the same robot config with
//!   `strip_visual_meshes = false`, its `qpos` copied from the simulation every frame, so
//!   the simulation itself is untouched.
use crate::robot::{Robot, RobotError};
use mujoco_sys::{
    Camera, Data, Frame, Marker, MarkerShape, Model, ObjType, RenderOptions, Renderer,
};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Instant;

/// Errors of making a video. Each names the file (and the flag, `--video`) it concerns.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The output path is refused (extension, folder, permissions).
    #[error("--video {path}: {reason}")]
    Path {
        /// The path asked for.
        path: PathBuf,
        /// Why it is refused.
        reason: String,
    },
    /// No `ffmpeg` to run.
    #[error(
        "--video {path}: cannot run `{program}` ({source}); the video is encoded by ffmpeg \
         (Debian: apt-get install ffmpeg; scripts/setup installs it)"
    )]
    FfmpegMissing {
        /// The video asked for.
        path: PathBuf,
        /// The program tried.
        program: String,
        /// The spawn error.
        source: std::io::Error,
    },
    /// ffmpeg ran but failed.
    #[error("--video {path}: ffmpeg failed ({status}): {stderr}")]
    Ffmpeg {
        /// The video.
        path: PathBuf,
        /// Exit status, or the pipe error.
        status: String,
        /// ffmpeg's error output.
        stderr: String,
    },
    /// The filmstrip could not be written.
    #[error("filmstrip {path}: {reason}")]
    Filmstrip {
        /// The PNG file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The renderer failed (no EGL / OpenGL, bad size).
    #[error("--video: {0}")]
    Render(#[from] mujoco_sys::Error),
    /// The render model could not be built.
    #[error("--video: the render model (visual meshes kept): {0}")]
    Robot(#[from] RobotError),
    /// The render model's joints or qpos layout differ from the simulation's.
    #[error("--video: the render model does not match the simulation model: {0}")]
    Layout(String),
    /// A setting out of range.
    #[error("--video: {0}")]
    Config(String),
}

/// How a video is made.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoConfig {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Frames per second of simulated time.
    pub fps: f64,
    /// Camera distance from the tracked body's centre of mass (m).
    pub distance: f64,
    /// Camera azimuth (degrees; 90 = on the -y side looking along +y, 0 = behind, looking
    /// along +x). The robot runs along +x.
    pub azimuth: f64,
    /// Camera elevation (degrees; negative looks down).
    pub elevation: f64,
    /// Frames in the filmstrip (0: none).
    pub filmstrip_frames: usize,
    /// Draw a 1 m grid on the floor, so the motion shows against a tracking camera.
    pub floor_grid: bool,
    /// The key light casts shadows (about 2.3x the cost of a G1 frame on llvmpipe).
    pub shadows: bool,
    /// Shadow map size (pixels).
    pub shadow_size: i32,
    /// The encoder program.
    pub ffmpeg: PathBuf,
}

impl Default for VideoConfig {
    fn default() -> Self {
        VideoConfig {
            width: 640,
            height: 360,
            fps: 30.0,
            distance: 2.8,
            azimuth: 60.0,
            elevation: -12.0,
            filmstrip_frames: 8,
            floor_grid: true,
            shadows: false,
            shadow_size: 1024,
            ffmpeg: PathBuf::from("ffmpeg"),
        }
    }
}

/// What a finished video holds, and what it cost.
#[derive(Debug, Clone, Serialize)]
pub struct VideoSummary {
    /// The MP4 file.
    pub path: PathBuf,
    /// The filmstrip PNG, if one was written.
    pub filmstrip: Option<PathBuf>,
    /// Frames encoded.
    pub frames: usize,
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Frames per second.
    pub fps: f64,
    /// Simulated seconds of the frames (`(frames - 1) / fps`).
    pub seconds: f64,
    /// The GL implementation used.
    pub renderer: String,
    /// Wall time per frame to prepare the render copy and render (scene update, draw,
    /// read-back), in ms.
    pub render_ms_per_frame: f64,
    /// Wall time per frame handing it to ffmpeg (waits while ffmpeg encodes), in ms.
    pub encode_ms_per_frame: f64,
}

/// The filmstrip beside `video`: `FILE.mp4` -> `FILE.filmstrip.png`.
pub fn filmstrip_path(video: &Path) -> PathBuf {
    video.with_extension("filmstrip.png")
}

/// Checks a `--video` path before a run starts: it must end in `.mp4`, its folder is
/// created if missing, and the file and its filmstrip must be writable (tried by opening
/// them for writing; a file that did not exist is removed again).
pub fn prepare_output(path: &Path) -> Result<(), VideoError> {
    let bad = |reason: String| VideoError::Path {
        path: path.to_path_buf(),
        reason,
    };
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if !ext.eq_ignore_ascii_case("mp4") {
        return Err(bad(format!(
            "the video is H.264 in an MP4 container: name a file ending in .mp4 (got {:?})",
            if ext.is_empty() { "no extension" } else { ext }
        )));
    }
    if path.is_dir() {
        return Err(bad("is a folder".into()));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(parent).map_err(|e| {
        bad(format!(
            "cannot create the folder {}: {e}",
            parent.display()
        ))
    })?;
    for p in [path.to_path_buf(), filmstrip_path(path)] {
        let existed = p.exists();
        std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&p)
            .map_err(|e| bad(format!("cannot write {}: {e}", p.display())))?;
        if !existed {
            let _ = std::fs::remove_file(&p);
        }
    }
    Ok(())
}

/// ffmpeg reading raw RGB frames on stdin and writing H.264 MP4.
struct Encoder {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
    frame_bytes: usize,
}

impl Encoder {
    fn spawn(path: &Path, cfg: &VideoConfig) -> Result<Encoder, VideoError> {
        let size = format!("{}x{}", cfg.width, cfg.height);
        let fps = format!("{}", cfg.fps);
        let mut child = Command::new(&cfg.ffmpeg)
            .args(["-hide_banner", "-loglevel", "error", "-nostats", "-y"])
            .args([
                "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &size, "-r", &fps,
            ])
            .args(["-i", "-", "-an", "-c:v", "libx264", "-preset", "veryfast"])
            .args([
                "-crf",
                "23",
                "-pix_fmt",
                "yuv420p",
                "-movflags",
                "+faststart",
            ])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| VideoError::FfmpegMissing {
                path: path.to_path_buf(),
                program: cfg.ffmpeg.display().to_string(),
                source,
            })?;
        let stdin = child.stdin.take();
        Ok(Encoder {
            child,
            stdin,
            path: path.to_path_buf(),
            frame_bytes: cfg.width * cfg.height * 3,
        })
    }

    fn push(&mut self, frame: &Frame) -> Result<(), VideoError> {
        debug_assert_eq!(frame.rgb.len(), self.frame_bytes);
        let result = match self.stdin.as_mut() {
            Some(s) => s.write_all(&frame.rgb),
            None => Err(std::io::Error::other("ffmpeg's input is closed")),
        };
        result.map_err(|e| {
            self.stdin = None;
            let stderr = self.collect_stderr();
            VideoError::Ffmpeg {
                path: self.path.clone(),
                status: format!("writing a frame: {e}"),
                stderr,
            }
        })
    }

    fn collect_stderr(&mut self) -> String {
        let _ = self.child.wait();
        let mut text = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut text);
        }
        text.trim().to_string()
    }

    fn finish(mut self) -> Result<(), VideoError> {
        drop(self.stdin.take());
        let status = self.child.wait().map_err(|e| VideoError::Ffmpeg {
            path: self.path.clone(),
            status: e.to_string(),
            stderr: String::new(),
        })?;
        if !status.success() {
            let stderr = self.collect_stderr();
            return Err(VideoError::Ffmpeg {
                path: self.path.clone(),
                status: status.to_string(),
                stderr,
            });
        }
        Ok(())
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        // An encoder dropped on an error path: close its input and reap it.
        drop(self.stdin.take());
        let _ = self.child.wait();
    }
}

/// Half-size thumbnails of every `stride`-th frame, at most [`Filmstrip::CAP`] kept (the
/// stride doubles when full), so a run of any length keeps bounded memory.
struct Filmstrip {
    want: usize,
    stride: usize,
    kept: Vec<(usize, Frame)>,
}

impl Filmstrip {
    const CAP: usize = 64;

    fn new(want: usize) -> Filmstrip {
        Filmstrip {
            want,
            stride: 1,
            kept: vec![],
        }
    }

    fn push(&mut self, index: usize, frame: &Frame) {
        if self.want == 0 || !index.is_multiple_of(self.stride) {
            return;
        }
        self.kept.push((index, half_size(frame)));
        if self.kept.len() > Self::CAP {
            self.stride *= 2;
            let s = self.stride;
            self.kept.retain(|(i, _)| i.is_multiple_of(s));
        }
    }

    /// Writes `want` evenly spaced thumbnails (first and last included) as a grid of at
    /// most 4 columns. Returns false if there was nothing to write.
    fn write(&self, path: &Path) -> Result<bool, VideoError> {
        let n = self.kept.len();
        if self.want == 0 || n == 0 {
            return Ok(false);
        }
        let count = self.want.min(n);
        let picks: Vec<&Frame> = (0..count)
            .map(|k| {
                let j = if count == 1 {
                    0
                } else {
                    (k * (n - 1) + (count - 1) / 2) / (count - 1)
                };
                &self.kept[j].1
            })
            .collect();
        let (tw, th) = (picks[0].width, picks[0].height);
        let cols = count.min(4);
        let rows = count.div_ceil(cols);
        let gap = 4;
        let (w, h) = (cols * tw + (cols + 1) * gap, rows * th + (rows + 1) * gap);
        let mut img = vec![40u8; w * h * 3];
        for (k, f) in picks.iter().enumerate() {
            let (x0, y0) = (gap + (k % cols) * (tw + gap), gap + (k / cols) * (th + gap));
            for y in 0..th {
                let dst = ((y0 + y) * w + x0) * 3;
                img[dst..dst + tw * 3].copy_from_slice(&f.rgb[y * tw * 3..(y + 1) * tw * 3]);
            }
        }
        let fail = |reason: String| VideoError::Filmstrip {
            path: path.to_path_buf(),
            reason,
        };
        let file = std::fs::File::create(path).map_err(|e| fail(e.to_string()))?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| fail(e.to_string()))?;
        writer
            .write_image_data(&img)
            .map_err(|e| fail(e.to_string()))?;
        writer.finish().map_err(|e| fail(e.to_string()))?;
        Ok(true)
    }
}

/// A frame at half its size (2x2 box filter).
fn half_size(f: &Frame) -> Frame {
    let (w, h) = (f.width / 2, f.height / 2);
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let at = |dx: usize, dy: usize| {
                    f.rgb[((2 * y + dy) * f.width + 2 * x + dx) * 3 + c] as u32
                };
                rgb[(y * w + x) * 3 + c] = ((at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1)) / 4) as u8;
            }
        }
    }
    Frame {
        width: w,
        height: h,
        rgb,
    }
}

/// Grid lines every metre on the floor within `reach` m of `(cx, cy)`.
pub fn floor_grid(cx: f64, cy: f64, reach: f64) -> Vec<Marker> {
    let mut out = vec![];
    let (half_w, half_h) = (0.006, 0.0015);
    let colour = [0.25, 0.27, 0.3, 1.0];
    let lo_x = (cx - reach).ceil() as i64;
    let hi_x = (cx + reach).floor() as i64;
    for i in lo_x..=hi_x {
        out.push(Marker {
            shape: MarkerShape::Box,
            size: [half_w, reach, half_h],
            pos: [i as f64, cy, 0.0],
            mat: Marker::IDENTITY,
            rgba: colour,
        });
    }
    let lo_y = (cy - reach).ceil() as i64;
    let hi_y = (cy + reach).floor() as i64;
    for j in lo_y..=hi_y {
        out.push(Marker {
            shape: MarkerShape::Box,
            size: [reach, half_w, half_h],
            pos: [cx, j as f64, 0.0],
            mat: Marker::IDENTITY,
            rgba: colour,
        });
    }
    out
}

/// Renders a model with a camera tracking one body, at a fixed rate of simulated time,
/// into an MP4 and a filmstrip.
pub struct Recorder {
    renderer: Renderer,
    encoder: Option<Encoder>,
    filmstrip: Filmstrip,
    cfg: VideoConfig,
    path: PathBuf,
    track_body: usize,
    next: usize,
    render_s: f64,
    encode_s: f64,
}

impl Recorder {
    /// A recorder for `model` tracking body `track_body`, writing `path` (checked by
    /// [`prepare_output`]) and its filmstrip. ffmpeg starts now.
    pub fn new(
        model: &Model,
        track_body: usize,
        path: &Path,
        cfg: &VideoConfig,
    ) -> Result<Recorder, VideoError> {
        if !(cfg.fps.is_finite() && (1.0..=240.0).contains(&cfg.fps)) {
            return Err(VideoError::Config(format!(
                "fps {}: must be in [1, 240]",
                cfg.fps
            )));
        }
        if !cfg.width.is_multiple_of(2) || !cfg.height.is_multiple_of(2) {
            return Err(VideoError::Config(format!(
                "size {}x{}: H.264 with 4:2:0 chroma needs even sides",
                cfg.width, cfg.height
            )));
        }
        if track_body >= model.nbody() {
            return Err(VideoError::Config(format!(
                "tracked body {track_body}: the model has {} bodies",
                model.nbody()
            )));
        }
        prepare_output(path)?;
        let renderer = Renderer::new(
            model,
            RenderOptions {
                width: cfg.width,
                height: cfg.height,
                shadows: cfg.shadows,
                shadow_size: cfg.shadow_size,
                ..RenderOptions::default()
            },
        )?;
        let encoder = Encoder::spawn(path, cfg)?;
        Ok(Recorder {
            renderer,
            encoder: Some(encoder),
            filmstrip: Filmstrip::new(cfg.filmstrip_frames),
            cfg: cfg.clone(),
            path: path.to_path_buf(),
            track_body,
            next: 0,
            render_s: 0.0,
            encode_s: 0.0,
        })
    }

    /// Whether a frame is due at simulated time `t` (frame k is at k / fps).
    pub fn due(&self, t: f64) -> bool {
        self.next as f64 / self.cfg.fps <= t + 1e-9
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.next
    }

    /// Renders `data` (kinematics current) once if one or more frames are due at `t`, and
    /// writes it for each; returns how many frames were written. `markers` are drawn after
    /// the floor grid.
    pub fn capture(
        &mut self,
        model: &Model,
        data: &mut Data,
        t: f64,
        markers: &[Marker],
    ) -> Result<usize, VideoError> {
        if !self.due(t) {
            return Ok(0);
        }
        let t0 = Instant::now();
        let b = self.track_body;
        let (cx, cy) = (data.xpos()[3 * b], data.xpos()[3 * b + 1]);
        let mut all = if self.cfg.floor_grid {
            floor_grid(cx, cy, 8.0)
        } else {
            vec![]
        };
        all.extend_from_slice(markers);
        let camera = Camera::Tracking {
            body: b,
            distance: self.cfg.distance,
            azimuth: self.cfg.azimuth,
            elevation: self.cfg.elevation,
        };
        let (frame, _) = self.renderer.render(model, data, &camera, &all)?;
        let t1 = Instant::now();
        self.render_s += (t1 - t0).as_secs_f64();
        let mut n = 0;
        while self.due(t) {
            self.filmstrip.push(self.next, &frame);
            self.encoder
                .as_mut()
                .expect("encoder lives until finish")
                .push(&frame)?;
            self.next += 1;
            n += 1;
        }
        self.encode_s += t1.elapsed().as_secs_f64();
        Ok(n)
    }

    /// Time spent rendering so far (s).
    pub fn render_seconds(&self) -> f64 {
        self.render_s
    }

    /// Closes the video (waits for ffmpeg) and writes the filmstrip.
    pub fn finish(mut self) -> Result<VideoSummary, VideoError> {
        self.encoder
            .take()
            .expect("encoder lives until finish")
            .finish()?;
        let strip = filmstrip_path(&self.path);
        let filmstrip = if self.filmstrip.write(&strip)? {
            Some(strip)
        } else {
            let _ = std::fs::remove_file(&strip);
            None
        };
        let frames = self.next;
        let per = |s: f64| 1e3 * s / frames.max(1) as f64;
        Ok(VideoSummary {
            path: self.path.clone(),
            filmstrip,
            frames,
            width: self.cfg.width,
            height: self.cfg.height,
            fps: self.cfg.fps,
            seconds: frames.saturating_sub(1) as f64 / self.cfg.fps,
            renderer: self.renderer.description().to_string(),
            render_ms_per_frame: per(self.render_s),
            encode_ms_per_frame: per(self.encode_s),
        })
    }
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("frames", &self.next)
            .finish()
    }
}

/// The G1 on video: a render copy of the robot that keeps mjlab's visual meshes, posed
/// from the simulation's `qpos` at each frame, and a [`Recorder`] tracking its pelvis.
pub struct RobotVideo {
    render: Robot,
    data: Data,
    recorder: Recorder,
}

impl RobotVideo {
    /// Builds the render model from `sim`'s config with `strip_visual_meshes = false` (same
    /// scene, same joints), checks that its joints and qpos layout match `sim.model`'s,
    /// and starts a [`Recorder`] on `path`.
    pub fn new(sim: &Robot, path: &Path, cfg: &VideoConfig) -> Result<RobotVideo, VideoError> {
        prepare_output(path)?;
        let mut config = sim.config.clone();
        config.strip_visual_meshes = false;
        let render = Robot::build_in_scene(config, sim.scene.clone())?;
        check_same_joints(&sim.model, &render.model)?;
        let mut data = Data::new(&render.model);
        data.qpos_mut().copy_from_slice(&sim.default_qpos);
        data.forward(&render.model);
        let recorder = Recorder::new(&render.model, render.pelvis_body, path, cfg)?;
        Ok(RobotVideo {
            render,
            data,
            recorder,
        })
    }

    /// The render model (visual meshes kept).
    pub fn render_model(&self) -> &Model {
        &self.render.model
    }

    /// If a frame is due at `t`, poses the render copy at `qpos` (the simulation's, of
    /// length nq) and renders it; returns the frames written.
    pub fn capture(&mut self, qpos: &[f64], t: f64) -> Result<usize, VideoError> {
        self.capture_with(qpos, t, &[])
    }

    /// [`RobotVideo::capture`] with `markers` drawn (lidar hits, a goal).
    pub fn capture_with(
        &mut self,
        qpos: &[f64],
        t: f64,
        markers: &[Marker],
    ) -> Result<usize, VideoError> {
        if !self.recorder.due(t) {
            return Ok(0);
        }
        let m = &self.render.model;
        if qpos.len() != m.nq() {
            return Err(VideoError::Layout(format!(
                "qpos of length {} for a render model with nq = {}",
                qpos.len(),
                m.nq()
            )));
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.forward(m);
        self.recorder.capture(m, &mut self.data, t, markers)
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.recorder.frames()
    }

    /// Whether a frame is due at `t`.
    pub fn due(&self, t: f64) -> bool {
        self.recorder.due(t)
    }

    /// Closes the video and writes the filmstrip.
    pub fn finish(self) -> Result<VideoSummary, VideoError> {
        self.recorder.finish()
    }
}

impl std::fmt::Debug for RobotVideo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotVideo")
            .field("recorder", &self.recorder)
            .finish()
    }
}

/// Checks that `render` has `sim`'s joints: same count, and joint by joint the same name,
/// type and qpos address (so a qpos of one poses the other).
pub fn check_same_joints(sim: &Model, render: &Model) -> Result<(), VideoError> {
    if sim.nq() != render.nq() || sim.njnt() != render.njnt() {
        return Err(VideoError::Layout(format!(
            "nq {} / njnt {} in the simulation, nq {} / njnt {} in the render model",
            sim.nq(),
            sim.njnt(),
            render.nq(),
            render.njnt()
        )));
    }
    for j in 0..sim.njnt() {
        let (a, b) = (
            sim.name(ObjType::Joint, j).unwrap_or(""),
            render.name(ObjType::Joint, j).unwrap_or(""),
        );
        if a != b
            || sim.jnt_type()[j] != render.jnt_type()[j]
            || sim.jnt_qposadr()[j] != render.jnt_qposadr()[j]
        {
            return Err(VideoError::Layout(format!(
                "joint {j}: {a:?} (type {}, qpos {}) in the simulation, {b:?} (type {}, qpos \
                 {}) in the render model",
                sim.jnt_type()[j],
                sim.jnt_qposadr()[j],
                render.jnt_type()[j],
                render.jnt_qposadr()[j]
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_paths_are_checked() {
        let dir = std::env::temp_dir().join(format!("chase-video-{}", std::process::id()));
        let ok = dir.join("sub/run.mp4");
        prepare_output(&ok).unwrap();
        assert!(filmstrip_path(&ok).ends_with("sub/run.filmstrip.png"));
        let err = prepare_output(&dir.join("run.avi"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("--video") && err.contains(".mp4"), "{err}");
        let err = prepare_output(Path::new("/proc/chase/run.mp4"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/proc/chase"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn filmstrip_keeps_bounded_evenly_spaced_frames() {
        let mut s = Filmstrip::new(8);
        let f = Frame {
            width: 4,
            height: 2,
            rgb: vec![7; 24],
        };
        for i in 0..1000 {
            s.push(i, &f);
        }
        assert!(s.kept.len() <= Filmstrip::CAP);
        assert!(s.kept.windows(2).all(|w| w[1].0 - w[0].0 == s.stride));
        assert_eq!(s.kept[0].0, 0);
        assert!(s.kept.last().unwrap().0 + s.stride >= 1000);
    }
}
