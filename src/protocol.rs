//! The two evaluation protocols every report names.
//!
//! `compat` is what the reference pipelines do (raster IoU, Cornell corners rounded half to even, the angle
//! map blurred across its wrap, label-centred test crops), so numbers compare with papers. `strict` is the
//! corrected protocol: exact IoU on the annotated coordinates, cos and sin blurred before the angle is taken,
//! crops that use no label, and epochs selected on a validation set that is not the test set.

use crate::dataset::{Dataset, Sample};
use crate::decode::DecodeSettings;
use crate::grasp::Rect;
use crate::metric::MetricSettings;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// The reference pipelines' protocol.
    #[default]
    Compat,
    /// The corrected protocol.
    Strict,
}

impl Protocol {
    pub fn metric(self) -> MetricSettings {
        match self {
            Protocol::Compat => MetricSettings::compat(),
            Protocol::Strict => MetricSettings::strict(),
        }
    }

    pub fn decode(self) -> DecodeSettings {
        match self {
            Protocol::Compat => DecodeSettings::compat(),
            Protocol::Strict => DecodeSettings::strict(),
        }
    }

    /// Whether truth corners of Cornell-format files are rounded to integers, as the reference reader does.
    pub fn rounds_cornell_corners(self) -> bool {
        self == Protocol::Compat
    }

    /// `compat` under the reference protocol, `strict` under the corrected one: how a caller picks what
    /// a lower layer states both ways (a network's width target, for one).
    pub fn choose<T>(self, compat: T, strict: T) -> T {
        match self {
            Protocol::Compat => compat,
            Protocol::Strict => strict,
        }
    }

    /// The truth rectangles of a sample as this protocol scores them (and trains on them): Cornell-format
    /// corners rounded under `compat`, as given otherwise.
    pub fn truth_rects(self, dataset: &Dataset, sample: &Sample) -> Vec<Rect> {
        if self.rounds_cornell_corners() && dataset.format.rounds_corners() {
            sample.positives.iter().map(Rect::rounded).collect()
        } else {
            sample.positives.clone()
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Protocol::Compat => "compat",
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
        match s {
            "compat" => Ok(Protocol::Compat),
            "strict" => Ok(Protocol::Strict),
            other => Err(format!(
                "unknown protocol {other:?}: expected compat or strict"
            )),
        }
    }
}
