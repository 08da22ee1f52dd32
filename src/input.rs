//! What a network is fed, in the terms both the networks and the data pipeline use: which channels go
//! in ([`Input`]), how its RGB planes are centred ([`Normalisation`]), the scale of the width map
//! ([`WIDTH_SCALE`]) and the side of the window a Cornell-style picture is viewed through
//! ([`CORNELL_CROP`]), the width target ([`TargetWidth`]) and all of them as one description of a
//! network's input ([`NetworkInput`]). It sits below `dataset`, `pipeline` and `model` so that none of them needs another
//! for these words.

use serde::{Deserialize, Serialize};

/// The side of the window a cropped picture is viewed through (Cornell and the multi-object set).
pub const CORNELL_CROP: usize = 224;

/// Which image channels go in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Input {
    Rgb,
    Depth,
    Rgbd,
}

impl Input {
    pub fn channels(self) -> usize {
        match self {
            Input::Rgb => 3,
            Input::Depth => 1,
            Input::Rgbd => 4,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Input::Rgb => "rgb",
            Input::Depth => "depth",
            Input::Rgbd => "rgbd",
        }
    }

    pub fn needs_depth(self) -> bool {
        self != Input::Rgb
    }

    /// The input of a network that takes `channels` channels (1 depth, 3 RGB, 4 RGB-D).
    pub fn of_channels(channels: usize) -> Input {
        match channels {
            1 => Input::Depth,
            3 => Input::Rgb,
            _ => Input::Rgbd,
        }
    }
}

impl std::fmt::Display for Input {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Input {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "rgb" => Ok(Input::Rgb),
            "depth" => Ok(Input::Depth),
            "rgbd" => Ok(Input::Rgbd),
            other => Err(format!(
                "unknown input {other:?}: expected rgb, depth or rgbd"
            )),
        }
    }
}

/// How the RGB planes of an input are centred (after dividing by 255).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Normalisation {
    /// One mean over the three planes, as the reference's `Image.normalise`.
    SharedMean,
    /// One mean a plane (the first releases).
    #[default]
    PerChannelMean,
}

/// Decoding multiplies the width map by this, and width targets are opening / this unless a network's
/// recipe says otherwise.
pub const WIDTH_SCALE: f64 = 150.0;

/// The opening a width target of 1 stands for, both ways a run may train: as the network's authors
/// did (what the reference protocol reproduces), and on the one scale decoding multiplies every
/// network's width map by ([`WIDTH_SCALE`], what the corrected protocol uses, so decoded widths are the
/// openings trained on). The network states both; the caller's protocol picks one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TargetWidth {
    pub authors: f64,
    pub corrected: f64,
}

impl TargetWidth {
    /// The same scale both ways: [`WIDTH_SCALE`].
    pub const UNIFORM: TargetWidth = TargetWidth {
        authors: WIDTH_SCALE,
        corrected: WIDTH_SCALE,
    };
}

/// What a network takes in, as the data pipeline needs to know it: its channels, its square input's
/// side, how its RGB planes are centred, the window cut from a Cornell-style picture, and the width
/// target both ways. A network hands this out (`GraspNet::network_input`); the pipeline and the input
/// cache take it instead of the network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkInput {
    pub input: Input,
    /// The side of the square input, pixels.
    pub size: usize,
    pub normalisation: Normalisation,
    /// The side (image pixels) of the window cropped from a Cornell-style picture.
    pub window: usize,
    pub target_width: TargetWidth,
}
