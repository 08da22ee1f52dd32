//! The weight gradients of `winograd`'s layers in the transformed domain. The forward pass is, tile by
//! tile, `Y = A^T [U . V] A` with `U = G w G^T` and `V = B^T d B`; so the gradient of U at each of the
//! S x S points is the sum over tiles of `(A dY A^T) . V`, channel pair by channel pair, and the
//! weights' gradient is `G^T dU G`. For F(4x4, 3x3) that is 36 products a 4x4 tile and channel pair
//! where im2col takes 144 multiplications. The code takes any scheme of the blocks; only F(4x4, 3x3)'s
//! layers of 32 channels and more use it, where it measured faster than im2col.
//!
//! The blocks are the forward pass's ([`LANES`] tiles in row-major order, their input transform the
//! same code): each block's V is turned lanes-last (`V[point][tile][ci]`), the output gradient's
//! tiles transformed into the product kernel's panels (`M[point][panel][tile][co % ROWS]`), and the
//! product kernel sums the block's tiles into `dU[point][co][ci]`. On the FMA paths the three
//! changes of layout (dY's rows into the tiles' rows, V lanes-last, each point's panel of
//! channels tile by tile) are transposes in AVX2 registers (`avx2`): as scalar loops they were about
//! half of the blocks' time (perf, a 64-channel layer). The blocks are cut into a fixed number of
//! runs whatever the pool's size (im2col's weight gradient's shares), each run summed in order and
//! the runs in order, so the gradient does not depend on the number of threads. Lanes past a block's
//! last tile, and output positions past the output's edge, get a zero output gradient: they add
//! nothing.

#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::{
    panelled, transform, Grid, Output, Product, Scheme, Segment, Sources, Tiles, LANES, ROWS,
};
use crate::conv::{SharedOut, REDUCTION_SHARES};
use rayon::prelude::*;
use std::ops::Range;
/// Blocks whose tiles go into one product (its depth: GROUP x LANES tiles).
const GROUP: usize = 4;

/// What every block of one weight gradient reads.
pub(super) struct GradJob<'a, const T: usize, const S: usize> {
    pub tiles: &'a Tiles<'a, T, S>,
    /// The output gradient, in the layout of the layer's output.
    pub dy: &'a [f32],
}

/// One block's working arrays, and the run's sum.
pub(super) struct GradScratch {
    v: Vec<f32>,
    /// V lanes-last, rows of `cin` rounded up to [`LANES`] (zero past cin).
    vt: Vec<f32>,
    /// The output gradient's transform in panels (zero past cout).
    m: Vec<f32>,
    /// dU[point][co (panelled)][ci (rounded up)].
    pub du: Vec<f32>,
}

/// A run of blocks of a scheme on a path ([`blocks_with`] through `simd::per_path`).
pub(super) type GradBlock<const T: usize, const S: usize> =
    fn(super::Path, &GradJob<T, S>, Range<usize>, &mut GradScratch);

/// dU of the layer of `tiles` (`[point][co][ci]`, the channels rounded up as [`GradScratch::du`]),
/// from the output gradient `dy`.
pub(super) fn transformed<const T: usize, const S: usize>(
    path: super::Path,
    tiles: &Tiles<T, S>,
    dy: &[f32],
    block: GradBlock<T, S>,
) -> Vec<f32> {
    let g = tiles.g;
    assert_eq!(dy.len(), g.output_len());
    let (cinp, cp) = (g.cin.next_multiple_of(LANES), panelled(g.cout));
    let job = GradJob { tiles, dy };
    let blocks = tiles.blocks();
    let runs = REDUCTION_SHARES.min(blocks);
    let parts: Vec<Vec<f32>> = (0..runs)
        .into_par_iter()
        .map(|run| {
            let mut s = GradScratch {
                v: vec![0f32; S * S * g.cin * LANES],
                vt: vec![0f32; S * S * GROUP * LANES * cinp],
                m: vec![0f32; S * S * cp * GROUP * LANES],
                du: vec![0f32; S * S * cp * cinp],
            };
            block(
                path,
                &job,
                blocks * run / runs..blocks * (run + 1) / runs,
                &mut s,
            );
            s.du
        })
        .collect();
    let mut parts = parts.into_iter();
    let mut du = parts.next().expect("one run at least");
    for part in parts {
        for (d, p) in du.iter_mut().zip(&part) {
            *d += p;
        }
    }
    du
}

/// `G^T dU G` of every channel pair: the gradient of the R x R kernels of a layer of `cout` x `cin`
/// channels, `(cout, cin, R, R)`, from `du` (the layout of [`transformed`]).
pub(super) fn untransformed<const S: usize, const R: usize>(
    du: &[f32],
    cout: usize,
    cin: usize,
    gm: &[[f32; R]; S],
) -> Vec<f32> {
    let (cinp, cp) = (cin.next_multiple_of(LANES), panelled(cout));
    let mut dw = vec![0f32; cout * cin * R * R];
    dw.par_chunks_mut(cin * R * R)
        .enumerate()
        .for_each(|(co, out)| {
            for (ci, taps) in out.chunks_exact_mut(R * R).enumerate() {
                let at = |p: usize| du[(p * cp + co) * cinp + ci];
                // dU G, then G^T of that.
                let half: [[f32; R]; S] = std::array::from_fn(|a| {
                    std::array::from_fn(|j| (0..S).map(|b| at(a * S + b) * gm[b][j]).sum())
                });
                for i in 0..R {
                    for j in 0..R {
                        taps[i * R + j] = (0..S).map(|a| gm[a][i] * half[a][j]).sum();
                    }
                }
            }
        });
    dw
}

/// The blocks `blocks`, [`GROUP`] at a time: each one's V lanes-last and its output gradient
/// transformed into the group's slots, then the group's products (its tiles deep) added into the
/// run's dU.
#[inline(always)]
pub(super) fn blocks_with<F: Product, W: Scheme<T, S>, const T: usize, const S: usize>(
    job: &GradJob<T, S>,
    blocks: Range<usize>,
    s: &mut GradScratch,
) {
    let blocks: Vec<usize> = blocks.collect();
    for group in blocks.chunks(GROUP) {
        for (slot, &b) in group.iter().enumerate() {
            fill::<F, W, T, S>(job, b, slot, s);
        }
        products::<F, T, S>(job, group.len() * LANES, s);
    }
}

/// Block `b`'s V, lanes-last, and its output gradient's transform, into slot `slot` of the group.
#[inline(always)]
fn fill<F: Product, W: Scheme<T, S>, const T: usize, const S: usize>(
    job: &GradJob<T, S>,
    b: usize,
    slot: usize,
    s: &mut GradScratch,
) {
    let g = job.tiles.g;
    let segments = job.tiles.block(b);
    let (cin, cout) = (g.cin, g.cout);
    let (cinp, cp) = (cin.next_multiple_of(LANES), panelled(cout));
    let (panels, deep) = (cp / ROWS, GROUP * LANES);
    job.tiles.inputs::<W>(&segments, &mut s.v);
    for p in 0..S * S {
        let (from, to) = (
            &s.v[p * cin * LANES..][..cin * LANES],
            &mut s.vt[(p * deep + slot * LANES) * cinp..][..LANES * cinp],
        );
        #[cfg(target_arch = "x86_64")]
        if F::FMA {
            // SAFETY: `Fused` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers.
            unsafe { avx2::lanes_last(from, to, cinp) };
            continue;
        }
        for (ci, lanes) in from.chunks_exact(LANES).enumerate() {
            for (l, &x) in lanes.iter().enumerate() {
                to[l * cinp + ci] = x;
            }
        }
    }
    // The output gradient's tiles, zero past the output and past the block's tiles, as A dY A^T, a
    // panel of channels at a time: each point's ROWS channels gathered (zero past cout), then
    // interleaved into the panel's rows (in registers on the FMA paths).
    let mut points = [[[[0f32; LANES]; ROWS]; S]; S];
    for panel in 0..panels {
        for j in 0..ROWS {
            let co = panel * ROWS + j;
            if co >= cout {
                points
                    .iter_mut()
                    .flatten()
                    .for_each(|p| p[j] = [0.0; LANES]);
                continue;
            }
            let tile = dy_tiles::<F, T, S>(job, &segments, co);
            let mut put = Channel {
                points: &mut points,
                j,
            };
            transform(&Grid(&tile), W::grad_rows, &mut put);
        }
        for (p, rows) in points.iter().flatten().enumerate() {
            let at = ((p * panels + panel) * deep + slot * LANES) * ROWS;
            let out = &mut s.m[at..][..LANES * ROWS];
            #[cfg(target_arch = "x86_64")]
            if F::FMA {
                // SAFETY: as above; `out` is borrowed from `s.m`.
                unsafe {
                    let tiles = avx2::interleave(rows, 1.0, 0.0, false);
                    avx2::store::<ROWS>(&tiles, SharedOut::new(out));
                }
                continue;
            }
            for (j, lanes) in rows.iter().enumerate() {
                for (l, &v) in lanes.iter().enumerate() {
                    out[l * ROWS + j] = v;
                }
            }
        }
    }
}

/// Output channel `co`'s tiles of output gradient in the block `segments`, zero past the output and
/// past the block's tiles: `tile[r][c][lane]`.
#[inline(always)]
fn dy_tiles<F: Product, const T: usize, const S: usize>(
    job: &GradJob<T, S>,
    segments: &[Segment],
    co: usize,
) -> [[[f32; LANES]; T]; T] {
    let g = job.tiles.g;
    let mut tile = [[[0f32; LANES]; T]; T];
    // Row r of the tiles of segment `seg` in dy, if it is inside the output.
    let row = |seg: &Segment, r: usize| {
        let oy = seg.ty * T + r;
        let at = ((seg.image * g.cout + co) * g.oh + oy) * g.ow + seg.tx0 * T;
        (oy < g.oh).then(|| &job.dy[at..][..seg.columns::<T>(g.ow)])
    };
    for (r, rows) in tile.iter_mut().enumerate() {
        #[cfg(target_arch = "x86_64")]
        if F::FMA && T <= 8 {
            // SAFETY: `Fused` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers.
            unsafe {
                let mut tiles = [std::arch::x86_64::_mm256_setzero_ps(); LANES];
                for seg in segments {
                    if let Some(dy) = row(seg, r) {
                        avx2::load::<T>(dy, &mut tiles[seg.lane..][..seg.count]);
                    }
                }
                *rows = avx2::deinterleave::<T>(&tiles);
            }
            continue;
        }
        for seg in segments {
            if let Some(dy) = row(seg, r) {
                for (x, &v) in dy.iter().enumerate() {
                    rows[x % T][seg.lane + x / T] = v;
                }
            }
        }
    }
    tile
}

/// One channel's transformed output gradient, as channel `j` of each point's panel row
/// (`points[a][b][j][tile]`).
struct Channel<'p, const S: usize> {
    points: &'p mut [[[[f32; LANES]; ROWS]; S]; S],
    j: usize,
}

impl<const S: usize> Output<S> for Channel<'_, S> {
    #[inline(always)]
    fn put(&mut self, a: usize, row: &[[f32; LANES]; S]) {
        for (b, lanes) in row.iter().enumerate() {
            self.points[a][b][self.j] = *lanes;
        }
    }
}

/// The group's products, `depth` tiles deep, added into dU.
#[inline(always)]
fn products<F: Product, const T: usize, const S: usize>(
    job: &GradJob<T, S>,
    depth: usize,
    s: &mut GradScratch,
) {
    let g = job.tiles.g;
    let (cinp, cp) = (g.cin.next_multiple_of(LANES), panelled(g.cout));
    let (panels, deep) = (cp / ROWS, GROUP * LANES);
    let mut out = [0f32; ROWS * LANES];
    for p in 0..S * S {
        let vt = &s.vt[p * deep * cinp..][..depth * cinp];
        for panel in 0..panels {
            let u = &s.m[(p * panels + panel) * deep * ROWS..][..depth * ROWS];
            for c0 in (0..cinp).step_by(LANES) {
                let sources = Sources {
                    v: vt,
                    starts: &[c0],
                    depth,
                    stride: cinp,
                };
                F::product(u, sources, &mut out);
                let du = &mut s.du[(p * cp + panel * ROWS) * cinp + c0..];
                for (r, acc) in out.chunks_exact(LANES).enumerate() {
                    for (d, &v) in du[r * cinp..][..LANES].iter_mut().zip(acc) {
                        *d += v;
                    }
                }
            }
        }
    }
}
