//! Moving a block's values between its two layouts in AVX2 registers: rows of [`LANES`] tiles (one
//! row of each tile's values, lane by lane: what the transforms and products work on) and tile after
//! tile (each tile's T values side by side: how they lie in the layer's rows). The blocks' output
//! rows go out through [`interleave`] and [`store`]; the weight gradient reads the output gradient's
//! rows through [`load`] and [`deinterleave`] and turns its V lanes-last through [`lanes_last`]. Left
//! to the compiler, the output's interleave went through the stack and stalled on its reloads, and
//! the gradient's gathers were scalar loops of a load, a store and a bounds check a value.
//!
//! Every function here is `#[inline(always)]` and uses AVX2 and FMA instructions without being a
//! `#[target_feature]` function, so that it is inlined into the blocks `simd::per_path` compiles for
//! the FMA paths (a `#[target_feature]` function is left to the inliner, which stopped inlining the
//! product kernel once the blocks grew). Each is unsafe to call anywhere else: its caller must run
//! on a CPU with AVX2 and FMA (the `Fused` kernels do).

use super::{SharedOut, LANES};
use std::arch::x86_64::*;
use std::ops::Range;

/// Rows `r[0..8]` of 8 lanes as their columns: `out[i][j] = r[j][i]`.
#[inline(always)]
unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    unsafe {
        // t[2i], t[2i + 1]: rows 2i and 2i + 1 of columns (0, 1, 4, 5) and (2, 3, 6, 7), interleaved.
        let mut t = [_mm256_setzero_ps(); 8];
        for i in 0..4 {
            t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        // s[4q + p]: rows 4q to 4q + 3 of columns p and p + 4.
        let mut s = t;
        for q in 0..2 {
            let [a, b, c, d] = [t[4 * q], t[4 * q + 1], t[4 * q + 2], t[4 * q + 3]];
            s[4 * q] = _mm256_shuffle_ps::<0x44>(a, c);
            s[4 * q + 1] = _mm256_shuffle_ps::<0xEE>(a, c);
            s[4 * q + 2] = _mm256_shuffle_ps::<0x44>(b, d);
            s[4 * q + 3] = _mm256_shuffle_ps::<0xEE>(b, d);
        }
        let mut out = s;
        for p in 0..4 {
            out[p] = _mm256_permute2f128_ps::<0x20>(s[p], s[4 + p]);
            out[p + 4] = _mm256_permute2f128_ps::<0x31>(s[p], s[4 + p]);
        }
        out
    }
}

/// The T <= 8 rows of a block's tiles, with the epilogue `max(v k + shift, 0)` (no max without
/// `relu`), as one register a tile holding its T values first.
///
/// # Safety
/// See the module's documentation.
#[inline(always)]
pub(super) unsafe fn interleave<const T: usize>(
    rows: &[[f32; LANES]; T],
    k: f32,
    shift: f32,
    relu: bool,
) -> [__m256; LANES] {
    unsafe {
        let (k, shift, zero) = (
            _mm256_set1_ps(k),
            _mm256_set1_ps(shift),
            _mm256_setzero_ps(),
        );
        let mut tiles = [zero; LANES];
        // No closures here: they would be compiled without the path's instructions.
        for half in 0..LANES / 8 {
            let mut r = [zero; 8];
            for (j, r) in r.iter_mut().enumerate().take(T) {
                let v = _mm256_loadu_ps(rows[j][8 * half..].as_ptr());
                let v = _mm256_fmadd_ps(v, k, shift);
                *r = if relu { _mm256_max_ps(v, zero) } else { v };
            }
            tiles[8 * half..][..8].copy_from_slice(&transpose8(r));
        }
        tiles
    }
}

/// Writes `tiles` (T values each, from [`interleave`]) one after another into `out`: a whole register
/// where its 8 values stay inside `out` (the tiles after it overwrite the ones past its T), the values
/// that fit one by one elsewhere.
///
/// # Safety
/// See the module's documentation; and `out` must be the caller's alone.
#[inline(always)]
pub(super) unsafe fn store<const T: usize>(tiles: &[__m256], out: SharedOut) {
    let width = out.len;
    for (n, tile) in tiles.iter().enumerate() {
        let at = n * T;
        if at >= width {
            break;
        }
        // SAFETY: the stores stay inside `out` (checked against `width`).
        unsafe {
            if at + 8 <= width {
                _mm256_storeu_ps(out.ptr.add(at), *tile);
            } else {
                let values: [f32; 8] = std::mem::transmute(*tile);
                // A loop of fixed length: `copy_nonoverlapping` of a variable one was a call to
                // `memcpy`.
                for (c, &v) in values.iter().enumerate().take(T) {
                    if at + c < width {
                        *out.ptr.add(at + c) = v;
                    }
                }
            }
        }
    }
}

/// The inverse of [`store`]: tile `n` of `tiles` gets the T values of `row` from `n * T` (zero past
/// the row's end), in its first T lanes (the others are not cleared).
///
/// # Safety
/// See the module's documentation.
#[inline(always)]
pub(super) unsafe fn load<const T: usize>(row: &[f32], tiles: &mut [__m256]) {
    for (n, tile) in tiles.iter_mut().enumerate() {
        let at = n * T;
        if at >= row.len() {
            break;
        }
        // SAFETY: the loads stay inside `row` (checked against its length).
        unsafe {
            if at + 8 <= row.len() {
                *tile = _mm256_loadu_ps(row.as_ptr().add(at));
            } else {
                let mut values = [0f32; 8];
                for (c, v) in values.iter_mut().enumerate().take(T) {
                    if at + c < row.len() {
                        *v = row[at + c];
                    }
                }
                *tile = std::mem::transmute::<[f32; 8], __m256>(values);
            }
        }
    }
}

/// The inverse of [`interleave`] without an epilogue: row j of the result is value j of every tile.
///
/// # Safety
/// See the module's documentation.
#[inline(always)]
pub(super) unsafe fn deinterleave<const T: usize>(tiles: &[__m256; LANES]) -> [[f32; LANES]; T] {
    let mut rows = [[0f32; LANES]; T];
    for half in 0..LANES / 8 {
        // SAFETY: the caller's CPU has AVX2; each row has 8 values from 8 * half.
        unsafe {
            let r = transpose8(tiles[8 * half..][..8].try_into().expect("8 tiles"));
            for (j, row) in rows.iter_mut().enumerate() {
                _mm256_storeu_ps(row[8 * half..].as_mut_ptr(), r[j]);
            }
        }
    }
    rows
}

/// `to[l * stride + c] = from[c * LANES + l]` for the `from.len() / LANES` rows of `from` and each
/// lane l: 8 rows at a time through the registers, the rows past a multiple of 8 one value at a time.
///
/// # Safety
/// See the module's documentation.
#[inline(always)]
pub(super) unsafe fn lanes_last(from: &[f32], to: &mut [f32], stride: usize) {
    let rows = from.len() / LANES;
    assert!(rows <= stride && to.len() >= (LANES - 1) * stride + rows);
    let whole: Range<usize> = 0..rows / 8 * 8;
    for c0 in whole.clone().step_by(8) {
        for half in 0..LANES / 8 {
            // SAFETY: rows c0..c0 + 8 are in `from`, and lanes' runs of 8 in `to` (checked above).
            unsafe {
                let mut r = [_mm256_setzero_ps(); 8];
                for (j, r) in r.iter_mut().enumerate() {
                    *r = _mm256_loadu_ps(from.as_ptr().add((c0 + j) * LANES + 8 * half));
                }
                for (i, col) in transpose8(r).into_iter().enumerate() {
                    _mm256_storeu_ps(to.as_mut_ptr().add((8 * half + i) * stride + c0), col);
                }
            }
        }
    }
    for c in whole.end..rows {
        for l in 0..LANES {
            to[l * stride + c] = from[c * LANES + l];
        }
    }
}
