//! Command-line interface: the subcommands and their dispatch.

mod bench;
mod console;
mod doctor;

use std::path::PathBuf;

/// AutoCBCT operator console and tools.
#[derive(Debug, clap::Parser)]
#[command(name = "autocbct", version, about, long_about = None)]
pub struct Cli {
    /// Open the console showing this PLY point cloud (room frame, metres).
    #[arg(long, value_name = "FILE", global = true)]
    cloud: Option<PathBuf>,

    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Open the operator console (the default).
    Console,
    /// Report ONNX Runtime, the GPU adapters, and the shipped models and assets.
    Doctor,
    /// Time the hot paths (use a release build).
    Bench {
        /// Only benchmarks whose names contain this.
        #[arg(default_value = "")]
        filter: String,
    },
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        None | Some(Command::Console) => console::run(cli.cloud),
        Some(Command::Doctor) => doctor::run(),
        Some(Command::Bench { filter }) => bench::run(&filter),
    }
}
