//! The candle custom ops around the slice kernels: convolution, transposed convolution and training-mode
//! batch normalisation (+ ReLU), each with a CPU forward and a backward that computes only the gradients
//! something needs (the input image's gradient, for one, is never computed).

use super::conv::{self, ConvGeom};
use super::profile;
use candle_core::{
    bail, CpuStorage, CustomOp2, CustomOp3, Device, Layout, Result, Shape, Storage, Tensor,
};
use rayon::prelude::*;

pub(super) fn cpu_slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => bail!("cfra kernels take contiguous tensors"),
    }
}

/// Runs `f` on the `f32` elements of a CPU tensor (made contiguous first).
pub fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(s) => Ok(f(cpu_slice(s, layout)?)),
        _ => bail!("cfra kernels run on the CPU"),
    }
}

fn dims4(l: &Layout) -> Result<[usize; 4]> {
    let (a, b, c, d) = l.shape().dims4()?;
    Ok([a, b, c, d])
}

fn tensor(v: Vec<f32>, dims: [usize; 4]) -> Result<Tensor> {
    Tensor::from_vec(v, Shape::from(dims.to_vec()), &Device::Cpu)
}

fn dims_of(t: &Tensor) -> Result<[usize; 4]> {
    let (a, b, c, d) = t.dims4()?;
    Ok([a, b, c, d])
}

/// The gradients of a two-argument op from the output gradient: `dx(dy, w)` for the input and
/// `dw(dy, x)` for the weights, each computed only when its argument needs a gradient.
fn gradients(
    (x, xd): (&Tensor, [usize; 4]),
    (w, wd): (&Tensor, [usize; 4]),
    grad: &Tensor,
    dx: impl FnOnce(&[f32], &[f32]) -> Vec<f32>,
    dw: impl FnOnce(&[f32], &[f32]) -> Vec<f32>,
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let gx = if x.track_op() {
        let v = with_f32(grad, |dy| with_f32(w, |wv| dx(dy, wv)))??;
        Some(tensor(v, xd)?)
    } else {
        None
    };
    let gw = if w.track_op() {
        let v = with_f32(grad, |dy| with_f32(x, |xv| dw(dy, xv)))??;
        Some(tensor(v, wd)?)
    } else {
        None
    };
    Ok((gx, gw))
}

/// `conv2d(x, w)` with candle's conventions (weight (cout, cin / groups, kh, kw), square stride,
/// padding and dilation).
#[derive(Debug, Clone, Copy)]
pub struct Conv2dOp {
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub groups: usize,
}

impl Conv2dOp {
    fn geom(&self, x: [usize; 4], w: [usize; 4]) -> Result<ConvGeom> {
        match ConvGeom::new(x, w, self.stride, self.pad, self.dil, self.groups) {
            Some(g) => Ok(g),
            None => bail!("conv2d: input {x:?} does not fit weight {w:?} with {self:?}"),
        }
    }
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "cfra-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("conv forward");
        let g = self.geom(dims4(l1)?, dims4(l2)?)?;
        let y = conv::forward(&g, cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        Ok((
            CpuStorage::F32(y),
            Shape::from((g.batch, g.cout, g.oh, g.ow)),
        ))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (xd, wd) = (dims_of(x)?, dims_of(w)?);
        let g = self.geom(xd, wd)?;
        gradients(
            (x, xd),
            (w, wd),
            grad,
            |dy, wv| {
                let _t = profile::scope("conv input grad");
                conv::input_grad(&g, dy, wv)
            },
            |dy, xv| {
                let _t = profile::scope("conv weight grad");
                conv::weight_grad(&g, xv, dy)
            },
        )
    }
}

/// Inference only: the convolution followed, in the same pass over its output, by a per-channel shift
/// (the bias, or a folded batch norm's) and optionally ReLU. Applied with `apply_op2_no_bwd`.
#[derive(Debug, Clone)]
pub struct Conv2dInferOp {
    pub conv: Conv2dOp,
    pub shift: Vec<f32>,
    pub relu: bool,
}

impl CustomOp2 for Conv2dInferOp {
    fn name(&self) -> &'static str {
        "cfra-conv2d-infer"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("conv inference");
        let g = self.conv.geom(dims4(l1)?, dims4(l2)?)?;
        if self.shift.len() != g.cout {
            bail!(
                "conv2d: {} shifts for {} channels",
                self.shift.len(),
                g.cout
            );
        }
        let mut y = conv::forward(&g, cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        y.par_chunks_mut(g.oh * g.ow)
            .enumerate()
            .for_each(|(p, plane)| {
                let b = self.shift[p % g.cout];
                for v in plane.iter_mut() {
                    let t = *v + b;
                    *v = if self.relu { t.max(0.0) } else { t };
                }
            });
        Ok((
            CpuStorage::F32(y),
            Shape::from((g.batch, g.cout, g.oh, g.ow)),
        ))
    }
}

/// `conv_transpose2d(x, w)` with candle's conventions (weight (cin, cout, kh, kw), one group): the input
/// gradient of the convolution that maps the output's shape back to the input's.
#[derive(Debug, Clone, Copy)]
pub struct ConvTranspose2dOp {
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub out_pad: usize,
}

impl ConvTranspose2dOp {
    /// The geometry of the adjoint convolution (its input = our output, its output = our input).
    fn geom(&self, [n, cin, h, w]: [usize; 4], [wi, cout, kh, kw]: [usize; 4]) -> Result<ConvGeom> {
        let side = |n: usize, k: usize| {
            ((n - 1) * self.stride + self.dil * (k - 1) + self.out_pad + 1)
                .checked_sub(2 * self.pad)
        };
        let g = match (side(h, kh), side(w, kw)) {
            (Some(oh), Some(ow)) if wi == cin && self.out_pad < self.stride.max(self.dil) => {
                ConvGeom::new(
                    [n, cout, oh, ow],
                    [cin, cout, kh, kw],
                    self.stride,
                    self.pad,
                    self.dil,
                    1,
                )
            }
            _ => None,
        };
        match g {
            Some(g) if g.oh == h && g.ow == w => Ok(g),
            _ => bail!(
                "conv_transpose2d: input {:?} does not fit weight {:?} with {self:?}",
                [n, cin, h, w],
                [wi, cout, kh, kw]
            ),
        }
    }
}

impl CustomOp2 for ConvTranspose2dOp {
    fn name(&self) -> &'static str {
        "cfra-conv-transpose2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _t = profile::scope("transposed forward");
        let g = self.geom(dims4(l1)?, dims4(l2)?)?;
        let y = conv::input_grad(&g, cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        Ok((CpuStorage::F32(y), Shape::from((g.batch, g.cin, g.h, g.w))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (xd, wd) = (dims_of(x)?, dims_of(w)?);
        let g = self.geom(xd, wd)?;
        gradients(
            (x, xd),
            (w, wd),
            grad,
            |dy, wv| {
                let _t = profile::scope("transposed input grad");
                conv::forward(&g, dy, wv)
            },
            |dy, xv| {
                let _t = profile::scope("transposed weight grad");
                conv::weight_grad(&g, dy, xv)
            },
        )
    }
}

/// Per-channel mean and biased variance of a (B, C, H, W) slice, accumulated in f64 in a fixed order.
pub fn channel_stats(x: &[f32], [b, c, h, w]: [usize; 4]) -> (Vec<f64>, Vec<f64>) {
    let plane = h * w;
    let count = (b * plane) as f64;
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let (mut s, mut s2) = (0f64, 0f64);
            for n in 0..b {
                let p = &x[(n * c + ch) * plane..(n * c + ch + 1) * plane];
                let (a, a2) = p
                    .iter()
                    .fold((0f32, 0f32), |(a, a2), &v| (a + v, a2 + v * v));
                s += a as f64;
                s2 += a2 as f64;
            }
            let mean = s / count;
            (mean, (s2 / count - mean * mean).max(0.0))
        })
        .unzip()
}

/// Training-mode batch normalisation with the batch's statistics (given), optionally followed by ReLU:
/// `y = [relu](gamma * (x - mean) * invstd + beta)`, arguments (x, gamma, beta).
#[derive(Debug, Clone)]
pub struct BatchNormTrainOp {
    pub mean: Vec<f32>,
    pub invstd: Vec<f32>,
    pub relu: bool,
}

impl CustomOp3 for BatchNormTrainOp {
    fn name(&self) -> &'static str {
        "cfra-batch-norm-train"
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
        let _t = profile::scope("batch norm forward");
        let [_, c, h, w] = dims4(l1)?;
        let (x, gamma, beta) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(h * w)
            .zip(x.par_chunks(h * w))
            .enumerate()
            .for_each(|(p, (out, inp))| {
                let ch = p % c;
                let scale = gamma[ch] * self.invstd[ch];
                let shift = beta[ch] - self.mean[ch] * scale;
                for (o, &v) in out.iter_mut().zip(inp) {
                    let t = v * scale + shift;
                    *o = if self.relu { t.max(0.0) } else { t };
                }
            });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("batch norm backward");
        let (b, c, h, w) = x.dims4()?;
        let plane = h * w;
        let count = (b * plane) as f32;
        let gv = gamma.to_vec1::<f32>()?;
        let (dx, dgamma, dbeta) = with_f32(x, |xs| {
            with_f32(grad, |gs| {
                with_f32(res, |ys| {
                    // The gradient through the ReLU, then the per-channel sums of dy and dy * xhat.
                    let gm: Vec<f32> = if self.relu {
                        gs.par_iter()
                            .zip(ys.par_iter())
                            .map(|(&g, &y)| if y > 0.0 { g } else { 0.0 })
                            .collect()
                    } else {
                        gs.to_vec()
                    };
                    let xhat = |ch: usize, v: f32| (v - self.mean[ch]) * self.invstd[ch];
                    let sums: Vec<(f32, f32)> = (0..c)
                        .into_par_iter()
                        .map(|ch| {
                            let (mut sg, mut sgx) = (0f64, 0f64);
                            for n in 0..b {
                                let at = (n * c + ch) * plane..(n * c + ch + 1) * plane;
                                let (a, a2) = gm[at.clone()]
                                    .iter()
                                    .zip(&xs[at])
                                    .fold((0f32, 0f32), |(a, a2), (&d, &v)| {
                                        (a + d, a2 + d * xhat(ch, v))
                                    });
                                sg += a as f64;
                                sgx += a2 as f64;
                            }
                            (sg as f32, sgx as f32)
                        })
                        .collect();
                    let mut dx = vec![0f32; xs.len()];
                    dx.par_chunks_mut(plane).enumerate().for_each(|(p, out)| {
                        let ch = p % c;
                        let (sg, sgx) = sums[ch];
                        let k = gv[ch] * self.invstd[ch];
                        let at = p * plane..(p + 1) * plane;
                        for ((o, &d), &v) in out.iter_mut().zip(&gm[at.clone()]).zip(&xs[at]) {
                            *o = k * (d - sg / count - xhat(ch, v) * sgx / count);
                        }
                    });
                    let dgamma: Vec<f32> = sums.iter().map(|s| s.1).collect();
                    let dbeta: Vec<f32> = sums.iter().map(|s| s.0).collect();
                    (dx, dgamma, dbeta)
                })
            })
        })???;
        let dev = Device::Cpu;
        Ok((
            x.track_op().then(|| tensor(dx, [b, c, h, w])).transpose()?,
            Some(Tensor::from_vec(dgamma, c, &dev)?),
            Some(Tensor::from_vec(dbeta, c, &dev)?),
        ))
    }
}
