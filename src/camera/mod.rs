//! Cameras and poses: the pinhole intrinsics that take a grasp from image pixels to metres
//! ([`metres`]), read from cfra's own JSON or from ROS's YAML, and the camera-to-robot pose.
//!
//! A camera file is one of:
//! - cfra's JSON: `{"width": 640, "height": 480, "fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0}`
//!   with, optionally, `"depth_unit"` (metres a depth value stands for), `"depth_along"` (`"z"`, the
//!   default, or `"ray"` where a depth value is the distance along the pixel's ray, as Cornell's
//!   `d.tiff`), and `"distortion"` (coefficients; reported, never applied);
//! - the YAML calibration file ROS's `camera_calibration` writes (`image_width`, `image_height`,
//!   `camera_matrix: {rows, cols, data}`, `distortion_coefficients`);
//! - an echoed `sensor_msgs/CameraInfo` (`width`, `height`, `K:` of ROS 1 or `k:` of ROS 2, `D:`/`d:`).
//!
//! Pictures are taken as rectified: non-zero distortion is noted ([`Camera::notes`]), not undone. The
//! depth unit, where the file does not give it, is the picture format's: a millimetre a value for a
//! 16-bit PNG (a RealSense's default), a metre for a float TIFF. A pose file is a 4 x 4 camera-to-robot
//! matrix, four rows of four numbers (GR-ConvNet's `saved_data/camera_pose.txt`). Errors name the file,
//! and the line and field where there is one.

pub mod metres;

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How a depth value is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthAlong {
    /// The point's distance along the optical axis (RealSense, Kinect, ROS depth images).
    #[default]
    Z,
    /// The point's distance from the camera centre along its ray (Cornell's `d.tiff`).
    Ray,
}

/// A pinhole camera: intrinsics in pixels of a `width` x `height` picture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Metres a depth value stands for; none: the picture format's ([`Camera::depth_unit_for`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_unit: Option<f64>,
    #[serde(default)]
    pub depth_along: DepthAlong,
    /// Distortion coefficients as the file gives them (never applied).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub distortion: Vec<f64>,
}

impl Camera {
    /// Reads a camera file: cfra's JSON, a ROS calibration YAML or an echoed CameraInfo.
    pub fn read(path: &Path) -> Result<Camera> {
        let bytes = crate::files::read_small(path, 1 << 20, "camera file")?;
        let text = std::str::from_utf8(&bytes)
            .map_err(|e| Error::format(path, format!("not UTF-8 text: {e}")))?;
        Camera::parse(path, text)
    }

    /// A camera file's text (`path` names it in errors): JSON where it starts with `{`, else YAML.
    pub fn parse(path: &Path, text: &str) -> Result<Camera> {
        let camera = if text.trim_start().starts_with('{') {
            serde_json::from_str::<Camera>(text)
                .map_err(|e| Error::parse(path, e.line(), format!("not a cfra camera file: {e}")))?
        } else {
            ros_camera(path, text)?
        };
        camera.check().map_err(|(field, message)| {
            Error::parse(path, line_of(text, field), format!("{field}: {message}"))
        })?;
        Ok(camera)
    }

    /// The field that is wrong, and why.
    fn check(&self) -> std::result::Result<(), (&'static str, String)> {
        let side = crate::limits::MAX_COORDINATE as usize;
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > side {
                return Err((field, format!("{v} is not a picture side (1 to {side})")));
            }
        }
        for (field, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err((field, format!("{v} is not a positive focal length")));
            }
        }
        for (field, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err((field, format!("{v} is not a finite number")));
            }
        }
        if let Some(u) = self.depth_unit {
            if !(u.is_finite() && u > 0.0) {
                return Err(("depth_unit", format!("{u} is not a positive unit")));
            }
        }
        Ok(())
    }

    /// Metres a value of this depth file stands for: the camera's unit, else 1 mm for a PNG and
    /// 1 m for anything else (a float TIFF).
    pub fn depth_unit_for(&self, depth: &Path) -> f64 {
        self.depth_unit
            .unwrap_or(if crate::dataset::images::is_png(depth) {
                0.001
            } else {
                1.0
            })
    }

    /// What a user should know of the file: distortion that is not undone.
    pub fn notes(&self) -> Vec<String> {
        if self.distortion.iter().any(|&d| d != 0.0) {
            vec![format!(
                "the camera has non-zero distortion {:?}: pictures are taken as rectified, it is not undone",
                self.distortion
            )]
        } else {
            Vec::new()
        }
    }
}

/// The camera of a ROS YAML file: a calibration file or an echoed CameraInfo.
fn ros_camera(path: &Path, text: &str) -> Result<Camera> {
    use yaml_rust2::{Yaml, YamlLoader};
    let docs = YamlLoader::load_from_str(text).map_err(|e| {
        Error::parse(
            path,
            e.marker().line(),
            format!("not a camera file (cfra's JSON or ROS's YAML): {e}"),
        )
    })?;
    let doc = docs.into_iter().next().unwrap_or(Yaml::Null);
    let missing = |field: &str| {
        Error::parse(
            path,
            line_of(text, field).max(1),
            format!("no {field}: a camera file gives image_width, image_height and camera_matrix (ROS calibration), or width, height and K (CameraInfo)"),
        )
    };
    let number = |field: &str, v: &Yaml| -> Result<f64> {
        match (v, v.as_f64()) {
            (Yaml::Integer(i), _) => Ok(*i as f64),
            (_, Some(f)) => Ok(f),
            _ => Err(Error::parse(
                path,
                line_of(text, field),
                format!("{field}: {v:?} is not a number"),
            )),
        }
    };
    let numbers = |field: &str, v: &Yaml| -> Result<Vec<f64>> {
        match v {
            Yaml::Array(items) => items.iter().map(|x| number(field, x)).collect(),
            _ => Err(Error::parse(
                path,
                line_of(text, field),
                format!("{field}: expected a list of numbers"),
            )),
        }
    };
    let side = |field: &str| -> Result<usize> {
        let v = number(field, &doc[field])?;
        if v.fract() != 0.0 || v < 0.0 {
            return Err(Error::parse(
                path,
                line_of(text, field),
                format!("{field}: {v} is not a whole number of pixels"),
            ));
        }
        Ok(v as usize)
    };
    // A calibration file nests the matrices' data; a CameraInfo lists them flat.
    let (width_key, height_key, matrix_key, matrix, distortion) =
        if !doc["camera_matrix"].is_badvalue() {
            (
                "image_width",
                "image_height",
                "camera_matrix",
                numbers("data", &doc["camera_matrix"]["data"])?,
                match &doc["distortion_coefficients"]["data"] {
                    Yaml::BadValue => Vec::new(),
                    v => numbers("distortion_coefficients", v)?,
                },
            )
        } else {
            let key = ["K", "k"]
                .into_iter()
                .find(|k| !doc[*k].is_badvalue())
                .ok_or_else(|| missing("camera_matrix"))?;
            let d = ["D", "d"]
                .into_iter()
                .find(|k| !doc[*k].is_badvalue())
                .map(|k| numbers(k, &doc[k]))
                .transpose()?
                .unwrap_or_default();
            ("width", "height", key, numbers(key, &doc[key])?, d)
        };
    for key in [width_key, height_key] {
        if doc[key].is_badvalue() {
            return Err(missing(key));
        }
    }
    if matrix.len() != 9 {
        return Err(Error::parse(
            path,
            line_of(text, matrix_key),
            format!(
                "the camera matrix has {} values, not 9 (a 3 x 3 matrix by rows)",
                matrix.len()
            ),
        ));
    }
    Ok(Camera {
        width: side(width_key)?,
        height: side(height_key)?,
        fx: matrix[0],
        fy: matrix[4],
        cx: matrix[2],
        cy: matrix[5],
        depth_unit: None,
        depth_along: DepthAlong::Z,
        distortion,
    })
}

/// The first line (1-based) where `field` is a key, for error messages; 0 where none is.
fn line_of(text: &str, field: &str) -> usize {
    text.lines()
        .position(|l| {
            let l = l.trim_start().trim_start_matches('"');
            l.strip_prefix(field)
                .is_some_and(|rest| rest.trim_start_matches('"').trim_start().starts_with(':'))
        })
        .map_or(0, |i| i + 1)
}

/// A camera-to-robot pose: `p_robot = R p_camera + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Rows of the 4 x 4 matrix.
    pub matrix: [[f64; 4]; 4],
}

impl Pose {
    /// Reads four rows of four numbers (separated by spaces, tabs or commas; `#` comments and blank
    /// lines skipped). The last row must be `0 0 0 1` and the rotation orthonormal (within 1e-3).
    pub fn read(path: &Path) -> Result<Pose> {
        let bytes = crate::files::read_small(path, 1 << 16, "pose file")?;
        let mut rows = Vec::new();
        for (n, line) in crate::dataset::rects::lines(&bytes).into_iter().enumerate() {
            let text = std::str::from_utf8(line)
                .map_err(|_| Error::parse(path, n + 1, "line is not UTF-8 text"))?;
            let text = text.split('#').next().unwrap_or("").replace(',', " ");
            if text.trim().is_empty() {
                continue;
            }
            let values = crate::dataset::rects::finite_numbers(text.as_bytes(), None)
                .map_err(|m| Error::parse(path, n + 1, m))?;
            if values.len() != 4 {
                return Err(Error::parse(
                    path,
                    n + 1,
                    format!("{} numbers: a pose row has 4", values.len()),
                ));
            }
            if rows.len() == 4 {
                return Err(Error::parse(
                    path,
                    n + 1,
                    "a pose has 4 rows; this is a fifth",
                ));
            }
            rows.push(([values[0], values[1], values[2], values[3]], n + 1));
        }
        if rows.len() != 4 {
            return Err(Error::format(
                path,
                format!("{} rows: a pose is a 4 x 4 matrix", rows.len()),
            ));
        }
        let matrix = [rows[0].0, rows[1].0, rows[2].0, rows[3].0];
        // A wrong last row is that row's fault; anything else the whole matrix's.
        Pose::new(matrix).map_err(|m| {
            if matrix[3] == [0.0, 0.0, 0.0, 1.0] {
                Error::format(path, m)
            } else {
                Error::parse(path, rows[3].1, m)
            }
        })
    }

    /// The pose of a 4 x 4 matrix (rows), where its last row is `0 0 0 1` and its rotation orthonormal
    /// within 1e-3.
    pub fn new(matrix: [[f64; 4]; 4]) -> std::result::Result<Pose, String> {
        if matrix.iter().flatten().any(|v| !v.is_finite()) {
            return Err("a pose's values are finite numbers".into());
        }
        if matrix[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err("the last row of a pose is 0 0 0 1".into());
        }
        let pose = Pose { matrix };
        let r = pose.rotation();
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                if (dot - want).abs() > 1e-3 {
                    return Err("the pose's 3 x 3 rotation is not orthonormal (within 1e-3)".into());
                }
            }
        }
        Ok(pose)
    }

    pub fn rotation(&self) -> [[f64; 3]; 3] {
        let m = &self.matrix;
        [
            [m[0][0], m[0][1], m[0][2]],
            [m[1][0], m[1][1], m[1][2]],
            [m[2][0], m[2][1], m[2][2]],
        ]
    }

    /// A camera-frame point in the robot's frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.matrix;
        [0, 1, 2].map(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3])
    }
}
