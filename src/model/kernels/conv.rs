//! Convolution arithmetic on plain `f32` slices (NCHW, contiguous): the forward pass, the input gradient
//! and the weight gradient of a 2-D convolution with stride, padding, dilation and groups. A transposed
//! convolution is the input gradient of the convolution with the same weights, so the three functions
//! serve it too (see `ops`).
//!
//! Dense groups go through im2col and one GEMM (the `gemm` crate, the one candle itself calls); the input
//! gradient is a GEMM followed by col2im, never a scatter loop. 1x1 stride-1 convolutions skip im2col.
//! Depthwise convolutions (one input and one output channel a group) use a direct kernel over the taps,
//! whose inner loops run over contiguous output rows (planes in parallel). Dense convolutions take the
//! images in turn and the im2col tiles of an image in parallel, each tile with its own buffer and a
//! sequential GEMM; 1x1 convolutions use the GEMM's own parallelism. Every reduction runs in a fixed
//! order, so results do not depend on the thread count's scheduling (resumed runs stay bitwise equal to
//! straight ones).

use gemm::Parallelism;
use rayon::prelude::*;
use std::ops::Range;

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

    /// Output rows per im2col tile: whole rows, at most [`TILE_COLUMNS`] columns, and with `cached`
    /// about [`TILE_ELEMENTS`] elements at most, so that a tile the GEMM reads as its right operand
    /// stays in the core's cache (7x7 convolutions of 16 channels: 62 -> 71 GFLOP/s). The input
    /// gradient, whose GEMM writes the tile, keeps the wide tiles (the narrow ones slowed it down).
    fn tile_rows_for(&self, cached: bool) -> usize {
        let columns = if cached {
            (TILE_ELEMENTS / self.k_g().max(1)).min(TILE_COLUMNS)
        } else {
            TILE_COLUMNS
        };
        (columns / self.ow.max(1)).clamp(1, self.oh.max(1))
    }

    fn tile_rows(&self) -> usize {
        self.tile_rows_for(true)
    }

    /// The row ranges of the im2col tiles (see [`ConvGeom::tile_rows_for`]).
    fn tiles_for(&self, cached: bool) -> impl Iterator<Item = Range<usize>> + '_ {
        let t = self.tile_rows_for(cached);
        (0..self.oh.div_ceil(t)).map(move |k| k * t..((k + 1) * t).min(self.oh))
    }
}

/// Columns of an im2col tile: the tile of a 7x7 convolution of 32 channels then takes about 6 MB, and
/// the GEMM still sees long rows.
const TILE_COLUMNS: usize = 1024;
/// Elements of an im2col tile: 1 MiB of f32.
const TILE_ELEMENTS: usize = 256 * 1024;

fn threads() -> usize {
    rayon::current_num_threads()
}

/// GEMM parallelism where a whole GEMM is the unit of work (1x1 convolutions).
fn gemm_parallelism() -> Parallelism {
    match threads() {
        1 => Parallelism::None,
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
    dst: &mut [f32],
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
    assert!(dst.len() >= (m - 1) * dst_rs + n);
    // SAFETY: `dst` holds the m x n block at its strides (checked above); the callers size `a` and `b`
    // for their strides and shapes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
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

/// Reads `out.len()` input elements from `src`, `stride` apart, starting at `start`.
fn gather(out: &mut [f32], src: &[f32], start: usize, stride: usize) {
    if stride == 1 {
        out.copy_from_slice(&src[start..start + out.len()]);
    } else {
        for (o, v) in out.iter_mut().zip(src[start..].iter().step_by(stride)) {
            *o = *v;
        }
    }
}

/// Adds `add` onto `dst`'s elements `stride` apart from `start`.
fn scatter_add(dst: &mut [f32], add: &[f32], start: usize, stride: usize) {
    if stride == 1 {
        for (d, a) in dst[start..start + add.len()].iter_mut().zip(add) {
            *d += a;
        }
    } else {
        for (d, a) in dst[start..].iter_mut().step_by(stride).zip(add) {
            *d += a;
        }
    }
}

/// The im2col tile (k_g x rows*ow) of one group of one image (`x`: that group's cin_g planes) for the
/// output rows `rows`. Each element is written once: padding positions get their zero directly.
fn im2col(g: &ConvGeom, x: &[f32], rows: Range<usize>, col: &mut [f32], par: bool) {
    let (kk, plane, ow) = (g.kh * g.kw, g.in_plane(), g.ow);
    let width = rows.len() * ow;
    let fill = |(r, row): (usize, &mut [f32])| {
        let (c, i, j) = (r / kk, (r % kk) / g.kw, r % g.kw);
        let src = &x[c * plane..(c + 1) * plane];
        let x0 = (j * g.dil) as isize - g.pad as isize;
        let s = g.stride as isize;
        let lo = (if x0 < 0 { (-x0 + s - 1) / s } else { 0 } as usize).min(ow);
        let hi = if x0 >= g.w as isize {
            0
        } else {
            (((g.w as isize - 1 - x0) / s + 1) as usize).min(ow)
        }
        .max(lo);
        for (k, oy) in rows.clone().enumerate() {
            let out = &mut row[k * ow..(k + 1) * ow];
            let iy = (oy * g.stride + i * g.dil) as isize - g.pad as isize;
            if iy < 0 || iy >= g.h as isize || lo == hi {
                out.fill(0.0);
                continue;
            }
            out[..lo].fill(0.0);
            out[hi..].fill(0.0);
            let start = (iy as usize * g.w) as isize + x0 + (lo * g.stride) as isize;
            gather(&mut out[lo..hi], src, start as usize, g.stride);
        }
    };
    let col = &mut col[..g.k_g() * width];
    if par {
        col.par_chunks_mut(width).enumerate().for_each(fill);
    } else {
        col.chunks_mut(width).enumerate().for_each(fill);
    }
}

/// Adds an im2col tile back onto its group's input planes `dx` (the adjoint of [`im2col`]).
fn col2im(g: &ConvGeom, col: &[f32], rows: Range<usize>, dx: &mut [f32], par: bool) {
    let (kk, ow) = (g.kh * g.kw, g.ow);
    let width = rows.len() * ow;
    let add = |(c, plane): (usize, &mut [f32])| {
        for t in 0..kk {
            let (i, j) = (t / g.kw, t % g.kw);
            let row = &col[(c * kk + t) * width..(c * kk + t + 1) * width];
            g.taps(i, j, rows.clone(), |oy, iy, lo, hi, x0| {
                let at = (oy - rows.start) * ow;
                let start = ((iy * g.w) as isize + x0 + (lo * g.stride) as isize) as usize;
                scatter_add(plane, &row[at + lo..at + hi], start, g.stride);
            });
        }
    };
    if par {
        dx.par_chunks_mut(g.in_plane()).enumerate().for_each(add);
    } else {
        dx.chunks_mut(g.in_plane()).enumerate().for_each(add);
    }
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

/// The convolution of `x` (batch, cin, h, w) with `w` (cout, cin_g, kh, kw), without bias. Images in
/// turn; the im2col tiles of an image in parallel, each with its own buffer and a sequential GEMM.
pub fn forward(g: &ConvGeom, x: &[f32], w: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; g.output_len()];
    if g.depthwise() {
        depthwise_forward(g, x, w, &mut y);
        return y;
    }
    let (cout_g, k_g, hw, ow) = (g.cout_g(), g.k_g(), g.out_plane(), g.ow);
    let tiles: Vec<Range<usize>> = g.tiles_for(true).collect();
    for n in 0..g.batch {
        for gi in 0..g.groups {
            let (xs, wg) = (group_input(g, x, n, gi), group_weight(g, w, gi));
            let dst = &mut y[(n * g.cout + gi * cout_g) * hw..][..cout_g * hw];
            if g.pointwise() {
                let (a, b) = (Mat::rows(wg, k_g), Mat::rows(xs, hw));
                matmul(dst, hw, false, [cout_g, hw, k_g], a, b, gemm_parallelism());
                continue;
            }
            let out = SharedOut(dst.as_mut_ptr(), dst.len());
            tiles.par_iter().for_each_init(
                || vec![0f32; k_g * g.tile_rows() * ow],
                |col, rows| {
                    let width = rows.len() * ow;
                    im2col(g, xs, rows.clone(), col, false);
                    let (a, b) = (Mat::rows(wg, k_g), Mat::rows(col, width));
                    // SAFETY: each tile writes only its own columns rows.start*ow.. of every output
                    // row; the tiles' column ranges are disjoint.
                    let dst = unsafe { out.slice() };
                    let shape = [cout_g, width, k_g];
                    matmul(
                        &mut dst[rows.start * ow..],
                        hw,
                        false,
                        shape,
                        a,
                        b,
                        Parallelism::None,
                    );
                },
            );
        }
    }
    y
}

/// An output buffer that parallel tiles write disjoint parts of.
#[derive(Clone, Copy)]
struct SharedOut(*mut f32, usize);
// SAFETY: used only where the writers' index sets are disjoint (see `forward`).
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// # Safety
    /// Callers must write only elements no other thread touches.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self) -> &mut [f32] {
        std::slice::from_raw_parts_mut(self.0, self.1)
    }
}

/// The gradient with respect to the input of [`forward`], given the output gradient `dy`. The GEMMs of
/// as many tiles as threads run in parallel; their col2im follow in tile order (each parallel over
/// channels), since neighbouring tiles add onto the same input rows.
pub fn input_grad(g: &ConvGeom, dy: &[f32], w: &[f32]) -> Vec<f32> {
    let mut dx = vec![0f32; g.input_len()];
    if g.depthwise() {
        depthwise_input_grad(g, dy, w, &mut dx);
        return dx;
    }
    let (cin_g, cout_g, k_g, hw, ow) = (g.cin_g(), g.cout_g(), g.k_g(), g.out_plane(), g.ow);
    let tiles: Vec<Range<usize>> = g.tiles_for(false).collect();
    let mut cols: Vec<Vec<f32>> = (0..threads().min(tiles.len()))
        .map(|_| vec![0f32; k_g * g.tile_rows_for(false) * ow])
        .collect();
    for n in 0..g.batch {
        for gi in 0..g.groups {
            let (dys, wg) = (group_output(g, dy, n, gi), group_weight(g, w, gi));
            let dst = &mut dx[(n * g.cin + gi * cin_g) * g.in_plane()..][..cin_g * g.in_plane()];
            let wt = Mat::transposed(wg, k_g);
            if g.pointwise() {
                let b = Mat::rows(dys, hw);
                matmul(dst, hw, false, [k_g, hw, cout_g], wt, b, gemm_parallelism());
                continue;
            }
            for batch in tiles.chunks(cols.len()) {
                cols.par_iter_mut().zip(batch).for_each(|(col, rows)| {
                    let width = rows.len() * ow;
                    let b = Mat::rows(&dys[rows.start * ow..], hw);
                    matmul(
                        col,
                        width,
                        false,
                        [k_g, width, cout_g],
                        wt,
                        b,
                        Parallelism::None,
                    );
                });
                for (col, rows) in cols.iter().zip(batch) {
                    col2im(g, col, rows.clone(), dst, true);
                }
            }
        }
    }
    dx
}

/// The gradient with respect to the weights of [`forward`]: per-tile partial gradients in parallel,
/// summed in tile and image order.
pub fn weight_grad(g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
    if g.depthwise() {
        let mut per = vec![0f32; g.batch * g.weight_len()];
        depthwise_weight_grad(g, x, dy, &mut per);
        return sum_images(per, g.weight_len());
    }
    let (cout_g, k_g, hw, ow) = (g.cout_g(), g.k_g(), g.out_plane(), g.ow);
    let tiles: Vec<Range<usize>> = g.tiles_for(true).collect();
    let mut dw = vec![0f32; g.weight_len()];
    for n in 0..g.batch {
        for gi in 0..g.groups {
            let (xs, dys) = (group_input(g, x, n, gi), group_output(g, dy, n, gi));
            let dst = &mut dw[gi * cout_g * k_g..(gi + 1) * cout_g * k_g];
            if g.pointwise() {
                let (a, b) = (Mat::rows(dys, hw), Mat::transposed(xs, hw));
                matmul(dst, k_g, true, [cout_g, k_g, hw], a, b, gemm_parallelism());
                continue;
            }
            let parts: Vec<Vec<f32>> = tiles
                .par_iter()
                .map_init(
                    || vec![0f32; k_g * g.tile_rows() * ow],
                    |col, rows| {
                        let width = rows.len() * ow;
                        im2col(g, xs, rows.clone(), col, false);
                        let a = Mat::rows(&dys[rows.start * ow..], hw);
                        let b = Mat::transposed(col, width);
                        let mut part = vec![0f32; cout_g * k_g];
                        let shape = [cout_g, k_g, width];
                        matmul(&mut part, k_g, false, shape, a, b, Parallelism::None);
                        part
                    },
                )
                .collect();
            for part in parts {
                for (d, p) in dst.iter_mut().zip(&part) {
                    *d += p;
                }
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
