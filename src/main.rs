//! The `cfra` binary: parses the command line and hands each subcommand to the library.

use std::process::ExitCode;

mod cli;

/// mimalloc keeps freed large blocks for reuse; glibc's malloc returns every block above its mmap
/// threshold (at most 32 MiB) to the system, and the network's activations and im2col buffers are that
/// large, so each training step paid page faults and TLB shootdowns for memory it had just freed.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
