//! Maps -> grasps: the post-processing that turns the network's four maps into ranked grasps.
//!
//! compat follows the reference `post_process_output` + `detect_grasps` exactly: angle = atan2(sin, cos) / 2,
//! width = map x 150; Gaussian blur with scipy semantics (mode "nearest", truncate 4, radius
//! int(4 sigma + 0.5), sigma 2 for Q and angle, 1 for width); peaks by scikit-image `peak_local_max`
//! semantics: a pixel equal to the maximum of its 41x41 window (nearest-mode maximum filter) and strictly
//! above 0.2, not within 20 px of the border, no peak at all when every pixel equals its window maximum (a
//! flat image), candidates ordered by decreasing Q (ties in row-major order, as numpy's stable sort) and any
//! candidate closer than 20 px (Chebyshev) to an accepted one dropped. The jaw size is opening / 2.
//! strict blurs cos and sin and takes the angle afterwards, since blurring the angle mixes values across the
//! +-pi/2 wrap.
//!
//! Only the Q map is blurred whole: angle and width are needed only at the peaks, so they are blurred at
//! those pixels alone (the same weighted sum the full filter would compute there). Everything is in f64, as
//! scikit-image's `gaussian` computes; float32 maps are widened on input.

use crate::grasp::Grasp;
use crate::{Error, Result};
use cfra_kernels::simd::{per_path, Arith, Path};
use serde::Serialize;

/// The four network output maps of one image, row-major, `height x width`.
#[derive(Debug, Clone, PartialEq)]
pub struct Maps {
    pub height: usize,
    pub width: usize,
    pub q: Vec<f64>,
    pub cos: Vec<f64>,
    pub sin: Vec<f64>,
    /// The width map as the network gives it (divided by the width scale, 150).
    pub opening: Vec<f64>,
}

impl Maps {
    /// Checks that every map has `height * width` values.
    pub fn new(
        height: usize,
        width: usize,
        q: Vec<f64>,
        cos: Vec<f64>,
        sin: Vec<f64>,
        opening: Vec<f64>,
    ) -> Result<Maps> {
        let n = height * width;
        for (name, m) in [("q", &q), ("cos", &cos), ("sin", &sin), ("width", &opening)] {
            if m.len() != n {
                return Err(Error::Invalid(format!(
                    "map {name} has {} values, expected {height}x{width} = {n}",
                    m.len()
                )));
            }
        }
        Ok(Maps {
            height,
            width,
            q,
            cos,
            sin,
            opening,
        })
    }
}

/// Every setting of the decoding, in one place.
#[derive(Debug, Clone, Serialize)]
pub struct DecodeSettings {
    pub q_sigma: f64,
    pub angle_sigma: f64,
    pub width_sigma: f64,
    /// Peak window half-size, border exclusion and minimum spacing, in pixels.
    pub min_distance: usize,
    /// A peak's blurred Q must be strictly greater than this.
    pub threshold: f64,
    /// The width map is multiplied by this to give pixels.
    pub width_scale: f64,
    /// strict: blur cos and sin, then take the angle; compat: blur the angle.
    pub blur_vectors: bool,
}

impl DecodeSettings {
    /// GR-ConvNet's (v0.3.0 and later); each protocol states its own from this (`Protocol::decode`).
    pub fn reference() -> Self {
        DecodeSettings {
            q_sigma: 2.0,
            angle_sigma: 2.0,
            width_sigma: 1.0,
            min_distance: 20,
            threshold: 0.2,
            width_scale: 150.0,
            blur_vectors: false,
        }
    }
}

/// A decoded grasp with its blurred quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScoredGrasp {
    #[serde(flatten)]
    pub grasp: Grasp,
    pub quality: f64,
}

/// scipy's `_gaussian_kernel1d(sigma, 0, radius)` with radius = int(truncate * sigma + 0.5), truncate = 4.
pub fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let radius = (4.0 * sigma + 0.5) as i64;
    let s2 = sigma * sigma;
    let mut k: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 / s2 * (x * x) as f64).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// Separable Gaussian blur, mode "nearest" (edge values repeated), as `scipy.ndimage.gaussian_filter`.
///
/// The kernel is symmetric, so each output sums w0 x0 + sum_t w_t (x_-t + x_t). The same code is
/// compiled for each of the kernels' vector paths (`cfra_kernels::simd`) and runs on the one the CPU
/// takes; multiply and add are never fused, so every path gives the same bits.
pub fn gaussian_blur(img: &[f64], height: usize, width: usize, sigma: f64) -> Vec<f64> {
    gaussian_blur_on(Path::detected(), img, height, width, sigma)
}

per_path!(fn gaussian_blur_on(img: &[f64], height: usize, width: usize, sigma: f64) -> Vec<f64> => gaussian_blur_with);

/// The blur's body; `A` marks the path it is compiled for and is otherwise unused.
#[allow(clippy::extra_unused_type_parameters)]
#[inline(always)]
fn gaussian_blur_with<A: Arith>(img: &[f64], height: usize, width: usize, sigma: f64) -> Vec<f64> {
    let k = gaussian_kernel(sigma);
    let r = k.len() / 2;
    // Along the rows axis first (scipy's axis order), whole rows at a time so the inner loops vectorise.
    let mut tmp = vec![0.0; img.len()];
    let row = |y: usize| &img[y * width..(y + 1) * width];
    for y in 0..height {
        let out = &mut tmp[y * width..(y + 1) * width];
        for (o, &v) in out.iter_mut().zip(row(y)) {
            *o = k[r] * v;
        }
        for t in 1..=r {
            let (above, below) = (row(y.saturating_sub(t)), row((y + t).min(height - 1)));
            for ((o, &a), &b) in out.iter_mut().zip(above).zip(below) {
                *o += k[r + t] * (a + b);
            }
        }
    }
    let mut out = vec![0.0; img.len()];
    let mut padded = vec![0.0; width + 2 * r];
    for y in 0..height {
        let src = &tmp[y * width..(y + 1) * width];
        padded[..r].fill(src[0]);
        padded[r..r + width].copy_from_slice(src);
        padded[r + width..].fill(src[width - 1]);
        let dst = &mut out[y * width..(y + 1) * width];
        for (o, &v) in dst.iter_mut().zip(&padded[r..r + width]) {
            *o = k[r] * v;
        }
        for t in 1..=r {
            let (left, right) = (&padded[r - t..r - t + width], &padded[r + t..r + t + width]);
            for ((o, &a), &b) in dst.iter_mut().zip(left).zip(right) {
                *o += k[r + t] * (a + b);
            }
        }
    }
    out
}

/// Index `i + t - r` clamped into `0..n` (mode "nearest").
fn clamp_index(i: usize, t: usize, r: usize, n: usize) -> usize {
    (i + t).saturating_sub(r).min(n - 1)
}

/// The blurred value of one pixel: the full filter's weighted sum at (row, col) alone.
fn blur_at(
    value: impl Fn(usize) -> f64,
    height: usize,
    width: usize,
    kernel: &[f64],
    row: usize,
    col: usize,
) -> f64 {
    let r = kernel.len() / 2;
    let mut total = 0.0;
    for (a, &wa) in kernel.iter().enumerate() {
        let y = clamp_index(row, a, r, height);
        let mut line = 0.0;
        for (b, &wb) in kernel.iter().enumerate() {
            line += wb * value(y * width + clamp_index(col, b, r, width));
        }
        total += wa * line;
    }
    total
}

/// The larger of two numbers that are not NaN (one instruction, unlike `f64::max`).
#[inline(always)]
fn larger(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// Maximum over the (2 r + 1)^2 window of every pixel, mode "nearest", as `scipy.ndimage.maximum_filter`
/// (separable: a maximum is exact, so the order of the passes does not matter).
///
/// Each pass doubles windows (1, 2, 4, ... 32 elements) by element-wise maxima of shifted copies and
/// takes a window of 2 r + 1 as the maximum of two overlapping power-of-two windows (see `window_max`).
pub fn max_filter(img: &[f64], height: usize, width: usize, r: usize) -> Vec<f64> {
    max_filter_on(Path::detected(), img, height, width, r)
}

per_path!(fn max_filter_on(img: &[f64], height: usize, width: usize, r: usize) -> Vec<f64> => max_filter_with);

/// The maximum filter's body; `A` marks the path it is compiled for and is otherwise unused.
#[allow(clippy::extra_unused_type_parameters)]
#[inline(always)]
fn max_filter_with<A: Arith>(img: &[f64], height: usize, width: usize, r: usize) -> Vec<f64> {
    let w = 2 * r + 1;
    // Horizontal: each edge-padded row, then windows doubled in place.
    let padded_width = width + 2 * r;
    let mut rows = vec![0.0; img.len()];
    let (mut a, mut b) = (vec![0.0; padded_width], vec![0.0; padded_width]);
    for y in 0..height {
        let src = &img[y * width..(y + 1) * width];
        a[..r].fill(src[0]);
        a[r..r + width].copy_from_slice(src);
        a[r + width..].fill(src[width - 1]);
        window_max(&mut a, &mut b, 1, w, &mut rows[y * width..(y + 1) * width]);
    }
    // Vertical: the same on whole rows (a row is one element of stride `width`).
    let mut a = Vec::with_capacity((height + 2 * r) * width);
    for p in 0..height + 2 * r {
        let y = p.saturating_sub(r).min(height - 1);
        a.extend_from_slice(&rows[y * width..(y + 1) * width]);
    }
    let mut b = vec![0.0; a.len()];
    let mut out = vec![0.0; img.len()];
    window_max(&mut a, &mut b, width, w, &mut out);
    out
}

/// Sliding maximum over `w` consecutive elements of stride `stride` in `a` (its length is
/// (n + w - 1) x stride), written to `out` (n x stride): windows of 1, 2, 4, ... elements are doubled by
/// an element-wise maximum of shifted copies, then a window of w is the maximum of two overlapping
/// power-of-two windows. Every step is a plain element-wise loop, which vectorises.
#[inline(always)]
fn window_max(a: &mut Vec<f64>, b: &mut Vec<f64>, stride: usize, w: usize, out: &mut [f64]) {
    let len = a.len();
    let mut span = 1;
    while span * 2 <= w {
        let shift = span * stride;
        for ((o, &x), &y) in b[..len - shift]
            .iter_mut()
            .zip(&a[..len - shift])
            .zip(&a[shift..])
        {
            *o = larger(x, y);
        }
        std::mem::swap(a, b);
        span *= 2;
    }
    let shift = (w - span) * stride;
    for ((o, &x), &y) in out.iter_mut().zip(&a[..]).zip(&a[shift..]) {
        *o = larger(x, y);
    }
}

/// `peak_local_max(img, min_distance, threshold_abs, num_peaks = k)` with scikit-image's semantics;
/// returns (row, col) best first.
pub fn peak_local_max(
    img: &[f64],
    height: usize,
    width: usize,
    min_distance: usize,
    threshold: f64,
    k: usize,
) -> Vec<(usize, usize)> {
    if img.is_empty() || k == 0 {
        return Vec::new();
    }
    // scikit-image finds no peak when every pixel equals its window maximum, which happens only when
    // every pixel has the same value.
    if img.iter().all(|&v| v == img[0]) {
        return Vec::new();
    }
    let maxed = max_filter(img, height, width, min_distance);
    let mut candidates: Vec<(usize, usize)> = Vec::new();
    let border = min_distance;
    if height > 2 * border && width > 2 * border {
        for y in border..height - border {
            for x in border..width - border {
                let i = y * width + x;
                if img[i] == maxed[i] && img[i] > threshold {
                    candidates.push((y, x));
                }
            }
        }
    }
    // Highest first; the sort is stable so ties stay in row-major order, like numpy's stable argsort.
    candidates.sort_by(|a, b| img[b.0 * width + b.1].total_cmp(&img[a.0 * width + a.1]));
    let mut accepted: Vec<(usize, usize)> = Vec::with_capacity(k.min(candidates.len()));
    for &(y, x) in &candidates {
        let near = accepted
            .iter()
            .any(|&(ay, ax)| ay.abs_diff(y).max(ax.abs_diff(x)) < min_distance);
        if !near {
            accepted.push((y, x));
            if accepted.len() == k {
                break;
            }
        }
    }
    accepted
}

/// The rectangles of up to `k` decoded grasps, best first: what the metric scores.
pub fn decode_rects(maps: &Maps, params: &DecodeSettings, k: usize) -> Vec<crate::grasp::Rect> {
    decode(maps, params, k)
        .iter()
        .map(|g| g.grasp.to_rect())
        .collect()
}

/// Decodes up to `k` grasps from the maps, best first.
pub fn decode(maps: &Maps, params: &DecodeSettings, k: usize) -> Vec<ScoredGrasp> {
    let (h, w) = (maps.height, maps.width);
    if h == 0 || w == 0 {
        return Vec::new();
    }
    let q = gaussian_blur(&maps.q, h, w, params.q_sigma);
    let peaks = peak_local_max(&q, h, w, params.min_distance, params.threshold, k);
    let angle_kernel = gaussian_kernel(params.angle_sigma);
    let width_kernel = gaussian_kernel(params.width_sigma);
    peaks
        .into_iter()
        .map(|(row, col)| {
            let angle = if params.blur_vectors {
                let c = blur_at(|i| maps.cos[i], h, w, &angle_kernel, row, col);
                let s = blur_at(|i| maps.sin[i], h, w, &angle_kernel, row, col);
                s.atan2(c) / 2.0
            } else {
                blur_at(
                    |i| maps.sin[i].atan2(maps.cos[i]) / 2.0,
                    h,
                    w,
                    &angle_kernel,
                    row,
                    col,
                )
            };
            let opening = blur_at(
                |i| maps.opening[i] * params.width_scale,
                h,
                w,
                &width_kernel,
                row,
                col,
            );
            ScoredGrasp {
                grasp: Grasp {
                    x: col as f64,
                    y: row as f64,
                    angle,
                    opening,
                    jaw: opening / 2.0,
                },
                quality: q[row * w + col],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_matches_scipy_radius_and_sums_to_one() {
        assert_eq!(gaussian_kernel(2.0).len(), 17);
        assert_eq!(gaussian_kernel(1.0).len(), 9);
        assert!((gaussian_kernel(2.0).iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn blur_keeps_constants_and_matches_point_blur() {
        let (h, w) = (30, 25);
        let img: Vec<f64> = (0..h * w).map(|i| ((i * 37) % 11) as f64).collect();
        let full = gaussian_blur(&img, h, w, 2.0);
        let k = gaussian_kernel(2.0);
        for &(y, x) in &[(0, 0), (5, 7), (29, 24), (15, 0)] {
            let p = blur_at(|i| img[i], h, w, &k, y, x);
            assert!((p - full[y * w + x]).abs() < 1e-12);
        }
        let flat = gaussian_blur(&vec![3.0; h * w], h, w, 1.0);
        assert!(flat.iter().all(|v| (v - 3.0).abs() < 1e-12));
    }

    #[test]
    fn max_filter_matches_naive() {
        let (h, w, r) = (23, 31, 4);
        let img: Vec<f64> = (0..h * w).map(|i| ((i * 7919) % 101) as f64).collect();
        let fast = max_filter(&img, h, w, r);
        for y in 0..h {
            for x in 0..w {
                let mut m = f64::MIN;
                for dy in -(r as i64)..=r as i64 {
                    for dx in -(r as i64)..=r as i64 {
                        let yy = (y as i64 + dy).clamp(0, h as i64 - 1) as usize;
                        let xx = (x as i64 + dx).clamp(0, w as i64 - 1) as usize;
                        m = m.max(img[yy * w + xx]);
                    }
                }
                assert_eq!(fast[y * w + x], m, "at {y},{x}");
            }
        }
    }

    #[test]
    fn single_blob_decodes_to_its_centre() {
        let (h, w) = (100, 120);
        let mut maps = Maps::new(
            h,
            w,
            vec![0.0; h * w],
            vec![0.0; h * w],
            vec![0.0; h * w],
            vec![0.0; h * w],
        )
        .unwrap();
        let angle: f64 = 0.3;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let d2 = (y as f64 - 40.0).powi(2) + (x as f64 - 70.0).powi(2);
                maps.q[i] = (-d2 / 50.0).exp();
                maps.cos[i] = (2.0 * angle).cos();
                maps.sin[i] = (2.0 * angle).sin();
                maps.opening[i] = 0.2;
            }
        }
        for params in [
            DecodeSettings::reference(),
            DecodeSettings {
                blur_vectors: true,
                ..DecodeSettings::reference()
            },
        ] {
            let g = decode(&maps, &params, 3);
            assert_eq!(g.len(), 1, "one blob, one peak");
            assert_eq!((g[0].grasp.y, g[0].grasp.x), (40.0, 70.0));
            assert!((g[0].grasp.angle - angle).abs() < 1e-9);
            assert!((g[0].grasp.opening - 30.0).abs() < 1e-9);
            assert!((g[0].grasp.jaw - 15.0).abs() < 1e-9);
        }
    }

    #[test]
    fn flat_and_low_maps_have_no_peak() {
        let (h, w) = (64, 64);
        let flat = vec![0.9; h * w];
        assert!(peak_local_max(&flat, h, w, 20, 0.2, 5).is_empty());
        let mut low = vec![0.0; h * w];
        low[32 * w + 32] = 0.15;
        assert!(peak_local_max(&low, h, w, 20, 0.2, 5).is_empty());
    }

    #[test]
    fn peaks_near_the_border_and_close_plateaus_are_dropped() {
        let (h, w) = (80, 80);
        let mut img = vec![0.0; h * w];
        img[10 * w + 40] = 1.0; // in the border band
        img[40 * w + 40] = 0.8;
        img[40 * w + 45] = 0.8; // 5 px from an equal peak: suppressed
        img[40 * w + 30] = 0.5; // not the window maximum
        let p = peak_local_max(&img, h, w, 20, 0.2, 10);
        assert_eq!(p, vec![(40, 40)]);
    }
}
