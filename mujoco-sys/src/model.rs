//! [`Model`]: an owned, compiled `mjModel`.
use crate::{buffer_to_string, c_name, check_version, ffi, Error, Result};
use std::ffi::{CStr, CString};
use std::path::Path;
use std::ptr::NonNull;

/// Kinds of named model elements (a subset of `mjtObj`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjType {
    /// `mjOBJ_BODY`
    Body,
    /// `mjOBJ_JOINT`
    Joint,
    /// `mjOBJ_GEOM`
    Geom,
    /// `mjOBJ_SITE`
    Site,
    /// `mjOBJ_ACTUATOR`
    Actuator,
    /// `mjOBJ_SENSOR`
    Sensor,
    /// `mjOBJ_MESH`
    Mesh,
}

impl ObjType {
    pub(crate) fn raw(self) -> i32 {
        (match self {
            ObjType::Body => ffi::mjOBJ_BODY,
            ObjType::Joint => ffi::mjOBJ_JOINT,
            ObjType::Geom => ffi::mjOBJ_GEOM,
            ObjType::Site => ffi::mjOBJ_SITE,
            ObjType::Actuator => ffi::mjOBJ_ACTUATOR,
            ObjType::Sensor => ffi::mjOBJ_SENSOR,
            ObjType::Mesh => ffi::mjOBJ_MESH,
        }) as i32
    }

    /// Lower-case name for messages.
    pub fn label(self) -> &'static str {
        match self {
            ObjType::Body => "body",
            ObjType::Joint => "joint",
            ObjType::Geom => "geom",
            ObjType::Site => "site",
            ObjType::Actuator => "actuator",
            ObjType::Sensor => "sensor",
            ObjType::Mesh => "mesh",
        }
    }
}

/// A compiled MuJoCo model (`mjModel`), owned.
///
/// Simulation functions only read the model, so it is `Sync` and is shared between threads
/// by `Arc`. Parameters are changed through `&mut self` (domain randomization works on a
/// per-environment copy, [`Clone`] = `mj_copyModel`).
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
}

// SAFETY: an mjModel is a plain heap block with no thread affinity; MuJoCo only reads it
// during simulation, and every mutation here goes through `&mut self`.
unsafe impl Send for Model {}
// SAFETY: shared access (`&Model`) only reads; MuJoCo documents concurrent reads of one
// mjModel from several threads (one mjData each) as safe.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_loadXML/mj_compile/mj_copyModel and is freed once, here.
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl Clone for Model {
    fn clone(&self) -> Self {
        // SAFETY: self.ptr is a valid model; a NULL destination asks MuJoCo to allocate.
        let ptr = unsafe { ffi::mj_copyModel(std::ptr::null_mut(), self.ptr.as_ptr()) };
        Model {
            ptr: NonNull::new(ptr).expect("mj_copyModel: out of memory"),
        }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("nbody", &self.nbody())
            .field("ngeom", &self.ngeom())
            .finish()
    }
}

/// Read-only and mutable slices over `mjModel` arrays: `name`, `name_mut`, field, length.
macro_rules! model_arrays {
    ($( $(#[$doc:meta])* $name:ident, $name_mut:ident, $field:ident, $ty:ty, |$m:ident| $len:expr; )*) => {
        impl Model {
            $(
                $(#[$doc])*
                pub fn $name(&self) -> &[$ty] {
                    let $m = self.raw();
                    let len = ($len) as usize;
                    // SAFETY: MuJoCo allocates `$field` with exactly `len` elements for the
                    // lifetime of the model; the borrow of self keeps it alive and unchanged.
                    unsafe { std::slice::from_raw_parts($m.$field as *const $ty, len) }
                }
                $(#[$doc])*
                ///
                /// Mutable: changes take effect at the next simulation call.
                pub fn $name_mut(&mut self) -> &mut [$ty] {
                    let len = { let $m = self.raw(); ($len) as usize };
                    // SAFETY: as above; `&mut self` makes this the only live reference.
                    unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ref().$field as *mut $ty, len) }
                }
            )*
        }
    };
}

model_arrays! {
    /// Default configuration `qpos0` (nq).
    qpos0, qpos0_mut, qpos0, f64, |m| m.nq;
    /// Body masses (nbody).
    body_mass, body_mass_mut, body_mass, f64, |m| m.nbody;
    /// Body centre-of-mass offsets in the body frame (nbody x 3).
    body_ipos, body_ipos_mut, body_ipos, f64, |m| m.nbody as usize * 3;
    /// Body principal inertias (nbody x 3).
    body_inertia, body_inertia_mut, body_inertia, f64, |m| m.nbody as usize * 3;
    /// Parent body ids (nbody).
    body_parentid, body_parentid_mut, body_parentid, i32, |m| m.nbody;
    /// Geom friction: slide, spin, roll (ngeom x 3).
    geom_friction, geom_friction_mut, geom_friction, f64, |m| m.ngeom as usize * 3;
    /// Geom body ids (ngeom).
    geom_bodyid, geom_bodyid_mut, geom_bodyid, i32, |m| m.ngeom;
    /// Geom types, `mjtGeom` (ngeom).
    geom_type, geom_type_mut, geom_type, i32, |m| m.ngeom;
    /// Geom sizes (ngeom x 3).
    geom_size, geom_size_mut, geom_size, f64, |m| m.ngeom as usize * 3;
    /// Geom positions in the body frame (ngeom x 3).
    geom_pos, geom_pos_mut, geom_pos, f64, |m| m.ngeom as usize * 3;
    /// Geom contact type bits (ngeom).
    geom_contype, geom_contype_mut, geom_contype, i32, |m| m.ngeom;
    /// Geom contact affinity bits (ngeom).
    geom_conaffinity, geom_conaffinity_mut, geom_conaffinity, i32, |m| m.ngeom;
    /// Geom groups (ngeom).
    geom_group, geom_group_mut, geom_group, i32, |m| m.ngeom;
    /// Dof viscous damping (nv).
    dof_damping, dof_damping_mut, dof_damping, f64, |m| m.nv;
    /// Dof armature, reflected rotor inertia (nv).
    dof_armature, dof_armature_mut, dof_armature, f64, |m| m.nv;
    /// Dof dry friction loss (nv).
    dof_frictionloss, dof_frictionloss_mut, dof_frictionloss, f64, |m| m.nv;
    /// Joint limits (njnt x 2).
    jnt_range, jnt_range_mut, jnt_range, f64, |m| m.njnt as usize * 2;
    /// Joint types, `mjtJoint` (njnt).
    jnt_type, jnt_type_mut, jnt_type, i32, |m| m.njnt;
    /// Joint qpos addresses (njnt).
    jnt_qposadr, jnt_qposadr_mut, jnt_qposadr, i32, |m| m.njnt;
    /// Joint dof addresses (njnt).
    jnt_dofadr, jnt_dofadr_mut, jnt_dofadr, i32, |m| m.njnt;
    /// Joint body ids (njnt).
    jnt_bodyid, jnt_bodyid_mut, jnt_bodyid, i32, |m| m.njnt;
    /// Actuator gain parameters (nu x mjNGAIN); a position actuator has kp at 0.
    actuator_gainprm, actuator_gainprm_mut, actuator_gainprm, f64, |m| m.nu as usize * ffi::mjNGAIN as usize;
    /// Actuator bias parameters (nu x mjNBIAS); a position actuator has (0, -kp, -kv).
    actuator_biasprm, actuator_biasprm_mut, actuator_biasprm, f64, |m| m.nu as usize * ffi::mjNBIAS as usize;
    /// Actuator force limits (nu x 2).
    actuator_forcerange, actuator_forcerange_mut, actuator_forcerange, f64, |m| m.nu as usize * 2;
    /// Actuator transmission targets: (id, -1) per actuator (nu x 2).
    actuator_trnid, actuator_trnid_mut, actuator_trnid, i32, |m| m.nu as usize * 2;
    /// Site positions in the body frame (nsite x 3).
    site_pos, site_pos_mut, site_pos, f64, |m| m.nsite as usize * 3;
    /// Site body ids (nsite).
    site_bodyid, site_bodyid_mut, site_bodyid, i32, |m| m.nsite;
    /// Sensor data addresses (nsensor).
    sensor_adr, sensor_adr_mut, sensor_adr, i32, |m| m.nsensor;
    /// Sensor dimensions (nsensor).
    sensor_dim, sensor_dim_mut, sensor_dim, i32, |m| m.nsensor;
}

impl Model {
    /// Loads and compiles an MJCF or URDF file. MuJoCo's message is returned on failure.
    pub fn from_xml_file(path: impl AsRef<Path>) -> Result<Model> {
        check_version()?;
        let path = path.as_ref();
        if !path.is_file() {
            return Err(Error::File {
                path: path.to_path_buf(),
                reason: "not found or not a file".into(),
            });
        }
        let cpath = CString::new(path.to_string_lossy().as_bytes()).map_err(|_| Error::File {
            path: path.to_path_buf(),
            reason: "path contains a NUL byte".into(),
        })?;
        let mut err = [0u8; 1024];
        // SAFETY: cpath is NUL-terminated; err is a writable buffer of the size passed; a
        // NULL VFS means the file system.
        let ptr = unsafe {
            ffi::mj_loadXML(
                cpath.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr() as *mut _,
                err.len() as i32,
            )
        };
        NonNull::new(ptr)
            .map(|ptr| Model { ptr })
            .ok_or_else(|| Error::Load {
                source_name: path.display().to_string(),
                message: buffer_to_string(&err),
            })
    }

    /// Compiles an MJCF document held in memory (assets resolve against the working folder).
    pub fn from_xml_string(xml: &str) -> Result<Model> {
        let mut spec = crate::Spec::from_xml_string(xml)?;
        spec.compile()
    }

    pub(crate) fn from_raw(ptr: NonNull<ffi::mjModel>) -> Model {
        Model { ptr }
    }

    /// The raw `mjModel`, for read access.
    pub fn raw(&self) -> &ffi::mjModel {
        // SAFETY: ptr is valid for the lifetime of self.
        unsafe { self.ptr.as_ref() }
    }

    /// The raw `mjModel`, for changing scalar options (`opt`) directly.
    pub fn raw_mut(&mut self) -> &mut ffi::mjModel {
        // SAFETY: ptr is valid and `&mut self` makes the reference unique.
        unsafe { self.ptr.as_mut() }
    }

    pub(crate) fn as_ptr(&self) -> *const ffi::mjModel {
        self.ptr.as_ptr()
    }

    /// Number of generalized coordinates.
    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    /// Number of actuators.
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    /// Number of bodies, world included.
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    /// Number of joints.
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    /// Number of geoms.
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    /// Number of sites.
    pub fn nsite(&self) -> usize {
        self.raw().nsite as usize
    }
    /// Number of meshes.
    pub fn nmesh(&self) -> usize {
        self.raw().nmesh as usize
    }
    /// Length of `sensordata`.
    pub fn nsensordata(&self) -> usize {
        self.raw().nsensordata as usize
    }
    /// Physics timestep in seconds.
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }
    /// Sets the physics timestep.
    pub fn set_timestep(&mut self, dt: f64) {
        self.raw_mut().opt.timestep = dt;
    }
    /// Bytes of the model's heap block.
    pub fn size_bytes(&self) -> usize {
        // SAFETY: valid model pointer.
        unsafe { ffi::mj_sizeModel(self.as_ptr()) as usize }
    }

    /// Id of the named element, or `None`.
    pub fn id(&self, kind: ObjType, name: &str) -> Option<usize> {
        let cname = CString::new(name).ok()?;
        // SAFETY: valid model and NUL-terminated name.
        let id = unsafe { ffi::mj_name2id(self.as_ptr(), kind.raw(), cname.as_ptr()) };
        (id >= 0).then_some(id as usize)
    }

    /// Id of the named element, or an error naming it.
    pub fn require_id(&self, kind: ObjType, name: &str) -> Result<usize> {
        c_name(kind.label(), name)?;
        self.id(kind, name).ok_or_else(|| Error::Name {
            kind: kind.label(),
            name: name.to_string(),
        })
    }

    /// Name of element `id`, or `None` if it has none or `id` is out of range.
    pub fn name(&self, kind: ObjType, id: usize) -> Option<&str> {
        // SAFETY: valid model; MuJoCo checks the id range and returns NULL when out of range.
        let p = unsafe { ffi::mj_id2name(self.as_ptr(), kind.raw(), id as i32) };
        if p.is_null() {
            return None;
        }
        // SAFETY: MuJoCo returns a pointer into the model's NUL-terminated name table, alive
        // as long as the model.
        unsafe { CStr::from_ptr(p) }.to_str().ok()
    }

    /// The sizes that fix an `mjData`'s layout; a `Data` may only be used with a model of
    /// the same layout.
    // The casts are no-ops for MuJoCo 3.17 (sizes are mjtSize) but not for older 3.x.
    #[allow(clippy::unnecessary_cast)]
    pub(crate) fn layout(&self) -> [i64; 10] {
        let m = self.raw();
        [
            m.nq as i64,
            m.nv as i64,
            m.nu as i64,
            m.na as i64,
            m.nbody as i64,
            m.ngeom as i64,
            m.nsite as i64,
            m.nsensordata as i64,
            m.nmocap as i64,
            m.narena as i64,
        ]
    }
}
