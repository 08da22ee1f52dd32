//! The grasps the package hands out: `Grasp` (one, in pixels, with its quality) and `Grasps` (one
//! image's, best first, also as arrays), and rectangles' corners as numpy arrays. Everything that
//! takes or gives grasps (`decode`, `score`, the datasets, the networks) uses these.

use cfra::decode::ScoredGrasp;
use cfra::grasp::{Grasp as CoreGrasp, Rect};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyIndexError;
use pyo3::prelude::*;

/// One grasp in pixels: centre (x = column, y = row), angle in radians (anticlockwise as displayed,
/// in (-pi/2, pi/2]), width = the gripper's opening, height = its jaw size, and the blurred quality
/// it was decoded with (0 for a grasp made by hand).
#[pyclass(frozen, module = "cfra")]
#[derive(Debug, Clone, Copy)]
pub struct Grasp {
    #[pyo3(get)]
    pub x: f64,
    #[pyo3(get)]
    pub y: f64,
    #[pyo3(get)]
    pub angle: f64,
    #[pyo3(get)]
    pub width: f64,
    #[pyo3(get)]
    pub height: f64,
    #[pyo3(get)]
    pub quality: f64,
}

impl Grasp {
    pub fn core(&self) -> CoreGrasp {
        CoreGrasp {
            x: self.x,
            y: self.y,
            angle: self.angle,
            opening: self.width,
            jaw: self.height,
        }
    }

    fn of(s: &ScoredGrasp) -> Grasp {
        Grasp {
            x: s.grasp.x,
            y: s.grasp.y,
            angle: s.grasp.angle,
            width: s.grasp.opening,
            height: s.grasp.jaw,
            quality: s.quality,
        }
    }
}

#[pymethods]
impl Grasp {
    #[new]
    #[pyo3(signature = (x, y, angle, width, height, quality = 0.0))]
    fn new(x: f64, y: f64, angle: f64, width: f64, height: f64, quality: f64) -> Grasp {
        Grasp {
            x,
            y,
            angle,
            width,
            height,
            quality,
        }
    }

    /// The rectangle's four corners, `(4, 2)` as (x, y); corner 0 -> 1 runs along the opening.
    fn corners<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let a = corners_array(py, &[self.core().to_rect()])?;
        a.reshape(vec![4, 2])
    }

    fn __repr__(&self) -> String {
        format!(
            "Grasp(x={:.2}, y={:.2}, angle={:.4}, width={:.2}, height={:.2}, quality={:.4})",
            self.x, self.y, self.angle, self.width, self.height, self.quality
        )
    }
}

/// The grasps of one image, best first: a sequence of `Grasp`, and `array` (N, 6) as x, y, angle,
/// width, height, quality.
#[pyclass(frozen, sequence, module = "cfra")]
#[derive(Debug, Clone, Default)]
pub struct Grasps {
    pub grasps: Vec<ScoredGrasp>,
    /// Each grasp in metres, where `Model.predict` was given a camera (`None` for a grasp without
    /// valid depth).
    pub metres: Option<Vec<Option<cfra::camera::metres::MetricGrasp>>>,
}

#[pymethods]
impl Grasps {
    fn __len__(&self) -> usize {
        self.grasps.len()
    }

    fn __getitem__(&self, index: isize) -> PyResult<Grasp> {
        let n = self.grasps.len() as isize;
        let i = if index < 0 { index + n } else { index };
        if !(0..n).contains(&i) {
            return Err(PyIndexError::new_err(format!(
                "grasp index {index} out of range for {n} grasp(s)"
            )));
        }
        Ok(Grasp::of(&self.grasps[i as usize]))
    }

    /// `(N, 6)` float64: x, y, angle, width, height, quality.
    #[getter]
    fn array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let values: Vec<f64> = self
            .grasps
            .iter()
            .flat_map(|s| {
                let g = s.grasp;
                [g.x, g.y, g.angle, g.opening, g.jaw, s.quality]
            })
            .collect();
        PyArray1::from_vec(py, values).reshape(vec![self.grasps.len(), 6])
    }

    /// Each grasp in metres as `cfra.to_metres` gives them, where `Model.predict` was given a camera;
    /// `None` otherwise.
    #[getter]
    fn metres<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.metres
            .as_ref()
            .map(|m| crate::to_python(py, m))
            .transpose()
    }

    /// `(N, 4, 2)` float64: each grasp's rectangle corners.
    fn corners<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let rects: Vec<Rect> = self.grasps.iter().map(|s| s.grasp.to_rect()).collect();
        corners_array(py, &rects)
    }

    fn __repr__(&self) -> String {
        let shown: Vec<String> = self
            .grasps
            .iter()
            .take(3)
            .map(|s| Grasp::of(s).__repr__())
            .collect();
        let more = if self.grasps.len() > 3 { ", ..." } else { "" };
        format!("Grasps([{}{more}])", shown.join(", "))
    }
}

/// Corners of rectangles as an `(N, 4, 2)` float64 array.
pub fn corners_array<'py>(
    py: Python<'py>,
    rects: &[Rect],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let values: Vec<f64> = rects
        .iter()
        .flat_map(|r| r.corners.iter().flatten().copied())
        .collect();
    numpy::PyArray1::from_vec(py, values).reshape(vec![rects.len(), 4, 2])
}
