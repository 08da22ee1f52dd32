//! The reproduction as a plan: every stage it is made of, with an id, a kind, the stages it waits for
//! and what it does, as a pure function of the configuration ([`Plan::of`]), so that the plan a user
//! prints, the batch scripts a cluster runs and the stage a job runs alone (`--stage ID`) always name
//! the same stages, whatever has been run so far.
//!
//! The kinds, in the order a dataset's stages run:
//! - `data`: the dataset's folder (generated once where the configuration asks for synthetic data, read
//!   and checked where it is real);
//! - `split`: one split file (image-wise, sequential, object-wise);
//! - `train`: one network trained on a tabled split (CFRA, then each baseline);
//! - `ablate`: one of CFRA's ablation variants trained on the ablation split (the full model's tabled
//!   training stands in for `full` where the budgets agree);
//! - `eval`: a trained run evaluated under both protocols (`best` under `compat`, `last` under
//!   `strict`); `cross-` stages are evals of CFRA's training on every sample of another dataset;
//! - `figures`: a tabled split's curves, sample panels and, on a dataset's first split, the comparison
//!   of its networks;
//! - `report`: Tables I-III, `results.json` and `report.md` from every evaluation and figure.
//!
//! Ids are the kind and the words of the stage (`train-cornell-image-wise-grconvnet`,
//! `ablate-cornell-sequential-no-cf`, `eval-cornell-sequential-no-cf`), safe as file names.

use super::config::{mode_name, settings_for, ReproSettings, SplitEntry};
use super::paper;
use crate::dataset::split::SplitMode;
use crate::model::{Arch, Variant};
use crate::train::TrainSettings;
use serde::Serialize;

/// What a stage is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Data,
    Split,
    Train,
    Ablate,
    Eval,
    Figures,
    Report,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Data => "data",
            Kind::Split => "split",
            Kind::Train => "train",
            Kind::Ablate => "ablate",
            Kind::Eval => "eval",
            Kind::Figures => "figures",
            Kind::Report => "report",
        }
    }

    /// Whether the stage runs a network (on the reproduction's device; the others need a CPU only).
    pub fn runs_a_network(self) -> bool {
        matches!(
            self,
            Kind::Train | Kind::Ablate | Kind::Eval | Kind::Figures
        )
    }
}

/// What a `train` or `ablate` stage trains: the network, variant and budget on one split.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSpec {
    pub dataset: &'static str,
    pub mode: SplitMode,
    pub variant: Variant,
    pub settings: TrainSettings,
    /// The start of its run folder's name (`cornell-image-wise`, `cornell-image-wise-grconvnet`).
    pub label: String,
}

/// The rows of one table on one split, and the stages they come from (their `train` or `ablate`
/// stage ids).
#[derive(Debug, Clone, PartialEq)]
pub enum Rows {
    /// Table I or II: CFRA first, then each baseline.
    Tabled {
        dataset: &'static str,
        mode: SplitMode,
        networks: Vec<(Arch, String)>,
    },
    /// Table III: the four variants.
    Ablation {
        dataset: &'static str,
        mode: SplitMode,
        variants: Vec<(Variant, String)>,
    },
    /// The cross-dataset table: CFRA trained on one split, evaluated on other datasets (their
    /// `cross-` stage ids).
    Cross {
        dataset: &'static str,
        mode: SplitMode,
        train: String,
        on: Vec<(&'static str, String)>,
    },
}

/// What a stage does, with what it needs to know to do it.
#[derive(Debug, Clone, PartialEq)]
pub enum Spec {
    Data {
        dataset: &'static str,
    },
    Split {
        dataset: &'static str,
        mode: SplitMode,
    },
    /// A `train` or `ablate` stage.
    Train(TrainSpec),
    /// The evaluation of what stage `train` trained: on its own split's test set, or (`on`) on every
    /// sample of another dataset (`cross-` stages).
    Eval {
        train: String,
        on: Option<&'static str>,
    },
    Figures {
        dataset: &'static str,
        mode: SplitMode,
        /// The split's `train` stages (CFRA first), by id.
        networks: Vec<(Arch, String)>,
        /// Whether the comparison of the networks is drawn here (a dataset's first tabled split).
        compare: bool,
    },
    Report {
        rows: Vec<Rows>,
        /// The figures stages, in report order.
        figures: Vec<String>,
        /// The split stages, whose notes (a split the data cannot make) the report lists.
        splits: Vec<String>,
    },
}

/// A stage of the plan: the unit of work of a reproduction, run in this process, as a process of its
/// own or as a batch job.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    pub id: String,
    pub kind: Kind,
    /// The ids of the stages it waits for.
    pub deps: Vec<String>,
    pub spec: Spec,
}

/// Every stage of a reproduction, in an order that runs each after the stages it waits for.
#[derive(Debug, Clone)]
pub struct Plan {
    pub stages: Vec<Stage>,
}

impl Plan {
    /// The plan of a configuration.
    pub fn of(cfg: &ReproSettings) -> Plan {
        let mut b = Builder::default();
        for (name, d) in cfg.datasets() {
            b.dataset(cfg, name, d);
        }
        for c in &cfg.cross {
            b.cross(cfg, c);
        }
        let ids = |kinds: &[Kind]| -> Vec<String> {
            b.stages
                .iter()
                .filter(|s| kinds.contains(&s.kind))
                .map(|s| s.id.clone())
                .collect()
        };
        let deps = ids(&[Kind::Split, Kind::Eval, Kind::Figures]);
        let figures = ids(&[Kind::Figures]);
        let splits = ids(&[Kind::Split]);
        let rows = std::mem::take(&mut b.rows);
        b.push(
            "report".into(),
            Kind::Report,
            deps,
            Spec::Report {
                rows,
                figures,
                splits,
            },
        );
        Plan { stages: b.stages }
    }

    /// The stage `id`.
    pub fn stage(&self, id: &str) -> Option<&Stage> {
        self.stages.iter().find(|s| s.id == id)
    }

    /// What a `train` or `ablate` stage trains, or what the stage an `eval` stage evaluates trains.
    pub fn train_spec(&self, id: &str) -> Option<&TrainSpec> {
        match &self.stage(id)?.spec {
            Spec::Train(t) => Some(t),
            Spec::Eval { train, .. } => self.train_spec(train),
            _ => None,
        }
    }
}

#[derive(Default)]
struct Builder {
    stages: Vec<Stage>,
    rows: Vec<Rows>,
}

impl Builder {
    fn push(&mut self, id: String, kind: Kind, deps: Vec<String>, spec: Spec) -> String {
        if !self.stages.iter().any(|s| s.id == id) {
            self.stages.push(Stage {
                id: id.clone(),
                kind,
                deps,
                spec,
            });
        }
        id
    }

    /// A `train` or `ablate` stage and its `eval` stage; returns the first's id.
    fn trained(&mut self, kind: Kind, id: String, split: &str, t: TrainSpec) -> String {
        let eval = id.replacen(kind.name(), "eval", 1);
        let id = self.push(id, kind, vec![split.to_string()], Spec::Train(t));
        self.push(
            eval,
            Kind::Eval,
            vec![id.clone()],
            Spec::Eval {
                train: id.clone(),
                on: None,
            },
        );
        id
    }

    /// Every stage of one dataset: its data; each split (the tabled ones, and the ablation's where no
    /// table has it); on each tabled split CFRA, each baseline and the figures; on the ablation split
    /// the four variants.
    fn dataset(&mut self, cfg: &ReproSettings, name: &'static str, d: &super::DatasetSettings) {
        let data = self.push(
            format!("data-{name}"),
            Kind::Data,
            vec![],
            Spec::Data { dataset: name },
        );
        let settings = settings_for(&cfg.train, d);
        let ablation_split = cfg.ablation.split.unwrap_or_else(|| {
            paper::ablation_split(name)
                .parse()
                .expect("the paper's ablation splits are split modes")
        });
        let ablation_here = cfg.ablation.datasets.iter().any(|n| n == name);
        let mut entries: Vec<(SplitMode, Option<usize>, bool)> = d
            .splits
            .iter()
            .map(|e: &SplitEntry| (e.mode(), e.epochs(), true))
            .collect();
        if ablation_here && !entries.iter().any(|e| e.0 == ablation_split) {
            entries.push((ablation_split, None, false));
        }
        let mut first_tabled = true;
        for (mode, epochs, tabled) in entries {
            let words = format!("{name}-{}", mode_name(mode));
            let split = self.push(
                format!("split-{words}"),
                Kind::Split,
                vec![data.clone()],
                Spec::Split {
                    dataset: name,
                    mode,
                },
            );
            let at = SplitAt {
                dataset: name,
                mode,
                words,
                split,
            };
            let full_settings = TrainSettings {
                epochs: epochs.unwrap_or(settings.epochs),
                ..settings.clone()
            };
            let full_id = tabled.then(|| {
                let id = self.tabled(cfg, &at, &full_settings, first_tabled);
                first_tabled = false;
                (id, full_settings.clone())
            });
            if ablation_here && mode == ablation_split {
                let budget = TrainSettings {
                    epochs: cfg.ablation.epochs.unwrap_or(full_settings.epochs),
                    ..full_settings.clone()
                };
                self.ablation(&at, &budget, full_id.as_ref());
            }
        }
    }

    /// A `[[cross]]` entry's stages: CFRA's tabled training on its split evaluated on each other
    /// dataset (`cross-<dataset>-<split>-on-<other>`).
    fn cross(&mut self, cfg: &ReproSettings, c: &super::config::CrossSettings) {
        let names: Vec<&'static str> = cfg.datasets().iter().map(|(n, _)| *n).collect();
        let (Some(dataset), Some(mode)) = (
            names.iter().copied().find(|n| *n == c.train),
            cfg.cross_split(c),
        ) else {
            return; // refused by the configuration's check
        };
        let words = format!("{dataset}-{}", mode_name(mode));
        let train = format!("train-{words}");
        let mut on = Vec::new();
        for target in
            c.on.iter()
                .filter_map(|t| names.iter().copied().find(|n| n == t))
        {
            let id = self.push(
                format!("cross-{words}-on-{target}"),
                Kind::Eval,
                vec![train.clone(), format!("data-{target}")],
                Spec::Eval {
                    train: train.clone(),
                    on: Some(target),
                },
            );
            on.push((target, id));
        }
        self.rows.push(Rows::Cross {
            dataset,
            mode,
            train,
            on,
        });
    }

    /// A tabled split's stages: CFRA, each baseline, and the figures (with the comparison of the
    /// networks where `compare`: a dataset's first tabled split); returns CFRA's `train` stage id.
    fn tabled(
        &mut self,
        cfg: &ReproSettings,
        at: &SplitAt,
        settings: &TrainSettings,
        compare: bool,
    ) -> String {
        let (name, mode, words) = (at.dataset, at.mode, &at.words);
        let full = TrainSpec {
            dataset: name,
            mode,
            variant: Variant::Full,
            settings: settings.clone(),
            label: words.clone(),
        };
        let id = self.trained(Kind::Train, format!("train-{words}"), &at.split, full);
        let mut networks = vec![(Arch::Cfra, id.clone())];
        for &arch in &cfg.baselines {
            // GG-CNN runs at its authors' size (300: their Cornell window and Jacquard resize),
            // which its layers also need (a multiple of 12).
            let input_size = crate::model::ggcnn::authors_input_size(arch).or(settings.input_size);
            let baseline = TrainSpec {
                dataset: name,
                mode,
                variant: Variant::Full,
                settings: TrainSettings {
                    arch,
                    input_size,
                    ..settings.clone()
                },
                label: format!("{words}-{}", arch.name()),
            };
            let baseline_id = format!("train-{words}-{}", arch.name());
            let baseline_id = self.trained(Kind::Train, baseline_id, &at.split, baseline);
            networks.push((arch, baseline_id));
        }
        self.push(
            format!("figures-{words}"),
            Kind::Figures,
            networks.iter().map(|(_, id)| id.clone()).collect(),
            Spec::Figures {
                dataset: name,
                mode,
                networks: networks.clone(),
                compare,
            },
        );
        self.rows.push(Rows::Tabled {
            dataset: name,
            mode,
            networks,
        });
        id
    }

    /// The ablation's four variants on a split at `budget`; the tabled full model's stage (`full`:
    /// its id and settings) stands in for `full` where its budget is the same.
    fn ablation(
        &mut self,
        at: &SplitAt,
        budget: &TrainSettings,
        full: Option<&(String, TrainSettings)>,
    ) {
        let variants = Variant::ALL
            .into_iter()
            .map(|variant| {
                let id = match full {
                    Some((id, s)) if variant == Variant::Full && s == budget => id.clone(),
                    _ => {
                        let t = TrainSpec {
                            dataset: at.dataset,
                            mode: at.mode,
                            variant,
                            settings: budget.clone(),
                            label: at.words.clone(),
                        };
                        let id = format!("ablate-{}-{}", at.words, variant.name());
                        self.trained(Kind::Ablate, id, &at.split, t)
                    }
                };
                (variant, id)
            })
            .collect();
        self.rows.push(Rows::Ablation {
            dataset: at.dataset,
            mode: at.mode,
            variants,
        });
    }
}

/// A split of the plan: its dataset and mode, the words of its stage ids, and its `split` stage.
struct SplitAt {
    dataset: &'static str,
    mode: SplitMode,
    words: String,
    split: String,
}
