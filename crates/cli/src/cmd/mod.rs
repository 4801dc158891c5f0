//! One module per family of subcommands.

pub mod demo;
pub mod features;
pub mod grasp;
pub mod recognize;
pub mod render;
