//! `cfra`: planar robotic grasp detection research toolkit.
//!
//! Reads the Cornell, Jacquard and multi-object grasp datasets, scores predictions with the rectangle
//! metric under the reference protocol (`compat`) or the corrected one (`strict`), and decodes network
//! output maps into grasps. The conventions are those of docs/protocol.md; each module's
//! documentation says which reference behaviour it reproduces and where it departs from it.
//!
//! The library never prints: long work reports through `progress::Progress` (training through
//! `train::Observer`), results come back as values, and the command line (`src/cli/`) shows them.
//!
//! The modules stand on floors, each using only those below it (docs/architecture.md draws them and
//! says where a new network, dataset format or protocol goes; `tests/layers.rs` enforces them): the
//! basics (`error`, `files`, `limits`, `grasp`, `input`, ...), `metric` and `decode`, the networks
//! (`model`) and `npz`, `dataset`, `protocol`, `loader`, `eval`, `pipeline`, `predictor`, `train`,
//! `visualize`, and `bench` and `reproduce` at the top.
//!
//! # Words
//!
//! One word a concept, in names and documentation alike:
//! - *settings*: any bundle of choices that decides what a piece of work does: a user's (flags, TOML)
//!   or a protocol's or an architecture's. `TrainSettings` (a training's trajectory, one shape for flags,
//!   TOML and sidecar), `RunSettings` (one training run: those, plus its data, fold and folder),
//!   `CfraSettings` (CFRA's widths and layout), `GrConvNetSettings`, `NetworkSettings` (which network
//!   to build: what a sidecar records), `ArchSettings` (what an architecture's authors fixed: loss,
//!   width target, window), `MetricSettings`, `DecodeSettings`, `EvalSettings`, `ViewSettings` (how a
//!   sample is viewed), `CacheSettings`, `SplitSettings`, `SynthSettings`, `ReproSettings` (a
//!   reproduction's TOML) and its `DatasetSettings`, `SyntheticSettings`, `AblationSettings`.
//! - *preset*: a named `CfraSettings` (`paper`, `tiny`).
//! - *protocol*: `compat` (what the reference pipelines do) or `strict` (the corrected one).
//! - *network*: a built model (`GraspNet`); *architecture* (`Arch`): which kind; *variant*: CFRA's
//!   ablation (`full`, `no-cf`, `no-fr`, `no-ra`).
//! - *checkpoint*: weights, optimiser moments and sidecar of one moment of a run (`best`, `last`); *run*:
//!   a training's folder; *published weights*: a baseline's authors' file, loaded without a sidecar.
//! - *view*: the square window of a picture the network sees; *maps*: its four outputs (q, cos, sin,
//!   width); *truths*: the annotated positive rectangles as a protocol scores them.
//! - *stage*: the unit of work of a reproduction (`reproduce::Stage`: data, a split, a training, an
//!   evaluation, figures, the report), with an id, a kind and the stages it waits for; a *run* is what a
//!   training stage makes (`reproduce::Run`: one network trained on one fold, in its run folder).

#![deny(clippy::print_stdout, clippy::print_stderr)]
// The size limits of clippy.toml: no function over 100 lines (pedantic, so named here).
#![warn(clippy::too_many_lines)]

pub mod allocator;
pub mod bench;
pub mod camera;
pub mod clock;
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
pub mod lock;
pub mod metric;
pub mod model;
pub mod npz;
pub mod onnx;
pub mod output;
pub mod pipeline;
pub mod predictor;
pub mod progress;
pub mod protocol;
pub mod reproduce;
pub mod rng;
pub mod stats;
pub mod threads;
pub mod torch_file;
pub mod train;
pub mod visualize;

pub use error::{Error, Result};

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

/// What a program of its own (the binary, the examples) does first thing in `main`, before any thread
/// starts: mimalloc keeps what it frees ([`allocator::keep_freed_memory`]), the process takes 4 KiB
/// pages ([`allocator::small_pages`]) and candle's pool sleeps sooner ([`threads::quiet_candle_pool`]).
/// Such a program also declares mimalloc its global allocator. A library loaded into someone else's
/// process (the Python module) calls only [`allocator::keep_freed_memory`]: the pages and the
/// environment are its host's.
pub fn prepare_own_process() {
    allocator::keep_freed_memory();
    allocator::small_pages();
    threads::quiet_candle_pool();
}
