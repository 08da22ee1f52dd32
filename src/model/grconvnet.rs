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
//! reference, and on other devices). [`build`] initialises it as its authors do for `cfra train`, and
//! in training each head sees its own seeded dropout mask ([`GrConvNet::run_with`]). Its authors feed
//! RGB-D as depth, R, G, B; [`super::GraspNet`] reorders the pipeline's R, G, B, depth planes to that.

use super::kernels::{self, Ctx, Kernels};
use candle_core::{Result, Tensor};
use candle_nn::{
    batch_norm, conv2d, conv_transpose2d, BatchNorm, BatchNormConfig, Conv2d, Conv2dConfig,
    ConvTranspose2d, ConvTranspose2dConfig, VarBuilder,
};

/// Sizes of a GR-ConvNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrConvNetSettings {
    /// Input channels: 1 (depth), 3 (RGB) or 4 (depth, R, G, B, in the authors' order).
    pub input_channels: usize,
    pub channel_size: usize,
}

/// The authors' training script's defaults (`train_network.py`: `--channel-size 32`, `--use-dropout 1`,
/// `--dropout-prob 0.1`).
pub const DEFAULT_CHANNEL_SIZE: usize = 32;
pub const DEFAULT_DROPOUT: f64 = 0.1;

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
        kernels::add(&y, x, ctx)
    }
}

/// The network.
#[derive(Debug, Clone)]
pub struct GrConvNet {
    pub config: GrConvNetSettings,
    /// The input size it is run at (it is fully convolutional; its authors' Cornell setting is 224).
    pub input_size: usize,
    /// The probability of dropping a feature before each head in training (0: none).
    pub dropout: f64,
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
    pub fn new(config: GrConvNetSettings, vb: VarBuilder) -> Result<Self> {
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
            dropout: 0.0,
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
    pub fn config_of(vb: &VarBuilder) -> Option<GrConvNetSettings> {
        let w = vb.get_unchecked("conv1.weight").ok()?;
        let (c, cin, kh, kw) = w.dims4().ok()?;
        (kh == 9 && kw == 9).then_some(GrConvNetSettings {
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

    /// The forward pass with the kernels chosen (no dropout).
    pub fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        self.run_with(x, ctx, None)
    }

    /// The forward pass; in training with `noise_seed` given and a dropout probability set, each head
    /// sees its own dropped-out copy of the features (the masks drawn from the seed).
    pub fn run_with(&self, x: &Tensor, ctx: Ctx, noise_seed: Option<u64>) -> Result<Tensor> {
        let mut y = kernels::conv_bn(&self.conv1, &self.bn1, true, x, ctx)?;
        y = kernels::conv_bn(&self.conv2, &self.bn2, true, &y, ctx)?;
        y = kernels::conv_bn(&self.conv3, &self.bn3, true, &y, ctx)?;
        for block in &self.res {
            y = block.run(&y, ctx)?;
        }
        y = kernels::conv_transpose_bn(&self.conv4, &self.bn4, true, &y, ctx)?;
        y = kernels::conv_transpose_bn(&self.conv5, &self.bn5, true, &y, ctx)?;
        y = kernels::conv_transpose2d(&self.conv6, &y, ctx)?;
        if let Some(seed) = noise_seed.filter(|_| ctx.train && self.dropout > 0.0) {
            let maps: Vec<Tensor> = (self.heads.iter().enumerate())
                .map(|(k, h)| {
                    let mask = dropout_mask(y.dims(), self.dropout, seed, k as u64, y.device())?;
                    kernels::conv2d(h, &(&y * mask)?, ctx)
                })
                .collect::<Result<_>>()?;
            return Tensor::cat(&maps, 1);
        }
        kernels::heads(&self.heads, &y, ctx)
    }
}

/// A dropout mask: each element 0 with probability `p`, else 1 / (1 - p) (PyTorch's inverted dropout),
/// drawn from (`seed`, `head`) in parallel blocks, each block from a generator of its own.
fn dropout_mask(
    dims: &[usize],
    p: f64,
    seed: u64,
    head: u64,
    device: &candle_core::Device,
) -> Result<Tensor> {
    use rayon::prelude::*;
    const BLOCK: usize = 1 << 16;
    let n: usize = dims.iter().product();
    let keep = (1.0 / (1.0 - p)) as f32;
    let mut values = vec![0f32; n];
    values
        .par_chunks_mut(BLOCK)
        .enumerate()
        .for_each(|(b, block)| {
            let mut rng = crate::rng::Rng::new(
                seed ^ head.wrapping_mul(0x9e37_79b9_7f4a_7c15)
                    ^ (b as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9),
            );
            for v in block {
                *v = if rng.uniform(0.0, 1.0) < p { 0.0 } else { keep };
            }
        });
    Tensor::from_vec(values, dims, device)
}

/// A GR-ConvNet for training: built on `varmap`'s variables and initialised from `seed` as its authors
/// do (`nn.init.xavier_uniform_` on every convolution and transposed convolution weight; biases as
/// PyTorch's default, uniform within 1 / sqrt(fan in); batch norms 1 and 0, running statistics 0 and 1).
pub fn build(
    config: GrConvNetSettings,
    input_size: usize,
    dropout: f64,
    seed: u64,
    device: &candle_core::Device,
) -> Result<(GrConvNet, candle_nn::VarMap)> {
    let varmap = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, device);
    let mut net = GrConvNet::new(config, vb)?;
    net.input_size = input_size;
    net.dropout = dropout;
    initialise(&varmap, seed)?;
    Ok((net, varmap))
}

/// The authors' initialisation (see [`build`]), in name order from one generator; GG-CNN's authors
/// use the same rule.
pub(super) fn initialise(varmap: &candle_nn::VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().expect("var map lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = crate::rng::Rng::new(seed);
    // PyTorch's fans of a (dim 0, dim 1, k, k) weight: fan in = dim 1 x k x k, fan out = dim 0 x k x k
    // (for a transposed convolution, whose weight is (in, out, k, k), the same rule).
    let fans = |name: &str| -> Option<(f64, f64)> {
        let weight = data.get(&name.replace(".bias", ".weight"))?;
        let d = weight.dims();
        (d.len() == 4).then(|| {
            let k = (d[2] * d[3]) as f64;
            (d[1] as f64 * k, d[0] as f64 * k)
        })
    };
    for name in names {
        let var = &data[name];
        let n = var.elem_count();
        let is_bn = name.contains("bn");
        let uniform = |rng: &mut crate::rng::Rng, bound: f64| -> Vec<f32> {
            (0..n).map(|_| rng.uniform(-bound, bound) as f32).collect()
        };
        let values: Vec<f32> =
            if name.ends_with("running_var") || (is_bn && name.ends_with("weight")) {
                vec![1.0; n]
            } else if name.ends_with("running_mean") || (is_bn && name.ends_with("bias")) {
                vec![0.0; n]
            } else {
                let Some((fan_in, fan_out)) = fans(name) else {
                    candle_core::bail!("GR-ConvNet has no rule to initialise {name}");
                };
                if name.ends_with("weight") {
                    uniform(&mut rng, (6.0 / (fan_in + fan_out)).sqrt())
                } else {
                    uniform(&mut rng, 1.0 / fan_in.sqrt())
                }
            };
        var.set(&Tensor::from_vec(values, var.shape(), var.device())?)?;
    }
    Ok(())
}

impl GrConvNet {
    /// The pipeline's R, G, B, depth planes reordered to the authors' depth, R, G, B.
    /// [`GrConvNet::run`]'s inference pass as ONNX nodes on `x` (the pipeline's channel order, put in
    /// the authors' as [`GrConvNet::authors_order`] does): the (B, 4, S, S) maps.
    pub fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value> {
        let mut y = if self.config.input_channels == 4 {
            let parts = g.split(x, 1, &[3, 1]);
            g.concat(&[&parts[1], &parts[0]], 1)
        } else {
            x.to_string()
        };
        for (conv, bn) in [
            (&self.conv1, &self.bn1),
            (&self.conv2, &self.bn2),
            (&self.conv3, &self.bn3),
        ] {
            let c = g.conv(&y, conv)?;
            let b = g.batch_norm(&c, bn)?;
            y = g.relu(&b);
        }
        for block in &self.res {
            let a = g.conv(&y, &block.conv1)?;
            let a = g.batch_norm(&a, &block.bn1)?;
            let a = g.relu(&a);
            let b = g.conv(&a, &block.conv2)?;
            let b = g.batch_norm(&b, &block.bn2)?;
            y = g.add(&b, &y);
        }
        for (conv, bn) in [(&self.conv4, &self.bn4), (&self.conv5, &self.bn5)] {
            let c = g.conv_transpose(&y, conv)?;
            let b = g.batch_norm(&c, bn)?;
            y = g.relu(&b);
        }
        y = g.conv_transpose(&y, &self.conv6)?;
        g.heads(&self.heads, &y)
    }

    fn authors_order(&self, x: &Tensor) -> Result<Tensor> {
        if self.config.input_channels == 4 {
            Tensor::cat(&[x.narrow(1, 3, 1)?, x.narrow(1, 0, 3)?], 1)
        } else {
            Ok(x.clone())
        }
    }
}

impl super::GraspNet for GrConvNet {
    fn arch(&self) -> super::Arch {
        super::Arch::GrConvNet
    }
    fn input(&self) -> super::Input {
        super::Input::of_channels(self.config.input_channels)
    }
    fn input_size(&self) -> usize {
        self.input_size
    }
    fn normalisation(&self) -> super::Normalisation {
        super::Normalisation::SharedMean
    }
    fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value> {
        GrConvNet::export(self, g, x)
    }
    fn infer_maps(&self, x: &Tensor) -> Result<Tensor> {
        self.forward(&self.authors_order(x)?)
    }
    fn train_maps(&self, x: &Tensor, noise_seed: u64) -> Result<Tensor> {
        let ctx = Ctx {
            train: true,
            kernels: Kernels::Fast,
        };
        self.run_with(&self.authors_order(x)?, ctx, Some(noise_seed))
    }
    /// The authors' loss (the four smooth L1 terms unweighted) and their width target: the opening over
    /// half the output size (corrected: over the width scale that decoding multiplies by).
    fn arch_settings(&self) -> super::ArchSettings {
        super::ArchSettings {
            loss: super::LossKind::SmoothL1,
            loss_weights: [1.0; 4],
            target_width: super::TargetWidth {
                authors: self.input_size as f64 / 2.0,
                corrected: crate::input::WIDTH_SCALE,
            },
            window: crate::input::CORNELL_CROP,
        }
    }
}
