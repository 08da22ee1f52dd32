//! GG-CNN and GG-CNN2 (Morrison, Corke, Leitner, "Closing the loop for robotic grasping: a real-time,
//! generative grasp synthesis approach", RSS 2018; GG-CNN2 from the same authors' later work) as their
//! authors' PyTorch code has them (`GGCNN` of `models/ggcnn.py`, `GGCNN2` of `models/ggcnn2.py`, read
//! for their layers), baselines beside CFRA. One type, [`GgCnn`], with the two layouts ([`Body`]):
//! convolutions and transposed convolutions with a bias and a ReLU each, no batch norm, four
//! one-channel heads (q, cos, sin, width). Parameter names are theirs (`conv1.weight`, `convt3.bias`,
//! `features.12.weight`, `pos_output.weight`). The sizes close (output = input) on a multiple of 12
//! (GG-CNN) or 4 (GG-CNN2); their authors run both at 300. They run through the fast CPU kernels
//! (forward and backward; GG-CNN2's pools are candle's `max_pool2d`) or candle's own ops, and take the
//! pipeline's channels as they are (their authors feed depth alone).

use super::kernels::{self, Ctx, Kernels};
use super::Arch;
use candle_core::{Result, Tensor};
use candle_nn::{
    conv2d, conv_transpose2d, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig,
    VarBuilder,
};

/// The window GG-CNN's authors crop from a Cornell image, and the input size they run both networks at.
pub const AUTHORS_SIZE: usize = 300;

/// The input size a GG-CNN runs at unless told otherwise: its authors' (other architectures: none).
pub fn authors_input_size(arch: Arch) -> Option<usize> {
    size_step(arch).map(|_| AUTHORS_SIZE)
}

/// The multiple of which a GG-CNN's input size must be for its layers to give it back.
fn size_step(arch: Arch) -> Option<usize> {
    match arch {
        Arch::GgCnn => Some(12),
        Arch::GgCnn2 => Some(4),
        Arch::Cfra | Arch::GrConvNet => None,
    }
}

/// Why `arch` cannot run at `size`, if it is a GG-CNN that cannot (other architectures take any size).
pub fn check_input_size(arch: Arch, size: usize) -> std::result::Result<(), String> {
    match size_step(arch) {
        Some(step) if !(size.is_multiple_of(step) && size >= step) => Err(format!(
            "{}'s layers give back its input size only for a multiple of {step} (its authors': \
             {AUTHORS_SIZE}), not {size}",
            arch.title()
        )),
        _ => Ok(()),
    }
}

/// The layers between the input and the heads.
#[derive(Debug, Clone)]
enum Body {
    /// GG-CNN: three convolutions (9x9 stride 3 to 32 channels, padding 3; 5x5 stride 2 to 16, padding
    /// 2; 3x3 stride 2 to 8, padding 1) and three transposed convolutions (3x3 stride 2 to 8, padding
    /// 1; 5x5 stride 2 to 16, padding 2; 9x9 stride 3 to 32, padding 3; output padding 1 each); 2x2
    /// heads. Sizes close on a multiple of 12.
    One {
        convs: [Conv2d; 3],
        convts: [ConvTranspose2d; 3],
    },
    /// GG-CNN2: an 11x11 and a 5x5 convolution to 16, a 2x2 max pool, two 5x5 convolutions (16), a max
    /// pool, two 5x5 dilated convolutions to 32 (dilation 2 and 4, padding keeping the size), two 3x3
    /// stride-2 transposed convolutions to 16 (padding 1, output padding 1); 1x1 heads. Names
    /// `features.<index>` of their `nn.Sequential`. Sizes close on a multiple of 4.
    Two {
        stages: [Vec<Conv2d>; 3],
        convts: [ConvTranspose2d; 2],
    },
}

/// GG-CNN or GG-CNN2: a ReLU after every convolution and transposed convolution, no batch norm, four
/// one-channel heads.
#[derive(Debug, Clone)]
pub struct GgCnn {
    /// `Arch::GgCnn` or `Arch::GgCnn2`.
    pub arch: Arch,
    pub input_channels: usize,
    pub input_size: usize,
    body: Body,
    heads: [Conv2d; 4],
}

fn conv(cin: usize, cout: usize, k: usize, cfg: Conv2dConfig, vb: VarBuilder) -> Result<Conv2d> {
    conv2d(cin, cout, k, cfg, vb)
}

/// A transposed convolution with output padding 1.
fn convt(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder,
) -> Result<ConvTranspose2d> {
    let cfg = ConvTranspose2dConfig {
        stride,
        padding,
        output_padding: 1,
        dilation: 1,
    };
    conv_transpose2d(cin, cout, k, cfg, vb)
}

impl GgCnn {
    pub fn new(
        arch: Arch,
        input_channels: usize,
        input_size: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let strided = |stride: usize, padding: usize| Conv2dConfig {
            stride,
            padding,
            ..Default::default()
        };
        let (body, head_in, head_k) = match arch {
            Arch::GgCnn => (
                Body::One {
                    convs: [
                        conv(input_channels, 32, 9, strided(3, 3), vb.pp("conv1"))?,
                        conv(32, 16, 5, strided(2, 2), vb.pp("conv2"))?,
                        conv(16, 8, 3, strided(2, 1), vb.pp("conv3"))?,
                    ],
                    convts: [
                        convt(8, 8, 3, 2, 1, vb.pp("convt1"))?,
                        convt(8, 16, 5, 2, 2, vb.pp("convt2"))?,
                        convt(16, 32, 9, 3, 3, vb.pp("convt3"))?,
                    ],
                },
                32,
                2,
            ),
            Arch::GgCnn2 => {
                let f = vb.pp("features");
                let same = |cin: usize, cout: usize, k: usize, dilation: usize, index: usize| {
                    let cfg = Conv2dConfig {
                        padding: k / 2 * dilation,
                        dilation,
                        ..Default::default()
                    };
                    conv(cin, cout, k, cfg, f.pp(index.to_string()))
                };
                let stages = [
                    vec![same(input_channels, 16, 11, 1, 0)?, same(16, 16, 5, 1, 2)?],
                    vec![same(16, 16, 5, 1, 5)?, same(16, 16, 5, 1, 7)?],
                    vec![same(16, 32, 5, 2, 10)?, same(32, 32, 5, 4, 12)?],
                ];
                let convts = [
                    convt(32, 16, 3, 2, 1, f.pp("14"))?,
                    convt(16, 16, 3, 2, 1, f.pp("16"))?,
                ];
                (Body::Two { stages, convts }, 16, 1)
            }
            other => candle_core::bail!("{} is not a GG-CNN", other.title()),
        };
        let head = |name: &str| conv2d(head_in, 1, head_k, Default::default(), vb.pp(name));
        Ok(GgCnn {
            arch,
            input_channels,
            input_size,
            body,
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
        let convts: &[ConvTranspose2d] = match &self.body {
            Body::One { convs, convts } => {
                for c in convs {
                    y = kernels::conv2d(c, &y, ctx)?.relu()?;
                }
                convts
            }
            Body::Two { stages, convts } => {
                for (k, stage) in stages.iter().enumerate() {
                    for c in stage {
                        y = kernels::conv2d(c, &y, ctx)?.relu()?;
                    }
                    if k < 2 {
                        y = y.max_pool2d(2)?;
                    }
                }
                convts
            }
        };
        for c in convts {
            y = kernels::conv_transpose2d(c, &y, ctx)?.relu()?;
        }
        kernels::heads(&self.heads, &y, ctx)
    }
}

/// A network for training, initialised from `seed` as its authors do (see `grconvnet::build`: the same
/// rule, Xavier uniform weights and PyTorch's default biases).
impl GgCnn {
    /// [`GgCnn::run`]'s inference pass as ONNX nodes on `x`: the (B, 4, S, S) maps.
    pub fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value> {
        let mut y = x.to_string();
        let convts: &[ConvTranspose2d] = match &self.body {
            Body::One { convs, convts } => {
                for c in convs {
                    y = g.conv(&y, c)?;
                    y = g.relu(&y);
                }
                convts
            }
            Body::Two { stages, convts } => {
                for (k, stage) in stages.iter().enumerate() {
                    for c in stage {
                        y = g.conv(&y, c)?;
                        y = g.relu(&y);
                    }
                    if k < 2 {
                        y = g.max_pool(&y, 2);
                    }
                }
                convts
            }
        };
        for c in convts {
            y = g.conv_transpose(&y, c)?;
            y = g.relu(&y);
        }
        g.heads(&self.heads, &y)
    }
}

pub fn build(
    arch: Arch,
    input_channels: usize,
    input_size: usize,
    seed: u64,
    device: &candle_core::Device,
) -> Result<(GgCnn, candle_nn::VarMap)> {
    check_input_size(arch, input_size).map_err(candle_core::Error::Msg)?;
    let varmap = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, device);
    let net = GgCnn::new(arch, input_channels, input_size, vb)?;
    super::grconvnet::initialise(&varmap, seed)?;
    Ok((net, varmap))
}

impl super::GraspNet for GgCnn {
    fn arch(&self) -> super::Arch {
        self.arch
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
    fn export(&self, g: &mut crate::onnx::Graph, x: &str) -> Result<crate::onnx::Value> {
        GgCnn::export(self, g, x)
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
    fn arch_settings(&self) -> super::ArchSettings {
        super::ArchSettings {
            loss: super::LossKind::SquaredError,
            loss_weights: [1.0; 4],
            target_width: super::TargetWidth::UNIFORM,
            window: AUTHORS_SIZE,
        }
    }
}
