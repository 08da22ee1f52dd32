//! What the plan says of each stage (`cfra reproduce --plan [--json]`): its command line, the files it
//! reads and writes, what it waits for and needs, its cost, and whether it is done. The JSON fields
//! are those of every earlier cfra.

use super::plan::{Kind, Spec, Stage, TrainSpec};
use super::store::Store;
use crate::dataset::split::SplitMode;
use crate::{train, Result};
use serde::Serialize;
use std::path::Path;

/// What the plan prints of each stage.
#[derive(Debug, Clone, Serialize)]
pub struct StageInfo {
    pub id: String,
    pub kind: Kind,
    /// The one command line that runs it alone.
    pub command: String,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub waits_for: Vec<String>,
    /// `cpu` or `gpu`.
    pub needs: &'static str,
    /// Optimiser steps (`train` and `ablate` stages), images (data, evaluations, figures), or none.
    pub cost: Option<Cost>,
    pub done: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Cost {
    pub amount: u64,
    /// `optimiser steps` or `images`.
    pub unit: &'static str,
    /// Whether the amount is estimated (from the configured sizes, before the split exists).
    pub estimated: bool,
}

impl Store<'_> {
    /// What the plan says of every stage, the stages that run a network on a GPU where `gpu`;
    /// `command(stage)` is the command line that runs it alone.
    pub fn describe(
        &self,
        gpu: bool,
        command: &dyn Fn(&Stage) -> String,
    ) -> Result<Vec<StageInfo>> {
        self.plan
            .stages
            .iter()
            .map(|stage| {
                let (inputs, outputs) = self.files(stage)?;
                Ok(StageInfo {
                    id: stage.id.clone(),
                    kind: stage.kind,
                    command: command(stage),
                    inputs,
                    outputs,
                    waits_for: stage.deps.clone(),
                    needs: if gpu && stage.kind.runs_a_network() {
                        "gpu"
                    } else {
                        "cpu"
                    },
                    cost: self.cost(stage)?,
                    done: self.is_done(stage)?,
                })
            })
            .collect()
    }

    /// A stage's inputs and outputs, relative to the output folder where inside it.
    fn files(&self, stage: &Stage) -> Result<(Vec<String>, Vec<String>)> {
        let show = |p: &Path| {
            p.strip_prefix(&self.out)
                .map_or_else(|_| p.display().to_string(), |r| r.display().to_string())
        };
        let data_dir = |name: &str| {
            let d = self.dataset_settings(name);
            match &d.path {
                Some(p) if d.synthetic.is_none() => show(&self.base.join(p)),
                _ => format!("data/{name}"),
            }
        };
        let run = |t: &TrainSpec| -> Result<String> {
            Ok(match self.run_folder(t).ok().flatten() {
                Some(p) => show(&p),
                None => format!("runs/{}-{}-<key>", t.label, t.variant.name()),
            })
        };
        let record = |id: &str| show(&self.record_path(id));
        Ok(match &stage.spec {
            Spec::Data { dataset } => {
                let d = self.dataset_settings(dataset);
                let inputs = if d.synthetic.is_some() {
                    vec![]
                } else {
                    vec![data_dir(dataset)]
                };
                let mut outputs = vec![record(&stage.id)];
                if d.synthetic.is_some() {
                    outputs.insert(0, data_dir(dataset));
                }
                (inputs, outputs)
            }
            Spec::Split { dataset, mode } => (
                vec![data_dir(dataset)],
                vec![show(&self.split_path(dataset, *mode)), record(&stage.id)],
            ),
            Spec::Train(t) => (
                vec![
                    data_dir(t.dataset),
                    show(&self.split_path(t.dataset, t.mode)),
                ],
                vec![run(t)?],
            ),
            Spec::Eval { train, on } => {
                let t = self.plan.train_spec(train).expect("a training");
                let r = run(t)?;
                let files = match on {
                    None => vec![
                        format!("{r}/eval-grconvnet.json"),
                        format!("{r}/eval-strict.json"),
                        format!("{r}/eval-protocols.json"),
                    ],
                    Some(d) => vec![
                        format!("{r}/cross-{d}-grconvnet.json"),
                        format!("{r}/cross-{d}-strict.json"),
                    ],
                };
                let mut reads = vec![r.clone()];
                reads.extend(on.map(data_dir));
                (reads, files)
            }
            Spec::Figures { networks, .. } => {
                let mut inputs = Vec::new();
                for (_, id) in networks {
                    inputs.push(run(self.plan.train_spec(id).expect("a training"))?);
                }
                (inputs, vec!["figures/".into(), record(&stage.id)])
            }
            Spec::Report { .. } => (
                stage.deps.iter().map(|d| record(d)).collect(),
                vec![
                    "report.md".into(),
                    "results.json".into(),
                    "table3.csv".into(),
                ],
            ),
        })
    }

    /// A stage's cost: a training's optimiser steps, an evaluation's or figure's images, generated
    /// images.
    fn cost(&self, stage: &Stage) -> Result<Option<Cost>> {
        let images = |amount: u64, estimated: bool| Cost {
            amount,
            unit: "images",
            estimated,
        };
        // Train and test images of a split: exact once the split exists, else from the configured sizes.
        let sizes = |dataset: &str, mode: SplitMode| -> Result<Option<(u64, u64, bool)>> {
            if self.split_record(dataset, mode).is_some() {
                return Ok(self.split_file(dataset, mode)?.and_then(|s| {
                    let fold = s.split.fold(0).ok()?;
                    Some((fold.train.len() as u64, fold.test.len() as u64, false))
                }));
            }
            let d = self.dataset_settings(dataset);
            Ok(d.synthetic.as_ref().map(|s| {
                let test = (s.images as f64 * d.test_fraction).round() as u64;
                (s.images as u64 - test, test, true)
            }))
        };
        Ok(match &stage.spec {
            Spec::Data { dataset } => self
                .dataset_settings(dataset)
                .synthetic
                .as_ref()
                .map(|s| images(s.images as u64, false)),
            Spec::Split { .. } | Spec::Report { .. } => None,
            Spec::Train(t) => sizes(t.dataset, t.mode)?.map(|(train, _, estimated)| {
                let s = &t.settings;
                let per_epoch =
                    train::epoch_plan(train as usize, s.batch, s.batches_per_epoch).len();
                Cost {
                    amount: (per_epoch * s.epochs) as u64,
                    unit: "optimiser steps",
                    estimated,
                }
            }),
            Spec::Eval { train, on: None } => {
                let t = self.plan.train_spec(train).expect("a training");
                sizes(t.dataset, t.mode)?.map(|(_, test, e)| images(2 * test, e))
            }
            Spec::Eval { on: Some(d), .. } => match self.prepared(d) {
                Ok(p) => Some(images(2 * p.dataset.samples.len() as u64, false)),
                Err(_) => self
                    .dataset_settings(d)
                    .synthetic
                    .as_ref()
                    .map(|s| images(2 * s.images as u64, true)),
            },
            Spec::Figures {
                dataset,
                mode,
                networks,
                ..
            } => sizes(dataset, *mode)?.map(|(_, test, e)| {
                images(test.min(self.cfg.panels as u64) * networks.len() as u64, e)
            }),
        })
    }
}
