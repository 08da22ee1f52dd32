//! `cfra`: planar robotic grasp detection research toolkit.
//!
//! Reads the Cornell, Jacquard and multi-object grasp datasets, scores predictions with the rectangle
//! metric under the reference protocol (`compat`) or the corrected one (`strict`), and decodes network
//! output maps into grasps. The conventions are those of docs/protocol.md; each module's
//! documentation says which reference behaviour it reproduces and where it departs from it.

pub mod allocator;
pub mod bench;
pub mod dataset;
pub mod decode;
pub mod error;
pub mod eval;
pub mod grasp;
pub mod metric;
pub mod model;
pub mod npz;
pub mod pipeline;
pub mod progress;
pub mod protocol;
pub mod reproduce;
pub mod torch_file;
pub mod train;
pub mod visualize;

pub use error::{Error, Result};
pub use protocol::Protocol;
