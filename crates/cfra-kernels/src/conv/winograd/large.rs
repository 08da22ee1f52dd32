//! Stride-1 convolutions with larger square kernels (5x5, 7x7, 9x9, ...) by F(3x3, 3x3) on their 3x3
//! sub-kernels.
//!
//! A k x k kernel is cut into q x q sub-kernels of 3x3 (q = ceil(k / 3); taps past the kernel's edge
//! are zero), sub-kernel (a, b) holding the taps from row 3a and column 3b. With output tiles of 3x3,
//! sub-kernel (a, b)'s share of output tile (I, J) is F(3x3, 3x3) of the 5x5 input patch of tile
//! (I + a, J + b) of the same grid: each patch is transformed once, whatever the sub-kernel, and
//! output tile (I, J) is `A^T [sum over (a, b) and the input channels of U_ab V_(I+a, J+b)] A` (products
//! point by point). That is 25 multiplications a tile for each sub-kernel and channel pair where the
//! taps take 81: a 9x9 layer does 225 a tile instead of 729. The matrices come from the Toom-Cook
//! construction Lavin and Gray describe ("Fast Algorithms for Convolutional Neural Networks", CVPR
//! 2016), with the points 0, 1, -1, 2 and infinity.
//!
//! Images in turn. Each image's input is padded once and every patch transformed, tile rows in
//! parallel (`V[tile row][point][ci][tile column]`); then output tile rows in parallel, each taking
//! the 25 points in turn (the point's transformed weights stay in the cache across the row) and, for
//! each run of [`LANES`] tiles, summing the sub-kernels' windows of V in the product kernel of
//! `winograd` (AVX2 on the FMA paths); then the output transform with the epilogue. One task writes
//! each output row: the results do not depend on the threads.

use super::{
    panelled, products, transform, transform_weights, Output, Phased, Place, Product, Segment,
    Sources, LANES,
};
use crate::conv::{filled, with_scratch, ConvGeom, Epilogue, SharedOut};
use crate::simd::{self, Path};
use rayon::prelude::*;

/// Outputs a tile side.
const TILE: usize = 3;
/// Inputs a tile side (TILE + 2).
const SIDE: usize = 5;
/// Products a tile.
const POINTS: usize = SIDE * SIDE;
/// G for F(3, 3) at the points 0, 1, -1, 2 and infinity: row p is (1, p, p^2) over the product of
/// (p - other points), the last row picks the top coefficient.
const G: [[f32; 3]; SIDE] = [
    [1.0 / 2.0, 0.0, 0.0],
    [-1.0 / 2.0, -1.0 / 2.0, -1.0 / 2.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 6.0, 1.0 / 3.0, 2.0 / 3.0],
    [0.0, 0.0, 1.0],
];
/// Smallest kernel side computed here (3x3 layers take F(4x4, 3x3); 4x4 ones would do 100 products a
/// tile against 144 taps, not tried).
const MIN_KERNEL: usize = 5;
/// Fewest input and output channels for which the transforms pay: with an RGB input (3 channels,
/// 27 products a point for a 9x9 kernel) the first layers ran no faster than im2col at 9x9 and half
/// as fast at 5x5 (`examples/conv_parts`, one thread).
const MIN_CHANNELS: usize = 16;

/// Whether `g` is a layer of this module: a square kernel of [`MIN_KERNEL`] or more with padding
/// smaller than the kernel, stride 1, no dilation or groups, [`MIN_CHANNELS`] input and output
/// channels or more.
pub fn applies(g: &ConvGeom) -> bool {
    g.kh == g.kw
        && g.kh >= MIN_KERNEL
        && g.pad < g.kh
        && g.stride == 1
        && g.dil == 1
        && g.groups == 1
        && g.cin >= MIN_CHANNELS
        && g.cout >= MIN_CHANNELS
}

/// The layer `g` of `x`, then `epilogue`; its weights `w` are `g`'s (cout, cin, k, k), or with
/// `adjoint` those of the layer whose input gradient `g` is (g.cin, g.cout, k, k), flipped here.
pub(super) fn run(
    path: Path,
    g: &ConvGeom,
    x: &[f32],
    w: &[f32],
    adjoint: bool,
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    assert!(applies(g) && x.len() == g.input_len() && w.len() == g.weight_len());
    if let Some(ep) = epilogue {
        ep.check(g.cout);
    }
    let weights = if adjoint {
        ConvGeom {
            cin: g.cout,
            cout: g.cin,
            ..*g
        }
    } else {
        *g
    };
    let u = transform_weights(w, &weights, adjoint, &G);
    let grid = Grid::of(g);
    let fill = |out: SharedOut| {
        for n in 0..g.batch {
            let plane = g.cin * g.h * g.w;
            let v = grid.inputs(path, &x[n * plane..][..plane]);
            let job = Job {
                grid: &grid,
                u: &u,
                v: &v,
                out,
                image: n,
                epilogue,
            };
            let scratch = grid.runs * POINTS * panelled(g.cout) * LANES;
            (0..grid.tiles_y).into_par_iter().for_each(|i| {
                with_scratch(scratch, 0, |m, _| row(path, &job, i, m));
            });
        }
    };
    // SAFETY: the tile rows cover every output row, and `row` writes all of each of its rows.
    unsafe { filled(g.output_len(), false, fill) }
}

/// The tile grid of one layer: output tiles, and the transformed patches they read.
struct Grid<'a> {
    g: &'a ConvGeom,
    /// Sub-kernels a side.
    q: usize,
    tiles_y: usize,
    tiles_x: usize,
    /// Runs of [`LANES`] tiles an output tile row.
    runs: usize,
    /// Rows of transformed patches: an output tile row reads q of them.
    patch_rows: usize,
    /// Patches a row of V: every run's window, in whole runs of LANES.
    patch_cols: usize,
}

impl<'a> Grid<'a> {
    fn of(g: &'a ConvGeom) -> Self {
        let q = g.kh.div_ceil(3);
        let (tiles_y, tiles_x) = (g.oh.div_ceil(TILE), g.ow.div_ceil(TILE));
        let runs = tiles_x.div_ceil(LANES);
        Grid {
            g,
            q,
            tiles_y,
            tiles_x,
            runs,
            patch_rows: tiles_y + q - 1,
            patch_cols: (runs * LANES + q - 1).next_multiple_of(LANES),
        }
    }

    /// Every patch of one image (cin, h, w) transformed: `V[patch row][point][ci][patch column]`.
    fn inputs(&self, path: Path, x: &[f32]) -> Vec<f32> {
        let g = self.g;
        let (hp, wp) = (TILE * self.patch_rows + 2, TILE * self.patch_cols + 2);
        let padded = Phased::of(x, g.cin, [g.h, g.w], [hp, wp], g.pad);
        let row = POINTS * g.cin * self.patch_cols;
        let fill = |v: SharedOut| {
            (0..self.patch_rows).into_par_iter().for_each(|ty| {
                let rows = PatchRow {
                    grid: self,
                    padded: &padded,
                    ty,
                };
                patch_row(path, &rows, v.part(ty * row, row));
            });
        };
        // SAFETY: `patch_row` writes all of its row (every point, channel and column).
        unsafe { filled(self.patch_rows * row, false, fill) }
    }
}

/// Patch row `ty` of an image, and its input padded.
struct PatchRow<'a> {
    grid: &'a Grid<'a>,
    padded: &'a Phased<TILE>,
    ty: usize,
}

simd::per_path!(fn patch_row(rows: &PatchRow, vr: SharedOut) => patch_row_with);

/// The transformed patches of one patch row, `vr[point][ci][patch column]`, every element written. Plain arithmetic: `F` only
/// marks the path, whose wrapper compiles it with that path's instructions (`simd::per_path`).
#[allow(clippy::extra_unused_type_parameters)]
#[inline(always)]
fn patch_row_with<F: simd::Arith>(rows: &PatchRow, vr: SharedOut) {
    let (cin, cols) = (rows.grid.g.cin, rows.grid.patch_cols);
    for ci in 0..cin {
        for c in (0..cols).step_by(LANES) {
            let d = rows.padded.patches(ci, TILE * rows.ty, c);
            let mut put = Columns {
                vr,
                at: ci * cols + c,
                point: cin * cols,
            };
            transform(&d, input_rows, &mut put);
        }
    }
}

/// One channel's run of LANES patch columns in a patch row of V: point p's at `at + p * point`.
struct Columns {
    vr: SharedOut,
    at: usize,
    point: usize,
}

impl Output<SIDE> for Columns {
    #[inline(always)]
    fn put(&mut self, a: usize, row: &[[f32; LANES]; SIDE]) {
        for (b, lanes) in row.iter().enumerate() {
            let p = a * SIDE + b;
            // SAFETY: the patch row of V is this task's alone.
            unsafe {
                self.vr
                    .part(self.at + p * self.point, LANES)
                    .copy_from(lanes)
            };
        }
    }
}

/// What every tile row of one image reads and writes.
struct Job<'a> {
    grid: &'a Grid<'a>,
    /// U[point][panel][sub-kernel * cin + ci][co % ROWS] ([`transform_weights`]).
    u: &'a [f32],
    /// The image's transformed patches ([`Grid::inputs`]).
    v: &'a [f32],
    out: SharedOut,
    image: usize,
    epilogue: Option<Epilogue<'a>>,
}

simd::per_path!(fn row(job: &Job, i: usize, m: &mut [f32]) => row_with);

/// Output tile row `i`: its products into `m` (`M[run][point][co][tile]`), then transformed back into
/// the output.
#[inline(always)]
fn row_with<F: Product>(job: &Job, i: usize, m: &mut [f32]) {
    let grid = job.grid;
    let g = grid.g;
    let (cin, cout, q) = (g.cin, g.cout, grid.q);
    let cp = panelled(cout);
    let (k, block) = (q * q * cin, cp * LANES);
    let mut starts = vec![0; q * q];
    for p in 0..POINTS {
        let up = &job.u[p * k * cp..][..k * cp];
        for run in 0..grid.runs {
            for (s, start) in starts.iter_mut().enumerate() {
                let (a, b) = (s / q, s % q);
                *start = ((i + a) * POINTS + p) * cin * grid.patch_cols + run * LANES + b;
            }
            let sources = Sources {
                v: job.v,
                starts: &starts,
                depth: cin,
                stride: grid.patch_cols,
            };
            products::<F>(up, sources, &mut m[(run * POINTS + p) * block..][..block]);
        }
    }
    for run in 0..grid.runs {
        let segment = Segment {
            image: job.image,
            ty: i,
            tx0: run * LANES,
            count: LANES.min(grid.tiles_x - run * LANES),
            lane: 0,
        };
        let place = Place {
            out: job.out,
            epilogue: job.epilogue,
            cout,
            sides: [g.oh, g.ow],
            segments: &[segment],
        };
        let m = &m[run * POINTS * block..][..POINTS * block];
        place.tiles::<F, TILE, SIDE>(m, cp, output_rows);
    }
}

/// B^T z for F(3, 3) at the points 0, 1, -1, 2 and infinity.
#[inline(always)]
fn input_rows([z0, z1, z2, z3, z4]: [f32; SIDE]) -> [f32; SIDE] {
    [
        2.0 * (z0 - z2) - z1 + z3,
        -2.0 * z1 - z2 + z3,
        2.0 * z1 - 3.0 * z2 + z3,
        z3 - z1,
        2.0 * (z1 - z3) - z2 + z4,
    ]
}

/// A^T z for F(3, 3) at the same points.
#[inline(always)]
fn output_rows([z0, z1, z2, z3, z4]: [f32; SIDE]) -> [f32; TILE] {
    [
        z0 + z1 + z2 + z3,
        z1 - z2 + 2.0 * z3,
        z1 + z2 + 4.0 * z3 + z4,
    ]
}
