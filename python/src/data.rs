//! Datasets and splits: `cfra::dataset` as Python objects. A `Dataset` is read once (annotations only,
//! as `cfra dataset check` reads them, the problems counted); a `Sample` opens its pictures when asked.
//! Truths are the protocol's (Cornell corners rounded where it rounds them), in the file's pixels.

use crate::arrays::{shapes, Order, Shapes};
use crate::grasps::corners_array;
use crate::scoring::Report;
use crate::{core_error, protocol_of};
use cfra::dataset::split::{self, SplitMode, SplitSettings};
use cfra::dataset::{images, Dataset as CoreDataset, FormatChoice, Reading};
use cfra::eval::{EvalSettings, Predictions};
use cfra::protocol::Protocol;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::{PyIndexError, PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;

/// Something the reader could not read; it skipped it and went on.
#[pyclass(frozen, module = "cfra")]
#[derive(Clone)]
pub struct Problem {
    inner: cfra::dataset::Problem,
}

#[pymethods]
impl Problem {
    #[getter]
    fn file(&self) -> String {
        self.inner.file.display().to_string()
    }

    /// 1-based, None where the problem is the whole file.
    #[getter]
    fn line(&self) -> Option<usize> {
        self.inner.line
    }

    #[getter]
    fn message(&self) -> String {
        self.inner.message.clone()
    }

    fn __str__(&self) -> String {
        self.inner.to_string()
    }

    fn __repr__(&self) -> String {
        format!("Problem({:?})", self.inner.to_string())
    }
}

/// An annotated dataset as read (see `cfra.datasets`).
#[pyclass(frozen, module = "cfra")]
pub struct Dataset {
    inner: Arc<CoreDataset>,
    protocol: Protocol,
    /// How it was read (pickling opens it again so: `__reduce__`).
    min_score: Option<f64>,
}

/// One annotated picture of a dataset.
#[pyclass(frozen, module = "cfra")]
pub struct Sample {
    dataset: Arc<CoreDataset>,
    protocol: Protocol,
    at: usize,
}

fn path_text(p: &Option<PathBuf>) -> Option<String> {
    p.as_ref().map(|p| p.display().to_string())
}

impl Sample {
    fn sample(&self) -> &cfra::dataset::Sample {
        &self.dataset.samples[self.at]
    }
}

#[pymethods]
impl Sample {
    #[getter]
    fn id(&self) -> String {
        self.sample().id.clone()
    }

    /// The object shown, where the layout names it (Jacquard's object folder), else None.
    #[getter]
    fn object(&self) -> Option<String> {
        self.sample().object.clone()
    }

    #[getter]
    fn annotation(&self) -> String {
        self.sample().annotation.display().to_string()
    }

    #[getter]
    fn rgb_path(&self) -> Option<String> {
        path_text(&self.sample().rgb)
    }

    #[getter]
    fn depth_path(&self) -> Option<String> {
        path_text(&self.sample().depth)
    }

    /// `(M, 4, 2)` float64: the positive rectangles as the dataset's protocol scores them (Cornell
    /// corners rounded to integers under the reference protocols), in the file's pixels.
    #[getter]
    fn truths<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let rects = self.protocol.truth_rects(&self.dataset, self.sample());
        corners_array(py, &rects)
    }

    /// `(M, 4, 2)`: the positive rectangles exactly as annotated.
    #[getter]
    fn positives<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        corners_array(py, &self.sample().positives)
    }

    /// `(M, 4, 2)`: Cornell's negative rectangles (`cneg.txt`); empty elsewhere.
    #[getter]
    fn negatives<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        corners_array(py, &self.sample().negatives)
    }

    /// The RGB picture, `(H, W, 3)` uint8.
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let s = self.sample();
        let path = s.rgb.as_ref().ok_or_else(|| {
            core_error(cfra::Error::format(
                &s.annotation,
                format!("{} has no RGB image", s.id),
            ))
        })?;
        let img = py.detach(|| images::read_rgb(path)).map_err(core_error)?;
        PyArray1::from_vec(py, img.data).reshape(vec![img.height, img.width, 3])
    }

    /// The depth image, `(H, W)` float32 as the file holds it (Cornell: `pcdXXXXd.tiff`, made from
    /// the point clouds by `cfra dataset depth`).
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let s = self.sample();
        let path = s.depth.as_ref().ok_or_else(|| {
            core_error(cfra::Error::format(
                &s.annotation,
                format!(
                    "{} has no depth image (Cornell: make them with `cfra dataset depth`)",
                    s.id
                ),
            ))
        })?;
        let img = py.detach(|| images::read_depth(path)).map_err(core_error)?;
        PyArray1::from_vec(py, img.data).reshape(vec![img.height, img.width])
    }

    fn __repr__(&self) -> String {
        let s = self.sample();
        format!(
            "Sample(id={:?}, truths={}, rgb={})",
            s.id,
            s.positives.len(),
            if s.rgb.is_some() { "True" } else { "False" }
        )
    }
}

impl Dataset {
    pub fn core(&self) -> &CoreDataset {
        &self.inner
    }

    /// The dataset, shared.
    pub fn core_arc(&self) -> Arc<CoreDataset> {
        self.inner.clone()
    }

    pub fn protocol_value(&self) -> Protocol {
        self.protocol
    }

    fn sample_at(&self, at: usize) -> Sample {
        Sample {
            dataset: self.inner.clone(),
            protocol: self.protocol,
            at,
        }
    }
}

/// Reads the dataset under `path` (`format`: auto or a layout's name, `docs/datasets.md`;
/// `min_score`: GraspNet's rows scored below it left out).
#[pyfunction]
#[pyo3(signature = (path, format = "auto", protocol = "grconvnet", min_score = None))]
pub fn open_dataset(
    py: Python<'_>,
    path: PathBuf,
    format: &str,
    protocol: &str,
    min_score: Option<f64>,
) -> PyResult<Dataset> {
    let format: FormatChoice = format.parse().map_err(PyValueError::new_err)?;
    if min_score.is_some_and(|s| !s.is_finite()) {
        return Err(PyValueError::new_err("min_score must be a finite number"));
    }
    let protocol = protocol_of(protocol)?;
    let reading = Reading { format, min_score };
    let inner = py
        .detach(|| CoreDataset::open(&path, reading))
        .map_err(core_error)?;
    Ok(Dataset {
        inner: Arc::new(inner),
        protocol,
        min_score,
    })
}

#[pymethods]
impl Dataset {
    /// Pickled as how to read it again (its root, detected format, protocol and minimum score): a
    /// DataLoader worker started by spawn opens the dataset anew (from its index where it has one).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let open = py.import("cfra._native")?.getattr("open_dataset")?;
        let args = (
            self.inner.root.clone(),
            self.inner.format.name(),
            self.protocol.name(),
            self.min_score,
        );
        (open, args).into_pyobject(py)
    }

    fn __len__(&self) -> usize {
        self.inner.samples.len()
    }

    /// A sample by position (negative counts from the end) or by id.
    fn __getitem__(&self, key: &Bound<'_, PyAny>) -> PyResult<Sample> {
        if let Ok(id) = key.extract::<String>() {
            return self
                .inner
                .position(&id)
                .map(|at| self.sample_at(at))
                .ok_or_else(|| PyKeyError::new_err(format!("no sample {id:?} in the dataset")));
        }
        let index: isize = key.extract()?;
        let n = self.inner.samples.len() as isize;
        let i = if index < 0 { index + n } else { index };
        if !(0..n).contains(&i) {
            return Err(PyIndexError::new_err(format!(
                "sample index {index} out of range for {n} sample(s)"
            )));
        }
        Ok(self.sample_at(i as usize))
    }

    fn __contains__(&self, id: &str) -> bool {
        self.inner.position(id).is_some()
    }

    /// The sample ids, in the reference's order.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.inner.samples.iter().map(|s| s.id.clone()).collect()
    }

    /// `cornell`, `jacquard` or `clutter`.
    #[getter]
    fn format(&self) -> &'static str {
        self.inner.format.name()
    }

    #[getter]
    fn protocol(&self) -> &'static str {
        self.protocol.name()
    }

    #[getter]
    fn root(&self) -> String {
        self.inner.root.display().to_string()
    }

    /// Rectangles dropped as unreadable.
    #[getter]
    fn skipped(&self) -> usize {
        self.inner.skipped
    }

    /// What could not be read, file and line each.
    #[getter]
    fn problems(&self) -> Vec<Problem> {
        self.inner
            .problems
            .iter()
            .map(|p| Problem { inner: p.clone() })
            .collect()
    }

    /// What the reader noted of the tree: the edition it found, files the authors' loader would
    /// miss, rows left out below a minimum score.
    #[getter]
    fn notes(&self) -> Vec<String> {
        self.inner.notes.clone()
    }

    /// (positive, negative) rectangle counts.
    #[getter]
    fn rect_counts(&self) -> (usize, usize) {
        self.inner.rect_counts()
    }

    /// Scores predictions as `cfra eval --predictions` does: `predictions` maps sample ids to grasps
    /// in the file's pixels ((N, 5) / (N, 6) arrays or `Grasps`); samples without an entry fail.
    #[pyo3(signature = (predictions, protocol = None, iou_threshold = None, angle_threshold = None, top_k = None))]
    fn evaluate(
        &self,
        py: Python<'_>,
        predictions: &Bound<'_, PyDict>,
        protocol: Option<&str>,
        iou_threshold: Option<f64>,
        angle_threshold: Option<f64>,
        top_k: Option<usize>,
    ) -> PyResult<Report> {
        let protocol = protocol.map_or(Ok(self.protocol), protocol_of)?;
        let mut config = EvalSettings::new(protocol);
        config.metric =
            crate::scoring::metric_settings(protocol, iou_threshold, angle_threshold, top_k)?;
        let mut table = Predictions::new();
        for (key, value) in predictions.iter() {
            let id: String = key.extract()?;
            match shapes(&value, &format!("predictions[{id:?}]"), Order::Xy)? {
                Shapes::Grasps(list) => {
                    table.insert(id, list);
                }
                Shapes::Corners(_) => {
                    return Err(PyValueError::new_err(format!(
                        "predictions[{id:?}]: corners given; evaluate takes grasps (N, 5) or \
                         (N, 6), as a predictions CSV holds them"
                    )))
                }
            }
        }
        let dataset = &self.inner;
        let (_, results) = py
            .detach(|| cfra::eval::evaluate(dataset, &table, &config))
            .map_err(core_error)?;
        Ok(Report::new(protocol, &config.metric, results))
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({} {}, {} samples, {} problems)",
            self.inner.format.name(),
            self.inner.root.display(),
            self.inner.samples.len(),
            self.inner.problems.len()
        )
    }
}

/// Train, val and test ids of one fold.
#[pyclass(frozen, module = "cfra")]
pub struct Fold {
    #[pyo3(get)]
    train: Vec<String>,
    #[pyo3(get)]
    val: Vec<String>,
    #[pyo3(get)]
    test: Vec<String>,
}

/// A split, as `cfra split` writes it.
#[pyclass(frozen, module = "cfra")]
pub struct Split {
    inner: split::Split,
}

#[pymethods]
impl Split {
    #[getter]
    fn folds(&self) -> Vec<Fold> {
        self.inner
            .folds
            .iter()
            .map(|f| Fold {
                train: f.train.clone(),
                val: f.val.clone(),
                test: f.test.clone(),
            })
            .collect()
    }

    #[getter]
    fn mode(&self) -> String {
        crate::serde_name(&self.inner.mode)
    }

    /// The fingerprint of the dataset's sample ids it was made for.
    #[getter]
    fn dataset(&self) -> String {
        self.inner.dataset.clone()
    }

    /// Reads a split file (`cfra split -o`).
    #[staticmethod]
    fn read(path: PathBuf) -> PyResult<Split> {
        let inner = split::Split::read(&path).map_err(core_error)?;
        Ok(Split { inner })
    }

    /// Writes the split file (atomically), the file `cfra split -o` writes and `cfra train --split` reads.
    fn write(&self, path: PathBuf) -> PyResult<()> {
        self.inner.write(&path).map_err(core_error)
    }

    /// The split file's JSON text.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&self.inner).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn __repr__(&self) -> String {
        let f = &self.inner.folds;
        format!(
            "Split({}, {} fold(s), fold 0: {} train, {} val, {} test)",
            self.mode(),
            f.len(),
            f[0].train.len(),
            f[0].val.len(),
            f[0].test.len()
        )
    }
}

/// Splits a dataset as `cfra split` does (same folds for the same arguments); `mode="official"` reads
/// the dataset's own lists (`lists`: the folder of Grasp-Anything's `seen.obj` / `unseen.obj`).
#[pyfunction(name = "split")]
#[pyo3(signature = (dataset, mode = "image-wise", folds = 1, seed = 123, test_fraction = 0.1, val_fraction = None, objects = None, lists = None))]
#[allow(clippy::too_many_arguments)]
pub fn make_split(
    dataset: &Dataset,
    mode: &str,
    folds: usize,
    seed: u32,
    test_fraction: f64,
    val_fraction: Option<f64>,
    objects: Option<PathBuf>,
    lists: Option<PathBuf>,
) -> PyResult<Split> {
    let mode: SplitMode = mode.parse().map_err(PyValueError::new_err)?;
    if mode == SplitMode::Official {
        let (inner, _) =
            cfra::dataset::official::official_split(&dataset.inner, lists.as_deref(), val_fraction)
                .map_err(core_error)?;
        return Ok(Split { inner });
    }
    let cfg = SplitSettings {
        mode,
        folds,
        seed,
        test_fraction,
        val_fraction,
    };
    let inner =
        split::split_dataset(&dataset.inner, objects.as_deref(), &cfg).map_err(core_error)?;
    Ok(Split { inner })
}
