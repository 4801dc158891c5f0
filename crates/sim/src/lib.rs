//! The simulated world of fuzzyvision: a catalogue of wooden construction-kit
//! parts, a table, a scene camera and an eye-in-hand camera, light and noise.
//!
//! It produces images with exact ground truth for tests and benchmarks. The
//! method library (`fuzzyvision`) never depends on this crate.
#![deny(missing_docs)]
