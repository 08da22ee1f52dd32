//! `cfra reproduce` and `cfra ablate`: the paper's Tables I-III from one command.
//!
//! A configuration ([`ReproConfig`], TOML) names the datasets (a path, or a synthetic one generated
//! here), the splits to make, the training settings and the ablation. Each dataset's splits are made
//! (image-wise, sequential, object-wise where object ids exist), the full model is trained on each, then
//! evaluated twice:
//! - `compat`: the `best` checkpoint, which (as the reference does) is the epoch with the best accuracy on
//!   the test set itself, with label-centred crops, raster IoU and the reference's decoding;
//! - `strict`: the `last` checkpoint (no epoch is chosen on the test set), centre crops, exact IoU and the
//!   corrected decoding.
//!
//! Both come from one training, so the two rows of a table differ only by the protocol. The ablation
//! trains the four variants with the same data, seeds and budget. Every stage lives in a folder named by a
//! hash of its configuration (`runs/<dataset>-<split>-<variant>-<hash>`): a finished stage (its
//! `summary.json`, its `eval-<protocol>.json`) is reused, an interrupted training resumes from its `last`
//! checkpoint. `report.md` (tables with the paper's values beside ours, figures) and `results.json`
//! (every number of the report) are written at the end.

pub mod paper;
pub mod report;

use crate::dataset::split::{self, Split, SplitConfig, SplitMode};
use crate::dataset::synth::{self, Layout, SynthConfig};
use crate::dataset::{Dataset, Format};
use crate::model::checkpoint;
use crate::model::{Arch, Variant};
use crate::train::{self, TrainConfig, TrainSummary};
use crate::{Error, Protocol, Result};
use candle_core::Device;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The embedded default: generated Cornell- and Jacquard-layout data at a scale that runs in minutes.
pub const QUICK: &str = include_str!("../../configs/quick.toml");

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReproConfig {
    #[serde(default = "default_name")]
    pub name: String,
    #[serde(default)]
    pub train: TrainSettings,
    pub cornell: Option<DatasetSettings>,
    pub jacquard: Option<DatasetSettings>,
    /// A multi-object set (Table I's layout, reported as its own rows).
    pub clutter: Option<DatasetSettings>,
    #[serde(default)]
    pub ablation: AblationSettings,
    /// Networks trained and evaluated beside CFRA on every split of Tables I and II, with the same data,
    /// split, budget and protocol (`["grconvnet"]`).
    #[serde(default)]
    pub baselines: Vec<Arch>,
    /// Test images in each dataset's figure of sample panels.
    #[serde(default = "default_panels")]
    pub panels: usize,
}

fn default_name() -> String {
    "reproduction".into()
}
fn default_panels() -> usize {
    4
}

pub use crate::train::TrainSettings;

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSettings {
    /// The dataset's folder (relative paths are taken from the configuration file's folder).
    pub path: Option<PathBuf>,
    /// Generate the dataset instead (into `OUT_DIR/data/<name>`).
    pub synthetic: Option<SyntheticSettings>,
    /// Splits to make and train on: a mode, or `{ mode = "...", epochs = N }` with its own budget.
    #[serde(default = "default_splits")]
    pub splits: Vec<SplitEntry>,
    #[serde(default = "default_test_fraction")]
    pub test_fraction: f64,
    #[serde(default)]
    pub split_seed: u32,
    /// Overrides of `[train]` for this dataset.
    pub epochs: Option<usize>,
    pub batch: Option<usize>,
    pub input_size: Option<usize>,
    pub lr: Option<f64>,
    /// Training augmentation for this dataset (the paper augments Cornell, not Jacquard).
    pub augment: Option<bool>,
    pub batches_per_epoch: Option<usize>,
}

fn default_splits() -> Vec<SplitEntry> {
    vec![
        SplitEntry::Mode(SplitMode::ImageWise),
        SplitEntry::Mode(SplitMode::ObjectWise),
    ]
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SplitEntry {
    Mode(SplitMode),
    Detailed {
        mode: SplitMode,
        epochs: Option<usize>,
    },
}

impl SplitEntry {
    pub fn mode(&self) -> SplitMode {
        match self {
            SplitEntry::Mode(m) | SplitEntry::Detailed { mode: m, .. } => *m,
        }
    }
    fn epochs(&self) -> Option<usize> {
        match self {
            SplitEntry::Mode(_) => None,
            SplitEntry::Detailed { epochs, .. } => *epochs,
        }
    }
}
fn default_test_fraction() -> f64 {
    0.1
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyntheticSettings {
    pub images: usize,
    #[serde(default)]
    pub seed: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AblationSettings {
    /// Datasets the ablation runs on (those configured).
    pub datasets: Vec<String>,
    /// The split of every dataset's ablation; default: the one matching the paper's (Cornell: its OW,
    /// our `sequential`; Jacquard: `image-wise`; `paper::ablation_split`).
    pub split: Option<SplitMode>,
    /// The budget of every variant (default: the dataset's epochs).
    pub epochs: Option<usize>,
}

impl Default for AblationSettings {
    fn default() -> Self {
        AblationSettings {
            datasets: vec!["cornell".into(), "jacquard".into()],
            split: None,
            epochs: None,
        }
    }
}

impl ReproConfig {
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        toml::from_str(text)
            .map_err(|e| {
                let line = e
                    .span()
                    .map(|s| text[..s.start].lines().count().max(1))
                    .unwrap_or(0);
                Error::parse(origin, line, e.message().to_string())
            })
            .and_then(|cfg: ReproConfig| {
                let problem = if cfg.train.arch != Arch::Cfra {
                    Some("`train.arch`: the tables' network is CFRA; list others in `baselines`")
                } else if cfg.baselines.contains(&Arch::Cfra) {
                    Some("`baselines`: CFRA is the tables' own network, not a baseline")
                } else {
                    None
                };
                match problem {
                    Some(p) => Err(Error::format(origin, p)),
                    None => Ok(cfg),
                }
            })
    }

    /// The configured datasets by name, in table order.
    pub fn datasets(&self) -> Vec<(&'static str, &DatasetSettings)> {
        [
            ("cornell", &self.cornell),
            ("jacquard", &self.jacquard),
            ("clutter", &self.clutter),
        ]
        .into_iter()
        .filter_map(|(n, d)| d.as_ref().map(|d| (n, d)))
        .collect()
    }
}

/// One number of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    pub table: String,
    pub dataset: String,
    pub split: String,
    /// The network (`cfra`, or a baseline such as `grconvnet`; rows of older reports: `cfra`).
    #[serde(default)]
    pub network: Arch,
    pub protocol: String,
    pub variant: String,
    pub accuracy: f64,
    pub ms_per_image: f64,
    pub paper_accuracy: Option<f64>,
    pub paper_ms: Option<f64>,
    /// Where `paper_accuracy` comes from: "Table I, CFRA (ours), OW".
    pub paper_source: Option<String>,
    /// The row measures a setting the paper did not (our true object-wise split).
    pub beyond_paper: bool,
    /// "real" or "synthetic" (generated by `cfra synth`), and the annotations' fingerprint.
    pub data: DataKind,
    pub dataset_fingerprint: String,
    /// Optimiser steps and training images of the run (0 for runs made before they were counted).
    pub steps: u64,
    pub images_seen: u64,
    /// Accuracy at IoU 0.25, 0.30, 0.35, 0.40.
    pub sweep: Vec<f64>,
    pub test_images: usize,
    pub parameters: usize,
    pub epochs: usize,
    /// The run folder the row was measured from.
    pub run: String,
    /// When the number was computed, if it was taken from the cache of an earlier run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cached: Option<String>,
}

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

/// A trained and evaluated configuration: its summary and its two evaluations.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluated {
    pub run: PathBuf,
    pub train: TrainSummary,
    pub compat: Evaluation,
    pub strict: Evaluation,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    pub protocol: Protocol,
    pub checkpoint: String,
    pub summary: crate::metric::Summary,
    pub network_ms_per_image: f64,
    pub end_to_end_ms_per_image: f64,
    /// Set when the evaluation was read from the cache: when it was computed (UTC).
    #[serde(default, skip)]
    pub cached_at: Option<String>,
}

/// Everything that decides a training's result (its stage key): the data (sample ids and annotation
/// contents), the split, the settings, and the build of the tool (version and git commit), so an upgrade
/// or an edited annotation never reuses an old number.
#[derive(Debug, Clone, Serialize)]
struct StageKey<'a> {
    dataset: &'a str,
    annotations: String,
    build: String,
    split: &'a str,
    fold: usize,
    variant: Variant,
    settings: &'a TrainSettings,
}

fn stage_hash(key: &StageKey) -> String {
    let json = serde_json::to_string(key).expect("stage keys serialise");
    split::fingerprint(std::iter::once(json.as_str()))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let bytes = crate::error::read_file(path)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::parse(path, e.line(), e.to_string()))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("serialisable");
    crate::error::write_atomic(path, text.as_bytes())
}

/// Trains (or reuses, or resumes) one variant on one fold, then evaluates it under both protocols.
#[allow(clippy::too_many_arguments)]
pub fn train_and_evaluate(
    dataset_dir: &Path,
    dataset: &Dataset,
    split_path: &Path,
    split: &Split,
    fold: usize,
    variant: Variant,
    settings: &TrainSettings,
    runs: &Path,
    label: &str,
    device: &Device,
    observer: &dyn train::Observer,
) -> Result<Evaluated> {
    if crate::interrupt::requested() {
        return Err(Error::Interrupted(format!(
            "before the stage {label}-{}; every finished stage is kept",
            variant.name()
        )));
    }
    if settings.arch != Arch::Cfra && variant != Variant::Full {
        return Err(Error::Invalid(format!(
            "`arch` is {}: the ablation variants are CFRA's",
            settings.arch
        )));
    }
    let fold_ids = split.fold(fold)?;
    let split_id = split::fingerprint(
        fold_ids
            .train
            .iter()
            .chain(&fold_ids.test)
            .map(String::as_str),
    );
    let key = StageKey {
        dataset: &split.dataset,
        annotations: dataset.annotation_fingerprint(),
        build: crate::build_id(),
        split: &split_id,
        fold,
        variant,
        settings,
    };
    let run = runs.join(format!("{label}-{}-{}", variant.name(), stage_hash(&key)));
    let summary_path = run.join("summary.json");
    let summary: TrainSummary = if summary_path.is_file() {
        observer.note(&format!("reusing {}", run.display()));
        read_json(&summary_path)?
    } else {
        let config = settings.network().map_err(Error::Invalid)?;
        observer.note(&format!("training {} -> {}", variant.name(), run.display()));
        let cfg = TrainConfig {
            dataset: dataset_dir.to_path_buf(),
            split: split_path.to_path_buf(),
            fold,
            config,
            settings: settings.clone(),
            variant,
            protocol: Protocol::Compat,
            out: run.clone(),
            resume: true,
            overwrite: false,
            stop_after: None,
            cache: None,
        };
        let s = train::train_on(dataset, split, &cfg, device, observer)?;
        write_json(&summary_path, &s)?;
        s
    };
    let evaluate = |protocol: Protocol, stem: &str| -> Result<Evaluation> {
        let path = run.join(format!("eval-{}.json", protocol.name()));
        if path.is_file() {
            let mut cached: Evaluation = read_json(&path)?;
            cached.cached_at = std::fs::metadata(&path)
                .and_then(|m| m.modified())
                .ok()
                .map(utc_time);
            return Ok(cached);
        }
        if crate::interrupt::requested() {
            return Err(Error::Interrupted(format!(
                "before evaluating {}; the trained run is kept",
                run.display()
            )));
        }
        let (w, _, _) = checkpoint::paths(&run, stem);
        let (net, _) = checkpoint::load_model(&w, device)?;
        let config = crate::eval::EvalConfig::new(protocol);
        let (report, _) = crate::predictor::Predictor::new(net.as_ref(), device).evaluate(
            dataset,
            &fold_ids.test,
            &config,
            settings.batch,
        )?;
        let timing = report.timing.clone().expect("a model evaluation is timed");
        let e = Evaluation {
            protocol,
            checkpoint: stem.to_string(),
            summary: report.summary(),
            network_ms_per_image: timing.network_ms_per_image,
            end_to_end_ms_per_image: timing.end_to_end_ms_per_image,
            cached_at: None,
        };
        write_json(&path, &e)?;
        Ok(e)
    };
    Ok(Evaluated {
        compat: evaluate(Protocol::Compat, "best")?,
        strict: evaluate(Protocol::Strict, "last")?,
        run,
        train: summary,
    })
}

/// A time as `2026-12-16 07:40 UTC` (days to a civil date by Howard Hinnant's algorithm).
pub fn utc_time(t: std::time::SystemTime) -> String {
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60
    )
}

/// The dataset name the paper's columns use for a layout (the format's own name).
pub fn paper_dataset(format: Format) -> &'static str {
    format.name()
}

/// Table III's rows (both protocols) of an ablation on one dataset.
pub fn ablation_rows(
    dataset: &str,
    split: &str,
    data: &DataInfo,
    results: &[(Variant, Evaluated)],
) -> Vec<Row> {
    results
        .iter()
        .flat_map(|(v, e)| {
            let cx = report::RowContext {
                table: "III",
                dataset,
                split,
                network: Arch::Cfra,
                variant: v.name(),
                data,
                paper_accuracy: paper::ablation(dataset, split, v.name()),
                paper_ms: paper::ablation_ms(v.name()),
            };
            report::rows_of(&cx, e)
        })
        .collect()
}

/// Materialises a configured dataset: its folder (generating a synthetic one once).
fn dataset_folder(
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
            let layout = match name {
                "jacquard" => Layout::Jacquard,
                "cornell" => Layout::Cornell,
                other => {
                    return Err(Error::Invalid(format!(
                        "[{other}]: synthetic data exists for cornell and jacquard only"
                    )))
                }
            };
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
                    &SynthConfig {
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
fn make_split_file(
    dataset: &Dataset,
    name: &str,
    mode: SplitMode,
    settings: &DatasetSettings,
    out: &Path,
) -> Result<Option<(PathBuf, Split)>> {
    let objects = if mode == SplitMode::ObjectWise {
        let map = split::find_object_map(dataset, None)?;
        if map.is_none() && dataset.samples.iter().any(|s| s.object.is_none()) {
            return Ok(None);
        }
        map
    } else {
        None
    };
    let cfg = SplitConfig {
        mode,
        folds: 1,
        seed: settings.split_seed,
        test_fraction: settings.test_fraction,
        val_fraction: None,
    };
    let s = split::make_split(dataset, objects.as_ref(), &cfg)?;
    let path = out
        .join("splits")
        .join(format!("{name}-{}.json", mode_name(mode)));
    std::fs::create_dir_all(path.parent().expect("a parent")).map_err(|e| Error::io(&path, e))?;
    s.write(&path)?;
    Ok(Some((path, s)))
}

pub fn mode_name(mode: SplitMode) -> &'static str {
    match mode {
        SplitMode::ImageWise => "image-wise",
        SplitMode::Sequential => "sequential",
        SplitMode::ObjectWise => "object-wise",
    }
}

/// The settings of a dataset: `[train]` with the dataset's overrides.
fn settings_for(base: &TrainSettings, d: &DatasetSettings) -> TrainSettings {
    TrainSettings {
        epochs: d.epochs.unwrap_or(base.epochs),
        batch: d.batch.unwrap_or(base.batch),
        input_size: d.input_size.or(base.input_size),
        lr: d.lr.unwrap_or(base.lr),
        augment: d.augment.unwrap_or(base.augment),
        batches_per_epoch: d.batches_per_epoch.or(base.batches_per_epoch),
        ..base.clone()
    }
}

/// What a reproduction produced.
pub struct Outcome {
    pub rows: Vec<Row>,
    pub notes: Vec<String>,
    pub figures: Vec<(String, PathBuf)>,
}

/// Runs a whole reproduction into `out`; `base` resolves relative dataset paths. `out` must be absent,
/// empty or an earlier reproduction's folder (marked `.cfra-reproduce.json`) unless `overwrite`, which
/// also lets a generated dataset replace a folder in its way (`OUT_DIR/data/<name>`).
pub fn run(
    cfg: &ReproConfig,
    base: &Path,
    out: &Path,
    overwrite: bool,
    device: &Device,
    observer: &dyn train::Observer,
) -> Result<Outcome> {
    let started = std::time::Instant::now();
    crate::output::claim(out, "reproduce", overwrite)?;
    let runs = out.join("runs");
    let figures_dir = out.join("figures");
    std::fs::create_dir_all(&figures_dir).map_err(|e| Error::io(&figures_dir, e))?;
    let mut outcome = Outcome {
        rows: Vec::new(),
        notes: Vec::new(),
        figures: Vec::new(),
    };
    for (name, d) in cfg.datasets() {
        let dir = dataset_folder(name, d, base, out, overwrite, observer)?;
        let dataset = Dataset::open(&dir, Default::default())?;
        let kind = if d.synthetic.is_some() {
            DataKind::Synthetic
        } else {
            DataKind::Real
        };
        let data = DataInfo::of(&dataset, kind);
        let ablation_split = cfg.ablation.split.unwrap_or_else(|| {
            paper::ablation_split(name)
                .parse()
                .expect("the paper's ablation splits are split modes")
        });
        let settings = settings_for(&cfg.train, d);
        let table = match name {
            "jacquard" => "II",
            _ => "I",
        };
        let mut entries = d.splits.clone();
        let mut drawn_comparison = false;
        let ablation_here = cfg.ablation.datasets.iter().any(|n| n == name);
        let tabled: Vec<SplitMode> = entries.iter().map(SplitEntry::mode).collect();
        if ablation_here && !tabled.contains(&ablation_split) {
            entries.push(SplitEntry::Mode(ablation_split));
        }
        for entry in entries {
            let mode = entry.mode();
            let Some((split_path, split)) = make_split_file(&dataset, name, mode, d, out)? else {
                outcome.notes.push(format!(
                    "{name}: no object ids, so no {} split",
                    mode_name(mode)
                ));
                continue;
            };
            let settings = TrainSettings {
                epochs: entry.epochs().unwrap_or(settings.epochs),
                ..settings.clone()
            };
            let label = format!("{name}-{}", mode_name(mode));
            let full = train_and_evaluate(
                &dir,
                &dataset,
                &split_path,
                &split,
                0,
                Variant::Full,
                &settings,
                &runs,
                &label,
                device,
                observer,
            )?;
            if tabled.contains(&mode) {
                let cx = report::RowContext {
                    table,
                    dataset: name,
                    split: mode_name(mode),
                    network: Arch::Cfra,
                    variant: "full",
                    data: &data,
                    paper_accuracy: paper::accuracy(name, mode_name(mode)),
                    paper_ms: Some(paper::FULL_MS),
                };
                outcome.rows.extend(report::rows_of(&cx, &full));
                let mut compared = vec![(Arch::Cfra, full.clone())];
                for &arch in &cfg.baselines {
                    // GG-CNN runs at its authors' size (300: their Cornell window and Jacquard
                    // resize), which its layers also need (a multiple of 12).
                    let input_size =
                        crate::model::ggcnn::authors_input_size(arch).or(settings.input_size);
                    let baseline = TrainSettings {
                        arch,
                        input_size,
                        ..settings.clone()
                    };
                    let e = train_and_evaluate(
                        &dir,
                        &dataset,
                        &split_path,
                        &split,
                        0,
                        Variant::Full,
                        &baseline,
                        &runs,
                        &format!("{label}-{}", arch.name()),
                        device,
                        observer,
                    )?;
                    let cx = report::RowContext {
                        network: arch,
                        paper_accuracy: paper::baseline_accuracy(arch, name, mode_name(mode)),
                        paper_ms: None,
                        ..cx
                    };
                    outcome.rows.extend(report::rows_of(&cx, &e));
                    compared.push((arch, e));
                }
                // One comparison a dataset, on its first tabled split.
                if !drawn_comparison {
                    let figure = comparison_figure(
                        &compared,
                        &dataset,
                        &split,
                        cfg.panels,
                        &figures_dir,
                        &label,
                        device,
                    )?;
                    drawn_comparison = figure.is_some();
                    outcome.figures.extend(figure);
                }
                outcome.figures.extend(figures(
                    &full,
                    &dataset,
                    &split,
                    cfg.panels,
                    &figures_dir,
                    &label,
                    device,
                )?);
            }
            if ablation_here && mode == ablation_split {
                let ablation_settings = TrainSettings {
                    epochs: cfg.ablation.epochs.unwrap_or(settings.epochs),
                    ..settings.clone()
                };
                let mut results = Vec::new();
                for v in Variant::ALL {
                    let e = if v == Variant::Full && ablation_settings == settings {
                        full.clone()
                    } else {
                        train_and_evaluate(
                            &dir,
                            &dataset,
                            &split_path,
                            &split,
                            0,
                            v,
                            &ablation_settings,
                            &runs,
                            &label,
                            device,
                            observer,
                        )?
                    };
                    results.push((v, e));
                }
                outcome
                    .rows
                    .extend(ablation_rows(name, mode_name(mode), &data, &results));
            }
        }
    }
    outcome.notes.push(format!(
        "finished in {:.0} s on {} threads",
        started.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    ));
    Ok(outcome)
}

/// The test images the figures show: the first `panels` of fold 0's test set.
fn panel_ids(split: &Split, panels: usize) -> Result<Vec<String>> {
    Ok(split.fold(0)?.test.iter().take(panels).cloned().collect())
}

/// A run's `best` checkpoint on the samples `ids` (compat view, its best grasp).
fn test_views(
    e: &Evaluated,
    dataset: &Dataset,
    ids: &[String],
    device: &Device,
) -> Result<Vec<crate::visualize::ImageView>> {
    let samples = crate::predictor::pick(dataset, ids)?;
    let (w, _, _) = checkpoint::paths(&e.run, "best");
    let (net, _) = checkpoint::load_model(&w, device)?;
    let net = net.as_ref();
    crate::visualize::sources::from_model(dataset, &samples, net, Protocol::Compat, 1, device)
}

/// The comparison figure (Figures 6 and 8): each network's best grasp and Q map on the first test
/// images of a split, one row pair a network.
fn comparison_figure(
    networks: &[(Arch, Evaluated)],
    dataset: &Dataset,
    split: &Split,
    panels: usize,
    dir: &Path,
    label: &str,
    device: &Device,
) -> Result<Option<(String, PathBuf)>> {
    let ids = panel_ids(split, panels)?;
    if ids.is_empty() || networks.len() < 2 {
        return Ok(None);
    }
    let models = networks
        .iter()
        .map(|(arch, e)| {
            Ok((
                arch.title().to_string(),
                test_views(e, dataset, &ids, device)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let path = dir.join(format!("{label}-compare.png"));
    crate::visualize::save_png(&path, &crate::visualize::comparison(&models))?;
    let names: Vec<&str> = networks.iter().map(|(a, _)| a.title()).collect();
    let caption = format!(
        "{label}: {} on the same test images (compat view)",
        names.join(", ")
    );
    Ok(Some((caption, path)))
}

/// The sample panels (first test images, compat view) and the training curves of a run.
fn figures(
    e: &Evaluated,
    dataset: &Dataset,
    split: &Split,
    panels: usize,
    dir: &Path,
    label: &str,
    device: &Device,
) -> Result<Vec<(String, PathBuf)>> {
    use crate::visualize;
    let mut out = Vec::new();
    let curves = dir.join(format!("{label}-curves.png"));
    let log = train::read_log(&e.run.join("log.csv"))?;
    visualize::save_png(&curves, &visualize::curves(&log))?;
    out.push((format!("{label}: training curves"), curves));
    let ids = panel_ids(split, panels)?;
    if ids.is_empty() {
        return Ok(out);
    }
    let views = test_views(e, dataset, &ids, device)?;
    let grid = dir.join(format!("{label}-panels.png"));
    visualize::save_png(&grid, &visualize::grid(&views))?;
    out.push((
        format!("{label}: test images (compat view, best checkpoint)"),
        grid,
    ));
    Ok(out)
}
