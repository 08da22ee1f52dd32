//! The bodies of the fuzz targets, one function a reader, shared by the two drivers that run them:
//! libFuzzer (`cargo fuzz run <target>`, the binaries in `fuzz/fuzz_targets/`) and the stable regression
//! test (`tests/fuzz_regressions.rs`), which replays every input kept in `fuzz/regressions/<target>/`.
//!
//! Each body feeds the bytes to a reader through the entry point the commands use (a file on disk where
//! the command reads a file), then runs what a command would do next with what came back (scoring the
//! rectangles, loading the tensors), and asserts what must hold whatever the input: no panic, sizes within
//! `cfra::limits`, IoUs in [0, 1]. A failed assertion is a finding, exactly as a panic is; a hang or an
//! allocation past libFuzzer's limits is one too (docs/reliability.md lists the flags).

use cfra::dataset::{Dataset, Format, FormatChoice, Reading};
use cfra::eval::{EvalSettings, Prediction, Predictions};
use cfra::grasp::{Grasp, Rect};
use cfra::input::Input;
use cfra::metric::{iou, IouMode, Raster};
use cfra::model::Variant;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where a driver lets the bodies write their files, and the project's fixtures.
pub struct Context {
    scratch: PathBuf,
    fixtures: PathBuf,
    cornell: OnceLock<Dataset>,
}

impl Context {
    /// `scratch`: an empty folder the bodies own; `fixtures`: the repository's `fixtures/`.
    pub fn new(scratch: PathBuf, fixtures: PathBuf) -> Context {
        Context {
            scratch,
            fixtures,
            cornell: OnceLock::new(),
        }
    }

    /// Writes `bytes` at `rel` under the scratch folder (folders made as needed).
    fn put(&self, rel: &str, bytes: &[u8]) -> PathBuf {
        let path = self.scratch.join(rel);
        std::fs::create_dir_all(path.parent().expect("a relative file path"))
            .expect("scratch folder");
        std::fs::write(&path, bytes).expect("scratch file");
        path
    }

    /// The fixture Cornell set, read once.
    fn cornell(&self) -> &Dataset {
        self.cornell.get_or_init(|| {
            Dataset::open(&self.fixtures.join("cornell"), FormatChoice::Auto)
                .expect("fixtures/cornell opens")
        })
    }
}

/// A fuzz target: its name (the binary's and the regression folder's) and its body.
pub type Target = (&'static str, fn(&Context, &[u8]));

/// Every target, in the order docs/reliability.md lists them.
pub const TARGETS: &[Target] = &[
    ("cornell", cornell),
    ("jacquard", jacquard),
    ("clutter", clutter),
    ("pcd", pcd),
    ("predictions", predictions),
    ("npz", npz),
    ("split", split),
    ("checkpoint", checkpoint),
    ("config", config),
    ("images", images),
    ("geometry", geometry),
    ("torch", torch),
    ("ocid", ocid),
    ("grasp_anything", grasp_anything),
    ("vmrd", vmrd),
    ("graspnet", graspnet),
    ("lists", lists),
    ("index", index),
    ("camera", camera),
];

/// Splits the input in two: the first two bytes (little-endian) give the first part's length, clamped to
/// what follows, so a seed is written as `[len_a as u16 LE] a b`.
fn halves(data: &[u8]) -> (&[u8], &[u8]) {
    match data {
        [lo, hi, rest @ ..] => {
            rest.split_at((u16::from_le_bytes([*lo, *hi]) as usize).min(rest.len()))
        }
        _ => (data, &[]),
    }
}

/// Every rectangle a reader returns lies within the stated coordinate limit.
fn assert_bounded(rects: &[Rect], what: &str) {
    for r in rects {
        assert!(
            r.corners
                .iter()
                .flatten()
                .all(|v| v.abs() <= cfra::limits::MAX_COORDINATE),
            "{what}: a rectangle past the coordinate limit: {r:?}"
        );
    }
}

/// A sample's own first rectangle as a prediction, scored under both protocols: the scoring path a
/// command runs on whatever the reader kept.
fn score_dataset(dataset: &Dataset) {
    let predictions: Predictions = dataset
        .samples
        .iter()
        .filter_map(|s| {
            let first = s.positives.first()?;
            let p = Prediction {
                grasp: first.to_grasp(),
                quality: 1.0,
            };
            Some((s.id.clone(), vec![p]))
        })
        .collect();
    for protocol in cfra::protocol::ALL {
        let (report, per_image) =
            cfra::eval::evaluate(dataset, &predictions, &EvalSettings::new(protocol))
                .expect("a dataset's own rectangles are valid predictions");
        assert_eq!(per_image.len(), dataset.samples.len());
        assert!(
            (0.0..=1.0).contains(&report.accuracy),
            "{protocol:?}: {report:?}"
        );
        for r in &per_image {
            assert!((0.0..=1.0).contains(&r.best_iou), "{protocol:?}: {r:?}");
        }
    }
}

/// Opens a dataset folder holding the fuzzed annotation files and scores it.
fn open_and_score(root: &Path, format: Format, samples: usize) {
    let dataset =
        Dataset::open(root, FormatChoice::Given(format)).expect("the annotation files exist");
    assert_eq!(dataset.samples.len(), samples);
    for s in &dataset.samples {
        assert_bounded(&s.positives, "positives");
        assert_bounded(&s.negatives, "negatives");
    }
    score_dataset(&dataset);
}

/// Cornell `pcd*cpos.txt` and `pcd*cneg.txt`, read as a dataset and scored.
pub fn cornell(cx: &Context, data: &[u8]) {
    let (pos, neg) = halves(data);
    cx.put("cornell/01/pcd0100cpos.txt", pos);
    cx.put("cornell/01/pcd0100cneg.txt", neg);
    open_and_score(&cx.scratch.join("cornell"), Format::Cornell, 1);
}

/// Jacquard `_grasps.txt` (scored at the compat input size as well as in file pixels).
pub fn jacquard(cx: &Context, data: &[u8]) {
    cx.put("jacquard/0f/0_0f_grasps.txt", data);
    open_and_score(&cx.scratch.join("jacquard"), Format::Jacquard, 1);
}

/// The multi-object set's `annotations/*_annotations.txt`.
pub fn clutter(cx: &Context, data: &[u8]) {
    let (a, b) = halves(data);
    cx.put("clutter/annotations/rgb_0000_annotations.txt", a);
    cx.put("clutter/annotations/rgb_0001_annotations.txt", b);
    open_and_score(&cx.scratch.join("clutter"), Format::Clutter, 2);
}

/// Cornell point clouds (PCD), into a depth image, then inpainted. The first two bytes choose the image:
/// Cornell's 640 x 480 for `[0, 0]`, else a small one (1 to 64 pixels a side) that more indices miss.
pub fn pcd(_cx: &Context, data: &[u8]) {
    let (width, height, body) = match data {
        [0, 0, rest @ ..] => (640, 480, rest),
        [w, h, rest @ ..] => (1 + *w as usize % 64, 1 + *h as usize % 64, rest),
        _ => (8, 8, data),
    };
    if let Ok(mut cloud) =
        cfra::dataset::pcd::cloud_depth_from_bytes(Path::new("p.txt"), body, width, height)
    {
        assert_eq!((cloud.depth.width, cloud.depth.height), (width, height));
        assert_eq!(cloud.depth.data.len(), width * height);
        // Inpainting is linear in the pixels but 30 relaxation passes over a whole Cornell frame take
        // most of a second in the instrumented build: only the small images are inpainted here (the
        // first run, inpainting every frame, managed 2 inputs a second).
        if width * height <= 64 * 64 {
            cfra::dataset::pcd::inpaint(&mut cloud.depth);
            assert!(cloud.depth.data.iter().all(|v| v.is_finite()));
        }
    }
}

/// A predictions CSV, scored against the fixture Cornell set under both protocols (every row moved to
/// one of its samples, so every row reaches the metric).
pub fn predictions(cx: &Context, data: &[u8]) {
    let path = cx.put("predictions.csv", data);
    let Ok(read) = cfra::eval::read_predictions(&path) else {
        return;
    };
    let dataset = cx.cornell();
    let mut moved: Predictions = Predictions::new();
    for (i, list) in read.into_values().enumerate() {
        for p in &list {
            let g = p.grasp;
            assert!(
                cfra::limits::check_grasp(g.x, g.y, g.opening, g.jaw).is_ok(),
                "{g:?} was read"
            );
            assert!(
                p.quality.is_finite() && g.angle.is_finite(),
                "{p:?} was read"
            );
        }
        let id = &dataset.samples[i % dataset.samples.len()].id;
        moved.entry(id.clone()).or_default().extend(list);
    }
    for protocol in cfra::protocol::ALL {
        let (report, _) = cfra::eval::evaluate(dataset, &moved, &EvalSettings::new(protocol))
            .expect("predictions of the dataset's samples score");
        assert!((0.0..=1.0).contains(&report.accuracy));
    }
}

/// An npz archive (the maps `cfra predict --maps` writes) and a bare npy array.
pub fn npz(cx: &Context, data: &[u8]) {
    let check = |a: &cfra::npz::Array| {
        assert!(a.data.len() <= cfra::limits::MAX_ARRAY_ELEMENTS);
        let elements = a.shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
        assert_eq!(elements, Some(a.data.len()), "shape {:?}", a.shape);
    };
    if let Ok(arrays) = cfra::npz::read_npz(&cx.put("maps.npz", data)) {
        arrays.values().for_each(check);
    }
    if let Ok(array) = cfra::npz::parse_npy(data) {
        check(&array);
    }
}

/// A split file, an `image,object` CSV and Cornell's `z.txt` (the inputs of `cfra split` and `--split`).
pub fn split(cx: &Context, data: &[u8]) {
    let path = cx.put("split.json", data);
    if let Ok(split) = cfra::dataset::split::Split::read(&path) {
        for f in 0..split.folds.len() {
            split.fold(f).expect("a listed fold exists");
        }
        assert!(split.fold(split.folds.len()).is_err());
        let _ = split.check_dataset(cx.cornell());
    }
    let _ = cfra::dataset::split::read_object_map(&path);
    let _ = cfra::dataset::split::read_cornell_z(&path);
}

/// A checkpoint: its sidecar and its safetensors weights, loaded into the tiny network, and the training
/// log beside them (what `--resume` and `--model` read).
pub fn checkpoint(cx: &Context, data: &[u8]) {
    use cfra::loader::checkpoint;
    let (sidecar, weights) = halves(data);
    let json = cx.put("run/best.json", sidecar);
    if let Ok(side) = checkpoint::read_sidecar(&json) {
        assert!(checkpoint::check_config(&side.network.config).is_ok());
    }
    let _ = cfra::train::read_log(&json);
    let device = candle_core::Device::Cpu;
    let path = cx.put("run/best.safetensors", weights);
    if checkpoint::load_tensors(&path, &device).is_ok() {
        let config = cfra::model::CfraSettings::tiny();
        let (_, varmap) = cfra::model::cfra::build(&config, Variant::Full, Input::Rgbd, 0, &device)
            .expect("the tiny network builds");
        let _ = checkpoint::load_into(&varmap, &path, &device);
    }
}

/// A `cfra reproduce` TOML configuration.
pub fn config(_cx: &Context, data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    if let Ok(cfg) = cfra::reproduce::ReproSettings::parse(&text, Path::new("c.toml")) {
        let _ = cfg.datasets();
    }
}

/// The same bytes as an RGB image (PNG or JPEG), a grey PNG mask and a depth TIFF, through the readers'
/// decoding limits.
pub fn images(cx: &Context, data: &[u8]) {
    use cfra::dataset::images;
    if let Ok(rgb) = images::read_rgb(&cx.put("r.png", data)) {
        assert_eq!(rgb.data.len(), rgb.width * rgb.height * 3);
    }
    if let Ok(mask) = images::read_gray_png(&cx.put("m.png", data)) {
        assert_eq!(mask.data.len(), mask.width * mask.height);
    }
    if let Ok(depth) = images::read_depth_tiff(&cx.put("d.tiff", data)) {
        assert_eq!(depth.data.len(), depth.width * depth.height);
    }
}

/// Grasps and rectangles from ten arbitrary floats: conversions, both IoUs and the raster fill.
pub fn geometry(_cx: &Context, data: &[u8]) {
    let mut values = [0f64; 10];
    for (v, chunk) in values.iter_mut().zip(data.chunks(8)) {
        let mut bytes = [0u8; 8];
        bytes[..chunk.len()].copy_from_slice(chunk);
        *v = f64::from_le_bytes(bytes);
    }
    let grasp = |v: &[f64]| Grasp {
        x: v[0],
        y: v[1],
        angle: v[2],
        opening: v[3],
        jaw: v[4],
    };
    let (a, b) = (grasp(&values[..5]).to_rect(), grasp(&values[5..]).to_rect());
    for mode in [IouMode::Raster, IouMode::Exact] {
        let v = iou(&a, &b, mode);
        assert!(
            (0.0..=1.0).contains(&v),
            "{mode:?} IoU {v} of {a:?} and {b:?}"
        );
    }
    let (ra, rb) = (Raster::fill(&a.corners), Raster::fill(&b.corners));
    let canvas = cfra::limits::RASTER_CANVAS;
    assert!(ra.area() <= canvas * canvas);
    assert_eq!(
        ra.intersection(&rb),
        rb.intersection(&ra),
        "the raster intersection is symmetric"
    );
    if ra.area() > 0 {
        assert_eq!(
            ra.iou(&ra),
            1.0,
            "a filled rectangle overlaps itself wholly: {a:?}"
        );
    }
    for r in [
        a.rounded(),
        a.truncated(),
        a.translated(values[5], values[6]),
    ] {
        let _ = Raster::fill(&r.corners);
    }
    let back = a.to_grasp();
    let moderate =
        values[..5].iter().all(|v| v.abs() < 1e4) && values[3].abs() > 1.0 && values[4].abs() > 1.0;
    if moderate {
        let g = grasp(&values[..5]);
        assert!(
            (back.x - g.x).abs() < 1e-6 && (back.y - g.y).abs() < 1e-6,
            "{g:?} -> {back:?}"
        );
        assert!(
            cfra::grasp::angle_difference(back.angle, g.angle).abs() < 1e-6,
            "{g:?} -> {back:?}"
        );
        assert!(iou(&a, &a, IouMode::Exact) > 0.999_999, "{a:?}");
    }
    let w = cfra::grasp::wrap_angle(values[2]);
    assert!(
        !values[2].is_finite()
            || (-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2).contains(&w),
        "{w}"
    );
}

/// A PyTorch file (zip or legacy pickle), converted to candle tensors as `cfra import` does.
pub fn torch(cx: &Context, data: &[u8]) {
    if let Ok(file) = cfra::torch_file::read(&cx.put("weights.pt", data)) {
        for (name, t) in &file.tensors {
            let elements = t.shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
            assert_eq!(
                elements,
                Some(t.values.len()),
                "{name}: shape {:?}",
                t.shape
            );
        }
        cfra::torch_file::to_candle(&file, &candle_core::Device::Cpu)
            .expect("tensors read convert");
    }
}

/// OCID-grasp `Annotations/<img>.txt` in a sequence folder.
pub fn ocid(cx: &Context, data: &[u8]) {
    cx.put("ocid/ARID20/table/top/seq01/Annotations/result_0.txt", data);
    open_and_score(&cx.scratch.join("ocid"), Format::Ocid, 1);
}

/// A Grasp-Anything label file (`torch.save`d tensor), read by the restricted pickle reader.
pub fn grasp_anything(cx: &Context, data: &[u8]) {
    let scene = "0".repeat(64);
    cx.put(
        &format!("grasp_anything/grasp_label_positive/{scene}_0.pt"),
        data,
    );
    open_and_score(&cx.scratch.join("grasp_anything"), Format::GraspAnything, 1);
}

/// VMRD `Grasps/<id>.txt` and its `Annotations/<id>.xml` (the two halves).
pub fn vmrd(cx: &Context, data: &[u8]) {
    let (grasps, xml) = halves(data);
    cx.put("vmrd/Grasps/00001.txt", grasps);
    cx.put("vmrd/Annotations/00001.xml", xml);
    open_and_score(&cx.scratch.join("vmrd"), Format::Vmrd, 1);
}

/// A GraspNet rectangle file (`.npy`, N x 7).
pub fn graspnet(cx: &Context, data: &[u8]) {
    cx.put("graspnet/scenes/scene_0100/realsense/rect/0000.npy", data);
    let root = cx.scratch.join("graspnet");
    open_and_score(&root, Format::GraspNetRealsense, 1);
    // A minimum score keeps a subset of the rows.
    let reading = |min_score| Reading {
        format: FormatChoice::Given(Format::GraspNetRealsense),
        min_score,
    };
    let all = Dataset::scan(&root, reading(None)).expect("the file exists");
    let scored = Dataset::scan(&root, reading(Some(0.5))).expect("the file exists");
    assert!(scored.rect_counts().0 <= all.rect_counts().0);
    assert!(scored.skipped <= all.skipped);
}

/// Grasp-Anything's pickled id lists (`seen.obj`), read by the restricted pickle reader.
pub fn lists(cx: &Context, data: &[u8]) {
    if let Ok(ids) = cfra::dataset::official::pickled_ids(&cx.put("seen.obj", data)) {
        assert!(
            ids.len() <= data.len(),
            "{} ids from {} bytes",
            ids.len(),
            data.len()
        );
    }
}

/// A dataset index file: it decodes whole or not at all, and never allocates past its own size. The
/// stamp it must carry is read from the input itself (bytes 8..16), so the fuzzer reaches the body.
pub fn index(cx: &Context, data: &[u8]) {
    use cfra::dataset::index::{decode, Reader};
    let stamp = data
        .get(8..16)
        .map_or(0, |b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
    let mut reader = Reader {
        input: data,
        left: data.len() as u64,
    };
    if let Some(d) = decode(&mut reader, &cx.scratch, stamp) {
        for s in &d.samples {
            assert_bounded(&s.positives, "index positives");
        }
        assert!(d.samples.len() <= data.len());
    }
}

/// Camera files (cfra's JSON, ROS YAML) and pose files; a camera that reads takes a grasp to metres.
pub fn camera(cx: &Context, data: &[u8]) {
    let (text, pose) = halves(data);
    let pose = cfra::camera::Pose::read(&cx.put("pose.txt", pose)).ok();
    let Ok(camera) = cfra::camera::Camera::read(&cx.put("camera.yaml", text)) else {
        return;
    };
    // A small picture of the camera's size at most, so that a huge stated size allocates nothing big.
    let (w, h) = (camera.width.min(64), camera.height.min(64));
    let depth = cfra::dataset::images::Gray::new(w, h, 0.5);
    let grasp = Grasp {
        x: w as f64 / 2.0,
        y: h as f64 / 2.0,
        angle: 0.3,
        opening: 10.0,
        jaw: 4.0,
    };
    if let Some(m) = cfra::camera::metres::to_metres(&grasp, &depth, &camera, 5, pose.as_ref()) {
        assert!(m.centre[2] > 0.0 && m.opening >= 0.0, "{m:?}");
        if let Some(r) = &m.robot {
            let norm: f64 = r.quaternion.iter().map(|v| v * v).sum();
            assert!((norm - 1.0).abs() < 1e-6, "{r:?}");
        }
    }
}
