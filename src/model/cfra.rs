//! CFRA: the refined grasp detection network of Zhu et al., "A refined robotic grasp detection network
//! based on coarse-to-fine feature and residual attention", Robotica 2024, in Candle.
//!
//! Input 3 x S x S (RGB; depth and RGB-D also), output four maps of S x S: quality, cos 2 theta, sin 2 theta
//! and width / 150, stacked as channels in that order. The layout, as the paper describes it, with the
//! gaps it leaves filled as docs/model.md lists:
//! - CF (coarse-to-fine, stride 2): coarse = 9x9 then 7x7 convolutions; fine = 5x5 then 7x7 convolutions and
//!   a selective-kernel block; E = fine + conv1x1(sk(fine)), U = 0.5 coarse + 0.5 relu(E).
//! - a 4x4 stride-2 convolution to 1/4 resolution (not in the paper, which does not say how CF's 1/2
//!   resolution becomes the 56x56 maps of RA: our choice, docs/model.md);
//! - FR x 2 (feature refinement, the paper's Eq. 5): F1 = C3(DS1(U)), a depth-wise separable convolution
//!   with a 1x1 kernel then a standard 3x3 convolution; F2 = C1(DS3(U)), a depth-wise separable 3x3 then a
//!   standard 1x1. The fusion weights the branches per channel by a softmax over the two branches of their
//!   pooled responses (our reading of the paper's "F = softmax(F1 + F2)"), added to the input. The layout
//!   of the first releases (one separable pair a branch: 1x1 then depthwise 3x3, depthwise 3x3 then 1x1)
//!   stays as [`FrLayout::SeparablePair`], the layout of checkpoints whose sidecar names none;
//! - RA (residual attention) at 1/4 resolution: residual block, external attention with two linear
//!   memories M_k, M_v and double normalisation (softmax over positions, then division by the sum over
//!   memory slots) added back through a 1x1 convolution, residual block;
//! - two 4x4 stride-2 transposed convolutions back to S x S, and four 1x1 heads.
//!
//! Channel widths are not in the paper; they are chosen in [`CfraSettings`] (see docs/model.md).
//!
//! Ablation variants replace a module: `no-cf` keeps only the coarse branch as the stem, `no-fr` and
//! `no-ra` use the identity where the FR layers or the RA module were. Parameter names (`vb.pp` paths) are
//! the checkpoint keys, e.g. `cf.coarse1.conv.weight`, `ra.attention.mk.weight`, `heads.q.bias`.
//!
//! Candle 0.11 pitfalls avoided: `ops::softmax` is used (not `softmax_last_dim`, which has no gradient),
//! no max pooling, no bilinear upsampling (no backward), and inputs are square (stride-2 convolution
//! backward fails on non-square inputs).

use super::kernels::{self, Ctx, Kernels, Link};
use crate::input::{Input, Normalisation};
use candle_core::{DType, Module, Result, Tensor};
use candle_nn::{
    batch_norm, conv2d, conv2d_no_bias, conv_transpose2d_no_bias, linear_no_bias, BatchNorm,
    BatchNormConfig, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, Linear,
    VarBuilder,
};
use serde::{Deserialize, Serialize};

/// Which modules the network has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Full,
    NoCf,
    NoFr,
    NoRa,
}

impl Variant {
    pub const ALL: [Variant; 4] = [Variant::Full, Variant::NoCf, Variant::NoFr, Variant::NoRa];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::NoCf => "no-cf",
            Variant::NoFr => "no-fr",
            Variant::NoRa => "no-ra",
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Variant::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("unknown variant {s:?}: expected full, no-cf, no-fr or no-ra"))
    }
}

/// Channel widths and sizes; presets [`CfraSettings::paper`] and [`CfraSettings::tiny`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CfraSettings {
    pub preset: String,
    /// Channels of the first convolution of each CF branch.
    pub stem: usize,
    /// Channels out of CF (1/2 resolution).
    pub cf: usize,
    /// Channels at 1/4 resolution (FR, RA).
    pub mid: usize,
    /// External-attention memory slots.
    pub memory: usize,
    /// Channels after the first upsampling; the second halves them.
    pub decoder: usize,
    /// Network input size (square).
    pub input_size: usize,
    /// The FR branches' layout; sidecars written before it existed hold the separable pairs.
    #[serde(default)]
    pub fr: FrLayout,
    /// How the RGB input is centred; sidecars written before it existed were trained per channel.
    #[serde(default)]
    pub normalisation: Normalisation,
}

/// How an FR branch is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrLayout {
    /// The paper's Eq. 5: a depth-wise separable convolution (1x1 in branch 1, 3x3 in branch 2), then a
    /// standard convolution (3x3 in branch 1, 1x1 in branch 2).
    Eq5,
    /// The first releases' reading: branch 1 = a 1x1 then a depthwise 3x3, branch 2 = a depthwise 3x3
    /// then a 1x1.
    #[default]
    SeparablePair,
}

impl FrLayout {
    pub fn name(self) -> &'static str {
        match self {
            FrLayout::Eq5 => "eq5",
            FrLayout::SeparablePair => "separable-pair",
        }
    }
}

impl std::str::FromStr for FrLayout {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "eq5" => Ok(FrLayout::Eq5),
            "separable-pair" => Ok(FrLayout::SeparablePair),
            other => Err(format!(
                "unknown FR layout {other:?}: expected eq5 or separable-pair"
            )),
        }
    }
}

impl CfraSettings {
    /// The widths used to reproduce the paper (its channel widths are not published).
    pub fn paper() -> Self {
        CfraSettings {
            preset: "paper".into(),
            stem: 16,
            cf: 32,
            mid: 64,
            memory: 64,
            decoder: 32,
            input_size: 224,
            fr: FrLayout::Eq5,
            normalisation: Normalisation::SharedMean,
        }
    }

    /// A small network for tests and quick runs.
    pub fn tiny() -> Self {
        CfraSettings {
            preset: "tiny".into(),
            stem: 8,
            cf: 12,
            mid: 24,
            memory: 16,
            decoder: 12,
            input_size: 112,
            fr: FrLayout::Eq5,
            normalisation: Normalisation::SharedMean,
        }
    }

    pub fn preset(name: &str) -> std::result::Result<Self, String> {
        match name {
            "paper" => Ok(Self::paper()),
            "tiny" => Ok(Self::tiny()),
            other => Err(format!("unknown preset {other:?}: expected paper or tiny")),
        }
    }
}

/// Convolution + batch norm (+ ReLU).
#[derive(Debug, Clone)]
struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
    relu: bool,
}

impl ConvBn {
    fn new(
        cin: usize,
        cout: usize,
        k: usize,
        cfg: Conv2dConfig,
        relu: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(ConvBn {
            conv: conv2d_no_bias(cin, cout, k, cfg, vb.pp("conv"))?,
            bn: batch_norm(cout, BatchNormConfig::default(), vb.pp("bn"))?,
            relu,
        })
    }

    fn plain(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = Conv2dConfig {
            padding: k / 2,
            stride,
            ..Default::default()
        };
        Self::new(cin, cout, k, cfg, true, vb)
    }

    fn link(&self) -> Link<'_> {
        Link::ConvBn(&self.conv, &self.bn, self.relu)
    }
}

impl Block for ConvBn {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        kernels::conv_bn(&self.conv, &self.bn, self.relu, x, ctx)
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        export_chain(g, &[self.link()], x)
    }
}

/// Selective kernel: a 3x3 and a dilated 3x3 branch, fused by channel attention.
#[derive(Debug, Clone)]
struct SelectiveKernel {
    small: ConvBn,
    large: ConvBn,
    squeeze: Linear,
    to_small: Linear,
    to_large: Linear,
}

impl SelectiveKernel {
    fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let hidden = (c / 4).max(4);
        let dilated = Conv2dConfig {
            padding: 2,
            dilation: 2,
            ..Default::default()
        };
        Ok(SelectiveKernel {
            small: ConvBn::plain(c, c, 3, 1, vb.pp("small"))?,
            large: ConvBn::new(c, c, 3, dilated, true, vb.pp("large"))?,
            squeeze: linear_no_bias(c, hidden, vb.pp("squeeze"))?,
            to_small: linear_no_bias(hidden, c, vb.pp("to_small"))?,
            to_large: linear_no_bias(hidden, c, vb.pp("to_large"))?,
        })
    }
}

impl Block for SelectiveKernel {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let a = self.small.run(x, ctx)?;
        let b = self.large.run(x, ctx)?;
        let z = self
            .squeeze
            .forward(&kernels::pooled_sum(&a, &b, ctx)?)?
            .relu()?;
        kernels::branch_mix(
            &a,
            &b,
            &self.to_small.forward(&z)?,
            &self.to_large.forward(&z)?,
            ctx,
        )
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let a = self.small.export(g, x)?;
        let b = self.large.export(g, x)?;
        let sum = g.add(&a, &b);
        let pooled = g.mean(&sum, &[2, 3], false);
        let z = g.linear(&pooled, &self.squeeze)?;
        let z = g.relu(&z);
        let la = g.linear(&z, &self.to_small)?;
        let lb = g.linear(&z, &self.to_large)?;
        Ok(export_branch_mix(g, &a, &b, &la, &lb))
    }
}

/// The stem: CF, or its coarse branch alone (`no-cf`).
#[derive(Debug, Clone)]
struct CoarseToFine {
    coarse1: ConvBn,
    coarse2: ConvBn,
    fine: Option<(ConvBn, ConvBn, SelectiveKernel, Conv2d)>,
}

impl CoarseToFine {
    fn new(cin: usize, cfg: &CfraSettings, with_fine: bool, vb: VarBuilder) -> Result<Self> {
        let fine = if with_fine {
            Some((
                ConvBn::plain(cin, cfg.stem, 5, 1, vb.pp("fine1"))?,
                ConvBn::plain(cfg.stem, cfg.cf, 7, 2, vb.pp("fine2"))?,
                SelectiveKernel::new(cfg.cf, vb.pp("sk"))?,
                conv2d(cfg.cf, cfg.cf, 1, Default::default(), vb.pp("sk_out"))?,
            ))
        } else {
            None
        };
        Ok(CoarseToFine {
            coarse1: ConvBn::plain(cin, cfg.stem, 9, 1, vb.pp("coarse1"))?,
            coarse2: ConvBn::plain(cfg.stem, cfg.cf, 7, 2, vb.pp("coarse2"))?,
            fine,
        })
    }
}

impl Block for CoarseToFine {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let coarse = kernels::chain(&[self.coarse1.link(), self.coarse2.link()], x, ctx)?;
        let Some((f1, f2, sk, sk_out)) = &self.fine else {
            return Ok(coarse);
        };
        let fine = kernels::chain(&[f1.link(), f2.link()], x, ctx)?;
        let refined = kernels::conv2d(sk_out, &sk.run(&fine, ctx)?, ctx)?;
        kernels::cf_merge(&coarse, &fine, &refined, ctx)
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let coarse = export_chain(g, &[self.coarse1.link(), self.coarse2.link()], x)?;
        let Some((f1, f2, sk, sk_out)) = &self.fine else {
            return Ok(coarse);
        };
        let fine = export_chain(g, &[f1.link(), f2.link()], x)?;
        let selected = sk.export(g, &fine)?;
        let refined = g.conv(&selected, sk_out)?;
        // 0.5 coarse + 0.5 relu(fine + refined) (kernels::cf_merge).
        let e = g.add(&fine, &refined);
        let e = g.relu(&e);
        let e = g.scale(&e, 0.5);
        let half = g.scale(&coarse, 0.5);
        Ok(g.add(&half, &e))
    }
}

/// Feature refinement: two branches fused by a softmax over the branches.
// Two of these exist in a network; boxing the larger layout would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum FeatureRefinement {
    /// Eq. 5: branch `i` = depthwise (`dw`), pointwise (`pw`), then a standard convolution (`conv`).
    Eq5 {
        b1_dw: Conv2d,
        b1_pw: ConvBn,
        b1_conv: ConvBn,
        b2_dw: Conv2d,
        b2_pw: ConvBn,
        b2_conv: ConvBn,
    },
    SeparablePair {
        b1_point: Conv2d,
        b1_depth: ConvBn,
        b2_depth: Conv2d,
        b2_point: ConvBn,
    },
}

impl FeatureRefinement {
    fn new(c: usize, layout: FrLayout, vb: VarBuilder) -> Result<Self> {
        let depthwise = |k: usize| Conv2dConfig {
            padding: k / 2,
            groups: c,
            ..Default::default()
        };
        let point = Conv2dConfig::default();
        Ok(match layout {
            FrLayout::Eq5 => FeatureRefinement::Eq5 {
                b1_dw: conv2d_no_bias(c, c, 1, depthwise(1), vb.pp("b1_dw"))?,
                b1_pw: ConvBn::new(c, c, 1, point, true, vb.pp("b1_pw"))?,
                b1_conv: ConvBn::plain(c, c, 3, 1, vb.pp("b1_conv"))?,
                b2_dw: conv2d_no_bias(c, c, 3, depthwise(3), vb.pp("b2_dw"))?,
                b2_pw: ConvBn::new(c, c, 1, point, true, vb.pp("b2_pw"))?,
                b2_conv: ConvBn::plain(c, c, 1, 1, vb.pp("b2_conv"))?,
            },
            FrLayout::SeparablePair => FeatureRefinement::SeparablePair {
                b1_point: conv2d_no_bias(c, c, 1, point, vb.pp("b1_point"))?,
                b1_depth: ConvBn::new(c, c, 3, depthwise(3), true, vb.pp("b1_depth"))?,
                b2_depth: conv2d_no_bias(c, c, 3, depthwise(3), vb.pp("b2_depth"))?,
                b2_point: ConvBn::new(c, c, 1, point, true, vb.pp("b2_point"))?,
            },
        })
    }
}

impl FeatureRefinement {
    /// The two branches as chains of layers.
    fn branches(&self) -> [Vec<Link<'_>>; 2] {
        match self {
            FeatureRefinement::Eq5 {
                b1_dw,
                b1_pw,
                b1_conv,
                b2_dw,
                b2_pw,
                b2_conv,
            } => [
                vec![Link::Conv(b1_dw), b1_pw.link(), b1_conv.link()],
                vec![Link::Conv(b2_dw), b2_pw.link(), b2_conv.link()],
            ],
            FeatureRefinement::SeparablePair {
                b1_point,
                b1_depth,
                b2_depth,
                b2_point,
            } => [
                vec![Link::Conv(b1_point), b1_depth.link()],
                vec![Link::Conv(b2_depth), b2_point.link()],
            ],
        }
    }
}

impl Block for FeatureRefinement {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let [b1, b2] = self.branches();
        let f1 = kernels::chain(&b1, x, ctx)?;
        let f2 = kernels::chain(&b2, x, ctx)?;
        kernels::pooled_mix_add(x, &f1, &f2, ctx)
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let [b1, b2] = self.branches();
        let f1 = export_chain(g, &b1, x)?;
        let f2 = export_chain(g, &b2, x)?;
        // x + the branches mixed by the softmax of their plane means (kernels::pooled_mix_add).
        let p1 = g.mean(&f1, &[2, 3], false);
        let p2 = g.mean(&f2, &[2, 3], false);
        let mixed = export_branch_mix(g, &f1, &f2, &p1, &p2);
        Ok(g.add(x, &mixed))
    }
}

/// Two 3x3 convolutions with an identity shortcut.
#[derive(Debug, Clone)]
struct Residual {
    a: ConvBn,
    b: ConvBn,
}

impl Residual {
    fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        Ok(Residual {
            a: ConvBn::new(c, c, 3, cfg, true, vb.pp("a"))?,
            b: ConvBn::new(c, c, 3, cfg, false, vb.pp("b"))?,
        })
    }
}

impl Block for Residual {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        kernels::add_relu(
            x,
            &kernels::chain(&[self.a.link(), self.b.link()], x, ctx)?,
            ctx,
        )
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let b = export_chain(g, &[self.a.link(), self.b.link()], x)?;
        let sum = g.add(x, &b);
        Ok(g.relu(&sum))
    }
}

/// External attention (Guo et al. 2021) with double normalisation, added back through a 1x1 conv + BN.
#[derive(Debug, Clone)]
struct ExternalAttention {
    mk: Linear,
    mv: Linear,
    out: ConvBn,
}

impl ExternalAttention {
    fn new(c: usize, slots: usize, vb: VarBuilder) -> Result<Self> {
        Ok(ExternalAttention {
            mk: linear_no_bias(c, slots, vb.pp("mk"))?,
            mv: linear_no_bias(slots, c, vb.pp("mv"))?,
            out: ConvBn::new(c, c, 1, Default::default(), false, vb.pp("out"))?,
        })
    }
}

impl Block for ExternalAttention {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let y = kernels::external_attention(x, &self.mk, &self.mv, ctx)?;
        kernels::add_relu(x, &self.out.run(&y, ctx)?, ctx)
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        // kernels::external_attention: tokens (B, N, C), logits M_k tokens (B, N, S), a softmax over
        // the positions, then division by the sum over the slots (+ 1e-9), M_v back to (B, C, H, W).
        let shape = g.shape(x);
        let flat = g.reshape(x, &[0, 0, -1]);
        let tokens = g.transpose(&flat, &[0, 2, 1]);
        let logits = g.linear(&tokens, &self.mk)?;
        let attn = g.softmax(&logits, 1);
        let sum = g.sum_keep(&attn, &[2]);
        let tiny = g.constant("eps", &[], &[1e-9]);
        let sum = g.add(&sum, &tiny);
        let attn = g.div(&attn, &sum);
        let values = g.linear(&attn, &self.mv)?;
        let back = g.transpose(&values, &[0, 2, 1]);
        let y = g.reshape_as(&back, &shape);
        let out = self.out.export(g, &y)?;
        let sum = g.add(x, &out);
        Ok(g.relu(&sum))
    }
}

/// Residual attention: residual block, external attention, residual block.
#[derive(Debug, Clone)]
struct ResidualAttention {
    first: Residual,
    attention: ExternalAttention,
    second: Residual,
}

impl Block for ResidualAttention {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let y = self.first.run(x, ctx)?;
        let y = self.attention.run(&y, ctx)?;
        self.second.run(&y, ctx)
    }
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let y = self.first.export(g, x)?;
        let y = self.attention.export(g, &y)?;
        self.second.export(g, &y)
    }
}

/// Transposed convolution (4x4, stride 2) + BN + ReLU: doubles the size.
#[derive(Debug, Clone)]
struct Up {
    conv: ConvTranspose2d,
    bn: BatchNorm,
}

impl Up {
    fn new(cin: usize, cout: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = ConvTranspose2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        Ok(Up {
            conv: conv_transpose2d_no_bias(cin, cout, 4, cfg, vb.pp("conv"))?,
            bn: batch_norm(cout, BatchNormConfig::default(), vb.pp("bn"))?,
        })
    }

    fn link(&self) -> Link<'_> {
        Link::UpBn(&self.conv, &self.bn, true)
    }
}

/// The whole network.
#[derive(Debug, Clone)]
pub struct Cfra {
    pub config: CfraSettings,
    pub variant: Variant,
    pub input: Input,
    cf: CoarseToFine,
    down: ConvBn,
    fr: Vec<FeatureRefinement>,
    ra: Option<ResidualAttention>,
    up1: Up,
    up2: Up,
    heads: [Conv2d; 4],
}

impl Cfra {
    pub fn new(
        config: &CfraSettings,
        variant: Variant,
        input: Input,
        vb: VarBuilder,
    ) -> Result<Self> {
        let c = config;
        let fr = if variant == Variant::NoFr {
            Vec::new()
        } else {
            (0..2)
                .map(|i| FeatureRefinement::new(c.mid, c.fr, vb.pp(format!("fr{i}"))))
                .collect::<Result<_>>()?
        };
        let ra = if variant == Variant::NoRa {
            None
        } else {
            let v = vb.pp("ra");
            Some(ResidualAttention {
                first: Residual::new(c.mid, v.pp("first"))?,
                attention: ExternalAttention::new(c.mid, c.memory, v.pp("attention"))?,
                second: Residual::new(c.mid, v.pp("second"))?,
            })
        };
        let down_cfg = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let hv = vb.pp("heads");
        let head = |name: &str| conv2d(c.decoder / 2, 1, 1, Default::default(), hv.pp(name));
        Ok(Cfra {
            config: c.clone(),
            variant,
            input,
            cf: CoarseToFine::new(input.channels(), c, variant != Variant::NoCf, vb.pp("cf"))?,
            down: ConvBn::new(c.cf, c.mid, 4, down_cfg, true, vb.pp("down"))?,
            fr,
            ra,
            up1: Up::new(c.mid, c.decoder, vb.pp("up1"))?,
            up2: Up::new(c.decoder, c.decoder / 2, vb.pp("up2"))?,
            heads: [head("q")?, head("cos")?, head("sin")?, head("width")?],
        })
    }

    /// (B, C, S, S) -> (B, 4, S, S): q, cos 2 theta, sin 2 theta, width / 150, with the fast kernels
    /// on the CPU.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.run(
            x,
            Ctx {
                train,
                kernels: Kernels::Fast,
            },
        )
    }

    /// The forward pass with the kernels chosen.
    pub fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        let mut y = self.down.run(&self.cf.run(x, ctx)?, ctx)?;
        for layer in &self.fr {
            y = layer.run(&y, ctx)?;
        }
        if let Some(ra) = &self.ra {
            y = ra.run(&y, ctx)?;
        }
        let y = kernels::chain(&[self.up1.link(), self.up2.link()], &y, ctx)?;
        kernels::heads(&self.heads, &y, ctx)
    }

    /// [`Cfra::run`]'s inference pass as ONNX nodes on `x`: the (B, 4, S, S) maps.
    pub fn export(&self, g: &mut Graph, x: &str) -> Result<Value> {
        let stem = self.cf.export(g, x)?;
        let mut y = self.down.export(g, &stem)?;
        for layer in &self.fr {
            y = layer.export(g, &y)?;
        }
        if let Some(ra) = &self.ra {
            y = ra.export(g, &y)?;
        }
        let y = export_chain(g, &[self.up1.link(), self.up2.link()], &y)?;
        g.heads(&self.heads, &y)
    }
}

/// A part of the network: its forward pass in a context (training or not, which kernels), and the
/// same pass at inference as ONNX nodes (`crate::onnx`), each written beside the other.
trait Block {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor>;
    fn export(&self, g: &mut Graph, x: &str) -> Result<Value>;
}

use crate::onnx::{Graph, Value};

/// A chain of layers ([`kernels::chain`]) as ONNX nodes.
fn export_chain(g: &mut Graph, links: &[Link], x: &str) -> Result<Value> {
    let mut y = x.to_string();
    for link in links {
        let (conv, bn, relu) = match *link {
            Link::Conv(conv) => {
                y = g.conv(&y, conv)?;
                continue;
            }
            Link::ConvBn(conv, bn, relu) => (g.conv(&y, conv)?, bn, relu),
            Link::UpBn(conv, bn, relu) => (g.conv_transpose(&y, conv)?, bn, relu),
        };
        let b = g.batch_norm(&conv, bn)?;
        y = if relu { g.relu(&b) } else { b };
    }
    Ok(y)
}

/// `x1 w1 + x2 w2` per channel, `(w1, w2)` the softmax over the two branches of the (B, C) logits `a`
/// and `b` ([`kernels::branch_mix`]).
fn export_branch_mix(g: &mut Graph, x1: &str, x2: &str, a: &str, b: &str) -> Value {
    let a = g.reshape(a, &[0, 1, -1]);
    let b = g.reshape(b, &[0, 1, -1]);
    let logits = g.concat(&[&a, &b], 1);
    let w = g.softmax(&logits, 1);
    let parts = g.split(&w, 1, &[1, 1]);
    let w1 = g.reshape(&parts[0], &[0, -1, 1, 1]);
    let w2 = g.reshape(&parts[1], &[0, -1, 1, 1]);
    let m1 = g.mul(x1, &w1);
    let m2 = g.mul(x2, &w2);
    g.add(&m1, &m2)
}

/// Parameter count of a var map (running statistics excluded).
pub fn parameter_count(varmap: &candle_nn::VarMap) -> usize {
    varmap
        .data()
        .lock()
        .expect("var map lock")
        .iter()
        .filter(|(name, _)| !name.ends_with("running_mean") && !name.ends_with("running_var"))
        .map(|(_, v)| v.elem_count())
        .sum()
}

/// Multiply-accumulate count of one forward pass, counted from the layer shapes (convolutions, transposed
/// convolutions and the attention's matrix products; normalisations and activations left out).
pub fn forward_macs(config: &CfraSettings, variant: Variant, input: Input) -> u64 {
    let c = config;
    let s = config.input_size as u64;
    let conv = |cin: usize, cout: usize, k: usize, out_side: u64, groups: usize| {
        out_side * out_side * (cout as u64) * (cin / groups) as u64 * (k * k) as u64
    };
    let (half, quarter) = (s.div_ceil(2), s.div_ceil(4));
    let cin = input.channels();
    let mut macs = conv(cin, c.stem, 9, s, 1) + conv(c.stem, c.cf, 7, half, 1);
    if variant != Variant::NoCf {
        macs += conv(cin, c.stem, 5, s, 1) + conv(c.stem, c.cf, 7, half, 1);
        macs += 2 * conv(c.cf, c.cf, 3, half, 1) + conv(c.cf, c.cf, 1, half, 1);
    }
    macs += conv(c.cf, c.mid, 4, quarter, 1);
    if variant != Variant::NoFr {
        let (m, q) = (c.mid, quarter);
        let one_layer = match c.fr {
            // dw 1x1 + pw 1x1 + 3x3, and dw 3x3 + pw 1x1 + 1x1.
            FrLayout::Eq5 => {
                conv(m, m, 1, q, m)
                    + conv(m, m, 1, q, 1)
                    + conv(m, m, 3, q, 1)
                    + conv(m, m, 3, q, m)
                    + 2 * conv(m, m, 1, q, 1)
            }
            FrLayout::SeparablePair => 2 * conv(m, m, 1, q, 1) + 2 * conv(m, m, 3, q, m),
        };
        macs += 2 * one_layer;
    }
    if variant != Variant::NoRa {
        let n = quarter * quarter;
        macs += 4 * conv(c.mid, c.mid, 3, quarter, 1);
        macs += 2 * n * (c.mid * c.memory) as u64 + conv(c.mid, c.mid, 1, quarter, 1);
    }
    // Transposed convolutions: every input pixel meets the whole kernel.
    macs += quarter * quarter * (c.mid * c.decoder * 16) as u64;
    macs += half * half * (c.decoder * (c.decoder / 2) * 16) as u64;
    macs += 4 * s * s * (c.decoder / 2) as u64;
    macs
}

/// Builds a network on a fresh var map initialised deterministically from `seed`.
pub fn build(
    config: &CfraSettings,
    variant: Variant,
    input: Input,
    seed: u64,
    device: &candle_core::Device,
) -> Result<(Cfra, candle_nn::VarMap)> {
    let varmap = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
    let model = Cfra::new(config, variant, input, vb)?;
    super::init::initialise(&varmap, seed)?;
    Ok((model, varmap))
}

/// The training loss (`model::loss`), here for tests of the network alone.
pub fn train_loss(pred: &Tensor, target: &Tensor) -> Result<(Tensor, [Tensor; 4])> {
    super::loss::loss(pred, target)
}
