//! Stride-2 convolutions with a 7x7 or 8x8 kernel, through their input's 2 x 2 phases and
//! F(3x3, 4x4).
//!
//! Output (y, x) of a stride-2 layer reads padded input (2y + ky, 2x + kx). Split the padded input into
//! its four phases (even or odd rows, even or odd columns) and the layer is a stride-1 4x4 correlation
//! over four times the input channels: phase (py, px) of input channel ci meets the taps
//! (2i + py, 2j + px), zero past the kernel. That correlation runs in `winograd`'s blocks with
//! F(3x3, 4x4): 36 products for each 3x3 output tile and channel pair where the taps take 144, so a 7x7
//! stride-2 layer does 16 multiplications an output for each input channel against im2col's 49 (CFRA's
//! coarse-to-fine layers, 16 to 32 channels at 224). The scheme's points are F(4x4, 3x3)'s (0, 1, -1, 2,
//! -2 and infinity), so B^T is the same; G's row for point p is the same scale times (1, p, p^2, p^3),
//! and A^T's rows are the powers 0 to 2 of the points (checked numerically, and against candle's
//! convolution in tests/kernels.rs). Forward only: the input gradient of a stride-2 layer stays on
//! `conv`'s phase lowering.

use super::{
    block_with, run, transform_weights, Job, Phased, Product, Scheme, Tiles, MIN_CHANNELS,
};
use crate::model::kernels::conv::{ConvGeom, Epilogue};
use crate::model::kernels::simd::{self, Path};

/// Outputs a tile side.
const TILE: usize = 3;
/// Inputs a tile side (TILE + 3).
const SIDE: usize = 6;
/// Taps a side of the phase kernels.
const TAPS: usize = 4;
/// G for F(3, 4) at the points 0, 1, -1, 2, -2 and infinity (F(4, 3)'s scales).
const G: [[f32; TAPS]; SIDE] = [
    [1.0 / 4.0, 0.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0, 1.0 / 3.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0, -1.0 / 3.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Whether `g` is a layer of this module: stride 2, a square kernel of 7x7 or 8x8 (4x4 phase kernels),
/// padding smaller than the kernel, no dilation or groups, 16 phase channels (4 input channels) or
/// more in, and 16 output channels or more.
pub fn applies(g: &ConvGeom) -> bool {
    g.stride == 2
        && g.kh == g.kw
        && g.kh.div_ceil(2) == TAPS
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
    // The phase layer: 4 cin channels of oh + 3 by ow + 3, a 4x4 kernel, no padding.
    let phased = ConvGeom {
        cin: 4 * g.cin,
        h: g.oh + TAPS - 1,
        w: g.ow + TAPS - 1,
        kh: TAPS,
        kw: TAPS,
        stride: 1,
        pad: 0,
        ..*g
    };
    let wp = phase_weights(g, w);
    let u = transform_weights(&wp, &phased, false, &G);
    let tiles = Tiles::with(&phased, phase_input(g, &phased, x));
    run(path, tiles, &u, epilogue, block34)
}

/// `x`'s phases, padded for the phase layer `p`'s tiles: channel `(2 py + px) cin + ci` of `p` is
/// padded input channel ci's rows `2a + py` and columns `2b + px` (zero outside `x`).
fn phase_input(g: &ConvGeom, p: &ConvGeom, x: &[f32]) -> Phased<TILE> {
    let [hp, wp] = Tiles::<TILE, SIDE>::sides(p);
    let phase = wp.div_ceil(TILE);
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
        Phased::<TILE>::split(scratch, lo, phase, padded);
        true
    })
}

/// The phase layer's 4x4 kernels, `(cout, 4 cin, 4, 4)`: tap (i, j) of phase channel
/// `(2 py + px) cin + ci` is tap (2i + py, 2j + px) of `w`, zero past the kernel.
fn phase_weights(g: &ConvGeom, w: &[f32]) -> Vec<f32> {
    let k = g.kh;
    let mut wp = Vec::with_capacity(g.cout * 4 * g.cin * TAPS * TAPS);
    for co in 0..g.cout {
        for ph in 0..4 {
            let (py, px) = (ph / 2, ph % 2);
            for ci in 0..g.cin {
                let taps = &w[(co * g.cin + ci) * k * k..][..k * k];
                for i in 0..TAPS {
                    for j in 0..TAPS {
                        let (ky, kx) = (2 * i + py, 2 * j + px);
                        wp.push(if ky < k && kx < k {
                            taps[ky * k + kx]
                        } else {
                            0.0
                        });
                    }
                }
            }
        }
    }
    wp
}

/// F(3x3, 4x4).
struct F34;

impl Scheme<TILE, SIDE> for F34 {
    #[inline(always)]
    fn input_rows(z: [f32; SIDE]) -> [f32; SIDE] {
        super::input_rows(z)
    }
    /// A^T z: rows (1, p, p^2) of the points, the last column for infinity's top coefficient.
    #[inline(always)]
    fn output_rows([z0, z1, z2, z3, z4, z5]: [f32; SIDE]) -> [f32; TILE] {
        [
            z0 + z1 + z2 + z3 + z4,
            z1 - z2 + 2.0 * (z3 - z4),
            z1 + z2 + 4.0 * (z3 + z4) + z5,
        ]
    }
}

simd::per_path!(fn block34(job: &Job<TILE, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) => block_f34);

#[inline(always)]
fn block_f34<F: Product>(job: &Job<TILE, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) {
    block_with::<F, F34, TILE, SIDE>(job, b, v, m)
}
