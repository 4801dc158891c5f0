//! `render`, `render-hand`, `views`: images from the simulated world.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `fuzzyvision render`.
#[derive(Args)]
pub struct RenderArgs {
    /// Scene preset: scene1, scene2, scene3.
    #[arg(long, default_value = "scene1")]
    pub preset: String,
    /// Random seed (deterministic output per seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "scene.png")]
    pub out: PathBuf,
    /// Ground-truth JSON output.
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

/// Arguments of `fuzzyvision render-hand`.
#[derive(Args)]
pub struct RenderHandArgs {
    /// Target part.
    #[arg(long, default_value = "cube")]
    pub part: String,
    /// Gripper offset from the optimal grasp pose, x, mm.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub x_mm: f64,
    /// Gripper offset from the optimal grasp pose, y, mm.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub y_mm: f64,
    /// Gripper rotation offset, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub angle_deg: f64,
    /// Light level: optimal, worse, poor.
    #[arg(long, default_value = "optimal")]
    pub light: String,
    /// Output PNG.
    #[arg(long, default_value = "hand.png")]
    pub out: PathBuf,
}

/// Arguments of `fuzzyvision views`.
#[derive(Args)]
pub struct ViewsArgs {
    /// Part to render.
    #[arg(long)]
    pub part: String,
    /// Number of views.
    #[arg(long, default_value_t = 30)]
    pub count: usize,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `render`.
pub fn render(_args: RenderArgs) -> anyhow::Result<()> {
    anyhow::bail!("`render` is not built yet")
}

/// Runs `render-hand`.
pub fn render_hand(_args: RenderHandArgs) -> anyhow::Result<()> {
    anyhow::bail!("`render-hand` is not built yet")
}

/// Runs `views`.
pub fn views(_args: ViewsArgs) -> anyhow::Result<()> {
    anyhow::bail!("`views` is not built yet")
}
