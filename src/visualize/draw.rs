//! Drawing primitives on `image::RgbImage`: text in the embedded DejaVu Sans (the `dejavu` crate; Bitstream
//! Vera licence, DejaVu changes public domain, so it may be embedded), thick line segments, grasp
//! rectangles with heavier jaw edges, maps through a colormap (the `colorous` crate), and colour bars with
//! tick labels. Everything is deterministic: no anti-aliasing that depends on the platform, the same
//! glyph rasteriser everywhere.

use crate::grasp::Rect;
use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage};
use std::sync::OnceLock;

pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
pub const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
pub const GREY: Rgb<u8> = Rgb([120, 120, 120]);
/// Truth rectangles.
pub const TRUTH: Rgb<u8> = Rgb([40, 220, 60]);
/// Predicted rectangles.
pub const PREDICTED: Rgb<u8> = Rgb([235, 40, 40]);

/// The embedded font.
pub fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(dejavu::sans::regular()).expect("the embedded DejaVu Sans parses")
    })
}

/// Draws `text` with its top-left corner at (x, y), `size` pixels high.
pub fn text(img: &mut RgbImage, x: i32, y: i32, size: f32, colour: Rgb<u8>, text: &str) {
    imageproc::drawing::draw_text_mut(img, colour, x, y, PxScale::from(size), font(), text);
}

/// Width and height of `text` at `size`.
pub fn text_size(size: f32, text: &str) -> (u32, u32) {
    imageproc::drawing::text_size(PxScale::from(size), font(), text)
}

/// A line segment `thickness` pixels wide (parallel one-pixel lines).
pub fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), thickness: u32, colour: Rgb<u8>) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt().max(1e-6);
    let (nx, ny) = (-dy / len, dx / len);
    let t = thickness.max(1) as f32;
    let steps = (2.0 * t) as i32;
    for k in 0..=steps {
        let off = (k as f32 / steps.max(1) as f32 - 0.5) * (t - 1.0);
        imageproc::drawing::draw_line_segment_mut(
            img,
            (a.0 + nx * off, a.1 + ny * off),
            (b.0 + nx * off, b.1 + ny * off),
            colour,
        );
    }
}

/// A grasp rectangle (corners in (x = column, y = row) pixels, scaled by `scale` and shifted by
/// `offset`): the jaw edges (corner 1 -> 2 and 3 -> 0, where the gripper plates sit) heavier than the
/// opening edges.
pub fn grasp_rect(img: &mut RgbImage, r: &Rect, scale: f32, offset: (i32, i32), colour: Rgb<u8>) {
    let p: Vec<(f32, f32)> = r
        .corners
        .iter()
        .map(|c| {
            (
                c[0] as f32 * scale + offset.0 as f32,
                c[1] as f32 * scale + offset.1 as f32,
            )
        })
        .collect();
    line(img, p[0], p[1], 1, colour);
    line(img, p[2], p[3], 1, colour);
    line(img, p[1], p[2], 3, colour);
    line(img, p[3], p[0], 3, colour);
}

/// How a map's values become colours.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    pub gradient: colorous::Gradient,
    pub lo: f64,
    pub hi: f64,
}

impl Scale {
    pub fn colour(&self, v: f64) -> Rgb<u8> {
        let t = if v.is_finite() {
            ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = self.gradient.eval_continuous(t);
        Rgb([c.r, c.g, c.b])
    }
}

/// Paints a row-major `h x w` map into `img` at `offset`, resized to `side x side` (nearest pixel).
pub fn map(
    img: &mut RgbImage,
    values: &[f64],
    (h, w): (usize, usize),
    side: u32,
    offset: (u32, u32),
    scale: &Scale,
) {
    for y in 0..side {
        let r = (y as usize * h / side as usize).min(h - 1);
        for x in 0..side {
            let c = (x as usize * w / side as usize).min(w - 1);
            img.put_pixel(offset.0 + x, offset.1 + y, scale.colour(values[r * w + c]));
        }
    }
}

/// A vertical colour bar `width x height` at `offset` with `ticks` (value, label), high values on top.
pub fn colour_bar(
    img: &mut RgbImage,
    scale: &Scale,
    (width, height): (u32, u32),
    offset: (u32, u32),
    ticks: &[(f64, String)],
) {
    for y in 0..height {
        let t = 1.0 - y as f64 / (height - 1).max(1) as f64;
        let c = scale.colour(scale.lo + t * (scale.hi - scale.lo));
        for x in 0..width {
            img.put_pixel(offset.0 + x, offset.1 + y, c);
        }
    }
    for (v, label) in ticks {
        let t = (v - scale.lo) / (scale.hi - scale.lo);
        let y = offset.1 as f32 + (1.0 - t as f32) * (height - 1) as f32;
        let x = (offset.0 + width) as f32;
        line(img, (x, y), (x + 3.0, y), 1, BLACK);
        // Labels stay beside the bar: the end ticks' labels move inwards.
        let ty = (y as i32 - 6).clamp(offset.1 as i32, (offset.1 + height) as i32 - 13);
        text(img, x as i32 + 5, ty, 12.0, BLACK, label);
    }
}

/// Copies `src` into `dst` at `offset`.
pub fn blit(dst: &mut RgbImage, src: &RgbImage, offset: (u32, u32)) {
    for (x, y, p) in src.enumerate_pixels() {
        if offset.0 + x < dst.width() && offset.1 + y < dst.height() {
            dst.put_pixel(offset.0 + x, offset.1 + y, *p);
        }
    }
}
