//! Grasps in metres for Python (`cfra::camera`): `to_metres`, and the camera, pose and depth arguments
//! it and `Model.predict` take. A camera is a camera file's path (cfra's JSON, a ROS calibration YAML,
//! an echoed CameraInfo) or a dict of the JSON's keys; a pose a pose file's path or a 4 x 4 array; a
//! depth picture a file's path (its unit as `cfra predict` takes it) or an (H, W) array: a float
//! array is metres (as `Sample.depth()` gives them; `depth_unit` scales it), an integer array raw
//! values of `depth_unit`, else the camera's unit, else millimetres.

use crate::arrays::{shapes, FloatArray};
use crate::core_error;
use cfra::camera::metres::{self, MetricGrasp};
use cfra::camera::{Camera, Pose};
use cfra::dataset::images::Gray;
use cfra::grasp::Grasp;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};

/// A camera argument: a path, or a dict of cfra's JSON keys.
pub fn camera_of(obj: &Bound<'_, PyAny>) -> PyResult<Camera> {
    if let Ok(path) = obj.extract::<PathBuf>() {
        return Camera::read(&path).map_err(core_error);
    }
    if obj.is_instance_of::<pyo3::types::PyDict>() {
        let text: String = obj
            .py()
            .import("json")?
            .call_method1("dumps", (obj,))?
            .extract()?;
        return Camera::parse(Path::new("camera"), &text).map_err(core_error);
    }
    Err(PyTypeError::new_err(
        "camera: a camera file's path, or a dict with width, height, fx, fy, cx and cy",
    ))
}

/// A pose argument: a path, or a 4 x 4 array (rows).
pub fn pose_of(obj: &Bound<'_, PyAny>) -> PyResult<Pose> {
    if let Ok(path) = obj.extract::<PathBuf>() {
        return Pose::read(&path).map_err(core_error);
    }
    let a = FloatArray::extract(obj, "pose")?;
    if a.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "pose: shape {:?}: expected (4, 4)",
            a.shape()
        )));
    }
    let v = a.to_f64();
    let row = |i: usize| [v[4 * i], v[4 * i + 1], v[4 * i + 2], v[4 * i + 3]];
    Pose::new([row(0), row(1), row(2), row(3)])
        .map_err(|m| PyValueError::new_err(format!("pose: {m}")))
}

/// A depth argument in metres, checked against the camera's picture size.
pub fn depth_of(obj: &Bound<'_, PyAny>, camera: &Camera, unit: Option<f64>) -> PyResult<Gray> {
    if let Ok(path) = obj.extract::<PathBuf>() {
        return metres::read_depth(&path, camera, unit).map_err(core_error);
    }
    let obj = &crate::arrays::host_array(obj, "depth")?;
    let integer = obj
        .getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract::<String>())
        .is_ok_and(|k| k == "u" || k == "i");
    let a = FloatArray::extract(obj, "depth")?;
    let shape = a.shape();
    if shape != [camera.height, camera.width] {
        return Err(PyValueError::new_err(format!(
            "depth: shape {shape:?}, but the camera is for {} x {} pictures (H, W = {}, {})",
            camera.width, camera.height, camera.height, camera.width
        )));
    }
    let unit = match integer {
        true => unit.or(camera.depth_unit).unwrap_or(0.001),
        false => unit.unwrap_or(1.0),
    } as f32;
    Ok(Gray {
        width: camera.width,
        height: camera.height,
        data: a.to_f32().into_iter().map(|v| v * unit).collect(),
    })
}

/// Checks `depth_window` and `depth_unit` as `cfra predict` checks its flags.
pub fn check_depth_settings(window: usize, unit: Option<f64>) -> PyResult<()> {
    metres::check_window(window).map_err(|m| PyValueError::new_err(format!("depth_window {m}")))?;
    unit.map(metres::check_depth_unit)
        .transpose()
        .map_err(|m| PyValueError::new_err(format!("depth_unit {m}")))?;
    Ok(())
}

/// Grasps in metres (docs/deploy.md): `grasps` (a `Grasps`, a list of `Grasp`, an (N, 5 or 6) array
/// or (N, 4, 2) corners in `order`, "xy" or "rc"; taken best first, as `score` ranks them) with the picture's `depth` and
/// `camera`, and with `pose` also in the robot's frame. A list of dicts (centre, rotation, opening,
/// jaw, jaws, corners, depth_samples, robot), `None` for a grasp with no valid depth in the window.
#[pyfunction]
#[pyo3(signature = (grasps, depth, camera, pose = None, depth_window = 5, depth_unit = None, order = "xy"))]
#[allow(clippy::too_many_arguments)]
pub fn to_metres<'py>(
    py: Python<'py>,
    grasps: &Bound<'py, PyAny>,
    depth: &Bound<'py, PyAny>,
    camera: &Bound<'py, PyAny>,
    pose: Option<&Bound<'py, PyAny>>,
    depth_window: usize,
    depth_unit: Option<f64>,
    order: &str,
) -> PyResult<Bound<'py, PyAny>> {
    check_depth_settings(depth_window, depth_unit)?;
    let order = crate::arrays::Order::of(order)?;
    let camera = camera_of(camera)?;
    let pose = pose.map(pose_of).transpose()?;
    let depth = depth_of(depth, &camera, depth_unit)?;
    let grasps: Vec<Grasp> = match shapes(grasps, "grasps", order)? {
        crate::arrays::Shapes::Grasps(list) => list.into_iter().map(|p| p.grasp).collect(),
        crate::arrays::Shapes::Corners(rects) => rects.iter().map(|r| r.to_grasp()).collect(),
    };
    let located: Vec<Option<MetricGrasp>> = py.detach(|| {
        grasps
            .iter()
            .map(|g| metres::to_metres(g, &depth, &camera, depth_window, pose.as_ref()))
            .collect()
    });
    crate::to_python(py, &located)
}
