//! The reproduction's configuration: the TOML a user writes (or `--quick`'s embedded one), read and
//! checked ([`ReproSettings::parse`]), with the settings every dataset trains with (`[train]` and the
//! dataset's overrides, [`settings_for`]).

use crate::dataset::split::SplitMode;
use crate::model::Arch;
use crate::train::TrainSettings;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The embedded default: generated Cornell- and Jacquard-layout data at a scale that runs in minutes.
pub const QUICK: &str = include_str!("../../configs/quick.toml");

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReproSettings {
    #[serde(default = "default_name")]
    pub name: String,
    #[serde(default)]
    pub train: TrainSettings,
    pub cornell: Option<DatasetSettings>,
    pub jacquard: Option<DatasetSettings>,
    /// A multi-object set (Table I's layout, reported as its own rows).
    pub clutter: Option<DatasetSettings>,
    /// The newer datasets, each reported as its own rows of Table I (docs/datasets.md).
    pub ocid: Option<DatasetSettings>,
    pub grasp_anything: Option<DatasetSettings>,
    pub vmrd: Option<DatasetSettings>,
    pub graspnet: Option<DatasetSettings>,
    /// Networks trained on one dataset and evaluated on others (`[[cross]]`): the report's
    /// cross-dataset table.
    #[serde(default)]
    pub cross: Vec<CrossSettings>,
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
    /// Carve a validation fold of this fraction from each split's train set: every training then
    /// records its accuracy there each epoch, and the report sets the val-selected epoch beside the
    /// test-selected and the last (none: no val fold, the reference's setting).
    #[serde(default)]
    pub val_fraction: Option<f64>,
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
    pub fn epochs(&self) -> Option<usize> {
        match self {
            SplitEntry::Mode(_) => None,
            SplitEntry::Detailed { epochs, .. } => *epochs,
        }
    }
}
fn default_test_fraction() -> f64 {
    0.1
}

/// CFRA trained on `train`'s `split` (default: its first) evaluated on every sample of each dataset of
/// `on`, as it was trained (its `best` checkpoint under grconvnet, its `last` under strict).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossSettings {
    pub train: String,
    pub split: Option<SplitMode>,
    pub on: Vec<String>,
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

impl ReproSettings {
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        toml::from_str(text)
            .map_err(|e| {
                let line = e
                    .span()
                    .map(|s| text[..s.start].lines().count().max(1))
                    .unwrap_or(0);
                Error::parse(origin, line, e.message().to_string())
            })
            .and_then(|cfg: ReproSettings| {
                let problem = if cfg.train.arch != Arch::Cfra {
                    Some("`train.arch`: the tables' network is CFRA; list others in `baselines`")
                } else if cfg.baselines.contains(&Arch::Cfra) {
                    Some("`baselines`: CFRA is the tables' own network, not a baseline")
                } else {
                    None
                };
                match problem {
                    Some(p) => Err(Error::format(origin, p)),
                    None => cfg
                        .check()
                        .map_err(|p| Error::format(origin, p))
                        .map(|_| cfg),
                }
            })
    }

    /// Checks every number of the configuration against its limit (`crate::limits`) before anything
    /// runs: each dataset's training settings (with its overrides and each split's budget), the
    /// ablation's budget, the generated data's size, the test fraction and the figures' panels.
    pub fn check(&self) -> std::result::Result<(), String> {
        use crate::limits::{MAX_PANELS, MAX_SYNTH_IMAGES};
        if self.panels > MAX_PANELS {
            return Err(format!("`panels` is {}: at most {MAX_PANELS}", self.panels));
        }
        self.train.check().map_err(|e| format!("[train]: {e}"))?;
        for (name, d) in self.datasets() {
            let at = |e: String| format!("[{name}]: {e}");
            let settings = settings_for(&self.train, d);
            let budgets = d
                .splits
                .iter()
                .filter_map(SplitEntry::epochs)
                .chain(self.ablation.epochs)
                .chain([settings.epochs]);
            for epochs in budgets {
                TrainSettings {
                    epochs,
                    ..settings.clone()
                }
                .check()
                .map_err(at)?;
            }
            if let Some(s) = &d.synthetic {
                if !(1..=MAX_SYNTH_IMAGES).contains(&s.images) {
                    return Err(at(format!(
                        "`synthetic.images` is {}: must be in 1..={MAX_SYNTH_IMAGES}",
                        s.images
                    )));
                }
            }
            if !(d.test_fraction > 0.0 && d.test_fraction < 1.0) {
                return Err(at(format!(
                    "`test_fraction` is {}: must be between 0 and 1",
                    d.test_fraction
                )));
            }
            if let Some(v) = d.val_fraction {
                if !(v > 0.0 && v < 1.0) {
                    return Err(at(format!(
                        "`val_fraction` is {v}: must be between 0 and 1"
                    )));
                }
            }
        }
        self.check_cross()
    }

    /// Every `[[cross]]` entry names configured datasets, and a split its training dataset tables.
    fn check_cross(&self) -> std::result::Result<(), String> {
        let configured: Vec<&str> = self.datasets().iter().map(|(n, _)| *n).collect();
        for c in &self.cross {
            let known = |n: &str| configured.contains(&n);
            if !known(&c.train) {
                return Err(format!(
                    "[[cross]]: `train` {:?} is not a configured dataset",
                    c.train
                ));
            }
            if let Some(other) = c.on.iter().find(|n| !known(n)) {
                return Err(format!(
                    "[[cross]]: `on` names {other:?}, not a configured dataset"
                ));
            }
            let (_, d) = self
                .datasets()
                .into_iter()
                .find(|(n, _)| *n == c.train)
                .expect("known");
            let mode = self.cross_split(c);
            if !mode.is_some_and(|m| d.splits.iter().any(|e| e.mode() == m)) {
                return Err(format!(
                    "[[cross]]: {} trains on no split {}; its splits are the tabled ones",
                    c.train,
                    mode.map_or("at all", mode_name)
                ));
            }
        }
        Ok(())
    }

    /// The split a `[[cross]]` entry trains on: its own, else its dataset's first; `None` where its
    /// dataset is not configured.
    pub fn cross_split(&self, c: &CrossSettings) -> Option<SplitMode> {
        let (_, d) = self.datasets().into_iter().find(|(n, _)| *n == c.train)?;
        c.split.or_else(|| d.splits.first().map(SplitEntry::mode))
    }

    /// The configured datasets by name, in table order.
    pub fn datasets(&self) -> Vec<(&'static str, &DatasetSettings)> {
        [
            ("cornell", &self.cornell),
            ("jacquard", &self.jacquard),
            ("clutter", &self.clutter),
            ("ocid", &self.ocid),
            ("grasp-anything", &self.grasp_anything),
            ("vmrd", &self.vmrd),
            ("graspnet", &self.graspnet),
        ]
        .into_iter()
        .filter_map(|(n, d)| d.as_ref().map(|d| (n, d)))
        .collect()
    }
}

pub fn mode_name(mode: SplitMode) -> &'static str {
    match mode {
        SplitMode::ImageWise => "image-wise",
        SplitMode::Sequential => "sequential",
        SplitMode::ObjectWise => "object-wise",
        SplitMode::Official => "official",
    }
}

/// The settings of a dataset: `[train]` with the dataset's overrides.
pub fn settings_for(base: &TrainSettings, d: &DatasetSettings) -> TrainSettings {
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
