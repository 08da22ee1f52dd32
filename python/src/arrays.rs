//! numpy in, numpy out: maps read as views of numpy's buffer (float32 or float64, whatever the strides;
//! other dtypes converted), other arrays converted as they are read, and grasps and rectangles read from
//! the shapes a training loop has at hand. Torch tensors and other DLPack objects come in through
//! `numpy.from_dlpack` ([`host_array`]): on the CPU without a copy, from a GPU copied once.
//!
//! A rectangle argument is either corners, `(N, 4, 2)` as (x, y) = (column, row) by default or as
//! (row, col) with `order="rc"` ([`Order`]), or grasps, `(N, 5)` (x, y, angle, width, height) or
//! `(N, 6)` with a quality after them; a `Grasps` from `decode` or a list of `Grasp` objects is taken as
//! grasps with their qualities; GR-ConvNet's `GraspRectangles` (its `grs`) or a list of its
//! `GraspRectangle`s as their `points`, which are (row, col) whatever `order` says. Grasps with a quality are put best
//! first (stable), as `cfra eval` orders a predictions CSV. Every value is checked against the same
//! limits as the CSV readers (docs/reliability.md), so a stray 1e30 is an error naming the argument
//! and row, not an unbounded fill.

use crate::grasps::{Grasp, Grasps};
use cfra::eval::Prediction;
use cfra::grasp::{Grasp as CoreGrasp, Rect};
use numpy::ndarray::{ArrayView2, ArrayViewD, Axis, Ix2};
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};

/// The images of a stack of maps, one plane each, as views of numpy's buffer: no copy, whatever the
/// strides (a channel picked out of a (B, 4, H, W) output, `out[:, 0]`, is B planes; a channels-last
/// output's planes are strided along each row).
pub enum Planes<'a> {
    F32(Vec<ArrayView2<'a, f32>>),
    F64(Vec<ArrayView2<'a, f64>>),
}

impl Planes<'_> {
    /// Image `i`'s plane in C order, widened to f64.
    pub fn widen(&self, i: usize) -> Vec<f64> {
        match self {
            Planes::F32(p) => widened(&p[i], f64::from),
            Planes::F64(p) => widened(&p[i], |x| x),
        }
    }
}

/// A plane's values in C order through `f`: one pass over a contiguous plane, row by row otherwise (an
/// element-wise iterator over a strided 2-D view costs several nanoseconds an element, a strided row
/// about one).
fn widened<T: Copy>(p: &ArrayView2<'_, T>, f: impl Fn(T) -> f64) -> Vec<f64> {
    match p.as_slice() {
        Some(s) => s.iter().map(|&x| f(x)).collect(),
        None => {
            let mut out = Vec::with_capacity(p.len());
            for row in p.rows() {
                out.extend(row.iter().map(|&x| f(x)));
            }
            out
        }
    }
}

/// The planes of `a`: `batched` splits the first axis into images, and a unit axis after it (B, 1, H, W)
/// is dropped; else `a` is one (H, W) plane.
fn planes_of<'a, T: numpy::Element>(
    a: &'a PyReadonlyArrayDyn<'_, T>,
    batched: bool,
) -> Vec<ArrayView2<'a, T>> {
    let plane = |p: ArrayViewD<'a, T>| {
        let p = if p.ndim() == 3 {
            p.index_axis_move(Axis(0), 0)
        } else {
            p
        };
        p.into_dimensionality::<Ix2>()
            .expect("MapBatch::read checked the shape")
    };
    let view = a.as_array();
    if batched {
        (0..view.shape()[0])
            .map(|i| plane(view.clone().index_axis_move(Axis(0), i)))
            .collect()
    } else {
        vec![plane(view)]
    }
}

/// `obj` as numpy reads it: a numpy array (or anything without DLPack) as it is; an object that speaks
/// DLPack (a torch tensor, a CuPy or JAX array) through `numpy.from_dlpack`, without a copy where its
/// memory is on the CPU (its dtype kept: float32 stays float32). A tensor that requires grad is read
/// without its graph (`detach()`); one on another device (CUDA) is copied to the host once, by its
/// own `cpu()`. torch itself is never imported.
pub fn host_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    if obj.is_instance_of::<numpy::PyUntypedArray>() || !obj.hasattr("__dlpack__")? {
        return Ok(obj.clone());
    }
    let mut t = obj.clone();
    let grad = t.getattr("requires_grad").and_then(|r| r.extract::<bool>());
    if grad.unwrap_or(false) {
        t = t.call_method0("detach")?;
    }
    /// DLPack's `kDLCPU`.
    const CPU: i32 = 1;
    let (device, _): (i32, i32) = t.call_method0("__dlpack_device__")?.extract()?;
    if device != CPU {
        if !t.hasattr("cpu")? {
            return Err(PyTypeError::new_err(format!(
                "{name}: its memory is on DLPack device {device}, not the CPU, and it has no cpu() \
                 to copy it to the host"
            )));
        }
        t = t.call_method0("cpu")?;
    }
    obj.py().import("numpy")?.call_method1("from_dlpack", (t,))
}

/// A float array held for reading: numpy's own buffer (float32 or float64) or a float64 copy.
pub enum FloatArray<'py> {
    F32(PyReadonlyArrayDyn<'py, f32>),
    F64(PyReadonlyArrayDyn<'py, f64>),
}

impl<'py> FloatArray<'py> {
    /// `obj` as a float array: a float32 or float64 numpy array, or a DLPack tensor of either
    /// ([`host_array`]), as it is; anything else numpy can read (a list, another dtype) through
    /// `numpy.asarray(obj, dtype=float64)`.
    pub fn extract(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<FloatArray<'py>> {
        let obj = &host_array(obj, name)?;
        if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f32>>() {
            return Ok(FloatArray::F32(a));
        }
        if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'py, f64>>() {
            return Ok(FloatArray::F64(a));
        }
        let np = obj.py().import("numpy")?;
        let converted = np
            .call_method1("asarray", (obj, "float64"))
            .map_err(|e| PyTypeError::new_err(format!("{name}: not a float array ({e})")))?;
        let array = converted
            .cast_into::<PyArrayDyn<f64>>()
            .map_err(|e| PyTypeError::new_err(format!("{name}: not a float array ({e})")))?;
        Ok(FloatArray::F64(array.readonly()))
    }

    pub fn shape(&self) -> Vec<usize> {
        match self {
            FloatArray::F32(a) => a.shape().to_vec(),
            FloatArray::F64(a) => a.shape().to_vec(),
        }
    }

    /// The planes of a stack of maps (see [`Planes`]).
    pub fn planes(&self, batched: bool) -> Planes<'_> {
        match self {
            FloatArray::F32(a) => Planes::F32(planes_of(a, batched)),
            FloatArray::F64(a) => Planes::F64(planes_of(a, batched)),
        }
    }

    /// The values in C order, widened to f64 (the decoding and the metric compute in f64).
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            FloatArray::F32(a) => c_order(a, f64::from),
            FloatArray::F64(a) => c_order(a, |x| x),
        }
    }

    /// The values in C order as float32 (what the networks take).
    pub fn to_f32(&self) -> Vec<f32> {
        match self {
            FloatArray::F32(a) => c_order(a, |x| x),
            FloatArray::F64(a) => c_order(a, |x| x as f32),
        }
    }
}

/// An array's values in C order through `f`: straight from numpy's buffer where it is C-contiguous (a
/// Fortran-ordered array is contiguous too, but transposed), else in logical order.
fn c_order<T: numpy::Element + Copy, U>(
    a: &PyReadonlyArrayDyn<'_, T>,
    f: impl Fn(T) -> U,
) -> Vec<U> {
    match a.as_slice() {
        Ok(s) if a.is_c_contiguous() => s.iter().map(|&x| f(x)).collect(),
        _ => a.as_array().iter().map(|&x| f(x)).collect(),
    }
}

/// The order of a corner's two coordinates in corner arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// (x, y) = (column, row): cfra's, and the default.
    Xy,
    /// (row, col): GR-ConvNet's `GraspRectangle.points`.
    Rc,
}

impl Order {
    /// `order=` as a function takes it: "xy" or "rc".
    pub fn of(name: &str) -> PyResult<Order> {
        match name {
            "xy" => Ok(Order::Xy),
            "rc" => Ok(Order::Rc),
            other => Err(PyValueError::new_err(format!(
                "order {other:?}: expected \"xy\" (x = column, y = row) or \"rc\" (row, col)"
            ))),
        }
    }
}

/// GR-ConvNet's rectangles (a `GraspRectangles`, or a list of objects with `points`), as (row, col)
/// corner arrays; `None` where `obj` is neither.
fn grconvnet_rects<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Option<Vec<Bound<'py, PyAny>>>> {
    let items: Vec<Bound<'py, PyAny>> = if let Ok(grs) = obj.getattr("grs") {
        grs.try_iter()?.collect::<PyResult<_>>()?
    } else if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'py, PyAny>> = obj.try_iter()?.collect::<PyResult<_>>()?;
        if items.is_empty() || !items.iter().all(|i| i.hasattr("points").unwrap_or(false)) {
            return Ok(None);
        }
        items
    } else {
        return Ok(None);
    };
    items
        .iter()
        .map(|i| i.getattr("points"))
        .collect::<PyResult<_>>()
        .map(Some)
}

/// One image's rectangles as given: grasps (with their qualities, 0 where none was given) or corners.
pub enum Shapes {
    Grasps(Vec<Prediction>),
    Corners(Vec<Rect>),
}

impl Shapes {
    /// The rectangles, best first.
    pub fn into_rects(self) -> Vec<Rect> {
        match self {
            Shapes::Grasps(g) => g.iter().map(|p| p.grasp.to_rect()).collect(),
            Shapes::Corners(r) => r,
        }
    }
}

/// Reads one image's rectangles (see the module documentation); `name` names the argument in errors.
pub fn shapes(obj: &Bound<'_, PyAny>, name: &str, order: Order) -> PyResult<Shapes> {
    if let Some(points) = grconvnet_rects(obj)? {
        let np = obj.py().import("numpy")?;
        let stacked = if points.is_empty() {
            np.call_method1("zeros", ((0, 4, 2),))?
        } else {
            np.call_method1("stack", (points,))?
        };
        return corner_shapes(&stacked, name, Order::Rc);
    }
    if let Ok(g) = obj.cast::<Grasps>() {
        return Ok(Shapes::Grasps(
            g.get()
                .grasps
                .iter()
                .map(|s| prediction(s.grasp, s.quality))
                .collect(),
        ));
    }
    let listed = obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>();
    if listed {
        let items: Vec<Bound<'_, PyAny>> = obj.try_iter()?.collect::<PyResult<_>>()?;
        if items.is_empty() {
            return Ok(Shapes::Grasps(Vec::new()));
        }
        let grasps: Option<Vec<Prediction>> = items
            .iter()
            .map(|i| {
                let g = i.cast::<Grasp>().ok()?.get();
                Some(prediction(g.core(), g.quality))
            })
            .collect();
        if let Some(list) = grasps {
            return Ok(Shapes::Grasps(best_first(list)));
        }
    }
    let array = FloatArray::extract(obj, name)?;
    if let [_, 4, 2] = array.shape().as_slice() {
        return corner_shapes(obj, name, order);
    }
    let shape = array.shape();
    let v = array.to_f64();
    match shape.as_slice() {
        [0] => Ok(Shapes::Grasps(Vec::new())),
        [_, cols @ (5 | 6)] => {
            let mut list = Vec::with_capacity(v.len() / cols);
            for (row, r) in v.chunks_exact(*cols).enumerate() {
                if let Some(bad) = r.iter().position(|x| !x.is_finite()) {
                    return Err(PyValueError::new_err(format!(
                        "{name}[{row}]: column {bad} is {}, not a finite number",
                        r[bad]
                    )));
                }
                cfra::limits::check_grasp(r[0], r[1], r[3], r[4])
                    .map_err(|m| PyValueError::new_err(format!("{name}[{row}]: {m}")))?;
                let g = CoreGrasp {
                    x: r[0],
                    y: r[1],
                    angle: r[2],
                    opening: r[3],
                    jaw: r[4],
                };
                list.push(prediction(g, r.get(5).copied().unwrap_or(0.0)));
            }
            Ok(Shapes::Grasps(best_first(list)))
        }
        other => Err(PyValueError::new_err(format!(
            "{name}: shape {other:?}: expected corners (N, 4, 2) or grasps (N, 5) / (N, 6) \
             as x, y, angle, width, height[, quality]"
        ))),
    }
}

/// Corners `(N, 4, 2)` in `order`, as rectangles in (x, y).
fn corner_shapes(obj: &Bound<'_, PyAny>, name: &str, order: Order) -> PyResult<Shapes> {
    let array = FloatArray::extract(obj, name)?;
    let v = array.to_f64();
    if !matches!(array.shape().as_slice(), [_, 4, 2]) {
        return Err(PyValueError::new_err(format!(
            "{name}: shape {:?}: expected corners (N, 4, 2)",
            array.shape()
        )));
    }
    let axes = match order {
        Order::Xy => ["x", "y"],
        Order::Rc => ["row", "col"],
    };
    let mut rects = Vec::with_capacity(v.len() / 8);
    for (row, c) in v.chunks_exact(8).enumerate() {
        if let Some(k) = c
            .iter()
            .position(|x| !x.is_finite() || x.abs() > cfra::limits::MAX_COORDINATE)
        {
            return Err(PyValueError::new_err(format!(
                "{name}[{row}]: corner {} {} is {}: not finite or beyond the limit of {} pixels",
                k / 2,
                axes[k % 2],
                c[k],
                cfra::limits::MAX_COORDINATE
            )));
        }
        let point = |i: usize| match order {
            Order::Xy => [c[2 * i], c[2 * i + 1]],
            Order::Rc => [c[2 * i + 1], c[2 * i]],
        };
        rects.push(Rect {
            corners: [point(0), point(1), point(2), point(3)],
        });
    }
    Ok(Shapes::Corners(rects))
}

fn prediction(grasp: CoreGrasp, quality: f64) -> Prediction {
    Prediction { grasp, quality }
}

/// Best quality first, as `cfra eval` orders a CSV's rows.
fn best_first(mut list: Vec<Prediction>) -> Vec<Prediction> {
    cfra::eval::best_first(&mut list);
    list
}

/// Reads a batch: a sequence with one rectangle argument per image.
pub fn batch_of_rects(
    obj: &Bound<'_, PyAny>,
    name: &str,
    order: Order,
) -> PyResult<Vec<Vec<Rect>>> {
    if obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected one entry per image, not a string"
        )));
    }
    obj.try_iter()
        .map_err(|_| {
            PyTypeError::new_err(format!("{name}: expected a sequence, one entry per image"))
        })?
        .enumerate()
        .map(|(i, item)| Ok(shapes(&item?, &format!("{name}[{i}]"), order)?.into_rects()))
        .collect()
}
