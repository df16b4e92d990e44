//! [`Spec`]: MuJoCo's model editor (`mjSpec`), used to assemble chase's scenes from the
//! upstream robot file: weld joints, strip visual meshes, add a floor, actuators, contact
//! geoms and options, then compile.
use crate::{buffer_to_string, c_name, check_version, ffi, Error, Model, Result};
use std::ffi::{CStr, CString};
use std::path::Path;
use std::ptr::NonNull;

/// Geometric primitive of a geom (`mjtGeom`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeomKind {
    /// Infinite plane (size: half-extents for rendering, grid spacing).
    Plane,
    /// Sphere (size\[0\] = radius).
    Sphere,
    /// Capsule (radius, half-length).
    Capsule,
    /// Ellipsoid (three radii).
    Ellipsoid,
    /// Cylinder (radius, half-length).
    Cylinder,
    /// Box (three half-sizes).
    Box,
    /// Triangle mesh.
    Mesh,
    /// Anything else, raw `mjtGeom` value.
    Other(i32),
}

impl GeomKind {
    fn from_raw(t: u32) -> GeomKind {
        match t {
            ffi::mjGEOM_PLANE => GeomKind::Plane,
            ffi::mjGEOM_SPHERE => GeomKind::Sphere,
            ffi::mjGEOM_CAPSULE => GeomKind::Capsule,
            ffi::mjGEOM_ELLIPSOID => GeomKind::Ellipsoid,
            ffi::mjGEOM_CYLINDER => GeomKind::Cylinder,
            ffi::mjGEOM_BOX => GeomKind::Box,
            ffi::mjGEOM_MESH => GeomKind::Mesh,
            other => GeomKind::Other(other as i32),
        }
    }
    fn raw(self) -> u32 {
        match self {
            GeomKind::Plane => ffi::mjGEOM_PLANE,
            GeomKind::Sphere => ffi::mjGEOM_SPHERE,
            GeomKind::Capsule => ffi::mjGEOM_CAPSULE,
            GeomKind::Ellipsoid => ffi::mjGEOM_ELLIPSOID,
            GeomKind::Cylinder => ffi::mjGEOM_CYLINDER,
            GeomKind::Box => ffi::mjGEOM_BOX,
            GeomKind::Mesh => ffi::mjGEOM_MESH,
            GeomKind::Other(v) => v as u32,
        }
    }
}

/// A geom as listed by [`Spec::geoms`].
#[derive(Debug, Clone, PartialEq)]
pub struct GeomEntry {
    /// Geom name ("" when unnamed).
    pub name: String,
    /// Name of the body that holds it ("world" for the world body).
    pub body: String,
    /// Primitive.
    pub kind: GeomKind,
    /// Contact type bits.
    pub contype: i32,
    /// Contact affinity bits.
    pub conaffinity: i32,
}

/// Contact properties of a geom, set with [`Spec::set_geom_contact`] or used by
/// [`Spec::add_geom`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeomContact {
    /// Contact type bits.
    pub contype: i32,
    /// Contact affinity bits.
    pub conaffinity: i32,
    /// Contact dimensionality: 1 frictionless, 3 sliding friction, 4, 6.
    pub condim: i32,
    /// Contact priority: the higher geom's parameters win.
    pub priority: i32,
    /// Sliding, torsional, rolling friction.
    pub friction: [f64; 3],
}

/// A new geom for [`Spec::add_geom`].
#[derive(Debug, Clone, PartialEq)]
pub struct GeomDef {
    /// Name (must be unique).
    pub name: String,
    /// Primitive.
    pub kind: GeomKind,
    /// Type-specific size.
    pub size: [f64; 3],
    /// Position in the body frame.
    pub pos: [f64; 3],
    /// Orientation in the body frame, w-first.
    pub quat: [f64; 4],
    /// Contact properties.
    pub contact: GeomContact,
    /// Visual group (0..5).
    pub group: i32,
    /// Colour.
    pub rgba: [f32; 4],
    /// Mass of the geom (0: massless, as a pure contact geom).
    pub mass: f64,
}

/// An editable model specification (`mjSpec`), owned.
pub struct Spec {
    ptr: NonNull<ffi::mjSpec>,
}

impl Drop for Spec {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_parseXML*/mj_makeSpec and is freed once, here.
        unsafe { ffi::mj_deleteSpec(self.ptr.as_ptr()) }
    }
}

// SAFETY: an mjSpec has no thread affinity and is only used through `&mut self`.
unsafe impl Send for Spec {}

fn element_name(el: *mut ffi::mjsElement) -> String {
    // SAFETY: el is a live element of a live spec; mjs_getName returns its name string,
    // and mjs_getString a NUL-terminated view of it valid until the name changes.
    unsafe {
        let s = ffi::mjs_getName(el);
        if s.is_null() {
            return String::new();
        }
        let c = ffi::mjs_getString(s);
        if c.is_null() {
            String::new()
        } else {
            CStr::from_ptr(c).to_string_lossy().into_owned()
        }
    }
}

impl Spec {
    /// Parses an MJCF file. MuJoCo's parser message is returned on failure.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Spec> {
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
        // SAFETY: NUL-terminated path; writable error buffer of the size passed; NULL VFS.
        let ptr = unsafe {
            ffi::mj_parseXML(
                cpath.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr() as *mut _,
                err.len() as i32,
            )
        };
        NonNull::new(ptr)
            .map(|ptr| Spec { ptr })
            .ok_or_else(|| Error::Load {
                source_name: path.display().to_string(),
                message: buffer_to_string(&err),
            })
    }

    /// Parses an MJCF document held in memory.
    pub fn from_xml_string(xml: &str) -> Result<Spec> {
        check_version()?;
        let cxml = CString::new(xml).map_err(|_| Error::Load {
            source_name: "<string>".into(),
            message: "XML contains a NUL byte".into(),
        })?;
        let mut err = [0u8; 1024];
        // SAFETY: NUL-terminated XML; writable error buffer; NULL VFS.
        let ptr = unsafe {
            ffi::mj_parseXMLString(
                cxml.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr() as *mut _,
                err.len() as i32,
            )
        };
        NonNull::new(ptr)
            .map(|ptr| Spec { ptr })
            .ok_or_else(|| Error::Load {
                source_name: "<string>".into(),
                message: buffer_to_string(&err),
            })
    }

    fn raw(&self) -> *mut ffi::mjSpec {
        self.ptr.as_ptr()
    }

    fn last_error(&self) -> String {
        // SAFETY: valid spec; mjs_getError returns a NUL-terminated string owned by it.
        let p = unsafe { ffi::mjs_getError(self.raw()) };
        if p.is_null() {
            return String::from("unknown error");
        }
        // SAFETY: non-null NUL-terminated string owned by the spec.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }

    fn find(&self, obj: u32, kind: &'static str, name: &str) -> Result<*mut ffi::mjsElement> {
        let cname = c_name(kind, name)?;
        // SAFETY: valid spec; NUL-terminated name.
        let el = unsafe { ffi::mjs_findElement(self.raw(), obj, cname.as_ptr()) };
        if el.is_null() {
            Err(Error::Name {
                kind,
                name: name.to_string(),
            })
        } else {
            Ok(el)
        }
    }

    fn elements(&self, obj: u32) -> Vec<*mut ffi::mjsElement> {
        let mut out = Vec::new();
        // SAFETY: valid spec; iteration returns live elements or NULL at the end.
        unsafe {
            let mut el = ffi::mjs_firstElement(self.raw(), obj);
            while !el.is_null() {
                out.push(el);
                el = ffi::mjs_nextElement(self.raw(), el);
            }
        }
        out
    }

    fn delete(&mut self, el: *mut ffi::mjsElement, what: &str) -> Result<()> {
        // SAFETY: el is a live element of this spec, not used after deletion.
        let rc = unsafe { ffi::mjs_delete(self.raw(), el) };
        if rc != 0 {
            return Err(Error::Spec(format!(
                "cannot delete {what}: {}",
                self.last_error()
            )));
        }
        Ok(())
    }

    /// Names of all joints, in tree order.
    pub fn joint_names(&self) -> Vec<String> {
        self.elements(ffi::mjOBJ_JOINT)
            .into_iter()
            .map(element_name)
            .collect()
    }

    /// Removes a joint: its body becomes rigidly attached to its parent (a weld that costs
    /// nothing at run time, unlike an equality constraint or a stiff PD).
    pub fn delete_joint(&mut self, name: &str) -> Result<()> {
        let el = self.find(ffi::mjOBJ_JOINT, "joint", name)?;
        self.delete(el, &format!("joint {name:?}"))
    }

    /// All geoms with their body and contact bits.
    pub fn geoms(&self) -> Vec<GeomEntry> {
        self.elements(ffi::mjOBJ_GEOM)
            .into_iter()
            .map(|el| {
                // SAFETY: el is a live geom element; mjs_asGeom returns its struct; the
                // parent body is live as long as the geom is.
                unsafe {
                    let g = &*ffi::mjs_asGeom(el);
                    let body = ffi::mjs_getParent(el);
                    let body = if body.is_null() {
                        String::new()
                    } else {
                        element_name((*body).element)
                    };
                    GeomEntry {
                        name: element_name(el),
                        body,
                        kind: GeomKind::from_raw(g.type_),
                        contype: g.contype,
                        conaffinity: g.conaffinity,
                    }
                }
            })
            .collect()
    }

    /// Removes every geom for which `pred` is true; returns how many were removed.
    pub fn delete_geoms_where(
        &mut self,
        mut pred: impl FnMut(&GeomEntry) -> bool,
    ) -> Result<usize> {
        let listed = self.geoms();
        let els = self.elements(ffi::mjOBJ_GEOM);
        let mut n = 0;
        for (entry, el) in listed.iter().zip(els) {
            if pred(entry) {
                self.delete(el, &format!("geom {:?}", entry.name))?;
                n += 1;
            }
        }
        Ok(n)
    }

    /// Removes every mesh asset (delete the geoms that use them first); returns how many.
    pub fn delete_all_meshes(&mut self) -> Result<usize> {
        let els = self.elements(ffi::mjOBJ_MESH);
        let n = els.len();
        for el in els {
            let name = element_name(el);
            self.delete(el, &format!("mesh {name:?}"))?;
        }
        Ok(n)
    }

    /// Removes every sensor; returns how many. (An accelerometer or force sensor makes
    /// every step run `mj_rnePostConstraint`; chase computes what it observes from the
    /// state instead.)
    pub fn delete_all_sensors(&mut self) -> Result<usize> {
        let els = self.elements(ffi::mjOBJ_SENSOR);
        let n = els.len();
        for el in els {
            let name = element_name(el);
            self.delete(el, &format!("sensor {name:?}"))?;
        }
        Ok(n)
    }

    /// Sets the contact properties of the named geom.
    pub fn set_geom_contact(&mut self, name: &str, c: GeomContact) -> Result<()> {
        let el = self.find(ffi::mjOBJ_GEOM, "geom", name)?;
        // SAFETY: el is a live geom element; `&mut self` gives exclusive access.
        unsafe {
            let g = &mut *ffi::mjs_asGeom(el);
            g.contype = c.contype;
            g.conaffinity = c.conaffinity;
            g.condim = c.condim;
            g.priority = c.priority;
            g.friction = c.friction;
        }
        Ok(())
    }

    /// Adds a geom to `body` ("world" for the world body).
    pub fn add_geom(&mut self, body: &str, def: &GeomDef) -> Result<()> {
        let b = self.find_body(body)?;
        let cname = c_name("geom", &def.name)?;
        // SAFETY: b is a live body of this spec; the new geom is initialised by MuJoCo with
        // defaults, then its plain fields are written; the name is copied by mjs_setName.
        unsafe {
            let g = ffi::mjs_addGeom(b, std::ptr::null());
            if g.is_null() {
                return Err(Error::Spec(format!("cannot add geom {:?}", def.name)));
            }
            let g = &mut *g;
            if ffi::mjs_setName(g.element, cname.as_ptr()) != 0 {
                return Err(Error::Spec(format!(
                    "geom name {:?}: {}",
                    def.name,
                    self.last_error()
                )));
            }
            g.type_ = def.kind.raw();
            g.size = def.size;
            g.pos = def.pos;
            g.quat = def.quat;
            g.contype = def.contact.contype;
            g.conaffinity = def.contact.conaffinity;
            g.condim = def.contact.condim;
            g.priority = def.contact.priority;
            g.friction = def.contact.friction;
            g.group = def.group;
            g.rgba = def.rgba;
            g.mass = def.mass;
            if def.mass == 0.0 {
                g.density = 0.0;
            }
        }
        Ok(())
    }

    fn find_body(&self, name: &str) -> Result<*mut ffi::mjsBody> {
        let cname = c_name("body", name)?;
        // SAFETY: valid spec; NUL-terminated name.
        let b = unsafe { ffi::mjs_findBody(self.raw(), cname.as_ptr()) };
        if b.is_null() {
            Err(Error::Name {
                kind: "body",
                name: name.to_string(),
            })
        } else {
            Ok(b)
        }
    }

    /// Adds a site (a frame for sensors such as a lidar) to `body`.
    pub fn add_site(&mut self, body: &str, name: &str, pos: [f64; 3]) -> Result<()> {
        let b = self.find_body(body)?;
        let cname = c_name("site", name)?;
        // SAFETY: live body; new site initialised by MuJoCo; name copied.
        unsafe {
            let s = ffi::mjs_addSite(b, std::ptr::null());
            if s.is_null() || ffi::mjs_setName((*s).element, cname.as_ptr()) != 0 {
                return Err(Error::Spec(format!(
                    "cannot add site {name:?}: {}",
                    self.last_error()
                )));
            }
            (*s).pos = pos;
        }
        Ok(())
    }

    /// Adds a static body (no joint) under the world, for obstacles.
    pub fn add_static_body(&mut self, name: &str, pos: [f64; 3]) -> Result<()> {
        let world = self.find_body("world")?;
        let cname = c_name("body", name)?;
        // SAFETY: live world body; the new body is initialised by MuJoCo; name copied.
        unsafe {
            let b = ffi::mjs_addBody(world, std::ptr::null());
            if b.is_null() || ffi::mjs_setName((*b).element, cname.as_ptr()) != 0 {
                return Err(Error::Spec(format!(
                    "cannot add body {name:?}: {}",
                    self.last_error()
                )));
            }
            (*b).pos = pos;
        }
        Ok(())
    }

    /// Sets a joint's armature (reflected rotor inertia), viscous damping and friction loss.
    pub fn set_joint_dynamics(
        &mut self,
        name: &str,
        armature: f64,
        damping: f64,
        frictionloss: f64,
    ) -> Result<()> {
        let el = self.find(ffi::mjOBJ_JOINT, "joint", name)?;
        // SAFETY: live joint element; exclusive access through &mut self.
        unsafe {
            let j = &mut *ffi::mjs_asJoint(el);
            j.armature = armature;
            j.damping[0] = damping;
            j.frictionloss = frictionloss;
        }
        Ok(())
    }

    /// Joint range (lower, upper) in radians as written in the file.
    pub fn joint_range(&self, name: &str) -> Result<[f64; 2]> {
        let el = self.find(ffi::mjOBJ_JOINT, "joint", name)?;
        // SAFETY: live joint element; read only.
        Ok(unsafe { (*ffi::mjs_asJoint(el)).range })
    }

    /// Adds a position servo on `joint`: force = kp (ctrl - q) - kv qdot, clamped to
    /// ±`effort`. With the `implicitfast` integrator the damping term is integrated
    /// implicitly, which keeps stiff PD stable at larger timesteps.
    pub fn add_position_actuator(
        &mut self,
        name: &str,
        joint: &str,
        kp: f64,
        kv: f64,
        effort: f64,
    ) -> Result<()> {
        self.find(ffi::mjOBJ_JOINT, "joint", joint)?;
        let cname = c_name("actuator", name)?;
        let cjoint = c_name("joint", joint)?;
        // SAFETY: valid spec; new actuator initialised by MuJoCo; mjs_setToPosition writes
        // gain/bias parameters; strings are copied by mjs_setName/mjs_setString.
        unsafe {
            let a = ffi::mjs_addActuator(self.raw(), std::ptr::null());
            if a.is_null() {
                return Err(Error::Spec(format!("cannot add actuator {name:?}")));
            }
            let a = &mut *a;
            if ffi::mjs_setName(a.element, cname.as_ptr()) != 0 {
                return Err(Error::Spec(format!(
                    "actuator {name:?}: {}",
                    self.last_error()
                )));
            }
            let mut kv_arr = [kv];
            let msg = ffi::mjs_setToPosition(
                a,
                kp,
                kv_arr.as_mut_ptr(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                0.0,
            );
            if !msg.is_null() && *msg != 0 {
                return Err(Error::Spec(format!(
                    "actuator {name:?}: {}",
                    CStr::from_ptr(msg).to_string_lossy()
                )));
            }
            a.trntype = ffi::mjTRN_JOINT;
            ffi::mjs_setString(a.target, cjoint.as_ptr());
            a.forcelimited = ffi::mjLIMITED_TRUE;
            a.forcerange = [-effort, effort];
            a.ctrllimited = ffi::mjLIMITED_FALSE;
        }
        Ok(())
    }

    /// Physics options (`mjOption`: timestep, integrator, solver, iterations, cone, ...).
    pub fn option_mut(&mut self) -> &mut ffi::mjOption {
        // SAFETY: valid spec; the option struct is plain data owned by it; &mut self unique.
        unsafe { &mut (*self.raw()).option }
    }

    /// Compiles the spec into a model. MuJoCo's compiler message is returned on failure.
    pub fn compile(&mut self) -> Result<Model> {
        // SAFETY: valid spec; NULL VFS reads any referenced files from disk.
        let m = unsafe { ffi::mj_compile(self.raw(), std::ptr::null()) };
        match NonNull::new(m) {
            Some(ptr) => Ok(Model::from_raw(ptr)),
            None => Err(Error::Load {
                source_name: "spec".into(),
                message: self.last_error(),
            }),
        }
    }

    /// The spec as MJCF text (after `compile`, which fills in derived values).
    pub fn to_xml_string(&self) -> Result<String> {
        let mut err = [0u8; 1024];
        let mut size = 1 << 16;
        loop {
            let mut buf = vec![0u8; size];
            // SAFETY: valid spec; buffers writable with the sizes passed. MuJoCo returns the
            // needed size when the buffer is too small.
            let rc = unsafe {
                ffi::mj_saveXMLString(
                    self.raw(),
                    buf.as_mut_ptr() as *mut _,
                    size as i32,
                    err.as_mut_ptr() as *mut _,
                    err.len() as i32,
                )
            };
            if rc < 0 {
                return Err(Error::Spec(format!("save XML: {}", buffer_to_string(&err))));
            }
            if rc == 0 {
                return Ok(buffer_to_string(&buf));
            }
            size = rc as usize + 1;
        }
    }
}
