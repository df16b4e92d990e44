//! `chase-retarget`: dynamic retargeting for chase (paper section III).
//!
//! Built so far:
//! - [`clip`]: LAFAN-G1 CSV loading (errors name the file and line), the map to our 21
//!   joints, manifold finite-difference velocities with a justified filter; the clip folder
//!   comes from a flag, `CHASE_LAFAN_DIR`, or `../shared/data/lafan1_g1`. Clips and anything
//!   derived from them are never committed.
//! - [`stride`]: contact timing from foot height, and the search for the most periodic
//!   running step (single support + flight) by the mirrored-state measure.
//! - [`library`]: the gait library by continuation, and which human step each library
//!   starts from ([`library::pooled_step_near`], [`library::human_step_for`]).
//! - [`check`]: the library checker (periodicity, continuity, the constraints again).
//! - [`plots`]: the plots of an optimized library's work folder.
//!
//! To come (the retargeting issue): hybrid trajectory optimization with clarabel, the gait
//! library by continuation, Bezier outputs and the four reference types of the ablation.
#![warn(missing_docs)]
// Frame- and joint-indexed numeric code reads more clearly with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod check;
pub mod clip;
pub mod curvature;
pub mod error;
pub mod library;
pub mod plots;
pub mod reference;
pub mod replay;
pub mod sqp;
pub mod stride;
pub mod trajopt;
