//! What is done in a reproduction's output folder, and where it lies: one value, [`Store`], that
//! every way of running stages asks (this process, `--jobs` processes, Slurm jobs) and the plan and
//! status print from.
//!
//! What marks a stage done is written last and atomically, so nothing a killed job leaves behind reads
//! as done: a `train` or `ablate` stage is done when its run folder has `summary.json` (the run folder
//! is named by a hash of everything that decides the result, `runs::Run::folder`), an `eval` stage
//! when that folder has both `eval-<protocol>.json`; the others when `OUT/stages/<id>.json` holds the
//! key of what they were made from (the data's source, the split's settings, the runs drawn, the
//! report's inputs), so a changed configuration redoes them. While a stage runs its process holds
//! `OUT/locks/<id>.lock` (`crate::lock`). Prepared datasets and split files are read once a store.
//!
//! The layout (`OUT/stages`, `OUT/locks`, `OUT/runs`, `OUT/splits`, `OUT/data`) and the records' shape
//! are those of every earlier cfra, so an output folder it wrote resumes.

use super::config::{mode_name, DatasetSettings, ReproSettings};
use super::plan::{Plan, Spec, Stage, TrainSpec};
use super::runs::{eval_files, DataKind, Prepared, Run, SplitFile};
use crate::dataset::split::{self, Split, SplitMode};
use crate::files::{read_json, write_json};
use crate::lock::{self, Holder};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// A stage's record in `OUT/stages/<id>.json`: the key it was made from and what it found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Record {
    pub key: Value,
    #[serde(default)]
    pub found: Value,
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

/// One reproduction's output folder: its configuration and plan, where each stage's outputs lie, and
/// which are done.
pub struct Store<'a> {
    pub cfg: &'a ReproSettings,
    /// The configuration's text (the report quotes it; the report stage's key holds it).
    pub config_text: &'a str,
    /// Relative dataset paths are taken from here (the configuration file's folder).
    pub base: PathBuf,
    pub out: PathBuf,
    pub plan: Plan,
    prepared: RefCell<BTreeMap<&'static str, Rc<Prepared>>>,
    splits: RefCell<BTreeMap<String, Rc<SplitFile>>>,
}

impl<'a> Store<'a> {
    pub fn new(cfg: &'a ReproSettings, config_text: &'a str, base: &Path, out: &Path) -> Store<'a> {
        // Absolute, so that records and job command lines mean the same from any working folder.
        let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        Store {
            cfg,
            config_text,
            base: absolute(base),
            out: absolute(out),
            plan: Plan::of(cfg),
            prepared: RefCell::default(),
            splits: RefCell::default(),
        }
    }

    /// Claims the output folder for `cfra reproduce`: absent, empty or an earlier reproduction's
    /// (marked `.cfra-reproduce.json`), unless `overwrite`; any number of processes may claim a new
    /// one at once.
    pub fn claim(&self, overwrite: bool) -> Result<()> {
        crate::output::claim(&self.out, "reproduce", overwrite).map(|_| ())
    }

    /// The stage `id`, or an error listing the ids there are.
    pub fn stage(&self, id: &str) -> Result<&Stage> {
        self.plan.stage(id).ok_or_else(|| {
            let ids: Vec<&str> = self.plan.stages.iter().map(|s| s.id.as_str()).collect();
            Error::Invalid(format!(
                "`stage` {id}: no such stage; the plan has {}",
                ids.join(", ")
            ))
        })
    }

    pub fn record_path(&self, id: &str) -> PathBuf {
        self.out.join("stages").join(format!("{id}.json"))
    }

    /// The lock file of stage `id`.
    pub fn lock_path(&self, id: &str) -> PathBuf {
        self.out.join("locks").join(format!("{id}.lock"))
    }

    pub fn record(&self, id: &str) -> Option<Record> {
        read_json(&self.record_path(id)).ok()
    }

    /// The record of `id` when its key is `key`.
    pub fn record_with(&self, id: &str, key: &Value) -> Option<Record> {
        self.record(id).filter(|r| &r.key == key)
    }

    pub fn dataset_settings(&self, name: &str) -> &DatasetSettings {
        self.cfg
            .datasets()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, d)| d)
            .expect("the plan names configured datasets")
    }

    /// What a dataset's folder is made from: its generator's settings or its path.
    pub fn data_key(&self, name: &str) -> Value {
        let d = self.dataset_settings(name);
        match (&d.synthetic, &d.path) {
            (Some(s), _) => json!({"layout": name, "images": s.images, "seed": s.seed}),
            (None, Some(p)) => json!({"path": self.base.join(p)}),
            (None, None) => json!({}),
        }
    }

    pub fn split_key(&self, name: &str, mode: SplitMode) -> Option<Value> {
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

    pub fn split_record(&self, name: &str, mode: SplitMode) -> Option<Record> {
        let key = self.split_key(name, mode)?;
        self.record_with(&format!("split-{name}-{}", mode_name(mode)), &key)
    }

    /// A dataset whose `data` stage is done, read (once a workspace).
    pub fn prepared(&self, name: &'static str) -> Result<Rc<Prepared>> {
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
        let p = Rc::new(Prepared::open(name, dir, kind, &self.out)?);
        self.prepared.borrow_mut().insert(name, p.clone());
        Ok(p)
    }

    /// A split whose `split` stage is done: its file, or none where the data cannot make it (the
    /// stage's note says why).
    pub fn split_file(&self, name: &str, mode: SplitMode) -> Result<Option<Rc<SplitFile>>> {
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

    pub fn split_path(&self, name: &str, mode: SplitMode) -> PathBuf {
        self.out
            .join("splits")
            .join(format!("{name}-{}.json", mode_name(mode)))
    }

    /// The folder the run folders go in.
    pub fn runs(&self) -> PathBuf {
        self.out.join("runs")
    }

    /// The run folder of a training, once its split exists (none where the split cannot be made).
    pub fn run_folder(&self, t: &TrainSpec) -> Result<Option<PathBuf>> {
        self.with_run(t, |run| run.folder(&self.runs()))
    }

    /// `f` of the run a `train` or `ablate` stage makes, once its data and split exist.
    pub fn with_run<T>(
        &self,
        t: &TrainSpec,
        f: impl FnOnce(&Run) -> Result<T>,
    ) -> Result<Option<T>> {
        let Some(split) = self.split_file(t.dataset, t.mode)? else {
            return Ok(None);
        };
        let prepared = self.prepared(t.dataset)?;
        let run = Run {
            dataset: &prepared,
            split: &split,
            variant: t.variant,
            settings: t.settings.clone(),
            label: t.label.clone(),
        };
        f(&run).map(Some)
    }

    /// Whether stage `stage` is done.
    pub fn is_done(&self, stage: &Stage) -> Result<bool> {
        Ok(match &stage.spec {
            Spec::Data { dataset } => self
                .record_with(&stage.id, &self.data_key(dataset))
                .is_some(),
            Spec::Split { dataset, mode } => self.split_record(dataset, *mode).is_some(),
            Spec::Train(t) => self.trained(t)?.unwrap_or(true),
            Spec::Eval { train, on } => {
                let t = self
                    .plan
                    .train_spec(train)
                    .expect("an eval names a training");
                match self.trained(t)? {
                    None => true,
                    Some(false) => false,
                    Some(true) => {
                        let run = self.run_folder(t)?.expect("a trained run has a folder");
                        evaluation_files(&run, *on).iter().all(|f| f.is_file())
                    }
                }
            }
            Spec::Figures { .. } | Spec::Report { .. } => match self.key_of(stage)? {
                Some(key) => self.record_with(&stage.id, &key).is_some(),
                None => false,
            },
        })
    }

    /// Whether a training is done: none when its split cannot be made (nothing to train), false
    /// while its split is not made.
    fn trained(&self, t: &TrainSpec) -> Result<Option<bool>> {
        if self.split_record(t.dataset, t.mode).is_none() {
            return Ok(Some(false));
        }
        Ok(self
            .run_folder(t)?
            .map(|run| run.join("summary.json").is_file()))
    }

    /// The key a figures or report stage is made from, once its inputs exist.
    pub fn key_of(&self, stage: &Stage) -> Result<Option<Value>> {
        if !self.waiting_for(stage)?.is_empty() {
            return Ok(None);
        }
        let runs = |ids: &mut dyn Iterator<Item = &String>| -> Result<Vec<Value>> {
            ids.map(|id| {
                let t = self.plan.train_spec(id).expect("a stage id of a training");
                Ok(json!(self.run_folder(t)?.and_then(|p| p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned()))))
            })
            .collect()
        };
        Ok(Some(match &stage.spec {
            Spec::Figures {
                networks, compare, ..
            } => json!({
                "runs": runs(&mut networks.iter().map(|(_, id)| id))?,
                "panels": self.cfg.panels,
                "compare": compare,
            }),
            Spec::Report { .. } => {
                let mut inputs = Vec::new();
                for dep in &stage.deps {
                    let dep = self.stage(dep)?;
                    let fingerprint = match &dep.spec {
                        Spec::Eval { train, on } => {
                            let t = self.plan.train_spec(train).expect("a training");
                            match self.run_folder(t)? {
                                Some(run) => file_fingerprint(&evaluation_files(&run, *on)),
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

    /// The stages `stage` waits for that are not done.
    pub fn waiting_for(&self, stage: &Stage) -> Result<Vec<String>> {
        let mut waiting = Vec::new();
        for dep in &stage.deps {
            if !self.is_done(self.stage(dep)?)? {
                waiting.push(dep.clone());
            }
        }
        Ok(waiting)
    }

    /// Where a stage stands.
    pub fn state(&self, stage: &Stage) -> Result<State> {
        if self.is_done(stage)? {
            return Ok(State::Done);
        }
        if let Ok(Some(holder)) = lock::read_holder(&self.lock_path(&stage.id)) {
            if !holder.is_stale() {
                return Ok(State::Running(holder));
            }
        }
        let waiting = self.waiting_for(stage)?;
        Ok(if waiting.is_empty() {
            State::Ready
        } else {
            State::Waiting(waiting)
        })
    }

    /// Writes stage `id`'s record (its done mark): the key it was made from and what it found.
    pub fn write_record(&self, id: &str, key: Value, found: Value) -> Result<()> {
        write_json(&self.record_path(id), &Record { key, found })
    }
}

/// The error of a stage asked for before it is done.
pub fn not_done(id: &str) -> Error {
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

/// The files an `eval` stage leaves in a run folder: its own evaluations, or (`on`) those on another
/// dataset.
fn evaluation_files(run: &std::path::Path, on: Option<&str>) -> Vec<std::path::PathBuf> {
    use crate::protocol::Protocol;
    match on {
        None => eval_files(run).to_vec(),
        Some(d) => [Protocol::GrConvNet, Protocol::Strict]
            .map(|p| super::runs::cross_file(run, d, p))
            .to_vec(),
    }
}
