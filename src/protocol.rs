//! The evaluation protocols every report names: the field's published pipelines, each a set of choices.
//!
//! Papers compare accuracies their pipelines computed differently. Each [`Protocol`] is one pipeline's
//! choices, taken from its code (docs/protocol.md gives every choice with its repository, file and
//! commit):
//! - `grconvnet` (alias `compat`): GR-ConvNet v0.3.0 and later, what the field's CFRA-era papers run: peaks
//!   as `peak_local_max(min_distance=20, threshold_abs=0.2)`, the angle map blurred across its wrap,
//!   Cornell corners rounded, label-centred crops, Jacquard scored at the network's size with truncated
//!   truths, scikit-image's raster IoU (0.18 and later), angle within 30 degrees with the wrap, epochs
//!   selected on the test set;
//! - `grconvnet-0.2`: v0.1.0 to v0.2.2, the regime its published Cornell weights were trained under: peaks
//!   at `min_distance=10, threshold_abs=0.02`, and the raster fill of scikit-image before 0.18 (the
//!   projects pin no version; this protocol takes the older fill so its effect shows);
//! - `ggcnn`: GG-CNN, whose evaluation is GR-ConvNet's (its `grasp.py` is functionally the same); it
//!   differs in training: the width target is opening / 150 (GG-CNN's 300-pixel window belongs to its
//!   networks, `ArchSettings::window`);
//! - `exact`: exact polygons on the annotated float coordinates, angle strictly within 30 degrees with
//!   the 180-degree wrap (the OCID-style evaluator of grasp_det_seg_cnn), decoding and crops as
//!   `grconvnet`;
//! - `rgd`: exact polygons, angle strictly within 10 degrees (ivalab's RGD evaluator);
//! - `strict` (ours): exact polygons, cos and sin blurred before the angle is taken, crops that use no
//!   label, Jacquard in the file's pixels, epochs selected on a validation set that is not the test set.

use crate::dataset::{Dataset, Sample};
use crate::decode::DecodeSettings;
use crate::grasp::Rect;
use crate::metric::{IouMode, MetricSettings};
use serde::{Deserialize, Serialize};

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default,
)]
pub enum Protocol {
    /// GR-ConvNet v0.3.0 and later (`compat`).
    #[default]
    #[serde(rename = "grconvnet", alias = "compat")]
    GrConvNet,
    /// GR-ConvNet v0.1.0 to v0.2.2.
    #[serde(rename = "grconvnet-0.2")]
    GrConvNet02,
    /// GG-CNN.
    #[serde(rename = "ggcnn")]
    GgCnn,
    /// Exact polygons, 30 degrees (OCID-style evaluators).
    #[serde(rename = "exact")]
    Exact,
    /// Exact polygons, 10 degrees (the RGD evaluator).
    #[serde(rename = "rgd")]
    Rgd,
    /// The corrected protocol.
    #[serde(rename = "strict")]
    Strict,
}

/// Every protocol, in the order tables list them.
pub const ALL: [Protocol; 6] = [
    Protocol::GrConvNet,
    Protocol::GrConvNet02,
    Protocol::GgCnn,
    Protocol::Exact,
    Protocol::Rgd,
    Protocol::Strict,
];

impl Protocol {
    pub fn metric(self) -> MetricSettings {
        let base = MetricSettings::reference();
        match self {
            Protocol::GrConvNet | Protocol::GgCnn => base,
            Protocol::GrConvNet02 => MetricSettings {
                iou_mode: IouMode::RasterBefore018,
                ..base
            },
            Protocol::Exact | Protocol::Strict => MetricSettings {
                iou_mode: IouMode::Exact,
                angle_inclusive: self == Protocol::Strict,
                ..base
            },
            Protocol::Rgd => MetricSettings {
                iou_mode: IouMode::Exact,
                angle_inclusive: false,
                ..base
            }
            .with_angle_deg(10.0),
        }
    }

    pub fn decode(self) -> DecodeSettings {
        let base = DecodeSettings::reference();
        match self {
            Protocol::GrConvNet02 => DecodeSettings {
                min_distance: 10,
                threshold: 0.02,
                ..base
            },
            Protocol::Strict => DecodeSettings {
                blur_vectors: true,
                ..base
            },
            _ => base,
        }
    }

    /// Whether truth corners of Cornell-format files are rounded to integers, as the reference readers
    /// do (`int(round(float))`); the exact evaluators and `strict` keep the annotated floats.
    pub fn rounds_cornell_corners(self) -> bool {
        matches!(
            self,
            Protocol::GrConvNet | Protocol::GrConvNet02 | Protocol::GgCnn
        )
    }

    /// Whether a Cornell-style test crop is centred on the labels (every protocol but `strict`, which
    /// crops the image's centre).
    pub fn label_centred_crop(self) -> bool {
        self != Protocol::Strict
    }

    /// Whether a resized dataset (Jacquard) is scored in the network's frame with its truths truncated
    /// to integers, as the reference pipelines hold them at test time; otherwise in the file's pixels.
    pub fn scores_in_network_frame(self) -> bool {
        self.rounds_cornell_corners()
    }

    /// Whether training selects its `best` epoch on a validation set that is not the test set (`strict`);
    /// the reference pipelines select on the test set.
    pub fn selects_on_validation(self) -> bool {
        self == Protocol::Strict
    }

    /// Whether a network trains on its authors' width target (GR-ConvNet's opening / (output / 2)) or on
    /// the one scale decoding multiplies by (opening / 150, GG-CNN's and `strict`'s).
    pub fn authors_width_target(self) -> bool {
        !matches!(self, Protocol::GgCnn | Protocol::Strict)
    }

    /// The protocol whose view (crop) this one runs a network on: protocols that share a view share one
    /// forward pass in `eval --protocol all`.
    pub fn view(self) -> Protocol {
        if self.label_centred_crop() {
            Protocol::GrConvNet
        } else {
            Protocol::Strict
        }
    }

    /// The truth rectangles of a sample as this protocol scores them (and trains on them): Cornell-format
    /// corners rounded where the protocol rounds them, as given otherwise.
    pub fn truth_rects(self, dataset: &Dataset, sample: &Sample) -> Vec<Rect> {
        if self.rounds_cornell_corners() && dataset.format.rounds_corners() {
            sample.positives.iter().map(Rect::rounded).collect()
        } else {
            sample.positives.clone()
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Protocol::GrConvNet => "grconvnet",
            Protocol::GrConvNet02 => "grconvnet-0.2",
            Protocol::GgCnn => "ggcnn",
            Protocol::Exact => "exact",
            Protocol::Rgd => "rgd",
            Protocol::Strict => "strict",
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Protocol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "compat" {
            return Ok(Protocol::GrConvNet);
        }
        ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| {
            let names: Vec<&str> = ALL.iter().map(|p| p.name()).collect();
            format!(
                "unknown protocol {s:?}: expected {} (compat is grconvnet)",
                names.join(", ")
            )
        })
    }
}

/// One protocol, or all of them (`cfra eval --protocol all`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProtocolChoice {
    One(Protocol),
    All,
}

impl ProtocolChoice {
    pub fn protocols(self) -> Vec<Protocol> {
        match self {
            ProtocolChoice::One(p) => vec![p],
            ProtocolChoice::All => ALL.to_vec(),
        }
    }
}

impl std::str::FromStr for ProtocolChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "all" {
            Ok(ProtocolChoice::All)
        } else {
            s.parse().map(ProtocolChoice::One)
        }
    }
}

pub mod choices;
