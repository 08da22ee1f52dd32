//! Stages run in this process, one after another or one alone (`--stage ID`), each reused when done:
//! [`Local`] over a [`Store`]. A stage waits while another process holds its lock, then finds it done
//! or runs it holding the lock; a killed training resumes from its `last` checkpoint, any other killed
//! stage starts again.

use super::config::mode_name;
use super::figures::Figures;
use super::outcome::Reader;
use super::plan::{Spec, Stage};
use super::runs::{self, Trainer};
use super::store::Store;
use super::{Outcome, Ran, Tally};
use crate::dataset::split::SplitMode;
use crate::lock::Lock;
use crate::model::Arch;
use crate::{train, Error, Result};
use candle_core::Device;
use serde_json::{json, Value};
use std::path::PathBuf;

/// What runs a store's stages in this process.
pub struct Local<'a> {
    pub store: &'a Store<'a>,
    pub device: &'a Device,
    pub observer: &'a dyn train::Observer,
    /// Generated data may replace a folder in its way.
    pub overwrite: bool,
}

impl Local<'_> {
    /// What trains and evaluates runs here.
    pub fn trainer(&self) -> Trainer<'_> {
        Trainer {
            runs: self.store.runs(),
            device: self.device,
            observer: self.observer,
        }
    }

    /// Runs every stage of the plan in order (each one reused when done).
    pub fn run_all(&self) -> Result<Tally> {
        self.store.claim(self.overwrite)?;
        let mut tally = Tally::default();
        for stage in &self.store.plan.stages {
            if crate::interrupt::requested() {
                return Err(Error::Interrupted(format!(
                    "before the stage {}; every finished stage is kept",
                    stage.id
                )));
            }
            match self.run(stage)? {
                Ran::Ran => tally.ran += 1,
                Ran::Reused => tally.reused += 1,
            }
        }
        Ok(tally)
    }

    /// Runs the stage `id` alone (or finds it done).
    pub fn run_stage(&self, id: &str) -> Result<Ran> {
        self.store.claim(self.overwrite)?;
        self.run(self.store.stage(id)?)
    }

    /// Runs `stage` unless it is done: refuses while a stage it waits for is not done, waits while
    /// another process holds it, and holds its lock while it runs.
    pub fn run(&self, stage: &Stage) -> Result<Ran> {
        if self.store.is_done(stage)? {
            return Ok(Ran::Reused);
        }
        let waiting = self.store.waiting_for(stage)?;
        if !waiting.is_empty() {
            return Err(Error::Invalid(format!(
                "stage {} waits for {}, not done yet; run {} first (or the whole reproduction)",
                stage.id,
                waiting.join(", "),
                if waiting.len() == 1 { "it" } else { "them" }
            )));
        }
        let what = format!("stage {}", stage.id);
        let poll = std::time::Duration::from_millis(500);
        let lock = Lock::wait_for(&self.store.lock_path(&stage.id), &what, poll, &|h| {
            self.observer.note(&format!("waiting for {h}"))
        })?;
        if self.store.is_done(stage)? {
            return Ok(Ran::Reused);
        }
        self.execute(stage)?;
        if lock.lost() {
            return Err(Error::Invalid(format!(
                "stage {}: another process took its lock over while it ran (was this one frozen \
                 past the lease?); its outputs may be mixed: remove them and run it again",
                stage.id
            )));
        }
        Ok(Ran::Ran)
    }

    /// Does the work of a stage whose inputs are done.
    fn execute(&self, stage: &Stage) -> Result<()> {
        match &stage.spec {
            Spec::Data { dataset } => {
                let d = self.store.dataset_settings(dataset);
                let dir = runs::dataset_folder(
                    dataset,
                    d,
                    &self.store.base,
                    &self.store.out,
                    self.overwrite,
                    self.observer,
                )?;
                let settings = runs::index_settings(&self.store.out);
                let (read, _) = crate::dataset::index::open(
                    &dir,
                    crate::dataset::FormatChoice::Auto,
                    &settings,
                )?;
                let fingerprint = runs::DataInfo::of(&read, runs::DataKind::Real).fingerprint;
                // Inside the output folder the record holds the path from it, so the folder can move.
                let dir = std::path::absolute(&dir).map_err(|e| Error::io(&dir, e))?;
                let dir = dir.strip_prefix(&self.store.out).unwrap_or(&dir);
                let found = json!({"dir": dir, "fingerprint": fingerprint});
                self.store
                    .write_record(&stage.id, self.store.data_key(dataset), found)
            }
            Spec::Split { dataset, mode } => {
                let prepared = self.store.prepared(dataset)?;
                let d = self.store.dataset_settings(dataset);
                let found = match runs::make_split_file(&prepared, *mode, d, &self.store.out)? {
                    Some(s) => json!({"path": s.path}),
                    None => json!({"note": format!(
                        "{dataset}: no object ids, so no {} split",
                        mode_name(*mode)
                    )}),
                };
                let key = self
                    .store
                    .split_key(dataset, *mode)
                    .expect("its data is done");
                self.store.write_record(&stage.id, key, found)
            }
            Spec::Train(t) => self
                .store
                .with_run(t, |r| self.trainer().train(r))
                .map(|_| ()),
            Spec::Eval { train, on } => {
                let t = self
                    .store
                    .plan
                    .train_spec(train)
                    .expect("an eval names a training");
                match on {
                    None => self
                        .store
                        .with_run(t, |r| self.trainer().evaluate_both(r))
                        .map(|_| ()),
                    Some(target) => {
                        let target = self.store.prepared(target)?;
                        self.store
                            .with_run(t, |r| self.trainer().evaluate_on(r, &target))
                            .map(|_| ())
                    }
                }
            }
            Spec::Figures {
                dataset,
                mode,
                networks,
                compare,
            } => {
                let drawn = self.draw(dataset, *mode, networks, *compare)?;
                let found: Vec<Value> = drawn
                    .iter()
                    .map(|(caption, path)| {
                        json!([caption, path.strip_prefix(&self.store.out).unwrap_or(path)])
                    })
                    .collect();
                let key = self.store.key_of(stage)?.expect("its inputs are done");
                self.store.write_record(&stage.id, key, json!(found))
            }
            Spec::Report { .. } => {
                let outcome = self.outcome()?;
                super::report::write_report(
                    &self.store.out,
                    &self.store.cfg.name,
                    &outcome,
                    self.store.config_text,
                )?;
                let key = self.store.key_of(stage)?.expect("its inputs are done");
                self.store.write_record(&stage.id, key, Value::Null)
            }
        }
    }

    /// The report's rows, figures and notes, from the finished stages.
    pub fn outcome(&self) -> Result<Outcome> {
        let reader = Reader {
            store: self.store,
            trainer: self.trainer(),
        };
        reader.outcome()
    }

    /// Draws a split's figures; returns their captions and paths.
    fn draw(
        &self,
        dataset: &'static str,
        mode: SplitMode,
        networks: &[(Arch, String)],
        compare: bool,
    ) -> Result<Vec<(String, PathBuf)>> {
        let Some(split) = self.store.split_file(dataset, mode)? else {
            return Ok(Vec::new());
        };
        let prepared = self.store.prepared(dataset)?;
        let mut runs = Vec::new();
        for (arch, id) in networks {
            let t = self.store.plan.train_spec(id).expect("a training");
            runs.push((*arch, self.store.run_folder(t)?.expect("its split exists")));
        }
        let dir = self.store.out.join("figures");
        let label = format!("{dataset}-{}", mode_name(mode));
        let figures = Figures {
            dataset: &prepared.dataset,
            split: &split.split,
            panels: self.store.cfg.panels,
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
}
