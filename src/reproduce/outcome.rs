//! The report's rows, figures and notes, read from a store's finished stages (`Outcome`): what the
//! `report` stage writes and `cfra reproduce` prints. Evaluations are read back from their files
//! (an `eval` stage made them); a run whose evaluation is missing is evaluated here.

use super::config::mode_name;
use super::paper;
use super::plan::{Rows, Spec};
use super::report::{ablation_rows, rows_of, Row, RowContext};
use super::runs::{Evaluated, Trainer};
use super::store::Store;
use super::{CrossRow, Outcome};
use crate::model::Arch;
use crate::Result;
use std::path::{Path, PathBuf};

/// A store's finished stages, read into the report's outcome.
pub struct Reader<'a> {
    pub store: &'a Store<'a>,
    pub trainer: Trainer<'a>,
}

impl Reader<'_> {
    /// A `train` or `ablate` stage's two evaluations, once done (none where its split cannot be made).
    fn evaluated(&self, id: &str) -> Result<Option<Evaluated>> {
        let t = self.store.plan.train_spec(id).expect("a stage that trains");
        self.store.with_run(t, |r| self.trainer.evaluate_both(r))
    }

    /// The rows, figures and notes of the report, from the finished stages.
    pub fn outcome(&self) -> Result<Outcome> {
        let stage = self.store.stage("report")?;
        let Spec::Report {
            rows,
            figures,
            splits,
        } = &stage.spec
        else {
            unreachable!("the report stage")
        };
        let mut outcome = Outcome::default();
        for group in rows {
            match group {
                Rows::Cross { .. } => outcome.cross.extend(self.cross(group)?),
                _ => outcome.rows.extend(self.rows(group)?),
            }
        }
        for row in &mut outcome.rows {
            if let Ok(rel) = Path::new(&row.run).strip_prefix(&self.store.out) {
                row.run = rel.display().to_string();
            }
        }
        for id in figures {
            let drawn: Vec<(String, PathBuf)> =
                serde_json::from_value(self.store.record(id).map(|r| r.found).unwrap_or_default())
                    .unwrap_or_default();
            outcome
                .figures
                .extend(drawn.into_iter().map(|(c, p)| (c, self.store.out.join(p))));
        }
        for id in splits {
            if let Some(note) = self
                .store
                .record(id)
                .and_then(|r| r.found["note"].as_str().map(String::from))
            {
                outcome.notes.push(note);
            }
        }
        Ok(outcome)
    }

    /// The cross-dataset rows of a `[[cross]]` entry whose run and evaluations exist.
    fn cross(&self, group: &Rows) -> Result<Vec<CrossRow>> {
        let Rows::Cross {
            dataset,
            mode,
            train,
            on,
        } = group
        else {
            unreachable!("a cross group")
        };
        let t = self
            .store
            .plan
            .train_spec(train)
            .expect("a stage that trains");
        let mut rows = Vec::new();
        for (target, _) in on {
            let prepared = self.store.prepared(target)?;
            let done = self.store.with_run(t, |r| {
                let e = self.trainer.evaluate_on(r, &prepared)?;
                let folder = r.folder(&self.trainer.runs)?;
                Ok((e, folder))
            })?;
            if let Some((e, folder)) = done {
                let run = folder.strip_prefix(&self.store.out).unwrap_or(&folder);
                rows.push(CrossRow {
                    trained_on: dataset.to_string(),
                    split: mode_name(*mode).to_string(),
                    evaluated_on: target.to_string(),
                    images: e.compat.summary.images,
                    grconvnet: e.compat.summary.accuracy,
                    strict: e.strict.summary.accuracy,
                    run: run.display().to_string(),
                });
            }
        }
        Ok(rows)
    }

    fn rows(&self, group: &Rows) -> Result<Vec<Row>> {
        let mut rows = Vec::new();
        match group {
            Rows::Tabled {
                dataset,
                mode,
                networks,
            } => {
                let prepared = self.store.prepared(dataset)?;
                let split = mode_name(*mode);
                for (arch, id) in networks {
                    let Some(e) = self.evaluated(id)? else {
                        continue;
                    };
                    let cfra = *arch == Arch::Cfra;
                    let cx = RowContext {
                        table: if *dataset == "jacquard" { "II" } else { "I" },
                        dataset,
                        split,
                        network: *arch,
                        variant: "full",
                        data: &prepared.data,
                        paper_accuracy: if cfra {
                            paper::accuracy(dataset, split)
                        } else {
                            paper::baseline_accuracy(*arch, dataset, split)
                        },
                        paper_ms: cfra.then_some(paper::FULL_MS),
                    };
                    rows.extend(rows_of(&cx, &e));
                }
            }
            Rows::Cross { .. } => unreachable!("read by `cross`"),
            Rows::Ablation {
                dataset,
                mode,
                variants,
            } => {
                let prepared = self.store.prepared(dataset)?;
                let mut results = Vec::new();
                for (variant, id) in variants {
                    if let Some(e) = self.evaluated(id)? {
                        results.push((*variant, e));
                    }
                }
                if results.len() == variants.len() {
                    let split = mode_name(*mode);
                    rows.extend(ablation_rows(dataset, split, &prepared.data, &results));
                }
            }
        }
        Ok(rows)
    }
}
