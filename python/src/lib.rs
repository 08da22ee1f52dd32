//! `cfra._native`: the cfra library for Python (PyO3), the native half of the `cfra` package
//! (`python/cfra/` is the rest: the `datasets` constructors, docstrings and type stubs).
//!
//! Nothing here decides anything: every function hands its arrays to the same `cfra` code the command
//! line runs (decoding, the metric, the readers, the splits, the networks), so Python and `cfra eval`
//! decide every image alike. What this layer adds is the conversion (numpy in and out, borrowed where
//! numpy's buffer is contiguous), releasing the GIL while the work runs, and errors as Python
//! exceptions: a library error is a `cfra.CfraError` carrying the message the CLI prints (file and line
//! where there are), a bad argument a `ValueError` or `TypeError` naming it.
//!
//! Modules: `arrays` (numpy conversions, rectangles from arrays), `scoring` (`Grasp`, `decode`,
//! `score`, `Evaluator`), `data` (`Dataset`, `Sample`, `split`), `network` (`load_model`, `Model`,
//! `read_torch`), `metres` (`to_metres`, cameras and poses), `training` (`TrainingSet`,
//! `initial_weights`, `save_weights`: what `cfra.torch` trains with).

// The size limits of clippy.toml: no function over 100 lines (pedantic, so named here).
#![warn(clippy::too_many_lines)]

mod arrays;
mod data;
mod grasps;
mod metres;
mod network;
mod scoring;
mod training;

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;

/// The extension's own Rust allocations go through mimalloc, keeping what it frees, as the `cfra`
/// binary's do (`cfra::allocator`); Python's objects keep Python's allocator.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

create_exception!(
    cfra,
    CfraError,
    PyException,
    "An error of the cfra library: a file that cannot be read (its path, and line where there is \
     one) or data that do not fit together; the message is the one the cfra command line prints."
);

/// A library error as the Python exception, with the library's message.
pub(crate) fn core_error(e: cfra::Error) -> PyErr {
    CfraError::new_err(e.to_string())
}

/// A value the library reports (settings, model facts, metric grasps) as plain Python data, through
/// its JSON form: dicts, lists, numbers, strings and `None`.
pub(crate) fn to_python<'py, T: serde::Serialize + ?Sized>(
    py: Python<'py>,
    value: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A protocol by name (`cfra protocols`; `compat` is `grconvnet`).
pub(crate) fn protocol_of(name: &str) -> PyResult<cfra::protocol::Protocol> {
    name.parse().map_err(PyValueError::new_err)
}

/// The name serde gives a unit variant (`IouMode::RasterBefore018` is "raster-before-0.18"): the name
/// the JSON reports use.
pub(crate) fn serde_name<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// The protocols' names, the reference's first.
#[pyfunction]
fn protocols() -> Vec<&'static str> {
    cfra::protocol::ALL.iter().map(|p| p.name()).collect()
}

/// Every choice of a protocol (what `cfra protocols --json` prints for it), as a dict.
#[pyfunction]
fn protocol_choices<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    to_python(py, &protocol_of(name)?.choices())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    cfra::allocator::keep_freed_memory();
    m.add("CfraError", m.py().get_type::<CfraError>())?;
    m.add("__version__", cfra::VERSION)?;
    m.add("build", cfra::build_id())?;
    m.add_class::<grasps::Grasp>()?;
    m.add_class::<grasps::Grasps>()?;
    m.add_class::<scoring::Report>()?;
    m.add_class::<scoring::Evaluator>()?;
    m.add_class::<data::Dataset>()?;
    m.add_class::<data::Sample>()?;
    m.add_class::<data::Problem>()?;
    m.add_class::<data::Split>()?;
    m.add_class::<data::Fold>()?;
    m.add_class::<network::Model>()?;
    m.add_class::<training::TrainingSet>()?;
    m.add_function(wrap_pyfunction!(training::initial_weights, m)?)?;
    m.add_function(wrap_pyfunction!(training::save_weights, m)?)?;
    m.add_function(wrap_pyfunction!(scoring::decode, m)?)?;
    m.add_function(wrap_pyfunction!(scoring::score, m)?)?;
    m.add_function(wrap_pyfunction!(metres::to_metres, m)?)?;
    m.add_function(wrap_pyfunction!(data::open_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(data::make_split, m)?)?;
    m.add_function(wrap_pyfunction!(network::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(network::read_torch, m)?)?;
    m.add_function(wrap_pyfunction!(protocols, m)?)?;
    m.add_function(wrap_pyfunction!(protocol_choices, m)?)?;
    Ok(())
}
