//! What an op's forward pass keeps for its backward pass (the batch's statistics, a chain's
//! intermediate outputs, the attention's normalised values): set once by the forward pass and read by
//! the backward, shared by the op's clones (candle clones an op into the graph). An op whose forward
//! pass runs twice, or whose backward runs before its forward, gets an error naming it, never stale
//! values.

use candle_core::{bail, Result};
use std::sync::{Arc, OnceLock};

/// A value the forward pass of an op leaves for its backward pass.
#[derive(Debug)]
pub struct ForwardState<T> {
    op: &'static str,
    cell: Arc<OnceLock<T>>,
}

impl<T> Clone for ForwardState<T> {
    fn clone(&self) -> Self {
        ForwardState {
            op: self.op,
            cell: Arc::clone(&self.cell),
        }
    }
}

impl<T> ForwardState<T> {
    /// An empty state of the op `op` (a name for messages: "batch norm", "layer chain").
    pub fn new(op: &'static str) -> Self {
        ForwardState {
            op,
            cell: Arc::new(OnceLock::new()),
        }
    }

    /// Keeps the forward pass's `value`; a second forward pass of the same op is an error.
    pub fn keep(&self, value: T) -> Result<()> {
        if self.cell.set(value).is_err() {
            bail!("a {} op ran its forward pass twice", self.op);
        }
        Ok(())
    }

    /// What the forward pass kept; an error before it ran.
    pub fn kept(&self) -> Result<&T> {
        match self.cell.get() {
            Some(value) => Ok(value),
            None => bail!("{} backward before its forward pass", self.op),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_kept_once_and_read_only_after() {
        let state = ForwardState::new("test");
        let e = state.kept().unwrap_err().to_string();
        assert!(e.contains("test backward before its forward pass"), "{e}");
        let shared = state.clone();
        state.keep(7).unwrap();
        assert_eq!(*shared.kept().unwrap(), 7);
        let e = shared.keep(8).unwrap_err().to_string();
        assert!(e.contains("a test op ran its forward pass twice"), "{e}");
        assert_eq!(*state.kept().unwrap(), 7);
    }
}
