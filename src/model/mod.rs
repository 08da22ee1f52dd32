//! The networks, their layers and kernels, and nothing else: [`cfra`] (the architecture and its
//! variants), [`grconvnet`] (the GR-ConvNet baseline), [`ggcnn`] (the GG-CNN and GG-CNN2 baselines),
//! [`GraspNet`] (what training and evaluation need of any of them), [`init`] (deterministic
//! initialisation), [`loss`], [`kernels`] (the CPU kernels they run on), [`export`] (a network as an
//! ONNX file). This layer knows no dataset,
//! pipeline or protocol: a network states what it does both ways a protocol may ask ([`ArchSettings`]) and the
//! caller chooses. Files of weights belong to the loader (`loader`), the optimiser and a run's
//! settings to training (`train`).

pub mod cfra;
pub mod export;
pub mod ggcnn;
pub mod grconvnet;
pub mod init;
pub use cfra_kernels as kernels;
pub mod loss;

pub use crate::input::TargetWidth;
use crate::input::{Input, NetworkInput, Normalisation, CORNELL_CROP};
use candle_core::{Result, Tensor};
pub use cfra::{Cfra, CfraSettings, FrLayout, Variant};
use serde::{Deserialize, Serialize};

/// The architectures `cfra` builds, trains and loads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    #[default]
    Cfra,
    GrConvNet,
    GgCnn,
    GgCnn2,
}

impl Arch {
    pub const ALL: [Arch; 4] = [Arch::Cfra, Arch::GrConvNet, Arch::GgCnn, Arch::GgCnn2];

    pub fn name(self) -> &'static str {
        match self {
            Arch::Cfra => "cfra",
            Arch::GrConvNet => "grconvnet",
            Arch::GgCnn => "ggcnn",
            Arch::GgCnn2 => "ggcnn2",
        }
    }

    /// How it is named in captions and tables.
    pub fn title(self) -> &'static str {
        match self {
            Arch::Cfra => "CFRA",
            Arch::GrConvNet => "GR-ConvNet",
            Arch::GgCnn => "GG-CNN",
            Arch::GgCnn2 => "GG-CNN2",
        }
    }
}

impl std::str::FromStr for Arch {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Arch::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                format!("unknown architecture {s:?}: expected cfra, grconvnet, ggcnn or ggcnn2")
            })
    }
}

impl std::fmt::Display for Arch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What builds a network: what a checkpoint's sidecar records of it (its fields sit at the sidecar's
/// top level).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkSettings {
    /// The architecture (absent in checkpoints from before baselines were trained: CFRA).
    #[serde(default)]
    pub arch: Arch,
    /// CFRA's widths and layout; for every architecture the input size and the RGB centring.
    pub config: CfraSettings,
    /// CFRA's ablation variant (`full` for other architectures).
    pub variant: Variant,
    pub input: Input,
    /// GR-ConvNet's channel size and dropout probability.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropout: Option<f64>,
}

impl NetworkSettings {
    /// What the network takes in, as the data pipeline needs it ([`GraspNet::network_input`] of the
    /// network these settings build; built on the CPU to ask it).
    pub fn network_input(&self) -> Result<NetworkInput> {
        Ok(self.build(0, &candle_core::Device::Cpu)?.0.network_input())
    }

    /// The network, its variables initialised from `seed` as its architecture's authors do.
    pub fn build(
        &self,
        seed: u64,
        device: &candle_core::Device,
    ) -> Result<(Box<dyn GraspNet>, candle_nn::VarMap)> {
        match self.arch {
            Arch::Cfra => {
                let (net, varmap) =
                    cfra::build(&self.config, self.variant, self.input, seed, device)?;
                Ok((Box::new(net), varmap))
            }
            Arch::GrConvNet => {
                let config = grconvnet::GrConvNetSettings {
                    input_channels: self.input.channels(),
                    channel_size: self.channel_size.unwrap_or(grconvnet::DEFAULT_CHANNEL_SIZE),
                };
                let dropout = self.dropout.unwrap_or(0.0);
                let (net, varmap) =
                    grconvnet::build(config, self.config.input_size, dropout, seed, device)?;
                Ok((Box::new(net), varmap))
            }
            Arch::GgCnn | Arch::GgCnn2 => {
                let (channels, size) = (self.input.channels(), self.config.input_size);
                let (net, varmap) = ggcnn::build(self.arch, channels, size, seed, device)?;
                Ok((Box::new(net), varmap))
            }
        }
    }
}

/// The per-map loss a network trains with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossKind {
    /// Smooth L1 (beta 1): CFRA, GR-ConvNet.
    SmoothL1,
    /// Mean squared error: GG-CNN.
    SquaredError,
}

/// How a network is trained and fed, as its authors did: the loss and its weights of the four maps (q,
/// cos, sin, width), the opening a width target of 1 stands for, and the side of the window cropped
/// from a Cornell-style image (before resampling to the input size).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArchSettings {
    pub loss: LossKind,
    pub loss_weights: [f64; 4],
    pub target_width: TargetWidth,
    pub window: usize,
}

/// What training and evaluation need of a grasp network, whichever architecture: the input it takes
/// (channels as the pipeline builds them: R, G, B, then depth), its input size and RGB centring, its
/// maps at inference and in training, and how it is trained.
pub trait GraspNet: Send + Sync {
    fn arch(&self) -> Arch;
    fn input(&self) -> Input;
    fn input_size(&self) -> usize;
    fn normalisation(&self) -> Normalisation;
    /// (B, C, S, S) in the pipeline's channel order -> (B, 4, S, S): q, cos 2 theta, sin 2 theta and
    /// width / the recipe's `target_width`.
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor>;
    /// The maps in training mode (batch statistics; any noise the network trains with, such as
    /// GR-ConvNet's dropout, drawn from `noise_seed`, so a resumed run draws the same).
    fn train_maps(&self, x: &Tensor, noise_seed: u64) -> Result<Tensor>;
    fn arch_settings(&self) -> ArchSettings;
    /// [`GraspNet::infer_maps`] as ONNX nodes on the graph's input `x` (the same channel order): the
    /// value of the (B, 4, S, S) maps (`crate::onnx`).
    fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value>;

    /// What the network takes in, as the data pipeline needs it (size, channels, normalisation, window
    /// and width target): the one value it hands to the layers that prepare its inputs.
    fn network_input(&self) -> NetworkInput {
        let arch = self.arch_settings();
        NetworkInput {
            input: self.input(),
            size: self.input_size(),
            normalisation: self.normalisation(),
            window: arch.window,
            target_width: arch.target_width,
        }
    }
}

impl GraspNet for Cfra {
    fn arch(&self) -> Arch {
        Arch::Cfra
    }
    fn input(&self) -> Input {
        self.input
    }
    fn input_size(&self) -> usize {
        self.config.input_size
    }
    fn normalisation(&self) -> Normalisation {
        self.config.normalisation
    }
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
    fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value> {
        Cfra::export(self, g, x)
    }
    fn train_maps(&self, x: &Tensor, _noise_seed: u64) -> Result<Tensor> {
        self.forward_t(x, true)
    }
    /// The paper's loss weights (Q 1.2) and the reference's width scale.
    fn arch_settings(&self) -> ArchSettings {
        ArchSettings {
            loss: LossKind::SmoothL1,
            loss_weights: loss::CFRA_WEIGHTS,
            target_width: TargetWidth::UNIFORM,
            window: CORNELL_CROP,
        }
    }
}
