//! The `cfra` binary: parses the command line and hands each subcommand to the library.

// The size limits of clippy.toml: no function over 100 lines (pedantic, so named here).
#![warn(clippy::too_many_lines)]

use std::process::ExitCode;

mod cli;

/// mimalloc, keeping what it frees, in small pages (see `cfra::allocator`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    cfra::prepare_own_process();
    // A closed pipe (`cfra ... | head`) ends the process quietly, as it ends other command-line tools,
    // instead of a panic in println!.
    // SAFETY: restores the default action of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // Usage errors exit with 2 (clap), other errors with 1, Ctrl-C with 130 (docs/reliability.md).
    let matches = cli::Cli::command().get_matches();
    let args = cli::Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match cli::run(args, &matches) {
        Ok(code) => code,
        Err(e) => {
            let interrupted = e.chain().any(|c| {
                matches!(
                    c.downcast_ref::<cfra::Error>(),
                    Some(cfra::Error::Interrupted(_))
                )
            });
            let args: Vec<String> = std::env::args().collect();
            eprintln!("error: {}", cli::flag_names(&format!("{e:#}"), &args));
            if interrupted {
                eprintln!("resume with: {}", cli::resume_command());
                return ExitCode::from(130);
            }
            ExitCode::FAILURE
        }
    }
}
