//! Grasp-Anything and Grasp-Anything++ (Vuong et al., 2023 and 2024): synthetic 416 x 416 scenes,
//! `image/<scene>.jpg`, with one label file a scene's object (`grasp_label_positive/<scene>_<obj>.pt`)
//! or, in Grasp-Anything++, a scene's object part (`grasp_label/<scene>_<obj>_<part>.pt`). A label file
//! is a `torch.save`d float tensor of M x 6 rows `(quality, x, y, opening, jaw, theta in degrees)`, read
//! through cfra's restricted pickle reader (nothing in it runs). A sample is one label file with its
//! scene's picture, as the authors' loader counts them; its id is the file's stem, the form the
//! official seen / unseen split lists use. RGB only: the dataset has no depth.
//!
//! As the authors' loader (andvg3/Grasp-Anything `grasp_anything_data.py`, `grasp.py`) reads a row: a
//! grasp at (x, y), angle `-theta` in radians (the angle is flipped, as Jacquard's), opening and jaw as
//! given; the quality column is not used and every row is a truth. It frames the dataset as Jacquard:
//! the whole picture resized, truths scaled by input size / 416 and cast to integers by its rotate and
//! zoom; so does this layout. Its picture lookup replaces `_<one digit>.pt` with `.jpg`, which misses
//! objects numbered 10 and above; cfra takes the scene (the text before the first `_`, a SHA-256 that
//! has none) and notes how many samples that lookup would miss.

use super::layout::{existing, parent_name, FileKind, Framing, Layout, Required};
use super::rects::{flipped_grasp, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct GraspAnything;

/// The side of the dataset's pictures.
pub const SIDE: f64 = 416.0;

/// The label folders: Grasp-Anything's and Grasp-Anything++'s.
const LABEL_FOLDERS: [&str; 2] = ["grasp_label_positive", "grasp_label"];

/// The scene a sample's picture shows.
pub fn scene(id: &str) -> &str {
    id.split('_').next().unwrap_or(id)
}

impl Layout for GraspAnything {
    fn name(&self) -> &'static str {
        "grasp-anything"
    }

    fn annotation_suffix(&self) -> &'static str {
        ".pt"
    }

    fn accepts(&self, rel: &str) -> bool {
        parent_name(rel).is_some_and(|d| LABEL_FOLDERS.contains(&d))
    }

    fn notes(&self, rels: &[&str]) -> Vec<String> {
        let mut notes = Vec::new();
        let positive: Vec<&&str> = rels
            .iter()
            .filter(|r| parent_name(r) == Some(LABEL_FOLDERS[0]))
            .collect();
        if !positive.is_empty() && positive.len() < rels.len() {
            notes.push(format!(
                "both label folders: {} grasp_label_positive (Grasp-Anything) and {} grasp_label \
                 (Grasp-Anything++) files, read as one dataset",
                positive.len(),
                rels.len() - positive.len()
            ));
        }
        let missed = positive
            .iter()
            .filter(|r| {
                let id = self.id(r);
                let object = id.rsplit_once('_').map_or("", |(_, o)| o);
                !(object.len() == 1 && object.bytes().all(|b| b.is_ascii_digit()))
            })
            .count();
        if missed > 0 {
            notes.push(format!(
                "{missed} samples' object numbers are not one digit: the authors' loader, which \
                 finds a picture by replacing `_<digit>.pt` with `.jpg`, misses their pictures; \
                 cfra finds them by the scene"
            ));
        }
        notes
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        let mut parsed = Parsed::default();
        let tensor = match crate::torch_file::read_lone_tensor(path, bytes) {
            Ok(t) => t,
            Err(e) => {
                parsed.problems.push(super::Problem::from_error(path, &e));
                return parsed;
            }
        };
        let rows = match tensor.shape[..] {
            [m, 6] => m,
            _ => {
                parsed.problems.push(super::Problem::file(
                    path,
                    format!("expected an M x 6 tensor, found shape {:?}", tensor.shape),
                ));
                return parsed;
            }
        };
        for (row, v) in tensor.values.chunks_exact(6).take(rows).enumerate() {
            let grasp = flipped_grasp(v[1], v[2], v[5], v[3], v[4]);
            parsed.push_within_limits(path, row + 1, grasp.to_rect());
        }
        parsed
    }

    fn locate(
        &self,
        sample: &mut Sample,
        dir: &Path,
        _read_rects: &mut dyn FnMut(&Path) -> Option<Vec<Rect>>,
    ) {
        let base = dir.parent().unwrap_or(Path::new("."));
        let scene = scene(&sample.id);
        sample.rgb = existing(base.join("image").join(format!("{scene}.jpg")));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        vec![Required {
            what: "RGB image",
            path: s.rgb.clone(),
            expected: format!("image/{}.jpg", scene(&s.id)),
            kind: FileKind::Rgb,
        }]
    }

    fn rounds_corners(&self) -> bool {
        false
    }

    fn resized_from(&self) -> Option<f64> {
        Some(SIDE)
    }

    fn framing(&self) -> Framing {
        Framing::Resize
    }
}
