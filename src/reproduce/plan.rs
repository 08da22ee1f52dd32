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
//!   `strict`);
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

/// One training of the plan: the network, variant and budget on one split.
#[derive(Debug, Clone, PartialEq)]
pub struct Training {
    pub dataset: &'static str,
    pub mode: SplitMode,
    pub variant: Variant,
    pub settings: TrainSettings,
    /// The start of its run folder's name (`cornell-image-wise`, `cornell-image-wise-grconvnet`).
    pub label: String,
}

/// The rows of one table on one split, and the trainings they come from (their `train` or `ablate`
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
}

/// What a stage does.
#[derive(Debug, Clone, PartialEq)]
pub enum Work {
    Data {
        dataset: &'static str,
    },
    Split {
        dataset: &'static str,
        mode: SplitMode,
    },
    /// A `train` or `ablate` stage.
    Train(Training),
    /// The evaluation of the training of stage `train`.
    Eval {
        train: String,
    },
    Figures {
        dataset: &'static str,
        mode: SplitMode,
        /// The split's trainings (CFRA first), by stage id.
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

/// A stage of the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub id: String,
    pub kind: Kind,
    /// The ids of the stages it waits for.
    pub deps: Vec<String>,
    pub work: Work,
}

/// Every stage of a reproduction, in an order that runs each after the stages it waits for.
#[derive(Debug, Clone)]
pub struct Plan {
    pub steps: Vec<Step>,
}

impl Plan {
    /// The plan of a configuration.
    pub fn of(cfg: &ReproSettings) -> Plan {
        let mut b = Builder::default();
        for (name, d) in cfg.datasets() {
            b.dataset(cfg, name, d);
        }
        let ids = |kinds: &[Kind]| -> Vec<String> {
            b.steps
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
            Work::Report {
                rows,
                figures,
                splits,
            },
        );
        Plan { steps: b.steps }
    }

    /// The stage `id`.
    pub fn step(&self, id: &str) -> Option<&Step> {
        self.steps.iter().find(|s| s.id == id)
    }

    /// The training of a `train` or `ablate` stage, or of the stage an `eval` stage evaluates.
    pub fn training(&self, id: &str) -> Option<&Training> {
        match &self.step(id)?.work {
            Work::Train(t) => Some(t),
            Work::Eval { train } => self.training(train),
            _ => None,
        }
    }
}

#[derive(Default)]
struct Builder {
    steps: Vec<Step>,
    rows: Vec<Rows>,
}

impl Builder {
    fn push(&mut self, id: String, kind: Kind, deps: Vec<String>, work: Work) -> String {
        if !self.steps.iter().any(|s| s.id == id) {
            self.steps.push(Step {
                id: id.clone(),
                kind,
                deps,
                work,
            });
        }
        id
    }

    /// A training stage and its evaluation; returns the training's id.
    fn training(&mut self, kind: Kind, id: String, split: &str, t: Training) -> String {
        let eval = id.replacen(kind.name(), "eval", 1);
        let id = self.push(id, kind, vec![split.to_string()], Work::Train(t));
        self.push(
            eval,
            Kind::Eval,
            vec![id.clone()],
            Work::Eval { train: id.clone() },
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
            Work::Data { dataset: name },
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
                Work::Split {
                    dataset: name,
                    mode,
                },
            );
            let full_settings = TrainSettings {
                epochs: epochs.unwrap_or(settings.epochs),
                ..settings.clone()
            };
            let mut full_id = None;
            if tabled {
                let full = Training {
                    dataset: name,
                    mode,
                    variant: Variant::Full,
                    settings: full_settings.clone(),
                    label: words.clone(),
                };
                let id = self.training(Kind::Train, format!("train-{words}"), &split, full);
                let mut networks = vec![(Arch::Cfra, id.clone())];
                for &arch in &cfg.baselines {
                    // GG-CNN runs at its authors' size (300: their Cornell window and Jacquard
                    // resize), which its layers also need (a multiple of 12).
                    let input_size =
                        crate::model::ggcnn::authors_input_size(arch).or(full_settings.input_size);
                    let baseline = Training {
                        dataset: name,
                        mode,
                        variant: Variant::Full,
                        settings: TrainSettings {
                            arch,
                            input_size,
                            ..full_settings.clone()
                        },
                        label: format!("{words}-{}", arch.name()),
                    };
                    let id = format!("train-{words}-{}", arch.name());
                    let id = self.training(Kind::Train, id, &split, baseline);
                    networks.push((arch, id));
                }
                self.push(
                    format!("figures-{words}"),
                    Kind::Figures,
                    networks.iter().map(|(_, id)| id.clone()).collect(),
                    Work::Figures {
                        dataset: name,
                        mode,
                        networks: networks.clone(),
                        compare: first_tabled,
                    },
                );
                first_tabled = false;
                self.rows.push(Rows::Tabled {
                    dataset: name,
                    mode,
                    networks,
                });
                full_id = Some((id, full_settings.clone()));
            }
            if ablation_here && mode == ablation_split {
                let budget = TrainSettings {
                    epochs: cfg.ablation.epochs.unwrap_or(full_settings.epochs),
                    ..full_settings.clone()
                };
                let variants = Variant::ALL
                    .into_iter()
                    .map(|variant| {
                        let id = match &full_id {
                            Some((id, s)) if variant == Variant::Full && *s == budget => id.clone(),
                            _ => {
                                let t = Training {
                                    dataset: name,
                                    mode,
                                    variant,
                                    settings: budget.clone(),
                                    label: words.clone(),
                                };
                                let id = format!("ablate-{words}-{}", variant.name());
                                self.training(Kind::Ablate, id, &split, t)
                            }
                        };
                        (variant, id)
                    })
                    .collect();
                self.rows.push(Rows::Ablation {
                    dataset: name,
                    mode,
                    variants,
                });
            }
        }
    }
}
