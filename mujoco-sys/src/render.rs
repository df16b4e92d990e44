//! [`Renderer`]: MuJoCo's own OpenGL renderer (`mjv_*` scene, `mjr_*` context) in an
//! offscreen EGL context, so frames can be rendered on a headless machine.
//!
//! The GL context comes from EGL on Mesa's surfaceless platform (`EGL_MESA_platform_surfaceless`,
//! software rendering by llvmpipe: no GPU, no X server); where that platform is missing the
//! default EGL display is tried. MuJoCo renders into its own offscreen framebuffer, so the
//! context needs no surface. Debian's packages: `libegl-dev` (link), `libegl-mesa0` and
//! `libgl1-mesa-dri` (run time); `scripts/setup` installs them.
//!
//! A [`Renderer`] is bound to the thread that made it (an EGL context is current on one
//! thread; the type is neither `Send` nor `Sync`), and to the layout of the model it was
//! made from (checked on every call, as [`Data`] does).
use crate::{ffi, Data, Error, Model, Result};
use std::ffi::{c_char, CStr};

/// The handful of EGL 1.5 entry points the renderer needs (libEGL, GLVND's dispatcher).
mod egl {
    use std::ffi::{c_char, c_void};
    pub type Display = *mut c_void;
    pub type Config = *mut c_void;
    pub type Context = *mut c_void;
    pub type Int = i32;
    pub type Boolean = u32;
    pub type Enum = u32;

    pub const PLATFORM_SURFACELESS_MESA: Enum = 0x31DD;
    pub const ALPHA_SIZE: Int = 0x3021;
    pub const BLUE_SIZE: Int = 0x3022;
    pub const GREEN_SIZE: Int = 0x3023;
    pub const RED_SIZE: Int = 0x3024;
    pub const DEPTH_SIZE: Int = 0x3025;
    pub const STENCIL_SIZE: Int = 0x3026;
    pub const SURFACE_TYPE: Int = 0x3033;
    pub const NONE: Int = 0x3038;
    pub const COLOR_BUFFER_TYPE: Int = 0x303F;
    pub const RENDERABLE_TYPE: Int = 0x3040;
    pub const VENDOR: Int = 0x3053;
    pub const VERSION: Int = 0x3054;
    pub const RGB_BUFFER: Int = 0x308E;
    pub const OPENGL_API: Enum = 0x30A2;
    pub const PBUFFER_BIT: Int = 0x0001;
    pub const OPENGL_BIT: Int = 0x0008;

    #[link(name = "EGL")]
    extern "C" {
        pub fn eglGetPlatformDisplay(
            platform: Enum,
            native_display: *mut c_void,
            attrib_list: *const isize,
        ) -> Display;
        pub fn eglGetDisplay(native_display: *mut c_void) -> Display;
        pub fn eglInitialize(dpy: Display, major: *mut Int, minor: *mut Int) -> Boolean;
        pub fn eglChooseConfig(
            dpy: Display,
            attrib_list: *const Int,
            configs: *mut Config,
            config_size: Int,
            num_config: *mut Int,
        ) -> Boolean;
        pub fn eglBindAPI(api: Enum) -> Boolean;
        pub fn eglCreateContext(
            dpy: Display,
            config: Config,
            share_context: Context,
            attrib_list: *const Int,
        ) -> Context;
        pub fn eglMakeCurrent(
            dpy: Display,
            draw: *mut c_void,
            read: *mut c_void,
            ctx: Context,
        ) -> Boolean;
        pub fn eglDestroyContext(dpy: Display, ctx: Context) -> Boolean;
        pub fn eglGetError() -> Int;
        pub fn eglQueryString(dpy: Display, name: Int) -> *const c_char;
        pub fn eglGetProcAddress(name: *const c_char) -> *mut c_void;
    }
}

/// `GL_RENDERER` and `GL_VERSION` of `glGetString`.
const GL_RENDERER: u32 = 0x1F01;
const GL_VERSION: u32 = 0x1F02;

/// An EGL display and an OpenGL context on it, current on the thread that made it.
struct GlContext {
    display: egl::Display,
    context: egl::Context,
    /// "vendor, EGL version; GL renderer, GL version".
    description: String,
}

fn egl_error(what: &str) -> Error {
    // SAFETY: eglGetError takes no arguments and reads the thread's last EGL error.
    let code = unsafe { egl::eglGetError() };
    Error::Render(format!(
        "{what} failed (EGL error 0x{code:04X}); offscreen rendering needs Mesa's EGL \
         (Debian: libegl-mesa0 libgl1-mesa-dri, installed by scripts/setup)"
    ))
}

impl GlContext {
    fn new() -> Result<GlContext> {
        // SAFETY: the arguments follow EGL 1.5: a platform enum with EGL_DEFAULT_DISPLAY
        // (NULL) and no attributes; eglGetDisplay(NULL) is the default display. Both return
        // EGL_NO_DISPLAY (NULL) on failure, which is checked.
        let mut display = unsafe {
            egl::eglGetPlatformDisplay(
                egl::PLATFORM_SURFACELESS_MESA,
                std::ptr::null_mut(),
                std::ptr::null(),
            )
        };
        let (mut major, mut minor) = (0, 0);
        // SAFETY: display is checked non-NULL before use; major/minor are valid out-pointers.
        let init = |d: egl::Display, ma: &mut i32, mi: &mut i32| {
            !d.is_null() && unsafe { egl::eglInitialize(d, ma, mi) } != 0
        };
        if !init(display, &mut major, &mut minor) {
            // SAFETY: as above.
            display = unsafe { egl::eglGetDisplay(std::ptr::null_mut()) };
            if !init(display, &mut major, &mut minor) {
                return Err(egl_error("eglInitialize (surfaceless and default display)"));
            }
        }
        let attribs = [
            egl::RED_SIZE,
            8,
            egl::GREEN_SIZE,
            8,
            egl::BLUE_SIZE,
            8,
            egl::ALPHA_SIZE,
            8,
            egl::DEPTH_SIZE,
            24,
            egl::STENCIL_SIZE,
            8,
            egl::COLOR_BUFFER_TYPE,
            egl::RGB_BUFFER,
            egl::SURFACE_TYPE,
            egl::PBUFFER_BIT,
            egl::RENDERABLE_TYPE,
            egl::OPENGL_BIT,
            egl::NONE,
        ];
        let mut config: egl::Config = std::ptr::null_mut();
        let mut n = 0;
        // SAFETY: display is initialized; attribs is EGL_NONE-terminated; config holds one.
        let ok = unsafe { egl::eglChooseConfig(display, attribs.as_ptr(), &mut config, 1, &mut n) };
        if ok == 0 || n < 1 {
            return Err(egl_error(
                "eglChooseConfig (RGBA8, depth 24, desktop OpenGL)",
            ));
        }
        // SAFETY: plain enum argument.
        if unsafe { egl::eglBindAPI(egl::OPENGL_API) } == 0 {
            return Err(egl_error("eglBindAPI(EGL_OPENGL_API)"));
        }
        // SAFETY: display and config are valid; no share context, no attributes.
        let context = unsafe {
            egl::eglCreateContext(display, config, std::ptr::null_mut(), std::ptr::null())
        };
        if context.is_null() {
            return Err(egl_error("eglCreateContext"));
        }
        let mut gl = GlContext {
            display,
            context,
            description: String::new(),
        };
        gl.make_current()?;
        // SAFETY: display is initialized; eglQueryString returns static strings or NULL.
        let query = |name| unsafe { cstr_or_empty(egl::eglQueryString(display, name)) };
        let (vendor, version) = (query(egl::VENDOR), query(egl::VERSION));
        gl.description = format!(
            "{vendor} EGL {version}; {} ({})",
            gl_string(GL_RENDERER),
            gl_string(GL_VERSION)
        );
        Ok(gl)
    }

    fn make_current(&self) -> Result<()> {
        // SAFETY: display and context are alive (owned by self); surfaceless contexts take
        // EGL_NO_SURFACE (NULL) for draw and read (EGL_KHR_surfaceless_context).
        let ok = unsafe {
            egl::eglMakeCurrent(
                self.display,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                self.context,
            )
        };
        if ok == 0 {
            return Err(egl_error("eglMakeCurrent"));
        }
        Ok(())
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        // SAFETY: the context was made by this display and is released here once. The
        // display itself is left initialized: EGL displays are per-process singletons that
        // other renderers may still use.
        unsafe {
            egl::eglMakeCurrent(
                self.display,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            );
            egl::eglDestroyContext(self.display, self.context);
        }
    }
}

/// # Safety
/// `p` is NULL or a NUL-terminated string.
unsafe fn cstr_or_empty(p: *const c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: by the caller's contract.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// `glGetString(name)` of the current context, looked up through `eglGetProcAddress`.
fn gl_string(name: u32) -> String {
    // SAFETY: a NUL-terminated function name; the result is NULL or the function.
    let f = unsafe { egl::eglGetProcAddress(c"glGetString".as_ptr()) };
    if f.is_null() {
        return "unknown GL".into();
    }
    // SAFETY: glGetString has the C signature `const GLubyte* glGetString(GLenum)`; a GL
    // context is current (the only caller runs after make_current).
    let get: extern "C" fn(u32) -> *const c_char = unsafe { std::mem::transmute(f) };
    // SAFETY: glGetString returns a static NUL-terminated string or NULL.
    unsafe { cstr_or_empty(get(name)) }
}

/// Where the camera looks from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Camera {
    /// `mjCAMERA_TRACKING`: looks at the centre of mass of the subtree of `body`, from a
    /// fixed direction (the camera translates with the body, it does not turn with it).
    Tracking {
        /// Body id tracked.
        body: usize,
        /// Distance from the look-at point (m).
        distance: f64,
        /// Azimuth (degrees; 90 looks along +y, i.e. the camera stands on the -y side).
        azimuth: f64,
        /// Elevation (degrees; negative looks down).
        elevation: f64,
    },
    /// `mjCAMERA_FREE` looking at a fixed point.
    Free {
        /// Look-at point (m, world).
        lookat: [f64; 3],
        /// Distance from it (m).
        distance: f64,
        /// Azimuth (degrees).
        azimuth: f64,
        /// Elevation (degrees).
        elevation: f64,
    },
}

/// Shape of an extra geom drawn into the scene ([`Marker`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerShape {
    /// Sphere; size[0] is the radius.
    Sphere,
    /// Box; size is the half extents.
    Box,
    /// Cylinder; size[0] radius, size[1] half height.
    Cylinder,
    /// Capsule; size[0] radius, size[1] half length.
    Capsule,
}

/// A decoration geom added to the scene after the model's own (`mjv_initGeom`): lidar hits,
/// floor grid lines, paths. It is drawn, never simulated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker {
    /// Shape.
    pub shape: MarkerShape,
    /// Size, as the shape reads it.
    pub size: [f64; 3],
    /// Centre (m, world).
    pub pos: [f64; 3],
    /// Orientation, row-major rotation matrix.
    pub mat: [f64; 9],
    /// Colour.
    pub rgba: [f32; 4],
}

impl Marker {
    /// The identity orientation.
    pub const IDENTITY: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
}

/// Settings fixed when a [`Renderer`] is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Multisamples of the offscreen buffer (0: none; each doubles llvmpipe's fill cost).
    pub samples: i32,
    /// Side of the shadow map (pixels); the dominant cost of a software-rendered frame
    /// (4096, MuJoCo's default, is about 5x 1024 on llvmpipe).
    pub shadow_size: i32,
    /// Most geoms of a scene, the model's and the markers together.
    pub max_geoms: usize,
    /// Add a directional key light from above the camera's side (the scene's own lights
    /// are kept).
    pub key_light: bool,
    /// The key light casts shadows (about 2.5x the cost of a frame of the G1 on llvmpipe).
    pub shadows: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 640,
            height: 360,
            samples: 0,
            shadow_size: 1024,
            max_geoms: 4000,
            key_light: true,
            shadows: true,
        }
    }
}

/// An RGB image, rows top to bottom, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// `width * height * 3` bytes, row-major, top row first.
    pub rgb: Vec<u8>,
}

/// MuJoCo's renderer for one model layout: the GL context, `mjvScene`, `mjrContext`,
/// `mjvOption` and `mjvCamera`, owned.
pub struct Renderer {
    scene: Box<ffi::mjvScene>,
    context: Box<ffi::mjrContext>,
    option: ffi::mjvOption,
    camera: ffi::mjvCamera,
    options: RenderOptions,
    layout: [i64; 10],
    nbody: usize,
    rows: Vec<u8>,
    // Declared last: dropped after the fields above, which Drop frees while it is current.
    gl: GlContext,
}

impl Renderer {
    /// Makes an offscreen GL context and MuJoCo's scene and render context for `model`
    /// (meshes and textures are uploaded now). The model's offscreen buffer size, samples
    /// and shadow map size are taken from `options` (on a copy; `model` is unchanged).
    pub fn new(model: &Model, options: RenderOptions) -> Result<Renderer> {
        let (w, h) = (options.width, options.height);
        if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
            return Err(Error::Render(format!(
                "image size {w}x{h}: width and height must be in 16..=4096"
            )));
        }
        if !(0..=16).contains(&options.samples)
            || !(64..=8192).contains(&options.shadow_size)
            || options.max_geoms < 16
        {
            return Err(Error::Render(format!(
                "render options {options:?}: samples in 0..=16, shadow_size in 64..=8192, \
                 max_geoms >= 16"
            )));
        }
        let gl = GlContext::new()?;
        let mut sized = model.clone();
        {
            let vis = &mut sized.raw_mut().vis;
            vis.global.offwidth = w as i32;
            vis.global.offheight = h as i32;
            vis.quality.offsamples = options.samples;
            vis.quality.shadowsize = options.shadow_size;
        }
        let mut scene: Box<ffi::mjvScene> = Box::default();
        let mut context: Box<ffi::mjrContext> = Box::default();
        let mut option = ffi::mjvOption::default();
        let mut camera = ffi::mjvCamera::default();
        // SAFETY: the defaults write plain structs we own; mjv_makeScene allocates the
        // scene's buffers for `sized` (same layout as `model`), freed in Drop; a GL context
        // is current (GlContext::new made it so), which mjr_makeContext needs to upload the
        // model's meshes and textures and to make the offscreen framebuffer.
        unsafe {
            ffi::mjv_defaultScene(scene.as_mut());
            ffi::mjv_defaultOption(&mut option);
            ffi::mjv_defaultCamera(&mut camera);
            ffi::mjr_defaultContext(context.as_mut());
            ffi::mjv_makeScene(sized.as_ptr(), scene.as_mut(), options.max_geoms as i32);
            ffi::mjr_makeContext(
                sized.as_ptr(),
                context.as_mut(),
                ffi::mjFONTSCALE_100 as i32,
            );
            ffi::mjr_setBuffer(ffi::mjFB_OFFSCREEN as i32, context.as_mut());
        }
        let renderer = Renderer {
            scene,
            context,
            option,
            camera,
            options,
            layout: model.layout(),
            nbody: model.nbody(),
            rows: vec![0; w * h * 3],
            gl,
        };
        if renderer.context.currentBuffer != ffi::mjFB_OFFSCREEN as i32
            || renderer.context.offWidth < w as i32
            || renderer.context.offHeight < h as i32
        {
            return Err(Error::Render(format!(
                "MuJoCo's offscreen buffer is {}x{} (wanted {w}x{h}) or not selected",
                renderer.context.offWidth, renderer.context.offHeight
            )));
        }
        Ok(renderer)
    }

    /// The GL implementation in use, e.g. "Mesa Project EGL 1.5; llvmpipe (LLVM 15.0.6,
    /// 256 bits) (4.5 (Compatibility Profile) Mesa 22.3.6)".
    pub fn description(&self) -> &str {
        &self.gl.description
    }

    /// The options the renderer was made with.
    pub fn options(&self) -> RenderOptions {
        self.options
    }

    /// Shows or hides geom group `group` (0..6; MuJoCo shows 0, 1, 2 by default).
    pub fn set_geom_group(&mut self, group: usize, visible: bool) {
        if let Some(g) = self.option.geomgroup.get_mut(group) {
            *g = visible as u8;
        }
    }

    /// Renders `data` (its kinematics must be current: `forward` or `kinematics_com`)
    /// from `camera`, with `markers` added to the scene; markers beyond the scene's
    /// capacity are dropped (the count drawn is returned with the frame).
    pub fn render(
        &mut self,
        model: &Model,
        data: &mut Data,
        camera: &Camera,
        markers: &[Marker],
    ) -> Result<(Frame, usize)> {
        if model.layout() != self.layout {
            return Err(Error::Render(format!(
                "renderer made for a model of layout {:?}, used with {:?}",
                self.layout,
                model.layout()
            )));
        }
        data.check(model);
        let (az, el, dist) = match *camera {
            Camera::Tracking {
                body,
                distance,
                azimuth,
                elevation,
            } => {
                if body >= self.nbody {
                    return Err(Error::Render(format!(
                        "tracking camera on body {body}: the model has {} bodies",
                        self.nbody
                    )));
                }
                self.camera.type_ = ffi::mjCAMERA_TRACKING as i32;
                self.camera.trackbodyid = body as i32;
                (azimuth, elevation, distance)
            }
            Camera::Free {
                lookat,
                distance,
                azimuth,
                elevation,
            } => {
                self.camera.type_ = ffi::mjCAMERA_FREE as i32;
                self.camera.lookat = lookat;
                (azimuth, elevation, distance)
            }
        };
        if !(az.is_finite() && el.is_finite() && dist.is_finite() && dist > 0.0) {
            return Err(Error::Render(format!(
                "camera {camera:?}: angles must be finite and the distance positive"
            )));
        }
        self.camera.azimuth = az;
        self.camera.elevation = el;
        self.camera.distance = dist;
        self.gl.make_current()?;
        let (w, h) = (self.options.width, self.options.height);
        let viewport = ffi::mjrRect {
            left: 0,
            bottom: 0,
            width: w as i32,
            height: h as i32,
        };
        let mut drawn = 0;
        // SAFETY: model and data share the layout the scene was made for (checked above);
        // the scene, option and camera are ours; no perturbation (NULL). Markers are
        // written only into geoms [ngeom, maxgeom) of the scene's own array.
        unsafe {
            ffi::mjv_updateScene(
                model.as_ptr(),
                data.as_mut_ptr(),
                &self.option,
                std::ptr::null(),
                &mut self.camera,
                ffi::mjCAT_ALL as i32,
                self.scene.as_mut(),
            );
            let scn = self.scene.as_mut();
            for m in markers {
                if scn.ngeom >= scn.maxgeom {
                    break;
                }
                let g = scn.geoms.add(scn.ngeom as usize);
                let shape = match m.shape {
                    MarkerShape::Sphere => ffi::mjGEOM_SPHERE,
                    MarkerShape::Box => ffi::mjGEOM_BOX,
                    MarkerShape::Cylinder => ffi::mjGEOM_CYLINDER,
                    MarkerShape::Capsule => ffi::mjGEOM_CAPSULE,
                };
                ffi::mjv_initGeom(
                    g,
                    shape as i32,
                    m.size.as_ptr(),
                    m.pos.as_ptr(),
                    m.mat.as_ptr(),
                    m.rgba.as_ptr(),
                );
                (*g).category = ffi::mjCAT_DECOR as i32;
                scn.ngeom += 1;
                drawn += 1;
            }
            if self.options.key_light && (scn.nlight as usize) < scn.lights.len() {
                let light = &mut scn.lights[scn.nlight as usize];
                *light = ffi::mjvLight::default();
                light.id = -1;
                light.type_ = ffi::mjLIGHT_DIRECTIONAL as i32;
                // From above, slightly behind the camera's side.
                let (sa, ca) = (az.to_radians().sin(), az.to_radians().cos());
                let dir = [0.35 * ca as f32, 0.35 * sa as f32, -1.0f32];
                let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
                light.dir = [dir[0] / n, dir[1] / n, dir[2] / n];
                // The shadow map's frustum starts at the light: 3 m up-light of the look-at
                // point, so it covers what the camera sees wherever the body has run.
                let at = self.camera.lookat;
                light.pos = std::array::from_fn(|k| at[k] as f32 - 3.0 * light.dir[k]);
                light.diffuse = [0.6, 0.6, 0.6];
                light.ambient = [0.15, 0.15, 0.15];
                light.specular = [0.2, 0.2, 0.2];
                light.attenuation = [1.0, 0.0, 0.0];
                light.cutoff = 180.0;
                light.castshadow = self.options.shadows as u8;
                light.intensity = 1.0;
                light.range = 100.0;
                scn.nlight += 1;
            }
            ffi::mjr_render(viewport, scn, self.context.as_ref());
            ffi::mjr_readPixels(
                self.rows.as_mut_ptr(),
                std::ptr::null_mut(),
                viewport,
                self.context.as_ref(),
            );
        }
        // OpenGL's rows run bottom to top.
        let mut rgb = vec![0u8; w * h * 3];
        for (y, row) in rgb.chunks_exact_mut(w * 3).enumerate() {
            let src = (h - 1 - y) * w * 3;
            row.copy_from_slice(&self.rows[src..src + w * 3]);
        }
        Ok((
            Frame {
                width: w,
                height: h,
                rgb,
            },
            drawn,
        ))
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // A failure to make the context current leaks GL objects only.
        let _ = self.gl.make_current();
        // SAFETY: the context and scene were made in `new` and are freed once, here, with
        // their GL context current.
        unsafe {
            ffi::mjr_freeContext(self.context.as_mut());
            ffi::mjv_freeScene(self.scene.as_mut());
        }
    }
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("options", &self.options)
            .field("gl", &self.gl.description)
            .finish()
    }
}
