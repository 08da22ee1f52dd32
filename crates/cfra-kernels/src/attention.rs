//! External attention (Guo et al. 2021) with its double normalisation as one candle op: `y = M_v
//! norm(M_k x)` per image, x and y of shape (B, C, H, W), the memories M_k (S, C) and M_v (C, S) as
//! candle-nn's linear weights.
//!
//! Built from candle's ops the block was a flatten, a transpose made contiguous, two linear layers
//! (reshapes around a matrix product), the normalisation and a transpose back: eleven full-size
//! tensors whose gradients candle zeroes and adds, and a copy each way for each transpose. Here each
//! image is three GEMMs forward and five backward on its planes where they are (the transposes are
//! the GEMM's strides), with the logits and the normalised values kept from the forward pass. Images
//! are the unit of parallel work (each GEMM on all threads at batch 1), and the memories' gradients
//! sum the images in order, so results do not depend on scheduling.

use super::conv::{matmul_of, Operand};
use super::fused::{attention_norm_image, attention_norm_image_backward};
use super::ops::{cpu_slice, with_f32};
use super::profile;
use crate::state::ForwardState;
use candle_core::{bail, CpuStorage, CustomOp3, Device, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// What the forward pass keeps: each image's logits and normalised values, (N, S) row-major.
#[derive(Debug)]
struct Kept {
    logits: Vec<f32>,
    attention: Vec<f32>,
}

/// Arguments (x, M_k, M_v); see the module doc.
#[derive(Debug, Clone)]
pub struct ExternalAttention {
    kept: ForwardState<Kept>,
}

impl Default for ExternalAttention {
    fn default() -> Self {
        ExternalAttention {
            kept: ForwardState::new("external attention"),
        }
    }
}

/// The sizes: batch, channels, positions, slots.
fn sizes(x: &[usize], mk: &[usize], mv: &[usize]) -> Result<[usize; 4]> {
    let &[b, c, h, w] = x else {
        bail!("external attention: input of shape {x:?}, not (B, C, H, W)");
    };
    match (mk, mv) {
        (&[s, ck], &[cv, sv]) if ck == c && cv == c && sv == s => Ok([b, c, h * w, s]),
        _ => bail!("external attention: memories {mk:?} and {mv:?} do not fit {c} channels"),
    }
}

/// The threads each image's GEMMs take: all of them when the images are fewer than the threads.
fn gemm_threads(images: usize) -> usize {
    let threads = rayon::current_num_threads();
    if images < threads {
        threads
    } else {
        1
    }
}

impl CustomOp3 for ExternalAttention {
    fn name(&self) -> &'static str {
        "cfra-external-attention"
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
        let _t = profile::scope("external attention forward");
        let [b, c, n, s] = sizes(l1.dims(), l2.dims(), l3.dims())?;
        let (x, mk, mv) = (cpu_slice(s1, l1)?, cpu_slice(s2, l2)?, cpu_slice(s3, l3)?);
        let threads = gemm_threads(b);
        let (mut logits, mut attention, mut y) = (
            vec![0f32; b * n * s],
            vec![0f32; b * n * s],
            vec![0f32; b * c * n],
        );
        (logits.par_chunks_mut(n * s))
            .zip(attention.par_chunks_mut(n * s))
            .zip(y.par_chunks_mut(c * n))
            .zip(x.par_chunks(c * n))
            .for_each(|(((l, a), y), x)| {
                // L (N x S) = X^T M_k^T, A = norm(L), Y (C x N) = M_v A^T.
                use Operand::{Rows, Transposed as T};
                matmul_of(l, [n, s, c], T(x), T(mk), false, threads);
                attention_norm_image(l, s, a);
                matmul_of(y, [c, n, s], Rows(mv), T(a), false, threads);
            });
        self.kept.keep(Kept { logits, attention })?;
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        mk: &Tensor,
        mv: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _t = profile::scope("external attention backward");
        let kept = self.kept.kept()?;
        let [b, c, n, s] = sizes(x.dims(), mk.dims(), mv.dims())?;
        let threads = gemm_threads(b);
        // Per image: dX (C x N) in place, dM_k (S x C) and dM_v (C x S) returned.
        let mut dx = vec![0f32; b * c * n];
        let parts = with_f32(x, |x| {
            with_f32(mk, |mk| {
                with_f32(mv, |mv| {
                    with_f32(grad, |g| {
                        (dx.par_chunks_mut(c * n))
                            .zip(x.par_chunks(c * n).zip(g.par_chunks(c * n)))
                            .zip(kept.logits.par_chunks(n * s))
                            .zip(kept.attention.par_chunks(n * s))
                            .map(|(((dx, (x, g)), l), a)| {
                                // dM_v = G A, dA (N x S) = G^T M_v, dL = norm'(dA),
                                // dM_k = dL^T X^T, dX = M_k^T dL^T.
                                use Operand::{Rows, Transposed as T};
                                let mut dmv = vec![0f32; c * s];
                                matmul_of(&mut dmv, [c, s, n], Rows(g), Rows(a), false, threads);
                                let mut da = vec![0f32; n * s];
                                matmul_of(&mut da, [n, s, c], T(g), Rows(mv), false, threads);
                                let mut dl = vec![0f32; n * s];
                                attention_norm_image_backward(l, a, &da, s, &mut dl);
                                let mut dmk = vec![0f32; s * c];
                                matmul_of(&mut dmk, [s, c, n], T(&dl), T(x), false, threads);
                                matmul_of(dx, [c, n, s], T(mk), T(&dl), false, threads);
                                (dmk, dmv)
                            })
                            .collect::<Vec<_>>()
                    })
                })
            })
        })????;
        let (mut dmk, mut dmv) = (vec![0f32; s * c], vec![0f32; c * s]);
        for (pk, pv) in parts {
            for (t, v) in dmk.iter_mut().zip(&pk) {
                *t += v;
            }
            for (t, v) in dmv.iter_mut().zip(&pv) {
                *t += v;
            }
        }
        let dev = &Device::Cpu;
        Ok((
            x.track_op()
                .then(|| Tensor::from_vec(dx, x.shape().clone(), dev))
                .transpose()?,
            mk.track_op()
                .then(|| Tensor::from_vec(dmk, (s, c), dev))
                .transpose()?,
            mv.track_op()
                .then(|| Tensor::from_vec(dmv, (c, s), dev))
                .transpose()?,
        ))
    }
}
