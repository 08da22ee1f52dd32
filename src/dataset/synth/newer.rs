//! `cfra synth` for the newer layouts: OCID-grasp, Grasp-Anything, VMRD and GraspNet-1Billion's
//! rectangles, each in its dataset's tree and file formats, one object a picture as for Cornell.
//!
//! - OCID-grasp: ten pictures a sequence, sequences alternating between `ARID20/table/top/seqNN` and
//!   `ARID10/floor/bottom/box/seqNN` (with and without the category level, so both depths occur),
//!   `rgb/<img>.png`, `depth/<img>.png` (16-bit millimetres), `Annotations/<img>.txt`, and
//!   `data_split/training_0.txt` / `validation_0.txt` (every fifth picture validates).
//! - Grasp-Anything: `image/<scene>.jpg` (416 x 416) and `grasp_label_positive/<scene>_0.pt`, a
//!   `torch.save`d M x 6 float32 tensor `(quality, x, y, opening, jaw, theta in degrees)` with theta of
//!   the sign the authors' loader flips; scenes are 64 hex digits as the dataset's SHA-256 names.
//! - VMRD: `JPEGImages/<id>.jpg` (1000 x 750), `Grasps/<id>.txt` (eight corner coordinates, the
//!   object's index and a label), `Annotations/<id>.xml` (one VOC object named by its shape kind) and
//!   `ImageSets/Main/{trainval,test}.txt` (every fifth picture tests).
//! - GraspNet: four views a scene, scenes numbered 47 apart modulo 190 so that small sets reach the test
//!   scenes, `scenes/scene_XXXX/realsense/{rgb/NNNN.png, depth/NNNN.png, rect/NNNN.npy}` (1280 x 720;
//!   the rectangles a float32 N x 7 `.npy`, score 1.1 minus a friction coefficient).
//!
//! OCID-grasp and GraspNet pictures are seen by a stated pinhole camera (`camera.json` at the root,
//! cfra's camera file: [`camera`]): the depth is the distance along its optical axis, and
//! `grasps3d.csv` records each positive grasp's jaws in metres in its frame, computed here from the
//! scene's geometry (the depth of the surface under the grasp's centre, [`super::Scene`]) and the
//! camera: the midpoints of the rectangle's jaw edges back-projected at that depth, which is where a
//! gripper approaching along the optical axis closes. `cfra predict --camera` is tested against them.
//!
//! Annotation files are written without waiting for the disk ([`crate::files::write_atomic_unsynced`]):
//! they are made again from the seed, and a million synced files would take hours.

use super::{cornell_rect_text, hash2, render, Layout, Object, Rng, SynthSettings, Written};
use crate::dataset::images;
use crate::files::write_atomic_unsynced as write;
use crate::grasp::Grasp;
use crate::Result;
use std::path::{Path, PathBuf};

/// Pictures a synthetic OCID sequence holds.
const OCID_SEQUENCE: usize = 10;
/// Views a synthetic GraspNet scene holds.
const GRASPNET_VIEWS: usize = 4;

/// The OCID sequence folder (below the root) and picture name of image `k`.
pub fn ocid_place(k: usize) -> (String, String) {
    let s = k / OCID_SEQUENCE;
    let sequence = if s.is_multiple_of(2) {
        format!("ARID20/table/top/seq{s:02}")
    } else {
        format!("ARID10/floor/bottom/box/seq{s:02}")
    };
    (sequence, format!("result_2018-08-21-{k:06}"))
}

/// The Grasp-Anything scene name of image `k`: 64 hex digits.
fn scene_name(seed: u64, k: usize) -> String {
    (0..4)
        .map(|i| format!("{:016x}", hash2(seed ^ 0x0067_7261_7370, k as u64, i)))
        .collect()
}

/// The GraspNet scene number and view of image `k`.
pub fn graspnet_place(k: usize) -> (usize, usize) {
    ((k / GRASPNET_VIEWS * 47) % 190, k % GRASPNET_VIEWS)
}

fn vmrd_id(k: usize) -> String {
    format!("{:05}", k + 1)
}

/// The columns of `grasps3d.csv`: the sample, the grasp's place in its annotation file, the jaws'
/// midpoints (metres, camera frame), the opening and the jaw size in metres.
pub const GRASPS3D_HEADER: &str = "image,grasp,x1,y1,z1,x2,y2,z2,opening_m,jaw_m";

/// A pinhole camera's intrinsics, in pixels.
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// The pinhole camera that sees a layout's pictures, where it has one: a pixel is about a millimetre
/// at the table; the focal lengths differ by 1% and the principal point is off the picture's centre,
/// so that a conversion that mixes them up shows.
pub fn camera(layout: Layout) -> Option<Pinhole> {
    let (_, _, (width, height)) = layout.geometry();
    let f = match layout {
        Layout::Ocid => 600.0,
        Layout::GraspNet => 1000.0,
        _ => return None,
    };
    Some(Pinhole {
        fx: f,
        fy: f * 1.01,
        cx: width as f64 / 2.0 + 3.5,
        cy: height as f64 / 2.0 - 2.5,
    })
}

/// The layout's `camera.json`: cfra's camera file (docs/deploy.md) of its camera, depth in
/// millimetres along the optical axis.
pub fn camera_json(layout: Layout, camera: &Pinhole) -> String {
    let (_, _, (width, height)) = layout.geometry();
    let json = serde_json::json!({
        "width": width, "height": height, "fx": camera.fx, "fy": camera.fy, "cx": camera.cx,
        "cy": camera.cy, "depth_unit": 0.001, "depth_along": "z",
    });
    serde_json::to_string_pretty(&json).expect("a camera serialises")
}

/// The `grasps3d.csv` rows of sample `id`: each grasp's jaws back-projected at `depths` (one a grasp).
fn grasps3d_rows(id: &str, camera: &Pinhole, grasps: &[Grasp], depths: &[f64]) -> String {
    let mut text = String::new();
    for (n, (g, &z)) in grasps.iter().zip(depths).enumerate() {
        let (s, c) = g.angle.sin_cos();
        let half = g.opening / 2.0;
        let point = |u: f64, v: f64| {
            [
                (u - camera.cx) * z / camera.fx,
                (v - camera.cy) * z / camera.fy,
                z,
            ]
        };
        let a = point(g.x - half * c, g.y + half * s);
        let b = point(g.x + half * c, g.y - half * s);
        let opening = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        // The jaw's edge runs across the closing direction: (sin, cos) in pixels.
        let jaw =
            ((g.jaw * s * z / camera.fx).powi(2) + (g.jaw * c * z / camera.fy).powi(2)).sqrt();
        text.push_str(&format!(
            "{id},{n},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{opening:.6},{jaw:.6}\n",
            a[0], a[1], a[2], b[0], b[1], b[2]
        ));
    }
    text
}

/// Writes image `k` of a newer layout.
pub fn write_image(
    layout: Layout,
    out: &Path,
    k: usize,
    object: &Object,
    rng: &mut Rng,
    cfg: &SynthSettings,
) -> Result<Written> {
    let (_, scale, size) = layout.geometry();
    let table_m = rng.uniform(0.6, 0.9);
    let scene = render(object, rng, size, scale, table_m, !cfg.annotations_only);
    let grasps = &scene.positives;
    let pixels = !cfg.annotations_only;
    let jpeg = |path: PathBuf| images::write_rgb_jpeg(&path, &scene.rgb);
    let mut grasps3d = String::new();
    let mut measured = |id: &str| {
        if let Some(camera) = camera(layout).filter(|_| pixels) {
            grasps3d = grasps3d_rows(id, &camera, grasps, &scene.centre_depths);
        }
    };
    match layout {
        Layout::Ocid => {
            let (sequence, name) = ocid_place(k);
            let dir = out.join(&sequence);
            let text = cornell_rect_text(grasps).replace("\r\n", "\n");
            write(
                &dir.join("Annotations").join(format!("{name}.txt")),
                text.as_bytes(),
            )?;
            if pixels {
                images::write_rgb_png(&dir.join("rgb").join(format!("{name}.png")), &scene.rgb)?;
                let depth = dir.join("depth").join(format!("{name}.png"));
                images::write_depth_png_mm(&depth, &scene.depth)?;
            }
            measured(&format!("{sequence}/{name}"));
        }
        Layout::GraspAnything => {
            let name = scene_name(cfg.seed, k);
            let rows: Vec<f32> = grasps
                .iter()
                .flat_map(|g| {
                    let quality = rng.uniform(0.08, 0.2);
                    [quality, g.x, g.y, g.opening, g.jaw, -g.angle.to_degrees()].map(|v| v as f32)
                })
                .collect();
            let stem = format!("{name}_0");
            let bytes = crate::torch_file::write::tensor_file_bytes(
                &stem,
                &[grasps.len(), 6],
                &rows,
                cfg.seed ^ k as u64,
            );
            write(
                &out.join("grasp_label_positive").join(format!("{stem}.pt")),
                &bytes,
            )?;
            if pixels {
                jpeg(out.join("image").join(format!("{name}.jpg")))?;
            }
        }
        Layout::Vmrd => {
            let id = vmrd_id(k);
            write(
                &out.join("Grasps").join(format!("{id}.txt")),
                vmrd_text(grasps).as_bytes(),
            )?;
            let xml = vmrd_xml(&id, object.shape.kind(), size);
            write(
                &out.join("Annotations").join(format!("{id}.xml")),
                xml.as_bytes(),
            )?;
            if pixels {
                jpeg(out.join("JPEGImages").join(format!("{id}.jpg")))?;
            }
        }
        Layout::GraspNet => {
            let (scene_no, view) = graspnet_place(k);
            let dir = out.join(format!("scenes/scene_{scene_no:04}/realsense"));
            let rows = graspnet_rows(grasps, rng);
            let npy = crate::npz::npy_bytes(&[grasps.len(), 7], &rows);
            write(&dir.join("rect").join(format!("{view:04}.npy")), &npy)?;
            if pixels {
                images::write_rgb_png(&dir.join("rgb").join(format!("{view:04}.png")), &scene.rgb)?;
                let depth = dir.join("depth").join(format!("{view:04}.png"));
                images::write_depth_png_mm(&depth, &scene.depth)?;
            }
            measured(&format!("scene_{scene_no:04}/{view:04}"));
        }
        Layout::Cornell | Layout::Jacquard => unreachable!("written by synth/mod.rs"),
    }
    Ok(Written {
        positive: grasps.len(),
        negative: 0,
        grasps3d,
    })
}

/// A VMRD grasp file: `x1 y1 x2 y2 x3 y3 x4 y4 <object index> <label>` a line.
fn vmrd_text(grasps: &[Grasp]) -> String {
    let mut text = String::new();
    for g in grasps {
        for [x, y] in g.to_rect().corners {
            text.push_str(&format!("{x:.1} {y:.1} "));
        }
        text.push_str("1 1\n");
    }
    text
}

/// A VOC annotation naming one object, VMRD's fields included.
fn vmrd_xml(id: &str, name: &str, (width, height): (usize, usize)) -> String {
    format!(
        "<annotation>\n\t<filename>{id}.jpg</filename>\n\t<size>\n\t\t<width>{width}</width>\n\
         \t\t<height>{height}</height>\n\t\t<depth>3</depth>\n\t</size>\n\t<object>\n\
         \t\t<name>{name}</name>\n\t\t<index>1</index>\n\t\t<father></father>\n\
         \t\t<children></children>\n\t</object>\n</annotation>\n"
    )
}

/// GraspNet rows `[centre x, centre y, opening x, opening y, height, score, object id]`.
fn graspnet_rows(grasps: &[Grasp], rng: &mut Rng) -> Vec<f32> {
    grasps
        .iter()
        .flat_map(|g| {
            let (s, c) = g.angle.sin_cos();
            let half = g.opening / 2.0;
            let friction = (rng.below(10) + 1) as f64 / 10.0;
            [
                g.x,
                g.y,
                g.x + half * c,
                g.y - half * s,
                g.jaw,
                1.1 - friction,
                0.0,
            ]
            .map(|v| v as f32)
        })
        .collect()
}

/// The split lists a layout ships: OCID's `data_split/`, VMRD's `ImageSets/Main/`.
pub fn write_lists(out: &Path, cfg: &SynthSettings) -> Result<()> {
    let lines = |name: &dyn Fn(usize) -> String, test: bool| -> String {
        (0..cfg.images)
            .filter(|k| (k % 5 == 4) == test)
            .map(|k| name(k) + "\n")
            .collect()
    };
    let ocid = |k: usize| {
        let (sequence, name) = ocid_place(k);
        format!("{sequence},{name}.png")
    };
    let lists: Vec<(&str, String)> = match cfg.layout {
        Layout::Ocid => vec![
            ("data_split/training_0.txt", lines(&ocid, false)),
            ("data_split/validation_0.txt", lines(&ocid, true)),
        ],
        Layout::Vmrd => vec![
            ("ImageSets/Main/trainval.txt", lines(&vmrd_id, false)),
            ("ImageSets/Main/test.txt", lines(&vmrd_id, true)),
        ],
        _ => Vec::new(),
    };
    for (path, text) in lists {
        crate::files::write_atomic(&out.join(path), text.as_bytes())?;
    }
    Ok(())
}
