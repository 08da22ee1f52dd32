//! `cfra synth`: synthetic datasets in the exact on-disk layouts of Cornell, Jacquard and (in
//! `newer.rs`) OCID-grasp, Grasp-Anything, VMRD and GraspNet-1Billion's rectangles, so that every
//! command runs end to end without a download.
//!
//! Each image shows one object on a textured table. Objects are bars, discs, rings, L-shapes and ellipses
//! of varied sizes and colours; each object appears in several poses (Cornell: 4 images an object,
//! Jacquard: 5 views), so object-wise splits mean something. Positive grasps come from the geometry: across
//! the narrow dimension of bars, arms and ellipses at several places, through the centre of discs at
//! several angles, across the rim of rings; openings are the object's extent there plus a margin.
//! Negatives are plausibly wrong: closing along a bar's length with too small an opening, off the end of
//! an object, in a ring's hole, in an L's inner corner.
//!
//! Cornell: `NN/pcdXXXX{r.png,cpos.txt,cneg.txt,.txt,d.tiff}` (640x480; ids from 0100, folder `01` for
//! 0100-0199 as in the dataset), the point cloud in the dataset's own PCD dialect with points in
//! millimetres whose norm / 1000 is the depth, about 12% of pixels without a point, `d.tiff` made from the
//! point cloud text exactly as `cfra dataset depth` makes it, and `objects.csv` (image,object) at the root.
//! Jacquard: `<hash>/<view>_<hash>_{RGB.png,perfect_depth.tiff,stereo_depth.tiff,mask.png,grasps.txt}`
//! (1024x1024; stereo depth noisy with -1 where missing; every grasp written with two or three jaw sizes,
//! as the dataset repeats them). Output is a pure function of the seed; images are made in parallel.
//! `--annotations-only` makes the grasps without drawing a pixel, so a million samples take minutes.

use super::images::{self, Gray, Rgb};
use super::pcd;
use crate::grasp::{Grasp, Rect};
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::path::Path;

mod newer;

/// Which layout to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    Cornell,
    Jacquard,
    Ocid,
    #[serde(rename = "grasp-anything")]
    GraspAnything,
    Vmrd,
    #[serde(rename = "graspnet")]
    GraspNet,
}

impl Layout {
    pub const ALL: [Layout; 6] = [
        Layout::Cornell,
        Layout::Jacquard,
        Layout::Ocid,
        Layout::GraspAnything,
        Layout::Vmrd,
        Layout::GraspNet,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Layout::Cornell => "cornell",
            Layout::Jacquard => "jacquard",
            Layout::Ocid => "ocid",
            Layout::GraspAnything => "grasp-anything",
            Layout::Vmrd => "vmrd",
            Layout::GraspNet => "graspnet",
        }
    }

    /// Images an object is shown in, the objects' scale, and the pictures' (width, height).
    fn geometry(self) -> (usize, f64, (usize, usize)) {
        match self {
            Layout::Cornell => (4, 1.0, (pcd::CORNELL_WIDTH, pcd::CORNELL_HEIGHT)),
            Layout::Jacquard => (5, 2.4, (1024, 1024)),
            Layout::Ocid => (4, 0.8, (640, 480)),
            Layout::GraspAnything => (1, 0.8, (416, 416)),
            Layout::Vmrd => (3, 1.4, (1000, 750)),
            Layout::GraspNet => (4, 1.6, (1280, 720)),
        }
    }
}

impl std::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Layout::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Layout::ALL.iter().map(|l| l.name()).collect();
                format!("unknown layout {s:?}: expected {}", names.join(", "))
            })
    }
}

#[derive(Debug, Clone)]
pub struct SynthSettings {
    pub layout: Layout,
    pub images: usize,
    pub seed: u64,
    /// Cornell: write the (about 9 MB) point cloud of each image; `d.tiff` is written either way.
    pub point_clouds: bool,
    /// Write the annotation files (and Cornell's object mapping) only: no image, depth or cloud.
    pub annotations_only: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct SynthSummary {
    pub layout: Layout,
    pub images: usize,
    pub objects: usize,
    pub positive: usize,
    pub negative: usize,
}

/// [`generate`] into a folder `cfra synth` owns (see `crate::output`): an absent or empty folder, or an
/// earlier output of `synth` (marked by `.cfra-synth.json`), which is emptied first so no stale file stays.
/// Any other folder is refused unless `overwrite`; then files of the same names are replaced and nothing
/// else is removed.
pub fn generate_into(
    out: &Path,
    cfg: &SynthSettings,
    overwrite: bool,
    progress: &dyn Progress,
) -> Result<SynthSummary> {
    if crate::output::is_owned(out, "synth") {
        crate::output::remove_owned(out, "synth", false)?;
    }
    crate::output::claim(out, "synth", overwrite)?;
    generate(out, cfg, progress)
}

pub use crate::rng::Rng;

/// Object shapes in local coordinates: u along the main axis, v across it, v pointing up on screen.
#[derive(Debug, Clone, Copy)]
enum Shape {
    Bar { length: f64, width: f64 },
    Disc { radius: f64 },
    Ring { outer: f64, inner: f64 },
    Ell { arm_u: f64, arm_v: f64, width: f64 },
    Ellipse { a: f64, b: f64 },
}

/// A grasp in local coordinates: centre (u, v), closing direction alpha (from the u axis), opening.
type LocalGrasp = (f64, f64, f64, f64);

impl Shape {
    fn random(rng: &mut Rng, scale: f64) -> Shape {
        let s = |rng: &mut Rng, lo: f64, hi: f64| rng.uniform(lo, hi) * scale;
        match rng.below(5) {
            0 => Shape::Bar {
                length: s(rng, 90.0, 180.0),
                width: s(rng, 22.0, 44.0),
            },
            1 => Shape::Disc {
                radius: s(rng, 22.0, 44.0),
            },
            2 => {
                let outer = s(rng, 36.0, 58.0);
                Shape::Ring {
                    outer,
                    inner: outer - s(rng, 13.0, 20.0),
                }
            }
            3 => Shape::Ell {
                arm_u: s(rng, 60.0, 110.0),
                arm_v: s(rng, 50.0, 90.0),
                width: s(rng, 20.0, 32.0),
            },
            _ => Shape::Ellipse {
                a: s(rng, 50.0, 85.0),
                b: s(rng, 20.0, 36.0),
            },
        }
    }

    fn contains(&self, u: f64, v: f64) -> bool {
        match *self {
            Shape::Bar { length, width } => u.abs() <= length / 2.0 && v.abs() <= width / 2.0,
            Shape::Disc { radius } => u * u + v * v <= radius * radius,
            Shape::Ring { outer, inner } => {
                let r2 = u * u + v * v;
                r2 <= outer * outer && r2 >= inner * inner
            }
            Shape::Ell {
                arm_u,
                arm_v,
                width,
            } => {
                let h = width / 2.0;
                (u >= -h && u <= arm_u && v.abs() <= h) || (v >= -h && v <= arm_v && u.abs() <= h)
            }
            Shape::Ellipse { a, b } => (u / a).powi(2) + (v / b).powi(2) <= 1.0,
        }
    }

    /// The shape's kind, as an object class name (VMRD's annotations).
    fn kind(&self) -> &'static str {
        match self {
            Shape::Bar { .. } => "bar",
            Shape::Disc { .. } => "disc",
            Shape::Ring { .. } => "ring",
            Shape::Ell { .. } => "ell",
            Shape::Ellipse { .. } => "ellipse",
        }
    }

    /// The narrow extent grasped, for the margin and the jaw size.
    fn thickness(&self) -> f64 {
        match *self {
            Shape::Bar { width, .. } | Shape::Ell { width, .. } => width,
            Shape::Disc { radius } => radius,
            Shape::Ring { outer, inner } => outer - inner,
            Shape::Ellipse { b, .. } => b,
        }
    }

    fn positives(&self, margin: f64) -> Vec<LocalGrasp> {
        match *self {
            Shape::Bar { length, width } => [-0.3, -0.15, 0.0, 0.15, 0.3]
                .iter()
                .map(|t| (t * length, 0.0, FRAC_PI_2, width + margin))
                .collect(),
            Shape::Disc { radius } => [0.0, FRAC_PI_4, FRAC_PI_2, 3.0 * FRAC_PI_4]
                .iter()
                .map(|&a| (0.0, 0.0, a, 2.0 * radius + margin))
                .collect(),
            // Around a ring every radial grasp is as good as the next, so (as annotators of round
            // objects do) many are marked: twelve, 30 degrees apart.
            Shape::Ring { outer, inner } => (0..12)
                .map(|k| {
                    let phi = k as f64 * PI / 6.0;
                    let r = (outer + inner) / 2.0;
                    (r * phi.cos(), r * phi.sin(), phi, outer - inner + margin)
                })
                .collect(),
            Shape::Ell {
                arm_u,
                arm_v,
                width,
            } => {
                // Across each arm, along its length (clear of the corner where the arms meet).
                let along_u =
                    [0.35, 0.55, 0.75, 0.9].map(|t| (t * arm_u, 0.0, FRAC_PI_2, width + margin));
                let along_v = [0.4, 0.6, 0.85].map(|t| (0.0, t * arm_v, 0.0, width + margin));
                along_u.into_iter().chain(along_v).collect()
            }
            Shape::Ellipse { a, b } => [-0.4, -0.2, 0.0, 0.2, 0.4]
                .iter()
                .map(|t| {
                    let u = t * a;
                    (u, 0.0, FRAC_PI_2, 2.0 * b * (1.0 - t * t).sqrt() + margin)
                })
                .collect(),
        }
    }

    fn negatives(&self, margin: f64) -> Vec<LocalGrasp> {
        match *self {
            Shape::Bar { length, width } => vec![
                (0.0, 0.0, 0.0, width * 0.8),
                (length / 2.0 + width, 0.0, FRAC_PI_2, width + margin),
            ],
            Shape::Disc { radius } => vec![
                (0.0, 0.0, 0.0, radius * 0.6),
                (radius * 0.9, 0.0, FRAC_PI_2, radius * 0.5),
            ],
            Shape::Ring { outer, inner } => vec![
                (0.0, 0.0, 0.0, inner),
                (0.0, outer + margin, 0.0, outer - inner),
            ],
            Shape::Ell {
                arm_u,
                arm_v,
                width,
            } => vec![
                (arm_u * 0.5, arm_v * 0.5, FRAC_PI_4, width),
                (0.55 * arm_u, 0.0, 0.0, width),
            ],
            Shape::Ellipse { a, b } => {
                vec![(0.0, 0.0, 0.0, 2.0 * b), (a + margin, 0.0, FRAC_PI_2, b)]
            }
        }
    }
}

/// An object: shape, colour, height above the table.
#[derive(Debug, Clone)]
struct Object {
    name: String,
    shape: Shape,
    colour: [f64; 3],
    height_m: f64,
}

impl Object {
    fn new(seed: u64, index: usize, scale: f64) -> Object {
        let mut rng = Rng::new(seed.wrapping_mul(1_000_003).wrapping_add(index as u64));
        let shape = Shape::random(&mut rng, scale);
        // Saturated colours, away from the table's browns and greys.
        let hue = rng.uniform(0.0, 6.0);
        let colour = hsv(hue, rng.uniform(0.6, 1.0), rng.uniform(0.55, 1.0));
        let name = format!("{:016x}{:016x}", rng.next_u64(), rng.next_u64());
        Object {
            name,
            shape,
            colour,
            height_m: rng.uniform(0.02, 0.08),
        }
    }
}

fn hsv(h: f64, s: f64, v: f64) -> [f64; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as usize {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

/// One rendered image with its annotations.
struct Scene {
    rgb: Rgb,
    depth: Gray,
    /// Pixels where the depth sensor saw nothing.
    missing: Vec<bool>,
    mask: Vec<u8>,
    positives: Vec<Grasp>,
    negatives: Vec<Grasp>,
    /// The scene's depth (metres along the optical axis) at each positive grasp's centre: the object's
    /// top where the centre is on the object, else the table's, from the scene's geometry (not from
    /// its pixels).
    centre_depths: Vec<f64>,
}

/// Renders `object` at a pose drawn from `rng` into a `width x height` image; without `pixels` only
/// the grasps are made (the images stay empty), drawing the same numbers from `rng`.
fn render(
    object: &Object,
    rng: &mut Rng,
    (width, height): (usize, usize),
    scale: f64,
    table_m: f64,
    pixels: bool,
) -> Scene {
    let theta = rng.uniform(-PI, PI);
    let (cx, cy) = (
        width as f64 / 2.0 + rng.uniform(-40.0, 40.0) * scale,
        height as f64 / 2.0 + rng.uniform(-30.0, 30.0) * scale,
    );
    let (st, ct) = theta.sin_cos();
    let to_local = |x: f64, y: f64| {
        let (dx, dy) = (x - cx, cy - y);
        (dx * ct + dy * st, -dx * st + dy * ct)
    };
    let to_image = |u: f64, v: f64| (cx + u * ct - v * st, cy - (u * st + v * ct));
    // Table: a base colour, wood-like stripes, a low-frequency blotch and per-pixel grain.
    let base = hsv(
        rng.uniform(0.2, 0.8),
        rng.uniform(0.1, 0.45),
        rng.uniform(0.35, 0.7),
    );
    let (f1, f2, phase) = (
        rng.uniform(0.02, 0.09),
        rng.uniform(0.003, 0.012),
        rng.uniform(0.0, 6.3),
    );
    let stripe_angle = rng.uniform(0.0, PI);
    let (ss, cs) = stripe_angle.sin_cos();
    let tilt = rng.uniform(-0.00005, 0.00005);
    let table_at = |y: f64| table_m + tilt * (y - height as f64 / 2.0) * scale;
    let light = [rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4)];
    let noise_seed = rng.next_u64();
    let n = if pixels { width * height } else { 0 };
    let mut rgb = vec![0u8; 3 * n];
    let mut depth = vec![0f32; n];
    let mut mask = vec![0u8; n];
    let mut missing = vec![false; n];
    let shadow = (
        rng.uniform(-6.0, 6.0) * scale,
        rng.uniform(2.0, 8.0) * scale,
    );
    for r in 0..if pixels { height } else { 0 } {
        for c in 0..width {
            let i = r * width + c;
            let (x, y) = (c as f64, r as f64);
            let (u, v) = to_local(x, y);
            let grain = (hash2(noise_seed, c as u64, r as u64) as f64 / u64::MAX as f64) - 0.5;
            let table_depth = table_at(y);
            if object.shape.contains(u, v) {
                // A little shading across the object so edges and shape read in the picture.
                let shade = 0.85 + 0.15 * ((u * light[0] + v * light[1]) / (40.0 * scale)).tanh();
                for k in 0..3 {
                    rgb[3 * i + k] = to_u8(object.colour[k] * shade + 0.04 * grain);
                }
                depth[i] = (table_depth - object.height_m) as f32;
                mask[i] = 255;
            } else {
                let along = x * cs + y * ss;
                let stripes =
                    0.06 * (along * f1 + phase).sin() + 0.05 * (x * f2 + y * f2 * 0.7).sin();
                let (su, sv) = to_local(x - shadow.0, y - shadow.1);
                let in_shadow = object.shape.contains(su, sv);
                let dim = if in_shadow { 0.7 } else { 1.0 };
                for k in 0..3 {
                    rgb[3 * i + k] = to_u8((base[k] + stripes + 0.08 * grain) * dim);
                }
                depth[i] = table_depth as f32;
                // The sensor misses points in the object's shadow and, sparsely, elsewhere.
                missing[i] = in_shadow && grain > -0.2 || grain > 0.47;
            }
        }
    }
    let margin = (object.shape.thickness() * 0.35).clamp(6.0 * scale, 20.0 * scale);
    // Jaw sizes like Cornell's (about 20-45 px), so Q targets cover a learnable area.
    let jaw = (object.shape.thickness() * 0.9).clamp(18.0 * scale, 45.0 * scale);
    let place = |list: Vec<LocalGrasp>| -> Vec<Grasp> {
        list.into_iter()
            .map(|(u, v, alpha, opening)| {
                let (x, y) = to_image(u, v);
                Grasp {
                    x,
                    y,
                    angle: crate::grasp::wrap_angle(theta + alpha),
                    opening,
                    jaw,
                }
            })
            .collect()
    };
    let positives = place(object.shape.positives(margin));
    let centre_depths = surface_depths(object, &positives, &to_local, &table_at);
    Scene {
        rgb: Rgb {
            width,
            height,
            data: rgb,
        },
        depth: Gray {
            width,
            height,
            data: depth,
        },
        missing,
        mask,
        positives,
        negatives: place(object.shape.negatives(margin)),
        centre_depths,
    }
}

/// The depth of the surface under each grasp's centre: the object's top on the object, else the
/// table (`table_at` a row's table depth, `to_local` the object's coordinates of a pixel).
fn surface_depths(
    object: &Object,
    grasps: &[Grasp],
    to_local: &dyn Fn(f64, f64) -> (f64, f64),
    table_at: &dyn Fn(f64) -> f64,
) -> Vec<f64> {
    grasps
        .iter()
        .map(|g| {
            let (u, v) = to_local(g.x, g.y);
            let table = table_at(g.y);
            if object.shape.contains(u, v) {
                table - object.height_m
            } else {
                table
            }
        })
        .collect()
}

fn to_u8(v: f64) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

fn hash2(seed: u64, a: u64, b: u64) -> u64 {
    let mut r = Rng::new(
        seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xc2b2_ae3d_27d4_eb4f),
    );
    r.next_u64()
}

/// Cornell rectangle text: four `x y` lines a rectangle, CRLF as the dataset writes them.
fn cornell_rect_text(grasps: &[Grasp]) -> String {
    let mut s = String::new();
    for g in grasps {
        let Rect { corners } = g.to_rect();
        for [x, y] in corners {
            s.push_str(&format!("{x:.3} {y:.3}\r\n"));
        }
    }
    s
}

/// Whether `dir` holds data generated here: the marker [`generate_into`] leaves (`cfra synth`, and
/// `cfra reproduce` for its synthetic datasets).
pub fn is_generated(dir: &Path) -> bool {
    crate::output::is_owned(dir, "synth")
}

/// Generates the dataset under `out`.
pub fn generate(out: &Path, cfg: &SynthSettings, progress: &dyn Progress) -> Result<SynthSummary> {
    let limit = if cfg.annotations_only {
        crate::limits::MAX_SYNTH_ANNOTATIONS
    } else {
        crate::limits::MAX_SYNTH_IMAGES
    };
    crate::limits::check_count(cfg.images, limit, "images")?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let (poses, scale, _) = cfg.layout.geometry();
    let object_count = cfg.images.div_ceil(poses).max(2.min(cfg.images));
    let objects: Vec<Object> = (0..object_count)
        .map(|k| Object::new(cfg.seed, k, scale))
        .collect();
    progress.start("synth", cfg.images as u64);
    let counts: Vec<Result<Written>> = (0..cfg.images)
        .into_par_iter()
        .map(|k| {
            let object = &objects[k % object_count];
            let mut rng = Rng::new(
                cfg.seed
                    .wrapping_add(0x5851_f42d_4c95_7f2d)
                    .wrapping_mul(k as u64 + 1),
            );
            let result = match cfg.layout {
                Layout::Cornell => {
                    write_cornell_image(out, k, object, &mut rng, cfg).map(Written::counts)
                }
                Layout::Jacquard => {
                    write_jacquard_view(out, k / object_count, object, &mut rng, cfg)
                        .map(Written::counts)
                }
                newer => newer::write_image(newer, out, k, object, &mut rng, cfg),
            };
            progress.advance(1);
            result
        })
        .collect();
    progress.finish();
    let mut summary = SynthSummary {
        layout: cfg.layout,
        images: cfg.images,
        objects: object_count,
        positive: 0,
        negative: 0,
    };
    let mut grasps3d = String::new();
    for c in counts {
        let written = c?;
        summary.positive += written.positive;
        summary.negative += written.negative;
        grasps3d.push_str(&written.grasps3d);
    }
    newer::write_lists(out, cfg)?;
    if let Some(camera) = newer::camera(cfg.layout).filter(|_| !cfg.annotations_only) {
        let json = newer::camera_json(cfg.layout, &camera);
        crate::files::write_atomic(&out.join("camera.json"), json.as_bytes())?;
        let text = format!("{}\n{grasps3d}", newer::GRASPS3D_HEADER);
        crate::files::write_atomic(&out.join("grasps3d.csv"), text.as_bytes())?;
    }
    if cfg.layout == Layout::Cornell {
        let mut csv = String::from("image,object\n");
        for k in 0..cfg.images {
            csv.push_str(&format!(
                "{},{}\n",
                cornell_id(k),
                objects[k % object_count].name
            ));
        }
        crate::files::write_atomic(&out.join("objects.csv"), csv.as_bytes())?;
    }
    Ok(summary)
}

/// What writing one image made: its grasp counts and, for the layouts with a stated camera, its rows
/// of `grasps3d.csv`.
struct Written {
    positive: usize,
    negative: usize,
    grasps3d: String,
}

impl Written {
    fn counts((positive, negative): (usize, usize)) -> Written {
        Written {
            positive,
            negative,
            grasps3d: String::new(),
        }
    }
}

fn cornell_id(k: usize) -> String {
    format!("pcd{:04}", 100 + k)
}

fn write_cornell_image(
    out: &Path,
    k: usize,
    object: &Object,
    rng: &mut Rng,
    cfg: &SynthSettings,
) -> Result<(usize, usize)> {
    let (w, h) = (pcd::CORNELL_WIDTH, pcd::CORNELL_HEIGHT);
    let table_m = rng.uniform(0.6, 0.75);
    let scene = render(object, rng, (w, h), 1.0, table_m, !cfg.annotations_only);
    let id = cornell_id(k);
    let dir = out.join(format!("{:02}", (100 + k) / 100));
    crate::files::write_atomic(
        &dir.join(format!("{id}cpos.txt")),
        cornell_rect_text(&scene.positives).as_bytes(),
    )?;
    crate::files::write_atomic(
        &dir.join(format!("{id}cneg.txt")),
        cornell_rect_text(&scene.negatives).as_bytes(),
    )?;
    let counts = (scene.positives.len(), scene.negatives.len());
    if cfg.annotations_only {
        return Ok(counts);
    }
    images::write_rgb_png(&dir.join(format!("{id}r.png")), &scene.rgb)?;
    // Back-project each seen pixel with a pinhole camera; the norm of the point is the depth.
    let focal = 580.0f64;
    let mut points = Vec::with_capacity(w * h);
    for i in 0..w * h {
        if scene.missing[i] {
            continue;
        }
        let (r, c) = ((i / w) as f64, (i % w) as f64);
        let ray = [
            (c - w as f64 / 2.0) / focal,
            (r - h as f64 / 2.0) / focal,
            1.0,
        ];
        let norm = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
        let d_mm = scene.depth.data[i] as f64 * 1000.0 / norm;
        let px = &scene.rgb.data[3 * i..3 * i + 3];
        let packed =
            f32::from_bits(u32::from(px[0]) << 16 | u32::from(px[1]) << 8 | u32::from(px[2]));
        points.push((
            [
                (ray[2] * d_mm) as f32,
                (-ray[0] * d_mm) as f32,
                (-ray[1] * d_mm) as f32,
            ],
            packed,
            i,
        ));
    }
    let text = pcd::cornell_pcd_text(&points);
    let cloud_path = dir.join(format!("{id}.txt"));
    let mut cloud = pcd::cloud_depth_from_bytes(&cloud_path, text.as_bytes(), w, h)?;
    pcd::inpaint(&mut cloud.depth);
    if cfg.point_clouds {
        crate::files::write_atomic(&cloud_path, text.as_bytes())?;
    }
    images::write_depth_tiff(&dir.join(format!("{id}d.tiff")), &cloud.depth)?;
    Ok(counts)
}

fn write_jacquard_view(
    out: &Path,
    view: usize,
    object: &Object,
    rng: &mut Rng,
    cfg: &SynthSettings,
) -> Result<(usize, usize)> {
    let size = 1024;
    let table_m = rng.uniform(1.4, 1.6);
    let scene = render(
        object,
        rng,
        (size, size),
        2.4,
        table_m,
        !cfg.annotations_only,
    );
    let dir = out.join(&object.name);
    let stem = format!("{view}_{}", object.name);
    write_jacquard_grasps(
        &dir.join(format!("{stem}_grasps.txt")),
        &scene.positives,
        rng,
    )?;
    if cfg.annotations_only {
        return Ok((scene.positives.len(), 0));
    }
    images::write_rgb_png(&dir.join(format!("{stem}_RGB.png")), &scene.rgb)?;
    images::write_gray_png(
        &dir.join(format!("{stem}_mask.png")),
        size,
        size,
        &scene.mask,
    )?;
    images::write_depth_tiff(
        &dir.join(format!("{stem}_perfect_depth.tiff")),
        &scene.depth,
    )?;
    let mut stereo = scene.depth.clone();
    for (i, v) in stereo.data.iter_mut().enumerate() {
        *v = if scene.missing[i] {
            -1.0
        } else {
            *v + 0.002 * rng.normal() as f32
        };
    }
    images::write_depth_tiff(&dir.join(format!("{stem}_stereo_depth.tiff")), &stereo)?;
    Ok((scene.positives.len(), 0))
}

fn write_jacquard_grasps(path: &Path, grasps: &[Grasp], rng: &mut Rng) -> Result<()> {
    let mut text = String::new();
    for g in grasps {
        // Jacquard writes theta in degrees with the opposite sign (image y down), and repeats each grasp
        // with other jaw sizes.
        let theta = -g.angle.to_degrees();
        for factor in [1.0, 0.5, 1.5].iter().take(2 + rng.below(2)) {
            text.push_str(&format!(
                "{:.5};{:.5};{theta:.4};{:.1};{:.4}\r\n",
                g.x,
                g.y,
                g.opening,
                g.jaw * factor
            ));
        }
    }
    crate::files::write_atomic(path, text.as_bytes())
}
/// Network-like maps (for the decoder's and the drawing's benchmarks and golden images): a few Gaussian blobs of quality with a constant angle and width each.
pub fn synthetic_maps(size: usize, seed: u64) -> (crate::decode::Maps, Vec<Grasp>) {
    let mut rng = Rng::new(seed);
    let n = size * size;
    let (mut q, mut cos, mut sin, mut width) =
        (vec![0.0; n], vec![1.0; n], vec![0.0; n], vec![0.1; n]);
    let mut truths = Vec::new();
    for _ in 0..5 {
        let (cy, cx) = (
            rng.uniform(30.0, size as f64 - 30.0),
            rng.uniform(30.0, size as f64 - 30.0),
        );
        let (angle, opening, peak) = (
            rng.uniform(-1.5, 1.5),
            rng.uniform(20.0, 60.0),
            rng.uniform(0.4, 1.0),
        );
        for r in 0..size {
            for c in 0..size {
                let g = peak * (-((r as f64 - cy).powi(2) + (c as f64 - cx).powi(2)) / 60.0).exp();
                let i = r * size + c;
                if g > q[i] {
                    q[i] = g;
                    cos[i] = (2.0 * angle).cos();
                    sin[i] = (2.0 * angle).sin();
                    width[i] = opening / 150.0;
                }
            }
        }
        truths.push(Grasp {
            x: cx,
            y: cy,
            angle,
            opening,
            jaw: opening / 2.0,
        });
    }
    (
        crate::decode::Maps {
            height: size,
            width: size,
            q,
            cos,
            sin,
            opening: width,
        },
        truths,
    )
}
