//! `demo`: the complete run — scene camera, recognition, coarse move, fine-positioning, grasp.
//!
//! Until the full demo exists it renders the default scene (scene1) into
//! `fuzzyvision-report/scene.png` and says where the picture is.

use std::path::PathBuf;

use clap::Args;
use fuzzyvision_sim::{render_scene, Scene};

/// Arguments of `fuzzyvision demo`.
#[derive(Args)]
pub struct DemoArgs {
    /// Report directory.
    #[arg(long, default_value = "fuzzyvision-report")]
    pub out: PathBuf,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `demo`.
pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.out.display()))?;
    let scene = Scene::preset("scene1", args.seed)?;
    let out = render_scene(&scene)?;
    let path = args.out.join("scene.png");
    super::render::write_png(&path, &out.image)?;
    println!(
        "rendered the default scene (scene1: {} parts) — the picture is at {}",
        out.truth.instances.len(),
        path.display()
    );
    Ok(())
}
