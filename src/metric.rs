//! The rectangle metric: IoU of two grasp rectangles, matching, and the accumulator that turns per-image
//! decisions into an accuracy and an IoU sweep.
//!
//! Three IoU modes exist. [`IouMode::Raster`] is the reference's: both quadrilaterals are filled the way
//! scikit-image's `draw.polygon` fills them (a pixel whose centre lies inside, on an edge or on a vertex,
//! by the O'Rourke crossing test of scikit-image 0.16 and later, and no pixel with a negative coordinate,
//! since `polygon` without a shape starts its scan at 0) and pixels are counted. It is computed here as row
//! spans, one span list per polygon, with scikit-image's floating-point test at every pixel near an edge, so
//! the pixel sets are identical (checked against scikit-image 0.26 in `tests/golden.rs`).
//! [`IouMode::RasterBefore018`] fills as scikit-image did before 0.18 (its PR #5029 replaced the test): the
//! half-open crossing test (pnpoly), where a pixel (r, c) is inside when an odd number of edges with
//! `y_i <= r < y_j` (or `y_j <= r < y_i`) cross the row at an x strictly greater than c, so left edges are
//! in and right edges out; computed per row from the crossings, exactly as that formula evaluates them.
//! [`IouMode::Exact`] is the area of the intersection of the two convex hulls (a rounded annotation can be a
//! hair off convex) over the area of their union.
//!
//! A prediction matches a truth rectangle when their angles differ by at most the angle threshold modulo pi
//! (strictly less than it where `angle_inclusive` is false, as the exact-polygon evaluators test it)
//! and the IoU is strictly greater than the IoU threshold; an image succeeds when any of its top-k
//! predictions matches any truth. An image whose rectangle pair fails the angle test counts IoU 0 for that
//! pair, as the reference does. All thresholds live in [`MetricSettings`].
//!
//! [`score_image`] is the one place an image is decided: every command that scores (eval from a CSV or a
//! model, training's validation, visualize, bench, reproduce) hands it the image's ranked predicted
//! rectangles and its truths, and the [`Accumulator`] sums the [`ImageResult`]s it returns.

use crate::grasp::{angle_difference, Point, Rect};
use serde::Serialize;

/// How the IoU of two rectangles is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum IouMode {
    /// Pixel-filled, as scikit-image `draw.polygon` (the reference pipelines) from 0.18 on.
    Raster,
    /// Pixel-filled, as scikit-image `draw.polygon` before 0.18.
    #[serde(rename = "raster-before-0.18")]
    RasterBefore018,
    /// Exact polygon intersection area.
    Exact,
}

/// The IoU thresholds of the sweep every report carries.
pub const SWEEP_THRESHOLDS: [f64; 4] = [0.25, 0.30, 0.35, 0.40];

/// Every threshold of the metric, in one place.
#[derive(Debug, Clone, Serialize)]
pub struct MetricSettings {
    pub iou_mode: IouMode,
    /// A match needs IoU strictly greater than this.
    pub iou_threshold: f64,
    /// A match needs an angle difference (modulo pi) at most this, in radians (strictly below it when
    /// `angle_inclusive` is false).
    pub angle_threshold: f64,
    pub angle_inclusive: bool,
    /// How many of an image's best predictions may match.
    pub top_k: usize,
}

impl MetricSettings {
    /// The reference metric: raster IoU > 0.25, angle within pi/6 (the reference writes `np.pi / 6`), top-1.
    /// Each protocol states its own from this (`Protocol::metric`).
    pub fn reference() -> Self {
        MetricSettings {
            iou_mode: IouMode::Raster,
            iou_threshold: 0.25,
            angle_threshold: std::f64::consts::FRAC_PI_6,
            angle_inclusive: true,
            top_k: 1,
        }
    }

    /// Whether two rectangles' angle difference (modulo pi, in [0, pi/2]) passes the angle test.
    pub fn angle_agrees(&self, difference: f64) -> bool {
        if self.angle_inclusive {
            difference <= self.angle_threshold
        } else {
            difference < self.angle_threshold
        }
    }

    /// Sets the angle threshold from degrees (30 converts to exactly the reference's `np.pi / 6`).
    pub fn with_angle_deg(mut self, deg: f64) -> Self {
        self.angle_threshold = deg.to_radians();
        self
    }

    /// The angle threshold in degrees, as a person wrote it: `pi / 6` is 30, not the 30.000000000000004
    /// that the conversion gives (rounded to nine decimals, far below any threshold's meaning).
    pub fn angle_threshold_deg(&self) -> f64 {
        (self.angle_threshold.to_degrees() * 1e9).round() / 1e9
    }

    /// These settings with the thresholds a user gave in place of their own (the angle in degrees).
    pub fn with_thresholds(mut self, iou_threshold: Option<f64>, angle_deg: Option<f64>) -> Self {
        if let Some(deg) = angle_deg {
            self = self.with_angle_deg(deg);
        }
        if let Some(t) = iou_threshold {
            self.iou_threshold = t;
        }
        self
    }

    /// Whether an image with this best angle-gated IoU succeeds: strictly above the threshold.
    pub fn succeeds(&self, best_iou: f64) -> bool {
        best_iou > self.iou_threshold
    }
}

/// The pixels of a filled polygon as row spans `(row, first column, last column)`, sorted by row then column.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Raster {
    spans: Vec<(i64, i64, i64)>,
    area: i64,
}

impl Raster {
    /// Fills `corners` exactly as `skimage.draw.polygon(rows, cols)` does without a shape argument.
    ///
    /// scikit-image tests every pixel of the bounding box (from 0, not from a negative coordinate) with
    /// O'Rourke's crossing test, and keeps pixels inside, on an edge or on a vertex. Testing every pixel
    /// is slow, so per row this computes where the edges cross it; only the pixels within one of a
    /// crossing are tested exactly, and each run between them takes the answer of one pixel of the run
    /// (the answer cannot change away from a crossing).
    ///
    /// Only pixels with both coordinates in `[0, RASTER_CANVAS)` are counted (`crate::limits`): every
    /// image is far smaller, so a rectangle inside its image is filled exactly as scikit-image fills it,
    /// and one with a side of `1e12` costs at most the canvas's rows of work instead of never ending.
    pub fn fill(corners: &[Point]) -> Raster {
        Self::fill_within(corners, crate::limits::RASTER_CANVAS - 1)
    }

    /// [`Raster::fill`] counting pixels with coordinates up to `last` (inclusive) only.
    fn fill_within(corners: &[Point], last: i64) -> Raster {
        let n = corners.len();
        let Some((row_lo, row_hi, col_lo, col_hi)) = scan_box(corners, last) else {
            return Raster::default();
        };
        let mut spans = Vec::with_capacity((row_hi - row_lo + 1).max(0) as usize);
        let mut area = 0;
        let mut zones: Vec<(i64, i64)> = Vec::with_capacity(2 * n);
        for row in row_lo..=row_hi {
            let y = row as f64;
            zones.clear();
            let mut j = n - 1;
            for i in 0..n {
                let ([xi, yi], [xj, yj]) = (corners[i], corners[j]);
                // Saturating: a far-off corner must not overflow (its zone lies off the canvas anyway).
                let zone = |x: f64| {
                    (
                        (x.floor() as i64).saturating_sub(1),
                        (x.ceil() as i64).saturating_add(1),
                    )
                };
                if (yi - y).abs() < VERTEX_EPS {
                    zones.push(zone(xi));
                }
                if (yi > y) != (yj > y) || (yi < y) != (yj < y) {
                    let x = xi + (y - yi) * (xj - xi) / (yj - yi);
                    zones.push(zone(x));
                }
                j = i;
            }
            zones.sort_unstable();
            let mut run_start: Option<i64> = None;
            let mut push =
                |col: i64, inside: bool, run_start: &mut Option<i64>| match (inside, *run_start) {
                    (true, None) => *run_start = Some(col),
                    (false, Some(start)) => {
                        spans.push((row, start, col - 1));
                        area += col - start;
                        *run_start = None;
                    }
                    _ => {}
                };
            let mut col = col_lo;
            let mut z = 0;
            while col <= col_hi {
                while z < zones.len() && zones[z].1 < col {
                    z += 1;
                }
                if z < zones.len() && zones[z].0 <= col {
                    // Near a crossing: test the pixel itself.
                    push(
                        col,
                        pixel_in_polygon(corners, col as f64, y),
                        &mut run_start,
                    );
                    col += 1;
                } else {
                    // A run with no crossing: one pixel decides for all.
                    let end = if z < zones.len() {
                        zones[z].0 - 1
                    } else {
                        col_hi
                    }
                    .min(col_hi);
                    let inside = pixel_in_polygon(corners, col as f64, y);
                    push(col, inside, &mut run_start);
                    col = end + 1;
                }
            }
            push(col_hi + 1, false, &mut run_start);
        }
        Raster { spans, area }
    }

    /// Fills `corners` as `skimage.draw.polygon(rows, cols)` did before scikit-image 0.18: the same
    /// scanned box, and the half-open crossing test (pnpoly) at each pixel. Per row, the edges that
    /// straddle it half-open give crossings `x = (xj - xi) * (r - yi) / (yj - yi) + xi` (the test's own
    /// expression), and a column c is inside when an odd number of them exceed c: between consecutive
    /// `ceil(x)` the count is constant, so the row's spans follow from the sorted crossings.
    pub fn fill_before_018(corners: &[Point]) -> Raster {
        let n = corners.len();
        let last = crate::limits::RASTER_CANVAS - 1;
        let Some((row_lo, row_hi, col_lo, col_hi)) = scan_box(corners, last) else {
            return Raster::default();
        };
        let mut spans: Vec<(i64, i64, i64)> = Vec::new();
        let mut area = 0;
        let mut edges: Vec<i64> = Vec::with_capacity(n);
        for row in row_lo..=row_hi {
            let y = row as f64;
            edges.clear();
            let mut j = n - 1;
            for i in 0..n {
                let ([xi, yi], [xj, yj]) = (corners[i], corners[j]);
                if (yi <= y && y < yj) || (yj <= y && y < yi) {
                    let x = (xj - xi) * (y - yi) / (yj - yi) + xi;
                    // Columns c >= ceil(x) no longer count this crossing.
                    edges.push(x.ceil().clamp(-1.0, (last + 1) as f64) as i64);
                }
                j = i;
            }
            edges.sort_unstable();
            let m = edges.len();
            // Columns in [edges[k - 1], edges[k]) have k crossings at or left of them, m - k right.
            for k in 0..=m {
                if (m - k).is_multiple_of(2) {
                    continue;
                }
                let lo = if k == 0 {
                    col_lo
                } else {
                    edges[k - 1].max(col_lo)
                };
                let hi = if k == m {
                    col_hi
                } else {
                    (edges[k] - 1).min(col_hi)
                };
                if lo > hi {
                    continue;
                }
                match spans.last_mut() {
                    Some(s) if s.0 == row && s.2 + 1 >= lo => s.2 = s.2.max(hi),
                    _ => spans.push((row, lo, hi)),
                }
                area += hi - lo + 1;
            }
        }
        Raster { spans, area }
    }

    /// Number of pixels.
    pub fn area(&self) -> i64 {
        self.area
    }

    /// Iterates the pixels as (row, column), row-major.
    pub fn pixels(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        self.spans
            .iter()
            .flat_map(|&(r, lo, hi)| (lo..=hi).map(move |c| (r, c)))
    }

    /// Number of pixels in both.
    pub fn intersection(&self, other: &Raster) -> i64 {
        let (a, b) = (&self.spans, &other.spans);
        if a.is_empty() || b.is_empty() || a[a.len() - 1].0 < b[0].0 || b[b.len() - 1].0 < a[0].0 {
            return 0;
        }
        let (mut i, mut j, mut total) = (0, 0, 0);
        while i < a.len() && j < b.len() {
            let row = a[i].0;
            if row < b[j].0 {
                i += 1;
                continue;
            }
            if b[j].0 < row {
                j += 1;
                continue;
            }
            let i_end = i + a[i..].iter().take_while(|s| s.0 == row).count();
            let j_end = j + b[j..].iter().take_while(|s| s.0 == row).count();
            for &(_, alo, ahi) in &a[i..i_end] {
                for &(_, blo, bhi) in &b[j..j_end] {
                    total += (ahi.min(bhi) - alo.max(blo) + 1).max(0);
                }
            }
            i = i_end;
            j = j_end;
        }
        total
    }

    /// Pixel IoU; 0 when either is empty (the reference returns 0 when a polygon has no pixel).
    pub fn iou(&self, other: &Raster) -> f64 {
        if self.area == 0 || other.area == 0 {
            return 0.0;
        }
        let inter = self.intersection(other);
        inter as f64 / (self.area + other.area - inter) as f64
    }
}

/// The pixels `draw.polygon` scans, `(first row, last row, first column, last column)`, with coordinates
/// at most `last`: `minr = int(max(0, r.min()))`, `maxr = int(ceil(r.max()))`, likewise for columns. None
/// for no corner or a non-finite one.
fn scan_box(corners: &[Point], last: i64) -> Option<(i64, i64, i64, i64)> {
    if corners.is_empty() || corners.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let (mut min_r, mut max_r, mut min_c, mut max_c) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &[x, y] in corners {
        min_r = min_r.min(y);
        max_r = max_r.max(y);
        min_c = min_c.min(x);
        max_c = max_c.max(x);
    }
    Some((
        min_r.max(0.0) as i64,
        (max_r.ceil() as i64).min(last),
        min_c.max(0.0) as i64,
        (max_c.ceil() as i64).min(last),
    ))
}

/// scikit-image's vertex tolerance in `point_in_polygon`.
const VERTEX_EPS: f64 = 1e-12;

/// scikit-image's `point_in_polygon` (O'Rourke, Computational Geometry in C, ch. 7): true when the point
/// is inside, on an edge or on a vertex; the same floating-point expressions, so borderline pixels agree.
fn pixel_in_polygon(corners: &[Point], x: f64, y: f64) -> bool {
    let n = corners.len();
    let (mut r_cross, mut l_cross) = (0u32, 0u32);
    let mut x1 = corners[n - 1][0] - x;
    let mut y1 = corners[n - 1][1] - y;
    for &[cx, cy] in corners {
        let x0 = cx - x;
        let y0 = cy - y;
        if -VERTEX_EPS < x0 && x0 < VERTEX_EPS && -VERTEX_EPS < y0 && y0 < VERTEX_EPS {
            return true;
        }
        if (y0 > 0.0) != (y1 > 0.0) && (x0 * y1 - x1 * y0) / (y1 - y0) > 0.0 {
            r_cross += 1;
        }
        if (y0 < 0.0) != (y1 < 0.0) && (x0 * y1 - x1 * y0) / (y1 - y0) < 0.0 {
            l_cross += 1;
        }
        x1 = x0;
        y1 = y0;
    }
    (r_cross & 1) == 1 || (l_cross & 1) == 1
}

/// Signed area (positive when anticlockwise in x-right, y-up axes).
fn signed_area(poly: &[Point]) -> f64 {
    let n = poly.len();
    let mut s = 0.0;
    for i in 0..n {
        let [x0, y0] = poly[i];
        let [x1, y1] = poly[(i + 1) % n];
        s += x0 * y1 - x1 * y0;
    }
    s / 2.0
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull (Andrew's monotone chain), anticlockwise in x-right, y-up axes.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut pts: Vec<Point> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<Point> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Area of the intersection of two convex polygons, both anticlockwise (Sutherland-Hodgman clipping).
pub fn convex_intersection_area(subject: &[Point], clip: &[Point]) -> f64 {
    let mut output: Vec<Point> = subject.to_vec();
    let m = clip.len();
    for e in 0..m {
        if output.is_empty() {
            break;
        }
        let (a, b) = (clip[e], clip[(e + 1) % m]);
        let input = std::mem::take(&mut output);
        let inside = |p: Point| cross(a, b, p) >= 0.0;
        for k in 0..input.len() {
            let cur = input[k];
            let prev = input[(k + input.len() - 1) % input.len()];
            let (cur_in, prev_in) = (inside(cur), inside(prev));
            if cur_in != prev_in {
                output.push(line_intersection(prev, cur, a, b));
            }
            if cur_in {
                output.push(cur);
            }
        }
    }
    if output.len() < 3 {
        0.0
    } else {
        signed_area(&output).abs()
    }
}

fn line_intersection(p: Point, q: Point, a: Point, b: Point) -> Point {
    let d1 = cross(a, b, p);
    let d2 = cross(a, b, q);
    let t = d1 / (d1 - d2);
    [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
}

/// A rectangle prepared for repeated IoU computations in one mode.
#[derive(Debug, Clone)]
pub struct Prepared {
    angle: f64,
    shape: Shape,
}

#[derive(Debug, Clone)]
enum Shape {
    Raster(Raster),
    Exact { hull: Vec<Point>, area: f64 },
}

impl Prepared {
    pub fn new(rect: &Rect, mode: IouMode) -> Prepared {
        let shape = match mode {
            IouMode::Raster => Shape::Raster(Raster::fill(&rect.corners)),
            IouMode::RasterBefore018 => Shape::Raster(Raster::fill_before_018(&rect.corners)),
            IouMode::Exact => {
                let hull = if rect.is_finite() {
                    convex_hull(&rect.corners)
                } else {
                    Vec::new()
                };
                // An area that overflows (corners near 1e300) counts as no rectangle, like a
                // non-finite one: its IoU would be inf / inf.
                let area = if hull.len() >= 3 {
                    signed_area(&hull).abs()
                } else {
                    0.0
                };
                let area = if area.is_finite() { area } else { 0.0 };
                Shape::Exact { hull, area }
            }
        };
        Prepared {
            angle: rect.angle(),
            shape,
        }
    }

    /// IoU with another prepared rectangle of the same mode (angles not looked at).
    pub fn iou(&self, other: &Prepared) -> f64 {
        match (&self.shape, &other.shape) {
            (Shape::Raster(a), Shape::Raster(b)) => a.iou(b),
            (Shape::Exact { hull: a, area: aa }, Shape::Exact { hull: b, area: ba }) => {
                if *aa <= 0.0 || *ba <= 0.0 {
                    return 0.0;
                }
                let inter = convex_intersection_area(a, b);
                let union = aa + ba - inter;
                if union <= 0.0 {
                    0.0
                } else {
                    let v = inter / union;
                    // Clipping far-off polygons can lose precision into NaN: no overlap then.
                    if v.is_nan() {
                        0.0
                    } else {
                        v.clamp(0.0, 1.0)
                    }
                }
            }
            _ => panic!("Prepared::iou: rectangles prepared in different modes"),
        }
    }

    /// IoU if the angles pass the metric's angle test (modulo pi), else 0, as the reference's `iou`.
    pub fn gated_iou(&self, other: &Prepared, params: &MetricSettings) -> f64 {
        if params.angle_agrees(angle_difference(self.angle, other.angle)) {
            self.iou(other)
        } else {
            0.0
        }
    }
}

/// IoU of two rectangles in a mode, angles not looked at.
pub fn iou(a: &Rect, b: &Rect, mode: IouMode) -> f64 {
    Prepared::new(a, mode).iou(&Prepared::new(b, mode))
}

/// The best angle-gated IoU of `prediction` against any of `truths`.
pub fn max_iou(prediction: &Prepared, truths: &[Prepared], params: &MetricSettings) -> f64 {
    truths
        .iter()
        .map(|t| prediction.gated_iou(t, params))
        .fold(0.0, f64::max)
}

/// The best angle-gated IoU of an image: over its first `top_k` predictions (the caller orders them best
/// first) and all truths. The image succeeds at threshold t when this is strictly greater than t.
pub fn image_best_iou(predictions: &[Rect], truths: &[Prepared], params: &MetricSettings) -> f64 {
    predictions
        .iter()
        .take(params.top_k)
        .map(|p| max_iou(&Prepared::new(p, params.iou_mode), truths, params))
        .fold(0.0, f64::max)
}

/// Prepares truth rectangles once per image.
pub fn prepare_all(rects: &[Rect], mode: IouMode) -> Vec<Prepared> {
    rects.iter().map(|r| Prepared::new(r, mode)).collect()
}

/// The outcome for one image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageResult {
    pub image: String,
    pub success: bool,
    pub best_iou: f64,
}

/// Scores one image: its predicted rectangles, best first (the first `top_k` count), against its truths.
pub fn score_image(
    image: &str,
    predictions: &[Rect],
    truths: &[Rect],
    params: &MetricSettings,
) -> ImageResult {
    let best_iou = image_best_iou(predictions, &prepare_all(truths, params.iou_mode), params);
    ImageResult {
        image: image.to_string(),
        success: params.succeeds(best_iou),
        best_iou,
    }
}

/// Sums scored images into the accuracy and the sweep.
pub fn summarize(results: &[ImageResult]) -> Summary {
    let mut acc = Accumulator::default();
    for r in results {
        acc.update(r);
    }
    acc.finish()
}

/// Collects per-image results into the accuracy and the sweep.
#[derive(Debug, Clone, Default)]
pub struct Accumulator {
    images: usize,
    correct: usize,
    sweep_correct: [usize; SWEEP_THRESHOLDS.len()],
}

/// The summary of a scored set of images.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Summary {
    pub images: usize,
    pub correct: usize,
    pub accuracy: f64,
    /// (threshold, accuracy) for each threshold of [`SWEEP_THRESHOLDS`].
    pub sweep: Vec<SweepPoint>,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct SweepPoint {
    pub iou_threshold: f64,
    pub correct: usize,
    pub accuracy: f64,
}

impl Accumulator {
    /// Adds one scored image.
    pub fn update(&mut self, result: &ImageResult) {
        self.images += 1;
        for (count, &t) in self.sweep_correct.iter_mut().zip(&SWEEP_THRESHOLDS) {
            *count += usize::from(result.best_iou > t);
        }
        self.correct += usize::from(result.success);
    }

    pub fn finish(&self) -> Summary {
        let ratio = |c: usize| {
            if self.images == 0 {
                0.0
            } else {
                c as f64 / self.images as f64
            }
        };
        Summary {
            images: self.images,
            correct: self.correct,
            accuracy: ratio(self.correct),
            sweep: SWEEP_THRESHOLDS
                .iter()
                .zip(&self.sweep_correct)
                .map(|(&t, &c)| SweepPoint {
                    iou_threshold: t,
                    correct: c,
                    accuracy: ratio(c),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn angle_thresholds_read_back_as_written() {
        for deg in [30.0, 10.0, 45.0, 12.5, 0.1] {
            let m = MetricSettings::reference().with_angle_deg(deg);
            assert_eq!(m.angle_threshold_deg(), deg);
            assert_eq!(format!("{}", m.angle_threshold_deg()), format!("{deg}"));
        }
        assert_eq!(MetricSettings::reference().angle_threshold_deg(), 30.0);
    }

    use super::*;
    use crate::grasp::Grasp;
    use proptest::prelude::*;

    fn square(x0: f64, y0: f64, side: f64) -> Rect {
        Rect {
            corners: [
                [x0, y0],
                [x0 + side, y0],
                [x0 + side, y0 + side],
                [x0, y0 + side],
            ],
        }
    }

    #[test]
    fn raster_fill_of_integer_square_keeps_its_edges() {
        // Corners 0..4: pixel centres 0..=4 lie inside or on the boundary, which scikit-image keeps: 25.
        let r = Raster::fill(&square(0.0, 0.0, 4.0).corners);
        assert_eq!(r.area(), 25);
        assert!(r
            .pixels()
            .all(|(row, col)| (0..=4).contains(&row) && (0..=4).contains(&col)));
    }

    #[test]
    fn raster_drops_negative_coordinates() {
        let r = Raster::fill(&square(-2.0, -2.0, 4.0).corners);
        assert_eq!(r.area(), 9);
    }

    #[test]
    fn raster_fill_equals_testing_every_pixel() {
        let g = Grasp {
            x: 40.3,
            y: 37.9,
            angle: 0.7,
            opening: 31.0,
            jaw: 12.5,
        };
        let r = g.to_rect();
        let fast: Vec<(i64, i64)> = Raster::fill(&r.corners).pixels().collect();
        let mut slow = Vec::new();
        for row in 0..80 {
            for col in 0..80 {
                if pixel_in_polygon(&r.corners, col as f64, row as f64) {
                    slow.push((row, col));
                }
            }
        }
        assert_eq!(fast, slow);
    }

    #[test]
    fn hand_computed_ious() {
        // Two 4x4 squares overlapping by half: exact 8 / 24 = 1/3; raster 5x3 / (25 + 25 - 15) = 3/7.
        let a = square(0.0, 0.0, 4.0);
        let b = square(2.0, 0.0, 4.0);
        assert!((iou(&a, &b, IouMode::Exact) - 1.0 / 3.0).abs() < 1e-12);
        assert!((iou(&a, &b, IouMode::Raster) - 3.0 / 7.0).abs() < 1e-12);
        // A unit square and the same square turned 45 degrees about its centre:
        // intersection is a regular octagon of area 2(sqrt 2 - 1), union 2 - that.
        let g = Grasp {
            x: 0.5,
            y: 0.5,
            angle: 0.0,
            opening: 1.0,
            jaw: 1.0,
        };
        let turned = Grasp {
            angle: std::f64::consts::FRAC_PI_4,
            ..g
        };
        let oct = 2.0 * (2f64.sqrt() - 1.0);
        let expected = oct / (2.0 - oct);
        assert!((iou(&g.to_rect(), &turned.to_rect(), IouMode::Exact) - expected).abs() < 1e-12);
        // Disjoint.
        assert_eq!(iou(&a, &square(10.0, 10.0, 2.0), IouMode::Exact), 0.0);
        assert_eq!(iou(&a, &square(10.0, 10.0, 2.0), IouMode::Raster), 0.0);
    }

    #[test]
    fn angle_gate_and_strict_threshold() {
        let params = MetricSettings {
            iou_mode: IouMode::Exact,
            ..MetricSettings::reference()
        };
        let truth = Grasp {
            x: 50.0,
            y: 50.0,
            angle: 0.0,
            opening: 40.0,
            jaw: 20.0,
        };
        let truths = prepare_all(&[truth.to_rect()], IouMode::Exact);
        let at = |deg: f64| {
            let g = Grasp {
                angle: deg.to_radians(),
                ..truth
            };
            image_best_iou(&[g.to_rect()], &truths, &params)
        };
        assert!(at(29.0) > 0.25);
        assert_eq!(at(31.0), 0.0);
        assert_eq!(at(180.0 - 31.0), 0.0);
        assert!(at(180.0 - 29.0) > 0.25);
        // Exactly at the IoU threshold is not a match.
        assert!(!params.succeeds(0.25));
        assert!(params.succeeds(0.2500001));
        let scored = |best_iou: f64| ImageResult {
            image: String::new(),
            success: params.succeeds(best_iou),
            best_iou,
        };
        let s = summarize(&[scored(0.25), scored(0.2500001)]);
        assert_eq!((s.images, s.correct), (2, 1));
        assert_eq!(s.sweep[0].correct, 1);
        assert_eq!(s.sweep[1].correct, 0);
    }

    #[test]
    fn top_k_looks_at_k_predictions_only() {
        let truth = square(0.0, 0.0, 10.0);
        let miss = square(100.0, 100.0, 10.0);
        let truths = prepare_all(&[truth], IouMode::Raster);
        let mut params = MetricSettings::reference();
        assert_eq!(image_best_iou(&[miss, truth], &truths, &params), 0.0);
        params.top_k = 2;
        assert_eq!(image_best_iou(&[miss, truth], &truths, &params), 1.0);
    }

    #[test]
    fn raster_work_is_bounded_by_the_canvas() {
        // `pcd0100,300,200,0.1,50,1e12,0.9`: the jaw of 1e12 pixels used to make the fill walk 1e12 rows.
        let g = Grasp {
            x: 300.0,
            y: 200.0,
            angle: 0.1,
            opening: 50.0,
            jaw: 1e12,
        };
        let start = std::time::Instant::now();
        let huge = Raster::fill(&g.to_rect().corners);
        let canvas = crate::limits::RASTER_CANVAS;
        assert!(huge.area() > 0 && huge.area() <= canvas * canvas);
        assert!(huge
            .pixels()
            .all(|(r, c)| (0..canvas).contains(&r) && (0..canvas).contains(&c)));
        let truth = Raster::fill(&square(280.0, 180.0, 40.0).corners);
        assert!(huge.iou(&truth) < 0.01);
        assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
        // Corners at +-1e300 and infinities must not overflow.
        let far = [
            [-1e300, -1e300],
            [1e300, -1e300],
            [1e300, 1e300],
            [-1e300, 1e300],
        ];
        assert!(Raster::fill(&far).area() <= canvas * canvas);
        assert_eq!(
            Raster::fill(&[[0.0, 0.0], [f64::INFINITY, 0.0], [0.0, 1.0]]).area(),
            0
        );
    }

    #[test]
    fn exact_iou_of_overflowing_rectangles_is_zero_not_nan() {
        // Found by tests/robustness.rs: corners near 1e300 made the areas infinite and the IoU NaN.
        let a = Grasp {
            x: 1e12,
            y: -1e300,
            angle: 1e12,
            opening: -1e300,
            jaw: -1e300,
        };
        let b = Grasp {
            x: 0.0,
            y: 0.0,
            angle: 0.0,
            opening: 2026.000819700392,
            jaw: 1e12,
        };
        for mode in [IouMode::Exact, IouMode::Raster] {
            let v = iou(&a.to_rect(), &b.to_rect(), mode);
            assert!((0.0..=1.0).contains(&v), "{mode:?}: {v}");
        }
    }

    fn arb_grasp() -> impl Strategy<Value = Grasp> {
        (
            // Centres far enough from 0 that no corner goes negative, even moved by 15 px.
            60.0..200.0f64,
            60.0..200.0f64,
            -1.57..1.57f64,
            2.0..60.0f64,
            2.0..40.0f64,
        )
            .prop_map(|(x, y, angle, opening, jaw)| Grasp {
                x,
                y,
                angle,
                opening,
                jaw,
            })
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_and_bounded(a in arb_grasp(), b in arb_grasp()) {
            for mode in [IouMode::Raster, IouMode::Exact] {
                let ab = iou(&a.to_rect(), &b.to_rect(), mode);
                let ba = iou(&b.to_rect(), &a.to_rect(), mode);
                prop_assert!((ab - ba).abs() < 1e-9, "{mode:?}: {ab} vs {ba}");
                prop_assert!((0.0..=1.0).contains(&ab));
            }
        }

        /// The bounded fill equals the unbounded one (scikit-image's) for any rectangle inside its image,
        /// even with the canvas cut down to the image itself.
        #[test]
        fn bounded_raster_equals_unbounded_inside_the_image(
            size in 16i64..1024,
            fx in 0.0..1.0f64, fy in 0.0..1.0f64,
            angle in -3.2..3.2f64, fo in 0.0..1.0f64, fj in 0.0..1.0f64,
        ) {
            let side = size as f64 - 1.0;
            let (opening, jaw) = (fo * side * 0.7, fj * side * 0.7);
            let reach = 0.5 * opening.hypot(jaw); // centre to corner, at any angle
            let g = Grasp {
                x: reach + fx * (side - 2.0 * reach),
                y: reach + fy * (side - 2.0 * reach),
                angle,
                opening,
                jaw,
            };
            let r = g.to_rect();
            prop_assume!(r.corners.iter().flatten().all(|&v| (0.0..=side).contains(&v)));
            let unbounded = Raster::fill_within(&r.corners, i64::MAX / 2);
            prop_assert_eq!(&Raster::fill_within(&r.corners, size - 1), &unbounded);
            prop_assert_eq!(&Raster::fill(&r.corners), &unbounded);
        }

        #[test]
        fn exact_iou_with_itself_is_one(a in arb_grasp()) {
            let r = a.to_rect();
            prop_assert!((iou(&r, &r, IouMode::Exact) - 1.0).abs() < 1e-9);
        }

        #[test]
        fn iou_unchanged_when_both_move(a in arb_grasp(), b in arb_grasp(),
                                        dx in -15.0..15.0f64, dy in -15.0..15.0f64,
                                        ix in -15i32..15, iy in -15i32..15) {
            let (ra, rb) = (a.to_rect(), b.to_rect());
            let before = iou(&ra, &rb, IouMode::Exact);
            let after = iou(&ra.translated(dx, dy), &rb.translated(dx, dy), IouMode::Exact);
            prop_assert!((before - after).abs() < 1e-9);
            // Raster: whole-pixel moves that keep every coordinate non-negative.
            let (fx, fy) = (ix as f64, iy as f64);
            let before = iou(&ra, &rb, IouMode::Raster);
            let after = iou(&ra.translated(fx, fy), &rb.translated(fx, fy), IouMode::Raster);
            prop_assert!((before - after).abs() < 1e-12);
        }
    }
}
