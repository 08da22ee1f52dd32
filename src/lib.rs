//! `cfra`: planar robotic grasp detection research toolkit.
//!
//! Reads the Cornell, Jacquard and multi-object grasp datasets, scores predictions with the rectangle
//! metric under the reference protocol (`compat`) or the corrected one (`strict`), and decodes network
//! output maps into grasps. The conventions are those of docs/protocol.md; each module's
//! documentation says which reference behaviour it reproduces and where it departs from it.
//!
//! The library never prints: long work reports through `progress::Progress` (training through
//! `train::Observer`), results come back as values, and the command line (`src/cli/`) shows them.

#![deny(clippy::print_stdout, clippy::print_stderr)]

pub mod allocator;
pub mod bench;
pub mod dataset;
pub mod decode;
pub mod error;
pub mod eval;
pub mod files;
pub mod grasp;
pub mod input;
pub mod interrupt;
pub mod limits;
pub mod loader;
pub mod metric;
pub mod model;
pub mod npz;
pub mod output;
pub mod pipeline;
pub mod predictor;
pub mod progress;
pub mod protocol;
pub mod reproduce;
pub mod rng;
pub mod stats;
pub mod torch_file;
pub mod train;
pub mod visualize;

pub use error::{Error, Result};
pub use protocol::Protocol;

/// The crate's version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The git commit the tool was built from (`abc123def456`, `-modified` appended when tracked files had
/// changes), or empty when it was not built from a git checkout.
pub const GIT_COMMIT: &str = env!("CFRA_GIT_COMMIT");

/// The version and, where known, the commit: `0.1.0 (abc123def456)`.
pub fn build_id() -> String {
    if GIT_COMMIT.is_empty() {
        VERSION.to_string()
    } else {
        format!("{VERSION} ({GIT_COMMIT})")
    }
}
