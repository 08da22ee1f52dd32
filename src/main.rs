//! The `cfra` binary: parses the command line and hands each subcommand to the library.

use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    use clap::Parser;
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
