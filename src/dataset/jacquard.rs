//! The Jacquard dataset: one folder an object, `<n>_<hash>_grasps.txt` (one grasp a line,
//! `x;y;theta;opening;jaw`) beside `_RGB.png`, `_perfect_depth.tiff`, `_stereo_depth.tiff` and
//! `_mask.png`. Pictures are 1024 x 1024 renders, resized whole to the network's input; the reference
//! scores there (truths scaled by input size / 1024). The object is the folder.

use super::layout::{existing, FileKind, Framing, Layout, Required};
use super::rects::{parse_jacquard, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct Jacquard;

impl Layout for Jacquard {
    fn name(&self) -> &'static str {
        "jacquard"
    }

    fn annotation_suffix(&self) -> &'static str {
        "_grasps.txt"
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        parse_jacquard(path, bytes)
    }

    fn locate(
        &self,
        sample: &mut Sample,
        dir: &Path,
        _read_rects: &mut dyn FnMut(&Path) -> Option<Vec<Rect>>,
    ) {
        let id = &sample.id;
        sample.object = dir.file_name().map(|d| d.to_string_lossy().into_owned());
        sample.rgb = existing(dir.join(format!("{id}_RGB.png")));
        sample.depth = existing(dir.join(format!("{id}_perfect_depth.tiff")));
        sample.stereo_depth = existing(dir.join(format!("{id}_stereo_depth.tiff")));
        sample.mask = existing(dir.join(format!("{id}_mask.png")));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        let file = |what, path: &Option<std::path::PathBuf>, suffix: &str, kind| Required {
            what,
            path: path.clone(),
            expected: format!("{}{suffix}", s.id),
            kind,
        };
        vec![
            file("RGB image", &s.rgb, "_RGB.png", FileKind::Rgb),
            file(
                "perfect depth",
                &s.depth,
                "_perfect_depth.tiff",
                FileKind::Depth,
            ),
            file(
                "stereo depth",
                &s.stereo_depth,
                "_stereo_depth.tiff",
                FileKind::Depth,
            ),
            file("mask", &s.mask, "_mask.png", FileKind::Mask),
        ]
    }

    fn rounds_corners(&self) -> bool {
        false
    }

    fn resized_from(&self) -> Option<f64> {
        Some(1024.0)
    }

    fn framing(&self) -> Framing {
        Framing::Resize
    }
}
