//! GraspNet-1Billion's planar rectangles (Fang et al., CVPR 2020): 190 scenes of 256 views from two
//! cameras, `scenes/scene_XXXX/<kinect|realsense>/rect/NNNN.npy` beside `rgb/NNNN.png` (1280 x 720) and
//! `depth/NNNN.png` (16-bit millimetres). A rectangle file is a float32 N x 7 array of rows
//! `[centre x, centre y, opening x, opening y, height, score, object id]` (graspnetAPI `RectGrasp`): the
//! axis runs from the centre to the opening point, the opening is twice its length, the jaw is the
//! height. One camera makes a dataset (`--format graspnet-realsense` or `graspnet-kinect`; detection
//! takes realsense where both are present); a sample is one view, id `scene_XXXX/NNNN`.
//!
//! The score: graspnetAPI loads it as 1.1 minus the friction coefficient (higher is better), a
//! maintainer wrote 1 minus it (graspnetAPI #27); its loader once kept rows with `score >= 1.1 -
//! thresh` and today returns the file unfiltered. Here every row is a truth, as today's API returns
//! them, unless a minimum score is asked for (`--min-score S`: rows scored below S are left out and
//! counted in a note; the old loader's `fric_coef_thresh = t` is `S = 1.1 - t`). GraspNet's
//! rectangles are not loaded by the Grasp-Anything repository's code; this layout frames them as
//! Cornell (a crop around the truths' mean centre, corners rounded under the reference protocols).

use super::layout::{existing, FileKind, Framing, Layout, Required};
use super::rects::Parsed;
use super::Sample;
use crate::grasp::Rect;
use std::path::Path;

/// One camera's rectangles.
pub struct GraspNet {
    pub camera: &'static str,
    pub name: &'static str,
}

pub const REALSENSE: GraspNet = GraspNet {
    camera: "realsense",
    name: "graspnet-realsense",
};
pub const KINECT: GraspNet = GraspNet {
    camera: "kinect",
    name: "graspnet-kinect",
};

/// The scene number of a sample id `scene_XXXX/NNNN`.
pub fn scene_number(id: &str) -> Option<u32> {
    id.strip_prefix("scene_")?.split('/').next()?.parse().ok()
}

/// One row's rectangle: corners centre -/+ axis -/+ normal * height / 2, the first edge along the axis.
fn row_rect(v: &[f64]) -> Option<Rect> {
    let (cx, cy, ax, ay, height) = (v[0], v[1], v[2] - v[0], v[3] - v[1], v[4]);
    let length = ax.hypot(ay);
    if length == 0.0 || !length.is_finite() {
        return None;
    }
    let (nx, ny) = (-ay / length * height / 2.0, ax / length * height / 2.0);
    Some(Rect {
        corners: [
            [cx - ax - nx, cy - ay - ny],
            [cx + ax - nx, cy + ay - ny],
            [cx + ax + nx, cy + ay + ny],
            [cx - ax + nx, cy - ay + ny],
        ],
    })
}

impl Layout for GraspNet {
    fn name(&self) -> &'static str {
        self.name
    }

    fn annotation_suffix(&self) -> &'static str {
        ".npy"
    }

    fn accepts(&self, rel: &str) -> bool {
        let mut up = rel.rsplit('/').skip(1);
        up.next() == Some("rect")
            && up.next() == Some(self.camera)
            && up.next().is_some_and(|s| s.starts_with("scene_"))
    }

    fn id(&self, rel: &str) -> String {
        let parts: Vec<&str> = rel.rsplit('/').collect();
        let view = parts[0].strip_suffix(".npy").unwrap_or(parts[0]);
        match parts.get(3) {
            Some(scene) => format!("{scene}/{view}"),
            None => view.to_string(),
        }
    }

    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed {
        self.parse_scored(path, bytes, None)
    }

    fn has_scores(&self) -> bool {
        true
    }

    fn parse_scored(&self, path: &Path, bytes: &[u8], min_score: Option<f64>) -> Parsed {
        let mut parsed = Parsed::default();
        let array = match crate::npz::parse_npy(bytes) {
            Ok(a) if a.shape.len() == 2 && a.shape[1] == 7 => a,
            Ok(a) => {
                let message = format!("expected an N x 7 array, found shape {:?}", a.shape);
                parsed.problems.push(super::Problem::file(path, message));
                return parsed;
            }
            Err(message) => {
                parsed.problems.push(super::Problem::file(path, message));
                return parsed;
            }
        };
        for (row, v) in array.data.chunks_exact(7).enumerate() {
            // A NaN score is below every minimum.
            if min_score.is_some_and(|m| v[5].is_nan() || v[5] < m) {
                parsed.below += 1;
                continue;
            }
            match row_rect(v) {
                Some(rect) => parsed.push_within_limits(path, row + 1, rect),
                None => parsed.skip(
                    path,
                    row + 1,
                    "the opening point is the centre (or not finite); rectangle skipped".into(),
                ),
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
        let camera = dir.parent().unwrap_or(Path::new("."));
        let view = sample.id.rsplit('/').next().unwrap_or(&sample.id);
        sample.rgb = existing(camera.join("rgb").join(format!("{view}.png")));
        sample.depth = existing(camera.join("depth").join(format!("{view}.png")));
    }

    fn required(&self, s: &Sample) -> Vec<Required> {
        let view = s.id.rsplit('/').next().unwrap_or(&s.id);
        vec![
            Required {
                what: "RGB image",
                path: s.rgb.clone(),
                expected: format!("{}/rgb/{view}.png", self.camera),
                kind: FileKind::Rgb,
            },
            Required {
                what: "depth image",
                path: s.depth.clone(),
                expected: format!("{}/depth/{view}.png", self.camera),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_api_row_makes_its_rectangle() {
        // The row graspnetAPI #11 prints: centre (421.14, 501.38), opening point (368.52, 471.48).
        let r = row_rect(&[421.14, 501.38, 368.52, 471.48, 26.99, 0.5, 14.0]).unwrap();
        let g = r.to_grasp();
        let half = (421.14f64 - 368.52).hypot(501.38 - 471.48);
        assert!((g.opening - 2.0 * half).abs() < 1e-9);
        assert!((g.jaw - 26.99).abs() < 1e-9);
        assert!((g.x - 421.14).abs() < 1e-9 && (g.y - 501.38).abs() < 1e-9);
        assert!(row_rect(&[1.0, 1.0, 1.0, 1.0, 5.0, 0.5, 0.0]).is_none());
        assert_eq!(
            REALSENSE.id("scenes/scene_0101/realsense/rect/0007.npy"),
            "scene_0101/0007"
        );
        assert!(REALSENSE.accepts("scenes/scene_0101/realsense/rect/0007.npy"));
        assert!(!KINECT.accepts("scenes/scene_0101/realsense/rect/0007.npy"));
        assert_eq!(scene_number("scene_0101/0007"), Some(101));
    }
}
