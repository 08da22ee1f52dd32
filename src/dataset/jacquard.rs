//! The Jacquard dataset: one folder an object, `<n>_<hash>_grasps.txt` (one grasp a line,
//! `x;y;theta;opening;jaw`) beside `_RGB.png`, `_perfect_depth.tiff`, `_stereo_depth.tiff` and
//! `_mask.png`. Pictures are 1024 x 1024 renders, resized whole to the network's input; the reference
//! scores there (truths scaled by input size / 1024). The object is the folder. Jacquard V2 (Li et al.)
//! keeps V1's files in a tree with one more level (`JacquardV2_Dataset_N/<object>/`), so this reader
//! reads both; its notes name the tree it found.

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

    fn notes(&self, rels: &[&str]) -> Vec<String> {
        let archives = |prefix: &str| {
            let mut names: Vec<&str> = rels
                .iter()
                .filter_map(|r| r.split('/').find(|c| c.starts_with(prefix)))
                .collect();
            names.dedup();
            names.sort_unstable();
            names.dedup();
            names.len()
        };
        let (v2, v1) = (
            archives("JacquardV2_Dataset_"),
            archives("Jacquard_Dataset_"),
        );
        vec![match (v2, v1) {
            (0, 0) => "tree: one folder an object (Jacquard V1 or V2 unpacked flat)".to_string(),
            (n, 0) => format!(
                "tree: Jacquard V2 ({n} JacquardV2_Dataset_N folders of object folders), read as \
                 V1's format"
            ),
            (0, n) => format!(
                "tree: {n} Jacquard_Dataset_N archive folders of object folders (V1's release, or \
                 V2's in 12 archives)"
            ),
            (a, b) => format!(
                "tree: mixed, {a} JacquardV2_Dataset_N and {b} Jacquard_Dataset_N folders: V1 and \
                 V2 together count an object twice"
            ),
        }]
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
