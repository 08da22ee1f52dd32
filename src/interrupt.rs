//! Ctrl-C: a request to stop at the next safe point instead of dying mid-write.
//!
//! The binary installs it for the commands that train (`train`, `ablate`, `reproduce`); the others keep
//! the default action. [`install`] replaces the default SIGINT action by a handler that only sets a flag (nothing else is
//! safe inside a signal handler); long loops (training steps, reproduction stages) poll [`requested`]
//! and return [`crate::Error::Interrupted`], so no file is left half written and the newest checkpoint
//! is whole. A second Ctrl-C restores the default action and ends the process at once. Elsewhere than
//! on Unix nothing is installed and Ctrl-C keeps its default effect (every write is still atomic).

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Whether Ctrl-C was pressed since [`install`].
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// Installs the handler (the binary calls it once at start).
pub fn install() {
    #[cfg(unix)]
    unsafe {
        // SAFETY: the handler only touches an atomic and calls `signal`, both async-signal-safe.
        libc::signal(libc::SIGINT, on_sigint as *const () as libc::sighandler_t);
    }
}

#[cfg(unix)]
extern "C" fn on_sigint(_: libc::c_int) {
    REQUESTED.store(true, Ordering::SeqCst);
    unsafe {
        // SAFETY: `signal` is async-signal-safe; the next Ctrl-C gets the default action (exit).
        libc::signal(libc::SIGINT, libc::SIG_DFL);
    }
}
