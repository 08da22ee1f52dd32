//! The Cornell grasp dataset: folders `01/` .. `10/` of `pcdNNNNcpos.txt` (positive rectangles, four
//! corner lines each), `pcdNNNNcneg.txt` (negatives), `pcdNNNNr.png` (RGB), `pcdNNNN.txt` (the point
//! cloud) and, where made (`cfra dataset depth`), `pcdNNNNd.tiff`. Pictures are 640 x 480, cropped to the
//! network's window; the reference rounds the corners it reads.

use super::layout::{existing, FileKind, Framing, Layout, Required};
use super::rects::{parse_cornell, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct Cornell;

impl Layout for Cornell {
    fn name(&self) -> &'static str {
        "cornell"
    }

    fn annotation_suffix(&self) -> &'static str {
        "cpos.txt"
    }

    fn accepts(&self, rel: &str) -> bool {
        rel.rsplit('/').next().is_some_and(|n| n.starts_with("pcd"))
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        parse_cornell(path, bytes)
    }

    fn locate(
        &self,
        sample: &mut Sample,
        dir: &Path,
        read_rects: &mut dyn FnMut(&Path) -> Option<Vec<Rect>>,
    ) {
        let id = &sample.id;
        sample.negatives = read_rects(&dir.join(format!("{id}cneg.txt"))).unwrap_or_default();
        sample.rgb = existing(dir.join(format!("{id}r.png")));
        sample.depth = existing(dir.join(format!("{id}d.tiff")));
        sample.point_cloud = existing(dir.join(format!("{id}.txt")));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        let hint = if s.point_cloud.is_some() {
            "; `cfra dataset depth` makes it from the point cloud"
        } else {
            ""
        };
        vec![
            Required {
                what: "RGB image",
                path: s.rgb.clone(),
                expected: format!("{}r.png", s.id),
                kind: FileKind::Rgb,
            },
            Required {
                what: "depth image",
                path: s.depth.clone(),
                expected: format!("{}d.tiff{hint}", s.id),
                kind: FileKind::Depth,
            },
        ]
    }

    fn rounds_corners(&self) -> bool {
        true
    }

    fn framing(&self) -> Framing {
        Framing::Crop
    }
}
