//! The commands: each parses nothing (clap did, [`args`]), calls the library and prints what
//! it returns. Progress bars go to stderr when it is a terminal; results go to stdout.

pub mod args;
mod bench;
mod misc;
mod render;
mod replay;

use std::io::IsTerminal;

use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

use args::{Cli, Command};

/// Parses the command line and runs the command.
pub fn run() -> Result<()> {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting up threads")?;
    }
    match cli.command {
        Command::Synth(a) => misc::synth(&a),
        Command::RenderScene(a) => render::render_scene(&a),
        Command::ExportScene(a) => misc::export_scene(&a),
        Command::Export(a) => misc::export(&a),
        Command::Render(a) => render::render(&a),
        Command::Replay(a) => replay::replay(&a, cli.threads),
        Command::Batch(a) => replay::batch(&a, cli.threads),
        Command::Inspect(a) => misc::inspect(&a),
        Command::Ldr(a) => misc::ldr(&a),
        Command::Resample(a) => misc::resample(&a),
        Command::Live(a) => replay::live(&a, cli.threads),
        Command::Bench(b) => bench::bench(b, cli.threads),
        Command::Send(a) => misc::send(&a),
        Command::Eval(a) => render::eval(&a),
        Command::Evaluate(a) => render::evaluate(&a, cli.threads),
    }
}

/// A progress bar of `len` steps on stderr when it is a terminal (hidden otherwise).
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}
