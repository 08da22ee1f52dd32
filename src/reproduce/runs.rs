//! What the reproduction's stages make and read: a dataset prepared once ([`Prepared`]: its folder,
//! generated where the configuration asks for synthetic data, and read), its split files
//! ([`SplitFile`]), and [`Run`]s: one network, one variant, one budget trained on one fold of one split
//! (a `train` or `ablate` stage), then evaluated under both protocols (`best` under `compat`, `last`
//! under `strict`: an `eval` stage). A run is one folder named by a hash of everything that decides its
//! result ([`Run::folder`]); a finished one (its `summary.json`, its `eval-<protocol>.json`) is reused
//! and an interrupted training resumes from its `last` checkpoint. A [`Trainer`] carries what runs are
//! trained and evaluated with: where run folders go, the device, the observer.

use super::config::{mode_name, DatasetSettings};
use crate::clock::utc_time;
use crate::dataset::split::{self, Split, SplitMode, SplitSettings};
use crate::dataset::synth::{self, Layout, SynthSettings};
use crate::dataset::Dataset;
use crate::files::{read_json, write_json};
use crate::loader::{self, checkpoint, Request};
use crate::model::{Arch, GraspNet, Variant};
use crate::protocol::Protocol;
use crate::train::{self, RunSettings, TrainSettings, TrainSummary};
use crate::{Error, Result};
use candle_core::Device;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Whether a dataset is real or generated here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DataKind {
    Real,
    Synthetic,
}

/// What a row says of the data it was measured on.
#[derive(Debug, Clone)]
pub struct DataInfo {
    pub kind: DataKind,
    pub fingerprint: String,
}

impl DataInfo {
    pub fn of(dataset: &Dataset, kind: DataKind) -> Self {
        DataInfo {
            kind,
            fingerprint: dataset.annotation_fingerprint(),
        }
    }
}

/// A dataset ready for runs: its name in the tables, its folder, its samples, and what rows say of
/// it.
pub struct Prepared {
    pub name: String,
    pub dir: PathBuf,
    pub dataset: Dataset,
    pub data: DataInfo,
}

impl Prepared {
    /// The dataset at `dir`, read through the reproduction's index folder ([`index_settings`]).
    pub fn open(name: &str, dir: PathBuf, kind: DataKind, out: &Path) -> Result<Prepared> {
        let (dataset, _) = crate::dataset::index::open(
            &dir,
            crate::dataset::FormatChoice::Auto,
            &index_settings(out),
        )?;
        let data = DataInfo::of(&dataset, kind);
        Ok(Prepared {
            name: name.to_string(),
            dir,
            dataset,
            data,
        })
    }
}

/// Where a reproduction keeps its datasets' indexes: `OUT/index/`, for every dataset whatever its size,
/// so stage processes and `--plan` / `--status` read one file a dataset (`CFRA_INDEX=off` turns it off).
pub fn index_settings(out: &Path) -> crate::dataset::index::IndexSettings {
    use crate::dataset::index::{IndexSettings, Place};
    let mut settings = IndexSettings::in_folder(&out.join("index"));
    settings.min_files = 0;
    if IndexSettings::from_env().place == Place::Off {
        settings.place = Place::Off;
    }
    settings
}

/// A split file of a prepared dataset, and the fold its runs train on.
pub struct SplitFile {
    pub path: PathBuf,
    pub split: Split,
    pub fold: usize,
}

impl SplitFile {
    pub fn mode(&self) -> SplitMode {
        self.split.mode
    }
}

/// One network trained on one fold of a split, and its two evaluations: what a `train` or `ablate`
/// stage makes and its `eval` stage scores.
pub struct Run<'a> {
    pub dataset: &'a Prepared,
    pub split: &'a SplitFile,
    /// CFRA's ablation variant (`full` for every other network).
    pub variant: Variant,
    /// The network (`settings.arch`) and its budget (epochs, batches an epoch) with every other
    /// setting of the training.
    pub settings: TrainSettings,
    /// The start of its run folder's name (`cornell-image-wise`, `cornell-image-wise-grconvnet`).
    pub label: String,
}

/// A trained and evaluated run: its training summary and its two evaluations.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluated {
    pub run: PathBuf,
    pub train: TrainSummary,
    pub compat: Evaluation,
    pub strict: Evaluation,
    /// The `best` checkpoint under every protocol (`eval-protocols.json`).
    pub protocols: ProtocolScores,
}

/// What a run is scored on and where its evaluation is kept.
struct Scored<'a> {
    dataset: &'a Dataset,
    ids: &'a [String],
    path: PathBuf,
}

/// A run evaluated on another dataset (a `cross-` stage).
#[derive(Debug, Clone)]
pub struct CrossEvaluated {
    pub compat: Evaluation,
    pub strict: Evaluation,
}

/// One checkpoint's test accuracy under every protocol, from one pass a view
/// (`Predictor::evaluate_protocols`), and how many images each pair of protocols decides apart.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProtocolScores {
    pub checkpoint: String,
    pub accuracies: Vec<ProtocolAccuracy>,
    /// Highest minus lowest accuracy (0 to 1).
    pub spread: f64,
    pub changes: Vec<crate::eval::DecisionChanges>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProtocolAccuracy {
    pub protocol: Protocol,
    pub accuracy: f64,
    pub correct: usize,
    pub images: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    pub protocol: Protocol,
    pub checkpoint: String,
    pub summary: crate::metric::Summary,
    pub network_ms_per_image: f64,
    pub end_to_end_ms_per_image: f64,
    /// When the evaluation was computed (UTC; its file's time), set when it is read.
    #[serde(default, skip)]
    pub computed_at: Option<String>,
}

/// Everything that decides a run's result (its key): the data (sample ids and annotation
/// contents), the split, the settings, and the build of the tool (version and git commit), so an upgrade
/// or an edited annotation never reuses an old number.
#[derive(Debug, Clone, Serialize)]
struct RunKey<'a> {
    dataset: &'a str,
    annotations: String,
    build: String,
    split: &'a str,
    fold: usize,
    variant: Variant,
    settings: &'a TrainSettings,
}

fn run_hash(key: &RunKey) -> String {
    let json = serde_json::to_string(key).expect("run keys serialise");
    split::fingerprint(std::iter::once(json.as_str()))
}

impl Run<'_> {
    /// The network it trains.
    pub fn network(&self) -> Arch {
        self.settings.arch
    }

    /// Its folder under `runs`: `<label>-<variant>-<hash of its key>`.
    pub fn folder(&self, runs: &Path) -> Result<PathBuf> {
        let fold_ids = self.split.split.fold(self.split.fold)?;
        let split_id = split::fingerprint(
            fold_ids
                .train
                .iter()
                .chain(&fold_ids.test)
                .map(String::as_str),
        );
        let key = RunKey {
            dataset: &self.split.split.dataset,
            annotations: self.dataset.data.fingerprint.clone(),
            build: crate::build_id(),
            split: &split_id,
            fold: self.split.fold,
            variant: self.variant,
            settings: &self.settings,
        };
        let name = format!("{}-{}-{}", self.label, self.variant.name(), run_hash(&key));
        Ok(runs.join(name))
    }
}

/// What runs are trained and evaluated with.
pub struct Trainer<'a> {
    /// The folder the run folders go in.
    pub runs: PathBuf,
    pub device: &'a Device,
    pub observer: &'a dyn train::Observer,
}

impl Trainer<'_> {
    /// Trains (or reuses, or resumes) a run, then evaluates it under both protocols.
    pub fn train_and_evaluate(&self, run: &Run) -> Result<Evaluated> {
        self.train(run)?;
        self.evaluate_both(run)
    }

    /// Trains a run into its folder, or reuses the finished run there (its `summary.json`), or
    /// resumes the interrupted one.
    pub fn train(&self, run: &Run) -> Result<TrainSummary> {
        let (settings, variant) = (&run.settings, run.variant);
        if crate::interrupt::requested() {
            return Err(Error::Interrupted(format!(
                "before training {}-{}; every finished stage is kept",
                run.label,
                variant.name()
            )));
        }
        if run.network() != Arch::Cfra && variant != Variant::Full {
            return Err(Error::Invalid(format!(
                "`arch` is {}: the ablation variants are CFRA's",
                settings.arch
            )));
        }
        let folder = run.folder(&self.runs)?;
        let summary_path = folder.join("summary.json");
        if summary_path.is_file() {
            self.observer.note(&format!("reusing {}", folder.display()));
            return read_json(&summary_path);
        }
        let config = settings.network().map_err(Error::Invalid)?;
        let note = format!("training {} -> {}", variant.name(), folder.display());
        self.observer.note(&note);
        let cfg = RunSettings {
            dataset: run.dataset.dir.clone(),
            split: run.split.path.clone(),
            fold: run.split.fold,
            config,
            settings: settings.clone(),
            variant,
            protocol: Protocol::GrConvNet,
            out: folder.clone(),
            resume: true,
            overwrite: false,
            stop_after: None,
            cache: None,
        };
        let dataset = &run.dataset.dataset;
        let s = train::train_on(dataset, &run.split.split, &cfg, self.device, self.observer)?;
        write_json(&summary_path, &s)?;
        Ok(s)
    }

    /// A trained run's evaluations under both protocols (computed once, then read back).
    pub fn evaluate_both(&self, run: &Run) -> Result<Evaluated> {
        let folder = run.folder(&self.runs)?;
        Ok(Evaluated {
            train: read_json(&folder.join("summary.json"))?,
            compat: self.evaluate(run, &folder, Protocol::GrConvNet, "best")?,
            strict: self.evaluate(run, &folder, Protocol::Strict, "last")?,
            protocols: self.evaluate_protocols(run, &folder, "best")?,
            run: folder,
        })
    }

    /// The evaluation of a run's checkpoint `stem` under `protocol` on its fold's test images (read
    /// back when it was made).
    fn evaluate(
        &self,
        run: &Run,
        folder: &Path,
        protocol: Protocol,
        stem: &str,
    ) -> Result<Evaluation> {
        let fold = run.split.split.fold(run.split.fold)?;
        let on = Scored {
            dataset: &run.dataset.dataset,
            ids: &fold.test,
            path: eval_file(folder, protocol),
        };
        self.evaluate_at(run, folder, protocol, stem, on)
    }

    /// CFRA's run evaluated on every sample of another dataset, `best` under grconvnet and `last`
    /// under strict (`cross-<dataset>-<protocol>.json` in the run folder; read back when made).
    pub fn evaluate_on(&self, run: &Run, target: &Prepared) -> Result<CrossEvaluated> {
        let folder = run.folder(&self.runs)?;
        let ids: Vec<String> = target
            .dataset
            .samples
            .iter()
            .map(|s| s.id.clone())
            .collect();
        let scored = |protocol: Protocol, stem: &str| {
            let on = Scored {
                dataset: &target.dataset,
                ids: &ids,
                path: cross_file(&folder, &target.name, protocol),
            };
            self.evaluate_at(run, &folder, protocol, stem, on)
        };
        Ok(CrossEvaluated {
            compat: scored(Protocol::GrConvNet, "best")?,
            strict: scored(Protocol::Strict, "last")?,
        })
    }

    fn evaluate_at(
        &self,
        run: &Run,
        folder: &Path,
        protocol: Protocol,
        stem: &str,
        on: Scored,
    ) -> Result<Evaluation> {
        let path = on.path;
        let computed = |mut e: Evaluation| {
            e.computed_at = std::fs::metadata(&path)
                .and_then(|m| m.modified())
                .ok()
                .map(utc_time);
            e
        };
        if path.is_file() {
            return Ok(computed(read_json(&path)?));
        }
        if crate::interrupt::requested() {
            return Err(Error::Interrupted(format!(
                "before evaluating {}; the trained run is kept",
                folder.display()
            )));
        }
        let net = load_checkpoint(folder, stem, self.device)?;
        let config = crate::eval::EvalSettings::new(protocol);
        let (report, _) = crate::predictor::Predictor::new(net.as_ref(), self.device).evaluate(
            on.dataset,
            on.ids,
            &config,
            run.settings.batch,
        )?;
        let timing = report.timing.clone().expect("a model evaluation is timed");
        let e = Evaluation {
            protocol,
            checkpoint: stem.to_string(),
            summary: report.summary(),
            network_ms_per_image: timing.network_ms_per_image,
            end_to_end_ms_per_image: timing.end_to_end_ms_per_image,
            computed_at: None,
        };
        write_json(&path, &e)?;
        Ok(computed(e))
    }

    /// The evaluation of a run's checkpoint `stem` under every protocol (read back when it was made).
    fn evaluate_protocols(&self, run: &Run, folder: &Path, stem: &str) -> Result<ProtocolScores> {
        let path = protocols_file(folder);
        if path.is_file() {
            return read_json(&path);
        }
        if crate::interrupt::requested() {
            return Err(Error::Interrupted(format!(
                "before evaluating {} under every protocol; the trained run is kept",
                folder.display()
            )));
        }
        let net = load_checkpoint(folder, stem, self.device)?;
        let configs: Vec<_> = crate::protocol::ALL
            .iter()
            .map(|&p| crate::eval::EvalSettings::new(p))
            .collect();
        let fold = run.split.split.fold(run.split.fold)?;
        let scored = crate::predictor::Predictor::new(net.as_ref(), self.device)
            .evaluate_protocols(
                &run.dataset.dataset,
                &fold.test,
                &configs,
                run.settings.batch,
            )?;
        let comparison = crate::eval::Comparison::new(scored);
        let scores = ProtocolScores {
            checkpoint: stem.to_string(),
            accuracies: comparison
                .reports
                .iter()
                .map(|r| ProtocolAccuracy {
                    protocol: r.protocol,
                    accuracy: r.accuracy,
                    correct: r.correct,
                    images: r.images,
                })
                .collect(),
            spread: comparison.spread,
            changes: comparison.changes,
        };
        write_json(&path, &scores)?;
        Ok(scores)
    }
}

/// A run folder's evaluation under every protocol.
pub fn protocols_file(run: &Path) -> PathBuf {
    run.join("eval-protocols.json")
}

/// The files an evaluated run folder holds: its evaluations under `grconvnet` and `strict`, and
/// under every protocol.
pub fn eval_files(run: &Path) -> [PathBuf; 3] {
    [
        eval_file(run, Protocol::GrConvNet),
        eval_file(run, Protocol::Strict),
        protocols_file(run),
    ]
}

/// A run folder's evaluation on every sample of dataset `name` under `protocol` (a `cross-` stage's).
pub fn cross_file(run: &Path, name: &str, protocol: Protocol) -> PathBuf {
    run.join(format!("cross-{name}-{}.json", protocol.name()))
}

/// A run folder's evaluation under `protocol` (`eval-grconvnet.json`, `eval-strict.json`).
pub fn eval_file(run: &Path, protocol: Protocol) -> PathBuf {
    run.join(format!("eval-{}.json", protocol.name()))
}

/// The network of a run folder's checkpoint `stem`, through the one loader.
pub fn load_checkpoint(run: &Path, stem: &str, device: &Device) -> Result<Box<dyn GraspNet>> {
    let (weights, _, _) = checkpoint::paths(run, stem);
    Ok(loader::load(&weights, &Request::default(), device)?.net)
}

/// Materialises a configured dataset: its folder (generating a synthetic one once).
pub fn dataset_folder(
    name: &str,
    settings: &DatasetSettings,
    base: &Path,
    out: &Path,
    overwrite: bool,
    observer: &dyn train::Observer,
) -> Result<PathBuf> {
    match (&settings.path, &settings.synthetic) {
        (Some(p), None) => Ok(if p.is_absolute() {
            p.clone()
        } else {
            base.join(p)
        }),
        (None, Some(s)) => {
            let dir = out.join("data").join(name);
            let marker = dir.join(".complete.json");
            let layout: Layout = name.parse().map_err(|_| {
                Error::Invalid(format!(
                    "[{name}]: no synthetic layout of that name (cfra synth --layout lists them)"
                ))
            })?;
            let wanted = serde_json::json!({"layout": name, "images": s.images, "seed": s.seed});
            let done = marker.is_file()
                && read_json::<serde_json::Value>(&marker).ok().as_ref() == Some(&wanted);
            if !done {
                // Only a folder this tool generated is replaced; anything else in the way (a real
                // dataset kept at OUT_DIR/data/<name>, say) is an error unless --overwrite.
                crate::output::remove_owned(&dir, "synth", overwrite)?;
                observer.note(&format!(
                    "generating {} synthetic {name} images in {}",
                    s.images,
                    dir.display()
                ));
                synth::generate_into(
                    &dir,
                    &SynthSettings {
                        layout,
                        images: s.images,
                        seed: s.seed,
                        point_clouds: false,
                        annotations_only: false,
                    },
                    false,
                    observer,
                )?;
                write_json(&marker, &wanted)?;
            }
            Ok(dir)
        }
        _ => Err(Error::Invalid(format!(
            "[{name}]: give exactly one of `path` and `synthetic`"
        ))),
    }
}

/// Makes (or re-makes: splits are deterministic) a split file.
pub fn make_split_file(
    prepared: &Prepared,
    mode: SplitMode,
    settings: &DatasetSettings,
    out: &Path,
) -> Result<Option<SplitFile>> {
    let (dataset, name) = (&prepared.dataset, &prepared.name);
    if mode == SplitMode::Official {
        let (s, _) =
            crate::dataset::official::official_split(dataset, None, settings.val_fraction)?;
        return write_split_file(s, name, mode, out).map(Some);
    }
    let objects = if mode == SplitMode::ObjectWise {
        let map = split::find_object_map(dataset, None)?;
        if map.is_none() && dataset.samples.iter().any(|s| s.object.is_none()) {
            return Ok(None);
        }
        map
    } else {
        None
    };
    let cfg = SplitSettings {
        mode,
        folds: 1,
        seed: settings.split_seed,
        test_fraction: settings.test_fraction,
        val_fraction: settings.val_fraction,
    };
    let s = split::make_split(dataset, objects.as_ref(), &cfg)?;
    write_split_file(s, name, mode, out).map(Some)
}

/// Writes a reproduction's split file `splits/<dataset>-<mode>.json`.
fn write_split_file(s: split::Split, name: &str, mode: SplitMode, out: &Path) -> Result<SplitFile> {
    let path = out
        .join("splits")
        .join(format!("{name}-{}.json", mode_name(mode)));
    std::fs::create_dir_all(path.parent().expect("a parent")).map_err(|e| Error::io(&path, e))?;
    s.write(&path)?;
    Ok(SplitFile {
        path,
        split: s,
        fold: 0,
    })
}
