//! A run's log: one [`EpochLog`] a line of `log.csv` (losses, the selecting accuracy and the test and
//! val folds' accuracies), and the epochs each way of selecting picks from it ([`selections`]: by the
//! test set, by the val fold, the last).

use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// One row of the training log.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub loss: f64,
    pub loss_q: f64,
    pub loss_cos: f64,
    pub loss_sin: f64,
    pub loss_width: f64,
    /// The accuracy on the set epochs are selected on (`val_set`).
    pub val_accuracy: f64,
    pub val_set: String,
    /// The test fold's accuracy (logs written before it was recorded: empty).
    #[serde(default)]
    pub test_accuracy: Option<f64>,
    /// The split's val fold's accuracy, where the split has one: never the test images.
    #[serde(default)]
    pub val_fold_accuracy: Option<f64>,
    pub seconds: f64,
}

/// One epoch a selection rule picks, and what it scores.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Selected {
    pub epoch: usize,
    /// The test fold's accuracy at that epoch (0 to 1).
    pub test_accuracy: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub val_fold_accuracy: Option<f64>,
}

/// The epochs three selection rules pick from one training's log: the best on the test fold (what the
/// reference scripts report), the best on the val fold (none without one), and the last.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize, PartialEq)]
pub struct Selections {
    pub test: Option<Selected>,
    pub val: Option<Selected>,
    pub last: Option<Selected>,
}

/// The selections of a log (the first epoch of a tie, as a checkpoint saved only on improvement).
/// Rows without a test accuracy (older logs) are left out.
pub fn selections(log: &[EpochLog]) -> Selections {
    let scored: Vec<(&EpochLog, f64)> = log
        .iter()
        .filter_map(|r| r.test_accuracy.map(|t| (r, t)))
        .collect();
    let pick = |&(r, t): &(&EpochLog, f64)| Selected {
        epoch: r.epoch,
        test_accuracy: t,
        val_fold_accuracy: r.val_fold_accuracy,
    };
    let best_by = |key: &dyn Fn(&EpochLog, f64) -> Option<f64>| {
        let mut best: Option<(f64, &(&EpochLog, f64))> = None;
        for row in &scored {
            if let Some(v) = key(row.0, row.1) {
                if best.is_none_or(|(b, _)| v > b) {
                    best = Some((v, row));
                }
            }
        }
        best.map(|(_, row)| pick(row))
    };
    Selections {
        test: best_by(&|_, t| Some(t)),
        val: best_by(&|r, _| r.val_fold_accuracy),
        last: scored.last().map(pick),
    }
}

pub(super) fn write_log(path: &Path, rows: &[EpochLog]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)
            .map_err(|e| Error::format(path, e.to_string()))?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::format(path, e.to_string()))?;
    crate::files::write_atomic(path, &bytes)
}

pub fn read_log(path: &Path) -> Result<Vec<EpochLog>> {
    let bytes = crate::files::read_file(path)?;
    csv::Reader::from_reader(bytes.as_slice())
        .deserialize()
        .enumerate()
        .map(|(i, r)| r.map_err(|e| Error::parse(path, i + 2, e.to_string())))
        .collect()
}
