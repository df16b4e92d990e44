//! `chase-retarget`: dynamic retargeting for chase.
//!
//! Planned contents (issue "Dynamic retargeting"): LAFAN-G1 clip loading (the clip folder
//! comes from a flag, `CHASE_LAFAN_DIR`, or `../shared/data/lafan1_g1`; clips and anything
//! derived from them are never committed), stride extraction by the mirrored-state
//! periodicity measure, hybrid multiple-shooting trajectory optimization (single support +
//! flight, mirrored impact map, friction cones) solved by SQP with clarabel subproblems,
//! gait-library continuation from 3.6 to 1.2 m/s, Bezier fitting, and the four reference
//! types of the paper's ablation.
//!
//! Nothing is implemented yet; the joint map it will use (our 21 joints <-> the 29 CSV
//! columns) already lives in `chase_env::Robot::source_columns`.
#![warn(missing_docs)]
