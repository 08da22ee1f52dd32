//! 3x3 stride-1 convolutions by Winograd's minimal filtering, F(4x4, 3x3) (Lavin and Gray, "Fast
//! Algorithms for Convolutional Neural Networks", CVPR 2016; the transform matrices are theirs): each
//! 4x4 block of outputs comes from a 6x6 block of input through 36 element-wise products instead of the
//! 144 multiplications of each output channel's 3x3 taps, a quarter of the arithmetic.
//!
//! The input is copied once with its zero padding (and enough more to make the output a whole number of
//! tiles), each padded row stored as its 4 column phases, so that a patch column of neighbouring
//! tiles is one contiguous run and gathering needs no bounds checks. Tiles go in blocks of
//! [`LANES`], row-major across tile rows and images (blocks in parallel; a block that crosses the
//! end of a tile row gathers its rows' runs first): each block's tiles are transformed channel by
//! channel, lanes across tiles (`V`, 36 x cin x 16), multiplied by the transformed weights (`U`,
//! 36 x cin x cout) in 36 small products (a register-blocked kernel of [`ROWS`] output channels by the
//! 16 tiles: AVX2 intrinsics on the FMA paths, a plain loop on the portable one), and transformed
//! back, with the epilogue, into the output (on the FMA paths each row of tiles is interleaved into
//! the output's layout in registers, `avx2`).
//! Every output element comes from one block, in a fixed order: the results do not depend on the
//! threads. The input gradient of such a layer is the same computation with the weights flipped and
//! their channels swapped. The weight gradient of the wider layers is summed in the transformed
//! domain too ([`grad`]); the narrower ones' stays on im2col, where it runs faster (DESIGN.md).
//!
//! The blocks take their scheme as a parameter ([`Scheme`]): [`strided`] runs F(3x3, 4x4) and
//! F(5x5, 2x2) in them for stride-2 layers (7x7 and 4x4 kernels) and their input gradients, through
//! phases; [`large`] has its own grid for the sub-kernels of larger stride-1 kernels.
//!
//! Each block runs compiled for the CPU's vector path ([`simd`]). The transforms round differently from
//! a direct sum: tests/kernels.rs bounds the difference from candle's convolution at 1e-5 of the
//! outputs' scale, on every path.

use super::{filled, with_scratch, ConvGeom, Epilogue, SharedOut};

#[cfg(target_arch = "x86_64")]
mod avx2;
mod grad;
pub mod large;
pub mod strided;
use crate::simd::{self, Fused, Path, Separate};
use grad::{GradJob, GradScratch};
use rayon::prelude::*;
use std::marker::PhantomData;
use std::mem::MaybeUninit;
use std::ops::Range;

/// Outputs a tile side.
const TILE: usize = 4;
/// Inputs a tile side (TILE + 2).
const SIDE: usize = 6;
/// Tiles a block: the product kernel's columns (two 8-wide or one 16-wide register).
const LANES: usize = 16;
/// Output channels in the product kernel's registers at once.
const ROWS: usize = 6;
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
/// Fewest for which the weight gradient's do (batch 8, one thread: 64 channels at 56 about a fifth
/// faster than im2col, 128 at 56 a third; 32 at 112 a fifth slower with blocks along one tile row,
/// an eighth faster since blocks cross the rows; the stride-2 layers through their phases: see
/// `strided::weight_grad_applies`; DESIGN.md).
const GRAD_CHANNELS: usize = 32;

/// Whether `g` is a layer this module computes: 16 channels or more in and out, no dilation or groups,
/// and at stride 1 a 3x3 kernel with padding 1 (F(4x4, 3x3)) or a square one of 5x5 and up
/// ([`large`]), at stride 2 a 3x3, 4x4, 7x7 or 8x8 one ([`strided`], 4 input channels or more).
pub fn applies(g: &ConvGeom) -> bool {
    small(g) || large::applies(g) || strided::applies(g)
}

/// Whether [`input_grad`] computes the input gradient of `g`: whether this module computes the
/// adjoint layer, from the output gradient to the input.
pub fn input_grad_applies(g: &ConvGeom) -> bool {
    strided::applies(g) || g.stride == 1 && g.dil == 1 && g.pad < g.kh && applies(&adjoint(g))
}

/// Whether F(4x4, 3x3) computes `g`.
fn small(g: &ConvGeom) -> bool {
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

/// The layer whose forward pass is `g`'s input gradient (stride 1): the channel roles and sides
/// swapped, the padding on the other side of the kernel (the weights are flipped by the caller).
fn adjoint(g: &ConvGeom) -> ConvGeom {
    ConvGeom {
        cin: g.cout,
        cout: g.cin,
        h: g.oh,
        w: g.ow,
        oh: g.h,
        ow: g.w,
        pad: g.kh.saturating_sub(1 + g.pad),
        ..*g
    }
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
    if strided::applies(g) {
        return strided::forward(path, g, x, w, epilogue);
    }
    if !small(g) {
        return large::run(path, g, x, w, false, epilogue);
    }
    let u = transform_weights(w, g, false, &G);
    run(path, Tiles::of(g, x), &u, epilogue, block43)
}

/// Whether [`weight_grad`] computes the weight gradient of `g`: F(4x4, 3x3)'s layers of
/// [`GRAD_CHANNELS`] channels or more in and out, and [`strided`]'s 7x7 and 8x8 ones, in the
/// transformed domain ([`grad`]).
pub fn weight_grad_applies(g: &ConvGeom) -> bool {
    small(g) && g.cin >= GRAD_CHANNELS && g.cout >= GRAD_CHANNELS || strided::weight_grad_applies(g)
}

/// The weight gradient of [`forward`] (the layout of `conv::weight_grad`) from the input `x` and the
/// output gradient `dy`.
pub fn weight_grad(path: Path, g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(weight_grad_applies(g) && x.len() == g.input_len() && dy.len() == g.output_len());
    if strided::weight_grad_applies(g) {
        return strided::weight_grad(path, g, x, dy);
    }
    let du = grad::transformed(path, &Tiles::of(g, x), dy, grad43);
    grad::untransformed(&du, g.cout, g.cin, &G)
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
    assert!(input_grad_applies(g) && dy.len() == g.output_len() && w.len() == g.weight_len());
    if strided::applies(g) {
        return strided::input_grad(path, g, dy, w, epilogue);
    }
    let adjoint = adjoint(g);
    if !small(&adjoint) {
        return large::run(path, &adjoint, dy, w, true, epilogue);
    }
    let u = transform_weights(w, g, true, &G);
    run(path, Tiles::of(&adjoint, dy), &u, epilogue, block43)
}

/// `G k G^T` of every 3x3 sub-kernel of every (output, input) channel pair of `w` (the layout of
/// `g`'s weights), as `U[point][panel][sub-kernel * froms + from][to % ROWS]` of the layer computed,
/// mapping `froms` channels to `tos` (panels of [`ROWS`] of them, zero past the last: the product
/// kernel reads each panel in order); `adjoint`: of the flipped taps, for the layer from g's output
/// channels to its input ones. A kh x kh kernel is cut into ceil(kh / 3)^2 sub-kernels (row-major),
/// zero past its edge; a 3x3 kernel is its own one.
///
/// One task a (panel, sub-kernel), which owns a run of every point's U; within it, [`FROMS`] input
/// channels at a time, the taps are gathered lane by lane in U's order and both halves of the
/// transform run across the lanes (vectorised), each value written once. Done channel pair by channel
/// pair, with a pass to place the panels, this was a fifth of a 64-channel layer's batch-1 time.
fn transform_weights<const S: usize, const R: usize>(
    w: &[f32],
    g: &ConvGeom,
    adjoint: bool,
    gm: &[[f32; R]; S],
) -> Vec<f32> {
    /// Lanes of one step: FROMS input channels of a panel's ROWS output channels.
    const FROMS: usize = 8;
    const WIDTH: usize = FROMS * ROWS;
    let (cout, cin, k) = (g.cout, g.cin, g.kh);
    let (tos, froms) = if adjoint { (cin, cout) } else { (cout, cin) };
    let q = k.div_ceil(R);
    let subs = q * q;
    let (rows, panels) = (subs * froms, panelled(tos) / ROWS);
    // One point's U.
    let len = panels * rows * ROWS;
    // Where tap (i, j) of sub-kernel s is in a channel pair's k x k taps (none past the edge).
    let offset = |s: usize, i: usize, j: usize| {
        let (ky, kx) = (R * (s / q) + i, R * (s % q) + j);
        (ky < k && kx < k).then(|| match adjoint {
            false => ky * k + kx,
            true => (k - 1 - ky) * k + (k - 1 - kx),
        })
    };
    let fill = |out: SharedOut| {
        (0..panels * subs).into_par_iter().for_each(|task| {
            let (panel, s) = (task / subs, task % subs);
            let offsets: [[Option<usize>; R]; R] =
                std::array::from_fn(|i| std::array::from_fn(|j| offset(s, i, j)));
            for from0 in (0..froms).step_by(FROMS) {
                let n = FROMS.min(froms - from0) * ROWS;
                // t[i][j][lane]: tap (i, j) of sub-kernel s, lane (from, to % ROWS).
                let mut t = [[[0f32; WIDTH]; R]; R];
                #[allow(clippy::needless_range_loop)] // lane e of all nine tap arrays at once
                for e in 0..n {
                    let (from, to) = (from0 + e / ROWS, panel * ROWS + e % ROWS);
                    if to >= tos {
                        continue;
                    }
                    let (co, ci) = if adjoint { (from, to) } else { (to, from) };
                    let taps = &w[(co * cin + ci) * k * k..][..k * k];
                    for (i, row) in offsets.iter().enumerate() {
                        for (j, &o) in row.iter().enumerate() {
                            t[i][j][e] = o.map_or(0.0, |o| taps[o]);
                        }
                    }
                }
                let at = (panel * rows + s * froms + from0) * ROWS;
                for (a, ga) in gm.iter().enumerate() {
                    // Row a of G k, column by column (the sums in order of i).
                    let half: [[f32; WIDTH]; R] = std::array::from_fn(|j| {
                        std::array::from_fn(|e| {
                            (1..R).fold(ga[0] * t[0][j][e], |sum, i| sum + ga[i] * t[i][j][e])
                        })
                    });
                    for (b, gb) in gm.iter().enumerate() {
                        let u: [f32; WIDTH] = std::array::from_fn(|e| {
                            (1..R).fold(half[0][e] * gb[0], |sum, j| sum + half[j][e] * gb[j])
                        });
                        // SAFETY: this run of point (a, b)'s U belongs to this task and step alone.
                        unsafe { out.part((a * S + b) * len + at, n).copy_from(&u[..n]) };
                    }
                }
            }
        });
    };
    // SAFETY: the tasks' runs (panel, sub-kernel, every input channel) cover each point's U.
    unsafe { filled(S * S * len, false, fill) }
}

/// The transforms of one scheme F(T x T, R x R), on patches of S = T + R - 1 a side.
trait Scheme<const T: usize, const S: usize> {
    /// B^T z.
    fn input_rows(z: [f32; S]) -> [f32; S];
    /// A^T z.
    fn output_rows(z: [f32; S]) -> [f32; T];
    /// A z (the output gradient's transform).
    fn grad_rows(z: [f32; T]) -> [f32; S];
}

/// F(T x T, R x R) at the points 0, 1, -1, 2, -2 and infinity (T + R = 7): F(4x4, 3x3), Lavin and
/// Gray's, and the stride-2 schemes of [`strided`]. B^T depends on the points alone; A^T's rows are
/// the powers 0 to T - 1 of the points.
struct Points<const T: usize>;

impl<const T: usize> Scheme<T, SIDE> for Points<T> {
    #[inline(always)]
    fn input_rows(z: [f32; SIDE]) -> [f32; SIDE] {
        input_rows(z)
    }
    #[inline(always)]
    fn output_rows(z: [f32; SIDE]) -> [f32; T] {
        output_rows(z)
    }
    /// A z: z as a polynomial's coefficients at each point (Horner's rule), the top one at infinity.
    #[inline(always)]
    fn grad_rows(z: [f32; T]) -> [f32; SIDE] {
        let at = |p: f32| z.iter().rev().fold(0.0, |sum, &c| sum * p + c);
        [z[0], at(1.0), at(-1.0), at(2.0), at(-2.0), z[T - 1]]
    }
}

/// A layer's input, padded, and its T x T output tiles in blocks of [`LANES`]: the tiles of every
/// image in row-major order, cut into runs of LANES whatever the rows, so that only the last block
/// has idle lanes (blocks along one tile row left up to a fifth of the lanes idle at the row ends:
/// 38 tiles a row in 3 blocks for the 7x7 layers at 112). Each tile reads an S x S patch.
struct Tiles<'a, const T: usize, const S: usize> {
    g: &'a ConvGeom,
    /// The padded input, (batch, cin, hp, wp) in column phases.
    padded: Phased<T>,
    tiles_y: usize,
    tiles_x: usize,
}

/// A block's tiles along one tile row: the image, the tile row, the first tile column, how many, and
/// the block's lane of the first.
#[derive(Clone, Copy, Debug, Default)]
struct Segment {
    image: usize,
    ty: usize,
    tx0: usize,
    count: usize,
    lane: usize,
}

impl Segment {
    /// The output columns its T-wide tiles cover inside an output `ow` wide.
    fn columns<const T: usize>(&self, ow: usize) -> usize {
        (ow - self.tx0 * T).min(T * self.count)
    }
}

/// A block's tiles as [`Segment`]s in lane order: one, or more where the block crosses the end of a
/// tile row (as many as LANES where the rows are one tile wide).
struct Segments {
    all: [Segment; LANES],
    len: usize,
}

impl std::ops::Deref for Segments {
    type Target = [Segment];
    fn deref(&self) -> &[Segment] {
        &self.all[..self.len]
    }
}

impl<'a, const T: usize, const S: usize> Tiles<'a, T, S> {
    /// `x` copied with its zero padding, and enough more to make the output a whole number of tiles.
    fn of(g: &'a ConvGeom, x: &[f32]) -> Self {
        let padded = Phased::of(x, g.batch * g.cin, [g.h, g.w], Self::sides(g), g.pad);
        Self::with(g, padded)
    }

    /// The tiles of `g` over its input `padded` (padded to [`Tiles::sides`]).
    fn with(g: &'a ConvGeom, padded: Phased<T>) -> Self {
        Tiles {
            g,
            padded,
            tiles_y: g.oh.div_ceil(T),
            tiles_x: g.ow.div_ceil(T),
        }
    }

    /// The sides of `g`'s padded input: its padding, and enough more to make the output a whole
    /// number of tiles.
    fn sides(g: &ConvGeom) -> [usize; 2] {
        [g.oh, g.ow].map(|o| o.div_ceil(T) * T + S - T)
    }

    /// Tiles of all the images.
    fn count(&self) -> usize {
        self.g.batch * self.tiles_y * self.tiles_x
    }

    fn blocks(&self) -> usize {
        self.count().div_ceil(LANES)
    }

    /// Block `b`'s tiles, tile row by tile row.
    fn block(&self, b: usize) -> Segments {
        let per_image = self.tiles_y * self.tiles_x;
        let (first, end) = (b * LANES, (b * LANES + LANES).min(self.count()));
        let mut segments = Segments {
            all: [Segment::default(); LANES],
            len: 0,
        };
        let mut t = first;
        while t < end {
            let (image, at) = (t / per_image, t % per_image);
            let (ty, tx0) = (at / self.tiles_x, at % self.tiles_x);
            let count = (self.tiles_x - tx0).min(end - t);
            segments.all[segments.len] = Segment {
                image,
                ty,
                tx0,
                count,
                lane: t - first,
            };
            segments.len += 1;
            t += count;
        }
        segments
    }

    /// Input transform of a block, its tiles `segments` ([`Tiles::block`]): `V[point][ci][tile] =
    /// (B^T d B)` of each tile. A block along one tile row reads its patches where they are; one that
    /// crosses rows first gathers each patch element's lanes from its segments. Lanes past the block's
    /// tiles transform whatever follows: every lane is a tile of its own through the products and the
    /// output transform, and those are never written out.
    #[inline(always)]
    fn inputs<W: Scheme<T, S>>(&self, segments: &[Segment], v: &mut [f32]) {
        let cin = self.g.cin;
        let plane = |seg: &Segment, ci: usize| seg.image * cin + ci;
        // Each segment's LANES values copied from its lane on, over whatever the previous segment
        // put past its own: copies of a fixed length, which the compiler makes vector moves (a
        // blend, lane by lane, became scalar code). Every channel writes the same lanes.
        let mut gathered = [[[0f32; 2 * LANES]; S]; S];
        for ci in 0..cin {
            let mut put = VRows::<S> { v, cin, ci };
            if let [one] = segments {
                let d = self.padded.patches(plane(one, ci), one.ty * T, one.tx0);
                transform(&d, W::input_rows, &mut put);
                continue;
            }
            for seg in segments.iter() {
                let d = self.padded.patches(plane(seg, ci), seg.ty * T, seg.tx0);
                for (r, row) in gathered.iter_mut().enumerate() {
                    for (c, lanes) in row.iter_mut().enumerate() {
                        lanes[seg.lane..][..LANES].copy_from_slice(d.at(r, c));
                    }
                }
            }
            transform(&Grid(&gathered), W::input_rows, &mut put);
        }
    }
}

/// A layer's input planes with their zero padding, each padded row stored as its `T` column phases
/// (tiles `T` apart): padded column `x` of a row is at `(x % T) * phase + x / T`. Column `c` of the
/// patches of [`LANES`] neighbouring tiles is then one contiguous run, so gathering them is a copy
/// (read at a stride of `T` from the plain layout, it was a fifth of a block's time).
struct Phased<const T: usize> {
    /// The planes, and [`LANES`] + 2 more: the lanes past a block's last tile read past its row.
    data: Vec<f32>,
    /// Elements a phase, a padded row and a plane.
    phase: usize,
    row: usize,
    plane: usize,
}

impl<const T: usize> Phased<T> {
    /// `x`'s `planes` planes of side `[h, w]` placed in planes of side `[hp, wp]` at row and column
    /// `pad`, zero elsewhere.
    fn of(x: &[f32], planes: usize, [h, w]: [usize; 2], [hp, wp]: [usize; 2], pad: usize) -> Self {
        assert!(h + pad <= hp && w + pad <= wp && x.len() == planes * h * w);
        let phase = wp.div_ceil(T);
        Self::build(planes, [hp, wp], |p, y, padded, _| {
            let Some(y) = y.checked_sub(pad).filter(|&y| y < h) else {
                return false;
            };
            Self::split(&x[(p * h + y) * w..][..w], pad, phase, padded);
            true
        })
    }

    /// Planes of side `[hp, wp]` whose padded rows `row(plane, y, padded, scratch)` writes in phases
    /// into `padded` (`T * wp.div_ceil(T)` elements), or leaves all zero by returning false. `padded`
    /// is the same buffer for every row of a plane, zero at first: the columns a plane's rows leave
    /// alone stay zero; `scratch` is the task's to use. Each element of the planes is written once (zeroing them first was a pass
    /// over them as long as the copy's, for every layer).
    fn build(
        planes: usize,
        [hp, wp]: [usize; 2],
        row_of: impl Fn(usize, usize, &mut [f32], &mut Vec<f32>) -> bool + Sync,
    ) -> Self {
        let phase = wp.div_ceil(T);
        let (row, extra) = (T * phase, LANES + 2);
        let plane = hp * row;
        let fill = |out: SharedOut| {
            (0..planes).into_par_iter().for_each(|p| {
                let (mut padded, mut scratch) = (vec![0f32; row], Vec::new());
                for y in 0..hp {
                    let dst = out.part(p * plane + y * row, row);
                    // SAFETY: plane p's rows belong to this task alone; each is written once.
                    unsafe {
                        match row_of(p, y, &mut padded, &mut scratch) {
                            true => _ = dst.copy_from(&padded),
                            false => dst.zero(),
                        }
                    }
                }
            });
            // SAFETY: past the planes, no task writes.
            unsafe { out.part(planes * plane, extra).zero() };
        };
        // SAFETY: `fill` writes every element (above).
        let data = unsafe { filled(planes * plane + extra, false, fill) };
        Phased {
            data,
            phase,
            row,
            plane,
        }
    }

    /// Places `line` at column `pad` of a padded row in phases (`phase` elements each), leaving its
    /// other columns as they are. The whole groups of T columns in one loop that the compiler
    /// vectorises (a de-interleave), the partial ones at either end one by one.
    #[inline(always)]
    fn split(line: &[f32], pad: usize, phase: usize, padded: &mut [f32]) {
        let mut put = |c: usize, v: f32| padded[(c % T) * phase + c / T] = v;
        // Columns pad..first and last.. of the padded row are outside whole groups.
        let first = pad.next_multiple_of(T).min(pad + line.len());
        let groups = (pad + line.len() - first) / T;
        let last = first + groups * T;
        for c in (pad..first).chain(last..pad + line.len()) {
            put(c, line[c - pad]);
        }
        let body = &line[first - pad..][..groups * T];
        let mut runs = padded.chunks_exact_mut(phase);
        let mut runs: [&mut [f32]; T] = std::array::from_fn(|_| {
            let run = runs.next().expect("T phases a row");
            &mut run[first / T..][..groups]
        });
        for (j, group) in body.chunks_exact(T).enumerate() {
            for (run, &v) in runs.iter_mut().zip(group) {
                run[j] = v;
            }
        }
    }

    /// The S x S patches of the [`LANES`] tiles from tile column `t0` of plane `p`, whose top row is
    /// padded row `y0`: element (r, c) is padded row `y0 + r`, column `T (t0 + t) + c` of tile t.
    #[inline(always)]
    fn patches(&self, p: usize, y0: usize, t0: usize) -> Patches<'_, T> {
        Patches {
            src: &self.data[p * self.plane + y0 * self.row + t0..],
            row: self.row,
            phase: self.phase,
        }
    }
}

/// The S x S input of [`transform`]: element (r, c), the lanes' values. The inputs and outputs of the
/// transforms are types with methods that are always inlined, not closures: the closures stayed
/// functions of their own, compiled for no vector path (SSE2), a tenth of a 7x7 layer's time.
trait Input<'d> {
    fn at(&self, r: usize, c: usize) -> &'d [f32; LANES];
}

/// Where [`transform`]'s O x O result goes, a row at a time.
trait Output<const O: usize> {
    fn put(&mut self, a: usize, row: &[[f32; LANES]; O]);
}

/// Patches where they are in a [`Phased`] input ([`Phased::patches`]).
struct Patches<'d, const T: usize> {
    src: &'d [f32],
    row: usize,
    phase: usize,
}

impl<'d, const T: usize> Input<'d> for Patches<'d, T> {
    #[inline(always)]
    fn at(&self, r: usize, c: usize) -> &'d [f32; LANES] {
        let at = r * self.row + (c % T) * self.phase + c / T;
        self.src[at..][..LANES].try_into().expect("LANES values")
    }
}

/// An S x S array of lanes, the first [`LANES`] of each `W` read.
struct Grid<'d, const S: usize, const W: usize>(&'d [[[f32; W]; S]; S]);

impl<'d, const S: usize, const W: usize> Input<'d> for Grid<'d, S, W> {
    #[inline(always)]
    fn at(&self, r: usize, c: usize) -> &'d [f32; LANES] {
        self.0[r][c][..LANES].try_into().expect("LANES values")
    }
}

/// Input channel `ci`'s rows of a block's V, `V[point][ci][tile]` ([`Tiles::inputs`]).
struct VRows<'v, const S: usize> {
    v: &'v mut [f32],
    cin: usize,
    ci: usize,
}

impl<const S: usize> Output<S> for VRows<'_, S> {
    #[inline(always)]
    fn put(&mut self, a: usize, row: &[[f32; LANES]; S]) {
        for (b, lanes) in row.iter().enumerate() {
            self.v[((a * S + b) * self.cin + self.ci) * LANES..][..LANES].copy_from_slice(lanes);
        }
    }
}

/// `R d R^T` lane by lane, where `rows(z) = R z` (O x S) and `d.at(r, c)` is row r, column c of the
/// S x S input (the lanes' values): down each column, then along each row; `out.put(a, row)` takes
/// row a of the O x O result. The input is read where it is and each result row handed over as
/// made: copies of whole arrays in and out were a fifth of a block's time.
#[inline(always)]
fn transform<'d, const S: usize, const O: usize>(
    d: &impl Input<'d>,
    rows: impl Fn([f32; S]) -> [f32; O],
    out: &mut impl Output<O>,
) {
    // Both stages write every element before anything reads it: left unzeroed, as zeroing them was a
    // `memset` call a channel (3% of a batch-1 pass).
    let mut half = [[[MaybeUninit::<f32>::uninit(); LANES]; S]; O];
    #[allow(clippy::needless_range_loop)] // lane l of d's columns and of half
    for c in 0..S {
        for l in 0..LANES {
            let mut z = [0f32; S];
            for (r, z) in z.iter_mut().enumerate() {
                *z = d.at(r, c)[l];
            }
            for (a, v) in rows(z).into_iter().enumerate() {
                half[a][c][l] = MaybeUninit::new(v);
            }
        }
    }
    // SAFETY: the loops above wrote every (a, c, l); MaybeUninit<f32> has f32's layout.
    let half = unsafe { &*(&half as *const _ as *const [[[f32; LANES]; S]; O]) };
    for (a, row) in half.iter().enumerate() {
        let mut done = [[MaybeUninit::<f32>::uninit(); LANES]; O];
        for l in 0..LANES {
            let mut z = [0f32; S];
            for (c, z) in z.iter_mut().enumerate() {
                *z = row[c][l];
            }
            for (b, v) in rows(z).into_iter().enumerate() {
                done[b][l] = MaybeUninit::new(v);
            }
        }
        // SAFETY: the loop above wrote every (b, l).
        let done = unsafe { &*(&done as *const _ as *const [[f32; LANES]; O]) };
        out.put(a, done);
    }
}

/// What every block of one forward call reads and writes.
struct Job<'a, const T: usize, const S: usize> {
    tiles: &'a Tiles<'a, T, S>,
    /// U[point][ci][co].
    u: &'a [f32],
    out: SharedOut,
    epilogue: Option<Epilogue<'a>>,
}

/// One block of a scheme's layer on a path ([`block_with`] through `simd::per_path`).
type Block<const T: usize, const S: usize> = fn(Path, &Job<T, S>, usize, &mut [f32], &mut [f32]);

/// The layer of `tiles` by the transformed weights `u`, then `epilogue`, in blocks of tiles.
fn run<const T: usize, const S: usize>(
    path: Path,
    tiles: Tiles<T, S>,
    u: &[f32],
    epilogue: Option<Epilogue>,
    block: Block<T, S>,
) -> Vec<f32> {
    let g = tiles.g;
    if let Some(ep) = epilogue {
        ep.check(g.cout);
    }
    let fill = |out: SharedOut| {
        let job = Job {
            tiles: &tiles,
            u,
            out,
            epilogue,
        };
        (0..tiles.blocks()).into_par_iter().for_each(|b| {
            with_scratch(
                S * S * g.cin * LANES,
                S * S * panelled(g.cout) * LANES,
                |v, m| block(path, &job, b, v, m),
            )
        });
    };
    // SAFETY: the tiles cover every output position, and `block` writes each one of its tiles.
    unsafe { filled(g.output_len(), false, fill) }
}

simd::per_path!(fn block43(job: &Job<TILE, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) => block_f43);

#[inline(always)]
fn block_f43<F: Product>(job: &Job<TILE, SIDE>, b: usize, v: &mut [f32], m: &mut [f32]) {
    block_with::<F, Points<TILE>, TILE, SIDE>(job, b, v, m)
}

simd::per_path!(fn grad43(job: &GradJob<TILE, SIDE>, blocks: Range<usize>, s: &mut GradScratch) => grad_f43);

#[inline(always)]
fn grad_f43<F: Product>(job: &GradJob<TILE, SIDE>, blocks: Range<usize>, s: &mut GradScratch) {
    grad::blocks_with::<F, Points<TILE>, TILE, SIDE>(job, blocks, s)
}

/// One block of tiles: transform its inputs into `v`, multiply into `m`, transform back into the output.
#[inline(always)]
fn block_with<F: Product, W: Scheme<T, S>, const T: usize, const S: usize>(
    job: &Job<T, S>,
    b: usize,
    v: &mut [f32],
    m: &mut [f32],
) {
    let g = job.tiles.g;
    let (cin, cout, cp) = (g.cin, g.cout, panelled(g.cout));
    let segments = job.tiles.block(b);
    job.tiles.inputs::<W>(&segments, v);
    // The S x S products, M[point][co][tile] = sum over ci of U[point][ci][co] V[point][ci][tile].
    for p in 0..S * S {
        let sources = Sources {
            v: &v[p * cin * LANES..][..cin * LANES],
            starts: &[0],
            depth: cin,
            stride: LANES,
        };
        let up = &job.u[p * cin * cp..][..cin * cp];
        products::<F>(up, sources, &mut m[p * cp * LANES..][..cp * LANES]);
    }
    let place = Place {
        out: job.out,
        epilogue: job.epilogue,
        cout,
        sides: [g.oh, g.ow],
        segments: &segments,
    };
    place.tiles::<F, T, S>(m, cp, W::output_rows);
}

/// One point's products for every output channel: `m[co][tile]` (panels x ROWS x LANES) from `u`
/// (panels of rows x [`ROWS`], [`transform_weights`]).
#[inline(always)]
fn products<F: Product>(u: &[f32], v: Sources, m: &mut [f32]) {
    let panels = m.len() / (ROWS * LANES);
    let panel = u.len() / panels;
    for (up, out) in u.chunks_exact(panel).zip(m.chunks_exact_mut(ROWS * LANES)) {
        F::product(up, v, out);
    }
}

/// `c` output channels rounded up to whole panels of [`ROWS`].
fn panelled(c: usize) -> usize {
    c.next_multiple_of(ROWS)
}

/// Where a block's output tiles go: the output channels and sides, and the block's segments.
struct Place<'a> {
    out: SharedOut,
    epilogue: Option<Epilogue<'a>>,
    cout: usize,
    sides: [usize; 2],
    segments: &'a [Segment],
}

impl Place<'_> {
    /// The output transform `A^T M A` (`rows(z) = A^T z`) of each channel's T x T tiles, from their
    /// S x S points in `m` (`M[point][co][tile]`, `cp` channels a point), with the epilogue, written
    /// into the output rows and columns inside it.
    #[inline(always)]
    fn tiles<F: Product, const T: usize, const S: usize>(
        &self,
        m: &[f32],
        cp: usize,
        rows: impl Fn([f32; S]) -> [f32; T] + Copy,
    ) {
        for co in 0..self.cout {
            let (k, shift, relu) = match self.epilogue {
                Some(ep) => (ep.scale.map_or(1.0, |s| s[co]), ep.shift[co], ep.relu),
                None => (1.0, 0.0, false),
            };
            let points = Products::<S> { m, cp, co };
            let mut lines = Lines::<F, T> {
                place: self,
                co,
                k,
                shift,
                relu,
                path: PhantomData,
            };
            transform(&points, rows, &mut lines);
        }
    }
}

/// Output channel `co`'s S x S points of a block's M (`M[point][co][tile]`, `cp` channels a point).
struct Products<'m, const S: usize> {
    m: &'m [f32],
    cp: usize,
    co: usize,
}

impl<'m, const S: usize> Input<'m> for Products<'m, S> {
    #[inline(always)]
    fn at(&self, r: usize, c: usize) -> &'m [f32; LANES] {
        let at = ((r * S + c) * self.cp + self.co) * LANES;
        self.m[at..][..LANES].try_into().expect("LANES values")
    }
}

/// Output channel `co`'s rows of a block's tiles, with the epilogue's scale, shift and ReLU.
struct Lines<'p, F, const T: usize> {
    place: &'p Place<'p>,
    co: usize,
    k: f32,
    shift: f32,
    relu: bool,
    path: PhantomData<F>,
}

impl<F: Product, const T: usize> Output<T> for Lines<'_, F, T> {
    /// Row i of the block's tiles: interleaved (tile by tile, each tile's T values in a row), then
    /// each segment's run written into its tile row.
    #[inline(always)]
    fn put(&mut self, i: usize, row: &[[f32; LANES]; T]) {
        #[cfg(target_arch = "x86_64")]
        if F::FMA && T <= 8 {
            // SAFETY: `Fused` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers,
            // on a CPU that has AVX2 and FMA.
            let tiles = unsafe { avx2::interleave(row, self.k, self.shift, self.relu) };
            self.runs(i, |run, out| {
                // SAFETY: as above; `out` is this block's alone (`runs`).
                unsafe { avx2::store::<T>(&tiles[run], out) }
            });
            return;
        }
        let mut line = [[0f32; T]; LANES];
        for (j, lanes) in row.iter().enumerate() {
            for (t, &v) in lanes.iter().enumerate() {
                let v = v * self.k + self.shift;
                line[t][j] = if self.relu { v.max(0.0) } else { v };
            }
        }
        self.runs(i, |run, out| {
            let width = out.len;
            // SAFETY: `out` is this block's alone, inside the output (`copy_from` checks).
            unsafe { out.copy_from(&line[run][..].as_flattened()[..width]) };
        });
    }
}

impl<F, const T: usize> Lines<'_, F, T> {
    /// `write(lanes, out)` for each segment that row i of the block's tiles reaches inside the
    /// output: the segment's lanes, and the positions of its output row they fill (`out.len` of
    /// them, fewer than `lanes.len() * T` at the right edge), which belong to this block alone.
    #[inline(always)]
    fn runs(&self, i: usize, mut write: impl FnMut(Range<usize>, SharedOut)) {
        let place = self.place;
        let [oh, ow] = place.sides;
        for seg in place.segments {
            let oy = seg.ty * T + i;
            if oy >= oh {
                continue;
            }
            let at = ((seg.image * place.cout + self.co) * oh + oy) * ow + seg.tx0 * T;
            let lanes = seg.lane..seg.lane + seg.count;
            write(lanes, place.out.part(at, seg.columns::<T>(ow)));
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

/// A^T z at the points of [`Points`]: row j is the points' j-th powers (1, 1, -1, 2^j, -2^j for odd j),
/// the last row also takes infinity's coefficient (Lavin and Gray's A^T for F(4, 3) at T = 4).
#[inline(always)]
fn output_rows<const T: usize>([z0, z1, z2, z3, z4, z5]: [f32; SIDE]) -> [f32; T] {
    std::array::from_fn(|j| {
        let scale = (1u32 << j) as f32;
        let row = match j {
            0 => z0 + z1 + z2 + z3 + z4,
            _ if j % 2 == 1 => z1 - z2 + scale * (z3 - z4),
            _ => z1 + z2 + scale * (z3 + z4),
        };
        if j == T - 1 {
            row + z5
        } else {
            row
        }
    })
}

/// The product kernel of a path: `out[r][tile] = sum over (s, ci) of u[s * depth + ci][r]
/// v[starts[s] + ci * stride + tile]` for one panel of [`ROWS`] output channels (u: rows x ROWS, out:
/// ROWS x LANES), the accumulators in registers. The F(4x4, 3x3) blocks have one source of `cin` rows
/// `LANES` apart; [`large`] sums the sub-kernels' sources, each a window of its transformed tile rows.
trait Product: simd::Arith {
    fn product(u: &[f32], v: Sources, out: &mut [f32]);
}

/// Where a product's right-hand rows are: row `s * depth + ci` is `v[starts[s] + ci * stride..]`.
#[derive(Clone, Copy)]
struct Sources<'a> {
    v: &'a [f32],
    starts: &'a [usize],
    depth: usize,
    stride: usize,
}

impl Sources<'_> {
    /// Panics unless every row, and the panel's rows, are in bounds.
    #[inline(always)]
    fn check(&self, u: &[f32], out: &[f32]) {
        let rows = self.starts.len() * self.depth;
        assert!(rows > 0 && u.len() == rows * ROWS && out.len() >= ROWS * LANES);
        let last = (self.depth - 1) * self.stride + LANES;
        assert!(self.starts.iter().all(|&s| s + last <= self.v.len()));
    }
}

impl Product for Separate {
    #[inline(always)]
    fn product(u: &[f32], v: Sources, out: &mut [f32]) {
        v.check(u, out);
        let mut acc = [[0f32; LANES]; ROWS];
        let mut weights = u.chunks_exact(ROWS);
        for &start in v.starts {
            for ci in 0..v.depth {
                let vr = &v.v[start + ci * v.stride..][..LANES];
                let ur = weights.next().expect("a row of weights a row of v");
                for r in 0..ROWS {
                    for l in 0..LANES {
                        acc[r][l] += ur[r] * vr[l];
                    }
                }
            }
        }
        out[..ROWS * LANES].copy_from_slice(acc.as_flattened());
    }
}

impl Product for Fused {
    #[inline(always)]
    fn product(u: &[f32], v: Sources, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Fused` kernels run only inside `simd::per_path`'s AVX2 and AVX-512 wrappers, on a
        // CPU that has AVX2 and FMA.
        unsafe {
            product_fma(u, v, out)
        }
        #[cfg(not(target_arch = "x86_64"))]
        Separate::product(u, v, out)
    }
}

/// [`Product`] in AVX2 and FMA: two 8-wide accumulators a row, one broadcast weight each, the panel
/// read in order.
///
/// # Safety
/// The CPU must have AVX2 and FMA. Not a `#[target_feature]` function, so that it is always inlined
/// into its callers, which are (`simd::per_path`): left to the inliner, it stayed a call of its own
/// in the larger blocks.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn product_fma(u: &[f32], v: Sources, out: &mut [f32]) {
    use std::arch::x86_64::*;
    v.check(u, out);
    let mut acc = [[_mm256_setzero_ps(); 2]; ROWS];
    // SAFETY: every index is in bounds (checked above).
    unsafe {
        let mut up = u.as_ptr();
        for &start in v.starts {
            let mut vp = v.v.as_ptr().add(start);
            for _ in 0..v.depth {
                let v0 = _mm256_loadu_ps(vp);
                let v1 = _mm256_loadu_ps(vp.add(8));
                for (r, a) in acc.iter_mut().enumerate() {
                    let s = _mm256_broadcast_ss(&*up.add(r));
                    a[0] = _mm256_fmadd_ps(s, v0, a[0]);
                    a[1] = _mm256_fmadd_ps(s, v1, a[1]);
                }
                // Past the last row this points beyond the slice, unread.
                vp = vp.wrapping_add(v.stride);
                up = up.wrapping_add(ROWS);
            }
        }
        let op = out.as_mut_ptr();
        for (r, a) in acc.iter().enumerate() {
            _mm256_storeu_ps(op.add(r * LANES), a[0]);
            _mm256_storeu_ps(op.add(r * LANES + 8), a[1]);
        }
    }
}
