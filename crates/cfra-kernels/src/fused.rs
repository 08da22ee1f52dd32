//! Element-wise steps of the network fused into single candle ops, each with a CPU forward and a
//! closed-form backward.
//!
//! candle records every tensor op as a graph node, and its backward pass gives each node's inputs a
//! zero tensor to accumulate into before adding their gradient: an addition followed by a ReLU over a
//! 3.2 M-element activation costs about 1.7 ms forward but 19 ms backward (measured at batch 8 of the
//! paper preset). The ops here do each step in one pass forward and one or two passes backward:
//! - [`Add`]: `a + b` or `relu(a + b)`, the tail of the residual blocks (GR-ConvNet's without the ReLU)
//!   and of the external attention;
//! - [`CfMerge`]: `0.5 coarse + 0.5 relu(fine + refined)`, the end of the coarse-to-fine stem;
//! - [`BranchMix`]: `x1 w1 + x2 w2` with `(w1, w2)` a softmax of two logits per image and channel, the
//!   fusion of the selective-kernel branches;
//! - [`PooledMixAdd`]: `x + x1 w1 + x2 w2` with the logits the branches' own plane means, the fusion
//!   of the feature-refinement branches and its residual addition;
//! - [`PooledSum`]: the plane means of `a + b`, the selective kernel's channel descriptor;
//! - [`SmoothL1Means`]: the per-map means of the smooth-L1 (beta 1) loss;
//! - [`BiasAdd`]: a per-channel bias;
//! - [`AttentionNorm`]: external attention's double normalisation.
//!
//! Planes (one image, one channel) are the unit of parallel work, and every sum runs in a fixed order,
//! so results do not depend on scheduling.

use super::ops::{cpu_slice, filled_chunks, lane_sums, plane_zip_map, with_f32};
use super::profile;
use crate::state::ForwardState;
use candle_core::{
    bail, CpuStorage, CustomOp1, CustomOp2, CustomOp3, Device, Layout, Result, Shape, Tensor,
};
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Elements per parallel chunk of the plain element-wise loops.
const CHUNK: usize = 1 << 16;

fn same_shape(what: &str, a: &Layout, b: &Layout) -> Result<()> {
    if a.shape() != b.shape() {
        bail!("{what}: shapes {:?} and {:?} differ", a.shape(), b.shape());
    }
    Ok(())
}

fn cpu_tensor(v: Vec<f32>, shape: &Shape) -> Result<Tensor> {
    Tensor::from_vec(v, shape.clone(), &Device::Cpu)
}

/// `out[i] = f(a[i], b[i])`, in parallel chunks.
fn zip_map(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) -> Vec<f32> {
    plane_zip_map(a, b, CHUNK, |_| &f)
}

/// `a + b` for two tensors of one shape, then a ReLU if `relu`.
#[derive(Debug, Clone, Copy)]
pub struct Add {
    pub relu: bool,
}

impl CustomOp2 for Add {
    fn name(&self) -> &'static str {
        if self.relu {
            "cfra-add-relu"
        } else {
            "cfra-add"
        }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope(if self.relu {
            "add-relu forward"
        } else {
            "add forward"
        });
        same_shape(self.name(), l1, l2)?;
        let (a, b) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        let y = if self.relu {
            zip_map(a, b, |a, b| (a + b).max(0.0))
        } else {
            zip_map(a, b, |a, b| a + b)
        };
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = if self.relu {
            let _t = profile::scope("add-relu backward");
            let g = with_f32(grad, |g| {
                with_f32(res, |y| zip_map(g, y, |g, y| if y > 0.0 { g } else { 0.0 }))
            })??;
            cpu_tensor(g, res.shape())?
        } else {
            grad.clone()
        };
        Ok((a.track_op().then(|| g.clone()), b.track_op().then_some(g)))
    }
}

/// `0.5 coarse + 0.5 relu(fine + refined)`, arguments (coarse, fine, refined) of one shape.
#[derive(Debug, Clone, Copy)]
pub struct CfMerge;

impl CustomOp3 for CfMerge {
    fn name(&self) -> &'static str {
        "cfra-cf-merge"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("cf-merge forward");
        same_shape("cf-merge", l1, l2)?;
        same_shape("cf-merge", l1, l3)?;
        let (c, f, r) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let mut y = zip_map(f, r, |f, r| 0.5 * (f + r).max(0.0));
        y.par_chunks_mut(CHUNK)
            .zip(c.par_chunks(CHUNK))
            .for_each(|(y, c)| {
                for (y, &c) in y.iter_mut().zip(c) {
                    *y += 0.5 * c;
                }
            });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        coarse: &Tensor,
        fine: &Tensor,
        refined: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("cf-merge backward");
        let dcoarse = coarse.track_op().then(|| grad * 0.5).transpose()?;
        if !fine.track_op() && !refined.track_op() {
            return Ok((dcoarse, None, None));
        }
        let sum = with_f32(fine, |f| with_f32(refined, |r| zip_map(f, r, |f, r| f + r)))??;
        let d = with_f32(grad, |g| {
            zip_map(g, &sum, |g, s| if s > 0.0 { 0.5 * g } else { 0.0 })
        })?;
        let d = cpu_tensor(d, grad.shape())?;
        Ok((
            dcoarse,
            fine.track_op().then(|| d.clone()),
            refined.track_op().then_some(d),
        ))
    }
}

/// The two branch weights of each (image, channel): the softmax of its pair of logits, laid out
/// (B, 2, C) as `Tensor::stack(&[a, b], 1)` gives them.
fn branch_weights(logits: &[f32], b: usize, c: usize) -> Vec<(f32, f32)> {
    (0..b * c)
        .map(|p| {
            let (n, ch) = (p / c, p % c);
            let (l1, l2) = (logits[n * 2 * c + ch], logits[n * 2 * c + c + ch]);
            let m = l1.max(l2);
            let (e1, e2) = ((l1 - m).exp(), (l2 - m).exp());
            (e1 / (e1 + e2), e2 / (e1 + e2))
        })
        .collect()
}

/// Each plane's sums of `a` and of `b` ([`lane_sums`]), planes in parallel.
fn plane_sums(a: &[f32], b: &[f32], plane: usize) -> Vec<(f64, f64)> {
    (a.par_chunks(plane).zip(b.par_chunks(plane)))
        .map(|(a, b)| lane_sums(plane, |i| (a[i], b[i])))
        .collect()
}

/// Each plane's sums of `g a` and of `g b` ([`lane_sums`]), planes in parallel: what a gradient
/// `g` gives the two branches' weights.
fn plane_dots(g: &[f32], a: &[f32], b: &[f32], plane: usize) -> Vec<(f64, f64)> {
    (g.par_chunks(plane))
        .zip(a.par_chunks(plane).zip(b.par_chunks(plane)))
        .map(|(g, (a, b))| lane_sums(plane, |i| (g[i] * a[i], g[i] * b[i])))
        .collect()
}

/// The plane means of `a + b`: arguments (a, b) of shape (B, C, H, W), result (B, C).
#[derive(Debug, Clone, Copy)]
pub struct PooledSum;

impl CustomOp2 for PooledSum {
    fn name(&self) -> &'static str {
        "cfra-pooled-sum"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("pooled-sum forward");
        same_shape("pooled-sum", l1, l2)?;
        let (b, c, h, w) = l1.shape().dims4()?;
        let plane = h * w;
        let (x1, x2) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        let means: Vec<f32> = (plane_sums(x1, x2, plane).into_iter())
            .map(|(s1, s2)| ((s1 + s2) / plane as f64) as f32)
            .collect();
        Ok((CpuStorage::F32(means), Shape::from((b, c))))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("pooled-sum backward");
        let (_, _, h, w) = a.dims4()?;
        let plane = h * w;
        // Every element of a plane gets its mean's gradient / plane, in both inputs: one tensor.
        let g = with_f32(grad, |g| {
            let fill = |p: usize, out: &mut [MaybeUninit<f32>]| {
                out.fill(MaybeUninit::new(g[p] / plane as f32));
            };
            // SAFETY: every plane is filled.
            unsafe { filled_chunks(g.len() * plane, plane, fill) }
        })?;
        let g = cpu_tensor(g, a.shape())?;
        Ok((a.track_op().then(|| g.clone()), b.track_op().then_some(g)))
    }
}

/// `x + x1 w1 + x2 w2` per channel, `(w1, w2)` the softmax over the two branches of the plane means of
/// `x1` and `x2`; arguments (x, x1, x2), all (B, C, H, W). The weights are kept for the backward pass.
#[derive(Debug, Clone)]
pub struct PooledMixAdd {
    weights: ForwardState<Vec<(f32, f32)>>,
}

impl Default for PooledMixAdd {
    fn default() -> Self {
        PooledMixAdd {
            weights: ForwardState::new("pooled-mix-add"),
        }
    }
}

impl CustomOp3 for PooledMixAdd {
    fn name(&self) -> &'static str {
        "cfra-pooled-mix-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("pooled-mix-add forward");
        same_shape("pooled-mix-add", l1, l2)?;
        same_shape("pooled-mix-add", l2, l3)?;
        let (b, c, h, w) = l1.shape().dims4()?;
        let plane = h * w;
        let (x, x1, x2) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let mean = |s: f64| (s / plane as f64) as f32;
        let means: Vec<(f32, f32)> = (plane_sums(x1, x2, plane).into_iter())
            .map(|(s1, s2)| (mean(s1), mean(s2)))
            .collect();
        let logits: Vec<f32> = (0..b)
            .flat_map(|n| {
                let image = &means[n * c..][..c];
                image.iter().map(|m| m.0).chain(image.iter().map(|m| m.1))
            })
            .collect();
        let weights = branch_weights(&logits, b, c);
        let fill = |p: usize, out: &mut [MaybeUninit<f32>]| {
            let (w1, w2) = weights[p];
            let at = p * plane..p * plane + out.len();
            let ins = x[at.clone()].iter().zip(&x1[at.clone()]).zip(&x2[at]);
            for (o, ((&x, &a), &bv)) in out.iter_mut().zip(ins) {
                o.write(x + a * w1 + bv * w2);
            }
        };
        // SAFETY: every plane's elements are written.
        let y = unsafe { filled_chunks(x.len(), plane, fill) };
        self.weights.keep(weights)?;
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        x1: &Tensor,
        x2: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("pooled-mix-add backward");
        let weights = self.weights.kept()?;
        let (_, _, h, w) = x1.dims4()?;
        let plane = h * w;
        // Each branch's weight takes sum(grad * x_i) over the plane; through the two-way softmax and
        // the mean, every element of both branches gets k = w1 w2 (s1 - s2) / plane, with opposite
        // signs.
        let (d1, d2) = with_f32(grad, |g| {
            with_f32(x1, |a| {
                with_f32(x2, |bx| {
                    let shift: Vec<f32> = (plane_dots(g, a, bx, plane).into_iter())
                        .zip(weights)
                        .map(|((s1, s2), &(w1, w2))| {
                            ((w1 as f64) * (w2 as f64) * (s1 - s2) / plane as f64) as f32
                        })
                        .collect();
                    let branch = |first: bool| {
                        plane_zip_map(g, g, plane, |p| {
                            let (w1, w2) = weights[p];
                            let (k, d) = if first {
                                (w1, shift[p])
                            } else {
                                (w2, -shift[p])
                            };
                            move |g, _| g * k + d
                        })
                    };
                    (branch(true), branch(false))
                })
            })
        })???;
        Ok((
            x.track_op().then(|| grad.clone()),
            x1.track_op()
                .then(|| cpu_tensor(d1, grad.shape()))
                .transpose()?,
            x2.track_op()
                .then(|| cpu_tensor(d2, grad.shape()))
                .transpose()?,
        ))
    }
}

/// `x1 w1 + x2 w2` per channel, `(w1, w2)` the softmax over the two branches of the logits;
/// arguments (x1, x2 of shape (B, C, H, W), logits (B, 2, C)).
#[derive(Debug, Clone, Copy)]
pub struct BranchMix;

impl BranchMix {
    fn dims(x: &Layout, logits: &Layout) -> Result<(usize, usize, usize)> {
        let (b, c, h, w) = x.shape().dims4()?;
        if logits.shape().dims() != [b, 2, c] {
            bail!(
                "branch-mix: logits {:?} do not fit maps {:?}",
                logits.shape(),
                x.shape()
            );
        }
        Ok((b, c, h * w))
    }
}

impl CustomOp3 for BranchMix {
    fn name(&self) -> &'static str {
        "cfra-branch-mix"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("branch-mix forward");
        same_shape("branch-mix", l1, l2)?;
        let (b, c, plane) = Self::dims(l1, l3)?;
        let (x1, x2) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        let weights = branch_weights(cpu_slice(s3, l3)?, b, c);
        let y = plane_zip_map(x1, x2, plane, |p| {
            let (w1, w2) = weights[p];
            move |a, b| a * w1 + b * w2
        });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x1: &Tensor,
        x2: &Tensor,
        logits: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("branch-mix backward");
        let (b, c, h, w) = x1.dims4()?;
        let plane = h * w;
        let weights = with_f32(logits, |l| branch_weights(l, b, c))?;
        let scaled = |which: usize| -> Result<Tensor> {
            let v = with_f32(grad, |g| {
                plane_zip_map(g, g, plane, |p| {
                    let k = if which == 0 {
                        weights[p].0
                    } else {
                        weights[p].1
                    };
                    move |g, _| g * k
                })
            })?;
            cpu_tensor(v, grad.shape())
        };
        let dx1 = x1.track_op().then(|| scaled(0)).transpose()?;
        let dx2 = x2.track_op().then(|| scaled(1)).transpose()?;
        let dlogits = if logits.track_op() {
            // d/dw of each branch = sum over the plane of grad * x; then the two-way softmax's Jacobian.
            let dots = with_f32(grad, |g| {
                with_f32(x1, |a| with_f32(x2, |bx| plane_dots(g, a, bx, plane)))
            })???;
            let mut d = vec![0f32; b * 2 * c];
            for (p, (&(w1, w2), &(s1, s2))) in weights.iter().zip(&dots).enumerate() {
                let (n, ch) = (p / c, p % c);
                let k = (w1 as f64) * (w2 as f64) * (s1 - s2);
                d[n * 2 * c + ch] = k as f32;
                d[n * 2 * c + c + ch] = -k as f32;
            }
            Some(Tensor::from_vec(d, (b, 2, c), &Device::Cpu)?)
        } else {
            None
        };
        Ok((dx1, dx2, dlogits))
    }
}

/// The smooth-L1 (beta 1) loss of `pred` against `target` (B, C, H, W), averaged over each channel:
/// output (C,). Arguments (pred, target).
#[derive(Debug, Clone, Copy)]
pub struct SmoothL1Means;

/// Each channel's element count and the chunks of it: one chunk a plane, planes (n, c) in order.
fn channel_planes(l: &Layout) -> Result<(usize, usize, usize)> {
    let (b, c, h, w) = l.shape().dims4()?;
    Ok((b, c, h * w))
}

/// Each channel's total of per-plane sums (planes (n, c) in order), adding the images in order.
fn channel_totals(plane_sums: &[f64], b: usize, c: usize) -> impl Iterator<Item = f64> + '_ {
    (0..c).map(move |ch| (0..b).map(|n| plane_sums[n * c + ch]).sum::<f64>())
}

impl CustomOp2 for SmoothL1Means {
    fn name(&self) -> &'static str {
        "cfra-smooth-l1-means"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("smooth-l1-means forward");
        same_shape("smooth-l1", l1, l2)?;
        let (b, c, plane) = channel_planes(l1)?;
        let (p, t) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        let sums: Vec<f64> = p
            .par_chunks(plane)
            .zip(t.par_chunks(plane))
            .map(|(p, t)| {
                p.iter()
                    .zip(t)
                    .map(|(&p, &t)| {
                        let d = (p - t).abs();
                        (if d < 1.0 { 0.5 * d * d } else { d - 0.5 }) as f64
                    })
                    .sum::<f64>()
            })
            .collect();
        let count = (b * plane) as f64;
        let means = channel_totals(&sums, b, c)
            .map(|t| (t / count) as f32)
            .collect();
        Ok((CpuStorage::F32(means), Shape::from(c)))
    }

    fn bwd(
        &self,
        pred: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("smooth-l1-means backward");
        let (b, c, h, w) = pred.dims4()?;
        let plane = h * w;
        let scale: Vec<f32> = grad
            .to_vec1::<f32>()?
            .iter()
            .map(|g| g / (b * plane) as f32)
            .collect();
        let dpred = with_f32(pred, |p| {
            with_f32(target, |t| {
                plane_zip_map(p, t, plane, |k| {
                    let s = scale[k % c];
                    move |p, t| s * (p - t).clamp(-1.0, 1.0)
                })
            })
        })??;
        let dpred = cpu_tensor(dpred, pred.shape())?;
        let dtarget = target.track_op().then(|| dpred.neg()).transpose()?;
        Ok((pred.track_op().then_some(dpred), dtarget))
    }
}

/// `x + bias` per channel of a (B, C, H, W) tensor, bias (C,): candle's broadcast addition costs about
/// 40 ms backward at (8, 32, 112, 112), its sum over the broadcast dimensions being a strided
/// reduction; here it is one pass over planes.
#[derive(Debug, Clone, Copy)]
pub struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "cfra-bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("bias-add forward");
        let (_, c, plane) = channel_planes(l1)?;
        let (x, bias) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        if bias.len() != c {
            bail!("bias-add: {} biases for {c} channels", bias.len());
        }
        let y = plane_zip_map(x, x, plane, |p| {
            let b = bias[p % c];
            move |x, _| x + b
        });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("bias-add backward");
        let (b, c, h, w) = grad.dims4()?;
        let dbias = if bias.track_op() {
            let sums = with_f32(grad, |g| {
                g.par_chunks(h * w)
                    .map(|p| p.iter().map(|&v| v as f64).sum::<f64>())
                    .collect::<Vec<_>>()
            })?;
            let d: Vec<f32> = channel_totals(&sums, b, c).map(|t| t as f32).collect();
            Some(Tensor::from_vec(d, c, &Device::Cpu)?)
        } else {
            None
        };
        Ok((x.track_op().then(|| grad.clone()), dbias))
    }
}

/// External attention's double normalisation of the logits (B, N, S) (N positions, S memory slots):
/// a softmax over the positions, then each position's weights divided by their sum over the slots
/// (+ 1e-9). One pass each way where candle's softmax alone was five ops (about 11 ms forward and
/// 25 ms backward at (8, 3136, 64)).
#[derive(Debug, Clone, Copy)]
pub struct AttentionNorm;

/// The softmax over positions of one image's logits (N x S, row-major), in place of `out`.
fn softmax_positions(l: &[f32], s: usize, out: &mut [f32]) {
    let mut max = vec![f32::NEG_INFINITY; s];
    for row in l.chunks(s) {
        for (m, &v) in max.iter_mut().zip(row) {
            *m = m.max(v);
        }
    }
    let mut sum = vec![0f32; s];
    for (o, row) in out.chunks_mut(s).zip(l.chunks(s)) {
        for (((o, &v), &m), t) in o.iter_mut().zip(row).zip(&max).zip(sum.iter_mut()) {
            *o = (v - m).exp();
            *t += *o;
        }
    }
    for o in out.chunks_mut(s) {
        for (o, &t) in o.iter_mut().zip(&sum) {
            *o /= t;
        }
    }
}

/// The double normalisation of one image's logits `l` (N x S, row-major) into `y`: the softmax over
/// positions, then each position's values divided by their sum over the slots (+ 1e-9).
pub(super) fn attention_norm_image(l: &[f32], s: usize, y: &mut [f32]) {
    softmax_positions(l, s, y);
    for row in y.chunks_mut(s) {
        let r = row.iter().sum::<f32>() + 1e-9;
        for v in row.iter_mut() {
            *v /= r;
        }
    }
}

/// The gradient `d` of one image's logits `l` from its normalised values `ys` and their gradient `gs`
/// ([`attention_norm_image`]).
pub(super) fn attention_norm_image_backward(
    l: &[f32],
    ys: &[f32],
    gs: &[f32],
    s: usize,
    d: &mut [f32],
) {
    // a = softmax over positions; y = a / r with r = sum over slots of a.
    let mut a = vec![0f32; l.len()];
    softmax_positions(l, s, &mut a);
    // d/da = (g - sum_slots(g y)) / r, row by row (r recomputed from a).
    for ((d, g), (y, a)) in d
        .chunks_mut(s)
        .zip(gs.chunks(s))
        .zip(ys.chunks(s).zip(a.chunks(s)))
    {
        let r = a.iter().sum::<f32>() + 1e-9;
        let gy: f32 = g.iter().zip(y).map(|(g, y)| g * y).sum();
        for (d, &g) in d.iter_mut().zip(g) {
            *d = (g - gy) / r;
        }
    }
    // Through the softmax over positions: a (da - sum_positions(a da)).
    let mut dot = vec![0f32; s];
    for (d, a) in d.chunks(s).zip(a.chunks(s)) {
        for ((t, &d), &a) in dot.iter_mut().zip(d).zip(a) {
            *t += a * d;
        }
    }
    for (d, a) in d.chunks_mut(s).zip(a.chunks(s)) {
        for ((d, &a), &t) in d.iter_mut().zip(a).zip(&dot) {
            *d = a * (*d - t);
        }
    }
}

impl CustomOp1 for AttentionNorm {
    fn name(&self) -> &'static str {
        "cfra-attention-norm"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("attention-norm forward");
        let (_, n, s) = l1.shape().dims3()?;
        let l = cpu_slice(s1, l1)?;
        let mut y = vec![0f32; l.len()];
        y.par_chunks_mut(n * s)
            .zip(l.par_chunks(n * s))
            .for_each(|(y, l)| attention_norm_image(l, s, y));
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(&self, logits: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let _t = profile::scope("attention-norm backward");
        let (_, n, s) = logits.dims3()?;
        let d = with_f32(logits, |l| {
            with_f32(res, |ys| {
                with_f32(grad, |gs| {
                    let mut d = vec![0f32; l.len()];
                    d.par_chunks_mut(n * s)
                        .zip(l.par_chunks(n * s).zip(ys.par_chunks(n * s)))
                        .zip(gs.par_chunks(n * s))
                        .for_each(|((d, (l, ys)), gs)| {
                            attention_norm_image_backward(l, ys, gs, s, d)
                        });
                    d
                })
            })
        })???;
        Ok(Some(Tensor::from_vec(
            d,
            logits.shape().clone(),
            &Device::Cpu,
        )?))
    }
}
