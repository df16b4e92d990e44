//! `mujoco-sys`: the MuJoCo C library (>= 3.0) for chase.
//!
//! Two layers:
//! - [`ffi`]: bindgen output over the headers of the library this crate links, generated at
//!   build time (`build.rs`), so the declarations always match the binary;
//! - the safe layer: [`Model`] (immutable during simulation, `Send + Sync`, shareable by
//!   `Arc`), [`Data`] (`Send`; every call checks that it is used with a model of its own
//!   layout), [`Spec`] (the mjSpec model editor used to assemble our scenes), name <-> id
//!   lookups, and slices over the arrays chase reads and writes.
//!
//! Every `unsafe` block of the workspace lives in this crate; each states the invariant
//! that makes it sound.
#![warn(missing_docs)]

/// Raw bindgen declarations of `mujoco.h` (functions `mj_*`, `mjs_*`, `mjd_*`, `mju_*`,
/// the visualizer `mjv_*` and renderer `mjr_*`, and all `mj*` types and constants).
#[allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    dead_code,
    missing_docs,
    clippy::all
)]
pub mod ffi {
    include!(concat!(env!("OUT_DIR"), "/bindings.rs"));
}

mod data;
mod model;
pub mod render;
mod spec;

pub use data::{differentiate_pos, integrate_pos, Contact, Data, StateSig};
pub use model::{Model, ObjType};
pub use render::{Camera, Frame, Marker, MarkerShape, RenderOptions, Renderer};
pub use spec::{GeomContact, GeomDef, GeomEntry, GeomKind, Spec};

use std::ffi::CStr;
use std::path::PathBuf;

/// Errors of the safe layer. MuJoCo's own message is kept verbatim where it gives one.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The model file does not exist or cannot be read.
    #[error("model file {path}: {reason}")]
    File {
        /// The file asked for.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// MuJoCo's XML parser or compiler rejected the model.
    #[error("MuJoCo could not load {source_name}: {message}")]
    Load {
        /// The file, or `<string>` for an in-memory model.
        source_name: String,
        /// MuJoCo's error text.
        message: String,
    },
    /// The headers this crate was compiled against differ from the library loaded at run time.
    #[error(
        "MuJoCo version mismatch: compiled against headers {header}, loaded library {library}; \
         rebuild (cargo clean -p mujoco-sys) or fix MUJOCO_DIR / the rpath"
    )]
    Version {
        /// `mjVERSION_HEADER` of the headers.
        header: i32,
        /// `mj_version()` of the loaded library.
        library: i32,
    },
    /// A named element is not in the model.
    #[error("no {kind} named {name:?} in the model")]
    Name {
        /// Element kind (body, joint, ...).
        kind: &'static str,
        /// The name looked up.
        name: String,
    },
    /// The model editor refused an operation.
    #[error("MuJoCo spec: {0}")]
    Spec(String),
    /// Offscreen rendering failed (no EGL / OpenGL, bad options, model mismatch).
    #[error("MuJoCo render: {0}")]
    Render(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// `mjVERSION_HEADER` of the headers this crate was generated from (e.g. 3017000 = 3.17.0).
pub const HEADER_VERSION: i32 = ffi::mjVERSION_HEADER as i32;

/// Checks that the loaded MuJoCo library is the version whose headers we compiled against.
/// Called by every model constructor; cheap.
pub fn check_version() -> Result<()> {
    // SAFETY: mj_version takes no arguments and reads a compile-time constant of the library.
    let library = unsafe { ffi::mj_version() };
    if library != HEADER_VERSION {
        return Err(Error::Version {
            header: HEADER_VERSION,
            library,
        });
    }
    route_log_to_stderr();
    Ok(())
}

static LOG_HANDLERS: std::sync::Once = std::sync::Once::new();

/// Sends MuJoCo's log to stderr instead of `MUJOCO_LOG.TXT` in the working directory
/// (which MuJoCo appends to on every unstable step by default, dirtying the checkout the
/// provenance records). Warnings go through our handler, printed as `MuJoCo warning: ...`;
/// errors keep MuJoCo's default handler, which must not return to MuJoCo (it prints the
/// message and exits), with its file output turned off. Done once per process, on the first
/// [`check_version`] (every model load and parse calls it) so before any simulation runs.
pub fn route_log_to_stderr() {
    LOG_HANDLERS.call_once(|| {
        // SAFETY: mju_getLogConfig/mju_setLogConfig copy a plain struct by value. The
        // handler pointer is a global that MuJoCo only reads; it is written once, here,
        // before any model exists (Once), so no MuJoCo call races with the write. The
        // handler has the declared C signature and never unwinds.
        unsafe {
            let mut config = ffi::mju_getLogConfig();
            config.logto_file = false;
            config.logto_console = true;
            ffi::mju_setLogConfig(config);
            ffi::mju_user_warning = Some(warning_to_stderr);
        }
    });
}

/// MuJoCo's warning handler: the message to stderr. Never panics (a write error is
/// ignored) and never calls back into MuJoCo.
extern "C" fn warning_to_stderr(message: *const std::os::raw::c_char) {
    use std::io::Write;
    let text = if message.is_null() {
        std::borrow::Cow::Borrowed("(no message)")
    } else {
        // SAFETY: MuJoCo passes a NUL-terminated buffer that lives for the call.
        unsafe { CStr::from_ptr(message) }.to_string_lossy()
    };
    let _ = writeln!(std::io::stderr().lock(), "MuJoCo warning: {text}");
}

/// The loaded library's version string, e.g. `"3.17.0"`.
pub fn version_string() -> String {
    // SAFETY: mj_versionString returns a pointer to a static NUL-terminated string.
    unsafe { CStr::from_ptr(ffi::mj_versionString()) }
        .to_string_lossy()
        .into_owned()
}

/// Turns a NUL-terminated error buffer into a trimmed `String`.
pub(crate) fn buffer_to_string(buf: &[u8]) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).trim().to_string()
}

/// A `CString` for MuJoCo; a name with an interior NUL is reported as a missing element.
pub(crate) fn c_name(kind: &'static str, name: &str) -> Result<std::ffi::CString> {
    std::ffi::CString::new(name).map_err(|_| Error::Name {
        kind,
        name: name.to_string(),
    })
}
