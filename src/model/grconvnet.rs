//! GR-ConvNet (Kumra, Joshi, Sahin, "Antipodal robotic grasping using generative residual convolutional
//! neural network", IROS 2020), its authors' version 3 (`GenerativeResnet` of their
//! `inference/models/grconvnet3.py`), as a baseline beside CFRA, in Candle.
//!
//! Layout (C = the channel size, 32 by default, 16 in the published Cornell RGB-D weights):
//! a 9x9 convolution to C, two 4x4 stride-2 convolutions to 2C and 4C (each + batch norm + ReLU); five
//! residual blocks (3x3 conv + BN + ReLU, 3x3 conv + BN, plus the input, no ReLU after the sum); a 4x4
//! stride-2 transposed convolution to 2C (padding 1, output padding 1) and another to C (padding 2, output
//! padding 1), each + BN + ReLU, giving S + 1 pixels; a 9x9 transposed convolution (C to C, no BN or
//! ReLU); four 2x2 convolutions (q, cos, sin, width) back to S x S, each behind a dropout at training.
//! Every convolution has a bias. Parameter names are the authors' (`conv1.weight`, `res3.bn2.running_var`,
//! `pos_output.bias`), so `cfra import` output loads as it is.
//!
//! It runs through the fast CPU kernels (`super::kernels`: each convolution + batch norm + ReLU one op,
//! the four heads one convolution), forward and backward, or candle's own ops (`Kernels::Candle`, the
//! reference, and on other devices). Training it is not wired into `cfra train` yet, and the authors'
//! dropout before the heads (used in their training only) is not written. Its authors feed RGB-D as depth, R, G, B; [`super::GraspNet`]
//! reorders the pipeline's R, G, B, depth planes to that.

use super::kernels::{self, Ctx, Kernels};
use candle_core::{Module, Result, Tensor};
use candle_nn::{
    batch_norm, conv2d, conv_transpose2d, BatchNorm, BatchNormConfig, Conv2d, Conv2dConfig,
    ConvTranspose2d, ConvTranspose2dConfig, VarBuilder,
};

/// Sizes of a GR-ConvNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrConfig {
    /// Input channels: 1 (depth), 3 (RGB) or 4 (depth, R, G, B, in the authors' order).
    pub input_channels: usize,
    pub channel_size: usize,
}

#[derive(Debug, Clone)]
struct ResidualBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
}

impl ResidualBlock {
    fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let same = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        Ok(ResidualBlock {
            conv1: conv2d(c, c, 3, same, vb.pp("conv1"))?,
            bn1: batch_norm(c, BatchNormConfig::default(), vb.pp("bn1"))?,
            conv2: conv2d(c, c, 3, same, vb.pp("conv2"))?,
            bn2: batch_norm(c, BatchNormConfig::default(), vb.pp("bn2"))?,
        })
    }

    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let y = kernels::conv_bn(&self.conv1, &self.bn1, true, x, ctx)?;
        let y = kernels::conv_bn(&self.conv2, &self.bn2, false, &y, ctx)?;
        y + x
    }
}

/// The network.
#[derive(Debug, Clone)]
pub struct GrConvNet {
    pub config: GrConfig,
    /// The input size it is run at (it is fully convolutional; its authors' Cornell setting is 224).
    pub input_size: usize,
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    conv3: Conv2d,
    bn3: BatchNorm,
    res: Vec<ResidualBlock>,
    conv4: ConvTranspose2d,
    bn4: BatchNorm,
    conv5: ConvTranspose2d,
    bn5: BatchNorm,
    conv6: ConvTranspose2d,
    heads: [Conv2d; 4],
}

impl GrConvNet {
    pub fn new(config: GrConfig, vb: VarBuilder) -> Result<Self> {
        let c = config.channel_size;
        let bn = |n: usize, name: &str| batch_norm(n, BatchNormConfig::default(), vb.pp(name));
        let down = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let up = |padding: usize| ConvTranspose2dConfig {
            padding,
            output_padding: 1,
            stride: 2,
            dilation: 1,
        };
        let head = |name: &str| conv2d(c, 1, 2, Default::default(), vb.pp(name));
        Ok(GrConvNet {
            config,
            input_size: 224,
            conv1: conv2d(
                config.input_channels,
                c,
                9,
                Conv2dConfig {
                    padding: 4,
                    ..Default::default()
                },
                vb.pp("conv1"),
            )?,
            bn1: bn(c, "bn1")?,
            conv2: conv2d(c, 2 * c, 4, down, vb.pp("conv2"))?,
            bn2: bn(2 * c, "bn2")?,
            conv3: conv2d(2 * c, 4 * c, 4, down, vb.pp("conv3"))?,
            bn3: bn(4 * c, "bn3")?,
            res: (1..=5)
                .map(|i| ResidualBlock::new(4 * c, vb.pp(format!("res{i}"))))
                .collect::<Result<_>>()?,
            conv4: conv_transpose2d(4 * c, 2 * c, 4, up(1), vb.pp("conv4"))?,
            bn4: bn(2 * c, "bn4")?,
            conv5: conv_transpose2d(2 * c, c, 4, up(2), vb.pp("conv5"))?,
            bn5: bn(c, "bn5")?,
            conv6: conv_transpose2d(
                c,
                c,
                9,
                ConvTranspose2dConfig {
                    padding: 4,
                    output_padding: 0,
                    stride: 1,
                    dilation: 1,
                },
                vb.pp("conv6"),
            )?,
            heads: [
                head("pos_output")?,
                head("cos_output")?,
                head("sin_output")?,
                head("width_output")?,
            ],
        })
    }

    /// Reads the sizes from a weight file's tensors (`conv1.weight` is (C, input channels, 9, 9)).
    pub fn config_of(vb: &VarBuilder) -> Option<GrConfig> {
        let w = vb.get_unchecked("conv1.weight").ok()?;
        let (c, cin, kh, kw) = w.dims4().ok()?;
        (kh == 9 && kw == 9).then_some(GrConfig {
            input_channels: cin,
            channel_size: c,
        })
    }

    /// (B, C, S, S) -> (B, 4, S, S): q, cos 2 theta, sin 2 theta, width, with the fast kernels on the
    /// CPU (candle's ops elsewhere). At inference the batch norms use their running statistics; in
    /// training their batch statistics (and update the running ones).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let kernels = Kernels::Fast;
        self.run(x, Ctx { train, kernels })
    }

    /// Inference (`forward_t(x, false)`).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }

    /// The forward pass with the kernels chosen.
    pub fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let mut y = kernels::conv_bn(&self.conv1, &self.bn1, true, x, ctx)?;
        y = kernels::conv_bn(&self.conv2, &self.bn2, true, &y, ctx)?;
        y = kernels::conv_bn(&self.conv3, &self.bn3, true, &y, ctx)?;
        for block in &self.res {
            y = block.run(&y, ctx)?;
        }
        y = kernels::conv_transpose_bn(&self.conv4, &self.bn4, true, &y, ctx)?;
        y = kernels::conv_transpose_bn(&self.conv5, &self.bn5, true, &y, ctx)?;
        y = kernels::conv_transpose2d(&self.conv6, &y, ctx)?;
        if ctx.kernels == Kernels::Candle {
            let maps: Vec<Tensor> = self
                .heads
                .iter()
                .map(|h| h.forward(&y))
                .collect::<Result<_>>()?;
            return Tensor::cat(&maps, 1);
        }
        // The four heads as one 4-channel 2x2 convolution.
        let cat = |f: &dyn Fn(&Conv2d) -> Option<Tensor>| -> Result<Tensor> {
            let parts: Vec<Tensor> = self.heads.iter().filter_map(f).collect();
            Tensor::cat(&parts, 0)
        };
        let head = Conv2d::new(
            cat(&|h| Some(h.weight().clone()))?,
            Some(cat(&|h| h.bias().cloned())?),
            Default::default(),
        );
        kernels::conv2d(&head, &y, ctx)
    }
}

impl GrConvNet {
    /// The network of a weight file: safetensors under the authors' names (`cfra import` output), or a
    /// PyTorch checkpoint read directly (`crate::torch_file`, nothing executed).
    pub fn load(path: &std::path::Path, device: &candle_core::Device) -> crate::Result<Self> {
        let is_safetensors = path.extension().is_some_and(|e| e == "safetensors");
        let tensors = if is_safetensors {
            candle_core::safetensors::load(path, device)
                .map_err(|e| crate::Error::format(path, e.to_string()))?
        } else {
            crate::torch_file::to_candle(&crate::torch_file::read(path)?, device)?
        };
        let vb = VarBuilder::from_tensors(tensors, candle_core::DType::F32, device);
        let config = Self::config_of(&vb).ok_or_else(|| {
            crate::Error::format(path, "not GR-ConvNet weights (no 9x9 conv1.weight)")
        })?;
        Self::new(config, vb).map_err(|e| crate::Error::format(path, e.to_string()))
    }
}

impl super::GraspNet for GrConvNet {
    fn input(&self) -> super::Input {
        match self.config.input_channels {
            1 => super::Input::Depth,
            3 => super::Input::Rgb,
            _ => super::Input::Rgbd,
        }
    }
    fn input_size(&self) -> usize {
        self.input_size
    }
    fn normalisation(&self) -> super::Normalisation {
        super::Normalisation::SharedMean
    }
    /// The pipeline's R, G, B, depth planes reordered to the authors' depth, R, G, B.
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor> {
        if self.config.input_channels == 4 {
            let reordered = Tensor::cat(&[x.narrow(1, 3, 1)?, x.narrow(1, 0, 3)?], 1)?;
            self.forward(&reordered)
        } else {
            self.forward(x)
        }
    }
}
