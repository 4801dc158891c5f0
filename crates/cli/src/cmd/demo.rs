//! `demo`: the complete run — scene camera, recognition, coarse move, fine-positioning, grasp.

use clap::Args;

/// Arguments of `fuzzyvision demo`.
#[derive(Args)]
pub struct DemoArgs {}

/// Runs `demo`.
pub fn run(_args: DemoArgs) -> anyhow::Result<()> {
    anyhow::bail!("`demo` is not built yet")
}
