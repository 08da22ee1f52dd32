//! Convolution arithmetic on plain `f32` slices (NCHW, contiguous): the forward pass, the input gradient
//! and the weight gradient of a 2-D convolution with stride, padding, dilation and groups. A transposed
//! convolution is the input gradient of the convolution with the same weights, so the three functions
//! serve it too (see `ops`).
//!
//! Dense groups are lowered to stride-1 taps (`Lowered`): a stride-s input is split into its s x s
//! phases, so that every row of the im2col matrix is a run of contiguous copies, and each tile of it goes
//! through one GEMM (the `gemm` crate, the one candle itself calls). Tiles are whole output rows where
//! their width suits the GEMM, else runs of positions of a width it runs fast (`gemm_width`); a
//! stride-1 layer with a tall kernel builds no tiles at all (`banded`). The input gradient is, for each
//! input phase, the same lowering of the output gradient with the taps that reach that phase: one GEMM
//! writes each input element, with no col2im scatter-add. The weight gradient is computed transposed
//! (the shape the GEMM runs fastest) and transposed back once. 1x1 stride-1 convolutions skip im2col.
//! Depthwise convolutions (one input and one output channel a group) use a direct kernel over the taps,
//! whose inner loops run over contiguous output rows (planes in parallel). Dense convolutions take the
//! images in turn and the im2col tiles of an image in parallel (cache-sized, a multiple of the threads
//! in number, in per-thread scratch buffers), each with a sequential GEMM; 1x1 convolutions use the
//! GEMM's own parallelism. Stride-1 layers of 16 channels or more with a 3x3 kernel (padding 1) or a
//! square one of 5x5 and up go to [`winograd`] instead (forward and input gradient; their weight
//! gradient stays here), and so do the forward passes of stride-2 layers with 7x7 or 8x8 kernels. Outputs that the GEMMs write in full are not zeroed first. Every reduction runs
//! in a fixed order, so results do not depend on the thread count's scheduling (resumed runs stay bitwise
//! equal to straight ones).

use super::simd::Path;
use gemm::Parallelism;
use rayon::prelude::*;
use std::borrow::Cow;
use std::cell::RefCell;
use std::mem::MaybeUninit;
use std::ops::Range;

mod banded;
pub mod winograd;

/// Shape of one convolution: input (batch, cin, h, w), weight (cout, cin / groups, kh, kw), output
/// (batch, cout, oh, ow).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    pub batch: usize,
    pub cin: usize,
    pub cout: usize,
    pub h: usize,
    pub w: usize,
    pub oh: usize,
    pub ow: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub groups: usize,
}

impl ConvGeom {
    /// The geometry of a convolution of an input of the given size; `None` when the kernel does not fit.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        [batch, cin, h, w]: [usize; 4],
        [cout, cin_g, kh, kw]: [usize; 4],
        stride: usize,
        pad: usize,
        dil: usize,
        groups: usize,
    ) -> Option<Self> {
        if groups == 0 || cin != cin_g * groups || cout % groups != 0 || stride == 0 {
            return None;
        }
        let span = |n: usize, k: usize| (n + 2 * pad).checked_sub(dil * (k - 1) + 1);
        let (sh, sw) = (span(h, kh)?, span(w, kw)?);
        Some(ConvGeom {
            batch,
            cin,
            cout,
            h,
            w,
            oh: sh / stride + 1,
            ow: sw / stride + 1,
            kh,
            kw,
            stride,
            pad,
            dil,
            groups,
        })
    }

    /// The layer's shape in a few characters: `16->32 7x7/2 @224` (stride after the slash when not 1,
    /// `dw` for depthwise, `g4` for other grouped layers, `b8` when the batch is not 1).
    pub fn describe(&self) -> String {
        let mut s = format!("{}->{} {}x{}", self.cin, self.cout, self.kh, self.kw);
        if self.stride != 1 {
            s += &format!("/{}", self.stride);
        }
        if self.depthwise() {
            s += " dw";
        } else if self.groups > 1 {
            s += &format!(" g{}", self.groups);
        }
        s += &format!(" @{}", self.h);
        if self.batch != 1 {
            s += &format!(" b{}", self.batch);
        }
        s
    }

    fn cin_g(&self) -> usize {
        self.cin / self.groups
    }
    fn cout_g(&self) -> usize {
        self.cout / self.groups
    }
    /// Rows of the im2col matrix of one group.
    fn k_g(&self) -> usize {
        self.cin_g() * self.kh * self.kw
    }
    fn in_plane(&self) -> usize {
        self.h * self.w
    }
    fn out_plane(&self) -> usize {
        self.oh * self.ow
    }
    pub fn input_len(&self) -> usize {
        self.batch * self.cin * self.in_plane()
    }
    pub fn output_len(&self) -> usize {
        self.batch * self.cout * self.out_plane()
    }
    pub fn weight_len(&self) -> usize {
        self.cout * self.k_g()
    }
    fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == 1 && self.pad == 0
    }
    fn depthwise(&self) -> bool {
        self.groups > 1 && self.groups == self.cin && self.cin == self.cout
    }

    /// Calls `f(oy, iy, lo, hi, x0)` for every output row `oy` in `rows` whose tap row `i` falls inside
    /// the input (input row `iy`), with the output columns `lo..hi` whose tap column `j` does, at input
    /// column `ox * stride + x0`. Output positions not visited read zero padding.
    fn taps(
        &self,
        i: usize,
        j: usize,
        rows: Range<usize>,
        mut f: impl FnMut(usize, usize, usize, usize, isize),
    ) {
        let x0 = (j * self.dil) as isize - self.pad as isize;
        let s = self.stride as isize;
        let lo = if x0 < 0 { (-x0 + s - 1) / s } else { 0 } as usize;
        let hi = if x0 >= self.w as isize {
            0
        } else {
            (((self.w as isize - 1 - x0) / s + 1) as usize).min(self.ow)
        };
        if lo >= hi {
            return;
        }
        for oy in rows {
            let iy = (oy * self.stride + i * self.dil) as isize - self.pad as isize;
            if iy >= 0 && iy < self.h as isize {
                f(oy, iy as usize, lo, hi, x0);
            }
        }
    }
}

/// Columns of an im2col tile: the tile of a 7x7 convolution of 32 channels then takes about 6 MB, and
/// the GEMM still sees long rows.
const TILE_COLUMNS: usize = 1024;
/// Elements of an im2col tile: 1 MiB of f32.
const TILE_ELEMENTS: usize = 256 * 1024;

/// The weight gradient's tiles are a multiple of this in number, for any pool size: its partial sums,
/// and so the trained weights, are the same on 1, 2, 4 or 8 threads (a reproduction's stages run with
/// whatever threads their job has).
const REDUCTION_SHARES: usize = 8;

fn threads() -> usize {
    rayon::current_num_threads()
}

/// GEMM parallelism where a whole GEMM is the unit of work (1x1 convolutions).
fn gemm_parallelism() -> Parallelism {
    parallelism(threads())
}

/// The GEMM's own parallelism over `threads` threads (0 or 1: sequential).
fn parallelism(threads: usize) -> Parallelism {
    match threads {
        0 | 1 => Parallelism::None,
        n => Parallelism::Rayon(n),
    }
}

/// Matrix view: element (r, c) at `ptr[r * rs + c * cs]`.
#[derive(Clone, Copy)]
struct Mat {
    ptr: *const f32,
    rs: isize,
    cs: isize,
}

// SAFETY: a read-only view of a slice that outlives every use of the view.
unsafe impl Send for Mat {}
unsafe impl Sync for Mat {}

impl Mat {
    /// Row-major with row stride `rs`.
    fn rows(s: &[f32], rs: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: rs as isize,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix with row stride `rs`.
    fn transposed(s: &[f32], rs: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: 1,
            cs: rs as isize,
        }
    }
}

/// `dst (m x n, row stride dst_rs) (+)= a (m x k) * b (k x n)`.
#[allow(clippy::too_many_arguments)]
fn matmul(
    dst: SharedOut,
    dst_rs: usize,
    accumulate: bool,
    [m, n, k]: [usize; 3],
    a: Mat,
    b: Mat,
    par: Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len >= (m - 1) * dst_rs + n);
    assert!(
        dst.init || !accumulate,
        "a GEMM accumulates onto unwritten memory"
    );
    // SAFETY: `dst` holds the m x n block at its strides (checked above), and the GEMM writes it
    // without reading it unless it is initialised (ditto); the callers size `a` and `b` for their
    // strides and shapes, and give disjoint blocks to concurrent calls.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.ptr,
            1,
            dst_rs as isize,
            accumulate,
            a.ptr,
            a.cs,
            a.rs,
            b.ptr,
            b.cs,
            b.rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// `c (m x n) = a (m x k) * b (k x n)`, all dense and row-major, on `threads` threads (1: the GEMM's
/// sequential path): the product every tile of the kernels computes, for measuring it
/// (`bench::gemm_rate`).
pub fn dense_matmul(c: &mut [f32], a: &[f32], b: &[f32], [m, n, k]: [usize; 3], threads: usize) {
    matmul_of(
        c,
        [m, n, k],
        Operand::Rows(a),
        Operand::Rows(b),
        false,
        threads,
    );
}

/// A GEMM operand: a row-major slice of the matrix, or of its transpose.
#[derive(Debug, Clone, Copy)]
pub enum Operand<'a> {
    Rows(&'a [f32]),
    Transposed(&'a [f32]),
}

impl Operand<'_> {
    /// The view of the `rows x cols` matrix.
    fn mat(self, rows: usize, cols: usize) -> Mat {
        match self {
            Operand::Rows(s) => {
                assert!(s.len() >= rows * cols);
                Mat::rows(s, cols)
            }
            Operand::Transposed(s) => {
                assert!(s.len() >= rows * cols);
                Mat::transposed(s, rows)
            }
        }
    }
}

/// `c (m x n, row-major) = a (m x k) * b (k x n)`, or `+=` with `accumulate`, on `threads` threads.
pub fn matmul_of(
    c: &mut [f32],
    [m, n, k]: [usize; 3],
    a: Operand,
    b: Operand,
    accumulate: bool,
    threads: usize,
) {
    assert!(c.len() >= m * n);
    let (a, b) = (a.mat(m, k), b.mat(k, n));
    matmul(
        SharedOut::new(c),
        n,
        accumulate,
        [m, n, k],
        a,
        b,
        parallelism(threads),
    );
}

/// The planes an im2col tile is read from: `count` contiguous planes of `h x w`.
struct Planes<'a> {
    data: Cow<'a, [f32]>,
    h: usize,
    w: usize,
}

impl Planes<'_> {
    fn plane(&self, p: usize) -> &[f32] {
        &self.data[p * self.h * self.w..(p + 1) * self.h * self.w]
    }

    /// Writes to `out` the elements (iy, x + row.dx) of `row`'s plane for x in `xs`, zero where
    /// they fall outside the plane.
    fn read(&self, row: &Row, iy: isize, xs: Range<usize>, out: &mut [f32]) {
        let (h, w) = (self.h as isize, self.w as isize);
        let lo = (-row.dx).clamp(xs.start as isize, xs.end as isize) as usize;
        let hi = (w - row.dx).clamp(lo as isize, xs.end as isize) as usize;
        if iy < 0 || iy >= h || lo == hi {
            out.fill(0.0);
            return;
        }
        out[..lo - xs.start].fill(0.0);
        out[hi - xs.start..].fill(0.0);
        let start = (iy * w + lo as isize + row.dx) as usize;
        let plane = self.plane(row.plane);
        out[lo - xs.start..hi - xs.start].copy_from_slice(&plane[start..start + hi - lo]);
    }
}

/// One row of an im2col matrix: the plane it reads and where, relative to the output position
/// (Y, X), its element lies: (Y + dy, X + dx), zero outside the plane.
#[derive(Debug, Clone, Copy)]
struct Row {
    plane: usize,
    dy: isize,
    dx: isize,
}

/// A convolution lowered to stride-1 taps: every row of its im2col matrix reads whole runs of one
/// plane, so building a tile is a sequence of contiguous copies. The output grid is `gh x gw`, tiled
/// as a [`Cut`] says.
struct Lowered<'a> {
    src: Planes<'a>,
    rows: Vec<Row>,
    gh: usize,
    gw: usize,
}

/// How a lowering's output grid is cut into im2col tiles: each tile is a run of output positions
/// (row-major over the grid), and every tile but the last has the same width.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cut {
    /// Whole grid rows, for products that are placed row by row (a strided input gradient) and
    /// for the weight gradient, whose partial sums per tile must stay few.
    Rows,
    /// Runs of a width the GEMM runs fast ([`gemm_width`]), across rows where they must, for
    /// products written straight into the output.
    Columns,
}

/// The least product width of at least `n` columns that the `gemm` crate runs at full speed: a
/// multiple of 16 and not of 256. Other widths run much slower (`examples/gemm_widths.rs`, one thread
/// on an AVX2 machine: 32 outputs from 2,592 im2col rows at 72 GFLOP/s for 225 columns, one row of
/// GR-ConvNet's last layer, against 86-88 for 224 and 88 for 240; 32 outputs from 512 rows at 79-80 for
/// 256 columns against 93 for 240; 16 from 147 at 51-53 for 1,024 against 88-89 for 1,008).
fn gemm_width(n: usize) -> usize {
    let sixteens = n.div_ceil(16).max(1);
    16 * if sixteens.is_multiple_of(16) {
        sixteens + 1
    } else {
        sixteens
    }
}

/// The parts of grid rows (row, columns) that the run of output positions `positions` covers on a
/// grid `gw` wide, in order.
fn segments(positions: Range<usize>, gw: usize) -> impl Iterator<Item = (usize, Range<usize>)> {
    let first = positions.start / gw;
    let end = if positions.is_empty() {
        first
    } else {
        positions.end.div_ceil(gw)
    };
    (first..end).map(move |y| {
        let x0 = if y == first { positions.start % gw } else { 0 };
        let x1 = gw.min(positions.end - y * gw);
        (y, x0..x1)
    })
}

/// Runs `f` with this thread's scratch buffers of `first` and `second` elements. They live as long
/// as the thread, so a convolution call zeroes no tile memory (the callers write every element of
/// the parts they read); a nested call (none is expected) gets fresh buffers.
fn with_scratch<R>(first: usize, second: usize, f: impl FnOnce(&mut [f32], &mut [f32]) -> R) -> R {
    thread_local! {
        static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
    }
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut bufs) => {
            let (a, b) = &mut *bufs;
            if a.len() < first {
                a.resize(first, 0.0);
            }
            if b.len() < second {
                b.resize(second, 0.0);
            }
            f(&mut a[..first], &mut b[..second])
        }
        Err(_) => f(&mut vec![0f32; first], &mut vec![0f32; second]),
    })
}

impl Lowered<'_> {
    /// The output positions of the grid.
    fn positions(&self) -> usize {
        self.gh * self.gw
    }

    /// Columns per tile: at most [`TILE_COLUMNS`] and about [`TILE_ELEMENTS`] elements, so that the
    /// tile the GEMM reads stays in the core's cache; and as many tiles as a multiple of the threads,
    /// of near-equal size (56 rows in tiles of at most 8 made 7 tiles, one thread's share a third more
    /// than the other's; now 8 tiles of 7). `Cut::Rows` takes whole grid rows; `Cut::Columns` a
    /// [`gemm_width`].
    fn tile_width(&self, cut: Cut) -> usize {
        self.tile_width_over(cut, threads())
    }

    /// [`Self::tile_width`] with tiles a multiple of `shares` in number.
    fn tile_width_over(&self, cut: Cut, shares: usize) -> usize {
        let most = (TILE_ELEMENTS / self.rows.len().max(1)).min(TILE_COLUMNS);
        match cut {
            Cut::Rows => {
                let most = (most / self.gw.max(1)).clamp(1, self.gh.max(1));
                let tiles = self.gh.div_ceil(most).next_multiple_of(shares);
                self.gh.div_ceil(tiles).max(1) * self.gw
            }
            Cut::Columns => {
                let tiles = self
                    .positions()
                    .div_ceil(most.max(16))
                    .next_multiple_of(shares);
                gemm_width(self.positions().div_ceil(tiles))
            }
        }
    }

    /// The cut for products the GEMM writes whole (all but the weight gradient's): whole rows where
    /// their width suits the GEMM (a multiple of 8 and not of 256, as every layer of the paper's
    /// network at 224 x 224 has), else [`Cut::Columns`].
    fn product_cut(&self) -> Cut {
        let rows = self.tile_width(Cut::Rows);
        if rows.is_multiple_of(8) && !rows.is_multiple_of(256) {
            Cut::Rows
        } else {
            Cut::Columns
        }
    }

    /// The tiles, as ranges of output positions.
    fn tiles(&self, cut: Cut) -> Vec<Range<usize>> {
        self.tiles_of(self.tile_width(cut))
    }

    /// The tiles of width `t`.
    fn tiles_of(&self, t: usize) -> Vec<Range<usize>> {
        let n = self.positions();
        (0..n.div_ceil(t))
            .map(|k| k * t..((k + 1) * t).min(n))
            .collect()
    }

    /// The im2col tile (rows x positions.len()) of the output positions `positions`. Each element is
    /// written once.
    fn im2col(&self, positions: Range<usize>, col: &mut [f32]) {
        let (gw, h, w) = (self.gw, self.src.h as isize, self.src.w as isize);
        let width = positions.len();
        let whole_rows = positions.start.is_multiple_of(gw) && width.is_multiple_of(gw);
        let ys = positions.start / gw..positions.end / gw;
        for (row, out) in self.rows.iter().zip(col.chunks_mut(width)) {
            // The grid columns whose tap falls inside the plane.
            let lo = (-row.dx).clamp(0, gw as isize) as usize;
            let hi = (w - row.dx).clamp(lo as isize, gw as isize) as usize;
            let (iy0, iy1) = (ys.start as isize + row.dy, ys.end as isize + row.dy);
            if whole_rows && w == gw as isize && iy0 >= 0 && iy1 <= h && lo < hi {
                // The plane is as wide as the grid and every row is inside it: the tile's rows are
                // one run of the plane shifted by dx (one copy, not one a row), whose columns
                // outside lo..hi (wrapped around from the next or previous row) are then zeroed.
                let plane = self.src.plane(row.plane);
                let start = iy0 * w + row.dx;
                let (a, b) = (
                    start.max(0),
                    (start + width as isize).min(plane.len() as isize),
                );
                let (a0, b0) = ((a - start) as usize, (b - start) as usize);
                out[a0..b0].copy_from_slice(&plane[a as usize..b as usize]);
                out[..a0].fill(0.0);
                out[b0..].fill(0.0);
                for o in out.chunks_mut(gw) {
                    o[..lo].fill(0.0);
                    o[hi..].fill(0.0);
                }
                continue;
            }
            let mut at = 0;
            for (y, xs) in segments(positions.clone(), gw) {
                let o = &mut out[at..at + xs.len()];
                at += xs.len();
                self.src.read(row, y as isize + row.dy, xs, o);
            }
        }
    }
}

/// Splits a tap offset `r = s * div + rem` (0 <= rem < s).
fn split(r: isize, s: usize) -> (usize, isize) {
    let s = s as isize;
    (r.rem_euclid(s) as usize, r.div_euclid(s))
}

/// The offset of tap `i` from the output position times the stride, in input pixels.
fn tap_offset(g: &ConvGeom, i: usize) -> isize {
    (i * g.dil) as isize - g.pad as isize
}

/// The input of one image and group lowered for the forward pass and the weight gradient. A stride-s
/// convolution reads input (s Y + r, s X + q) for output (Y, X) and tap offsets (r, q); with the input
/// split into its s x s phases (rows = py, columns = px mod s, each a plane of its own) that element
/// is (Y + r div s, X + q div s) of phase (r mod s, q mod s): a stride-1 tap. Stride 1 reads the
/// planes themselves. The rows come in the weights' order (channel, tap row, tap column).
fn lower_input<'a>(g: &ConvGeom, xs: &'a [f32]) -> Lowered<'a> {
    let s = g.stride;
    let src = if s == 1 {
        Planes {
            data: Cow::Borrowed(xs),
            h: g.h,
            w: g.w,
        }
    } else {
        let (ph, pw) = (g.h.div_ceil(s), g.w.div_ceil(s));
        let mut data = vec![0f32; g.cin_g() * s * s * ph * pw];
        data.par_chunks_mut(ph * pw)
            .enumerate()
            .for_each(|(p, out)| {
                let (c, py, px) = (p / (s * s), p % (s * s) / s, p % s);
                let plane = &xs[c * g.in_plane()..(c + 1) * g.in_plane()];
                for (y, o) in (py..g.h).step_by(s).zip(out.chunks_mut(pw)) {
                    let line = &plane[y * g.w..(y + 1) * g.w];
                    for (o, v) in o.iter_mut().zip(line[px..].iter().step_by(s)) {
                        *o = *v;
                    }
                }
            });
        Planes {
            data: Cow::Owned(data),
            h: ph,
            w: pw,
        }
    };
    let mut rows = Vec::with_capacity(g.k_g());
    for c in 0..g.cin_g() {
        for i in 0..g.kh {
            for j in 0..g.kw {
                let ((py, dy), (px, dx)) = (split(tap_offset(g, i), s), split(tap_offset(g, j), s));
                rows.push(Row {
                    plane: (c * s + py) * s + px,
                    dy,
                    dx,
                });
            }
        }
    }
    Lowered {
        src,
        rows,
        gh: g.oh,
        gw: g.ow,
    }
}

/// The output gradient of one image and group lowered for the input gradient of phase (py, px) (the
/// input positions (s Y + py, s X + px)): input (s Y + py) meets output oy through tap i when
/// s oy + r_i = s Y + py, that is for the taps with r_i mod s = py, at oy = Y - r_i div s. Returns
/// the lowering and the matching weights (cin_g x rows, row-major), or `None` when no tap reaches the
/// phase or the phase is empty.
fn lower_output_grad<'a>(
    g: &ConvGeom,
    dys: &'a [f32],
    wg: &[f32],
    (py, px): (usize, usize),
) -> Option<(Lowered<'a>, Vec<f32>)> {
    let s = g.stride;
    let (gh, gw) = (
        g.h.saturating_sub(py).div_ceil(s),
        g.w.saturating_sub(px).div_ceil(s),
    );
    let (ti, tj) = (reaching_taps(g, g.kh, py), reaching_taps(g, g.kw, px));
    if ti.is_empty() || tj.is_empty() || gh == 0 || gw == 0 {
        return None;
    }
    let mut rows = Vec::with_capacity(g.cout_g() * ti.len() * tj.len());
    let mut taps = Vec::with_capacity(rows.capacity());
    for co in 0..g.cout_g() {
        for &(i, dy) in &ti {
            for &(j, dx) in &tj {
                rows.push(Row { plane: co, dy, dx });
                taps.push(co * g.k_g() + i * g.kw + j);
            }
        }
    }
    let kk = g.kh * g.kw;
    let weights = (0..g.cin_g())
        .flat_map(|c| taps.iter().map(move |&t| wg[t + c * kk]))
        .collect();
    let src = Planes {
        data: Cow::Borrowed(dys),
        h: g.oh,
        w: g.ow,
    };
    Some((Lowered { src, rows, gh, gw }, weights))
}

/// The taps among `0..n` (of one kernel axis) that reach input phase `p` of that axis, each with the
/// offset of the output it reaches from the phase's position (see `lower_output_grad`).
fn reaching_taps(g: &ConvGeom, n: usize, p: usize) -> Vec<(usize, isize)> {
    (0..n)
        .filter_map(|i| {
            let (rem, div) = split(tap_offset(g, i), g.stride);
            (rem == p).then_some((i, -div))
        })
        .collect()
}

/// Whether any tap reaches the input phase (py, px).
fn phase_reached(g: &ConvGeom, (py, px): (usize, usize)) -> bool {
    !reaching_taps(g, g.kh, py).is_empty() && !reaching_taps(g, g.kw, px).is_empty()
}

/// Slices of one image and group: the input planes, the output planes and the weights.
fn group_input<'a>(g: &ConvGeom, x: &'a [f32], n: usize, gi: usize) -> &'a [f32] {
    let len = g.cin_g() * g.in_plane();
    &x[(n * g.cin + gi * g.cin_g()) * g.in_plane()..][..len]
}
fn group_output<'a>(g: &ConvGeom, y: &'a [f32], n: usize, gi: usize) -> &'a [f32] {
    let len = g.cout_g() * g.out_plane();
    &y[(n * g.cout + gi * g.cout_g()) * g.out_plane()..][..len]
}
fn group_weight<'a>(g: &ConvGeom, w: &'a [f32], gi: usize) -> &'a [f32] {
    let len = g.cout_g() * g.k_g();
    &w[gi * len..(gi + 1) * len]
}

/// Where [`lowered_matmul`] writes directly: the output rows (stride `rs`), and the epilogue with the
/// channel of the first row, if any.
#[derive(Clone, Copy)]
struct Direct<'a> {
    out: SharedOut,
    rs: usize,
    epilogue: Option<(Epilogue<'a>, usize)>,
}

/// `a (m x rows, row-major) * tile` for every im2col tile of `low` (cut by `product_cut`), tiles in
/// parallel. With `direct` the GEMM writes straight into its rows at the tile's columns (or, where
/// the lowering has a band structure, `banded` builds no tiles at all); otherwise `write(the tile's
/// output positions, product (m x width, row-major))` places each product.
fn lowered_matmul(
    low: &Lowered,
    a: &[f32],
    m: usize,
    direct: Option<Direct>,
    write: impl Fn(Range<usize>, &mut [f32]) + Sync,
) {
    let k = low.rows.len();
    if let Some(direct) = direct {
        if let Some(band) = banded::Band::of(low) {
            return band.matmul(low, a, m, direct);
        }
    }
    let a = Mat::rows(a, k);
    let cut = low.product_cut();
    let tile_width = low.tile_width(cut);
    let product = if direct.is_some() { 0 } else { m * tile_width };
    low.tiles(cut).par_iter().for_each(|tile| {
        with_scratch(k * tile_width, product, |col, product| {
            let width = tile.len();
            low.im2col(tile.clone(), col);
            let b = Mat::rows(col, width);
            match direct {
                Some(Direct { out, rs, epilogue }) => {
                    // Each tile writes only its own columns of every output row; the tiles' column
                    // ranges are disjoint.
                    let at = tile.start;
                    matmul(
                        out.part(at, out.len - at),
                        rs,
                        false,
                        [m, width, k],
                        a,
                        b,
                        Parallelism::None,
                    );
                    if let Some((ep, first)) = epilogue {
                        for c in 0..m {
                            // SAFETY: the GEMM above has just written these `width` elements of
                            // row c, and no other tile touches them.
                            let row = unsafe { out.part(c * rs + at, width).written() };
                            ep.apply(first + c, row);
                        }
                    }
                }
                None => {
                    let product = &mut product[..m * width];
                    matmul(
                        SharedOut::new(product),
                        width,
                        false,
                        [m, width, k],
                        a,
                        b,
                        Parallelism::None,
                    );
                    write(tile.clone(), product);
                }
            }
        })
    });
}

/// The convolution of `x` (batch, cin, h, w) with `w` (cout, cin_g, kh, kw), without bias. Images in
/// turn; the im2col tiles of an image in parallel, each with a sequential GEMM.
pub fn forward(g: &ConvGeom, x: &[f32], w: &[f32]) -> Vec<f32> {
    forward_with(g, x, w, None)
}

/// A per-channel scale and shift and an optional ReLU, `y = [relu](y * scale[c] + shift[c])`, applied to
/// a convolution's output (inference: a bias, or a batch norm's running statistics).
#[derive(Debug, Clone, Copy)]
pub struct Epilogue<'a> {
    pub scale: Option<&'a [f32]>,
    pub shift: &'a [f32],
    pub relu: bool,
}

impl Epilogue<'_> {
    /// Panics unless it has a map for each of `channels` channels.
    pub fn check(&self, channels: usize) {
        assert!(self.shift.len() == channels && self.scale.is_none_or(|s| s.len() == channels));
    }

    /// Applies the map of channel `c` to `values`.
    pub fn apply(&self, c: usize, values: &mut [f32]) {
        let (k, b) = (self.scale.map_or(1.0, |s| s[c]), self.shift[c]);
        for v in values.iter_mut() {
            let t = *v * k + b;
            *v = if self.relu { t.max(0.0) } else { t };
        }
    }

    /// Applies it to every plane of an NCHW output of `channels` channels.
    pub fn apply_planes(&self, y: &mut [f32], channels: usize, plane: usize) {
        y.par_chunks_mut(plane.max(1))
            .enumerate()
            .for_each(|(p, v)| self.apply(p % channels, v));
    }
}

/// [`forward`] followed by `epilogue`: on the im2col path each tile's output gets it right after its
/// GEMM, while the tile is still in cache (a batch-1 forward pass of the paper preset spent 2.2 ms in a
/// separate pass); 1x1 and depthwise convolutions get a pass of their own.
pub fn forward_with(g: &ConvGeom, x: &[f32], w: &[f32], epilogue: Option<Epilogue>) -> Vec<f32> {
    if let Some(ep) = epilogue {
        ep.check(g.cout);
    }
    if g.depthwise() {
        let mut y = vec![0f32; g.output_len()];
        depthwise_forward(g, x, w, &mut y);
        if let Some(ep) = epilogue {
            ep.apply_planes(&mut y, g.cout, g.out_plane());
        }
        return y;
    }
    if winograd::applies(g) {
        return winograd::forward(Path::detected(), g, x, w, epilogue);
    }
    let (cout_g, k_g, hw) = (g.cout_g(), g.k_g(), g.out_plane());
    let fill = |y: SharedOut| {
        for n in 0..g.batch {
            for gi in 0..g.groups {
                let (xs, wg) = (group_input(g, x, n, gi), group_weight(g, w, gi));
                let dst = y.part((n * g.cout + gi * cout_g) * hw, cout_g * hw);
                if g.pointwise() {
                    let (a, b) = (Mat::rows(wg, k_g), Mat::rows(xs, hw));
                    matmul(dst, hw, false, [cout_g, hw, k_g], a, b, gemm_parallelism());
                    continue;
                }
                let direct = Direct {
                    out: dst,
                    rs: hw,
                    epilogue: epilogue.map(|ep| (ep, gi * cout_g)),
                };
                lowered_matmul(&lower_input(g, xs), wg, cout_g, Some(direct), |_, _| {});
            }
        }
    };
    // SAFETY: every (image, group) block of cout_g planes is one GEMM's output, or the tiles'
    // (their grid rows cover the planes).
    let mut y = unsafe { filled(g.output_len(), false, fill) };
    if let (true, Some(ep)) = (g.pointwise(), epilogue) {
        ep.apply_planes(&mut y, g.cout, hw);
    }
    y
}

/// An output buffer that parallel tiles write disjoint parts of, possibly not yet initialised (a
/// GEMM that does not accumulate, or [`SharedOut::write_strided`], fills it without reading it; the output
/// then needs no zeroing pass, which costs as much as a pass of the arithmetic on these
/// memory-bound layers).
#[derive(Clone, Copy)]
struct SharedOut {
    ptr: *mut f32,
    len: usize,
    init: bool,
}
// SAFETY: used only where the writers' index sets are disjoint (see `forward`, `input_grad`).
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    fn new(s: &mut [f32]) -> Self {
        SharedOut {
            ptr: s.as_mut_ptr(),
            len: s.len(),
            init: true,
        }
    }

    fn uninit(s: &mut [MaybeUninit<f32>]) -> Self {
        SharedOut {
            ptr: s.as_mut_ptr().cast(),
            len: s.len(),
            init: false,
        }
    }

    /// The `len` elements from `at`.
    fn part(self, at: usize, len: usize) -> Self {
        assert!(at + len <= self.len);
        SharedOut {
            // SAFETY: in bounds (checked above).
            ptr: unsafe { self.ptr.add(at) },
            len,
            init: self.init,
        }
    }

    /// The elements as a slice.
    ///
    /// # Safety
    /// They must all have been written, and no other thread may touch them while the slice lives
    /// (which the caller bounds: the buffer must outlive it).
    unsafe fn written<'a>(self) -> &'a mut [f32] {
        unsafe { std::slice::from_raw_parts_mut(self.ptr, self.len) }
    }

    /// Writes `values` to its first elements and returns them as a slice.
    ///
    /// # Safety
    /// No other thread may touch them while the slice lives (which the caller bounds: the buffer
    /// must outlive it).
    unsafe fn copy_from<'a>(self, values: &[f32]) -> &'a mut [f32] {
        assert!(values.len() <= self.len);
        // SAFETY: in bounds (checked above), and `values` is another buffer (it is borrowed).
        unsafe {
            std::ptr::copy_nonoverlapping(values.as_ptr(), self.ptr, values.len());
            std::slice::from_raw_parts_mut(self.ptr, values.len())
        }
    }

    /// Writes zeros to all its elements.
    ///
    /// # Safety
    /// No other thread may touch them meanwhile.
    unsafe fn zero(self) {
        // SAFETY: in bounds (its own elements).
        unsafe { std::ptr::write_bytes(self.ptr, 0, self.len) };
    }

    /// Writes `values` to the elements `at`, `at + step`, `at + 2 step`, ...
    ///
    /// # Safety
    /// No other thread may touch those elements meanwhile.
    unsafe fn write_strided(self, at: usize, step: usize, values: &[f32]) {
        if values.is_empty() {
            return;
        }
        assert!(at + step * (values.len() - 1) < self.len);
        for (k, &v) in values.iter().enumerate() {
            // SAFETY: in bounds (checked above).
            unsafe { self.ptr.add(at + step * k).write(v) };
        }
    }
}

/// A vector of `len` elements that `fill` writes through a [`SharedOut`], without zeroing it first
/// unless `zero` asks for it.
///
/// # Safety
/// With `zero` false, `fill` must write every element.
unsafe fn filled(len: usize, zero: bool, fill: impl FnOnce(SharedOut)) -> Vec<f32> {
    if zero {
        let mut v = vec![0f32; len];
        fill(SharedOut::new(&mut v));
        return v;
    }
    let mut v = Vec::with_capacity(len);
    fill(SharedOut::uninit(&mut v.spare_capacity_mut()[..len]));
    // SAFETY: `fill` wrote every element (the caller's promise).
    unsafe { v.set_len(len) };
    v
}

/// The gradient with respect to the input of [`forward`], given the output gradient `dy`: for each of
/// the stride's s x s phases of the input, a stride-1 correlation of `dy` with the taps that reach it
/// (see `lower_output_grad`), as im2col + GEMM like the forward pass; the phase's result goes to
/// every s-th input element (for stride 1, the GEMM writes the input planes directly). Every input
/// element is computed once, by one GEMM: no scatter-add.
pub fn input_grad(g: &ConvGeom, dy: &[f32], w: &[f32]) -> Vec<f32> {
    input_grad_with(g, dy, w, None)
}

/// [`input_grad`] followed by `epilogue` on the input's channels (a transposed convolution at
/// inference), applied to each tile's product before it is placed; 1x1 and depthwise convolutions, and
/// inputs with phases no tap reaches, get a pass of their own.
pub fn input_grad_with(
    g: &ConvGeom,
    dy: &[f32],
    w: &[f32],
    epilogue: Option<Epilogue>,
) -> Vec<f32> {
    if let Some(ep) = epilogue {
        ep.check(g.cin);
    }
    if g.depthwise() {
        let mut dx = vec![0f32; g.input_len()];
        depthwise_input_grad(g, dy, w, &mut dx);
        if let Some(ep) = epilogue {
            ep.apply_planes(&mut dx, g.cin, g.in_plane());
        }
        return dx;
    }
    if winograd::input_grad_applies(g) {
        return winograd::input_grad(Path::detected(), g, dy, w, epilogue);
    }
    let (cin_g, cout_g, k_g, hw, ip) =
        (g.cin_g(), g.cout_g(), g.k_g(), g.out_plane(), g.in_plane());
    let s = g.stride;
    let phases: Vec<(usize, usize)> = (0..s)
        .flat_map(|py| (0..s).map(move |px| (py, px)))
        .collect();
    // A phase no tap reaches keeps its zeros; otherwise every input element is written.
    let gaps = !g.pointwise()
        && phases
            .iter()
            .any(|&(py, px)| py < g.h && px < g.w && !phase_reached(g, (py, px)));
    // Without gaps every element comes out of one tile's product, which gets the epilogue.
    let tile_epilogue = if gaps || g.pointwise() {
        None
    } else {
        epilogue
    };
    let fill = |dx: SharedOut| {
        for n in 0..g.batch {
            for gi in 0..g.groups {
                let (dys, wg) = (group_output(g, dy, n, gi), group_weight(g, w, gi));
                let dst = dx.part((n * g.cin + gi * cin_g) * ip, cin_g * ip);
                let ep = tile_epilogue.map(|ep| (ep, gi * cin_g));
                if g.pointwise() {
                    let (wt, b) = (Mat::transposed(wg, k_g), Mat::rows(dys, hw));
                    matmul(dst, hw, false, [k_g, hw, cout_g], wt, b, gemm_parallelism());
                    continue;
                }
                for &phase in &phases {
                    let Some((low, wt)) = lower_output_grad(g, dys, wg, phase) else {
                        continue;
                    };
                    if s == 1 {
                        let direct = Direct {
                            out: dst,
                            rs: ip,
                            epilogue: ep,
                        };
                        lowered_matmul(&low, &wt, cin_g, Some(direct), |_, _| {});
                        continue;
                    }
                    let (py, px, gw) = (phase.0, phase.1, low.gw);
                    lowered_matmul(&low, &wt, cin_g, None, |tile, product| {
                        for (c, part) in product.chunks_mut(tile.len()).enumerate() {
                            if let Some((ep, first)) = ep {
                                ep.apply(first + c, part);
                            }
                            let mut rest = &part[..];
                            for (y, xs) in segments(tile.clone(), gw) {
                                let (line, tail) = rest.split_at(xs.len());
                                rest = tail;
                                let at = c * ip + (s * y + py) * g.w + s * xs.start + px;
                                // SAFETY: this tile writes the input positions (s*Y + py, s*X +
                                // px) of its grid positions (Y, X) in every channel; other tiles
                                // have other grid positions, other phases other rows or columns.
                                unsafe { dst.write_strided(at, s, line) };
                            }
                        }
                    });
                }
            }
        }
    };
    // SAFETY: without gaps, the phases partition the input positions and each phase's grid covers
    // its positions of every channel (written by the GEMMs directly or through `write_strided`).
    let mut dx = unsafe { filled(g.input_len(), gaps, fill) };
    if let (None, Some(ep)) = (tile_epilogue, epilogue) {
        ep.apply_planes(&mut dx, g.cin, ip);
    }
    dx
}

/// The gradient with respect to the weights of [`forward`]: per-tile partial gradients in parallel,
/// summed in tile and image order. The GEMMs compute the transposed gradient (k_g x cout_g, one row a
/// weight position): with the im2col tile as the left operand the `gemm` crate runs this shape about
/// twice as fast as the gradient itself (32 x 784 from 448 columns: 0.16 against 0.32 ms, one thread).
/// It is transposed once at the end. A 1x1 layer's tiles are its input's columns, read in place: one
/// GEMM an image over all its positions, as this was before, ran at a third of the rate (64 channels
/// at 56, batch 8: 4.6-4.7 against 1.8-2.1 ms).
pub fn weight_grad(g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
    if g.depthwise() {
        let mut per = vec![0f32; g.batch * g.weight_len()];
        depthwise_weight_grad(g, x, dy, &mut per);
        return sum_images(per, g.weight_len());
    }
    if winograd::weight_grad_applies(g) {
        return winograd::weight_grad(Path::detected(), g, x, dy);
    }
    let (cout_g, k_g, hw) = (g.cout_g(), g.k_g(), g.out_plane());
    let mut dwt = vec![0f32; g.weight_len()];
    for n in 0..g.batch {
        for gi in 0..g.groups {
            let (xs, dys) = (group_input(g, x, n, gi), group_output(g, dy, n, gi));
            let dst = &mut dwt[gi * cout_g * k_g..(gi + 1) * cout_g * k_g];
            let low = lower_input(g, xs);
            // Cut the same way whatever the pool's size, so that the partial sums, and with them
            // the gradient to the last bit, do not depend on the number of threads.
            let tile_width = low.tile_width_over(Cut::Rows, REDUCTION_SHARES);
            let parts: Vec<Vec<f32>> = low
                .tiles_of(tile_width)
                .par_iter()
                .map(|tile| {
                    // A 1x1 layer's im2col is its input: the tile is read where it is.
                    let first = if g.pointwise() { 0 } else { k_g * tile_width };
                    with_scratch(first, 0, |col, _| {
                        let width = tile.len();
                        let a = if g.pointwise() {
                            Mat::rows(&xs[tile.start..], hw)
                        } else {
                            low.im2col(tile.clone(), col);
                            Mat::rows(col, width)
                        };
                        let b = Mat::transposed(&dys[tile.start..], hw);
                        let mut part = vec![0f32; k_g * cout_g];
                        let shape = [k_g, cout_g, width];
                        let dst = SharedOut::new(&mut part);
                        matmul(dst, cout_g, false, shape, a, b, Parallelism::None);
                        part
                    })
                })
                .collect();
            for part in parts {
                for (d, p) in dst.iter_mut().zip(&part) {
                    *d += p;
                }
            }
        }
    }
    // dwt holds each group's k_g x cout_g block; the weights are cout_g x k_g.
    let mut dw = vec![0f32; g.weight_len()];
    for (src, out) in dwt.chunks(cout_g * k_g).zip(dw.chunks_mut(cout_g * k_g)) {
        for (r, row) in src.chunks(cout_g).enumerate() {
            for (co, &v) in row.iter().enumerate() {
                out[co * k_g + r] = v;
            }
        }
    }
    dw
}

/// Sums `batch` consecutive chunks of `len` elements, in order.
fn sum_images(mut per: Vec<f32>, len: usize) -> Vec<f32> {
    let (first, rest) = per.split_at_mut(len);
    for chunk in rest.chunks(len) {
        for (a, b) in first.iter_mut().zip(chunk) {
            *a += b;
        }
    }
    per.truncate(len);
    per
}

/// Depthwise: output plane (n, c) = the input plane (n, c) correlated with the kernel of channel c.
fn depthwise_forward(g: &ConvGeom, x: &[f32], w: &[f32], y: &mut [f32]) {
    let (kk, ip) = (g.kh * g.kw, g.in_plane());
    y.par_chunks_mut(g.out_plane())
        .enumerate()
        .for_each(|(p, out)| {
            let c = p % g.cout;
            let src = &x[p * ip..(p + 1) * ip];
            for t in 0..kk {
                let wv = w[c * kk + t];
                g.taps(t / g.kw, t % g.kw, 0..g.oh, |oy, iy, lo, hi, x0| {
                    let base = (iy * g.w) as isize + x0;
                    let dst = &mut out[oy * g.ow + lo..oy * g.ow + hi];
                    if g.stride == 1 {
                        let a = (base + lo as isize) as usize;
                        for (d, s) in dst.iter_mut().zip(&src[a..a + hi - lo]) {
                            *d += wv * s;
                        }
                    } else {
                        for (n, d) in dst.iter_mut().enumerate() {
                            *d += wv * src[(base + ((lo + n) * g.stride) as isize) as usize];
                        }
                    }
                });
            }
        });
}

fn depthwise_input_grad(g: &ConvGeom, dy: &[f32], w: &[f32], dx: &mut [f32]) {
    let (kk, op) = (g.kh * g.kw, g.out_plane());
    dx.par_chunks_mut(g.in_plane())
        .enumerate()
        .for_each(|(p, plane)| {
            let c = p % g.cin;
            let src = &dy[p * op..(p + 1) * op];
            for t in 0..kk {
                let wv = w[c * kk + t];
                g.taps(t / g.kw, t % g.kw, 0..g.oh, |oy, iy, lo, hi, x0| {
                    let base = (iy * g.w) as isize + x0;
                    let s = &src[oy * g.ow + lo..oy * g.ow + hi];
                    if g.stride == 1 {
                        let a = (base + lo as isize) as usize;
                        for (d, v) in plane[a..a + s.len()].iter_mut().zip(s) {
                            *d += wv * v;
                        }
                    } else {
                        for (n, v) in s.iter().enumerate() {
                            plane[(base + ((lo + n) * g.stride) as isize) as usize] += wv * v;
                        }
                    }
                });
            }
        });
}

/// Per-image depthwise weight gradients into `per` (batch x cout x kh*kw).
fn depthwise_weight_grad(g: &ConvGeom, x: &[f32], dy: &[f32], per: &mut [f32]) {
    let (kk, ip, op) = (g.kh * g.kw, g.in_plane(), g.out_plane());
    per.par_chunks_mut(kk).enumerate().for_each(|(p, dw)| {
        let src = &x[p * ip..(p + 1) * ip];
        let grad = &dy[p * op..(p + 1) * op];
        for (t, d) in dw.iter_mut().enumerate() {
            let mut acc = 0f32;
            g.taps(t / g.kw, t % g.kw, 0..g.oh, |oy, iy, lo, hi, x0| {
                let base = (iy * g.w) as isize + x0;
                let gr = &grad[oy * g.ow + lo..oy * g.ow + hi];
                if g.stride == 1 {
                    let a = (base + lo as isize) as usize;
                    acc += gr
                        .iter()
                        .zip(&src[a..a + gr.len()])
                        .map(|(u, v)| u * v)
                        .sum::<f32>();
                } else {
                    for (n, u) in gr.iter().enumerate() {
                        acc += u * src[(base + ((lo + n) * g.stride) as isize) as usize];
                    }
                }
            });
            *d = acc;
        }
    });
}
