//! `grasp plan|train|predict|simulate|rules`: calibration-free fine-positioning.

use clap::{Args, Subcommand};

/// Arguments of `fuzzyvision grasp`.
#[derive(Args)]
pub struct GraspArgs {
    #[command(subcommand)]
    command: GraspCommand,
}

#[derive(Subcommand)]
enum GraspCommand {
    /// Print the training poses for a part's symmetry.
    Plan,
}

/// Runs `grasp`.
pub fn run(args: GraspArgs) -> anyhow::Result<()> {
    match args.command {
        GraspCommand::Plan => anyhow::bail!("`grasp plan` is not built yet"),
    }
}
