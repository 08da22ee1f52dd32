//! `cfra visualize`: pictures of grasp detections, in the network's view of each image (the crop that
//! evaluation scores in), so that rectangles, maps and the score agree with `cfra eval`.
//!
//! - [`panel`]: one image: the RGB view with the truth rectangles (green) and the top-k predicted ones
//!   (red), jaw edges drawn three pixels wide and opening edges one, a caption with id, success and best
//!   IoU; then, where maps exist, Q (viridis, 0..1), angle (sinebow, cyclic over -90..90 degrees) and
//!   width (magma, from 0 to the figure's largest width rounded up to 10 view pixels), each with its
//!   colour bar and tick labels.
//! - [`grid`]: the paper's Figures 5 and 7: rows rectangles / Q / angle / width (the rectangle row alone
//!   when there are no maps), columns images; [`comparison`]: Figures 6 and 8, a rectangle row and a Q row
//!   per model, columns images.
//! - [`curves`] (in `plot`): training curves from a run's `log.csv`.
//!
//! Text uses the font embedded in the binary ([`draw::font`]); colormaps come from `colorous`. Output
//! is deterministic: the same inputs give the same pixels.

pub mod draw;
pub mod plot;
pub mod sources;

pub use plot::curves;

use crate::dataset::images::Rgb as RgbView;
use crate::decode::Maps;
use crate::grasp::Rect;
use draw::Scale;
use image::{Rgb, RgbImage};

/// Side of one cell of a panel or grid, in pixels.
pub const CELL: u32 = 224;
const CAPTION: u32 = 22;
/// Height of a grid's column headers (two lines).
const HEADER: u32 = 38;
const MARGIN: u32 = 6;
const BAR: u32 = 12;
const BAR_LABELS: u32 = 44;
const ROW_LABEL: u32 = 96;

/// One image as the pictures show it.
#[derive(Debug, Clone)]
pub struct ImageView {
    pub id: String,
    /// The RGB view (network input frame).
    pub rgb: RgbView,
    /// Truth and predicted rectangles in the view's pixels.
    pub truths: Vec<Rect>,
    pub predicted: Vec<Rect>,
    /// Maps in the view's frame, where there are maps.
    pub maps: Option<Maps>,
    pub success: bool,
    pub best_iou: f64,
}

impl ImageView {
    pub fn caption(&self) -> String {
        format!("{}  {}", self.id, self.outcome())
    }

    /// "success IoU 0.74", "fail IoU 0.13", or "no prediction".
    pub fn outcome(&self) -> String {
        if self.predicted.is_empty() {
            "no prediction".to_string()
        } else {
            format!(
                "{} IoU {:.2}",
                if self.success { "success" } else { "fail" },
                self.best_iou
            )
        }
    }
}

/// `text` shortened in the middle (with an ellipsis) until it fits `max_width` pixels at `size`.
pub fn fit(text: &str, size: f32, max_width: u32) -> String {
    let chars: Vec<char> = text.chars().collect();
    if draw::text_size(size, text).0 <= max_width {
        return text.to_string();
    }
    for keep in (2..chars.len()).rev() {
        let head: String = chars[..keep.div_ceil(2)].iter().collect();
        let tail: String = chars[chars.len() - keep / 2..].iter().collect();
        let candidate = format!("{head}…{tail}");
        if draw::text_size(size, &candidate).0 <= max_width {
            return candidate;
        }
    }
    "…".to_string()
}

/// The three maps a picture shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapKind {
    Quality,
    Angle,
    Width,
}

impl MapKind {
    pub const ALL: [MapKind; 3] = [MapKind::Quality, MapKind::Angle, MapKind::Width];

    pub fn label(self) -> &'static str {
        match self {
            MapKind::Quality => "Q",
            MapKind::Angle => "angle",
            MapKind::Width => "width",
        }
    }

    fn scale(self, width_hi: f64) -> Scale {
        let half_pi = std::f64::consts::FRAC_PI_2;
        match self {
            MapKind::Quality => Scale {
                gradient: colorous::VIRIDIS,
                lo: 0.0,
                hi: 1.0,
            },
            MapKind::Angle => Scale {
                gradient: colorous::SINEBOW,
                lo: -half_pi,
                hi: half_pi,
            },
            MapKind::Width => Scale {
                gradient: colorous::MAGMA,
                lo: 0.0,
                hi: width_hi,
            },
        }
    }

    fn ticks(self, width_hi: f64) -> Vec<(f64, String)> {
        match self {
            MapKind::Quality => [0.0, 0.5, 1.0]
                .iter()
                .map(|&v| (v, format!("{v:.1}")))
                .collect(),
            MapKind::Angle => [-90.0f64, -45.0, 0.0, 45.0, 90.0]
                .iter()
                .map(|&d| (d.to_radians(), format!("{d:.0}°")))
                .collect(),
            MapKind::Width => [0.0, 0.5, 1.0]
                .iter()
                .map(|&t| (t * width_hi, format!("{:.0}px", t * width_hi)))
                .collect(),
        }
    }

    /// The values shown: Q; the angle 0.5 atan2(sin, cos); the width in view pixels.
    fn values(self, maps: &Maps) -> Vec<f64> {
        match self {
            MapKind::Quality => maps.q.clone(),
            MapKind::Angle => maps
                .sin
                .iter()
                .zip(&maps.cos)
                .map(|(s, c)| 0.5 * s.atan2(*c))
                .collect(),
            MapKind::Width => maps
                .opening
                .iter()
                .map(|w| w * crate::input::WIDTH_SCALE)
                .collect(),
        }
    }
}

/// The top of the width colour scale for a figure: its largest width in view pixels, rounded up to a
/// multiple of 10 (at least 10).
pub fn width_range(views: &[ImageView]) -> f64 {
    let max = views
        .iter()
        .filter_map(|v| v.maps.as_ref())
        .flat_map(|m| m.opening.iter())
        .map(|w| w * crate::input::WIDTH_SCALE)
        .filter(|w| w.is_finite())
        .fold(0.0, f64::max);
    ((max / 10.0).ceil() * 10.0).max(10.0)
}

/// The RGB view resized to a cell, with the truth and predicted rectangles.
pub fn rect_cell(v: &ImageView) -> RgbImage {
    let mut img = RgbImage::new(CELL, CELL);
    let (w, h) = (v.rgb.width.max(1), v.rgb.height.max(1));
    for y in 0..CELL {
        let r = (y as usize * h / CELL as usize).min(h - 1);
        for x in 0..CELL {
            let c = (x as usize * w / CELL as usize).min(w - 1);
            let i = (r * w + c) * 3;
            let px = &v.rgb.data[i..i + 3];
            img.put_pixel(x, y, Rgb([px[0], px[1], px[2]]));
        }
    }
    let scale = CELL as f32 / w as f32;
    for r in &v.truths {
        draw::grasp_rect(&mut img, r, scale, (0, 0), draw::TRUTH);
    }
    for r in &v.predicted {
        draw::grasp_rect(&mut img, r, scale, (0, 0), draw::PREDICTED);
    }
    img
}

/// One map of an image as a cell (black where the image has no maps).
pub fn map_cell(v: &ImageView, kind: MapKind, width_hi: f64) -> RgbImage {
    let mut img = RgbImage::from_pixel(CELL, CELL, draw::BLACK);
    if let Some(m) = &v.maps {
        let values = kind.values(m);
        draw::map(
            &mut img,
            &values,
            (m.height, m.width),
            CELL,
            (0, 0),
            &kind.scale(width_hi),
        );
    }
    img
}

fn bar_width() -> u32 {
    BAR + BAR_LABELS
}

fn draw_bar(img: &mut RgbImage, kind: MapKind, width_hi: f64, x: u32, y: u32) {
    let ticks = kind.ticks(width_hi);
    draw::colour_bar(img, &kind.scale(width_hi), (BAR, CELL), (x, y), &ticks);
}

/// A one-image panel: the rectangles, then each map with its colour bar; a caption above.
pub fn panel(v: &ImageView) -> RgbImage {
    let maps = v.maps.is_some();
    let cells = if maps { 4 } else { 1 };
    let width = MARGIN + cells * (CELL + MARGIN) + if maps { 3 * bar_width() } else { 0 };
    let height = CAPTION + CELL + 2 * MARGIN;
    let mut img = RgbImage::from_pixel(width, height, draw::WHITE);
    let caption = fit(&v.caption(), 15.0, width - 2 * MARGIN);
    draw::text(&mut img, MARGIN as i32, 4, 15.0, draw::BLACK, &caption);
    let top = CAPTION + MARGIN;
    draw::blit(&mut img, &rect_cell(v), (MARGIN, top));
    if maps {
        let mut x = MARGIN + CELL + MARGIN;
        let hi = width_range(std::slice::from_ref(v));
        for kind in MapKind::ALL {
            draw::blit(&mut img, &map_cell(v, kind, hi), (x, top));
            draw_bar(&mut img, kind, hi, x + CELL + 2, top);
            draw::text(
                &mut img,
                x as i32 + 4,
                top as i32 + 4,
                14.0,
                draw::WHITE,
                kind.label(),
            );
            x += CELL + MARGIN + bar_width();
        }
    }
    img
}

/// A row of a grid: a label on the left, one cell an image column, and a colour bar for map rows.
pub struct Row {
    pub label: Vec<String>,
    pub cells: Vec<RgbImage>,
    /// The map kind and the width scale's top.
    pub bar: Option<(MapKind, f64)>,
}

/// Lays out rows of cells under column headers (each header up to two lines, fitted to the cell).
pub fn layout(headers: &[Vec<String>], rows: &[Row]) -> RgbImage {
    let columns = rows.iter().map(|r| r.cells.len()).max().unwrap_or(0) as u32;
    let bars = rows.iter().any(|r| r.bar.is_some());
    let width = ROW_LABEL + columns * (CELL + MARGIN) + if bars { bar_width() } else { 0 } + MARGIN;
    let height = HEADER + rows.len() as u32 * (CELL + MARGIN) + MARGIN;
    let mut img = RgbImage::from_pixel(width, height, draw::WHITE);
    for (c, lines) in headers.iter().enumerate() {
        let x = ROW_LABEL + c as u32 * (CELL + MARGIN);
        for (k, line) in lines.iter().take(2).enumerate() {
            let line = fit(line, 13.0, CELL - 4);
            draw::text(
                &mut img,
                x as i32,
                3 + 16 * k as i32,
                13.0,
                draw::BLACK,
                &line,
            );
        }
    }
    for (r, row) in rows.iter().enumerate() {
        let y = HEADER + r as u32 * (CELL + MARGIN);
        for (k, line) in row.label.iter().enumerate() {
            let line = fit(line, 14.0, ROW_LABEL - MARGIN - 2);
            let ty = y as i32 + CELL as i32 / 2 - 9 * row.label.len() as i32 + 18 * k as i32;
            draw::text(&mut img, MARGIN as i32, ty, 14.0, draw::BLACK, &line);
        }
        for (c, cell) in row.cells.iter().enumerate() {
            draw::blit(&mut img, cell, (ROW_LABEL + c as u32 * (CELL + MARGIN), y));
        }
        if let Some((kind, hi)) = row.bar {
            draw_bar(&mut img, kind, hi, ROW_LABEL + columns * (CELL + MARGIN), y);
        }
    }
    img
}

/// Figures 5 and 7: rows rectangles, Q, angle, width (rectangles only without maps); columns images.
pub fn grid(views: &[ImageView]) -> RgbImage {
    let headers: Vec<Vec<String>> = views
        .iter()
        .map(|v| vec![v.id.clone(), v.outcome()])
        .collect();
    let mut rows = vec![Row {
        label: vec!["rectangles".into()],
        cells: views.iter().map(rect_cell).collect(),
        bar: None,
    }];
    if views.iter().any(|v| v.maps.is_some()) {
        let hi = width_range(views);
        for kind in MapKind::ALL {
            rows.push(Row {
                label: vec![kind.label().into()],
                cells: views.iter().map(|v| map_cell(v, kind, hi)).collect(),
                bar: Some((kind, hi)),
            });
        }
    }
    layout(&headers, &rows)
}

/// Figures 6, 8 and 9: a column a network (its name above), and for each image (its id beside) a row of
/// the networks' best rectangles (each cell with its success and IoU) and, where they have maps, rows
/// Q, angle and width on one scale a map. `models` pairs each name with its views of the same images.
pub fn comparison(models: &[(String, Vec<ImageView>)]) -> RgbImage {
    let headers: Vec<Vec<String>> = models.iter().map(|(name, _)| vec![name.clone()]).collect();
    let all: Vec<ImageView> = models
        .iter()
        .flat_map(|(_, vs)| vs.iter().cloned())
        .collect();
    let width_hi = width_range(&all);
    let images = models.iter().map(|(_, vs)| vs.len()).min().unwrap_or(0);
    let mut rows = Vec::new();
    for i in 0..images {
        let views: Vec<&ImageView> = models.iter().map(|(_, vs)| &vs[i]).collect();
        let id = views[0].id.clone();
        let cells = views
            .iter()
            .map(|v| {
                let mut cell = rect_cell(v);
                let note = v.outcome();
                let (tw, th) = draw::text_size(13.0, &note);
                imageproc::drawing::draw_filled_rect_mut(
                    &mut cell,
                    imageproc::rect::Rect::at(0, 0).of_size(tw + 8, th + 8),
                    draw::WHITE,
                );
                draw::text(&mut cell, 4, 2, 13.0, draw::BLACK, &note);
                cell
            })
            .collect();
        rows.push(Row {
            label: vec![id.clone(), "rectangles".into()],
            cells,
            bar: None,
        });
        if views.iter().any(|v| v.maps.is_some()) {
            for kind in MapKind::ALL {
                rows.push(Row {
                    label: vec![id.clone(), kind.label().into()],
                    cells: views.iter().map(|v| map_cell(v, kind, width_hi)).collect(),
                    bar: Some((kind, width_hi)),
                });
            }
        }
    }
    layout(&headers, &rows)
}

/// Writes a PNG atomically.
pub fn save_png(path: &std::path::Path, img: &RgbImage) -> crate::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| crate::Error::format(path, e.to_string()))?;
    crate::files::write_atomic(path, &bytes)
}

/// A deterministic synthetic image view (a gradient, one truth and one predicted rectangle, blob maps)
/// for golden-image tests and the rendering benchmark.
pub fn synthetic_view(id: &str, size: usize, seed: u64) -> ImageView {
    let (maps, truths) = crate::dataset::synth::synthetic_maps(size, seed);
    let data = (0..size * size)
        .flat_map(|i| {
            let (r, c) = (i / size, i % size);
            [
                (60 + 120 * c / size) as u8,
                (80 + 100 * r / size) as u8,
                (140 + (seed as usize * 37) % 100) as u8,
            ]
        })
        .collect();
    let truth = truths[0].to_rect();
    let predicted = crate::grasp::Grasp {
        x: truths[0].x + 4.0,
        y: truths[0].y - 3.0,
        angle: truths[0].angle + 0.2,
        ..truths[0]
    }
    .to_rect();
    ImageView {
        id: id.to_string(),
        rgb: RgbView {
            width: size,
            height: size,
            data,
        },
        truths: vec![truth],
        predicted: vec![predicted],
        maps: Some(maps),
        success: seed.is_multiple_of(2),
        best_iou: 0.1 * seed as f64,
    }
}
