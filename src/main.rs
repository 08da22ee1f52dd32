//! The `cfra` binary: parses the command line and hands each subcommand to the library.

use std::process::ExitCode;

mod cli;

/// mimalloc keeps freed large blocks for reuse; glibc's malloc returns every block above its mmap
/// threshold (at most 32 MiB) to the system, and the network's activations and im2col buffers are that
/// large, so each training step paid page faults and TLB shootdowns for memory it had just freed.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` in mimalloc's option enum (the same index in its v2 and v3 headers; the sys
/// crate names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Even mimalloc hands freed memory back to the system 10 ms after it is freed (its purge delay), and a
/// training step frees and re-allocates the same large buffers at a slower pace than that: each step
/// faulted the pages back in and the kernel zeroed them (a fifth of a `cfra bench` profile, 60,000
/// faults where 1,300 remain without purging). The process keeps its high-water mark instead.
fn keep_freed_memory() {
    // SAFETY: mi_option_set only stores an integer in mimalloc's option table.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

fn main() -> ExitCode {
    use clap::Parser;
    keep_freed_memory();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
