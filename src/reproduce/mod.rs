//! `cfra reproduce` and `cfra ablate`: the paper's Tables I-III from one command, in three rooms:
//! [`config`] (the TOML a user writes, read and checked), [`stages`] (each dataset prepared, its splits
//! made, and every training with its two evaluations as one [`Stage`]), and the outputs: [`report`]
//! (rows, tables, `results.json`, `report.md`), [`figures`] and [`paper`] (the paper's own numbers).
//! This module joins them: [`run`] walks the configuration's datasets and splits, runs their stages
//! in order, and gathers the rows, notes and figures the report is written from.
//!
//! Each dataset's splits are made (image-wise, sequential, object-wise where object ids exist), the full
//! model is trained on each, then evaluated twice:
//! - `compat`: the `best` checkpoint, which (as the reference does) is the epoch with the best accuracy on
//!   the test set itself, with label-centred crops, raster IoU and the reference's decoding;
//! - `strict`: the `last` checkpoint (no epoch is chosen on the test set), centre crops, exact IoU and the
//!   corrected decoding.
//!
//! Both come from one training, so the two rows of a table differ only by the protocol. The baselines
//! train beside CFRA on every tabled split with the same data and budget; the ablation trains the four
//! variants with the same data, seeds and budget. Stages are reused when finished and resumed when
//! interrupted (`stages`).

pub mod config;
pub mod figures;
pub mod paper;
pub mod report;
pub mod stages;

pub use crate::train::TrainSettings;
pub use config::{
    mode_name, AblationSettings, DatasetSettings, ReproSettings, SplitEntry, SyntheticSettings,
    QUICK,
};
pub use report::{ablation_rows, paper_dataset, DataInfo, DataKind, Row};
pub use stages::{utc_time, Evaluated, Evaluation, Prepared, Runner, SplitFile, Stage};

use crate::dataset::split::SplitMode;
use crate::model::{Arch, Variant};
use crate::{train, Error, Result};
use candle_core::Device;
use report::{rows_of, RowContext};
use std::path::{Path, PathBuf};

/// What a reproduction produced.
#[derive(Default)]
pub struct Outcome {
    pub rows: Vec<Row>,
    pub notes: Vec<String>,
    pub figures: Vec<(String, PathBuf)>,
}

/// Runs a whole reproduction into `out`; `base` resolves relative dataset paths. `out` must be absent,
/// empty or an earlier reproduction's folder (marked `.cfra-reproduce.json`) unless `overwrite`, which
/// also lets a generated dataset replace a folder in its way (`OUT_DIR/data/<name>`).
pub fn run(
    cfg: &ReproSettings,
    base: &Path,
    out: &Path,
    overwrite: bool,
    device: &Device,
    observer: &dyn train::Observer,
) -> Result<Outcome> {
    let started = std::time::Instant::now();
    crate::output::claim(out, "reproduce", overwrite)?;
    let figures_dir = out.join("figures");
    std::fs::create_dir_all(&figures_dir).map_err(|e| Error::io(&figures_dir, e))?;
    let mut reproduction = Reproduction {
        cfg,
        out,
        figures_dir,
        runner: Runner {
            runs: out.join("runs"),
            device,
            observer,
        },
        outcome: Outcome::default(),
    };
    for (name, d) in cfg.datasets() {
        let dir = stages::dataset_folder(name, d, base, out, overwrite, observer)?;
        let kind = if d.synthetic.is_some() {
            DataKind::Synthetic
        } else {
            DataKind::Real
        };
        reproduction.dataset(&Prepared::open(name, dir, kind)?, d)?;
    }
    let mut outcome = reproduction.outcome;
    outcome.notes.push(format!(
        "finished in {:.0} s on {} threads",
        started.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    ));
    Ok(outcome)
}

/// A reproduction under way: what its stages run with, and what they have produced so far.
struct Reproduction<'a> {
    cfg: &'a ReproSettings,
    out: &'a Path,
    figures_dir: PathBuf,
    runner: Runner<'a>,
    outcome: Outcome,
}

impl Reproduction<'_> {
    /// Every stage of one dataset: on each tabled split CFRA, then each baseline, then the figures; on
    /// its ablation split (made for it when no table has it) the four variants.
    fn dataset(&mut self, prepared: &Prepared, d: &DatasetSettings) -> Result<()> {
        let name = prepared.name.as_str();
        let ablation_split = self.cfg.ablation.split.unwrap_or_else(|| {
            paper::ablation_split(name)
                .parse()
                .expect("the paper's ablation splits are split modes")
        });
        let settings = config::settings_for(&self.cfg.train, d);
        let ablation_here = self.cfg.ablation.datasets.iter().any(|n| n == name);
        let tabled: Vec<SplitMode> = d.splits.iter().map(SplitEntry::mode).collect();
        let mut entries = d.splits.clone();
        if ablation_here && !tabled.contains(&ablation_split) {
            entries.push(SplitEntry::Mode(ablation_split));
        }
        let mut drawn_comparison = false;
        for entry in entries {
            let mode = entry.mode();
            let Some(split) = stages::make_split_file(prepared, mode, d, self.out)? else {
                self.outcome.notes.push(format!(
                    "{name}: no object ids, so no {} split",
                    mode_name(mode)
                ));
                continue;
            };
            let full_stage = Stage {
                dataset: prepared,
                split: &split,
                variant: Variant::Full,
                settings: TrainSettings {
                    epochs: entry.epochs().unwrap_or(settings.epochs),
                    ..settings.clone()
                },
                label: format!("{name}-{}", mode_name(mode)),
            };
            let full = self.runner.run(&full_stage)?;
            if tabled.contains(&mode) {
                drawn_comparison |= self.tabled(&full_stage, &full, !drawn_comparison)?;
            }
            if ablation_here && mode == ablation_split {
                self.ablation(&full_stage, &full)?;
            }
        }
        Ok(())
    }

    /// Table I or II on one split: CFRA's rows (`full`, from `full_stage`) and each baseline's, the
    /// split's figures and, when `compare`, the figure comparing the networks. Returns whether that
    /// figure was drawn.
    fn tabled(&mut self, full_stage: &Stage, full: &Evaluated, compare: bool) -> Result<bool> {
        let (prepared, split) = (full_stage.dataset, full_stage.split);
        let (name, mode) = (prepared.name.as_str(), mode_name(split.mode()));
        let cx = RowContext {
            table: if name == "jacquard" { "II" } else { "I" },
            dataset: name,
            split: mode,
            network: Arch::Cfra,
            variant: "full",
            data: &prepared.data,
            paper_accuracy: paper::accuracy(name, mode),
            paper_ms: Some(paper::FULL_MS),
        };
        self.outcome.rows.extend(rows_of(&cx, full));
        let mut compared = vec![(Arch::Cfra, full.clone())];
        for &arch in &self.cfg.baselines {
            // GG-CNN runs at its authors' size (300: their Cornell window and Jacquard resize), which
            // its layers also need (a multiple of 12).
            let input_size =
                crate::model::ggcnn::authors_input_size(arch).or(full_stage.settings.input_size);
            let stage = Stage {
                settings: TrainSettings {
                    arch,
                    input_size,
                    ..full_stage.settings.clone()
                },
                label: format!("{}-{}", full_stage.label, arch.name()),
                ..*full_stage
            };
            let e = self.runner.run(&stage)?;
            let cx = RowContext {
                network: arch,
                paper_accuracy: paper::baseline_accuracy(arch, name, mode),
                paper_ms: None,
                ..cx
            };
            self.outcome.rows.extend(rows_of(&cx, &e));
            compared.push((arch, e));
        }
        let figures = figures::Figures {
            dataset: &prepared.dataset,
            split: &split.split,
            panels: self.cfg.panels,
            dir: &self.figures_dir,
            label: &full_stage.label,
            device: self.runner.device,
        };
        let mut drawn = false;
        if compare {
            let figure = figures.comparison(&compared)?;
            drawn = figure.is_some();
            self.outcome.figures.extend(figure);
        }
        self.outcome.figures.extend(figures.of_run(full)?);
        Ok(drawn)
    }

    /// Table III on one split: the four variants at the ablation's budget (the full model's stage is
    /// reused where the budgets agree).
    fn ablation(&mut self, full_stage: &Stage, full: &Evaluated) -> Result<()> {
        let settings = TrainSettings {
            epochs: self
                .cfg
                .ablation
                .epochs
                .unwrap_or(full_stage.settings.epochs),
            ..full_stage.settings.clone()
        };
        let mut results = Vec::new();
        for variant in Variant::ALL {
            let e = if variant == Variant::Full && settings == full_stage.settings {
                full.clone()
            } else {
                self.runner.run(&Stage {
                    variant,
                    settings: settings.clone(),
                    label: full_stage.label.clone(),
                    ..*full_stage
                })?
            };
            results.push((variant, e));
        }
        let (prepared, mode) = (full_stage.dataset, mode_name(full_stage.split.mode()));
        let rows = ablation_rows(&prepared.name, mode, &prepared.data, &results);
        self.outcome.rows.extend(rows);
        Ok(())
    }
}
