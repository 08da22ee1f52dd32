//! The candle custom ops around the slice kernels: a convolution or transposed convolution ([`Linear`])
//! alone, with a per-channel shift and ReLU at inference ([`InferOp`]), or followed by training-mode
//! batch normalisation and ReLU in one op ([`ConvBnTrainOp`]: the convolution's output never becomes a
//! candle tensor, so candle's backward has one full-size gradient fewer to zero and accumulate). Each
//! op has a CPU forward and a backward that computes only the gradients something needs (the input
//! image's gradient, for one, is never computed).

use super::conv::{self, ConvGeom};
use super::profile;
use super::simd::{self, Arith, Path};
use crate::state::ForwardState;
use candle_core::{
    bail, CpuStorage, CustomOp2, CustomOp3, Device, Layout, Result, Shape, Storage, Tensor,
};
use rayon::prelude::*;
use std::mem::MaybeUninit;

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

/// `len` elements computed in parallel chunks of `chunk` (the last may be shorter):
/// `fill(chunk index, chunk)` writes each, with no zeroing pass first (on these memory-bound passes a
/// zeroing costs about as much as the pass itself).
///
/// # Safety
/// `fill` must write every element of the chunk it gets.
pub(super) unsafe fn filled_chunks(
    len: usize,
    chunk: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<f32>]) + Sync,
) -> Vec<f32> {
    let mut v = Vec::with_capacity(len);
    v.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(k, c)| fill(k, c));
    // SAFETY: every chunk was written in full (the caller's promise).
    unsafe { v.set_len(len) };
    v
}

/// `out[i] = f_p(a[i], b[i])` where `f_p = per_plane(p)` for the plane `p` of `plane` elements that
/// holds `i`; planes in parallel, written without zeroing.
pub(super) fn plane_zip_map<F: Fn(f32, f32) -> f32>(
    a: &[f32],
    b: &[f32],
    plane: usize,
    per_plane: impl Fn(usize) -> F + Sync,
) -> Vec<f32> {
    assert_eq!(a.len(), b.len());
    let fill = |p: usize, o: &mut [MaybeUninit<f32>]| {
        let f = per_plane(p);
        let at = p * plane..p * plane + o.len();
        for ((o, &a), &b) in o.iter_mut().zip(&a[at.clone()]).zip(&b[at]) {
            o.write(f(a, b));
        }
    };
    // SAFETY: each plane zips with the same range of `a` and `b` (of `a`'s length, checked).
    unsafe { filled_chunks(a.len(), plane, fill) }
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

/// `conv2d(x, w)` with candle's conventions (weight (cout, cin / groups, kh, kw), square stride,
/// padding and dilation).
#[derive(Debug, Clone, Copy)]
pub struct Conv2dOp {
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub groups: usize,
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

/// The linear part of a layer: a convolution or a transposed convolution, both computed by the three
/// kernels of [`conv`] (a transposed convolution is the adjoint of the convolution `Linear::geom`
/// describes, so its forward pass is that convolution's input gradient and vice versa).
#[derive(Debug, Clone, Copy)]
pub enum Linear {
    Conv(Conv2dOp),
    Transposed(ConvTranspose2dOp),
}

impl Linear {
    /// The geometry of the convolution behind the layer for input dims `x` and weight dims `w`.
    pub(super) fn geom(&self, x: [usize; 4], w: [usize; 4]) -> Result<ConvGeom> {
        match self {
            Linear::Conv(op) => match ConvGeom::new(x, w, op.stride, op.pad, op.dil, op.groups) {
                Some(g) => Ok(g),
                None => bail!("conv2d: input {x:?} does not fit weight {w:?} with {op:?}"),
            },
            Linear::Transposed(op) => {
                let ([n, cin, h, wd], [wi, cout, kh, kw]) = (x, w);
                let side = |n: usize, k: usize| {
                    ((n - 1) * op.stride + op.dil * (k - 1) + op.out_pad + 1)
                        .checked_sub(2 * op.pad)
                };
                let g = match (side(h, kh), side(wd, kw)) {
                    (Some(oh), Some(ow)) if wi == cin && op.out_pad < op.stride.max(op.dil) => {
                        ConvGeom::new([n, cout, oh, ow], w, op.stride, op.pad, op.dil, 1)
                    }
                    _ => None,
                };
                match g {
                    Some(g) if g.oh == h && g.ow == wd => Ok(g),
                    _ => {
                        bail!("conv_transpose2d: input {x:?} does not fit weight {w:?} with {op:?}")
                    }
                }
            }
        }
    }

    /// The layer's output dims.
    pub(super) fn out_dims(&self, g: &ConvGeom) -> [usize; 4] {
        match self {
            Linear::Conv(_) => [g.batch, g.cout, g.oh, g.ow],
            Linear::Transposed(_) => [g.batch, g.cin, g.h, g.w],
        }
    }

    pub(super) fn forward(&self, g: &ConvGeom, x: &[f32], w: &[f32]) -> Vec<f32> {
        let _t = self.timer("forward", g);
        match self {
            Linear::Conv(_) => conv::forward(g, x, w),
            Linear::Transposed(_) => conv::input_grad(g, x, w),
        }
    }

    fn input_grad(&self, g: &ConvGeom, dy: &[f32], w: &[f32]) -> Vec<f32> {
        let _t = self.timer("input grad", g);
        match self {
            Linear::Conv(_) => conv::input_grad(g, dy, w),
            Linear::Transposed(_) => conv::forward(g, dy, w),
        }
    }

    fn weight_grad(&self, g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
        let _t = self.timer("weight grad", g);
        match self {
            Linear::Conv(_) => conv::weight_grad(g, x, dy),
            Linear::Transposed(_) => conv::weight_grad(g, dy, x),
        }
    }

    /// The profile's timer of one of the layer's kernels, named by kind and layer shape.
    fn timer(&self, part: &str, g: &ConvGeom) -> Option<profile::Scope> {
        profile::scope_with(self.kind(part), || g.describe())
    }

    fn kind(&self, part: &str) -> &'static str {
        match (self, part) {
            (Linear::Conv(_), "forward") => "conv forward",
            (Linear::Conv(_), "input grad") => "conv input grad",
            (Linear::Conv(_), _) => "conv weight grad",
            (Linear::Transposed(_), "forward") => "transposed forward",
            (Linear::Transposed(_), "input grad") => "transposed input grad",
            (Linear::Transposed(_), _) => "transposed weight grad",
        }
    }

    /// The layer on CPU storage: (geometry, output).
    fn apply(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(ConvGeom, Vec<f32>)> {
        let g = self.geom(dims4(l1)?, dims4(l2)?)?;
        let y = self.forward(&g, cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        Ok((g, y))
    }

    /// The input and weight gradients from the gradient `dy` of the layer's output, each only where
    /// `need` asks for it.
    pub(super) fn gradients_of(
        &self,
        g: &ConvGeom,
        x: &[f32],
        w: &[f32],
        dy: &[f32],
        [need_x, need_w]: [bool; 2],
    ) -> (Option<Vec<f32>>, Option<Vec<f32>>) {
        (
            need_x.then(|| self.input_grad(g, dy, w)),
            need_w.then(|| self.weight_grad(g, x, dy)),
        )
    }

    /// [`Linear::gradients_of`] for tensors: each gradient only when its tensor needs one.
    fn gradients(
        &self,
        x: &Tensor,
        w: &Tensor,
        dy: &[f32],
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (xd, wd) = (dims_of(x)?, dims_of(w)?);
        let g = self.geom(xd, wd)?;
        let need = [x.track_op(), w.track_op()];
        let (gx, gw) = with_f32(x, |xv| {
            with_f32(w, |wv| self.gradients_of(&g, xv, wv, dy, need))
        })??;
        Ok((
            gx.map(|v| tensor(v, xd)).transpose()?,
            gw.map(|v| tensor(v, wd)).transpose()?,
        ))
    }
}

impl CustomOp2 for Linear {
    fn name(&self) -> &'static str {
        match self {
            Linear::Conv(_) => "cfra-conv2d",
            Linear::Transposed(_) => "cfra-conv-transpose2d",
        }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (g, y) = self.apply(s1, l1, s2, l2)?;
        Ok((CpuStorage::F32(y), Shape::from(self.out_dims(&g).to_vec())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        with_f32(grad, |dy| self.gradients(x, w, dy))?
    }
}

/// Inference only: the layer followed, in the same pass over its output, by a per-channel scale and
/// shift (a bias, or a batch norm's running statistics) and optionally ReLU. Applied with
/// `apply_op2_no_bwd`.
#[derive(Debug, Clone)]
pub struct InferOp {
    pub linear: Linear,
    pub scale: Option<Vec<f32>>,
    pub shift: Vec<f32>,
    pub relu: bool,
}

impl CustomOp2 for InferOp {
    fn name(&self) -> &'static str {
        "cfra-infer"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.linear.geom(dims4(l1)?, dims4(l2)?)?;
        let dims = self.linear.out_dims(&g);
        let scales = self.scale.as_ref().map_or(dims[1], Vec::len);
        if self.shift.len() != dims[1] || scales != dims[1] {
            bail!(
                "{} shifts and {scales} scales for {} channels",
                self.shift.len(),
                dims[1]
            );
        }
        let epilogue = conv::Epilogue {
            scale: self.scale.as_deref(),
            shift: &self.shift,
            relu: self.relu,
        };
        let (x, w) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?);
        // The kernels apply the epilogue tile by tile.
        let _t = self.linear.timer("forward", &g);
        let y = match self.linear {
            Linear::Conv(_) => conv::forward_with(&g, x, w, Some(epilogue)),
            Linear::Transposed(_) => conv::input_grad_with(&g, x, w, Some(epilogue)),
        };
        Ok((CpuStorage::F32(y), Shape::from(dims.to_vec())))
    }
}

/// What a training batch norm keeps from its forward pass: the layer's output before normalisation
/// and the batch's per-channel statistics (mean, biased variance).
#[derive(Debug)]
pub struct BnBatch {
    pub(super) z: Vec<f32>,
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

/// Training: the layer, batch normalisation with the batch's statistics, optionally ReLU; arguments
/// (x, weight, affine = (2, C): gamma stacked over beta). The statistics are in [`ConvBnTrainOp::batch`]
/// after the forward pass (for the running statistics).
#[derive(Debug, Clone)]
pub struct ConvBnTrainOp {
    pub linear: Linear,
    pub relu: bool,
    pub eps: f64,
    pub batch: ForwardState<BnBatch>,
}

impl ConvBnTrainOp {
    fn scale_shift(&self, batch: &BnBatch, affine: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let c = batch.mean.len();
        (0..c)
            .map(|ch| {
                let invstd = 1.0 / (batch.var[ch] + self.eps).sqrt();
                let scale = affine[ch] as f64 * invstd;
                (
                    scale as f32,
                    (affine[c + ch] as f64 - batch.mean[ch] * scale) as f32,
                )
            })
            .unzip()
    }
}

impl ConvBnTrainOp {
    /// The forward pass on slices: the output and its dims; the batch's statistics and the layer's
    /// output go to [`ConvBnTrainOp::batch`].
    pub(super) fn forward(
        &self,
        x: &[f32],
        xd: [usize; 4],
        w: &[f32],
        wd: [usize; 4],
        affine: &[f32],
    ) -> Result<(Vec<f32>, [usize; 4])> {
        let g = self.linear.geom(xd, wd)?;
        let z = self.linear.forward(&g, x, w);
        let dims = self.linear.out_dims(&g);
        if affine.len() != 2 * dims[1] {
            bail!(
                "batch norm: {} affine values for {} channels",
                affine.len(),
                dims[1]
            );
        }
        let _t = profile::scope("batch norm forward");
        let (mean, var) = channel_stats(&z, dims);
        let batch = BnBatch { z, mean, var };
        let (scale, shift) = self.scale_shift(&batch, affine);
        let relu = self.relu;
        let y = plane_zip_map(&batch.z, &batch.z, dims[2] * dims[3], |p| {
            let (k, b) = (scale[p % dims[1]], shift[p % dims[1]]);
            move |v, _| {
                let t = v * k + b;
                if relu {
                    t.max(0.0)
                } else {
                    t
                }
            }
        });
        self.batch.keep(batch)?;
        Ok((y, dims))
    }

    /// The backward pass on slices from the output gradient `gs`: the gradients of the input, the
    /// weight and the affine values (gamma over beta), each only where `need` asks for it.
    #[allow(clippy::too_many_arguments)] // the forward pass's arguments, the gradient, what is needed
    pub(super) fn backward(
        &self,
        x: &[f32],
        xd: [usize; 4],
        w: &[f32],
        wd: [usize; 4],
        affine: &[f32],
        gs: &[f32],
        [need_x, need_w, need_affine]: [bool; 3],
    ) -> Result<BnGradients> {
        let batch = self.batch.kept()?;
        let g = self.linear.geom(xd, wd)?;
        let [b, c, h, wdt] = self.linear.out_dims(&g);
        if gs.len() != batch.z.len() || affine.len() != 2 * c {
            bail!("batch norm backward: the gradient or the affine values do not fit the layer");
        }
        let plane = h * wdt;
        let count = (b * plane) as f64;
        // (2, C): gamma over beta.
        let gamma = &affine[..c];
        let invstd: Vec<f32> = batch
            .var
            .iter()
            .map(|v| (1.0 / (v + self.eps).sqrt()) as f32)
            .collect();
        let mean: Vec<f32> = batch.mean.iter().map(|&m| m as f32).collect();
        // The ReLU's mask comes from z, with the forward pass's own scale and shift (the same f32
        // arithmetic, so the same decisions), not from the output: one array less to read, twice.
        let (scale, shift) = self.scale_shift(batch, affine);
        let path = Path::detected();
        let _t = profile::scope("batch norm backward");
        let z = &batch.z;
        let plane_of = |n: usize, ch: usize| BnPlane {
            g: &gs[(n * c + ch) * plane..][..plane],
            z: &z[(n * c + ch) * plane..][..plane],
            relu: self.relu.then_some((scale[ch], shift[ch])),
            mean: mean[ch],
            invstd: invstd[ch],
        };
        // Per-channel sums of dy and dy * xhat, planes in order.
        let sums: Vec<(f64, f64)> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let mut total = (0f64, 0f64);
                for n in 0..b {
                    let mut part = (0f64, 0f64);
                    bn_sums(path, &plane_of(n, ch), &mut part);
                    total = (total.0 + part.0, total.1 + part.1);
                }
                total
            })
            .collect();
        let fill = |p: usize, out: &mut [MaybeUninit<f32>]| {
            let ch = p % c;
            let (mg, mgx) = ((sums[ch].0 / count) as f32, (sums[ch].1 / count) as f32);
            bn_input_grad(path, &plane_of(p / c, ch), [gamma[ch], mg, mgx], out);
        };
        // SAFETY: `bn_input_grad` writes every element of its plane.
        let dz = unsafe { filled_chunks(z.len(), plane, fill) };
        drop(_t);
        let affine = need_affine.then(|| {
            (sums.iter().map(|s| s.1 as f32))
                .chain(sums.iter().map(|s| s.0 as f32))
                .collect()
        });
        let (x, w) = self.linear.gradients_of(&g, x, w, &dz, [need_x, need_w]);
        Ok(BnGradients { x, w, affine })
    }
}

/// The gradients of a [`ConvBnTrainOp`]'s input, weight and affine values, those asked for.
pub(super) struct BnGradients {
    pub x: Option<Vec<f32>>,
    pub w: Option<Vec<f32>>,
    pub affine: Option<Vec<f32>>,
}

impl CustomOp3 for ConvBnTrainOp {
    fn name(&self) -> &'static str {
        "cfra-conv-bn-train"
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
        let (x, w, affine) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let (y, dims) = self.forward(x, dims4(l1)?, w, dims4(l2)?, affine)?;
        Ok((CpuStorage::F32(y), Shape::from(dims.to_vec())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        affine: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (xd, wd) = (dims_of(x)?, dims_of(w)?);
        let affine_values = affine.flatten_all()?.to_vec1::<f32>()?;
        let need = [x.track_op(), w.track_op(), affine.track_op()];
        let grads = with_f32(x, |xv| {
            with_f32(w, |wv| {
                with_f32(grad, |gs| {
                    self.backward(xv, xd, wv, wd, &affine_values, gs, need)
                })
            })
        })????;
        let c = affine_values.len() / 2;
        Ok((
            grads.x.map(|v| tensor(v, xd)).transpose()?,
            grads.w.map(|v| tensor(v, wd)).transpose()?,
            (grads.affine)
                .map(|v| Tensor::from_vec(v, (2, c), &Device::Cpu))
                .transpose()?,
        ))
    }
}

/// One plane of a training batch norm's backward pass: the output gradient `g`, the layer's output
/// before normalisation `z`, the ReLU's (scale, shift) if there is one (the gradient passes where
/// `z * scale + shift > 0`), the channel's statistics.
struct BnPlane<'a> {
    g: &'a [f32],
    z: &'a [f32],
    relu: Option<(f32, f32)>,
    mean: f32,
    invstd: f32,
}

simd::per_path!(fn bn_sums(p: &BnPlane, out: &mut (f64, f64)) => bn_sums_with);

/// The plane's sums of the passed gradient and of it times xhat: [`lane_sums`]'s sums in its order.
/// On the FMA paths the 16 lanes are two AVX2 registers and the ReLU's test a mask: written as plain
/// loops, LLVM turned the select into a branch and a load per lane, and the loop ran ten times slower.
#[inline(always)]
fn bn_sums_with<F: Arith>(p: &BnPlane, out: &mut (f64, f64)) {
    let (m, k) = (p.mean, p.invstd);
    let (g, z) = (p.g, &p.z[..p.g.len()]);
    let (cg, cz) = (g.chunks_exact(LANES), z.chunks_exact(LANES));
    let (rg, rz) = (cg.remainder(), cz.remainder());
    let (sa, sb) = if F::FMA {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Arith::FMA` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers.
        unsafe {
            bn_lanes_avx2(cg, cz, p.relu, [m, k])
        }
        #[cfg(not(target_arch = "x86_64"))]
        unreachable!("FMA paths exist on x86_64 only")
    } else {
        let (mut sa, mut sb) = ([0f32; LANES], [0f32; LANES]);
        for (xg, xz) in cg.zip(cz) {
            for l in 0..LANES {
                let d = passed(xg[l], xz[l], p.relu);
                sa[l] += d;
                sb[l] += d * (xz[l] - m) * k;
            }
        }
        (sa, sb)
    };
    let (mut ta, mut tb) = (0f64, 0f64);
    for l in 0..LANES {
        ta += sa[l] as f64;
        tb += sb[l] as f64;
    }
    for (&xg, &xz) in rg.iter().zip(rz) {
        let d = passed(xg, xz, p.relu);
        ta += d as f64;
        tb += (d * (xz - m) * k) as f64;
    }
    *out = (ta, tb);
}

/// The lane sums of [`bn_sums_with`] over whole chunks, in AVX2: the same operations in the same order
/// as its portable loop (multiply and add not fused), so both give the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bn_lanes_avx2(
    cg: std::slice::ChunksExact<f32>,
    cz: std::slice::ChunksExact<f32>,
    relu: Option<(f32, f32)>,
    [m, k]: [f32; 2],
) -> ([f32; LANES], [f32; LANES]) {
    use std::arch::x86_64::*;
    let (ks, bs) = relu.unwrap_or_default();
    let (vks, vbs, vm, vk) = (
        _mm256_set1_ps(ks),
        _mm256_set1_ps(bs),
        _mm256_set1_ps(m),
        _mm256_set1_ps(k),
    );
    let mut sa = [_mm256_setzero_ps(); 2];
    let mut sb = [_mm256_setzero_ps(); 2];
    for (xg, xz) in cg.zip(cz) {
        for h in 0..2 {
            // SAFETY: each chunk holds LANES elements, so both halves are inside it.
            let (g, z) = unsafe {
                (
                    _mm256_loadu_ps(xg.as_ptr().add(8 * h)),
                    _mm256_loadu_ps(xz.as_ptr().add(8 * h)),
                )
            };
            let d = if relu.is_some() {
                let t = _mm256_add_ps(_mm256_mul_ps(z, vks), vbs);
                _mm256_and_ps(g, _mm256_cmp_ps::<_CMP_GT_OQ>(t, _mm256_setzero_ps()))
            } else {
                g
            };
            sa[h] = _mm256_add_ps(sa[h], d);
            let x = _mm256_mul_ps(_mm256_mul_ps(d, _mm256_sub_ps(z, vm)), vk);
            sb[h] = _mm256_add_ps(sb[h], x);
        }
    }
    let (mut a, mut b) = ([0f32; LANES], [0f32; LANES]);
    for h in 0..2 {
        // SAFETY: each half is 8 of the 16 elements.
        unsafe {
            _mm256_storeu_ps(a.as_mut_ptr().add(8 * h), sa[h]);
            _mm256_storeu_ps(b.as_mut_ptr().add(8 * h), sb[h]);
        }
    }
    (a, b)
}

/// The gradient `g` through the ReLU, if there is one: where its input `z * scale + shift` is not
/// positive, nothing passes.
#[inline(always)]
fn passed(g: f32, z: f32, relu: Option<(f32, f32)>) -> f32 {
    match relu {
        Some((k, b)) if z * k + b > 0.0 => g,
        Some(_) => 0.0,
        None => g,
    }
}

simd::per_path!(
    fn bn_input_grad(p: &BnPlane, factors: [f32; 3], out: &mut [MaybeUninit<f32>]) => bn_input_grad_with
);

/// The plane's gradient before normalisation: gamma / std (passed - mean(passed) - xhat mean(passed xhat)).
/// A plain loop: `F` is unused, the path's instructions come from the wrapper `per_path!` compiles it in.
#[allow(clippy::extra_unused_type_parameters)]
#[inline(always)]
fn bn_input_grad_with<F: Arith>(
    p: &BnPlane,
    [gamma, mg, mgx]: [f32; 3],
    out: &mut [MaybeUninit<f32>],
) {
    let (m, k) = (p.mean, p.invstd);
    let kg = gamma * k;
    for ((o, &g), &z) in out.iter_mut().zip(p.g).zip(p.z) {
        o.write(kg * (passed(g, z, p.relu) - mg - (z - m) * k * mgx));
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
                let (a, a2) = lane_sums(plane, |i| (p[i], p[i] * p[i]));
                s += a;
                s2 += a2;
            }
            let mean = s / count;
            (mean, (s2 / count - mean * mean).max(0.0))
        })
        .unzip()
}

/// Lanes of the partial sums in [`lane_sums`].
const LANES: usize = 16;

/// The sums over `i` in `0..n` of the pair `f(i)`, kept in [`LANES`] interleaved f32 partial sums and
/// then added in a fixed order: the loop vectorises (a single running sum chains every addition behind
/// the one before), and the result does not depend on scheduling.
#[inline(always)]
pub(super) fn lane_sums(n: usize, f: impl Fn(usize) -> (f32, f32)) -> (f64, f64) {
    let (mut a, mut b) = ([0f32; LANES], [0f32; LANES]);
    let full = n / LANES * LANES;
    for base in (0..full).step_by(LANES) {
        for l in 0..LANES {
            let (u, v) = f(base + l);
            a[l] += u;
            b[l] += v;
        }
    }
    let (mut sa, mut sb) = (0f64, 0f64);
    for l in 0..LANES {
        sa += a[l] as f64;
        sb += b[l] as f64;
    }
    for i in full..n {
        let (u, v) = f(i);
        sa += u as f64;
        sb += v as f64;
    }
    (sa, sb)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every path the CPU has gives the portable path's sums and gradients, bit for bit, with and
    /// without the ReLU, on a plane that is not a whole number of lanes.
    #[test]
    fn batch_norm_planes_agree_on_every_path() {
        let n = 16 * 37 + 5;
        let mut state = 3u64;
        let mut draw = || -> Vec<f32> {
            (0..n)
                .map(|_| {
                    // A 64-bit LCG's top 24 bits, in [-2, 2).
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 40) as f32 / (1u64 << 24) as f32 * 4.0 - 2.0
                })
                .collect()
        };
        let (g, z) = (draw(), draw());
        for relu in [None, Some((0.7, -0.1))] {
            let plane = BnPlane {
                g: &g,
                z: &z,
                relu,
                mean: 0.2,
                invstd: 1.3,
            };
            let run = |path: Path| {
                let mut sums = (0.0, 0.0);
                bn_sums(path, &plane, &mut sums);
                let mut dz = vec![MaybeUninit::new(0f32); n];
                bn_input_grad(path, &plane, [0.9, 0.01, -0.02], &mut dz);
                let dz: Vec<u32> = dz
                    .iter()
                    .map(|v| unsafe { v.assume_init() }.to_bits())
                    .collect();
                (sums.0.to_bits(), sums.1.to_bits(), dz)
            };
            let portable = run(Path::Portable);
            for path in Path::available() {
                assert!(run(path) == portable, "{path:?} relu={relu:?}");
            }
        }
    }
}
