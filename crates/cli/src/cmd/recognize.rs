//! `learn`, `learn-catalogue`, `rules`, `recognize`: Fuzzy Invariant Indexing.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `fuzzyvision learn`.
#[derive(Args)]
pub struct LearnArgs {
    /// Model base file (created if missing; written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// Name of the part being learned.
    #[arg(long)]
    pub name: String,
    /// Views of the part alone.
    pub views: Vec<PathBuf>,
}

/// Arguments of `fuzzyvision learn-catalogue`.
#[derive(Args)]
pub struct LearnCatalogueArgs {
    /// Model base file (written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// Simulated views per part.
    #[arg(long, default_value_t = 30)]
    pub views: usize,
}

/// Arguments of `fuzzyvision rules`.
#[derive(Args)]
pub struct RulesArgs {
    /// Model base file.
    #[arg(long)]
    pub model: PathBuf,
}

/// Arguments of `fuzzyvision recognize`.
#[derive(Args)]
pub struct RecognizeArgs {
    /// Model base file.
    #[arg(long)]
    pub model: PathBuf,
    /// Crisp-interval indexing instead of fuzzy membership (baseline).
    #[arg(long)]
    pub crisp: bool,
    /// Do not use colour attributes.
    #[arg(long)]
    pub no_colour: bool,
    /// Write the figure panels (edges, features, result) per image here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Images to recognise.
    pub images: Vec<PathBuf>,
}

/// Runs `learn`.
pub fn learn(_args: LearnArgs) -> anyhow::Result<()> {
    anyhow::bail!("`learn` is not built yet")
}

/// Runs `learn-catalogue`.
pub fn learn_catalogue(_args: LearnCatalogueArgs) -> anyhow::Result<()> {
    anyhow::bail!("`learn-catalogue` is not built yet")
}

/// Runs `rules`.
pub fn rules(_args: RulesArgs) -> anyhow::Result<()> {
    anyhow::bail!("`rules` is not built yet")
}

/// Runs `recognize`.
pub fn recognize(_args: RecognizeArgs) -> anyhow::Result<()> {
    anyhow::bail!("`recognize` is not built yet")
}
