//! GG-CNN and GG-CNN2 (Morrison, Corke, Leitner, "Closing the loop for robotic grasping: a real-time, generative
//! grasp synthesis approach", RSS 2018) as its authors' PyTorch port (`GGCNN` of their `models/ggcnn.py`,
//! read for its layers), a baseline beside CFRA.
//!
//! Layout: three convolutions (9x9 stride 3 to 32 channels, padding 3; 5x5 stride 2 to 16, padding 2;
//! 3x3 stride 2 to 8, padding 1), three transposed convolutions (3x3 stride 2 to 8, padding 1; 5x5
//! stride 2 to 16, padding 2; 9x9 stride 3 to 32, padding 3; each with output padding 1), every one with
//! a bias and a ReLU, no batch norm, then four 2x2 heads (q, cos, sin, width). The sizes close (output
//! = input) when the input size is a multiple of 12: its authors run it at 300. Parameter names are
//! theirs (`conv1.weight`, `convt3.bias`, `pos_output.weight`). It runs through the fast CPU kernels
//! (forward and backward) or candle's own ops; it takes the pipeline's channels as they are (its authors
//! feed depth alone).

use super::kernels::{self, Ctx, Kernels};
use candle_core::{Result, Tensor};
use candle_nn::{
    conv2d, conv_transpose2d, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig,
    VarBuilder,
};

/// The window GG-CNN's authors crop from a Cornell image, and the input size they run it at.
pub const AUTHORS_SIZE: usize = 300;

/// Why GG-CNN cannot run at `size`, if it cannot.
pub fn check_input_size(size: usize) -> std::result::Result<(), String> {
    if size.is_multiple_of(12) && size >= 12 {
        Ok(())
    } else {
        Err(format!(
            "GG-CNN's layers give back its input size only for a multiple of 12 (its authors': \
             {AUTHORS_SIZE}), not {size}"
        ))
    }
}

/// The network.
#[derive(Debug, Clone)]
pub struct GgCnn {
    pub input_channels: usize,
    pub input_size: usize,
    convs: [Conv2d; 3],
    convts: [ConvTranspose2d; 3],
    heads: [Conv2d; 4],
}

impl GgCnn {
    pub fn new(input_channels: usize, input_size: usize, vb: VarBuilder) -> Result<Self> {
        let conv =
            |cin: usize, cout: usize, k: usize, stride: usize, padding: usize, name: &str| {
                let cfg = Conv2dConfig {
                    stride,
                    padding,
                    ..Default::default()
                };
                conv2d(cin, cout, k, cfg, vb.pp(name))
            };
        let convt =
            |cin: usize, cout: usize, k: usize, stride: usize, padding: usize, name: &str| {
                let cfg = ConvTranspose2dConfig {
                    stride,
                    padding,
                    output_padding: 1,
                    dilation: 1,
                };
                conv_transpose2d(cin, cout, k, cfg, vb.pp(name))
            };
        let head = |name: &str| conv2d(32, 1, 2, Default::default(), vb.pp(name));
        Ok(GgCnn {
            input_channels,
            input_size,
            convs: [
                conv(input_channels, 32, 9, 3, 3, "conv1")?,
                conv(32, 16, 5, 2, 2, "conv2")?,
                conv(16, 8, 3, 2, 1, "conv3")?,
            ],
            convts: [
                convt(8, 8, 3, 2, 1, "convt1")?,
                convt(8, 16, 5, 2, 2, "convt2")?,
                convt(16, 32, 9, 3, 3, "convt3")?,
            ],
            heads: [
                head("pos_output")?,
                head("cos_output")?,
                head("sin_output")?,
                head("width_output")?,
            ],
        })
    }

    /// (B, C, S, S) -> (B, 4, S, S) with the kernels chosen (no batch norm: training and inference
    /// differ only in that gradients are kept).
    pub fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let mut y = x.clone();
        for conv in &self.convs {
            y = kernels::conv2d(conv, &y, ctx)?.relu()?;
        }
        for convt in &self.convts {
            y = kernels::conv_transpose2d(convt, &y, ctx)?.relu()?;
        }
        kernels::heads(&self.heads, &y, ctx)
    }
}

/// A GG-CNN for training, initialised from `seed` as its authors do (see `grconvnet::build`: the same
/// rule, Xavier uniform weights and PyTorch's default biases).
pub fn build(
    input_channels: usize,
    input_size: usize,
    seed: u64,
    device: &candle_core::Device,
) -> Result<(GgCnn, candle_nn::VarMap)> {
    check_input_size(input_size).map_err(candle_core::Error::Msg)?;
    let varmap = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, device);
    let net = GgCnn::new(input_channels, input_size, vb)?;
    super::grconvnet::initialise(&varmap, seed)?;
    Ok((net, varmap))
}

impl super::GraspNet for GgCnn {
    fn arch(&self) -> super::Arch {
        super::Arch::GgCnn
    }
    fn input(&self) -> super::Input {
        super::Input::of_channels(self.input_channels)
    }
    fn input_size(&self) -> usize {
        self.input_size
    }
    fn normalisation(&self) -> super::Normalisation {
        super::Normalisation::SharedMean
    }
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor> {
        let kernels = Kernels::Fast;
        self.run(
            x,
            Ctx {
                train: false,
                kernels,
            },
        )
    }
    fn train_maps(&self, x: &Tensor, _noise_seed: u64) -> Result<Tensor> {
        let kernels = Kernels::Fast;
        self.run(
            x,
            Ctx {
                train: true,
                kernels,
            },
        )
    }
    /// Its authors' loss (`compute_loss`: the four mean squared errors, unweighted), width target
    /// opening / 150, and their 300-pixel Cornell window.
    fn recipe(&self, _protocol: crate::Protocol) -> super::Recipe {
        recipe()
    }
}

/// GG-CNN2 (`GGCNN2` of the same authors' `models/ggcnn2.py`, their default sizes): an 11x11 and a 5x5
/// convolution to 16 channels, a 2x2 max pool, two 5x5 convolutions (16), a max pool, two 5x5 dilated
/// convolutions to 32 (dilation 2 and 4, padding keeping the size), two 3x3 stride-2 transposed
/// convolutions to 16 (padding 1, output padding 1), a ReLU after each, and four 1x1 heads. Sizes close
/// on a multiple of 4. Parameter names are theirs (`features.0.weight` ... `features.16.bias`, the index
/// in their `nn.Sequential`).
#[derive(Debug, Clone)]
pub struct GgCnn2 {
    pub input_channels: usize,
    pub input_size: usize,
    /// The convolutions before each pool, the dilated ones, and the transposed ones.
    stages: [Vec<Conv2d>; 3],
    convts: [ConvTranspose2d; 2],
    heads: [Conv2d; 4],
}

/// Why GG-CNN2 cannot run at `size`, if it cannot.
pub fn check_input_size2(size: usize) -> std::result::Result<(), String> {
    if size.is_multiple_of(4) && size >= 4 {
        Ok(())
    } else {
        Err(format!(
            "GG-CNN2's layers give back its input size only for a multiple of 4 (its authors': \
             {AUTHORS_SIZE}), not {size}"
        ))
    }
}

impl GgCnn2 {
    pub fn new(input_channels: usize, input_size: usize, vb: VarBuilder) -> Result<Self> {
        let f = vb.pp("features");
        let conv = |cin: usize, cout: usize, k: usize, dilation: usize, index: usize| {
            let cfg = Conv2dConfig {
                padding: k / 2 * dilation,
                dilation,
                ..Default::default()
            };
            conv2d(cin, cout, k, cfg, f.pp(index.to_string()))
        };
        let convt = |cin: usize, cout: usize, index: usize| {
            let cfg = ConvTranspose2dConfig {
                stride: 2,
                padding: 1,
                output_padding: 1,
                dilation: 1,
            };
            conv_transpose2d(cin, cout, 3, cfg, f.pp(index.to_string()))
        };
        let head = |name: &str| conv2d(16, 1, 1, Default::default(), vb.pp(name));
        Ok(GgCnn2 {
            input_channels,
            input_size,
            stages: [
                vec![conv(input_channels, 16, 11, 1, 0)?, conv(16, 16, 5, 1, 2)?],
                vec![conv(16, 16, 5, 1, 5)?, conv(16, 16, 5, 1, 7)?],
                vec![conv(16, 32, 5, 2, 10)?, conv(32, 32, 5, 4, 12)?],
            ],
            convts: [convt(32, 16, 14)?, convt(16, 16, 16)?],
            heads: [
                head("pos_output")?,
                head("cos_output")?,
                head("sin_output")?,
                head("width_output")?,
            ],
        })
    }

    /// (B, C, S, S) -> (B, 4, S, S) with the kernels chosen.
    pub fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let mut y = x.clone();
        for (k, stage) in self.stages.iter().enumerate() {
            for conv in stage {
                y = kernels::conv2d(conv, &y, ctx)?.relu()?;
            }
            if k < 2 {
                y = y.max_pool2d(2)?;
            }
        }
        for convt in &self.convts {
            y = kernels::conv_transpose2d(convt, &y, ctx)?.relu()?;
        }
        kernels::heads(&self.heads, &y, ctx)
    }
}

/// A GG-CNN2 for training, initialised as GG-CNN.
pub fn build2(
    input_channels: usize,
    input_size: usize,
    seed: u64,
    device: &candle_core::Device,
) -> Result<(GgCnn2, candle_nn::VarMap)> {
    check_input_size2(input_size).map_err(candle_core::Error::Msg)?;
    let varmap = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, device);
    let net = GgCnn2::new(input_channels, input_size, vb)?;
    super::grconvnet::initialise(&varmap, seed)?;
    Ok((net, varmap))
}

/// GG-CNN's and GG-CNN2's shared recipe (see [`GgCnn`]'s).
fn recipe() -> super::Recipe {
    super::Recipe {
        loss: super::LossKind::SquaredError,
        loss_weights: [1.0; 4],
        target_width: crate::pipeline::WIDTH_SCALE,
        window: AUTHORS_SIZE,
    }
}

impl super::GraspNet for GgCnn2 {
    fn arch(&self) -> super::Arch {
        super::Arch::GgCnn2
    }
    fn input(&self) -> super::Input {
        super::Input::of_channels(self.input_channels)
    }
    fn input_size(&self) -> usize {
        self.input_size
    }
    fn normalisation(&self) -> super::Normalisation {
        super::Normalisation::SharedMean
    }
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor> {
        let kernels = Kernels::Fast;
        self.run(
            x,
            Ctx {
                train: false,
                kernels,
            },
        )
    }
    fn train_maps(&self, x: &Tensor, _noise_seed: u64) -> Result<Tensor> {
        let kernels = Kernels::Fast;
        self.run(
            x,
            Ctx {
                train: true,
                kernels,
            },
        )
    }
    fn recipe(&self, _protocol: crate::Protocol) -> super::Recipe {
        recipe()
    }
}
