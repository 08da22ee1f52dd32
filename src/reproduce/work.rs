//! The stages of a plan run in one output folder ([`Workspace`]): whether each is done, what it reads
//! and writes, running one, and the lock that keeps every other process off it meanwhile.
//!
//! What marks a stage done is written last and atomically, so nothing a killed job leaves behind reads
//! as done: a `train` or `ablate` stage is done when its run folder has `summary.json` (the run folder
//! is named by a hash of everything that decides the result, `stages::Stage::writes`), an `eval` stage
//! when that folder has both `eval-<protocol>.json`; the others when `OUT/stages/<id>.json` holds the
//! key of what they were made from (the data's source, the split's settings, the runs drawn, the
//! report's inputs), so a changed configuration redoes them. A killed training resumes from its
//! `last` checkpoint; any other killed stage starts again.
//!
//! While a stage runs it holds `OUT/locks/<id>.lock` (`crate::lock`); a second process reaching the
//! same stage waits for it and then finds it done, and one reaching a stage whose holder died takes it
//! over.

use super::config::{mode_name, DatasetSettings, ReproSettings};
use super::figures::Figures;
use super::plan::{Kind, Plan, Rows, Step, Training, Work};
use super::report::{ablation_rows, rows_of, DataKind, Row, RowContext};
use super::stages::{self, eval_files, Evaluated, Prepared, Runner, SplitFile, Stage};
use super::{paper, Outcome};
use crate::dataset::split::{self, Split, SplitMode};
use crate::files::{read_json, write_json};
use crate::lock::{self, Holder, Lock};
use crate::model::Arch;
use crate::{train, Error, Result};
use candle_core::Device;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// A stage's record in `OUT/stages/<id>.json`: the key it was made from and what it found.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Record {
    key: Value,
    #[serde(default)]
    found: Value,
}

/// Where a stage stands.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    Done,
    /// Another process holds its lock.
    Running(Holder),
    /// Every stage it waits for is done.
    Ready,
    /// These stages it waits for are not done.
    Waiting(Vec<String>),
}

impl State {
    pub fn name(&self) -> &'static str {
        match self {
            State::Done => "done",
            State::Running(_) => "running",
            State::Ready => "ready",
            State::Waiting(_) => "waiting",
        }
    }
}

/// What running a stage did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ran {
    /// It was done already (by an earlier run, or by the process this one waited for).
    Reused,
    Ran,
}

/// One reproduction's output folder and what its stages run with.
pub struct Workspace<'a> {
    pub cfg: &'a ReproSettings,
    /// The configuration's text (the report quotes it).
    pub config_text: &'a str,
    /// Relative dataset paths are taken from here (the configuration file's folder).
    pub base: PathBuf,
    pub out: PathBuf,
    /// Generated data may replace a folder in its way.
    pub overwrite: bool,
    pub device: &'a Device,
    pub observer: &'a dyn train::Observer,
    pub plan: Plan,
    prepared: RefCell<BTreeMap<&'static str, Rc<Prepared>>>,
    splits: RefCell<BTreeMap<String, Rc<SplitFile>>>,
}

impl<'a> Workspace<'a> {
    pub fn new(
        cfg: &'a ReproSettings,
        config_text: &'a str,
        base: &Path,
        out: &Path,
        overwrite: bool,
        device: &'a Device,
        observer: &'a dyn train::Observer,
    ) -> Workspace<'a> {
        // Absolute, so that records and job command lines mean the same from any working folder.
        let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        Workspace {
            cfg,
            config_text,
            base: absolute(base),
            out: absolute(out),
            overwrite,
            device,
            observer,
            plan: Plan::of(cfg),
            prepared: RefCell::default(),
            splits: RefCell::default(),
        }
    }

    /// The stage `id`, or an error listing the ids there are.
    pub fn step(&self, id: &str) -> Result<&Step> {
        self.plan.step(id).ok_or_else(|| {
            let ids: Vec<&str> = self.plan.steps.iter().map(|s| s.id.as_str()).collect();
            Error::Invalid(format!(
                "`stage` {id}: no such stage; the plan has {}",
                ids.join(", ")
            ))
        })
    }

    fn record_path(&self, id: &str) -> PathBuf {
        self.out.join("stages").join(format!("{id}.json"))
    }

    /// The lock file of stage `id`.
    pub fn lock_path(&self, id: &str) -> PathBuf {
        self.out.join("locks").join(format!("{id}.lock"))
    }

    fn record(&self, id: &str) -> Option<Record> {
        read_json(&self.record_path(id)).ok()
    }

    /// The record of `id` when its key is `key`.
    fn record_with(&self, id: &str, key: &Value) -> Option<Record> {
        self.record(id).filter(|r| &r.key == key)
    }

    fn dataset_settings(&self, name: &str) -> &DatasetSettings {
        self.cfg
            .datasets()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, d)| d)
            .expect("the plan names configured datasets")
    }

    /// What a dataset's folder is made from: its generator's settings or its path.
    fn data_key(&self, name: &str) -> Value {
        let d = self.dataset_settings(name);
        match (&d.synthetic, &d.path) {
            (Some(s), _) => json!({"layout": name, "images": s.images, "seed": s.seed}),
            (None, Some(p)) => json!({"path": self.base.join(p)}),
            (None, None) => json!({}),
        }
    }

    fn split_key(&self, name: &str, mode: SplitMode) -> Option<Value> {
        let data = self.record_with(&format!("data-{name}"), &self.data_key(name))?;
        let d = self.dataset_settings(name);
        Some(json!({
            "data": data.found["fingerprint"],
            "mode": mode_name(mode),
            "seed": d.split_seed,
            "test_fraction": d.test_fraction,
            "val_fraction": d.val_fraction,
        }))
    }

    fn split_record(&self, name: &str, mode: SplitMode) -> Option<Record> {
        let key = self.split_key(name, mode)?;
        self.record_with(&format!("split-{name}-{}", mode_name(mode)), &key)
    }

    /// A dataset whose `data` stage is done, read (once a workspace).
    fn prepared(&self, name: &'static str) -> Result<Rc<Prepared>> {
        if let Some(p) = self.prepared.borrow().get(name) {
            return Ok(p.clone());
        }
        let id = format!("data-{name}");
        let record = self
            .record_with(&id, &self.data_key(name))
            .ok_or_else(|| not_done(&id))?;
        let dir = self
            .out
            .join(record.found["dir"].as_str().unwrap_or_default());
        let kind = if self.dataset_settings(name).synthetic.is_some() {
            DataKind::Synthetic
        } else {
            DataKind::Real
        };
        let p = Rc::new(Prepared::open(name, dir, kind)?);
        self.prepared.borrow_mut().insert(name, p.clone());
        Ok(p)
    }

    /// A split whose `split` stage is done: its file, or none where the data cannot make it (the
    /// stage's note says why).
    fn split_file(&self, name: &str, mode: SplitMode) -> Result<Option<Rc<SplitFile>>> {
        let id = format!("split-{name}-{}", mode_name(mode));
        if let Some(s) = self.splits.borrow().get(&id) {
            return Ok(Some(s.clone()));
        }
        let record = self.split_record(name, mode).ok_or_else(|| not_done(&id))?;
        if record.found["note"].is_string() {
            return Ok(None);
        }
        let path = self.split_path(name, mode);
        let s = Rc::new(SplitFile {
            split: Split::read(&path)?,
            path,
            fold: 0,
        });
        self.splits.borrow_mut().insert(id, s.clone());
        Ok(Some(s))
    }

    fn split_path(&self, name: &str, mode: SplitMode) -> PathBuf {
        self.out
            .join("splits")
            .join(format!("{name}-{}.json", mode_name(mode)))
    }

    fn runner(&self) -> Runner<'_> {
        Runner {
            runs: self.out.join("runs"),
            device: self.device,
            observer: self.observer,
        }
    }

    /// The run folder of a training, once its split exists (none where the split cannot be made).
    pub fn run_folder(&self, t: &Training) -> Result<Option<PathBuf>> {
        self.with_stage(t, |stage| stage.writes(&self.runner().runs))
    }

    /// `f` of a training's stage, once its data and split exist.
    fn with_stage<T>(
        &self,
        t: &Training,
        f: impl FnOnce(&Stage) -> Result<T>,
    ) -> Result<Option<T>> {
        let Some(split) = self.split_file(t.dataset, t.mode)? else {
            return Ok(None);
        };
        let prepared = self.prepared(t.dataset)?;
        let stage = Stage {
            dataset: &prepared,
            split: &split,
            variant: t.variant,
            settings: t.settings.clone(),
            label: t.label.clone(),
        };
        f(&stage).map(Some)
    }

    /// Whether stage `step` is done.
    pub fn is_done(&self, step: &Step) -> Result<bool> {
        Ok(match &step.work {
            Work::Data { dataset } => self
                .record_with(&step.id, &self.data_key(dataset))
                .is_some(),
            Work::Split { dataset, mode } => self.split_record(dataset, *mode).is_some(),
            Work::Train(t) => self.trained(t)?.unwrap_or(true),
            Work::Eval { train } => {
                let t = self.plan.training(train).expect("an eval names a training");
                match self.trained(t)? {
                    None => true,
                    Some(false) => false,
                    Some(true) => {
                        let run = self.run_folder(t)?.expect("a trained run has a folder");
                        eval_files(&run).iter().all(|f| f.is_file())
                    }
                }
            }
            Work::Figures { .. } | Work::Report { .. } => match self.key_of(step)? {
                Some(key) => self.record_with(&step.id, &key).is_some(),
                None => false,
            },
        })
    }

    /// Whether a training is done: none when its split cannot be made (nothing to train), false
    /// while its split is not made.
    fn trained(&self, t: &Training) -> Result<Option<bool>> {
        if self.split_record(t.dataset, t.mode).is_none() {
            return Ok(Some(false));
        }
        Ok(self
            .run_folder(t)?
            .map(|run| run.join("summary.json").is_file()))
    }

    /// The key a figures or report stage is made from, once its inputs exist.
    fn key_of(&self, step: &Step) -> Result<Option<Value>> {
        if !self.waiting_for(step)?.is_empty() {
            return Ok(None);
        }
        let runs = |ids: &mut dyn Iterator<Item = &String>| -> Result<Vec<Value>> {
            ids.map(|id| {
                let t = self.plan.training(id).expect("a stage id of a training");
                Ok(json!(self.run_folder(t)?.and_then(|p| p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned()))))
            })
            .collect()
        };
        Ok(Some(match &step.work {
            Work::Figures {
                networks, compare, ..
            } => json!({
                "runs": runs(&mut networks.iter().map(|(_, id)| id))?,
                "panels": self.cfg.panels,
                "compare": compare,
            }),
            Work::Report { .. } => {
                let mut inputs = Vec::new();
                for dep in &step.deps {
                    let dep = self.step(dep)?;
                    let fingerprint = match &dep.work {
                        Work::Eval { train } => {
                            let t = self.plan.training(train).expect("a training");
                            match self.run_folder(t)? {
                                Some(run) => file_fingerprint(&eval_files(&run)),
                                None => "none".into(),
                            }
                        }
                        _ => file_fingerprint(&[self.record_path(&dep.id)]),
                    };
                    inputs.push(json!([dep.id, fingerprint]));
                }
                json!({"config": self.config_text, "inputs": inputs, "build": crate::build_id()})
            }
            _ => unreachable!("only figures and report stages have keys"),
        }))
    }

    /// The stages `step` waits for that are not done.
    pub fn waiting_for(&self, step: &Step) -> Result<Vec<String>> {
        let mut waiting = Vec::new();
        for dep in &step.deps {
            if !self.is_done(self.step(dep)?)? {
                waiting.push(dep.clone());
            }
        }
        Ok(waiting)
    }

    /// Where a stage stands.
    pub fn state(&self, step: &Step) -> Result<State> {
        if self.is_done(step)? {
            return Ok(State::Done);
        }
        if let Ok(Some(holder)) = lock::read_holder(&self.lock_path(&step.id)) {
            if !holder.is_stale() {
                return Ok(State::Running(holder));
            }
        }
        let waiting = self.waiting_for(step)?;
        Ok(if waiting.is_empty() {
            State::Ready
        } else {
            State::Waiting(waiting)
        })
    }

    /// Runs stage `step` unless it is done: refuses while a stage it waits for is not done, waits while
    /// another process holds it, and holds its lock while it runs.
    pub fn run_step(&self, step: &Step) -> Result<Ran> {
        if self.is_done(step)? {
            return Ok(Ran::Reused);
        }
        let waiting = self.waiting_for(step)?;
        if !waiting.is_empty() {
            return Err(Error::Invalid(format!(
                "stage {} waits for {}, not done yet; run {} first (or the whole reproduction)",
                step.id,
                waiting.join(", "),
                if waiting.len() == 1 { "it" } else { "them" }
            )));
        }
        let what = format!("stage {}", step.id);
        let poll = std::time::Duration::from_millis(500);
        let lock = Lock::wait_for(&self.lock_path(&step.id), &what, poll, &|h| {
            self.observer.note(&format!("waiting for {h}"))
        })?;
        if self.is_done(step)? {
            return Ok(Ran::Reused);
        }
        self.execute(step)?;
        if lock.lost() {
            return Err(Error::Invalid(format!(
                "stage {}: another process took its lock over while it ran (was this one frozen \
                 past the lease?); its outputs may be mixed: remove them and run it again",
                step.id
            )));
        }
        Ok(Ran::Ran)
    }

    /// Does the work of a stage whose inputs are done.
    fn execute(&self, step: &Step) -> Result<()> {
        match &step.work {
            Work::Data { dataset } => {
                let d = self.dataset_settings(dataset);
                let dir = stages::dataset_folder(
                    dataset,
                    d,
                    &self.base,
                    &self.out,
                    self.overwrite,
                    self.observer,
                )?;
                let read = crate::dataset::Dataset::open(&dir, Default::default())?;
                let fingerprint = super::DataInfo::of(&read, DataKind::Real).fingerprint;
                // Inside the output folder the record holds the path from it, so the folder can move.
                let dir = std::path::absolute(&dir).map_err(|e| Error::io(&dir, e))?;
                let dir = dir.strip_prefix(&self.out).unwrap_or(&dir);
                let found = json!({"dir": dir, "fingerprint": fingerprint});
                self.write_record(&step.id, self.data_key(dataset), found)
            }
            Work::Split { dataset, mode } => {
                let prepared = self.prepared(dataset)?;
                let d = self.dataset_settings(dataset);
                let found = match stages::make_split_file(&prepared, *mode, d, &self.out)? {
                    Some(s) => json!({"path": s.path}),
                    None => json!({"note": format!(
                        "{dataset}: no object ids, so no {} split",
                        mode_name(*mode)
                    )}),
                };
                let key = self.split_key(dataset, *mode).expect("its data is done");
                self.write_record(&step.id, key, found)
            }
            Work::Train(t) => self.with_stage(t, |s| self.runner().train(s)).map(|_| ()),
            Work::Eval { train } => self.evaluated(train).map(|_| ()),
            Work::Figures {
                dataset,
                mode,
                networks,
                compare,
            } => {
                let drawn = self.draw(dataset, *mode, networks, *compare)?;
                let found: Vec<Value> = drawn
                    .iter()
                    .map(|(caption, path)| {
                        json!([caption, path.strip_prefix(&self.out).unwrap_or(path)])
                    })
                    .collect();
                let key = self.key_of(step)?.expect("its inputs are done");
                self.write_record(&step.id, key, json!(found))
            }
            Work::Report { .. } => {
                let outcome = self.outcome()?;
                super::report::write_report(&self.out, &self.cfg.name, &outcome, self.config_text)?;
                let key = self.key_of(step)?.expect("its inputs are done");
                self.write_record(&step.id, key, Value::Null)
            }
        }
    }

    fn write_record(&self, id: &str, key: Value, found: Value) -> Result<()> {
        write_json(&self.record_path(id), &Record { key, found })
    }

    /// Draws a split's figures; returns their captions and paths.
    fn draw(
        &self,
        dataset: &'static str,
        mode: SplitMode,
        networks: &[(Arch, String)],
        compare: bool,
    ) -> Result<Vec<(String, PathBuf)>> {
        let Some(split) = self.split_file(dataset, mode)? else {
            return Ok(Vec::new());
        };
        let prepared = self.prepared(dataset)?;
        let mut runs = Vec::new();
        for (arch, id) in networks {
            let t = self.plan.training(id).expect("a training");
            runs.push((*arch, self.run_folder(t)?.expect("its split exists")));
        }
        let dir = self.out.join("figures");
        let label = format!("{dataset}-{}", mode_name(mode));
        let figures = Figures {
            dataset: &prepared.dataset,
            split: &split.split,
            panels: self.cfg.panels,
            dir: &dir,
            label: &label,
            device: self.device,
        };
        let mut drawn = Vec::new();
        if compare {
            drawn.extend(figures.comparison(&runs)?);
        }
        drawn.extend(figures.of_run(&runs[0].1)?);
        Ok(drawn)
    }

    /// A training's two evaluations, once done (none where its split cannot be made).
    fn evaluated(&self, id: &str) -> Result<Option<Evaluated>> {
        let t = self.plan.training(id).expect("a training");
        self.with_stage(t, |s| self.runner().evaluate_both(s))
    }

    /// The rows, figures and notes of the report, from the finished stages.
    pub fn outcome(&self) -> Result<Outcome> {
        let step = self.step("report")?;
        let Work::Report {
            rows,
            figures,
            splits,
        } = &step.work
        else {
            unreachable!("the report stage")
        };
        let mut outcome = Outcome::default();
        for group in rows {
            outcome.rows.extend(self.rows(group)?);
        }
        for row in &mut outcome.rows {
            if let Ok(rel) = Path::new(&row.run).strip_prefix(&self.out) {
                row.run = rel.display().to_string();
            }
        }
        for id in figures {
            let drawn: Vec<(String, PathBuf)> =
                serde_json::from_value(self.record(id).map(|r| r.found).unwrap_or_default())
                    .unwrap_or_default();
            outcome
                .figures
                .extend(drawn.into_iter().map(|(c, p)| (c, self.out.join(p))));
        }
        for id in splits {
            if let Some(note) = self
                .record(id)
                .and_then(|r| r.found["note"].as_str().map(String::from))
            {
                outcome.notes.push(note);
            }
        }
        Ok(outcome)
    }

    fn rows(&self, group: &Rows) -> Result<Vec<Row>> {
        let mut rows = Vec::new();
        match group {
            Rows::Tabled {
                dataset,
                mode,
                networks,
            } => {
                let prepared = self.prepared(dataset)?;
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
            Rows::Ablation {
                dataset,
                mode,
                variants,
            } => {
                let prepared = self.prepared(dataset)?;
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

fn not_done(id: &str) -> Error {
    Error::Invalid(format!("stage {id} is not done"))
}

/// A fingerprint of some files' contents (missing files count as empty).
fn file_fingerprint(paths: &[PathBuf]) -> String {
    let texts: Vec<String> = paths
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap_or_default())
        .collect();
    split::fingerprint(texts.iter().map(String::as_str))
}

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
    /// Optimiser steps (trainings), images (data, evaluations, figures), or none.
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

impl Workspace<'_> {
    /// What the plan says of every stage, the stages that run a network on a GPU where `gpu`;
    /// `command(step)` is the command line that runs it alone.
    pub fn describe(&self, gpu: bool, command: &dyn Fn(&Step) -> String) -> Result<Vec<StageInfo>> {
        self.plan
            .steps
            .iter()
            .map(|step| {
                let (inputs, outputs) = self.files(step)?;
                Ok(StageInfo {
                    id: step.id.clone(),
                    kind: step.kind,
                    command: command(step),
                    inputs,
                    outputs,
                    waits_for: step.deps.clone(),
                    needs: if gpu && step.kind.runs_a_network() {
                        "gpu"
                    } else {
                        "cpu"
                    },
                    cost: self.cost(step)?,
                    done: self.is_done(step)?,
                })
            })
            .collect()
    }

    /// A stage's inputs and outputs, relative to the output folder where inside it.
    fn files(&self, step: &Step) -> Result<(Vec<String>, Vec<String>)> {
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
        let run = |t: &Training| -> Result<String> {
            Ok(match self.run_folder(t).ok().flatten() {
                Some(p) => show(&p),
                None => format!("runs/{}-{}-<key>", t.label, t.variant.name()),
            })
        };
        let record = |id: &str| show(&self.record_path(id));
        Ok(match &step.work {
            Work::Data { dataset } => {
                let d = self.dataset_settings(dataset);
                let inputs = if d.synthetic.is_some() {
                    vec![]
                } else {
                    vec![data_dir(dataset)]
                };
                let mut outputs = vec![record(&step.id)];
                if d.synthetic.is_some() {
                    outputs.insert(0, data_dir(dataset));
                }
                (inputs, outputs)
            }
            Work::Split { dataset, mode } => (
                vec![data_dir(dataset)],
                vec![show(&self.split_path(dataset, *mode)), record(&step.id)],
            ),
            Work::Train(t) => (
                vec![
                    data_dir(t.dataset),
                    show(&self.split_path(t.dataset, t.mode)),
                ],
                vec![run(t)?],
            ),
            Work::Eval { train } => {
                let t = self.plan.training(train).expect("a training");
                let r = run(t)?;
                (
                    vec![r.clone()],
                    vec![
                        format!("{r}/eval-grconvnet.json"),
                        format!("{r}/eval-strict.json"),
                        format!("{r}/eval-protocols.json"),
                    ],
                )
            }
            Work::Figures { networks, .. } => {
                let mut inputs = Vec::new();
                for (_, id) in networks {
                    inputs.push(run(self.plan.training(id).expect("a training"))?);
                }
                (inputs, vec!["figures/".into(), record(&step.id)])
            }
            Work::Report { .. } => (
                step.deps.iter().map(|d| record(d)).collect(),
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
    fn cost(&self, step: &Step) -> Result<Option<Cost>> {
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
        Ok(match &step.work {
            Work::Data { dataset } => self
                .dataset_settings(dataset)
                .synthetic
                .as_ref()
                .map(|s| images(s.images as u64, false)),
            Work::Split { .. } | Work::Report { .. } => None,
            Work::Train(t) => sizes(t.dataset, t.mode)?.map(|(train, _, estimated)| {
                let s = &t.settings;
                let per_epoch =
                    train::epoch_plan(train as usize, s.batch, s.batches_per_epoch).len();
                Cost {
                    amount: (per_epoch * s.epochs) as u64,
                    unit: "optimiser steps",
                    estimated,
                }
            }),
            Work::Eval { train } => {
                let t = self.plan.training(train).expect("a training");
                sizes(t.dataset, t.mode)?.map(|(_, test, e)| images(2 * test, e))
            }
            Work::Figures {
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
