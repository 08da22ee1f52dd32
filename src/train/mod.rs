//! Training and model evaluation: `cfra train` and `cfra eval --model`.
//!
//! Loss: smooth L1 (beta 1) per map, weighted 1.2 (Q), 1 (cos), 1 (sin), 1 (width); Adam. Each epoch
//! visits the fold's train samples in an order drawn from (seed, epoch); each example's augmentation from
//! (seed, epoch, sample index); so a run resumed from its `last` checkpoint (saved after every epoch, with
//! the optimiser's moments) ends with the same weights as one that was never interrupted. Validation after
//! every epoch: on the split's `val` set under `strict`, on the test set under the reference protocols (as
//! the reference does, and labelled so in the log and sidecar). `best` is the checkpoint of the best
//! validation accuracy. Every epoch is scored on the test fold, and on the val fold where the split has
//! one, whatever selects, so the summary's [`Selections`] set the test-selected, val-selected and last
//! epochs side by side (model selection is a protocol choice too).
//!
//! An epoch is one pass over the train samples, or, with `batches_per_epoch` = N, the batches the
//! reference scripts (GR-ConvNet's `train_network.py`, GG-CNN's `train_ggcnn.py`) train on in one of their
//! epochs: passes over the train samples, each in a new order, batch after batch (the last batch of a pass
//! holds what is left, as a PyTorch `DataLoader` without `drop_last`), until the N-th batch, which ends the
//! epoch without being trained on: their loop counts a batch before testing `batch_idx >= N`, so an epoch
//! is N - 1 optimiser steps. The summary counts optimiser steps and images seen, so budgets compare
//! across tools. A NaN or infinite loss stops the run with an error; the last good checkpoint stays. The learning rate
//! is constant (the paper's setting) or, with `cosine`, decays as a half cosine from `lr` to 0 over all
//! the run's steps (a function of the step count, so resuming keeps it).
//!
//! A run folder is claimed like any output (`crate::output`): a folder holding a run is continued with
//! `resume` or started again with `overwrite`, never silently replaced. `resume` refuses settings that
//! would change the trajectory (seed, lr, batch, fold, protocol, network, augmentation, schedule, the
//! fold's ids and the annotations' contents), naming each; the number of epochs may grow under a constant
//! rate. Ctrl-C (`crate::interrupt`) stops after the current step and saves `last` there (its sidecar's
//! `partial` says how far into the epoch), from which `resume` continues bit for bit.

pub mod adam;
pub mod examples;
pub mod log;
pub mod settings;

use crate::dataset::split::Split;
use crate::dataset::{Dataset, Sample};
use crate::input::Input;
use crate::loader::checkpoint::{self, Partial, Sidecar};
use crate::lock::Lock;
use crate::metric;
use crate::model::kernels::Kernels;
use crate::model::{cfra, ArchSettings, CfraSettings, GraspNet, NetworkSettings, Variant};
use crate::pipeline::cache::Cache;
use crate::pipeline::{Example, Source, ViewSettings};
use crate::predictor::{batch_tensors, pick, Predictor};
use crate::progress::Progress;
use crate::protocol::Protocol;
use crate::rng::Rng;
use crate::{Error, Result};
use adam::Adam;
use candle_core::Device;
use log::write_log;
pub use log::{read_log, selections, EpochLog, Selected, Selections};
use rayon::prelude::*;
use serde::Serialize;
pub use settings::{RunRecord, TrainSettings};
use std::path::PathBuf;
use std::time::Instant;

/// One training run: its settings (`TrainSettings`, read alike from flags, a `reproduce` configuration
/// and a sidecar's record), the network they give, and where and how this run goes.
#[derive(Debug, Clone)]
pub struct RunSettings {
    pub dataset: PathBuf,
    pub split: PathBuf,
    pub fold: usize,
    /// The network `settings.network()` gives.
    pub config: CfraSettings,
    pub settings: TrainSettings,
    pub variant: Variant,
    pub protocol: Protocol,
    pub out: PathBuf,
    pub resume: bool,
    /// Start again in a folder that holds a run (its run files are removed; nothing else is).
    pub overwrite: bool,
    /// Stop after this many epochs in this invocation (tests of resuming).
    pub stop_after: Option<usize>,
    /// Read the examples from this input cache (`pipeline::cache`) instead of the pictures.
    pub cache: Option<PathBuf>,
}

/// What training reports as it goes: each epoch a stage of its optimiser steps (`Progress`), then the
/// epoch's log row. The command line prints the row as a line; `Quiet` reports nothing.
pub trait Observer: Progress {
    /// An epoch ended: its row of the log, the run's number of epochs, and whether it is the best so far.
    fn on_epoch(&self, _row: &EpochLog, _epochs: usize, _best: bool) {}
}

impl Observer for crate::progress::Quiet {}

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct TrainSummary {
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_val_accuracy: f64,
    pub val_set: String,
    /// What each selection rule picks from the log.
    #[serde(default)]
    pub selections: Selections,
    pub final_loss: f64,
    pub seconds: f64,
    pub parameters: usize,
    /// Optimiser steps and training images the run took (summaries written before these existed: 0).
    #[serde(default)]
    pub steps: u64,
    #[serde(default)]
    pub images_seen: u64,
}

/// One batch of an epoch: which pass over the train samples it belongs to and the span of that pass's
/// order it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannedBatch {
    pub pass: usize,
    pub start: usize,
    pub len: usize,
}

/// The batches of one epoch over `samples` train samples (module doc: one pass, or the reference's
/// `batches_per_epoch` loop, which trains on N - 1 batches).
pub fn epoch_plan(
    samples: usize,
    batch: usize,
    batches_per_epoch: Option<usize>,
) -> Vec<PlannedBatch> {
    let batch = batch.max(1);
    let pass = |p: usize| {
        (0..samples).step_by(batch).map(move |start| PlannedBatch {
            pass: p,
            start,
            len: batch.min(samples - start),
        })
    };
    match batches_per_epoch {
        None => pass(0).collect(),
        Some(_) if samples == 0 => Vec::new(),
        Some(n) => (0..).flat_map(pass).take(n.saturating_sub(1)).collect(),
    }
}

/// The order of the train samples in one pass of an epoch, drawn from (seed, epoch, pass).
pub fn pass_order(samples: usize, seed: u64, epoch: usize, pass: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..samples).collect();
    let mut rng = Rng::new(
        (seed ^ (epoch as u64 + 1).wrapping_mul(0x2545_f491_4f6c_dd1d))
            .wrapping_add((pass as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
    );
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i + 1));
    }
    order
}

pub use crate::model::loss::{loss, loss_with};

/// Checks the settings a run is started with against the stated limits (`crate::limits`).
fn check_settings(cfg: &RunSettings) -> Result<()> {
    use crate::limits::{check_count, MAX_BATCH, MAX_EPOCHS};
    checkpoint::check_config(&cfg.config).map_err(Error::Invalid)?;
    check_count(cfg.settings.batch, MAX_BATCH, "batch")?;
    check_count(cfg.settings.epochs, MAX_EPOCHS, "epochs")?;
    // An infinite rate is let through: it is how the tests make a loss diverge on purpose.
    if cfg.settings.lr.is_nan() || cfg.settings.lr <= 0.0 {
        return Err(Error::Invalid(format!(
            "lr {}: must be positive",
            cfg.settings.lr
        )));
    }
    crate::output::check_not_input(
        ("the run folder", &cfg.out),
        &[("the dataset", &cfg.dataset), ("the split", &cfg.split)],
    )
}

/// A folder that already holds a run is continued (`resume`) or started again (`overwrite`: its run
/// files go, nothing else does); without either it is refused. Stale staging folders and temporary
/// files of a killed run are finished or removed.
fn claim_run_folder(cfg: &RunSettings) -> Result<()> {
    let existing = crate::output::existing_run(&cfg.out);
    if !existing.is_empty() && !cfg.resume {
        if !cfg.overwrite {
            let names: Vec<String> = existing
                .iter()
                .filter_map(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .collect();
            return Err(Error::Invalid(format!(
                "{}: already holds a training run ({}); give `resume` to continue it or \
                 `overwrite` to start it again",
                cfg.out.display(),
                names.join(", ")
            )));
        }
        for path in &existing {
            std::fs::remove_file(path).map_err(|e| Error::io(path, e))?;
        }
        for stem in ["last", "best"] {
            let next = checkpoint::staging(&cfg.out, stem);
            if next.is_dir() {
                std::fs::remove_dir_all(&next).map_err(|e| Error::io(&next, e))?;
            }
        }
    }
    for stem in ["last", "best"] {
        checkpoint::recover(&cfg.out, stem)?;
    }
    crate::files::remove_stale_temporaries(&cfg.out, &crate::output::RUN_FILES)
}

/// Why a run cannot be resumed with `cfg`, naming each setting that differs; `Ok` when it can.
/// The number of epochs may change under a constant learning rate (each epoch's order and augmentation
/// depend on the seed and the epoch alone, so the first N epochs of a longer run are the N epochs of a
/// shorter one), but not below the epochs already done, and not under `cosine`, whose schedule spans
/// the whole run.
fn check_resume(
    side: &Sidecar,
    cfg: &RunSettings,
    split_dataset: &str,
    now: &RunRecord,
) -> std::result::Result<(), String> {
    let Some(then) = &RunRecord::of(side) else {
        return Err(
            "the checkpoint does not record its training settings in this cfra's shape (made by an \
             older cfra); start a new run folder"
                .into(),
        );
    };
    let mut differences = Vec::new();
    let mut differ = |name: &str, was: String, is: String| {
        if was != is {
            differences.push(format!("{name} was {was}, now {is}"));
        }
    };
    differ(
        "preset/network",
        format!("{:?}", side.network.config),
        format!("{:?}", cfg.config),
    );
    differ(
        "variant",
        side.network.variant.name().into(),
        cfg.variant.name().into(),
    );
    differ(
        "protocol",
        side.protocol.name().into(),
        cfg.protocol.name().into(),
    );
    differ("fold", side.fold.to_string(), cfg.fold.to_string());
    let (was, is) = (&then.settings, &now.settings);
    differ("arch", was.arch.to_string(), is.arch.to_string());
    // GR-ConvNet's own sizes; other networks have none, so their values there mean nothing.
    if was.arch == crate::model::Arch::GrConvNet {
        differ(
            "channel_size",
            was.channel_size.to_string(),
            is.channel_size.to_string(),
        );
        differ("dropout", was.dropout.to_string(), is.dropout.to_string());
    }
    differ(
        "input",
        format!("{:?}", was.input),
        format!("{:?}", is.input),
    );
    differ("seed", was.seed.to_string(), is.seed.to_string());
    differ("lr", was.lr.to_string(), is.lr.to_string());
    differ("batch", was.batch.to_string(), is.batch.to_string());
    differ("cosine", was.cosine.to_string(), is.cosine.to_string());
    differ("augment", was.augment.to_string(), is.augment.to_string());
    differ(
        "batches_per_epoch",
        format!("{:?}", was.batches_per_epoch),
        format!("{:?}", is.batches_per_epoch),
    );
    differ(
        "split dataset",
        side.split_dataset.clone(),
        split_dataset.to_string(),
    );
    differ("fold samples", then.fold_ids.clone(), now.fold_ids.clone());
    differ(
        "annotations",
        then.annotations.clone(),
        now.annotations.clone(),
    );
    if was.epochs != is.epochs {
        if was.cosine {
            differences.push(format!(
                "epochs was {}, now {} (the cosine schedule spans the whole run)",
                was.epochs, is.epochs
            ));
        } else if is.epochs < side.epoch {
            differences.push(format!(
                "epochs is {}, but the run has done {} already",
                is.epochs, side.epoch
            ));
        }
    }
    if differences.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{}; resume with the run's settings or start a new run folder",
            differences.join("; ")
        ))
    }
}

/// The lock a training holds on its run folder while it runs (`crate::lock`): of two trainings into one
/// folder, the second waits for the first, then continues the run it made (as `resume` would) or finds
/// it done.
pub const RUN_LOCK: &str = ".cfra-train.lock";

/// Trains a run as `cfg` says, reading its dataset and split from their files.
pub fn train(cfg: &RunSettings, device: &Device, observer: &dyn Observer) -> Result<TrainSummary> {
    check_settings(cfg)?;
    let dataset = Dataset::open(&cfg.dataset, crate::dataset::FormatChoice::Auto)?;
    let split = Split::read(&cfg.split)?;
    train_on(&dataset, &split, cfg, device, observer)
}

/// Takes the run folder's lock, waiting while another process holds it. A run that process made in
/// this new folder meanwhile is continued as `resume` continues one (its settings must be these), or
/// found finished, never started again: then the settings to train with come back beside the lock.
fn lock_run_folder(
    cfg: &RunSettings,
    observer: &dyn Observer,
) -> Result<(Lock, Option<RunSettings>)> {
    let existed = !crate::output::existing_run(&cfg.out).is_empty();
    std::fs::create_dir_all(&cfg.out).map_err(|e| Error::io(&cfg.out, e))?;
    let poll = std::time::Duration::from_millis(500);
    let what = format!("training in {}", cfg.out.display());
    let lock = Lock::wait_for(&cfg.out.join(RUN_LOCK), &what, poll, &|h| {
        observer.note(&format!("waiting for {h}"))
    })?;
    if existed || cfg.resume || crate::output::existing_run(&cfg.out).is_empty() {
        return Ok((lock, None));
    }
    observer.note(&format!(
        "{}: another process trained here meanwhile; continuing its run",
        cfg.out.display()
    ));
    let continued = RunSettings {
        resume: true,
        overwrite: false,
        ..cfg.clone()
    };
    Ok((lock, Some(continued)))
}

/// Trains a run on a dataset and split already read (`cfg.dataset` and `cfg.split` name where they came
/// from). The loop: for each epoch, its order of batches, a step a batch, validation, then the save;
/// Ctrl-C saves a partial epoch after the current step.
pub fn train_on(
    dataset: &Dataset,
    split: &Split,
    cfg: &RunSettings,
    device: &Device,
    observer: &dyn Observer,
) -> Result<TrainSummary> {
    check_settings(cfg)?;
    split.check_dataset(dataset)?;
    let started = Instant::now();
    let (_lock, continued) = lock_run_folder(cfg, observer)?;
    let cfg = continued.as_ref().unwrap_or(cfg);
    let cache = cfg.cache.as_deref().map(Cache::open).transpose()?;
    let mut run = Run::open(dataset, split, cfg, device, cache.as_ref())?;
    let loader = run.loader.clone();
    let end_epoch = cfg.stop_after.map_or(cfg.settings.epochs, |n| {
        (run.start_epoch + n).min(cfg.settings.epochs)
    });
    for epoch in run.start_epoch..end_epoch {
        let t0 = Instant::now();
        observer.start(&format!("epoch {}", epoch + 1), run.plan.len() as u64);
        // A checkpoint taken at Ctrl-C inside this epoch: skip the steps it had done.
        let (done, mut sums) = match run.partial.take() {
            Some(p) => (p.steps, p.sums),
            None => (0, [0f64; 5]),
        };
        observer.advance(done as u64);
        // Each step's samples (indices into the fold's train set), every pass of the epoch reshuffled.
        let mut order = Vec::new();
        let chunks: Vec<(usize, Vec<usize>)> = run
            .plan
            .iter()
            .map(|planned| {
                if planned.start == 0 {
                    order = pass_order(run.train.len(), cfg.settings.seed, epoch, planned.pass);
                }
                let chunk = order[planned.start..planned.start + planned.len].to_vec();
                (planned.pass, chunk)
            })
            .collect();
        // The next step's examples load while this one runs.
        let load = |step: usize| {
            let (pass, chunk) = &chunks[step];
            loader.examples(epoch, *pass, chunk)
        };
        crate::pipeline::one_ahead(done..chunks.len(), load, |step, examples| {
            let value = run.step(epoch, &examples, &mut sums)?;
            if crate::interrupt::requested() {
                observer.finish();
                run.save_partial(epoch, step + 1, sums)?;
                return Err(Error::Interrupted(format!(
                    "Ctrl-C after step {} of epoch {}; {} holds the run up to it",
                    step + 1,
                    epoch + 1,
                    cfg.out.join("last").display()
                )));
            }
            observer.status(&format!("loss {value:.4}"));
            observer.advance(1);
            Ok(())
        })?;
        observer.finish();
        let (val_accuracy, test_accuracy, val_fold_accuracy) = run.validate()?;
        let n = run.images_per_epoch as f64;
        let row = EpochLog {
            epoch: epoch + 1,
            loss: sums[0] / n,
            loss_q: sums[1] / n,
            loss_cos: sums[2] / n,
            loss_sin: sums[3] / n,
            loss_width: sums[4] / n,
            val_accuracy,
            val_set: run.val_set.clone(),
            test_accuracy: Some(test_accuracy),
            val_fold_accuracy,
            seconds: t0.elapsed().as_secs_f64(),
        };
        let is_best = run.save_epoch(row)?;
        observer.on_epoch(
            run.log.last().expect("the row just saved"),
            cfg.settings.epochs,
            is_best,
        );
    }
    Ok(TrainSummary {
        epochs: run.log.len(),
        best_epoch: run.best_epoch,
        best_val_accuracy: run.best_acc.max(0.0),
        val_set: run.val_set.clone(),
        selections: selections(&run.log),
        final_loss: run.log.last().map_or(f64::NAN, |r| r.loss),
        seconds: started.elapsed().as_secs_f64(),
        parameters: cfra::parameter_count(&run.varmap),
        steps: run.adam.step,
        images_seen: (run.log.len() * run.images_per_epoch) as u64,
    })
}

/// The generator of train sample `i` (its index in the fold's train set) in `pass` of `epoch`
/// (0-based): what its augmentation is drawn from (Python's `cfra.torch.GraspDataset` draws the same).
pub fn sample_rng(seed: u64, epoch: usize, pass: usize, i: usize) -> Rng {
    Rng::new(
        seed.wrapping_mul(31)
            .wrapping_add((epoch * 1_000_003 + i) as u64)
            .wrapping_add((pass as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
    )
}

/// What loads a step's examples, apart from the run it feeds, so that the next batch loads while the
/// run steps.
#[derive(Clone)]
struct Loader<'a> {
    dataset: &'a Dataset,
    train: Vec<&'a Sample>,
    input: Input,
    policy: ViewSettings,
    source: Source<'a>,
    seed: u64,
}

impl Loader<'_> {
    /// The (augmented) examples of the train samples `chunk` (indices into the fold's train set) of
    /// `pass` of `epoch`, each drawn from a generator of (seed, epoch, sample, pass).
    fn examples(&self, epoch: usize, pass: usize, chunk: &[usize]) -> Result<Vec<Example>> {
        chunk
            .par_iter()
            .map(|&i| {
                let mut rng = sample_rng(self.seed, epoch, pass, i);
                let sample = self.train[i];
                let policy = &self.policy;
                self.source
                    .load(self.dataset, sample, self.input, policy, Some(&mut rng))
            })
            .collect()
    }
}

/// A run being trained: its data, network, optimiser, log and best epoch so far.
struct Run<'a> {
    cfg: &'a RunSettings,
    device: &'a Device,
    dataset: &'a Dataset,
    split: &'a Split,
    train: Vec<&'a Sample>,
    /// The set epochs are selected on: the test fold, or the val fold under `strict`.
    val_set: String,
    /// Every epoch is also scored on the test fold and, where the split has one, on the val fold, so
    /// the log shows what each selection rule would pick ([`selections`]).
    test: Vec<&'a Sample>,
    val_fold: Vec<&'a Sample>,
    run_record: RunRecord,
    spec: NetworkSettings,
    net: Box<dyn GraspNet>,
    /// How the network's authors train it (its loss and weights).
    recipe: ArchSettings,
    varmap: candle_nn::VarMap,
    adam: Adam,
    /// What loads the train examples (the pictures or an input cache; validation reads the same).
    loader: Loader<'a>,
    plan: Vec<PlannedBatch>,
    images_per_epoch: usize,
    log: Vec<EpochLog>,
    start_epoch: usize,
    best_epoch: usize,
    best_acc: f64,
    partial: Option<Partial>,
}

impl<'a> Run<'a> {
    /// Picks the fold's samples, builds the network and claims the run folder, resuming from `last`
    /// where asked.
    fn open(
        dataset: &'a Dataset,
        split: &'a Split,
        cfg: &'a RunSettings,
        device: &'a Device,
        cache: Option<&'a Cache>,
    ) -> Result<Run<'a>> {
        let fold = split.fold(cfg.fold)?;
        let train = pick(dataset, &fold.train)?;
        let val_set = if !cfg.protocol.selects_on_validation() {
            format!(
                "test ({}: the reference selects epochs on the test set)",
                cfg.protocol
            )
        } else if fold.val.is_empty() {
            return Err(Error::Invalid(format!(
                "{} training selects epochs on the split's val set, which is empty: make the split with a `val_fraction`",
                cfg.protocol
            )));
        } else {
            "val".to_string()
        };
        let test = pick(dataset, &fold.test)?;
        let val_fold = pick(dataset, &fold.val)?;
        if train.is_empty() {
            return Err(Error::Invalid("the fold has no train samples".into()));
        }
        let run_record = RunRecord {
            settings: cfg.settings.clone(),
            fold_ids: crate::dataset::split::fingerprint(
                fold.train
                    .iter()
                    .chain(&fold.val)
                    .chain(&fold.test)
                    .map(String::as_str),
            ),
            annotations: dataset.annotation_fingerprint(),
        };
        let plan = epoch_plan(
            train.len(),
            cfg.settings.batch,
            cfg.settings.batches_per_epoch,
        );
        if plan.is_empty() {
            return Err(Error::Invalid(
                "batches_per_epoch 1 trains on no batch (the reference's epoch of N batches is N - 1 steps)"
                    .into(),
            ));
        }
        let spec = NetworkSettings {
            config: cfg.config.clone(),
            ..cfg
                .settings
                .network_settings(cfg.variant)
                .map_err(Error::Invalid)?
        };
        let (net, varmap) = spec.build(cfg.settings.seed, device)?;
        let recipe = net.arch_settings();
        let adam = Adam::new(&varmap, cfg.settings.lr)?;
        let policy =
            ViewSettings::for_input(&net.network_input(), cfg.protocol, cfg.settings.augment);
        if let Some(cache) = cache {
            let all: Vec<&Sample> = train
                .iter()
                .chain(&test)
                .chain(&val_fold)
                .copied()
                .collect();
            cache.check(dataset, &all, cfg.settings.input, &policy)?;
        }
        let loader = Loader {
            dataset,
            train: train.clone(),
            input: cfg.settings.input,
            policy,
            source: cache.map_or(Source::Files, Source::Cache),
            seed: cfg.settings.seed,
        };
        let mut run = Run {
            cfg,
            device,
            dataset,
            split,
            train,
            val_set,
            test,
            val_fold,
            run_record,
            loader,
            spec,
            net,
            recipe,
            varmap,
            adam,
            images_per_epoch: plan.iter().map(|b| b.len).sum(),
            plan,
            log: Vec::new(),
            start_epoch: 0,
            best_epoch: 0,
            best_acc: f64::NEG_INFINITY,
            partial: None,
        };
        claim_run_folder(cfg)?;
        run.resume()?;
        Ok(run)
    }

    /// Continues from the `last` checkpoint where `resume` is asked and one exists.
    fn resume(&mut self) -> Result<()> {
        let cfg = self.cfg;
        let (last_w, last_o, last_j) = checkpoint::paths(&cfg.out, "last");
        if !(cfg.resume && last_j.is_file()) {
            return Ok(());
        }
        let side = checkpoint::read_sidecar(&last_j)?;
        check_resume(&side, cfg, &self.split.dataset, &self.run_record)
            .map_err(|m| Error::Invalid(format!("{}: cannot resume: {m}", cfg.out.display())))?;
        checkpoint::load_into(&self.varmap, &last_w, self.device)?;
        self.adam.load_state(
            &checkpoint::load_tensors(&last_o, self.device)?,
            side.optimiser_step,
        )?;
        self.start_epoch = side.epoch;
        self.partial = side.partial.clone();
        self.best_epoch = side.best_epoch;
        self.best_acc = side.best_val_accuracy.unwrap_or(f64::NEG_INFINITY);
        // A run stopped (Ctrl-C) inside its first epoch has a `last` checkpoint but no log yet.
        let log = cfg.out.join("log.csv");
        self.log = if self.start_epoch == 0 && !log.exists() {
            Vec::new()
        } else {
            read_log(&log)?
        };
        self.log.retain(|r| r.epoch <= self.start_epoch);
        Ok(())
    }

    /// One optimiser step on a batch of epoch `epoch`: forward, loss (a non-finite one stops the
    /// run), schedule, backward. Adds the batch's losses, weighted by its size, to `sums`; returns the
    /// loss.
    fn step(&mut self, epoch: usize, examples: &[Example], sums: &mut [f64; 5]) -> Result<f64> {
        let cfg = self.cfg;
        let (x, y) = batch_tensors(examples, cfg.settings.input.channels(), self.device)?;
        // The network's noise (GR-ConvNet's dropout) from the seed and the optimiser step, which a
        // resumed run restores.
        let noise =
            Rng::new(cfg.settings.seed ^ self.adam.step.wrapping_mul(0x2545_f491_4f6c_dd1d))
                .next_u64();
        let out = self.net.train_maps(&x, noise)?;
        let recipe = &self.recipe;
        let (total, parts) = loss_with(&out, &y, recipe.loss, recipe.loss_weights, Kernels::Fast)?;
        let value = total.to_scalar::<f32>()? as f64;
        if !value.is_finite() {
            return Err(Error::Invalid(format!(
                "epoch {}: the loss is {value}; stopped (the last good checkpoint is {})",
                epoch + 1,
                checkpoint::paths(&cfg.out, "last").0.display()
            )));
        }
        if cfg.settings.cosine {
            let progress =
                self.adam.step as f64 / (cfg.settings.epochs * self.plan.len()).max(1) as f64;
            self.adam.lr = cfg.settings.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        }
        self.adam.backward_step(&total)?;
        let n = examples.len() as f64;
        sums[0] += value * n;
        for k in 0..4 {
            sums[k + 1] += parts[k].to_scalar::<f32>()? as f64 * n;
        }
        Ok(value)
    }

    /// The accuracy on `samples` under the run's protocol.
    fn accuracy(&self, samples: &[&Sample]) -> Result<f64> {
        let params = self.cfg.protocol.metric();
        let (results, _) = Predictor::new(self.net.as_ref(), self.device)
            .with_source(self.loader.source)
            .evaluate_samples(
                self.dataset,
                samples,
                self.cfg.protocol,
                &params,
                self.cfg.settings.batch,
            )?;
        Ok(metric::summarize(&results).accuracy)
    }

    /// The epoch's accuracies: on the selecting set, on the test fold, and on the val fold where the
    /// split has one (each set scored once).
    fn validate(&self) -> Result<(f64, f64, Option<f64>)> {
        let test = self.accuracy(&self.test)?;
        let val_fold = if self.val_fold.is_empty() {
            None
        } else {
            Some(self.accuracy(&self.val_fold)?)
        };
        let selecting = if self.cfg.protocol.selects_on_validation() {
            val_fold.expect("strict runs are refused without a val fold")
        } else {
            test
        };
        Ok((selecting, test, val_fold))
    }

    /// The sidecar of a checkpoint after `epoch` whole epochs (and `partial` steps of the next).
    fn sidecar(
        &self,
        epoch: usize,
        val_accuracy: Option<f64>,
        train_loss: f64,
        partial: Option<Partial>,
    ) -> Sidecar {
        let cfg = self.cfg;
        Sidecar {
            network: self.spec.clone(),
            protocol: cfg.protocol,
            split_dataset: self.split.dataset.clone(),
            fold: cfg.fold,
            epoch,
            optimiser_step: self.adam.step,
            seed: cfg.settings.seed,
            val_accuracy,
            val_set: self.val_set.clone(),
            best_epoch: self.best_epoch,
            best_val_accuracy: Some(self.best_acc).filter(|a| a.is_finite()),
            train_loss: Some(train_loss),
            run: Some(self.run_record.to_value()),
            partial,
        }
    }

    /// Saves `last` in the middle of `epoch` (0-based), `steps` steps into it (Ctrl-C).
    fn save_partial(&self, epoch: usize, steps: usize, sums: [f64; 5]) -> Result<()> {
        let train_loss = sums[0] / self.images_per_epoch as f64;
        let sidecar = self.sidecar(epoch, None, train_loss, Some(Partial { steps, sums }));
        checkpoint::save(
            &self.cfg.out,
            "last",
            &self.varmap,
            &self.adam.state(),
            &sidecar,
        )
    }

    /// Records a finished epoch: the best so far, the log, and the checkpoints (`best` when it is the
    /// best, `last` always). Returns whether it is the best.
    fn save_epoch(&mut self, row: EpochLog) -> Result<bool> {
        let is_best = row.val_accuracy > self.best_acc;
        if is_best {
            self.best_acc = row.val_accuracy;
            self.best_epoch = row.epoch;
        }
        let sidecar = self.sidecar(row.epoch, Some(row.val_accuracy), row.loss, None);
        self.log.push(row);
        let state = self.adam.state();
        let out = &self.cfg.out;
        if is_best {
            checkpoint::save(out, "best", &self.varmap, &state, &sidecar)?;
        }
        write_log(&out.join("log.csv"), &self.log)?;
        checkpoint::save(out, "last", &self.varmap, &state, &sidecar)?;
        Ok(is_best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(epoch: usize, test: f64, val: Option<f64>) -> EpochLog {
        EpochLog {
            epoch,
            loss: 1.0,
            loss_q: 0.0,
            loss_cos: 0.0,
            loss_sin: 0.0,
            loss_width: 0.0,
            val_accuracy: test,
            val_set: "test".into(),
            test_accuracy: Some(test),
            val_fold_accuracy: val,
            seconds: 0.0,
        }
    }

    #[test]
    fn selections_pick_the_first_best_test_the_first_best_val_and_the_last() {
        let log = [
            row(1, 0.5, Some(0.4)),
            row(2, 0.8, Some(0.6)),
            row(3, 0.7, Some(0.9)),
            row(4, 0.8, Some(0.9)),
            row(5, 0.6, Some(0.5)),
        ];
        let s = selections(&log);
        let picked = |x: &Option<Selected>| x.as_ref().map(|p| (p.epoch, p.test_accuracy));
        assert_eq!(picked(&s.test), Some((2, 0.8)));
        assert_eq!(picked(&s.val), Some((3, 0.7)));
        assert_eq!(picked(&s.last), Some((5, 0.6)));
        let without: Vec<EpochLog> = log
            .iter()
            .map(|r| row(r.epoch, r.val_accuracy, None))
            .collect();
        assert_eq!(selections(&without).val, None);
    }

    #[test]
    fn one_pass_without_batches_per_epoch() {
        let plan = epoch_plan(10, 4, None);
        let lens: Vec<usize> = plan.iter().map(|b| b.len).collect();
        assert_eq!(lens, [4, 4, 2]);
        assert!(plan.iter().all(|b| b.pass == 0));
    }

    #[test]
    fn reference_epoch_trains_n_minus_one_batches_over_reshuffled_passes() {
        // 10 samples, batch 4: a pass is 4 + 4 + 2 (the DataLoader's short last batch). N = 6 trains
        // on 5 batches: one whole pass, then two batches of the next.
        let plan = epoch_plan(10, 4, Some(6));
        let got: Vec<(usize, usize, usize)> =
            plan.iter().map(|b| (b.pass, b.start, b.len)).collect();
        assert_eq!(got, [(0, 0, 4), (0, 4, 4), (0, 8, 2), (1, 0, 4), (1, 4, 4)]);
        assert_eq!(epoch_plan(10, 4, Some(1)), Vec::new());
        assert_eq!(epoch_plan(0, 4, Some(5)), Vec::new());
        // Cornell's ~797 train images at batch 8 and the reference's 1000: 999 steps an epoch.
        assert_eq!(epoch_plan(797, 8, Some(1000)).len(), 999);
    }

    #[test]
    fn passes_are_reshuffled_permutations() {
        let a = pass_order(50, 7, 3, 0);
        let b = pass_order(50, 7, 3, 1);
        assert_ne!(a, b);
        let mut sorted = b.clone();
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
    }
}
