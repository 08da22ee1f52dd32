//! Training curves from a run's log: the loss terms per epoch on a logarithmic axis (they span orders of
//! magnitude) and the validation accuracy per epoch in percent, side by side, with axes, ticks and a
//! legend.

use super::draw::{self, BLACK, GREY, WHITE};
use crate::train::EpochLog;
use image::{Rgb, RgbImage};

const W: u32 = 520;
const H: u32 = 340;
const LEFT: u32 = 62;
const RIGHT: u32 = 16;
const TOP: u32 = 34;
const BOTTOM: u32 = 44;

fn category(i: usize) -> Rgb<u8> {
    let c = colorous::CATEGORY10[i % 10];
    Rgb([c.r, c.g, c.b])
}

/// One chart: series of (epoch, value) drawn into `img` at `x0`, y from `lo` to `hi` (already
/// transformed), with y tick labels and a legend.
struct Chart<'a> {
    title: &'a str,
    y_label: &'a str,
    epochs: usize,
    lo: f64,
    hi: f64,
    y_ticks: Vec<(f64, String)>,
}

impl Chart<'_> {
    fn draw(&self, img: &mut RgbImage, x0: u32, series: &[(&str, Vec<f64>)]) {
        let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
        let (ox, oy) = (x0 + LEFT, TOP);
        let px =
            |e: f64| ox as f32 + ((e - 1.0) / (self.epochs.max(2) - 1) as f64) as f32 * pw as f32;
        let py = |v: f64| {
            let t = ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0);
            oy as f32 + (1.0 - t as f32) * ph as f32
        };
        draw::text(img, (x0 + LEFT) as i32, 8, 15.0, BLACK, self.title);
        for (v, label) in &self.y_ticks {
            let y = py(*v);
            draw::line(
                img,
                (ox as f32, y),
                ((ox + pw) as f32, y),
                1,
                Rgb([225, 225, 225]),
            );
            let (tw, _) = draw::text_size(12.0, label);
            draw::text(
                img,
                ox as i32 - tw as i32 - 6,
                y as i32 - 7,
                12.0,
                BLACK,
                label,
            );
        }
        let step = (self.epochs / 6).max(1);
        for e in (1..=self.epochs).filter(|e| *e == 1 || e % step == 0) {
            let x = px(e as f64);
            draw::line(
                img,
                (x, (oy + ph) as f32),
                (x, (oy + ph + 4) as f32),
                1,
                BLACK,
            );
            let label = e.to_string();
            let (tw, _) = draw::text_size(12.0, &label);
            draw::text(
                img,
                x as i32 - tw as i32 / 2,
                (oy + ph + 6) as i32,
                12.0,
                BLACK,
                &label,
            );
        }
        let axis =
            |img: &mut RgbImage, a: (f32, f32), b: (f32, f32)| draw::line(img, a, b, 1, BLACK);
        axis(img, (ox as f32, oy as f32), (ox as f32, (oy + ph) as f32));
        axis(
            img,
            (ox as f32, (oy + ph) as f32),
            ((ox + pw) as f32, (oy + ph) as f32),
        );
        draw::text(
            img,
            (ox + pw / 2 - 20) as i32,
            (H - 18) as i32,
            13.0,
            BLACK,
            "epoch",
        );
        draw::text(img, x0 as i32 + 4, 8, 12.0, GREY, self.y_label);
        for (i, (name, values)) in series.iter().enumerate() {
            let colour = category(i);
            let points: Vec<(f32, f32)> = values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(e, v)| (px(e as f64 + 1.0), py(*v)))
                .collect();
            for pair in points.windows(2) {
                draw::line(img, pair[0], pair[1], 2, colour);
            }
            if points.len() == 1 {
                draw::line(img, points[0], (points[0].0 + 1.0, points[0].1), 3, colour);
            }
            let ly = oy as i32 + 4 + 16 * i as i32;
            let lx = (ox + pw) as i32 - 92;
            draw::line(
                img,
                (lx as f32, ly as f32 + 7.0),
                (lx as f32 + 16.0, ly as f32 + 7.0),
                2,
                colour,
            );
            draw::text(img, lx + 20, ly, 12.0, BLACK, name);
        }
    }
}

/// The two charts of a training log.
pub fn curves(log: &[EpochLog]) -> RgbImage {
    let mut img = RgbImage::from_pixel(2 * W, H, WHITE);
    let epochs = log.len().max(1);
    let losses: Vec<(&str, Vec<f64>)> = vec![
        ("total", log.iter().map(|r| r.loss).collect()),
        ("q", log.iter().map(|r| r.loss_q).collect()),
        ("cos", log.iter().map(|r| r.loss_cos).collect()),
        ("sin", log.iter().map(|r| r.loss_sin).collect()),
        ("width", log.iter().map(|r| r.loss_width).collect()),
    ];
    let logs: Vec<(&str, Vec<f64>)> = losses
        .iter()
        .map(|(n, v)| (*n, v.iter().map(|x| x.max(1e-12).log10()).collect()))
        .collect();
    let finite = logs
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo.floor(), hi.ceil().max(lo.floor() + 1.0))
    } else {
        (-3.0, 0.0)
    };
    let y_ticks = (lo as i32..=hi as i32)
        .map(|p| (p as f64, format!("1e{p}")))
        .collect();
    Chart {
        title: "training loss",
        y_label: "log",
        epochs,
        lo,
        hi,
        y_ticks,
    }
    .draw(&mut img, 0, &logs);
    let set = log.first().map_or("validation", |r| {
        if r.val_set.starts_with("test") {
            "test (compat)"
        } else {
            "val"
        }
    });
    let title = format!("accuracy on {set}");
    let acc = vec![(
        "accuracy",
        log.iter().map(|r| 100.0 * r.val_accuracy).collect(),
    )];
    Chart {
        title: &title,
        y_label: "%",
        epochs,
        lo: 0.0,
        hi: 100.0,
        y_ticks: (0..=5)
            .map(|k| (20.0 * k as f64, format!("{}%", 20 * k)))
            .collect(),
    }
    .draw(&mut img, W, &acc);
    img
}
