//! Grasps, decoding and the metric: `decode`, `score` and `Evaluator`, each a thin layer over
//! `cfra::decode` and `cfra::metric`, so an image is decided exactly as `cfra eval` decides it.
//!
//! The work runs with the GIL released, images in parallel (rayon); the maps are read from numpy's
//! buffers where they are contiguous.

use crate::arrays::{batch_of_rects, FloatArray, Order};
use crate::grasps::Grasps;
use crate::{core_error, protocol_of};
use cfra::decode::{DecodeSettings, Maps, ScoredGrasp};
use cfra::grasp::Rect;
use cfra::metric::{self, ImageResult, MetricSettings, Summary};
use cfra::protocol::Protocol;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;

/// The four maps of a batch, read from numpy: (H, W) is one image, (B, H, W) and (B, 1, H, W) a
/// batch of B.
struct MapBatch<'py> {
    arrays: [FloatArray<'py>; 4],
    /// None for one (H, W) image.
    batch: Option<usize>,
    height: usize,
    width: usize,
}

impl<'py> MapBatch<'py> {
    fn read(
        q: &Bound<'py, PyAny>,
        cos: &Bound<'py, PyAny>,
        sin: &Bound<'py, PyAny>,
        width: &Bound<'py, PyAny>,
    ) -> PyResult<MapBatch<'py>> {
        let arrays = [
            FloatArray::extract(q, "q")?,
            FloatArray::extract(cos, "cos")?,
            FloatArray::extract(sin, "sin")?,
            FloatArray::extract(width, "width")?,
        ];
        let shape = arrays[0].shape();
        for (name, a) in ["cos", "sin", "width"].iter().zip(&arrays[1..]) {
            if a.shape() != shape {
                return Err(PyValueError::new_err(format!(
                    "map {name} has shape {:?} but q has {shape:?}",
                    a.shape()
                )));
            }
        }
        let (batch, height, width) = match shape.as_slice() {
            [h, w] => (None, *h, *w),
            [b, h, w] | [b, 1, h, w] => (Some(*b), *h, *w),
            other => {
                return Err(PyValueError::new_err(format!(
                    "maps of shape {other:?}: expected (H, W), (B, H, W) or (B, 1, H, W)"
                )))
            }
        };
        if height == 0 || width == 0 {
            return Err(PyValueError::new_err(format!(
                "maps of shape {shape:?}: empty"
            )));
        }
        Ok(MapBatch {
            arrays,
            batch,
            height,
            width,
        })
    }

    fn images(&self) -> usize {
        self.batch.unwrap_or(1)
    }

    /// Decodes every image, in parallel and without the GIL.
    fn decode(
        &self,
        py: Python<'_>,
        settings: &DecodeSettings,
        top_k: usize,
    ) -> PyResult<Vec<Vec<ScoredGrasp>>> {
        let batched = self.batch.is_some();
        let planes: Vec<_> = self.arrays.iter().map(|a| a.planes(batched)).collect();
        let (h, w) = (self.height, self.width);
        let n = self.images();
        py.detach(|| {
            (0..n)
                .into_par_iter()
                .map(|i| {
                    let maps = Maps::new(
                        h,
                        w,
                        planes[0].widen(i),
                        planes[1].widen(i),
                        planes[2].widen(i),
                        planes[3].widen(i),
                    )?;
                    Ok(cfra::decode::decode(&maps, settings, top_k))
                })
                .collect::<cfra::Result<Vec<_>>>()
        })
        .map_err(core_error)
    }
}

fn check_top_k(top_k: usize) -> PyResult<()> {
    cfra::limits::check_count(top_k, cfra::limits::MAX_TOP_K, "top_k").map_err(core_error)
}

/// Decodes maps into grasps, best first, as `protocol` decodes them (see the stub for the shapes).
#[pyfunction]
#[pyo3(signature = (q, cos, sin, width, top_k = 1, protocol = "grconvnet"))]
pub fn decode<'py>(
    py: Python<'py>,
    q: &Bound<'py, PyAny>,
    cos: &Bound<'py, PyAny>,
    sin: &Bound<'py, PyAny>,
    width: &Bound<'py, PyAny>,
    top_k: usize,
    protocol: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let protocol = protocol_of(protocol)?;
    check_top_k(top_k)?;
    let maps = MapBatch::read(q, cos, sin, width)?;
    let decoded = maps.decode(py, &protocol.decode(), top_k)?;
    let mut all: Vec<Grasps> = decoded
        .into_iter()
        .map(|grasps| Grasps {
            grasps,
            metres: None,
        })
        .collect();
    match maps.batch {
        None => Ok(Bound::new(py, all.pop().expect("one image"))?.into_any()),
        Some(_) => Ok(PyList::new(py, all)?.into_any()),
    }
}

/// The metric's settings: the protocol's, with the thresholds given (angle in degrees).
pub(crate) fn metric_settings(
    protocol: Protocol,
    iou_threshold: Option<f64>,
    angle_threshold: Option<f64>,
    top_k: Option<usize>,
) -> PyResult<MetricSettings> {
    if let Some(t) = iou_threshold.filter(|t| !(0.0..1.0).contains(t)) {
        return Err(PyValueError::new_err(format!(
            "iou_threshold {t}: must be in [0, 1)"
        )));
    }
    if let Some(deg) = angle_threshold.filter(|d| !(0.0..=90.0).contains(d)) {
        return Err(PyValueError::new_err(format!(
            "angle_threshold {deg}: must be in [0, 90] degrees"
        )));
    }
    let mut m = protocol
        .metric()
        .with_thresholds(iou_threshold, angle_threshold);
    if let Some(k) = top_k {
        check_top_k(k)?;
        m.top_k = k;
    }
    Ok(m)
}

/// Scores images in parallel without the GIL: one (predictions, truths) pair an image.
fn score_all(
    py: Python<'_>,
    ids: Vec<String>,
    predictions: Batch,
    truths: Batch,
    params: &MetricSettings,
) -> Vec<ImageResult> {
    py.detach(|| {
        ids.par_iter()
            .zip(&predictions)
            .zip(&truths)
            .map(|((id, p), t)| metric::score_image(id, p, t, params))
            .collect()
    })
}

/// Ids for `n` images: the ones given (checked for length), or "0", "1", ... after `start`.
fn ids_for(ids: Option<Vec<String>>, n: usize, start: usize) -> PyResult<Vec<String>> {
    match ids {
        Some(ids) if ids.len() != n => Err(PyValueError::new_err(format!(
            "ids: {} given for {n} image(s)",
            ids.len()
        ))),
        Some(ids) => Ok(ids),
        None => Ok((start..start + n).map(|i| i.to_string()).collect()),
    }
}

/// Each image's rectangles, one list an image.
type Batch = Vec<Vec<Rect>>;

/// The predictions with the truths read from Python, checked to be one of each an image.
fn paired(predictions: Batch, truths: &Bound<'_, PyAny>, order: Order) -> PyResult<(Batch, Batch)> {
    let truths = batch_of_rects(truths, "truths", order)?;
    if truths.len() != predictions.len() {
        return Err(PyValueError::new_err(format!(
            "{} image(s) of predictions but {} of truths",
            predictions.len(),
            truths.len()
        )));
    }
    Ok((predictions, truths))
}

/// An accuracy with its IoU sweep and the per-image decisions.
#[pyclass(frozen, module = "cfra")]
pub struct Report {
    protocol: Protocol,
    params: MetricSettings,
    summary: Summary,
    results: Vec<ImageResult>,
}

impl Report {
    pub fn new(protocol: Protocol, params: &MetricSettings, results: Vec<ImageResult>) -> Report {
        Report {
            protocol,
            params: params.clone(),
            summary: metric::summarize(&results),
            results,
        }
    }
}

#[pymethods]
impl Report {
    #[getter]
    fn protocol(&self) -> &'static str {
        self.protocol.name()
    }

    #[getter]
    fn images(&self) -> usize {
        self.summary.images
    }

    #[getter]
    fn correct(&self) -> usize {
        self.summary.correct
    }

    #[getter]
    fn accuracy(&self) -> f64 {
        self.summary.accuracy
    }

    #[getter]
    fn iou_threshold(&self) -> f64 {
        self.params.iou_threshold
    }

    /// Degrees.
    #[getter]
    fn angle_threshold(&self) -> f64 {
        self.params.angle_threshold_deg()
    }

    #[getter]
    fn top_k(&self) -> usize {
        self.params.top_k
    }

    #[getter]
    fn iou_mode(&self) -> String {
        crate::serde_name(&self.params.iou_mode)
    }

    /// (IoU threshold, accuracy) at 0.25, 0.30, 0.35 and 0.40 (angle test as the protocol's).
    #[getter]
    fn sweep(&self) -> Vec<(f64, f64)> {
        self.summary
            .sweep
            .iter()
            .map(|p| (p.iou_threshold, p.accuracy))
            .collect()
    }

    /// The image ids, in the order scored.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.results.iter().map(|r| r.image.clone()).collect()
    }

    /// Each image's decision, as a bool array.
    #[getter]
    fn success<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_vec(py, self.results.iter().map(|r| r.success).collect())
    }

    /// Each image's best angle-gated IoU over its first `top_k` predictions.
    #[getter]
    fn best_iou<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.results.iter().map(|r| r.best_iou).collect())
    }

    /// Everything as plain Python values (what `cfra eval --json` names them, plus `per_image`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("protocol", self.protocol())?;
        d.set_item("images", self.images())?;
        d.set_item("correct", self.correct())?;
        d.set_item("accuracy", self.accuracy())?;
        d.set_item("iou_threshold", self.iou_threshold())?;
        d.set_item("angle_threshold_deg", self.angle_threshold())?;
        d.set_item("top_k", self.top_k())?;
        d.set_item("iou_mode", self.iou_mode())?;
        d.set_item("sweep", self.sweep())?;
        let per_image: Vec<(String, bool, f64)> = self
            .results
            .iter()
            .map(|r| (r.image.clone(), r.success, r.best_iou))
            .collect();
        d.set_item("per_image", per_image)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Report(protocol={:?}, accuracy={:.4}, correct={}, images={})",
            self.protocol(),
            self.summary.accuracy,
            self.summary.correct,
            self.summary.images
        )
    }
}

/// Scores one batch of images: predictions and truths, one entry an image.
/// Corner arrays are (x, y) = (column, row) unless `order="rc"` says (row, col); GR-ConvNet's
/// `GraspRectangles` are taken as they are.
#[pyfunction]
#[pyo3(signature = (predictions, truths, protocol = "grconvnet", iou_threshold = None, angle_threshold = None, top_k = None, ids = None, order = "xy"))]
#[allow(clippy::too_many_arguments)]
pub fn score(
    py: Python<'_>,
    predictions: &Bound<'_, PyAny>,
    truths: &Bound<'_, PyAny>,
    protocol: &str,
    iou_threshold: Option<f64>,
    angle_threshold: Option<f64>,
    top_k: Option<usize>,
    ids: Option<Vec<String>>,
    order: &str,
) -> PyResult<Report> {
    let protocol = protocol_of(protocol)?;
    let order = Order::of(order)?;
    let params = metric_settings(protocol, iou_threshold, angle_threshold, top_k)?;
    let predictions = batch_of_rects(predictions, "predictions", order)?;
    let (predictions, truths) = paired(predictions, truths, order)?;
    let ids = ids_for(ids, predictions.len(), 0)?;
    let results = score_all(py, ids, predictions, truths, &params);
    Ok(Report::new(protocol, &params, results))
}

/// Scores batch after batch (`update`, or `update_maps` straight from the network's maps) and reports
/// on all of them (`compute`), as torchmetrics' metrics do.
#[pyclass(module = "cfra")]
pub struct Evaluator {
    protocol: Protocol,
    params: MetricSettings,
    results: Vec<ImageResult>,
}

#[pymethods]
impl Evaluator {
    #[new]
    #[pyo3(signature = (protocol = "grconvnet", iou_threshold = None, angle_threshold = None, top_k = None))]
    fn new(
        protocol: &str,
        iou_threshold: Option<f64>,
        angle_threshold: Option<f64>,
        top_k: Option<usize>,
    ) -> PyResult<Evaluator> {
        let protocol = protocol_of(protocol)?;
        Ok(Evaluator {
            protocol,
            params: metric_settings(protocol, iou_threshold, angle_threshold, top_k)?,
            results: Vec::new(),
        })
    }

    /// Adds a batch of predictions (one entry an image, best first) and their truths; corner arrays
    /// in `order` ("xy", or "rc" for (row, col)).
    #[pyo3(signature = (predictions, truths, ids = None, order = "xy"))]
    fn update(
        &mut self,
        py: Python<'_>,
        predictions: &Bound<'_, PyAny>,
        truths: &Bound<'_, PyAny>,
        ids: Option<Vec<String>>,
        order: &str,
    ) -> PyResult<()> {
        let order = Order::of(order)?;
        let predictions = batch_of_rects(predictions, "predictions", order)?;
        let (predictions, truths) = paired(predictions, truths, order)?;
        let ids = ids_for(ids, predictions.len(), self.results.len())?;
        let results = score_all(py, ids, predictions, truths, &self.params);
        self.results.extend(results);
        Ok(())
    }

    /// Decodes a batch of maps under the evaluator's protocol (its first `top_k` grasps an image) and
    /// adds them with their truths (corner arrays in `order`); returns the decoded grasps, one
    /// `Grasps` an image.
    #[pyo3(signature = (q, cos, sin, width, truths, ids = None, order = "xy"))]
    #[allow(clippy::too_many_arguments)]
    fn update_maps(
        &mut self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        cos: &Bound<'_, PyAny>,
        sin: &Bound<'_, PyAny>,
        width: &Bound<'_, PyAny>,
        truths: &Bound<'_, PyAny>,
        ids: Option<Vec<String>>,
        order: &str,
    ) -> PyResult<Vec<Grasps>> {
        let order = Order::of(order)?;
        let maps = MapBatch::read(q, cos, sin, width)?;
        let decoded = maps.decode(py, &self.protocol.decode(), self.params.top_k)?;
        let predictions: Vec<Vec<Rect>> = decoded
            .iter()
            .map(|g| g.iter().map(|s| s.grasp.to_rect()).collect())
            .collect();
        let (predictions, truths) = paired(predictions, truths, order)?;
        let ids = ids_for(ids, predictions.len(), self.results.len())?;
        let results = score_all(py, ids, predictions, truths, &self.params);
        self.results.extend(results);
        Ok(decoded
            .into_iter()
            .map(|grasps| Grasps {
                grasps,
                metres: None,
            })
            .collect())
    }

    /// The report on every image added since the last `reset`.
    fn compute(&self) -> Report {
        Report::new(self.protocol, &self.params, self.results.clone())
    }

    fn reset(&mut self) {
        self.results.clear();
    }

    fn __len__(&self) -> usize {
        self.results.len()
    }

    #[getter]
    fn protocol(&self) -> &'static str {
        self.protocol.name()
    }

    /// Its state for pickle (a DataLoader worker, a checkpoint of a training loop): the protocol, the
    /// thresholds (IoU, angle in radians), top-k and every image's decision and best IoU.
    #[allow(clippy::type_complexity)]
    fn __getstate__(&self) -> (String, f64, f64, usize, Vec<(String, bool, f64)>) {
        let results = self
            .results
            .iter()
            .map(|r| (r.image.clone(), r.success, r.best_iou))
            .collect();
        (
            self.protocol.name().to_string(),
            self.params.iou_threshold,
            self.params.angle_threshold,
            self.params.top_k,
            results,
        )
    }

    #[allow(clippy::type_complexity)]
    fn __setstate__(
        &mut self,
        state: (String, f64, f64, usize, Vec<(String, bool, f64)>),
    ) -> PyResult<()> {
        let (protocol, iou, angle, top_k, results) = state;
        self.protocol = protocol_of(&protocol)?;
        let mut params = self.protocol.metric();
        params.iou_threshold = iou;
        params.angle_threshold = angle;
        params.top_k = top_k;
        self.params = params;
        self.results = results
            .into_iter()
            .map(|(image, success, best_iou)| ImageResult {
                image,
                success,
                best_iou,
            })
            .collect();
        Ok(())
    }
}
