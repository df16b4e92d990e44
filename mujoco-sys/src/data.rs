//! [`Data`]: an owned `mjData` and the simulation functions over it.
use crate::{ffi, Model};
use std::ptr::NonNull;

/// One detected contact (`mjContact`), as MuJoCo fills it.
pub type Contact = ffi::mjContact;

/// Which parts of the simulation state `get_state`/`set_state` move (`mjtState` bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateSig(pub u32);

impl StateSig {
    /// qpos, qvel, act, history.
    pub const PHYSICS: StateSig = StateSig(ffi::mjSTATE_PHYSICS);
    /// time + physics + plugin state.
    pub const FULL_PHYSICS: StateSig = StateSig(ffi::mjSTATE_FULLPHYSICS);
    /// Everything `mj_step` reads: full physics, user inputs (ctrl, applied forces) and the
    /// solver warm start. Restoring this reproduces a step bit for bit.
    pub const INTEGRATION: StateSig = StateSig(ffi::mjSTATE_INTEGRATION);
}

/// An owned simulation state (`mjData`) for one model layout (`Send`, and `Sync` for
/// concurrent reads).
///
/// Every function takes the model to simulate with; it must have the layout (sizes) of the
/// model the data was made from — the same model or a `Clone` of it with changed
/// parameters, as domain randomization uses. This is checked on every call (a handful of
/// integer compares), because a mismatch would make MuJoCo read out of bounds.
pub struct Data {
    ptr: NonNull<ffi::mjData>,
    layout: [i64; 10],
    nq: usize,
    nv: usize,
    nu: usize,
    nbody: usize,
    ngeom: usize,
    nsite: usize,
    nsensordata: usize,
}

// SAFETY: an mjData is a heap block with no thread affinity; it is only touched through
// `&mut self` (or `&self` for reads), so moving it to another thread is sound.
unsafe impl Send for Data {}
// SAFETY: every `&self` method only reads: it hands MuJoCo a pointer to the data for a
// function declared with `const mjData*` (jacobians, mass-matrix products, contact forces,
// state copies) or builds a shared slice. Mutation needs `&mut self`, so concurrent
// `&Data` readers never race with a writer.
unsafe impl Sync for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_makeData/mj_copyData and is freed once, here.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) }
    }
}

macro_rules! data_arrays {
    ($( $(#[$doc:meta])* $name:ident, $name_mut:ident, $field:ident, |$d:ident| $len:expr; )*) => {
        impl Data {
            $(
                $(#[$doc])*
                pub fn $name(&self) -> &[f64] {
                    let $d = self;
                    let len: usize = $len;
                    // SAFETY: MuJoCo allocates `$field` with `len` doubles for this layout;
                    // the borrow of self keeps the block alive and unaliased by writers.
                    unsafe { std::slice::from_raw_parts(self.ptr.as_ref().$field, len) }
                }
                $(#[$doc])*
                pub fn $name_mut(&mut self) -> &mut [f64] {
                    let $d = &*self;
                    let len: usize = $len;
                    // SAFETY: as above; `&mut self` makes this the only live reference.
                    unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ref().$field, len) }
                }
            )*
        }
    };
}

data_arrays! {
    /// Generalized positions (nq).
    qpos, qpos_mut, qpos, |d| d.nq;
    /// Generalized velocities (nv).
    qvel, qvel_mut, qvel, |d| d.nv;
    /// Generalized accelerations (nv); the input of `inverse`.
    qacc, qacc_mut, qacc, |d| d.nv;
    /// Solver warm start (nv).
    qacc_warmstart, qacc_warmstart_mut, qacc_warmstart, |d| d.nv;
    /// Actuator controls (nu).
    ctrl, ctrl_mut, ctrl, |d| d.nu;
    /// Applied generalized forces (nv).
    qfrc_applied, qfrc_applied_mut, qfrc_applied, |d| d.nv;
    /// Applied Cartesian wrenches per body, (force, torque) in world (nbody x 6).
    xfrc_applied, xfrc_applied_mut, xfrc_applied, |d| d.nbody * 6;
    /// Body frame positions (nbody x 3).
    xpos, xpos_mut, xpos, |d| d.nbody * 3;
    /// Body frame orientations, w-first (nbody x 4).
    xquat, xquat_mut, xquat, |d| d.nbody * 4;
    /// Body frame rotation matrices, row-major (nbody x 9).
    xmat, xmat_mut, xmat, |d| d.nbody * 9;
    /// Body centre-of-mass positions (nbody x 3).
    xipos, xipos_mut, xipos, |d| d.nbody * 3;
    /// Body velocities at the subtree com, (angular, linear) (nbody x 6).
    cvel, cvel_mut, cvel, |d| d.nbody * 6;
    /// Subtree centres of mass (nbody x 3).
    subtree_com, subtree_com_mut, subtree_com, |d| d.nbody * 3;
    /// Contact wrenches on bodies, com-based (nbody x 6).
    cfrc_ext, cfrc_ext_mut, cfrc_ext, |d| d.nbody * 6;
    /// Geom positions (ngeom x 3).
    geom_xpos, geom_xpos_mut, geom_xpos, |d| d.ngeom * 3;
    /// Geom rotation matrices (ngeom x 9).
    geom_xmat, geom_xmat_mut, geom_xmat, |d| d.ngeom * 9;
    /// Site positions (nsite x 3).
    site_xpos, site_xpos_mut, site_xpos, |d| d.nsite * 3;
    /// Site rotation matrices (nsite x 9).
    site_xmat, site_xmat_mut, site_xmat, |d| d.nsite * 9;
    /// Sensor readings (nsensordata).
    sensordata, sensordata_mut, sensordata, |d| d.nsensordata;
    /// Actuator forces in actuator space (nu).
    actuator_force, actuator_force_mut, actuator_force, |d| d.nu;
    /// Actuator forces in joint space (nv).
    qfrc_actuator, qfrc_actuator_mut, qfrc_actuator, |d| d.nv;
    /// Passive forces: springs, damping, gravity compensation (nv).
    qfrc_passive, qfrc_passive_mut, qfrc_passive, |d| d.nv;
    /// Bias forces C(q, v): Coriolis, centrifugal, gravity (nv).
    qfrc_bias, qfrc_bias_mut, qfrc_bias, |d| d.nv;
    /// Constraint forces in joint space (nv).
    qfrc_constraint, qfrc_constraint_mut, qfrc_constraint, |d| d.nv;
    /// Output of `inverse`: the generalized force that produces qacc (nv).
    qfrc_inverse, qfrc_inverse_mut, qfrc_inverse, |d| d.nv;
}

impl Data {
    /// A fresh state for `model` at `qpos0`, zero velocity.
    pub fn new(model: &Model) -> Data {
        // SAFETY: model is a valid compiled model.
        let ptr = unsafe { ffi::mj_makeData(model.as_ptr()) };
        let ptr = NonNull::new(ptr).expect("mj_makeData: out of memory");
        Data {
            ptr,
            layout: model.layout(),
            nq: model.nq(),
            nv: model.nv(),
            nu: model.nu(),
            nbody: model.nbody(),
            ngeom: model.ngeom(),
            nsite: model.nsite(),
            nsensordata: model.nsensordata(),
        }
    }

    /// A copy of this state (`mj_copyData`).
    pub fn clone_with(&self, model: &Model) -> Data {
        self.check(model);
        // SAFETY: layouts match (checked); NULL destination asks MuJoCo to allocate.
        let ptr =
            unsafe { ffi::mj_copyData(std::ptr::null_mut(), model.as_ptr(), self.ptr.as_ptr()) };
        Data {
            ptr: NonNull::new(ptr).expect("mj_copyData: out of memory"),
            ..*self
        }
    }

    /// Copies `src` into `self` without allocating.
    pub fn copy_from(&mut self, model: &Model, src: &Data) {
        self.check(model);
        src.check(model);
        // SAFETY: all three share one layout (checked); self and src are distinct objects.
        unsafe {
            ffi::mj_copyData(self.ptr.as_ptr(), model.as_ptr(), src.ptr.as_ptr());
        }
    }

    #[inline]
    pub(crate) fn check(&self, model: &Model) {
        assert!(
            self.layout == model.layout(),
            "mujoco-sys: Data used with a model of another layout ({:?} vs {:?})",
            self.layout,
            model.layout()
        );
    }

    /// The raw pointer, for FFI calls that write the data (`&mut self` makes it unique).
    pub(crate) fn as_mut_ptr(&mut self) -> *mut ffi::mjData {
        self.ptr.as_ptr()
    }

    /// The raw `mjData`, for scalar fields (`time`, `ncon`, warnings).
    pub fn raw(&self) -> &ffi::mjData {
        // SAFETY: ptr is valid for the lifetime of self.
        unsafe { self.ptr.as_ref() }
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }
    /// Sets the simulation time.
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: valid pointer, unique by &mut self.
        unsafe { self.ptr.as_mut().time = t }
    }

    /// Contacts found by the last collision pass.
    pub fn contacts(&self) -> &[Contact] {
        let d = self.raw();
        let n = d.ncon.max(0) as usize;
        if n == 0 {
            return &[];
        }
        // SAFETY: `contact` holds `ncon` initialised entries after mj_collision; the borrow
        // of self keeps them unchanged.
        unsafe { std::slice::from_raw_parts(d.contact, n) }
    }

    /// Contact wrench of contact `i` in its contact frame: (normal, tangent1, tangent2,
    /// torques).
    pub fn contact_force(&self, model: &Model, i: usize) -> [f64; 6] {
        self.check(model);
        assert!(i < self.contacts().len(), "contact index out of range");
        let mut out = [0.0; 6];
        // SAFETY: layouts match, i < ncon, out has 6 slots.
        unsafe {
            ffi::mj_contactForce(
                model.as_ptr(),
                self.ptr.as_ptr(),
                i as i32,
                out.as_mut_ptr(),
            )
        };
        out
    }

    /// Number of solver warnings of each kind raised so far (instability, bad qacc, ...).
    pub fn warning_count(&self) -> i32 {
        self.raw().warning.iter().map(|w| w.number).sum()
    }

    /// `mj_resetData`: qpos0, zero velocity, time 0, clears applied forces and controls.
    pub fn reset(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: layouts match; both pointers valid.
        unsafe { ffi::mj_resetData(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Advances one timestep (`mj_step`).
    #[inline]
    pub fn step(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: layouts match; both pointers valid; `&mut self` gives exclusive access.
        unsafe { ffi::mj_step(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// First half of a step (everything up to the control-dependent part).
    pub fn step1(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_step1(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Second half of a step, after controls were set.
    pub fn step2(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_step2(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Forward dynamics without integration (`mj_forward`).
    pub fn forward(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_forward(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Inverse dynamics (`mj_inverse`): from qpos, qvel, qacc to `qfrc_inverse`.
    pub fn inverse(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_inverse(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Forward kinematics only (`mj_kinematics`): body, geom and site poses.
    pub fn kinematics(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_kinematics(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Kinematics plus com positions (`mj_kinematics` + `mj_comPos`), what Jacobians need.
    pub fn kinematics_com(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe {
            ffi::mj_kinematics(model.as_ptr(), self.ptr.as_ptr());
            ffi::mj_comPos(model.as_ptr(), self.ptr.as_ptr());
        }
    }

    /// Com-based velocities (`mj_comVel`); needs `kinematics_com` first.
    pub fn com_vel(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: as in `step`.
        unsafe { ffi::mj_comVel(model.as_ptr(), self.ptr.as_ptr()) }
    }

    /// Recursive Newton-Euler (`mj_rne`): `out = M qacc + c(q, v)` if `with_acc`, else the
    /// bias `c(q, v)`. Needs kinematics, comPos and comVel first.
    pub fn rne(&mut self, model: &Model, with_acc: bool, out: &mut [f64]) {
        self.check(model);
        assert_eq!(out.len(), self.nv, "rne: out must have nv entries");
        // SAFETY: layouts match; out has nv doubles.
        unsafe {
            ffi::mj_rne(
                model.as_ptr(),
                self.ptr.as_ptr(),
                with_acc as i32,
                out.as_mut_ptr(),
            )
        }
    }

    /// Dense joint-space inertia M (nv x nv, row-major), including armature. Needs the
    /// inertia of the last forward pass (`forward`, `step` or `inverse`).
    pub fn full_m(&self, model: &Model, out: &mut [f64]) {
        self.check(model);
        assert_eq!(out.len(), self.nv * self.nv, "full_m: out must be nv*nv");
        // SAFETY: layouts match; out has nv*nv doubles; qM is read only.
        unsafe { ffi::mj_fullM(model.as_ptr(), self.ptr.as_ptr(), out.as_mut_ptr()) }
    }

    /// `res = M vec` with the sparse inertia.
    pub fn mul_m(&self, model: &Model, vec: &[f64], res: &mut [f64]) {
        self.check(model);
        assert!(
            vec.len() == self.nv && res.len() == self.nv,
            "mul_m: sizes must be nv"
        );
        // SAFETY: layouts match; both slices have nv doubles; MuJoCo only reads d.
        unsafe {
            ffi::mj_mulM(
                model.as_ptr(),
                self.ptr.as_ptr(),
                res.as_mut_ptr(),
                vec.as_ptr(),
            )
        }
    }

    /// Translational (3 x nv) and rotational (3 x nv) Jacobians of a world point attached to
    /// `body`. Needs `kinematics_com`.
    pub fn jac(
        &self,
        model: &Model,
        point: [f64; 3],
        body: usize,
        jacp: Option<&mut [f64]>,
        jacr: Option<&mut [f64]>,
    ) {
        self.check(model);
        assert!(body < self.nbody, "jac: body id out of range");
        let p = self.jac_out(jacp);
        let r = self.jac_out(jacr);
        // SAFETY: layouts match; outputs are NULL or 3*nv doubles; body in range.
        unsafe {
            ffi::mj_jac(
                model.as_ptr(),
                self.ptr.as_ptr(),
                p,
                r,
                point.as_ptr(),
                body as i32,
            )
        }
    }

    /// Jacobians of the frame origin of `body`. Needs `kinematics_com`.
    pub fn jac_body(
        &self,
        model: &Model,
        body: usize,
        jacp: Option<&mut [f64]>,
        jacr: Option<&mut [f64]>,
    ) {
        self.check(model);
        assert!(body < self.nbody, "jac_body: body id out of range");
        let p = self.jac_out(jacp);
        let r = self.jac_out(jacr);
        // SAFETY: as in `jac`.
        unsafe { ffi::mj_jacBody(model.as_ptr(), self.ptr.as_ptr(), p, r, body as i32) }
    }

    /// Jacobians of site `site`. Needs `kinematics_com`.
    pub fn jac_site(
        &self,
        model: &Model,
        site: usize,
        jacp: Option<&mut [f64]>,
        jacr: Option<&mut [f64]>,
    ) {
        self.check(model);
        assert!(site < self.nsite, "jac_site: site id out of range");
        let p = self.jac_out(jacp);
        let r = self.jac_out(jacr);
        // SAFETY: as in `jac`.
        unsafe { ffi::mj_jacSite(model.as_ptr(), self.ptr.as_ptr(), p, r, site as i32) }
    }

    fn jac_out(&self, out: Option<&mut [f64]>) -> *mut f64 {
        match out {
            Some(s) => {
                assert_eq!(s.len(), 3 * self.nv, "Jacobian output must be 3*nv");
                s.as_mut_ptr()
            }
            None => std::ptr::null_mut(),
        }
    }

    /// Finite-difference derivatives of inverse dynamics at the current (qpos, qvel, qacc):
    /// `DfDq`, `DfDv`, `DfDa` (each nv x nv, MuJoCo's transposed layout: entry (i, j) is
    /// d f_j / d x_i). With `actuation`, `qfrc_actuator` is subtracted from the force.
    #[allow(clippy::too_many_arguments)]
    pub fn inverse_fd(
        &mut self,
        model: &Model,
        eps: f64,
        actuation: bool,
        dfdq: Option<&mut [f64]>,
        dfdv: Option<&mut [f64]>,
        dfda: Option<&mut [f64]>,
    ) {
        self.check(model);
        let nv2 = self.nv * self.nv;
        let ptr = |o: Option<&mut [f64]>| match o {
            Some(s) => {
                assert_eq!(s.len(), nv2, "inverse_fd outputs must be nv*nv");
                s.as_mut_ptr()
            }
            None => std::ptr::null_mut(),
        };
        let (q, v, a) = (ptr(dfdq), ptr(dfdv), ptr(dfda));
        // SAFETY: layouts match; each output is NULL or nv*nv doubles; sensor and mass
        // outputs are NULL (allowed by the API).
        unsafe {
            ffi::mjd_inverseFD(
                model.as_ptr(),
                self.ptr.as_ptr(),
                eps,
                actuation,
                q,
                v,
                a,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            )
        }
    }

    /// Finite-difference linearization of one step: `A` ((2nv+na)^2) and `B` ((2nv+na) x nu),
    /// row-major, control-theory layout.
    pub fn transition_fd(
        &mut self,
        model: &Model,
        eps: f64,
        centered: bool,
        a: &mut [f64],
        b: &mut [f64],
    ) {
        self.check(model);
        let nx = 2 * self.nv + model.raw().na as usize;
        assert_eq!(a.len(), nx * nx, "transition_fd: A must be nx*nx");
        assert_eq!(b.len(), nx * self.nu, "transition_fd: B must be nx*nu");
        // SAFETY: layouts match; A and B sized as the API requires; C, D NULL.
        unsafe {
            ffi::mjd_transitionFD(
                model.as_ptr(),
                self.ptr.as_ptr(),
                eps,
                centered,
                a.as_mut_ptr(),
                b.as_mut_ptr(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            )
        }
    }

    /// Casts `dirs.len() / 3` rays from `origin` (unit directions, world frame). Fills
    /// `dist` (-1 where nothing is hit within `cutoff`) and `geom` (hit geom id or -1).
    /// `groups`: which geom groups (0..6) can be hit; `include_static`: whether world geoms
    /// count; `exclude_body`: a body whose geoms are skipped (-1 for none). Needs
    /// `kinematics` first.
    #[allow(clippy::too_many_arguments)]
    pub fn multi_ray(
        &mut self,
        model: &Model,
        origin: [f64; 3],
        dirs: &[f64],
        groups: Option<[u8; 6]>,
        include_static: bool,
        exclude_body: i32,
        geom: &mut [i32],
        dist: &mut [f64],
        cutoff: f64,
    ) {
        self.check(model);
        let n = dirs.len() / 3;
        assert!(
            dirs.len() == 3 * n && geom.len() == n && dist.len() == n,
            "multi_ray sizes"
        );
        let g = groups.as_ref().map_or(std::ptr::null(), |g| g.as_ptr());
        // SAFETY: layouts match; dirs has 3n doubles, geom and dist n entries each; normals
        // are not requested (NULL).
        unsafe {
            ffi::mj_multiRay(
                model.as_ptr(),
                self.ptr.as_ptr(),
                origin.as_ptr(),
                dirs.as_ptr(),
                g,
                include_static,
                exclude_body,
                geom.as_mut_ptr(),
                dist.as_mut_ptr(),
                std::ptr::null_mut(),
                n as i32,
                cutoff,
            )
        }
    }

    /// Smallest signed distance between two geoms (negative: penetration), searched up to
    /// `distmax` (returns `distmax` when farther). Needs `kinematics` first.
    pub fn geom_distance(
        &mut self,
        model: &Model,
        geom1: usize,
        geom2: usize,
        distmax: f64,
    ) -> f64 {
        self.check(model);
        assert!(
            geom1 < self.ngeom && geom2 < self.ngeom,
            "geom_distance: geom id out of range"
        );
        // SAFETY: layouts match; ids in range; fromto is NULL (allowed).
        unsafe {
            ffi::mj_geomDistance(
                model.as_ptr(),
                self.ptr.as_ptr(),
                geom1 as i32,
                geom2 as i32,
                distmax,
                std::ptr::null_mut(),
            )
        }
    }

    /// Length of the state vector for `sig`.
    pub fn state_size(model: &Model, sig: StateSig) -> usize {
        // SAFETY: valid model.
        unsafe { ffi::mj_stateSize(model.as_ptr(), sig.0 as i32) as usize }
    }

    /// Writes the state selected by `sig` into `out` (length `state_size`).
    pub fn get_state(&self, model: &Model, sig: StateSig, out: &mut [f64]) {
        self.check(model);
        assert_eq!(
            out.len(),
            Self::state_size(model, sig),
            "get_state: wrong length"
        );
        // SAFETY: layouts match; out has exactly state_size doubles.
        unsafe {
            ffi::mj_getState(
                model.as_ptr(),
                self.ptr.as_ptr(),
                out.as_mut_ptr(),
                sig.0 as i32,
            )
        }
    }

    /// Restores the state selected by `sig` from `state` (length `state_size`).
    pub fn set_state(&mut self, model: &Model, sig: StateSig, state: &[f64]) {
        self.check(model);
        assert_eq!(
            state.len(),
            Self::state_size(model, sig),
            "set_state: wrong length"
        );
        // SAFETY: layouts match; state has exactly state_size doubles.
        unsafe {
            ffi::mj_setState(
                model.as_ptr(),
                self.ptr.as_ptr(),
                state.as_ptr(),
                sig.0 as i32,
            )
        }
    }
}

/// `qpos = qpos ⊕ qvel * dt` on the configuration manifold (quaternions stay unit).
pub fn integrate_pos(model: &Model, qpos: &mut [f64], qvel: &[f64], dt: f64) {
    assert!(
        qpos.len() == model.nq() && qvel.len() == model.nv(),
        "integrate_pos sizes"
    );
    // SAFETY: qpos has nq and qvel nv doubles (checked).
    unsafe { ffi::mj_integratePos(model.as_ptr(), qpos.as_mut_ptr(), qvel.as_ptr(), dt) }
}

/// `qvel = (qpos2 ⊖ qpos1) / dt`, the tangent that `integrate_pos` inverts.
pub fn differentiate_pos(model: &Model, qvel: &mut [f64], dt: f64, qpos1: &[f64], qpos2: &[f64]) {
    assert!(
        qvel.len() == model.nv() && qpos1.len() == model.nq() && qpos2.len() == model.nq(),
        "differentiate_pos sizes"
    );
    // SAFETY: sizes checked.
    unsafe {
        ffi::mj_differentiatePos(
            model.as_ptr(),
            qvel.as_mut_ptr(),
            dt,
            qpos1.as_ptr(),
            qpos2.as_ptr(),
        )
    }
}
