//! The multi-object set of Chu, Xu and Vela (RA-L 2018): `annotations/rgb_NNNN_annotations.txt` in the
//! Cornell rectangle format, pictures `rgb_NNNN.png` (or `.jpg`) and depth `depth_NNNN.tiff` (or `.png`)
//! beside the `annotations/` folder, in an `images/` folder there, or in `annotations/` itself. Viewed
//! and scored as Cornell (cropped, corners rounded by the reference).

use super::layout::{parent_name, FileKind, Framing, Layout, Required};
use super::rects::{parse_cornell, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct Clutter;

impl Layout for Clutter {
    fn name(&self) -> &'static str {
        "clutter"
    }

    fn annotation_suffix(&self) -> &'static str {
        "_annotations.txt"
    }

    fn accepts(&self, rel: &str) -> bool {
        parent_name(rel) == Some("annotations")
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        parse_cornell(path, bytes)
    }

    fn locate(
        &self,
        sample: &mut Sample,
        dir: &Path,
        _read_rects: &mut dyn FnMut(&Path) -> Option<Vec<Rect>>,
    ) {
        let base = dir.parent().unwrap_or(Path::new("."));
        let places = [base.to_path_buf(), base.join("images"), dir.to_path_buf()];
        let find = |name: &str, extensions: [&str; 2]| {
            places
                .iter()
                .flat_map(|p| extensions.map(|ext| p.join(format!("{name}.{ext}"))))
                .find(|p| p.is_file())
        };
        sample.rgb = find(&sample.id, ["png", "jpg"]);
        sample.depth = find(&sample.id.replacen("rgb_", "depth_", 1), ["tiff", "png"]);
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        vec![Required {
            what: "RGB image",
            path: s.rgb.clone(),
            expected: format!("{}.png or .jpg", s.id),
            kind: FileKind::Rgb,
        }]
    }

    fn rounds_corners(&self) -> bool {
        true
    }

    fn framing(&self) -> Framing {
        Framing::Crop
    }
}
