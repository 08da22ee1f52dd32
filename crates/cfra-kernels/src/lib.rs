//! The fast CPU path: the network's heavy layers as candle custom ops with their own forward and backward
//! ([`conv`] holds the arithmetic, [`ops`] the candle ops). [`Kernels::Candle`] keeps candle's own ops as
//! the reference path; tests compare the two. On other devices than the CPU candle's ops are always used.
//!
//! A crate of its own: it depends on candle, `gemm` and rayon and on nothing of cfra, so the decoder and
//! any later user reach the same vector paths (`simd::per_path!`). Why each part is built as it is,
//! and what was tried and dropped, is in DESIGN.md beside this crate's Cargo.toml.
//!
//! What the fast path changes:
//! - convolution: im2col + GEMM forward on stride-1 lowered taps, the input gradient as GEMMs without
//!   col2im (candle's goes through its plain transposed-convolution loop), the weight gradient by GEMM,
//!   each computed only when needed;
//! - transposed convolution: the same three kernels in adjoint roles;
//! - depthwise convolution: a direct kernel instead of a loop over groups and a concatenation;
//! - batch normalisation in training: one op with the convolution before it and the ReLU after it
//!   (statistics, normalisation, and a closed-form backward), instead of a chain of tensor ops; at
//!   inference its running statistics become a per-channel scale and shift applied, with the ReLU, in the
//!   convolution's own pass over its output;
//! - runs of layers that each feed only the next (CFRA's coarse and fine pairs, the FR branches, the
//!   residual blocks' pairs, the decoder's two transposed layers): one op in training ([`chain`]), so
//!   candle zeroes and adds no full-size gradient between them;
//! - external attention (RA's memories and double normalisation): one op of GEMMs on the planes where
//!   they are ([`attention`]), where candle's composition had eleven full-size tensors and two
//!   transposes each way;
//! - the four 1x1 heads: one 4-channel convolution;
//! - element-wise steps (residual addition + ReLU, the coarse-to-fine merge, the branch softmaxes,
//!   biases, the attention's double normalisation, the smooth-L1 loss): one op each ([`fused`]), since
//!   candle's backward gives every op input a zeroed buffer to accumulate into;
//! - 3x3 stride-1 convolutions of 16 channels or more: Winograd's F(4x4, 3x3) (`conv::winograd`), forward
//!   and input gradient, a quarter of the multiplications; larger stride-1 kernels of 16 channels or more
//!   (GR-ConvNet's 9x9 transposed layer): F(3x3, 3x3) on their 3x3 sub-kernels (`conv::winograd::large`),
//!   225 multiplications a 3x3 tile of a 9x9 layer instead of 729; stride-2 7x7 layers (CFRA's
//!   coarse-to-fine pair) and 4x4 ones (the down-sampling layers; the transposed ones are their input
//!   gradients), forward and input gradient: F(3x3, 4x4) and F(5x5, 2x2) over the 2 x 2 phases of
//!   their input or output (`conv::winograd::strided`), 16 multiplications an output for each input
//!   channel instead of 49 for a 7x7 kernel, 5.8 instead of 16 for a 4x4 one;
//! - batch normalisation's backward: the ReLU's mask recomputed from the pre-normalisation output, the
//!   plane sums in AVX2;
//! - [`simd`]: the vector path (AVX-512, AVX2 with FMA, portable) the kernels written here run on,
//!   picked at run time (the `gemm` crate picks its own the same way);
//! - [`state`]: what an op's forward pass keeps for its backward pass, set once;
//! - [`profile`]: the kernels' own timers by kind and layer, off unless enabled (`examples/step_parts.rs`).

// The size limits of clippy.toml: no function over 100 lines (pedantic, so named here).
#![warn(clippy::too_many_lines)]

pub mod attention;
pub mod chain;
pub mod conv;
pub mod fused;
pub mod ops;
pub mod profile;
pub mod simd;
pub mod state;

use candle_core::{Result, Tensor, Var};
use candle_nn::{BatchNorm, Conv2d, ConvTranspose2d, ConvTranspose2dConfig, Module};

/// Which implementation of the layers runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// This module's custom ops (CPU only; candle's ops elsewhere).
    #[default]
    Fast,
    /// candle's own ops: the reference path.
    Candle,
}

impl std::str::FromStr for Kernels {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "fast" => Ok(Kernels::Fast),
            "candle" => Ok(Kernels::Candle),
            other => Err(format!(
                "unknown kernels {other:?}: expected fast or candle"
            )),
        }
    }
}

/// How a forward pass runs: training or inference, and which kernels.
#[derive(Debug, Clone, Copy)]
pub struct Ctx {
    pub train: bool,
    pub kernels: Kernels,
}

impl Ctx {
    fn fast(&self, x: &Tensor) -> bool {
        self.kernels == Kernels::Fast && x.device().is_cpu()
    }
}

/// A convolution layer's forward pass (weight and bias of `layer`) on `x`.
pub fn conv2d(layer: &Conv2d, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(x) {
        return layer.forward(x);
    }
    match (ctx.train, layer.bias()) {
        (false, Some(b)) => {
            let shift = b.to_vec1::<f32>()?;
            infer(
                x,
                layer.weight(),
                None,
                shift,
                false,
                conv_linear(layer.config()),
            )
        }
        _ => conv2d_with(x, layer.weight(), layer.bias(), layer.config()),
    }
}

/// A convolution with explicit weights (fast path).
pub fn conv2d_with(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    cfg: &candle_nn::Conv2dConfig,
) -> Result<Tensor> {
    linear_with_bias(x, weight, bias, conv_linear(cfg))
}

/// The layer's op (with a gradient), then the bias if there is one.
fn linear_with_bias(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    linear: ops::Linear,
) -> Result<Tensor> {
    let y = x.contiguous()?.apply_op2(&weight.contiguous()?, linear)?;
    match bias {
        Some(b) => y.apply_op2(&b.contiguous()?, fused::BiasAdd),
        None => Ok(y),
    }
}

fn conv_linear(cfg: &candle_nn::Conv2dConfig) -> ops::Linear {
    ops::Linear::Conv(ops::Conv2dOp {
        stride: cfg.stride,
        pad: cfg.padding,
        dil: cfg.dilation,
        groups: cfg.groups,
    })
}

fn transposed_linear(cfg: &ConvTranspose2dConfig) -> ops::Linear {
    ops::Linear::Transposed(ops::ConvTranspose2dOp {
        stride: cfg.stride,
        pad: cfg.padding,
        dil: cfg.dilation,
        out_pad: cfg.output_padding,
    })
}

/// Inference: the layer, a per-channel scale and shift and optional ReLU in one op (no gradient).
fn infer(
    x: &Tensor,
    weight: &Tensor,
    scale: Option<Vec<f32>>,
    shift: Vec<f32>,
    relu: bool,
    linear: ops::Linear,
) -> Result<Tensor> {
    let op = ops::InferOp {
        linear,
        scale,
        shift,
        relu,
    };
    x.contiguous()?.apply_op2_no_bwd(&weight.contiguous()?, &op)
}

/// A transposed-convolution layer's forward pass (at inference with its bias in the convolution's
/// epilogue, as [`conv2d`]).
pub fn conv_transpose2d(layer: &ConvTranspose2d, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(x) {
        return layer.forward(x);
    }
    let linear = transposed_linear(layer.config());
    match (ctx.train, layer.bias()) {
        (false, Some(b)) => infer(x, layer.weight(), None, b.to_vec1::<f32>()?, false, linear),
        _ => linear_with_bias(x, layer.weight(), layer.bias(), linear),
    }
}

/// Convolution + batch normalisation (+ ReLU).
pub fn conv_bn(conv: &Conv2d, bn: &BatchNorm, relu: bool, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(x) {
        return candle_bn(&conv.forward(x)?, bn, relu, ctx);
    }
    layer_bn(conv_layer(conv), bn, relu, x, ctx)
}

/// Transposed convolution + batch normalisation (+ ReLU).
pub fn conv_transpose_bn(
    conv: &ConvTranspose2d,
    bn: &BatchNorm,
    relu: bool,
    x: &Tensor,
    ctx: Ctx,
) -> Result<Tensor> {
    if !ctx.fast(x) {
        return candle_bn(&conv.forward(x)?, bn, relu, ctx);
    }
    layer_bn(transposed_layer(conv), bn, relu, x, ctx)
}

/// One layer of a [`chain`].
#[derive(Debug, Clone, Copy)]
pub enum Link<'a> {
    /// A convolution.
    Conv(&'a Conv2d),
    /// A convolution, batch normalisation, and ReLU if `true`.
    ConvBn(&'a Conv2d, &'a BatchNorm, bool),
    /// A transposed convolution, batch normalisation, and ReLU if `true`.
    UpBn(&'a ConvTranspose2d, &'a BatchNorm, bool),
}

impl Link<'_> {
    fn run(&self, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
        match *self {
            Link::Conv(conv) => conv2d(conv, x, ctx),
            Link::ConvBn(conv, bn, relu) => conv_bn(conv, bn, relu, x, ctx),
            Link::UpBn(up, bn, relu) => conv_transpose_bn(up, bn, relu, x, ctx),
        }
    }

    /// The layer's linear part and weights, and its batch norm and ReLU if it has them.
    fn parts(&self) -> (Layer<'_>, Option<(&BatchNorm, bool)>) {
        match *self {
            Link::Conv(conv) => (conv_layer(conv), None),
            Link::ConvBn(conv, bn, relu) => (conv_layer(conv), Some((bn, relu))),
            Link::UpBn(up, bn, relu) => (transposed_layer(up), Some((bn, relu))),
        }
    }
}

fn conv_layer(conv: &Conv2d) -> Layer<'_> {
    Layer {
        linear: conv_linear(conv.config()),
        weight: conv.weight(),
        bias: conv.bias(),
    }
}

fn transposed_layer(up: &ConvTranspose2d) -> Layer<'_> {
    Layer {
        linear: transposed_linear(up.config()),
        weight: up.weight(),
        bias: up.bias(),
    }
}

/// Layers in sequence, each feeding only the next. In training on the fast path they are one op
/// ([`chain::ChainTrainOp`]: no full-size gradient for candle to zero and add between them); otherwise,
/// and when a convolution without batch norm has a bias or no layer has a batch norm, one layer at a
/// time.
pub fn chain(links: &[Link], x: &Tensor, ctx: Ctx) -> Result<Tensor> {
    let parts: Vec<_> = links.iter().map(Link::parts).collect();
    // A chain passes its batch norms' affine values as one argument: it needs at least one.
    let fusable = parts.iter().any(|(_, bn)| bn.is_some())
        && parts.iter().all(|(layer, bn)| match bn {
            None => layer.bias.is_none(),
            Some((bn, _)) => bn.weight_and_bias().is_some(),
        });
    if !(ctx.train && ctx.fast(x) && links.len() > 1 && fusable) {
        return links
            .iter()
            .try_fold(x.clone(), |y, link| link.run(&y, ctx));
    }
    let (mut stages, mut dims, mut weights, mut affine, mut norms) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (layer, bn) in &parts {
        let (a, b, c, d) = layer.weight.dims4()?;
        dims.push([a, b, c, d]);
        weights.push(layer.weight.flatten_all()?);
        stages.push(match bn {
            None => chain::Stage::Linear(layer.linear),
            Some((bn, relu)) => {
                let Some((gamma, beta)) = bn.weight_and_bias() else {
                    candle_core::bail!("the fast batch norm needs an affine batch norm");
                };
                affine.extend([gamma.clone(), beta.clone()]);
                let batch = state::ForwardState::new("batch norm");
                norms.push((*bn, layer.bias, batch.clone()));
                chain::Stage::Bn(ops::ConvBnTrainOp {
                    linear: layer.linear,
                    relu: *relu,
                    eps: bn.eps(),
                    batch,
                })
            }
        });
    }
    let op = chain::ChainTrainOp::new(stages, dims);
    let y = x
        .contiguous()?
        .apply_op3(&Tensor::cat(&weights, 0)?, &Tensor::cat(&affine, 0)?, op)?;
    for (bn, bias, batch) in norms {
        update_running(bn, bias, &batch)?;
    }
    Ok(y)
}

/// candle's batch norm (+ ReLU): the reference path.
fn candle_bn(y: &Tensor, bn: &BatchNorm, relu: bool, ctx: Ctx) -> Result<Tensor> {
    let y = candle_nn::ModuleT::forward_t(bn, y, ctx.train)?;
    if relu {
        y.relu()
    } else {
        Ok(y)
    }
}

/// A layer's linear part and weights.
struct Layer<'a> {
    linear: ops::Linear,
    weight: &'a Tensor,
    bias: Option<&'a Tensor>,
}

/// The fast path of a layer followed by batch norm (+ ReLU): one fused op in training; at inference
/// the running statistics (and any bias) as a per-channel scale and shift in the layer's epilogue.
fn layer_bn(layer: Layer, bn: &BatchNorm, relu: bool, x: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if ctx.train {
        return layer_bn_train(&layer, bn, relu, x);
    }
    // Inference: the running statistics as a per-channel scale and shift, applied in the layer's
    // pass over its output (no candle ops to fold them into the weights on every call).
    let vec = |t: &Tensor| t.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>();
    let (mean, var) = (vec(bn.running_mean())?, vec(bn.running_var())?);
    let (gamma, beta) = match bn.weight_and_bias() {
        Some((w, b)) => (vec(w)?, vec(b)?),
        None => (vec![1.0; mean.len()], vec![0.0; mean.len()]),
    };
    let bias = layer.bias.map(vec).transpose()?;
    let (scale, shift) = (0..mean.len())
        .map(|c| {
            let scale = gamma[c] / (var[c] + bn.eps()).sqrt();
            let b = bias.as_ref().map_or(0.0, |b| b[c]);
            (scale as f32, (beta[c] + (b - mean[c]) * scale) as f32)
        })
        .unzip();
    infer(x, layer.weight, Some(scale), shift, relu, layer.linear)
}

/// Training: the fused layer + batch norm op; updates the running statistics as candle-nn does
/// (momentum, unbiased variance). A bias before the batch norm (GR-ConvNet's layers have one) changes
/// nothing the normalisation lets through, and its gradient is exactly zero, so the op leaves it out and
/// adds it to the running mean only, which is where it shows; the bias gets no gradient.
fn layer_bn_train(layer: &Layer, bn: &BatchNorm, relu: bool, x: &Tensor) -> Result<Tensor> {
    let Some((gamma, beta)) = bn.weight_and_bias() else {
        candle_core::bail!("the fast batch norm needs an affine batch norm");
    };
    let affine = Tensor::stack(&[gamma, beta], 0)?;
    let batch = state::ForwardState::new("batch norm");
    let op = ops::ConvBnTrainOp {
        linear: layer.linear,
        relu,
        eps: bn.eps(),
        batch: batch.clone(),
    };
    let y = x
        .contiguous()?
        .apply_op3(&layer.weight.contiguous()?, &affine, op)?;
    update_running(bn, layer.bias, &batch)?;
    Ok(y)
}

/// A training batch norm's running statistics moved toward the batch's, as candle-nn does (momentum,
/// unbiased variance); `bias` is the layer's bias before it, which shows only in the mean.
fn update_running(
    bn: &BatchNorm,
    bias: Option<&Tensor>,
    batch: &state::ForwardState<ops::BnBatch>,
) -> Result<()> {
    let stats = batch.kept()?;
    let count = (stats.z.len() / stats.mean.len()) as f64;
    let m = bn.momentum();
    let dev = bn.running_mean().device();
    let to_t = |v: Vec<f32>| Tensor::from_vec(v, stats.mean.len(), dev);
    let bias = bias
        .map(|b| b.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>())
        .transpose()?;
    let mean = (stats.mean.iter().enumerate())
        .map(|(c, &v)| (v + bias.as_ref().map_or(0.0, |b| b[c])) as f32)
        .collect();
    let unbiased = stats
        .var
        .iter()
        .map(|v| (v * count / (count - 1.0).max(1.0)) as f32)
        .collect();
    let running_mean = ((bn.running_mean() * (1.0 - m))? + (to_t(mean)? * m)?)?;
    let running_var = ((bn.running_var() * (1.0 - m))? + (to_t(unbiased)? * m)?)?;
    Var::from_tensor(bn.running_mean())?.set(&running_mean)?;
    Var::from_tensor(bn.running_var())?.set(&running_var)?;
    Ok(())
}

/// `relu(a + b)`.
pub fn add_relu(a: &Tensor, b: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(a) {
        return (a + b)?.relu();
    }
    a.contiguous()?
        .apply_op2(&b.contiguous()?, fused::Add { relu: true })
}

/// `a + b`, in parallel chunks. Besides candle's own add running on one thread, the convolution that
/// read its output ran slower: in GR-ConvNet's batch-1 forward pass the first convolution of each
/// residual block after the first took 6.3 ms against 5.4 for the others (the cause was not found),
/// and with this op all of them take 5.4.
pub fn add(a: &Tensor, b: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(a) {
        return a + b;
    }
    a.contiguous()?
        .apply_op2(&b.contiguous()?, fused::Add { relu: false })
}

/// The end of the coarse-to-fine stem: `0.5 coarse + 0.5 relu(fine + refined)`.
pub fn cf_merge(coarse: &Tensor, fine: &Tensor, refined: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(coarse) {
        return (coarse * 0.5)? + ((fine + refined)?.relu()? * 0.5)?;
    }
    coarse
        .contiguous()?
        .apply_op3(&fine.contiguous()?, &refined.contiguous()?, fused::CfMerge)
}

/// The plane means of `a + b`, (B, C, H, W) to (B, C).
pub fn pooled_sum(a: &Tensor, b: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(a) {
        return (a + b)?
            .mean(candle_core::D::Minus1)?
            .mean(candle_core::D::Minus1);
    }
    a.contiguous()?
        .apply_op2(&b.contiguous()?, fused::PooledSum)
}

/// `x + x1 w1 + x2 w2` per channel, `(w1, w2)` the softmax over the two branches of the plane means of
/// `x1` and `x2` (the feature refinement's fusion and residual addition).
pub fn pooled_mix_add(x: &Tensor, x1: &Tensor, x2: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(x) {
        let pool = |t: &Tensor| t.mean(candle_core::D::Minus1)?.mean(candle_core::D::Minus1);
        return x + branch_mix(x1, x2, &pool(x1)?, &pool(x2)?, ctx)?;
    }
    x.contiguous()?.apply_op3(
        &x1.contiguous()?,
        &x2.contiguous()?,
        fused::PooledMixAdd::default(),
    )
}

/// Weights two (B, C, H, W) maps per channel by a softmax over the two of the (B, C) logits `a` and `b`.
pub fn branch_mix(x1: &Tensor, x2: &Tensor, a: &Tensor, b: &Tensor, ctx: Ctx) -> Result<Tensor> {
    let logits = Tensor::stack(&[a, b], 1)?; // (B, 2, C)
    if !ctx.fast(x1) {
        let w = candle_nn::ops::softmax(&logits, 1)?;
        let w1 = w.narrow(1, 0, 1)?.squeeze(1)?.unsqueeze(2)?.unsqueeze(3)?;
        let w2 = w.narrow(1, 1, 1)?.squeeze(1)?.unsqueeze(2)?.unsqueeze(3)?;
        return x1.broadcast_mul(&w1)? + x2.broadcast_mul(&w2)?;
    }
    x1.contiguous()?
        .apply_op3(&x2.contiguous()?, &logits.contiguous()?, fused::BranchMix)
}

/// Smooth L1 (beta 1) of `pred` against `target` (B, C, H, W), averaged over each channel: (C,).
pub fn smooth_l1_means(pred: &Tensor, target: &Tensor, kernels: Kernels) -> Result<Tensor> {
    if kernels == Kernels::Fast && pred.device().is_cpu() {
        return pred
            .contiguous()?
            .apply_op2(&target.contiguous()?, fused::SmoothL1Means);
    }
    let d = (pred - target)?.abs()?;
    let small = d.minimum(1.0)?;
    let per = ((small.sqr()? * 0.5)? + (d - small)?)?;
    per.mean(3)?.mean(2)?.mean(0)
}

/// Four one-channel output heads (q, cos, sin, width; the same kernel size) on `y`, as (B, 4, H, W): on
/// the fast path one 4-channel convolution with the four heads' weights, else each head and a
/// concatenation.
pub fn heads(heads: &[Conv2d; 4], y: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(y) {
        let maps: Vec<Tensor> = heads.iter().map(|h| h.forward(y)).collect::<Result<_>>()?;
        return Tensor::cat(&maps, 1);
    }
    let weights: Vec<Tensor> = heads.iter().map(|h| h.weight().clone()).collect();
    let biases: Vec<Tensor> = heads.iter().filter_map(|h| h.bias().cloned()).collect();
    let bias = (biases.len() == 4)
        .then(|| Tensor::cat(&biases, 0))
        .transpose()?;
    let head = Conv2d::new(Tensor::cat(&weights, 0)?, bias, *heads[0].config());
    conv2d(&head, y, ctx)
}

/// External attention `M_v norm(M_k x)` on (B, C, H, W) maps, the memories candle-nn linear layers
/// without bias ([`attention::ExternalAttention`] on the fast path).
pub fn external_attention(
    x: &Tensor,
    mk: &candle_nn::Linear,
    mv: &candle_nn::Linear,
    ctx: Ctx,
) -> Result<Tensor> {
    if !ctx.fast(x) || mk.bias().is_some() || mv.bias().is_some() {
        let (b, c, h, w) = x.dims4()?;
        let tokens = x.flatten_from(2)?.transpose(1, 2)?.contiguous()?; // (B, N, C)
        let attn = attention_norm(&mk.forward(&tokens)?, ctx)?;
        return mv.forward(&attn)?.transpose(1, 2)?.reshape((b, c, h, w));
    }
    x.contiguous()?.apply_op3(
        &mk.weight().contiguous()?,
        &mv.weight().contiguous()?,
        attention::ExternalAttention::default(),
    )
}

/// External attention's double normalisation of logits (B, N positions, S slots): softmax over the
/// positions, then division by the sum over the slots (+ 1e-9).
pub fn attention_norm(logits: &Tensor, ctx: Ctx) -> Result<Tensor> {
    if !ctx.fast(logits) {
        let attn = candle_nn::ops::softmax(logits, 1)?;
        return attn.broadcast_div(&(attn.sum_keepdim(2)? + 1e-9)?);
    }
    logits.contiguous()?.apply_op1(fused::AttentionNorm)
}
