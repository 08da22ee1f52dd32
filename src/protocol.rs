//! The two evaluation protocols every report names.
//!
//! `compat` is what the reference pipelines do (raster IoU, Cornell corners rounded half to even, the angle
//! map blurred across its wrap, label-centred test crops), so numbers compare with papers. `strict` is the
//! corrected protocol: exact IoU on the annotated coordinates, cos and sin blurred before the angle is taken,
//! crops that use no label, and epochs selected on a validation set that is not the test set.

use crate::decode::DecodeParams;
use crate::metric::MetricParams;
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
    pub fn metric(self) -> MetricParams {
        match self {
            Protocol::Compat => MetricParams::compat(),
            Protocol::Strict => MetricParams::strict(),
        }
    }

    pub fn decode(self) -> DecodeParams {
        match self {
            Protocol::Compat => DecodeParams::compat(),
            Protocol::Strict => DecodeParams::strict(),
        }
    }

    /// Whether truth corners of Cornell-format files are rounded to integers, as the reference reader does.
    pub fn rounds_cornell_corners(self) -> bool {
        self == Protocol::Compat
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
