//! The networks: `load_model` (a cfra run or checkpoint, or published GR-ConvNet / GG-CNN weights read
//! without running their pickles) and `Model`, which runs on the CPU kernels with the GIL released.
//! `predict` views a lone picture as `cfra predict` does; `maps` runs a batch the caller has already
//! prepared; `evaluate` scores a dataset as `cfra eval --model` does.

use crate::arrays::FloatArray;
use crate::data::Dataset;
use crate::grasps::Grasps;
use crate::scoring::Report;
use crate::{core_error, protocol_of};
use candle_core::{Device, Tensor};
use cfra::dataset::images::{Gray, Rgb};
use cfra::eval::EvalSettings;
use cfra::loader::{self, Request};
use cfra::model::GraspNet;
use cfra::pipeline::{FramingChoice, Picture};
use cfra::predictor::Predictor;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A loaded network on the CPU.
#[pyclass(frozen, module = "cfra")]
pub struct Model {
    net: Box<dyn GraspNet>,
    info: cfra::loader::ModelInfo,
    /// Its settings and weights by name: what `to_torch` builds the PyTorch twin from.
    network: cfra::model::NetworkSettings,
    weights: std::collections::HashMap<String, Tensor>,
    /// The path it was loaded from (the ONNX file's metadata names it).
    source: PathBuf,
}

/// Loads a network: a cfra run folder (its best checkpoint) or checkpoint, or published weights
/// (`arch`, `input` and `input_size` as `cfra eval --model` takes them).
#[pyfunction]
#[pyo3(signature = (path, arch = None, input = None, input_size = None))]
pub fn load_model(
    py: Python<'_>,
    path: PathBuf,
    arch: Option<&str>,
    input: Option<&str>,
    input_size: Option<usize>,
) -> PyResult<Model> {
    let request = Request {
        arch: arch
            .map(str::parse)
            .transpose()
            .map_err(PyValueError::new_err)?,
        input: input
            .map(str::parse)
            .transpose()
            .map_err(PyValueError::new_err)?,
        input_size,
    };
    let loaded = py
        .detach(|| loader::load(&path, &request, &Device::Cpu))
        .map_err(core_error)?;
    Ok(Model {
        net: loaded.net,
        info: loaded.info,
        network: loaded.network,
        weights: loaded.weights,
        source: path,
    })
}

/// The tensors of a PyTorch file (`torch.save` output, zip or legacy; a state dict or a whole pickled
/// module) by name, read as `cfra import` reads them: by a restricted pickle reader that runs nothing,
/// `nn.DataParallel`'s `module.` prefix dropped. Floating tensors come back as float32 (float64 where
/// the file holds float64), integer ones as int64, booleans as bool: what `load_state_dict` takes.
#[pyfunction]
pub fn read_torch<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    use cfra::torch_file::pickle::DType;
    let file = py
        .detach(|| cfra::torch_file::read(&path))
        .map_err(core_error)?;
    let tensors = cfra::loader::published::map_names(file.tensors);
    let d = PyDict::new(py);
    for (name, t) in tensors {
        let array = match t.dtype {
            DType::F64 => PyArray1::from_vec(py, t.values)
                .reshape(t.shape)?
                .into_any(),
            DType::F32 | DType::F16 | DType::BF16 => {
                let v: Vec<f32> = t.values.iter().map(|&x| x as f32).collect();
                PyArray1::from_vec(py, v).reshape(t.shape)?.into_any()
            }
            DType::Bool => {
                let v: Vec<bool> = t.values.iter().map(|&x| x != 0.0).collect();
                PyArray1::from_vec(py, v).reshape(t.shape)?.into_any()
            }
            _ => {
                let v: Vec<i64> = t.values.iter().map(|&x| x as i64).collect();
                PyArray1::from_vec(py, v).reshape(t.shape)?.into_any()
            }
        };
        d.set_item(name, array)?;
    }
    Ok(d)
}

/// The picture's channels from numpy: RGB `(H, W, 3)` uint8 (or floats in [0, 1]), depth `(H, W)`.
fn picture(rgb: Option<&Bound<'_, PyAny>>, depth: Option<&Bound<'_, PyAny>>) -> PyResult<Picture> {
    let rgb = rgb.map(rgb_image).transpose()?;
    let depth = depth
        .map(|a| {
            let f = FloatArray::extract(a, "depth")?;
            let shape = f.shape();
            let [height, width] = shape[..] else {
                return Err(PyValueError::new_err(format!(
                    "depth: shape {shape:?}: expected (H, W)"
                )));
            };
            Ok(Gray {
                width,
                height,
                data: f.to_f32(),
            })
        })
        .transpose()?;
    Ok(Picture { rgb, depth })
}

fn rgb_image(a: &Bound<'_, PyAny>) -> PyResult<Rgb> {
    let a = &crate::arrays::host_array(a, "rgb")?;
    let (shape, data) = if let Ok(a) = a.extract::<PyReadonlyArrayDyn<'_, u8>>() {
        // Through a fixed-dimension view (an IxDyn iterator is slow); not 3-D: refused below.
        let data = match a.as_array().into_dimensionality::<numpy::ndarray::Ix3>() {
            Ok(v) => v.iter().copied().collect(),
            Err(_) => Vec::new(),
        };
        (a.shape().to_vec(), data)
    } else {
        let f = FloatArray::extract(a, "rgb")?;
        let bytes = f
            .to_f64()
            .iter()
            .map(|&x| (x.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        (f.shape(), bytes)
    };
    match shape[..] {
        [height, width, 3] => Ok(Rgb {
            width,
            height,
            data,
        }),
        _ => Err(PyValueError::new_err(format!(
            "rgb: shape {shape:?}: expected (H, W, 3)"
        ))),
    }
}

/// The maps of one image as `(H, W)` float32 arrays in a dict (q, cos, sin, width).
fn maps_dict<'py>(py: Python<'py>, maps: &cfra::decode::Maps) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, plane) in [
        ("q", &maps.q),
        ("cos", &maps.cos),
        ("sin", &maps.sin),
        ("width", &maps.opening),
    ] {
        let values: Vec<f32> = plane.iter().map(|&v| v as f32).collect();
        d.set_item(
            name,
            PyArray1::from_vec(py, values).reshape(vec![maps.height, maps.width])?,
        )?;
    }
    Ok(d)
}

#[pymethods]
impl Model {
    /// Writes the network as an ONNX file (opset 17), as `cfra export` does (docs/deploy.md): input `x`
    /// (batch, C, S, S) in the pipeline's channel order, outputs q, cos, sin and width; an existing
    /// file is kept unless `overwrite`.
    #[pyo3(signature = (path, overwrite = false))]
    fn export_onnx(&self, py: Python<'_>, path: PathBuf, overwrite: bool) -> PyResult<()> {
        cfra::output::check_file_free(&path, overwrite).map_err(core_error)?;
        let net = self.net.as_ref();
        py.detach(|| {
            let bytes = cfra::loader::onnx_bytes(net, &self.info, &self.source)?;
            cfra::files::write_atomic(&path, &bytes)
        })
        .map_err(core_error)
    }

    /// What reports say of the network: arch, input, and for checkpoints variant, preset, epoch.
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::to_python(py, &self.info)
    }

    /// The network's settings (a checkpoint sidecar's network part: arch, config, variant, input,
    /// channel_size, dropout) as a dict; what `cfra.torch.build` and `cfra.torch.save` take.
    #[getter]
    fn network<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::to_python(py, &self.network)
    }

    /// Its weights by name, as float32 arrays (a copy).
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::training::weights_dict(py, &self.weights)
    }

    /// The network as its PyTorch twin (`cfra.torch.models`) with these weights, in inference mode,
    /// taking the same input as `maps` (cfra's channel order); needs torch.
    fn to_torch<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let models = py.import("cfra.torch.models")?;
        let module = models.call_method1("build", (self.network(py)?, self.weights(py)?))?;
        module.call_method0("eval")
    }

    /// The channels it reads: rgb, depth or rgbd.
    #[getter]
    fn input(&self) -> &'static str {
        self.net.input().name()
    }

    #[getter]
    fn input_size(&self) -> usize {
        self.net.input_size()
    }

    /// Grasps of a lone picture in its own pixels, best first, and the raw maps of its view, as `cfra
    /// predict` gives them (the picture viewed label-free: a centred window, or the whole image
    /// resized where `framing` is "resize"). With a `camera` (and `depth`), `Grasps.metres` holds each
    /// grasp in metres, and with `camera_pose` in the robot's frame too (`cfra.to_metres`).
    #[pyo3(signature = (rgb = None, depth = None, top_k = 1, protocol = "strict", framing = "auto",
                        camera = None, camera_pose = None, depth_window = 5, depth_unit = None))]
    #[allow(clippy::too_many_arguments)]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        rgb: Option<&Bound<'py, PyAny>>,
        depth: Option<&Bound<'py, PyAny>>,
        top_k: usize,
        protocol: &str,
        framing: &str,
        camera: Option<&Bound<'py, PyAny>>,
        camera_pose: Option<&Bound<'py, PyAny>>,
        depth_window: usize,
        depth_unit: Option<f64>,
    ) -> PyResult<(Grasps, Bound<'py, PyDict>)> {
        let protocol = protocol_of(protocol)?;
        let located = match camera {
            Some(camera) => {
                crate::metres::check_depth_settings(depth_window, depth_unit)?;
                let camera = crate::metres::camera_of(camera)?;
                let depth = depth.ok_or_else(|| {
                    PyValueError::new_err("camera: grasps in metres need the depth picture")
                })?;
                let pose = camera_pose.map(crate::metres::pose_of).transpose()?;
                Some((
                    crate::metres::depth_of(depth, &camera, depth_unit)?,
                    camera,
                    pose,
                ))
            }
            None if camera_pose.is_some() => {
                return Err(PyValueError::new_err("camera_pose: give the camera too"))
            }
            None => None,
        };
        cfra::limits::check_count(top_k, cfra::limits::MAX_TOP_K, "top_k").map_err(core_error)?;
        let picture = picture(rgb, depth)?;
        let size = picture
            .size()
            .ok_or_else(|| PyTypeError::new_err("predict: give rgb, depth or both"))?;
        let framing = framing
            .parse::<FramingChoice>()
            .map_err(PyValueError::new_err)?
            .resolve(|| Ok::<_, PyErr>(size))?;
        let net = self.net.as_ref();
        let (grasps, maps) = py
            .detach(|| {
                Predictor::new(net, &Device::Cpu)
                    .predict_picture("picture", &picture, framing, top_k, protocol)
            })
            .map_err(core_error)?;
        let metres = located.map(|(depth, camera, pose)| {
            grasps
                .iter()
                .map(|g| {
                    cfra::camera::metres::to_metres(
                        &g.grasp,
                        &depth,
                        &camera,
                        depth_window,
                        pose.as_ref(),
                    )
                })
                .collect()
        });
        Ok((Grasps { grasps, metres }, maps_dict(py, &maps)?))
    }

    /// The network's maps of a prepared batch: `x` (B, C, S, S) float32 in the pipeline's channel order
    /// (R, G, B, then depth), normalised as its inputs are -> (B, 4, S, S) float32: q, cos 2θ, sin 2θ
    /// and width / 150.
    fn maps<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let x = FloatArray::extract(x, "x")?;
        let shape = x.shape();
        let [b, c, s, s2] = shape[..] else {
            return Err(PyValueError::new_err(format!(
                "x: shape {shape:?}: expected (B, C, S, S)"
            )));
        };
        let channels = self.net.input().channels();
        if c != channels || s != s2 || b == 0 {
            return Err(PyValueError::new_err(format!(
                "x: shape {shape:?}: the network reads (B, {channels}, S, S) ({})",
                self.net.input().name()
            )));
        }
        cfra::limits::check_input_size(s, "x").map_err(core_error)?;
        let input = x.to_f32();
        let net = self.net.as_ref();
        let (out, dims) = py
            .detach(|| {
                let t = Tensor::from_vec(input, (b, c, s, s), &Device::Cpu)?;
                let out = net.infer_maps(&t)?;
                let dims = out.dims().to_vec();
                Ok::<_, cfra::Error>((out.flatten_all()?.to_vec1::<f32>()?, dims))
            })
            .map_err(core_error)?;
        PyArray1::from_vec(py, out).reshape(dims)
    }

    /// Scores the dataset's samples (`ids`, default all) as `cfra eval --model` does.
    #[pyo3(signature = (dataset, ids = None, protocol = None, batch = 8))]
    fn evaluate(
        &self,
        py: Python<'_>,
        dataset: &Dataset,
        ids: Option<Vec<String>>,
        protocol: Option<&str>,
        batch: usize,
    ) -> PyResult<Report> {
        let protocol = match protocol {
            Some(p) => protocol_of(p)?,
            None => dataset.protocol_value(),
        };
        cfra::limits::check_count(batch, cfra::limits::MAX_BATCH, "batch").map_err(core_error)?;
        let config = EvalSettings::new(protocol);
        let core = dataset.core();
        let ids = ids.unwrap_or_else(|| core.samples.iter().map(|s| s.id.clone()).collect());
        let net = self.net.as_ref();
        let (_, results) = py
            .detach(|| Predictor::new(net, &Device::Cpu).evaluate(core, &ids, &config, batch))
            .map_err(core_error)?;
        Ok(Report::new(protocol, &config.metric, results))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({} {}, input {})",
            self.info.arch,
            self.info.input,
            self.net.input_size()
        )
    }
}
