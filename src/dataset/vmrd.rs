//! VMRD, the Visual Manipulation Relationship Dataset (Zhang et al., IROS 2019): `Grasps/<id>.txt`, one
//! grasp a line `x1 y1 x2 y2 x3 y3 x4 y4 <object index> <label>` (pixels), beside `JPEGImages/<id>.jpg`
//! (about 1000 x 750), `Annotations/<id>.xml` (VOC objects with an `<index>` and parent / child
//! relations) and `ImageSets/Main/*.txt`. A sample is one picture; its id is the file's stem.
//!
//! As the reference loader (andvg3/Grasp-Anything `grasp.py` `load_from_vmrd_file`) reads a line: the
//! first eight numbers rounded to integers, as four (x, y) corners in the file's order; what follows is
//! not used. It splits on single spaces (a doubled space or a tab stops it); cfra splits on any
//! whitespace, and a line with fewer than eight numbers is skipped and counted. The picture is cropped
//! around the truths' mean centre as for Cornell. The object set of a picture (the sorted class names of
//! its XML's objects, joined with `+`) is the sample's object, so an object-wise split keeps pictures of
//! one set of objects on one side.

use super::layout::{existing, parent_name, FileKind, Framing, Layout, Required};
use super::rects::{finite_numbers, lines, Parsed};
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

pub struct Vmrd;

impl Layout for Vmrd {
    fn name(&self) -> &'static str {
        "vmrd"
    }

    fn annotation_suffix(&self) -> &'static str {
        ".txt"
    }

    fn accepts(&self, rel: &str) -> bool {
        parent_name(rel) == Some("Grasps")
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        let mut parsed = Parsed::default();
        for (i, line) in lines(bytes).into_iter().enumerate() {
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            match finite_numbers(first_fields(line, 8), None) {
                Ok(v) if v.len() == 8 => {
                    let corners = [[v[0], v[1]], [v[2], v[3]], [v[4], v[5]], [v[6], v[7]]];
                    parsed.push_within_limits(path, i + 1, Rect { corners });
                }
                Ok(v) => parsed.skip(
                    path,
                    i + 1,
                    format!(
                        "expected eight corner coordinates, got {}; grasp skipped",
                        v.len()
                    ),
                ),
                Err(message) => parsed.skip(path, i + 1, format!("{message}; grasp skipped")),
            }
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
        let id = &sample.id;
        sample.rgb = existing(base.join("JPEGImages").join(format!("{id}.jpg")));
        sample.object = std::fs::read(base.join("Annotations").join(format!("{id}.xml")))
            .ok()
            .and_then(|xml| object_set(&String::from_utf8_lossy(&xml)));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        vec![Required {
            what: "RGB image",
            path: s.rgb.clone(),
            expected: format!("JPEGImages/{}.jpg", s.id),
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

/// The start of `line` up to the end of its `n`th whitespace-separated field (all of it when shorter).
fn first_fields(line: &[u8], n: usize) -> &[u8] {
    let mut fields = 0;
    for (i, pair) in line.windows(2).enumerate() {
        if !pair[0].is_ascii_whitespace() && pair[1].is_ascii_whitespace() {
            fields += 1;
            if fields == n {
                return &line[..=i];
            }
        }
    }
    line
}

/// The sorted, distinct class names of a VOC annotation's `<object>`s joined with `+`; `None` where it
/// names none. A plain scan for the two tags, which is all of XML that VOC files use here.
pub fn object_set(xml: &str) -> Option<String> {
    let mut names: Vec<&str> = xml
        .split("<object>")
        .skip(1)
        .filter_map(|object| {
            let object = object.split("</object>").next()?;
            let name = object.split("<name>").nth(1)?.split("</name>").next()?;
            Some(name.trim()).filter(|n| !n.is_empty())
        })
        .collect();
    names.sort_unstable();
    names.dedup();
    (!names.is_empty()).then(|| names.join("+"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_objects() {
        let text = b"10.4 20 30 20 30 40 10 40 2 1\r\n1 2 3 4 5\n1  2\t3 4 5 6 7 8 0 x\n";
        let p = Vmrd.parse(Path::new("Grasps/00001.txt"), text);
        assert_eq!((p.rects.len(), p.skipped), (2, 1));
        assert_eq!(p.rects[0].corners[0], [10.4, 20.0]);
        assert_eq!(p.problems[0].line, Some(2));
        let xml = "<annotation><object><name>knife</name><index>1</index></object>\
                   <object><name> apple </name></object><object><name>knife</name></object>";
        assert_eq!(object_set(xml).as_deref(), Some("apple+knife"));
        assert_eq!(object_set("<annotation/>"), None);
    }
}
