//! Convolution arithmetic on plain `f32` slices (NCHW, contiguous): the forward pass, the input gradient
//! and the weight gradient of a 2-D convolution with stride, padding, dilation and groups. A transposed
//! convolution is the input gradient of the convolution with the same weights, so the three functions
//! serve it too (see `ops`).
//!
//! Dense groups go through im2col and one GEMM (the `gemm` crate, the one candle itself calls); the input
//! gradient is a GEMM followed by col2im, never a scatter loop. 1x1 stride-1 convolutions skip im2col.
//! Depthwise convolutions (one input and one output channel a group) use a direct kernel over the taps,
//! whose inner loops run over contiguous output rows. Images are processed in parallel when the batch
//! has at least as many images as threads, otherwise the GEMM is parallel. Every reduction runs in a
//! fixed order, so results do not depend on the thread count's scheduling (resumed runs stay bitwise
//! equal to straight ones).

use gemm::Parallelism;
use rayon::prelude::*;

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

    /// Calls `f(oy, iy, lo, hi, x0)` for every output row `oy` whose tap row `i` falls inside the input
    /// (input row `iy`), with the output columns `lo..hi` whose tap column `j` does, at input column
    /// `ox * stride + x0`. Output positions not visited read zero padding.
    fn taps(&self, i: usize, j: usize, mut f: impl FnMut(usize, usize, usize, usize, isize)) {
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
        for oy in 0..self.oh {
            let iy = (oy * self.stride + i * self.dil) as isize - self.pad as isize;
            if iy >= 0 && iy < self.h as isize {
                f(oy, iy as usize, lo, hi, x0);
            }
        }
    }
}

fn threads() -> usize {
    rayon::current_num_threads()
}

/// GEMM parallelism inside one image: all threads when images are not processed in parallel.
fn inner_parallelism(g: &ConvGeom) -> Parallelism {
    if g.batch >= threads() || threads() == 1 {
        Parallelism::None
    } else {
        Parallelism::Rayon(threads())
    }
}

/// Row-major matrix view: element (r, c) at `ptr[r * rs + c * cs]`.
#[derive(Clone, Copy)]
struct Mat {
    ptr: *const f32,
    rs: isize,
    cs: isize,
}

impl Mat {
    fn rows(s: &[f32], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: cols as isize,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix of `cols` columns.
    fn transposed(s: &[f32], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: 1,
            cs: cols as isize,
        }
    }
}

/// `dst (m x n, row-major) (+)= a (m x k) * b (k x n)`.
fn matmul(
    dst: &mut [f32],
    accumulate: bool,
    [m, n, k]: [usize; 3],
    a: Mat,
    b: Mat,
    par: Parallelism,
) {
    assert!(dst.len() >= m * n);
    // SAFETY: `dst` holds m x n elements; the callers size `a` and `b` for their strides and shapes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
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

/// The im2col matrix (k_g x oh*ow) of one group of one image (`x`: that group's cin_g planes).
fn im2col(g: &ConvGeom, x: &[f32], col: &mut [f32]) {
    let (kk, plane, ow) = (g.kh * g.kw, g.in_plane(), g.ow);
    col.par_chunks_mut(g.out_plane())
        .enumerate()
        .for_each(|(r, row)| {
            let (c, i, j) = (r / kk, (r % kk) / g.kw, r % g.kw);
            let src = &x[c * plane..(c + 1) * plane];
            row.fill(0.0);
            g.taps(i, j, |oy, iy, lo, hi, x0| {
                let out = &mut row[oy * ow + lo..oy * ow + hi];
                let base = (iy * g.w) as isize + x0;
                if g.stride == 1 {
                    let a = (base + lo as isize) as usize;
                    out.copy_from_slice(&src[a..a + out.len()]);
                } else {
                    for (n, o) in out.iter_mut().enumerate() {
                        *o = src[(base + ((lo + n) * g.stride) as isize) as usize];
                    }
                }
            });
        });
}

/// Adds the im2col matrix `col` of one group back onto its input planes `dx` (the adjoint of im2col).
fn col2im(g: &ConvGeom, col: &[f32], dx: &mut [f32]) {
    let (kk, hw, ow) = (g.kh * g.kw, g.out_plane(), g.ow);
    dx.par_chunks_mut(g.in_plane())
        .enumerate()
        .for_each(|(c, plane)| {
            for t in 0..kk {
                let (i, j) = (t / g.kw, t % g.kw);
                let row = &col[(c * kk + t) * hw..(c * kk + t + 1) * hw];
                g.taps(i, j, |oy, iy, lo, hi, x0| {
                    let base = (iy * g.w) as isize + x0;
                    let src = &row[oy * ow + lo..oy * ow + hi];
                    if g.stride == 1 {
                        let a = (base + lo as isize) as usize;
                        for (d, s) in plane[a..a + src.len()].iter_mut().zip(src) {
                            *d += s;
                        }
                    } else {
                        for (n, s) in src.iter().enumerate() {
                            plane[(base + ((lo + n) * g.stride) as isize) as usize] += s;
                        }
                    }
                });
            }
        });
}

/// Runs `f(image, out_chunk, parallelism)` over the images, in parallel when the batch allows.
fn per_image(
    g: &ConvGeom,
    out: &mut [f32],
    chunk: usize,
    f: impl Fn(usize, &mut [f32], Parallelism) + Sync,
) {
    let par = inner_parallelism(g);
    if matches!(par, Parallelism::None) && g.batch > 1 {
        out.par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(n, o)| f(n, o, par));
    } else {
        for (n, o) in out.chunks_mut(chunk).enumerate() {
            f(n, o, par);
        }
    }
}

/// The convolution of `x` (batch, cin, h, w) with `w` (cout, cin_g, kh, kw), without bias.
pub fn forward(g: &ConvGeom, x: &[f32], w: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; g.output_len()];
    if g.depthwise() {
        depthwise_forward(g, x, w, &mut y);
        return y;
    }
    let (cin_g, cout_g, k_g, hw) = (g.cin_g(), g.cout_g(), g.k_g(), g.out_plane());
    per_image(g, &mut y, g.cout * hw, |n, yn, par| {
        let mut col = if g.pointwise() {
            Vec::new()
        } else {
            vec![0f32; k_g * hw]
        };
        for gi in 0..g.groups {
            let xs = &x[(n * g.cin + gi * cin_g) * g.in_plane()..][..cin_g * g.in_plane()];
            let rhs = if g.pointwise() {
                xs
            } else {
                im2col(g, xs, &mut col);
                &col
            };
            let wg = &w[gi * cout_g * k_g..(gi + 1) * cout_g * k_g];
            matmul(
                &mut yn[gi * cout_g * hw..(gi + 1) * cout_g * hw],
                false,
                [cout_g, hw, k_g],
                Mat::rows(wg, k_g),
                Mat::rows(rhs, hw),
                par,
            );
        }
    });
    y
}

/// The gradient with respect to the input of [`forward`], given the output gradient `dy`.
pub fn input_grad(g: &ConvGeom, dy: &[f32], w: &[f32]) -> Vec<f32> {
    let mut dx = vec![0f32; g.input_len()];
    if g.depthwise() {
        depthwise_input_grad(g, dy, w, &mut dx);
        return dx;
    }
    let (cin_g, cout_g, k_g, hw) = (g.cin_g(), g.cout_g(), g.k_g(), g.out_plane());
    per_image(g, &mut dx, g.cin * g.in_plane(), |n, dxn, par| {
        let mut col = if g.pointwise() {
            Vec::new()
        } else {
            vec![0f32; k_g * hw]
        };
        for gi in 0..g.groups {
            let dys = &dy[(n * g.cout + gi * cout_g) * hw..][..cout_g * hw];
            let wg = &w[gi * cout_g * k_g..(gi + 1) * cout_g * k_g];
            let dst = &mut dxn[gi * cin_g * g.in_plane()..(gi + 1) * cin_g * g.in_plane()];
            let shape = [k_g, hw, cout_g];
            let (a, b) = (Mat::transposed(wg, k_g), Mat::rows(dys, hw));
            if g.pointwise() {
                matmul(dst, false, shape, a, b, par);
            } else {
                matmul(&mut col, false, shape, a, b, par);
                col2im(g, &col, dst);
            }
        }
    });
    dx
}

/// The gradient with respect to the weights of [`forward`], summed over the batch in image order.
pub fn weight_grad(g: &ConvGeom, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let mut per = vec![0f32; g.batch * g.weight_len()];
    if g.depthwise() {
        depthwise_weight_grad(g, x, dy, &mut per);
    } else {
        let (cin_g, cout_g, k_g, hw) = (g.cin_g(), g.cout_g(), g.k_g(), g.out_plane());
        per_image(g, &mut per, g.weight_len(), |n, dwn, par| {
            let mut col = if g.pointwise() {
                Vec::new()
            } else {
                vec![0f32; k_g * hw]
            };
            for gi in 0..g.groups {
                let xs = &x[(n * g.cin + gi * cin_g) * g.in_plane()..][..cin_g * g.in_plane()];
                let rhs = if g.pointwise() {
                    xs
                } else {
                    im2col(g, xs, &mut col);
                    &col
                };
                let dys = &dy[(n * g.cout + gi * cout_g) * hw..][..cout_g * hw];
                matmul(
                    &mut dwn[gi * cout_g * k_g..(gi + 1) * cout_g * k_g],
                    false,
                    [cout_g, k_g, hw],
                    Mat::rows(dys, hw),
                    Mat::transposed(rhs, hw),
                    par,
                );
            }
        });
    }
    sum_images(per, g.weight_len())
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
                g.taps(t / g.kw, t % g.kw, |oy, iy, lo, hi, x0| {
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
                g.taps(t / g.kw, t % g.kw, |oy, iy, lo, hi, x0| {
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
            g.taps(t / g.kw, t % g.kw, |oy, iy, lo, hi, x0| {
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
