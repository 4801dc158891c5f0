//! fuzzyvision — robot vision with fuzzy techniques.
//!
//! Two methods, one library:
//!
//! * **Fuzzy Invariant Indexing** (recognition of partially occluded
//!   quasi-planar parts): [`edges`] → [`features`] → configurations and
//!   [`invariants`] → fuzzy rules ([`fuzzy`]) → hypotheses and verification
//!   ([`recognition`]).
//! * **Calibration-free fine-positioning** of a gripper from an eye-in-hand
//!   camera: [`positioning`] preprocessing → [`eigenspace`] → B-spline fuzzy
//!   controllers ([`bspline`]) → motion corrections.
//!
//! The library never depends on the simulator: every entry point takes plain
//! image buffers, so images from files or a real camera work the same way.
#![deny(missing_docs)]

pub mod bspline;
pub mod edges;
pub mod eigenspace;
pub mod features;
pub mod fuzzy;
pub mod geometry;
pub mod invariants;
pub mod overlay;
pub mod positioning;
pub mod recognition;
pub mod robot;
pub mod timing;
