//! 3x3 stride-1 convolutions by Winograd's minimal filtering, F(4x4, 3x3) (Lavin and Gray, "Fast
//! Algorithms for Convolutional Neural Networks", CVPR 2016; the transform matrices are theirs): each
//! 4x4 block of outputs comes from a 6x6 block of input through 36 element-wise products instead of the
//! 144 multiplications of each output channel's 3x3 taps, a quarter of the arithmetic.
//!
//! The input is copied once with its zero padding (and enough more to make the output a whole number of
//! tiles), so gathering a tile needs no bounds checks. Tiles go in blocks of up to [`LANES`] along one
//! tile row (blocks in parallel), so that a block's patch rows are read, and its output rows written, at
//! a fixed stride: each block's tiles are transformed channel by channel, lanes across tiles (`V`,
//! 36 x cin x 16), multiplied by the transformed weights (`U`, 36 x cin x cout) in 36 small products (a
//! register-blocked kernel of [`ROWS`] output channels by the 16 tiles: AVX2 intrinsics on the FMA
//! paths, a plain loop on the portable one), and transformed back, with the epilogue, into the output.
//! Every output element comes from one block, in a fixed order: the results do not depend on the
//! threads. The input gradient of such a layer is the same computation with the weights flipped and
//! their channels swapped. The weight gradient stays on im2col: done this way it ran slower
//! (docs/performance.md).
//!
//! Each block runs compiled for the CPU's vector path ([`simd`]). The transforms round differently from
//! a direct sum: tests/kernels.rs bounds the difference from candle's convolution at 1e-5 of the
//! outputs' scale, on every path.

use super::{filled, with_scratch, ConvGeom, Epilogue, SharedOut};
use crate::model::kernels::simd::{self, Fused, Path, Separate};
use rayon::prelude::*;

/// Outputs a tile side.
const TILE: usize = 4;
/// Inputs a tile side (TILE + 2).
const SIDE: usize = 6;
/// Products a tile: SIDE x SIDE.
const POINTS: usize = SIDE * SIDE;
/// Tiles a block: the product kernel's columns (two 8-wide or one 16-wide register).
const LANES: usize = 16;
/// Output channels in the product kernel's registers at once.
const ROWS: usize = 6;
/// Inputs a block reads from a padded row: its tiles' patch rows, 4 apart and 6 wide.
const SEGMENT: usize = TILE * LANES + 2;
/// Lavin and Gray's G for F(4, 3).
const G: [[f32; 3]; SIDE] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];
/// Fewest input and output channels for which the transforms pay (fewer: im2col).
const MIN_CHANNELS: usize = 16;

/// Whether `g` is a layer this module computes: 3x3, stride 1, padding 1, no dilation or groups.
pub fn applies(g: &ConvGeom) -> bool {
    g.kh == 3
        && g.kw == 3
        && g.stride == 1
        && g.pad == 1
        && g.dil == 1
        && g.groups == 1
        && g.oh == g.h
        && g.ow == g.w
        && g.cin >= MIN_CHANNELS
        && g.cout >= MIN_CHANNELS
}

/// The convolution of `x` with `w` (the layout of `conv::forward`), then `epilogue`, on `path`.
pub fn forward(
    path: Path,
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    assert!(applies(g) && x.len() == g.input_len() && w.len() == g.weight_len());
    let u = transform_weights(w, g.cout, g.cin, false);
    run(path, g, x, &u, epilogue)
}

/// The input gradient of [`forward`] (the layout of `conv::input_grad`), then `epilogue` on the input's
/// channels: the same layer with the weights flipped and the channel roles swapped.
pub fn input_grad(
    path: Path,
    g: &ConvGeom,
    dy: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    assert!(applies(g) && dy.len() == g.output_len() && w.len() == g.weight_len());
    let adjoint = ConvGeom {
        cin: g.cout,
        cout: g.cin,
        ..*g
    };
    let u = transform_weights(w, g.cout, g.cin, true);
    run(path, &adjoint, dy, &u, epilogue)
}

/// `G w G^T` of every (output, input) channel pair of `w` (cout, cin, 3, 3), as `U[point][ci][co]` of
/// the layer computed; `adjoint`: of the flipped taps, for the layer from the cout channels to the cin.
/// The computed layer's input channels in parallel (a batch-1 pass spent 4% of its time here on one
/// thread), each into a block that stays in the cache, then placed.
fn transform_weights(w: &[f32], cout: usize, cin: usize, adjoint: bool) -> Vec<f32> {
    // The layer computed maps `froms` channels to `tos`.
    let (tos, froms) = if adjoint { (cin, cout) } else { (cout, cin) };
    let blocks: Vec<Vec<f32>> = (0..froms)
        .into_par_iter()
        .map(|from| {
            let mut block = vec![0f32; POINTS * tos];
            for to in 0..tos {
                let (co, ci) = if adjoint { (from, to) } else { (to, from) };
                let taps = &w[(co * cin + ci) * 9..][..9];
                let tap = |i: usize, j: usize| {
                    if adjoint {
                        taps[(2 - i) * 3 + (2 - j)]
                    } else {
                        taps[i * 3 + j]
                    }
                };
                for a in 0..SIDE {
                    let [g0, g1, g2] = G[a];
                    let row: [f32; 3] =
                        std::array::from_fn(|j| g0 * tap(0, j) + g1 * tap(1, j) + g2 * tap(2, j));
                    for (b, [h0, h1, h2]) in G.iter().enumerate() {
                        block[(a * SIDE + b) * tos + to] = row[0] * h0 + row[1] * h1 + row[2] * h2;
                    }
                }
            }
            block
        })
        .collect();
    let mut u = vec![0f32; POINTS * tos * froms];
    u.par_chunks_mut(tos * froms)
        .enumerate()
        .for_each(|(p, up)| {
            for (from, block) in blocks.iter().enumerate() {
                up[from * tos..][..tos].copy_from_slice(&block[p * tos..][..tos]);
            }
        });
    u
}

/// A layer's input, padded, and its tiles in blocks: runs of up to [`LANES`] tiles along one tile row.
struct Tiles<'a> {
    g: &'a ConvGeom,
    /// The padded input, (batch, cin, hp, wp), and [`SEGMENT`] more.
    padded: Vec<f32>,
    hp: usize,
    wp: usize,
    tiles_y: usize,
    tiles_x: usize,
}

impl<'a> Tiles<'a> {
    /// `x` copied with its zero padding, and enough more to make the output a whole number of tiles.
    fn of(g: &'a ConvGeom, x: &[f32]) -> Self {
        let (tiles_y, tiles_x) = (g.oh.div_ceil(TILE), g.ow.div_ceil(TILE));
        let (hp, wp) = (tiles_y * TILE + 2, tiles_x * TILE + 2);
        // SEGMENT more at the end: a block's segment of the last row may run past the plane's end.
        let mut padded = vec![0f32; g.batch * g.cin * hp * wp + SEGMENT];
        padded
            .par_chunks_mut(hp * wp)
            .zip(x.par_chunks(g.h * g.w))
            .for_each(|(dst, src)| {
                for (y, line) in src.chunks(g.w).enumerate() {
                    dst[(y + 1) * wp + 1..][..g.w].copy_from_slice(line);
                }
            });
        Tiles {
            g,
            padded,
            hp,
            wp,
            tiles_y,
            tiles_x,
        }
    }

    fn blocks(&self) -> usize {
        self.g.batch * self.tiles_y * self.tiles_x.div_ceil(LANES)
    }

    /// Block `b`'s image, tile row, first tile column and number of tiles.
    fn block(&self, b: usize) -> (usize, usize, usize, usize) {
        let runs = self.tiles_x.div_ceil(LANES);
        let (n, ty, tx0) = (
            b / (self.tiles_y * runs),
            b / runs % self.tiles_y,
            b % runs * LANES,
        );
        (n, ty, tx0, LANES.min(self.tiles_x - tx0))
    }

    /// Input transform of block `b`: `V[point][ci][tile] = (B^T d B)` of each tile; lanes past the
    /// block's tiles are zero.
    #[inline(always)]
    fn inputs(&self, b: usize, v: &mut [f32]) {
        let (n, ty, tx0, count) = self.block(b);
        let (plane, cin) = (self.hp * self.wp, self.g.cin);
        let mut d = [[[0f32; LANES]; SIDE]; SIDE];
        let mut half = [[[0f32; LANES]; SIDE]; SIDE];
        for ci in 0..cin {
            let at = (n * cin + ci) * plane + ty * TILE * self.wp + tx0 * TILE;
            for (r, row) in d.iter_mut().enumerate() {
                // Tile t's patch row r is segment[4t..4t + 6]: one read at a fixed stride.
                let segment: &[f32; SEGMENT] = self.padded[at + r * self.wp..][..SEGMENT]
                    .try_into()
                    .expect("a segment");
                for (c, cell) in row.iter_mut().enumerate() {
                    for (t, v) in cell.iter_mut().enumerate() {
                        *v = segment[TILE * t + c];
                    }
                }
            }
            // Tiles past `count` read whatever follows the run.
            if count < LANES {
                for cell in d.iter_mut().flatten() {
                    cell[count..].fill(0.0);
                }
            }
            // B^T d: down each column.
            for c in 0..SIDE {
                for l in 0..LANES {
                    let o = input_rows([0, 1, 2, 3, 4, 5].map(|r| d[r][c][l]));
                    for (a, v) in o.into_iter().enumerate() {
                        half[a][c][l] = v;
                    }
                }
            }
            // (B^T d) B: along each row, into V.
            for (a, row) in half.iter().enumerate() {
                let mut out = [[0f32; LANES]; SIDE];
                for l in 0..LANES {
                    let o = input_rows([0, 1, 2, 3, 4, 5].map(|c| row[c][l]));
                    for (bb, v) in o.into_iter().enumerate() {
                        out[bb][l] = v;
                    }
                }
                for (bb, lanes) in out.iter().enumerate() {
                    v[((a * SIDE + bb) * cin + ci) * LANES..][..LANES].copy_from_slice(lanes);
                }
            }
        }
    }
}

/// What every block of one forward call reads and writes.
struct Job<'a> {
    tiles: &'a Tiles<'a>,
    /// U[point][ci][co].
    u: &'a [f32],
    out: SharedOut,
    epilogue: Option<Epilogue<'a>>,
}

fn run(path: Path, g: &ConvGeom, x: &[f32], u: &[f32], epilogue: Option<Epilogue>) -> Vec<f32> {
    if let Some(ep) = epilogue {
        assert!(ep.shift.len() == g.cout && ep.scale.is_none_or(|s| s.len() == g.cout));
    }
    let tiles = Tiles::of(g, x);
    let fill = |out: SharedOut| {
        let job = Job {
            tiles: &tiles,
            u,
            out,
            epilogue,
        };
        (0..tiles.blocks()).into_par_iter().for_each(|b| {
            with_scratch(POINTS * g.cin * LANES, POINTS * g.cout * LANES, |v, m| {
                block(path, &job, b, v, m)
            })
        });
    };
    // SAFETY: the tiles cover every output position, and `block` writes each one of its tiles.
    unsafe { filled(g.output_len(), false, fill) }
}

simd::per_path!(fn block(job: &Job, b: usize, v: &mut [f32], m: &mut [f32]) => block_with);

/// One block of tiles: transform its inputs into `v`, multiply into `m`, transform back into the output.
// The transforms index several arrays by the same point coordinates.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn block_with<F: Product>(job: &Job, b: usize, v: &mut [f32], m: &mut [f32]) {
    let g = job.tiles.g;
    let (n, ty, tx0, count) = job.tiles.block(b);
    let (cin, cout) = (g.cin, g.cout);
    job.tiles.inputs(b, v);
    // The 36 products, M[point][co][tile] = sum over ci of U[point][ci][co] V[point][ci][tile].
    for p in 0..POINTS {
        let up = &job.u[p * cin * cout..][..cin * cout];
        let vp = &v[p * cin * LANES..][..cin * LANES];
        let mp = &mut m[p * cout * LANES..][..cout * LANES];
        let mut co = 0;
        while co < cout {
            let out = &mut mp[co * LANES..];
            match cout - co {
                r if r >= ROWS => F::product::<ROWS>(up, co, cout, vp, out),
                5 => F::product::<5>(up, co, cout, vp, out),
                4 => F::product::<4>(up, co, cout, vp, out),
                3 => F::product::<3>(up, co, cout, vp, out),
                2 => F::product::<2>(up, co, cout, vp, out),
                _ => F::product::<1>(up, co, cout, vp, out),
            }
            co += ROWS;
        }
    }
    // Output transform, A^T M A, with the epilogue, into the output planes.
    let (oh, ow) = (g.oh, g.ow);
    let mut half = [[[0f32; LANES]; SIDE]; TILE];
    for co in 0..cout {
        let point = |p: usize| &m[(p * cout + co) * LANES..][..LANES];
        // A^T M: down each column.
        for bb in 0..SIDE {
            let col: [&[f32]; SIDE] = [0, 1, 2, 3, 4, 5].map(|a| point(a * SIDE + bb));
            for l in 0..LANES {
                let o = output_rows(col.map(|z| z[l]));
                for (i, v) in o.into_iter().enumerate() {
                    half[i][bb][l] = v;
                }
            }
        }
        let (k, shift, relu) = match job.epilogue {
            Some(ep) => (ep.scale.map_or(1.0, |s| s[co]), ep.shift[co], ep.relu),
            None => (1.0, 0.0, false),
        };
        for (i, row) in half.iter().enumerate() {
            let oy = ty * TILE + i;
            if oy >= oh {
                continue;
            }
            // (A^T M) A: along the row.
            let mut y = [[0f32; LANES]; TILE];
            for l in 0..LANES {
                let o = output_rows([0, 1, 2, 3, 4, 5].map(|bb| row[bb][l]));
                for (j, v) in o.into_iter().enumerate() {
                    let t = v * k + shift;
                    y[j][l] = if relu { t.max(0.0) } else { t };
                }
            }
            let at = ((n * cout + co) * oh + oy) * ow + tx0 * TILE;
            let width = (ow - tx0 * TILE).min(TILE * count);
            // The run of the output row, interleaved at a fixed stride, then written.
            let mut line = [0f32; TILE * LANES];
            for (j, lanes) in y.iter().enumerate() {
                for (t, &v) in lanes.iter().enumerate() {
                    line[TILE * t + j] = v;
                }
            }
            // SAFETY: these positions of row oy of channel co of image n belong to this block alone,
            // and are inside the output (`copy_from` checks).
            unsafe { job.out.part(at, width).copy_from(&line[..width]) };
        }
    }
}

/// B^T z (Lavin and Gray's B^T for F(4, 3)).
#[inline(always)]
fn input_rows([z0, z1, z2, z3, z4, z5]: [f32; SIDE]) -> [f32; SIDE] {
    [
        4.0 * z0 - 5.0 * z2 + z4,
        -4.0 * (z1 + z2) + z3 + z4,
        4.0 * (z1 - z2) - z3 + z4,
        2.0 * (z3 - z1) - z2 + z4,
        2.0 * (z1 - z3) - z2 + z4,
        4.0 * z1 - 5.0 * z3 + z5,
    ]
}

/// A^T z (Lavin and Gray's A^T for F(4, 3)).
#[inline(always)]
fn output_rows([z0, z1, z2, z3, z4, z5]: [f32; SIDE]) -> [f32; TILE] {
    [
        z0 + z1 + z2 + z3 + z4,
        z1 - z2 + 2.0 * (z3 - z4),
        z1 + z2 + 4.0 * (z3 + z4),
        z1 - z2 + 8.0 * (z3 - z4) + z5,
    ]
}

/// The product kernel of a path: `out[r][tile] = sum over ci of u[ci][co + r] v[ci][tile]` for R output
/// channels from `co` (u: cin x cout, v: cin x LANES, out: R x LANES), the accumulators in registers.
trait Product {
    fn product<const R: usize>(u: &[f32], co: usize, cout: usize, v: &[f32], out: &mut [f32]);
}

impl Product for Separate {
    #[inline(always)]
    fn product<const R: usize>(u: &[f32], co: usize, cout: usize, v: &[f32], out: &mut [f32]) {
        let mut acc = [[0f32; LANES]; R];
        for (ci, vr) in v.chunks_exact(LANES).enumerate() {
            let ur: &[f32; R] = u[ci * cout + co..][..R].try_into().expect("R weights");
            for r in 0..R {
                for l in 0..LANES {
                    acc[r][l] += ur[r] * vr[l];
                }
            }
        }
        for (r, lanes) in acc.iter().enumerate() {
            out[r * LANES..][..LANES].copy_from_slice(lanes);
        }
    }
}

impl Product for Fused {
    #[inline(always)]
    fn product<const R: usize>(u: &[f32], co: usize, cout: usize, v: &[f32], out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Fused` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers, on a
        // CPU that has AVX2 and FMA.
        unsafe {
            product_fma::<R>(u, co, cout, v, out)
        }
        #[cfg(not(target_arch = "x86_64"))]
        Separate::product::<R>(u, co, cout, v, out)
    }
}

/// [`Product`] in AVX2 and FMA: two 8-wide accumulators a row, one broadcast weight each.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn product_fma<const R: usize>(
    u: &[f32],
    co: usize,
    cout: usize,
    v: &[f32],
    out: &mut [f32],
) {
    use std::arch::x86_64::*;
    let cin = v.len() / LANES;
    assert!(cin > 0 && u.len() >= (cin - 1) * cout + co + R && out.len() >= R * LANES);
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    // SAFETY: every index is in bounds (checked above).
    unsafe {
        let (up, vp) = (u.as_ptr().add(co), v.as_ptr());
        for ci in 0..cin {
            let v0 = _mm256_loadu_ps(vp.add(ci * LANES));
            let v1 = _mm256_loadu_ps(vp.add(ci * LANES + 8));
            for (r, a) in acc.iter_mut().enumerate() {
                let s = _mm256_broadcast_ss(&*up.add(ci * cout + r));
                a[0] = _mm256_fmadd_ps(s, v0, a[0]);
                a[1] = _mm256_fmadd_ps(s, v1, a[1]);
            }
        }
        let op = out.as_mut_ptr();
        for (r, a) in acc.iter().enumerate() {
            _mm256_storeu_ps(op.add(r * LANES), a[0]);
            _mm256_storeu_ps(op.add(r * LANES + 8), a[1]);
        }
    }
}
