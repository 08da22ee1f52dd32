//! `cfra reproduce` and `cfra ablate`: the paper's Tables I-III from one command, as a plan of stages
//! that one process runs in order, several processes run side by side (`--jobs`), or a cluster runs
//! as batch jobs (`--slurm`), all into one output folder. The rooms: [`config`] (the TOML a user writes,
//! read and checked against every limit), [`plan`] (the stages, their ids, kinds and order, from the
//! configuration alone), [`stages`] (a dataset prepared, its splits made, and one training with its two
//! evaluations as one [`Stage`]), [`work`] (the stages run in one folder: done or not, locks, records),
//! [`jobs`] and [`slurm`] (handing stages to processes and to Slurm), and the outputs: [`report`] (rows,
//! tables, `results.json`, `report.md`), [`figures`] and [`paper`] (the paper's own numbers).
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
//! interrupted (`work`); the numbers do not depend on how the stages were run (training is bit-identical
//! on any number of threads).

pub mod config;
pub mod figures;
pub mod jobs;
pub mod paper;
pub mod plan;
pub mod report;
pub mod slurm;
pub mod stages;
pub mod work;

pub use crate::clock::utc_time;
pub use crate::train::TrainSettings;
pub use config::{
    mode_name, AblationSettings, DatasetSettings, ReproSettings, SplitEntry, SyntheticSettings,
    QUICK,
};
pub use report::{ablation_rows, paper_dataset, DataInfo, DataKind, Row};
pub use stages::{Evaluated, Evaluation, Prepared, Runner, SplitFile, Stage};

pub use plan::{Kind, Plan, Step};
pub use work::{Ran, State, Workspace};

use crate::{Error, Result};
use std::path::PathBuf;

/// What a reproduction produced: the report's rows, notes and figures.
#[derive(Default)]
pub struct Outcome {
    pub rows: Vec<Row>,
    pub notes: Vec<String>,
    pub figures: Vec<(String, PathBuf)>,
}

/// How many stages a run ran and found done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    pub ran: usize,
    pub reused: usize,
}

/// Claims the workspace's output folder for `cfra reproduce`: absent, empty or an earlier
/// reproduction's (marked `.cfra-reproduce.json`), unless `overwrite`.
pub fn claim(ws: &Workspace) -> Result<()> {
    crate::output::claim(&ws.out, "reproduce", ws.overwrite).map(|_| ())
}

/// Runs every stage of the plan in order in this process (each one reused when done).
pub fn run(ws: &Workspace) -> Result<Tally> {
    claim(ws)?;
    let mut tally = Tally::default();
    for step in &ws.plan.steps {
        if crate::interrupt::requested() {
            return Err(Error::Interrupted(format!(
                "before the stage {}; every finished stage is kept",
                step.id
            )));
        }
        match ws.run_step(step)? {
            Ran::Ran => tally.ran += 1,
            Ran::Reused => tally.reused += 1,
        }
    }
    Ok(tally)
}

/// Runs the stage `id` alone (or finds it done).
pub fn run_stage(ws: &Workspace, id: &str) -> Result<Ran> {
    claim(ws)?;
    ws.run_step(ws.step(id)?)
}
