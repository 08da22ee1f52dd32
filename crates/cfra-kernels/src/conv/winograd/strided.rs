//! Stride-2 convolutions with a 3x3, 4x4, 7x7 or 8x8 kernel, through their input's 2 x 2 phases,
//! and their input gradients (the transposed convolutions) through their output's.
//!
//! Output (y, x) of a stride-2 layer reads padded input (2y + ky, 2x + kx). Split the padded input into
//! its four phases (even or odd rows, even or odd columns) and the layer is a stride-1 R x R
//! correlation over four times the input channels, R = ceil(k / 2): phase (py, px) of input channel ci
//! meets the taps (2i + py, 2j + px), zero past the kernel. That correlation runs in `winograd`'s
//! blocks with F(3x3, 4x4) for the 7x7 and 8x8 kernels (36 products for each 3x3 output tile and
//! channel pair where the taps take 144: a 7x7 layer does 16 multiplications an output for each input
//! channel against im2col's 49; CFRA's coarse-to-fine layers, 16 to 32 channels at 224) and F(5x5, 2x2)
//! for the 3x3 and 4x4 ones (36 where the taps take 100: 5.8 an output and input channel against
//! im2col's 16 for a 4x4 kernel; CFRA's and GR-ConvNet's 4x4 down-sampling layers). Both schemes use
//! F(4x4, 3x3)'s points (0, 1, -1, 2, -2 and infinity), so B^T is the same; G's row for point p is
//! the same scale times (1, p, .., p^(R - 1)), and A^T's rows are the powers 0 to T - 1 of the points
//! (checked numerically, and against candle's convolutions in tests/kernels.rs).
//!
//! The input gradient runs the same way from the other side: input element (Y, X), at padded position
//! (2a + py, 2b + px), gets dy(a - i, b - j) times tap (2i + py, 2j + px). Each of the four input
//! phases is a stride-1 R x R correlation of the output gradient (padded by R - 1) with the phase's
//! taps flipped, so one layer from the output channels to four times the input channels computes all
//! four, and a pass interleaves its planes into the input's (with the epilogue, for a transposed
//! convolution at inference).
//!
//! The weight gradient of the 7x7 and 8x8 layers is the phase layer's, summed in the transformed
//! domain by `grad` over the input's phases, its taps put back into the kernel's; for the 3x3 and
//! 4x4 ones im2col stays faster.

use super::grad::{self, GradJob, GradScratch};
use super::{
    block_with, run, transform_weights, Block, Job, Phased, Points, Product, Tiles, GRAD_CHANNELS,
    MIN_CHANNELS,
};
use crate::conv::{filled, ConvGeom, Epilogue, SharedOut};
use crate::simd::{self, Path};
use rayon::prelude::*;
use std::ops::Range;

/// Inputs a tile side, in both schemes.
const SIDE: usize = 6;
/// F(3x3, 4x4)'s G at the points 0, 1, -1, 2, -2 and infinity (F(4, 3)'s scales).
const G34: [[f32; 4]; SIDE] = [
    [1.0 / 4.0, 0.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0, 1.0 / 3.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0, -1.0 / 3.0],
    [0.0, 0.0, 0.0, 1.0],
];
/// F(5x5, 2x2)'s G at the same points.
const G52: [[f32; 2]; SIDE] = [
    [1.0 / 4.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0],
    [1.0 / 24.0, -1.0 / 12.0],
    [0.0, 1.0],
];

/// One phase scheme, F(T x T, R x R): its G and its block on each path.
struct Way<const T: usize, const R: usize> {
    g: [[f32; R]; SIDE],
    block: Block<T, SIDE>,
}

/// The 7x7 and 8x8 kernels' scheme.
const BY34: Way<3, 4> = Way {
    g: G34,
    block: block34,
};
/// The 3x3 and 4x4 kernels' scheme.
const BY52: Way<5, 2> = Way {
    g: G52,
    block: block52,
};

/// Whether `g` is a layer of this module: stride 2, a square kernel of 3x3, 4x4, 7x7 or 8x8 (2x2 or
/// 4x4 phase kernels), padding smaller than the kernel, no dilation or groups, 16 phase channels (4
/// input channels) or more in, and 16 output channels or more. The input gradient of such a layer is
/// computed here too.
pub fn applies(g: &ConvGeom) -> bool {
    g.stride == 2
        && g.kh == g.kw
        && matches!(g.kh.div_ceil(2), 2 | 4)
        && g.pad < g.kh
        && g.dil == 1
        && g.groups == 1
        && 4 * g.cin >= MIN_CHANNELS
        && g.cout >= MIN_CHANNELS
}

/// The layer `g` of `x` with the weights `w` (both in `conv::forward`'s layout), then `epilogue`.
pub(super) fn forward(
    path: Path,
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    assert!(applies(g) && x.len() == g.input_len() && w.len() == g.weight_len());
    match g.kh.div_ceil(2) {
        4 => forward_by(&BY34, path, g, x, w, epilogue),
        _ => forward_by(&BY52, path, g, x, w, epilogue),
    }
}

/// The input gradient of [`forward`] (the layout of `conv::input_grad`) from the output gradient `dy`,
/// then `epilogue` on the input's channels.
pub(super) fn input_grad(
    path: Path,
    g: &ConvGeom,
    dy: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    assert!(applies(g) && dy.len() == g.output_len() && w.len() == g.weight_len());
    if let Some(ep) = epilogue {
        ep.check(g.cin);
    }
    match g.kh.div_ceil(2) {
        4 => input_grad_by(&BY34, path, g, dy, w, epilogue),
        _ => input_grad_by(&BY52, path, g, dy, w, epilogue),
    }
}

/// Whether [`weight_grad`] computes the weight gradient of `g`: a layer of this module with a 7x7 or
/// 8x8 kernel (F(3x3, 4x4) over the phases) and [`GRAD_CHANNELS`] phase channels in and output
/// channels or more. The 3x3 and 4x4 ones measured twice as slow as im2col in the transformed domain
/// (before the blocks crossed tile rows; not measured since; DESIGN.md).
pub(super) fn weight_grad_applies(g: &ConvGeom) -> bool {
    applies(g) && g.kh.div_ceil(2) == 4 && 4 * g.cin >= GRAD_CHANNELS && g.cout >= GRAD_CHANNELS
}

/// The weight gradient of [`forward`] (the layout of `conv::weight_grad`) from the input `x` and the
/// output gradient `dy`: the phase layer's, by `grad` over the phases of x, its taps then put back
/// (tap (ky, kx) of w is tap (ky / 2, kx / 2) of phase (ky % 2, kx % 2); the phase taps past the
/// kernel are dropped).
pub(super) fn weight_grad(path: Path, g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(weight_grad_applies(g) && x.len() == g.input_len() && dy.len() == g.output_len());
    const R: usize = 4;
    let phased = phase_layer(g, R);
    let tiles = Tiles::with(&phased, phase_input(g, &phased, x));
    let du = grad::transformed(path, &tiles, dy, grad34);
    let dp = grad::untransformed(&du, g.cout, phased.cin, &BY34.g);
    let (k, cin) = (g.kh, g.cin);
    let mut dw = Vec::with_capacity(g.weight_len());
    for co in 0..g.cout {
        for ci in 0..cin {
            for ky in 0..k {
                for kx in 0..k {
                    let c = (2 * (ky % 2) + kx % 2) * cin + ci;
                    dw.push(dp[((co * phased.cin + c) * R + ky / 2) * R + kx / 2]);
                }
            }
        }
    }
    dw
}

/// The phase layer of [`forward`] for R x R phase kernels: from 4 cin channels of oh + R - 1 by
/// ow + R - 1, no padding.
fn phase_layer(g: &ConvGeom, taps: usize) -> ConvGeom {
    ConvGeom {
        cin: 4 * g.cin,
        h: g.oh + taps - 1,
        w: g.ow + taps - 1,
        kh: taps,
        kw: taps,
        stride: 1,
        pad: 0,
        ..*g
    }
}

/// [`forward`] by the scheme `way`.
fn forward_by<const T: usize, const R: usize>(
    way: &Way<T, R>,
    path: Path,
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    let phased = phase_layer(g, R);
    let u = transform_weights(&phase_weights(g, w, R, false), &phased, false, &way.g);
    let tiles = Tiles::with(&phased, phase_input(g, &phased, x));
    run(path, tiles, &u, epilogue, way.block)
}

/// [`input_grad`] by the scheme `way`: the phase layer from the output channels to 4 cin, over dy
/// padded by R - 1; its output (a, b) is padded input position (2a + py, 2b + px), so it runs to the
/// last one inside the input.
fn input_grad_by<const T: usize, const R: usize>(
    way: &Way<T, R>,
    path: Path,
    g: &ConvGeom,
    dy: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    let [ah, aw] = [g.h, g.w].map(|side| (side - 1 + g.pad) / 2 + 1);
    let phased = ConvGeom {
        cin: g.cout,
        cout: 4 * g.cin,
        h: g.oh,
        w: g.ow,
        oh: ah,
        ow: aw,
        kh: R,
        kw: R,
        stride: 1,
        pad: R - 1,
        ..*g
    };
    let u = transform_weights(&phase_weights(g, w, R, true), &phased, false, &way.g);
    let phases = run(path, Tiles::of(&phased, dy), &u, None, way.block);
    interleave(g, &phased, &phases, epilogue)
}

/// The input gradient from the phase layer `p`'s output, then `epilogue`: input (Y, X) of channel ci,
/// at padded position (Y + pad, X + pad) = (2a + py, 2b + px), is `phases`' channel
/// `(2 py + px) cin + ci` at (a, b). Row by row, the two column phases interleaved (a loop the
/// compiler vectorises).
fn interleave(g: &ConvGeom, p: &ConvGeom, phases: &[f32], epilogue: Option<Epilogue>) -> Vec<f32> {
    let (plane, lead) = (p.oh * p.ow, g.pad / 2);
    let fill = |out: SharedOut| {
        (0..g.batch * g.cin).into_par_iter().for_each(|q| {
            let (n, ci) = (q / g.cin, q % g.cin);
            let mut line = vec![0f32; g.w];
            for y in 0..g.h {
                let (a, py) = ((y + g.pad) / 2, (y + g.pad) % 2);
                let row = |px: usize| {
                    let c = (n * 4 + 2 * py + px) * g.cin + ci;
                    &phases[c * plane + a * p.ow..][..p.ow]
                };
                // Column 2m + j is padded column 2m + j + pad: phase (j + pad) % 2, at m + (j + pad) / 2.
                let (even, odd) = match g.pad % 2 {
                    0 => (&row(0)[lead..], &row(1)[lead..]),
                    _ => (&row(1)[lead..], &row(0)[lead + 1..]),
                };
                let mut pairs = line.chunks_exact_mut(2);
                for ((pair, &e), &o) in pairs.by_ref().zip(even).zip(odd) {
                    pair[0] = e;
                    pair[1] = o;
                }
                if let [last] = pairs.into_remainder() {
                    *last = even[g.w / 2];
                }
                if let Some(ep) = epilogue {
                    ep.apply(ci, &mut line);
                }
                // SAFETY: row y of plane q belongs to this task alone.
                unsafe { out.part((q * g.h + y) * g.w, g.w).copy_from(&line) };
            }
        });
    };
    // SAFETY: the tasks write every row of every plane.
    unsafe { filled(g.input_len(), false, fill) }
}

/// `x`'s phases, padded for the phase layer `p`'s tiles: channel `(2 py + px) cin + ci` of `p` is
/// padded input channel ci's rows `2a + py` and columns `2b + px` (zero outside `x`).
fn phase_input<const T: usize>(g: &ConvGeom, p: &ConvGeom, x: &[f32]) -> Phased<T> {
    let [hp, wp] = Tiles::<T, SIDE>::sides(p);
    let phase = wp.div_ceil(T);
    Phased::build(g.batch * p.cin, [hp, wp], |q, a, padded, scratch| {
        let (n, ph, ci) = (q / p.cin, q % p.cin / g.cin, q % g.cin);
        let (py, px) = (ph / 2, ph % 2);
        // Padded row 2a + py is input row 2a + py - pad (rows past the phase layer's are zero).
        let Some(y) = (2 * a + py)
            .checked_sub(g.pad)
            .filter(|&y| y < g.h && a < p.h)
        else {
            return false;
        };
        let line = &x[((n * g.cin + ci) * g.h + y) * g.w..][..g.w];
        // Columns b of the phase row with pad <= 2b + px < pad + w (the others stay zero).
        let lo = g.pad.saturating_sub(px).div_ceil(2).min(p.w);
        let hi = (g.pad + g.w).saturating_sub(px).div_ceil(2).clamp(lo, p.w);
        // The phase row's columns lo..hi, every other input column (a de-interleave the compiler
        // vectorises), then placed in phases; the last one alone when the row ends inside a pair.
        let from = 2 * lo + px - g.pad;
        scratch.clear();
        scratch.extend(
            line[from..]
                .chunks_exact(2)
                .take(hi - lo)
                .map(|pair| pair[0]),
        );
        if scratch.len() < hi - lo {
            scratch.push(line[from + 2 * scratch.len()]);
        }
        Phased::<T>::split(scratch, lo, phase, padded);
        true
    })
}

/// The phase layer's `taps` x `taps` kernels: tap (i, j) of phase (py, px) of channel pair (co, ci) is
/// tap (2i + py, 2j + px) of `w`, zero past the kernel. For the forward pass, `(cout, 4 cin, taps,
/// taps)` with phase channel `(2 py + px) cin + ci`; for the input gradient (`adjoint`), the layer
/// from the output channels, `(4 cin, cout, taps, taps)`, each kernel flipped.
fn phase_weights(g: &ConvGeom, w: &[f32], taps: usize, adjoint: bool) -> Vec<f32> {
    let k = g.kh;
    let tap = |co: usize, ci: usize, (py, px): (usize, usize), (i, j): (usize, usize)| {
        let (ky, kx) = (2 * i + py, 2 * j + px);
        match ky < k && kx < k {
            true => w[((co * g.cin + ci) * k + ky) * k + kx],
            false => 0.0,
        }
    };
    let (outer, inner) = match adjoint {
        false => (g.cout, 4 * g.cin),
        true => (4 * g.cin, g.cout),
    };
    let mut wp = Vec::with_capacity(outer * inner * taps * taps);
    for o in 0..outer {
        for c in 0..inner {
            let (co, phased) = if adjoint { (c, o) } else { (o, c) };
            let (ph, ci) = (phased / g.cin, phased % g.cin);
            for i in 0..taps {
                for j in 0..taps {
                    let (i, j) = match adjoint {
                        false => (i, j),
                        true => (taps - 1 - i, taps - 1 - j),
                    };
                    wp.push(tap(co, ci, (ph / 2, ph % 2), (i, j)));
                }
            }
        }
    }
    wp
}

simd::per_path!(fn block34(job: &Job<3, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) => block_f34);
simd::per_path!(fn block52(job: &Job<5, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) => block_f52);
simd::per_path!(fn grad34(job: &GradJob<3, SIDE>, blocks: Range<usize>, s: &mut GradScratch) => grad_f34);

#[inline(always)]
fn grad_f34<F: Product>(job: &GradJob<3, SIDE>, blocks: Range<usize>, s: &mut GradScratch) {
    grad::blocks_with::<F, Points<3>, 3, SIDE>(job, blocks, s)
}

#[inline(always)]
fn block_f34<F: Product>(job: &Job<3, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) {
    block_with::<F, Points<3>, 3, SIDE>(job, b, v, m)
}

#[inline(always)]
fn block_f52<F: Product>(job: &Job<5, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) {
    block_with::<F, Points<5>, 5, SIDE>(job, b, v, m)
}
