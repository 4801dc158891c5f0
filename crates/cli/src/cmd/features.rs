//! `features`: edges, lines and ellipses of one image.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `fuzzyvision features`.
#[derive(Args)]
pub struct FeaturesArgs {
    /// Input image (PNG or JPEG).
    pub image: PathBuf,
    /// Write the edges and fitted features drawn over the image here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Print the features as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `features`.
pub fn run(_args: FeaturesArgs) -> anyhow::Result<()> {
    anyhow::bail!("`features` is not built yet")
}
