//! The `autocbct` binary: the operator console (no subcommand) and the command-line tools.
//!
//! Errors meet `anyhow` here, at the edge: each one is printed with its causes and the process
//! exits non-zero.

mod cli;

use clap::Parser as _;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    env_logger::Builder::from_env(
        env_logger::Env::default().default_filter_or("warn,autocbct=info"),
    )
    .format_timestamp(None)
    .init();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The causes, each once: many errors already name their cause in their own message.
            let mut message = e.to_string();
            for cause in e.chain().skip(1) {
                let cause = cause.to_string();
                if !message.contains(&cause) {
                    message = format!("{message}: {cause}");
                }
            }
            eprintln!("error: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}
