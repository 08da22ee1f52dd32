//! From a sample to the network's input and targets, and from the network's maps back to grasps.
//!
//! The view: a square window of the original image, resampled to the network's input size.
//! - Cornell and multi-object (`compat`): a 224-pixel window centred on the mean of all truth corners
//!   (truncated to integers) and clamped into the image, as the reference does; this uses the labels.
//!   `strict`: the window centred on the image, which does not.
//! - Jacquard: the whole image (the reference resizes 1024 to the input size, 300 in the paper).
//! - Training only: zoom (the window shrunk by a factor in [0.5, 1]) and rotation by a multiple of 90
//!   degrees about the window centre, drawn from a generator seeded by (seed, epoch, sample).
//!
//! Inputs: RGB / 255 minus the view's mean, depth minus its mean clipped to [-1, 1]. The RGB mean is one
//! mean over all three planes, as the reference's `Image.normalise` takes it (`img -= img.mean()` on the
//! H x W x 3 array), for networks of the presets; networks whose configuration names no normalisation
//! (checkpoints from before it was recorded) were trained with one mean per plane and keep it. Targets: Q = 1 on the centre third (along the opening) of every
//! positive rectangle, cos and sin of twice its angle there, and its opening / 150 there (clipped to
//! [0, 1]); later rectangles overwrite earlier ones; filled with the raster IoU's pixel rule.
//!
//! Scoring happens in the view's frame (truth rectangles mapped into it), as the reference scores in its
//! crop; [`View::to_original`] maps decoded grasps back to the original image's pixels for `predict`.

use crate::dataset::images::{self, Gray, Rgb};
use crate::dataset::{Dataset, Sample};
pub use crate::dataset::{Framing, FramingChoice};
use crate::grasp::{Grasp, Rect};
use crate::input::NetworkInput;
use crate::input::{Input, Normalisation, CORNELL_CROP, WIDTH_SCALE};
use crate::metric::Raster;
use crate::protocol::Protocol;
use crate::rng::Rng;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

pub mod cache;

/// The image files of one picture: what the network reads.
#[derive(Debug, Clone, Copy)]
pub struct ImageFiles<'a> {
    /// The picture's name in errors and results (a sample id).
    pub id: &'a str,
    /// The file an error about a missing channel names (a sample's annotation file).
    pub origin: &'a std::path::Path,
    pub rgb: Option<&'a std::path::Path>,
    pub depth: Option<&'a std::path::Path>,
}

impl<'a> ImageFiles<'a> {
    /// A sample's files.
    pub fn of(sample: &'a Sample) -> ImageFiles<'a> {
        ImageFiles {
            id: &sample.id,
            origin: &sample.annotation,
            rgb: sample.rgb.as_deref(),
            depth: sample.depth.as_deref(),
        }
    }
}

/// A square window of the original image seen at the network's size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// Window centre in original pixels.
    pub cx: f64,
    pub cy: f64,
    /// Window side in original pixels.
    pub side: f64,
    /// Quarter turns anticlockwise (as displayed).
    pub quarter_turns: u8,
    /// Network input size.
    pub size: usize,
}

impl View {
    fn scale(&self) -> f64 {
        self.size as f64 / self.side
    }

    /// Original pixel -> view pixel.
    pub fn to_view(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let (mut dx, mut dy) = (x - self.cx, y - self.cy);
        for _ in 0..self.quarter_turns {
            (dx, dy) = (dy, -dx);
        }
        let half = self.size as f64 / 2.0;
        [
            dx * self.scale() + half - 0.5,
            dy * self.scale() + half - 0.5,
        ]
    }

    /// View pixel -> original pixel.
    pub fn to_original(&self, [u, v]: [f64; 2]) -> [f64; 2] {
        let half = self.size as f64 / 2.0;
        let (mut dx, mut dy) = (
            (u + 0.5 - half) / self.scale(),
            (v + 0.5 - half) / self.scale(),
        );
        for _ in 0..self.quarter_turns {
            (dx, dy) = (-dy, dx);
        }
        [dx + self.cx, dy + self.cy]
    }

    pub fn rect_to_view(&self, r: &Rect) -> Rect {
        Rect {
            corners: r.corners.map(|p| self.to_view(p)),
        }
    }

    /// A grasp decoded in the view, in original pixels.
    pub fn grasp_to_original(&self, g: &Grasp) -> Grasp {
        let r = g.to_rect();
        let back = Rect {
            corners: r.corners.map(|p| self.to_original(p)),
        };
        back.to_grasp()
    }
}

/// How views are chosen.
#[derive(Debug, Clone)]
pub struct ViewSettings {
    pub protocol: Protocol,
    pub input_size: usize,
    pub augment: bool,
    /// How the RGB planes are centred (the network's, from its configuration).
    pub normalisation: Normalisation,
    /// The opening (view pixels) that a width target of 1 stands for: [`WIDTH_SCALE`] for CFRA; the
    /// network's `ArchSettings` says (GR-ConvNet's authors train on half the output size).
    pub target_width: f64,
    /// The side (image pixels) of the window cropped from a Cornell-style image: [`CORNELL_CROP`] for
    /// CFRA and GR-ConvNet, 300 for GG-CNN (the network's `ArchSettings`).
    pub window: usize,
}

impl ViewSettings {
    /// How a network taking `input` views its pictures under `protocol`: its input size,
    /// normalisation and window, and the width target the protocol picks from the two it states.
    pub fn for_input(input: &NetworkInput, protocol: Protocol, augment: bool) -> ViewSettings {
        ViewSettings {
            protocol,
            input_size: input.size,
            augment,
            normalisation: input.normalisation,
            target_width: if protocol.authors_width_target() {
                input.target_width.authors
            } else {
                input.target_width.corrected
            },
            window: input.window,
        }
    }
}

/// The window for a picture (before augmentation).
pub fn base_view(
    framing: Framing,
    width: usize,
    height: usize,
    truths: &[Rect],
    policy: &ViewSettings,
) -> View {
    let size = policy.input_size;
    if framing == Framing::Resize {
        return View {
            cx: width as f64 / 2.0 - 0.5,
            cy: height as f64 / 2.0 - 0.5,
            side: width.min(height) as f64,
            quarter_turns: 0,
            size,
        };
    }
    let crop = policy.window.min(width).min(height);
    let (cx, cy) = match policy.protocol {
        p if p.label_centred_crop() && !truths.is_empty() => {
            // The reference: centre = mean of all corners as its reader rounds them, truncated;
            // left = max(0, min(cx - 112, W - 224)). Rounding again is a no-op for rounded truths and
            // gives protocols that score the annotated floats the reference's crop.
            let n = truths.len() as f64 * 4.0;
            let corners = || truths.iter().flat_map(|r| r.rounded().corners);
            let sx: f64 = corners().map(|p| p[0]).sum();
            let sy: f64 = corners().map(|p| p[1]).sum();
            let (cx, cy) = ((sx / n) as i64, (sy / n) as i64);
            let half = (crop / 2) as i64;
            let left = (cx - half).min((width - crop) as i64).max(0);
            let top = (cy - half).min((height - crop) as i64).max(0);
            (left, top)
        }
        _ => (((width - crop) / 2) as i64, ((height - crop) / 2) as i64),
    };
    // The centre of a crop whose first pixel is (left, top).
    let half = crop as f64 / 2.0 - 0.5;
    View {
        cx: cx as f64 + half,
        cy: cy as f64 + half,
        side: crop as f64,
        quarter_turns: 0,
        size,
    }
}

/// Training augmentation: zoom in [0.5, 1] and a random quarter-turn count.
pub fn augment(view: View, rng: &mut Rng) -> View {
    let zoom = rng.uniform(0.5, 1.0);
    View {
        side: view.side * zoom,
        quarter_turns: rng.below(4) as u8,
        ..view
    }
}

/// Bilinear sample of channel-interleaved `data` (w x h x c) at (x, y), edges repeated.
fn sample(data: &[f32], w: usize, h: usize, c: usize, x: f64, y: f64, out: &mut [f32]) {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    for (k, o) in out.iter_mut().enumerate().take(c) {
        let at = |xx: usize, yy: usize| data[(yy * w + xx) * c + k];
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        *o = top * (1.0 - fy) + bottom * fy;
    }
}

/// Resamples an interleaved image through a view into planar channels (c x size x size).
fn resample(data: &[f32], w: usize, h: usize, c: usize, view: &View) -> Vec<f32> {
    let s = view.size;
    let mut out = vec![0f32; c * s * s];
    let mut px = vec![0f32; c];
    for v in 0..s {
        for u in 0..s {
            let [x, y] = view.to_original([u as f64, v as f64]);
            sample(data, w, h, c, x, y, &mut px);
            for k in 0..c {
                out[k * s * s + v * s + u] = px[k];
            }
        }
    }
    out
}

/// One network example.
#[derive(Debug, Clone)]
pub struct Example {
    pub id: String,
    /// c x size x size.
    pub input: Vec<f32>,
    /// 4 x size x size: q, cos, sin, width / the policy's `target_width`.
    pub target: Vec<f32>,
    pub view: View,
    /// Truth rectangles in the view's frame (for scoring).
    pub truths: Vec<Rect>,
}

/// The inputs and the targets of examples, each one after the other (B x C x S x S and B x 4 x S x S).
pub fn stacked(examples: &[Example]) -> (Vec<f32>, Vec<f32>) {
    let input = examples.iter().flat_map(|e| e.input.iter().copied());
    let target = examples.iter().flat_map(|e| e.target.iter().copied());
    (input.collect(), target.collect())
}

/// A picture's image channels in memory: a lone picture handed over as arrays (the Python module's
/// `Model.predict`), or the files of one once read ([`Picture::read`]).
#[derive(Debug, Clone, Default)]
pub struct Picture {
    pub rgb: Option<Rgb>,
    pub depth: Option<Gray>,
}

impl Picture {
    /// Reads the channels `input` needs from a picture's files; a missing file is an error naming
    /// `files.origin`.
    pub fn read(files: ImageFiles, input: Input) -> Result<Picture> {
        let missing =
            |what: &str| Error::format(files.origin, format!("{} has no {what}", files.id));
        let rgb = match input {
            Input::Depth => None,
            _ => Some(images::read_rgb(
                files.rgb.ok_or_else(|| missing("RGB image"))?,
            )?),
        };
        let depth = match input {
            Input::Rgb => None,
            _ => Some(images::read_depth(
                files.depth.ok_or_else(|| missing("depth image"))?,
            )?),
        };
        Ok(Picture { rgb, depth })
    }

    /// (width, height): the RGB image's where there is one, else the depth's; None without either.
    pub fn size(&self) -> Option<(usize, usize)> {
        size_of(self.rgb.as_ref(), self.depth.as_ref())
    }

    /// The channels `input` takes as one interleaved float image (RGB / 255, depth as given): width,
    /// height and values. `id` names the picture in errors.
    pub fn interleaved(&self, input: Input, id: &str) -> Result<(usize, usize, Vec<f32>)> {
        let missing = |what: &str| {
            Error::Invalid(format!(
                "{id}: the network reads {} but the picture has no {what}",
                input.name()
            ))
        };
        let rgb = match input {
            Input::Depth => None,
            _ => Some(self.rgb.as_ref().ok_or_else(|| missing("RGB image"))?),
        };
        let depth = match input {
            Input::Rgb => None,
            _ => Some(self.depth.as_ref().ok_or_else(|| missing("depth image"))?),
        };
        let (w, h) = size_of(rgb, depth).expect("every input has a channel");
        if let (Some(r), Some(d)) = (rgb, depth) {
            if (r.width, r.height) != (d.width, d.height) {
                return Err(Error::Invalid(format!(
                    "{id}: RGB is {}x{} but depth is {}x{}",
                    r.width, r.height, d.width, d.height
                )));
            }
        }
        let c = input.channels();
        let mut data = vec![0f32; w * h * c];
        for (i, pixel) in data.chunks_exact_mut(c).enumerate() {
            let mut k = 0;
            if let Some(r) = rgb {
                for (p, &v) in pixel.iter_mut().zip(&r.data[i * 3..i * 3 + 3]) {
                    *p = v as f32 / 255.0;
                }
                k = 3;
            }
            if let Some(d) = depth {
                pixel[k] = d.data[i];
            }
        }
        Ok((w, h, data))
    }
}

/// (width, height) of a picture's channels: the RGB image's where there is one, else the depth's.
fn size_of(rgb: Option<&Rgb>, depth: Option<&Gray>) -> Option<(usize, usize)> {
    match (rgb, depth) {
        (Some(r), _) => Some((r.width, r.height)),
        (None, Some(d)) => Some((d.width, d.height)),
        (None, None) => None,
    }
}

/// Reads a picture's image channels as an interleaved float image.
fn read_channels(files: ImageFiles, input: Input) -> Result<(usize, usize, Vec<f32>)> {
    Picture::read(files, input)?.interleaved(input, files.id)
}

/// Where examples come from: the pictures (decoded and resampled), or an input cache made from them
/// ([`cache`], checked against the run by [`cache::Cache::check`]).
#[derive(Debug, Clone, Copy, Default)]
pub enum Source<'a> {
    #[default]
    Files,
    Cache(&'a cache::Cache),
}

impl Source<'_> {
    /// The example of a dataset's sample, as [`load_example`] makes it (a cache: without augmentation).
    pub fn load(
        self,
        dataset: &Dataset,
        sample: &Sample,
        input: Input,
        policy: &ViewSettings,
        rng: Option<&mut Rng>,
    ) -> Result<Example> {
        match self {
            Source::Files => load_example(dataset, sample, input, policy, rng),
            Source::Cache(cache) => cache.load(dataset, sample, policy),
        }
    }
}

/// Runs `consume` on the items of `range` in order while the next item is made by `make` on another
/// thread: a batch loads while the step before it runs. Stops at the first error of either (an item
/// made ahead and not consumed is dropped).
pub fn one_ahead<T: Send, E: Send>(
    range: std::ops::Range<usize>,
    make: impl Fn(usize) -> std::result::Result<T, E> + Sync,
    mut consume: impl FnMut(usize, T) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    std::thread::scope(|scope| {
        let make = &make;
        let spawn = |k: usize| scope.spawn(move || make(k));
        let mut pending = (!range.is_empty()).then(|| spawn(range.start));
        for k in range.clone() {
            let made = pending.take().expect("the item was started");
            let item = made
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))?;
            if k + 1 < range.end {
                pending = Some(spawn(k + 1));
            }
            consume(k, item)?;
        }
        Ok(())
    })
}

/// Loads one example of a dataset's sample (its framing and its truths under the protocol). `rng` is
/// given for training (augmentation), None for evaluation.
pub fn load_example(
    dataset: &Dataset,
    sample: &Sample,
    input: Input,
    policy: &ViewSettings,
    rng: Option<&mut Rng>,
) -> Result<Example> {
    let truths = policy.protocol.truth_rects(dataset, sample);
    let framing = dataset.format.framing();
    load_picture(ImageFiles::of(sample), framing, &truths, input, policy, rng)
}

/// Loads one example of any picture: its files, how it is framed and its truth rectangles in its own
/// pixels (none for a picture without labels: it then has no targets to learn, and `compat`'s
/// label-centred crop falls back to the centre).
pub fn load_picture(
    files: ImageFiles,
    framing: Framing,
    truths_orig: &[Rect],
    input: Input,
    policy: &ViewSettings,
    rng: Option<&mut Rng>,
) -> Result<Example> {
    let augment = if policy.augment { rng } else { None };
    let (view, planar) = resampled(files, framing, truths_orig, input, policy, augment)?;
    Ok(example(files.id, planar, view, truths_orig, input, policy))
}

/// A picture's channels through its view (augmented when `rng` is given), planar and not yet
/// normalised (RGB in [0, 1], depth as read): what the input cache stores.
pub fn resampled(
    files: ImageFiles,
    framing: Framing,
    truths_orig: &[Rect],
    input: Input,
    policy: &ViewSettings,
    rng: Option<&mut Rng>,
) -> Result<(View, Vec<f32>)> {
    let image = read_channels(files, input)?;
    Ok(through_view(
        &image,
        framing,
        truths_orig,
        input,
        policy,
        rng,
    ))
}

/// An interleaved image (width, height, values) through its view (augmented when `rng` is given),
/// planar.
fn through_view(
    &(w, h, ref data): &(usize, usize, Vec<f32>),
    framing: Framing,
    truths_orig: &[Rect],
    input: Input,
    policy: &ViewSettings,
    rng: Option<&mut Rng>,
) -> (View, Vec<f32>) {
    let mut view = base_view(framing, w, h, truths_orig, policy);
    if let Some(rng) = rng {
        view = augment(view, rng);
    }
    let planar = resample(data, w, h, input.channels(), &view);
    (view, planar)
}

/// The example of a picture held in memory, without labels (no truths, no targets to learn): `id`
/// names it in errors and results.
pub fn view_picture(
    id: &str,
    picture: &Picture,
    framing: Framing,
    input: Input,
    policy: &ViewSettings,
) -> Result<Example> {
    let image = picture.interleaved(input, id)?;
    let (view, planar) = through_view(&image, framing, &[], input, policy, None);
    Ok(example(id, planar, view, &[], input, policy))
}

/// The example of resampled planes: normalised as the policy says, with the truths in the view's frame
/// and the training targets.
pub fn example(
    id: &str,
    mut planar: Vec<f32>,
    view: View,
    truths_orig: &[Rect],
    input: Input,
    policy: &ViewSettings,
) -> Example {
    let c = input.channels();
    let s = view.size;
    let plane = s * s;
    if input != Input::Depth {
        match policy.normalisation {
            Normalisation::SharedMean => normalise(&mut planar[..3 * plane], false),
            Normalisation::PerChannelMean => {
                for k in 0..3 {
                    normalise(&mut planar[k * plane..(k + 1) * plane], false);
                }
            }
        }
    }
    if input.needs_depth() {
        let k = c - 1;
        normalise(&mut planar[k * plane..(k + 1) * plane], true);
    }
    let truths: Vec<Rect> = truths_orig.iter().map(|r| view.rect_to_view(r)).collect();
    Example {
        id: id.to_string(),
        input: planar,
        target: targets(&truths, s, policy.target_width),
        view,
        truths,
    }
}

/// What a picture of a sample shows: its view (as evaluation sees it), the RGB image through that view
/// (size x size, 8-bit) and the truth rectangles in the view's frame.
pub fn display_view(
    dataset: &Dataset,
    sample: &Sample,
    protocol: Protocol,
    size: usize,
) -> Result<(View, Rgb, Vec<Rect>)> {
    let (w, h, data) = read_channels(ImageFiles::of(sample), Input::Rgb)?;
    let truths = protocol.truth_rects(dataset, sample);
    let policy = ViewSettings {
        protocol,
        input_size: size,
        augment: false,
        normalisation: Normalisation::default(),
        target_width: WIDTH_SCALE,
        window: CORNELL_CROP,
    };
    let view = base_view(dataset.format.framing(), w, h, &truths, &policy);
    let planar = resample(&data, w, h, 3, &view);
    let plane = size * size;
    let data = (0..plane)
        .flat_map(|i| (0..3).map(move |k| (k, i)))
        .map(|(k, i)| to_8_bits(planar[k * plane + i]))
        .collect();
    let truths = truths.iter().map(|r| view.rect_to_view(r)).collect();
    Ok((
        view,
        Rgb {
            width: size,
            height: size,
            data,
        },
        truths,
    ))
}

/// A value in [0, 1] as an 8-bit level (rounded, clamped).
fn to_8_bits(v: f32) -> u8 {
    (v * 255.0).round().clamp(0.0, 255.0) as u8
}

/// Subtracts the values' mean (depth: and clips to [-1, 1]); the reference's normalisation of one image.
fn normalise(channel: &mut [f32], clip: bool) {
    let mean = channel.iter().map(|&v| v as f64).sum::<f64>() / channel.len().max(1) as f64;
    for v in channel.iter_mut() {
        let x = *v - mean as f32;
        *v = if clip { x.clamp(-1.0, 1.0) } else { x };
    }
}

/// Training targets for rectangles in the view's frame; the width target is the opening / `target_width`,
/// clipped to [0, 1].
pub fn targets(truths: &[Rect], size: usize, target_width: f64) -> Vec<f32> {
    let plane = size * size;
    let mut t = vec![0f32; 4 * plane];
    // Where no rectangle is drawn the reference's angle map is 0, so its cos 2 theta target is 1.
    t[plane..2 * plane].fill(1.0);
    for rect in truths {
        let g = rect.to_grasp();
        let centre_third = Grasp {
            opening: g.opening / 3.0,
            ..g
        }
        .to_rect();
        let (c2, s2) = ((2.0 * g.angle).cos() as f32, (2.0 * g.angle).sin() as f32);
        let width = (g.opening / target_width).clamp(0.0, 1.0) as f32;
        for (r, c) in Raster::fill(&centre_third.corners).pixels() {
            if r < 0 || c < 0 || r >= size as i64 || c >= size as i64 {
                continue;
            }
            let i = r as usize * size + c as usize;
            t[i] = 1.0;
            t[plane + i] = c2;
            t[2 * plane + i] = s2;
            t[3 * plane + i] = width;
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_ahead_consumes_in_order_and_stops_at_the_first_error() {
        let mut seen = Vec::new();
        let r: std::result::Result<(), String> = one_ahead(
            2..6,
            |k| Ok(k * 10),
            |k, v| {
                seen.push((k, v));
                Ok(())
            },
        );
        assert!(r.is_ok());
        assert_eq!(seen, [(2, 20), (3, 30), (4, 40), (5, 50)]);
        let made = std::sync::atomic::AtomicUsize::new(0);
        let r = one_ahead(
            0..10,
            |k| {
                made.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                if k == 3 {
                    Err(format!("bad {k}"))
                } else {
                    Ok(k)
                }
            },
            |k, _| {
                if k == 1 {
                    Err("stop".to_string())
                } else {
                    Ok(())
                }
            },
        );
        assert_eq!(r, Err("stop".into()));
        // Item 2 was made ahead of the stop; nothing after it.
        assert_eq!(made.load(std::sync::atomic::Ordering::SeqCst), 3);
        let r: std::result::Result<(), String> = one_ahead(0..0, |_| Ok(()), |_, ()| Ok(()));
        assert!(r.is_ok());
    }

    #[test]
    fn view_round_trips_and_turns_anticlockwise() {
        let view = View {
            cx: 300.5,
            cy: 200.5,
            side: 224.0,
            quarter_turns: 1,
            size: 112,
        };
        for p in [[300.0, 200.0], [250.0, 180.0], [400.0, 310.0]] {
            let back = view.to_original(view.to_view(p));
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
        }
        // A point right of the centre ends up above it after a quarter turn anticlockwise.
        let right = view.to_view([310.5, 200.5]);
        let centre = view.to_view([300.5, 200.5]);
        assert!((right[0] - centre[0]).abs() < 1e-9 && right[1] < centre[1]);
        // Grasp angles turn by +90 degrees.
        let g = Grasp {
            x: 300.0,
            y: 200.0,
            angle: 0.2,
            opening: 40.0,
            jaw: 20.0,
        };
        let turned = view.rect_to_view(&g.to_rect()).to_grasp();
        let d = crate::grasp::angle_difference(turned.angle, 0.2 + std::f64::consts::FRAC_PI_2);
        assert!(d < 1e-9 && (turned.opening - 20.0).abs() < 1e-9);
    }

    #[test]
    fn unscaled_compat_view_copies_pixels() {
        let view = View {
            cx: 111.5 + 10.0,
            cy: 111.5 + 5.0,
            side: 224.0,
            quarter_turns: 0,
            size: 224,
        };
        assert_eq!(view.to_original([0.0, 0.0]), [10.0, 5.0]);
        assert_eq!(view.to_view([10.0, 5.0]), [0.0, 0.0]);
    }

    #[test]
    fn targets_fill_the_centre_third() {
        let g = Grasp {
            x: 50.0,
            y: 40.0,
            angle: 0.0,
            opening: 30.0,
            jaw: 10.0,
        };
        let t = targets(&[g.to_rect()], 100, WIDTH_SCALE);
        let q = &t[..10000];
        assert_eq!(q[40 * 100 + 50], 1.0);
        assert_eq!(
            q[40 * 100 + 44],
            0.0,
            "outside the centre third along the opening"
        );
        assert!((t[30000 + 40 * 100 + 50] - 0.2).abs() < 1e-6);
    }
}
