//! OCID-grasp (Ainetter and Fraundorfer, ICRA 2021): cluttered tabletop and floor scenes of the OCID
//! dataset, `<ARID10|ARID20|YCB10>/<table|floor>/<top|bottom>/[category/]seqNN/` with `rgb/<img>.png`
//! (640 x 480), `depth/<img>.png` (16-bit millimetres) and `Annotations/<img>.txt`, Cornell-style
//! rectangles (one `x y` pair a line, four lines a rectangle). A sample is one annotated picture, its id
//! `<sequence path>/<img>` (`ARID20/table/top/seq08/result_2018-08-21-14-44-31`), since picture names
//! repeat across sequences; the official split files name the same picture `seq_path,img_name.png`.
//!
//! The reference loader (andvg3/Grasp-Anything `ocid_grasp_data.py`) reads the files as Cornell's
//! (corners rounded to integers) and crops around the truths' mean centre as for Cornell; this layout
//! does the same. Its glob `*/*/*/*/*/Annotations/*.txt` assumes the category level: sequences without
//! it are missed there. cfra reads every `seqNN/Annotations/*.txt` and notes how many lie outside that
//! glob.

use super::layout::{existing, FileKind, Framing, Layout, Required};
use super::rects::{parse_cornell, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct Ocid;

/// The folders between the root and `Annotations/` that the reference glob requires.
const GLOB_LEVELS: usize = 5;

impl Layout for Ocid {
    fn name(&self) -> &'static str {
        "ocid"
    }

    fn annotation_suffix(&self) -> &'static str {
        ".txt"
    }

    fn accepts(&self, rel: &str) -> bool {
        let mut up = rel.rsplit('/').skip(1);
        up.next() == Some("Annotations") && up.next().is_some_and(|s| s.starts_with("seq"))
    }

    fn id(&self, rel: &str) -> String {
        let stem = rel.strip_suffix(".txt").unwrap_or(rel);
        match stem.rsplit_once("/Annotations/") {
            Some((sequence, image)) => format!("{sequence}/{image}"),
            None => stem.to_string(),
        }
    }

    fn notes(&self, rels: &[&str]) -> Vec<String> {
        let outside = rels
            .iter()
            .filter(|r| r.split('/').count() != GLOB_LEVELS + 2)
            .count();
        if outside == 0 {
            return Vec::new();
        }
        vec![format!(
            "{outside} of {} annotation files lie outside the authors' loader's glob \
             */*/*/*/*/Annotations/*.txt (a sequence without a category folder): read here, \
             missed there",
            rels.len()
        )]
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
        let sequence = dir.parent().unwrap_or(Path::new("."));
        let image = sample.id.rsplit('/').next().unwrap_or(&sample.id);
        sample.rgb = existing(sequence.join("rgb").join(format!("{image}.png")));
        sample.depth = existing(sequence.join("depth").join(format!("{image}.png")));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        let image = s.id.rsplit('/').next().unwrap_or(&s.id);
        vec![
            Required {
                what: "RGB image",
                path: s.rgb.clone(),
                expected: format!("rgb/{image}.png"),
                kind: FileKind::Rgb,
            },
            Required {
                what: "depth image",
                path: s.depth.clone(),
                expected: format!("depth/{image}.png"),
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
