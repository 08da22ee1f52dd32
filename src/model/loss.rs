//! The training loss: a per-map loss of each of the four output maps (quality, cos 2θ, sin 2θ, opening)
//! against its target, weighted and summed; the network's `ArchSettings` says which loss and weights. Smooth
//! L1 (beta 1; CFRA, GR-ConvNet) is one fused op on the CPU (`kernels::smooth_l1_means`;
//! `Kernels::Candle` gives candle's tensor ops, the reference the fused kernel is tested against); the
//! squared error (GG-CNN) is candle's ops.

use super::kernels::Kernels;
use super::LossKind;
use candle_core::Tensor;

/// The paper's weights (q, cos, sin, width).
pub const CFRA_WEIGHTS: [f64; 4] = [1.2, 1.0, 1.0, 1.0];

/// Smooth L1 (beta 1) of each of the four maps, as (total under the paper's weights, per-map means);
/// one fused op on the CPU (see `model::kernels::fused`).
pub fn loss(pred: &Tensor, target: &Tensor) -> candle_core::Result<(Tensor, [Tensor; 4])> {
    loss_with(
        pred,
        target,
        LossKind::SmoothL1,
        CFRA_WEIGHTS,
        Kernels::Fast,
    )
}

/// [`loss`] with the loss, its weights and the kernels chosen (`Kernels::Candle`: candle's tensor ops,
/// the reference; the squared error is candle's ops on every path).
pub fn loss_with(
    pred: &Tensor,
    target: &Tensor,
    kind: LossKind,
    weights: [f64; 4],
    kernels: Kernels,
) -> candle_core::Result<(Tensor, [Tensor; 4])> {
    let means = match kind {
        LossKind::SmoothL1 => super::kernels::smooth_l1_means(pred, target, kernels)?,
        LossKind::SquaredError => (pred - target)?.sqr()?.mean(3)?.mean(2)?.mean(0)?,
    };
    let weights = Tensor::new(&weights.map(|w| w as f32), means.device())?;
    let total = (&means * weights)?.sum_all()?;
    let map = |k: usize| means.narrow(0, k, 1)?.squeeze(0);
    Ok((total, [map(0)?, map(1)?, map(2)?, map(3)?]))
}
