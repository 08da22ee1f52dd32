//! `cfra reproduce` and `cfra ablate`: the paper's Tables I-III from one command, as a plan of stages
//! that one process runs in order, several processes run side by side (`--jobs`), or a cluster runs
//! as batch jobs (`--slurm`), all into one output folder. One word names the unit of work: the
//! *stage*. The rooms: [`config`] (the TOML a user writes, read and checked against every limit),
//! [`plan`] (the stages, their ids, kinds and order, from the configuration alone), [`runs`] (what
//! stages make: a dataset prepared, its split files, and [`Run`]s, one network trained on one fold and
//! evaluated under both protocols), [`store`] (what is done in the output folder and where it lies:
//! records, run folders, locks), the three ways of running stages over a store ([`local`]: this
//! process; [`jobs`]: N processes; [`slurm`]: batch scripts), [`describe`] (the plan as printed), and
//! the outputs: [`outcome`] (the report's rows read from the finished stages), [`report`] (tables,
//! `results.json`, `report.md`), [`figures`] and [`paper`] (the paper's own numbers).
//!
//! Each dataset's splits are made (image-wise, sequential, object-wise where object ids exist), the full
//! model is trained on each, then evaluated twice:
//! - `compat`: the `best` checkpoint, which (as the reference does) is the epoch with the best accuracy on
//!   the test set itself, with label-centred crops, raster IoU and the reference's decoding;
//! - `strict`: the `last` checkpoint (no epoch is chosen on the test set), centre crops, exact IoU and the
//!   corrected decoding.
//!
//! Both come from one training, so the two rows of a table differ only by the protocol. The baselines
//! train beside CFRA on every tabled split with the same data and budget; the ablation trains the four
//! variants with the same data, seeds and budget. Stages are reused when finished and resumed when
//! interrupted (`store`, `local`); the numbers do not depend on how the stages were run (training is bit-identical
//! on any number of threads).

pub mod config;
pub mod describe;
pub mod figures;
pub mod jobs;
pub mod local;
pub mod outcome;
pub mod paper;
pub mod plan;
pub mod report;
pub mod runs;
pub mod slurm;
pub mod store;

pub use crate::clock::utc_time;
pub use crate::train::TrainSettings;
pub use config::{
    mode_name, AblationSettings, DatasetSettings, ReproSettings, SplitEntry, SyntheticSettings,
    QUICK,
};
pub use local::Local;
pub use plan::{Kind, Plan, Stage};
pub use report::{ablation_rows, paper_dataset, Row};
pub use runs::{DataInfo, DataKind, Evaluated, Evaluation, Prepared, Run, SplitFile, Trainer};
pub use store::{State, Store};

use std::path::PathBuf;

/// What a reproduction produced: the report's rows, cross-dataset rows, notes and figures.
#[derive(Default)]
pub struct Outcome {
    pub rows: Vec<Row>,
    pub cross: Vec<CrossRow>,
    pub notes: Vec<String>,
    pub figures: Vec<(String, PathBuf)>,
}

/// CFRA trained on one dataset's split, evaluated on every sample of another (a `cross-` stage).
#[derive(Debug, Clone, serde::Serialize)]
pub struct CrossRow {
    pub trained_on: String,
    pub split: String,
    pub evaluated_on: String,
    pub images: usize,
    /// The `best` checkpoint under grconvnet and the `last` under strict.
    pub grconvnet: f64,
    pub strict: f64,
    /// The run folder (relative to the output folder).
    pub run: String,
}

/// How many stages a run ran and found done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    pub ran: usize,
    pub reused: usize,
}

/// What running a stage did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ran {
    /// It was done already (by an earlier run, or by the process this one waited for).
    Reused,
    Ran,
}
