//! Training from Python: `TrainingSet`, the examples of some samples as `cfra train` builds them
//! (`cfra::train::examples`), one at a time with the GIL released, for `cfra.torch.GraspDataset`; the
//! weights a network starts from (`initial_weights`, as `cfra train --seed` draws them); and
//! `save_weights`, a checkpoint cfra loads from weights trained in PyTorch.

use crate::data::Dataset;
use crate::grasps::corners_array;
use crate::{core_error, protocol_of};
use candle_core::Tensor;
use cfra::dataset::Dataset as CoreDataset;
use cfra::model::NetworkSettings;
use cfra::train::examples::TrainingExamples;
use cfra::train::TrainSettings;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// The examples of the samples `ids` of a dataset, as `cfra train` builds them for the network the
/// settings describe.
#[pyclass(frozen, module = "cfra._native")]
pub struct TrainingSet {
    inner: TrainingExamples<Arc<CoreDataset>>,
    /// What it was made from, for pickling (`__reduce__`: DataLoader workers started by spawn).
    dataset: Py<Dataset>,
    ids: Vec<String>,
    settings: TrainSettings,
    protocol: String,
}

/// Weights by name as float32 numpy arrays.
pub fn weights_dict<'py>(
    py: Python<'py>,
    weights: &HashMap<String, Tensor>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, t) in weights {
        let values = t
            .to_dtype(candle_core::DType::F32)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        d.set_item(
            name,
            PyArray1::from_vec(py, values).reshape(t.dims().to_vec())?,
        )?;
    }
    Ok(d)
}

/// Network settings from their JSON text (a sidecar's network part).
fn network_of(json: &str) -> PyResult<NetworkSettings> {
    let network: NetworkSettings =
        serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("network: {e}")))?;
    cfra::loader::checkpoint::check_network(&network)
        .map_err(|m| PyValueError::new_err(format!("network: {m}")))?;
    Ok(network)
}

#[pymethods]
impl TrainingSet {
    #[new]
    #[pyo3(signature = (dataset, ids, arch = "cfra", preset = "paper", input = "rgb", input_size = None, augment = true, seed = 0, protocol = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        dataset: Py<Dataset>,
        ids: Vec<String>,
        arch: &str,
        preset: &str,
        input: &str,
        input_size: Option<usize>,
        augment: bool,
        seed: u64,
        protocol: Option<&str>,
    ) -> PyResult<Self> {
        let core = dataset.get().core_arc();
        let protocol_name = match protocol {
            Some(p) => p.to_string(),
            None => dataset.get().protocol_value().name().to_string(),
        };
        let settings = TrainSettings {
            arch: arch.parse().map_err(PyValueError::new_err)?,
            preset: preset.to_string(),
            input_size,
            input: input.parse().map_err(PyValueError::new_err)?,
            augment,
            seed,
            ..TrainSettings::default()
        };
        let protocol = protocol_of(&protocol_name)?;
        let inner = py
            .detach(|| TrainingExamples::new(core, &ids, &settings, protocol))
            .map_err(core_error)?;
        Ok(TrainingSet {
            inner,
            dataset,
            ids,
            settings,
            protocol: protocol_name,
        })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Example `index` in `pass` of `epoch` (0-based): (x (C, S, S) float32, target (4, S, S)
    /// float32: q, cos, sin, width, truths (N, 4, 2) float64 corners (x, y) in the view, id).
    #[pyo3(signature = (index, epoch = 0, pass_ = 0))]
    fn example<'py>(
        &self,
        py: Python<'py>,
        index: usize,
        epoch: usize,
        pass_: usize,
    ) -> PyResult<Bound<'py, PyTuple>> {
        if index >= self.inner.len() {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "example {index}: the set has {}",
                self.inner.len()
            )));
        }
        let e = py
            .detach(|| self.inner.example(index, epoch, pass_))
            .map_err(core_error)?;
        let (c, s) = (self.settings.input.channels(), e.view.size);
        let x = PyArray1::from_vec(py, e.input).reshape(vec![c, s, s])?;
        let target = PyArray1::from_vec(py, e.target).reshape(vec![4, s, s])?;
        let truths = corners_array(py, &e.truths)?;
        (x, target, truths, e.id).into_pyobject(py)
    }

    /// The order `pass` of `epoch` visits the samples in, as `cfra train` shuffles them.
    #[pyo3(signature = (epoch, pass_ = 0))]
    fn order(&self, epoch: usize, pass_: usize) -> Vec<usize> {
        self.inner.order(epoch, pass_)
    }

    /// The network the examples are for (the sidecar's network part) as a dict.
    #[getter]
    fn network<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::to_python(py, self.inner.network())
    }

    /// The opening (view pixels) a width target of 1 stands for.
    #[getter]
    fn target_width(&self) -> f64 {
        self.inner.view_settings().target_width
    }

    #[getter]
    fn ids(&self) -> Vec<String> {
        self.ids.clone()
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let s = &self.settings;
        let args = (
            self.dataset.clone_ref(py),
            self.ids.clone(),
            s.arch.name(),
            s.preset.clone(),
            s.input.name(),
            s.input_size,
            s.augment,
            s.seed,
            self.protocol.clone(),
        );
        (py.get_type::<TrainingSet>(), args).into_pyobject(py)
    }
}

/// The weights of the network `network` (JSON) describes, initialised from `seed` as `cfra train
/// --seed` initialises them, by name.
#[pyfunction]
pub fn initial_weights<'py>(
    py: Python<'py>,
    network: &str,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let network = network_of(network)?;
    let (_, varmap) = network
        .build(seed, &candle_core::Device::Cpu)
        .map_err(|e| core_error(e.into()))?;
    weights_dict(py, &cfra::loader::checkpoint::weights(&varmap))
}

/// Writes weights (name -> float array, exactly the network's variables) as the checkpoint `path`
/// (`DIR/STEM.safetensors`, with `STEM.json` beside it), which cfra loads; an existing file is kept
/// unless `overwrite`.
#[pyfunction]
#[pyo3(signature = (path, weights, network, protocol = "grconvnet", overwrite = false))]
pub fn save_weights(
    py: Python<'_>,
    path: PathBuf,
    weights: HashMap<String, PyReadonlyArrayDyn<'_, f32>>,
    network: &str,
    protocol: &str,
    overwrite: bool,
) -> PyResult<()> {
    let network = network_of(network)?;
    let protocol = protocol_of(protocol)?;
    cfra::output::check_file_free(&path, overwrite).map_err(core_error)?;
    let mut tensors = HashMap::new();
    for (name, array) in &weights {
        let values: Vec<f32> = array.as_array().iter().copied().collect();
        let t = Tensor::from_vec(values, array.shape(), &candle_core::Device::Cpu)
            .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        tensors.insert(name.clone(), t);
    }
    py.detach(|| cfra::loader::checkpoint::save_weights(&path, &network, protocol, tensors))
        .map_err(core_error)
}
