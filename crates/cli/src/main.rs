//! The `fuzzyvision` command-line tool: thin glue over the method library and
//! the simulated world. No algorithm lives here.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Robot vision with fuzzy techniques: recognise construction-kit parts with
/// fuzzy invariant indexing and fine-position a gripper without calibration.
#[derive(Parser)]
#[command(name = "fuzzyvision", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a simulated scene-camera image and its ground truth.
    Render(cmd::render::RenderArgs),
    /// Render a simulated eye-in-hand camera image at a gripper offset.
    RenderHand(cmd::render::RenderHandArgs),
    /// Render single-part views (for learning), each with its ground truth.
    Views(cmd::render::ViewsArgs),
    /// Extract edges, lines and ellipses from an image.
    Features(cmd::features::FeaturesArgs),
    /// Learn one part from views and add it to a model base.
    Learn(cmd::recognize::LearnArgs),
    /// Learn every catalogue part from simulated views.
    LearnCatalogue(cmd::recognize::LearnCatalogueArgs),
    /// Print the fuzzy rules of a model base.
    Rules(cmd::recognize::RulesArgs),
    /// Recognise known parts in images.
    Recognize(cmd::recognize::RecognizeArgs),
    /// Calibration-free fine-positioning of the gripper.
    Grasp(cmd::grasp::GraspArgs),
    /// The complete run: recognise, move, fine-position, grasp.
    Demo(cmd::demo::DemoArgs),
}

fn main() -> ExitCode {
    restore_default_sigpipe();
    match try_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("fuzzyvision: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn try_main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Render(args) => cmd::render::render(args),
        Command::RenderHand(args) => cmd::render::render_hand(args),
        Command::Views(args) => cmd::render::views(args),
        Command::Features(args) => cmd::features::run(args),
        Command::Learn(args) => cmd::recognize::learn(args),
        Command::LearnCatalogue(args) => cmd::recognize::learn_catalogue(args),
        Command::Rules(args) => cmd::recognize::rules(args),
        Command::Recognize(args) => cmd::recognize::recognize(args),
        Command::Grasp(args) => cmd::grasp::run(args),
        Command::Demo(args) => cmd::demo::run(args),
    }
}

/// Lets `fuzzyvision ... | head` end quietly when the reader closes the pipe,
/// as Unix tools do, instead of panicking inside `println!`.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists;
    // SIG_DFL is a valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
