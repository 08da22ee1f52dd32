//! PyTorch checkpoint files read without running them: `cfra import`.
//!
//! Two formats:
//! - zip (PyTorch >= 1.6): an archive `NAME/data.pkl` (the pickled object) with one record `NAME/data/KEY`
//!   of raw little-endian bytes a storage;
//! - legacy (before 1.6): five pickles in a row (the magic number 0x1950a86a20f9469cfc6c, the protocol
//!   version 1001, the system info, the object, the list of storage keys), then each listed storage as its
//!   element count (int64 little-endian) and its bytes.
//!
//! The object may be a lone tensor (`torch.save(tensor)`, named ""), a state dict (a dict of names to tensors, perhaps under a `state_dict` or
//! `model_state_dict` key) or a whole pickled `nn.Module`, whose tree of `_modules`, `_parameters` and
//! `_buffers` is walked for dotted names (`rb1.bn1.running_mean`), as `Module.state_dict()` names them.
//! The pickle is read by [`pickle`], which executes nothing. Sizes are checked against the file: a storage
//! must lie inside it, a zip record is read only up to its stated size and at most [`MAX_RECORD`] bytes,
//! a tensor may not reach past its storage.

pub mod pickle;
pub mod write;

use crate::{Error, Result};
use pickle::{DType, StorageRef, TensorRef, Value};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// Largest zip record (pickle or storage) read.
pub const MAX_RECORD: u64 = 4 << 30;

/// A tensor as read: its element type, shape and values widened to f64 (exact for every type a
/// checkpoint holds but 64-bit integers beyond 2^53, which no network parameter is).
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub values: Vec<f64>,
}

/// What a file held: the tensors by name, and for a pickled module the class of the root and of every
/// submodule by its dotted path ("" for the root).
#[derive(Debug, Clone, Default)]
pub struct TorchFile {
    pub format: &'static str,
    pub tensors: BTreeMap<String, Tensor>,
    pub classes: BTreeMap<String, String>,
}

const LEGACY_MAGIC: u128 = 0x1950a86a20f9469cfc6c;

/// Reads a PyTorch file.
pub fn read(path: &Path) -> Result<TorchFile> {
    read_bytes(path, &crate::files::read_file(path)?)
}

/// Reads a PyTorch file's bytes (`path` names it in errors).
pub fn read_bytes(path: &Path, data: &[u8]) -> Result<TorchFile> {
    let bad = |m: String| Error::format(path, m);
    if data.starts_with(b"PK\x03\x04") {
        read_zip(path, data)
    } else if data.starts_with(&[0x80]) {
        read_legacy(data).map_err(bad)
    } else {
        Err(bad(
            "not a PyTorch file (neither a zip archive nor a legacy pickle)".into(),
        ))
    }
}

fn pickle_at(data: &[u8], at: usize) -> std::result::Result<(Value, usize), String> {
    pickle::read(data, at, &pickle::storage_from_pid).map_err(|e| e.to_string())
}

fn read_legacy(data: &[u8]) -> std::result::Result<TorchFile, String> {
    let (magic, at) = pickle_at(data, 0)?;
    let expected = LEGACY_MAGIC.to_le_bytes()[..10].to_vec();
    if magic != Value::Long(expected) {
        return Err(
            "a pickle, but not a PyTorch file (its first value is not the legacy magic number)"
                .into(),
        );
    }
    let (version, at) = pickle_at(data, at)?;
    if version != Value::Int(1001) {
        return Err(format!(
            "legacy protocol version {version:?}, expected 1001"
        ));
    }
    let (_sys_info, at) = pickle_at(data, at)?;
    let (object, at) = pickle_at(data, at)?;
    let (keys, mut at) = pickle_at(data, at)?;
    let Value::List(keys) = keys else {
        return Err("the storage key list is not a list".into());
    };
    let refs = storage_refs(&object);
    let mut storages: BTreeMap<String, &[u8]> = BTreeMap::new();
    for key in keys {
        let key = match key {
            Value::Str(s) => s,
            Value::Int(i) => i.to_string(),
            _ => return Err("a storage key that is not a string".into()),
        };
        let count = data
            .get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .ok_or_else(|| format!("truncated before storage {key}'s size"))?;
        let size = refs
            .get(&key)
            .map(|d| d.size() as u64)
            .ok_or_else(|| format!("storage {key} is listed but no tensor uses it"))?;
        let len = count
            .checked_mul(size)
            .and_then(|n| usize::try_from(n).ok())
            .filter(|&n| at + 8 + n <= data.len())
            .ok_or_else(|| {
                format!("storage {key} claims {count} elements, more than the file holds")
            })?;
        storages.insert(key, &data[at + 8..at + 8 + len]);
        at += 8 + len;
    }
    build(object, "legacy", |s: &StorageRef| {
        storages
            .get(&s.key)
            .copied()
            .ok_or_else(|| format!("storage {} is not in the file", s.key))
            .map(std::borrow::Cow::Borrowed)
    })
}

fn read_zip(path: &Path, data: &[u8]) -> Result<TorchFile> {
    let bad = |m: String| Error::format(path, m);
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(data))
        .map_err(|e| bad(format!("unreadable zip archive: {e}")))?;
    let pkl_name = (0..archive.len())
        .filter_map(|i| archive.name_for_index(i).map(str::to_string))
        .find(|n| n.ends_with("/data.pkl") || n == "data.pkl")
        .ok_or_else(|| bad("no data.pkl in the archive".into()))?;
    let prefix = pkl_name.trim_end_matches("data.pkl").to_string();
    let mut record = |name: &str, limit: u64| -> std::result::Result<Vec<u8>, String> {
        let file = archive
            .by_name(name)
            .map_err(|e| format!("no record {name}: {e}"))?;
        let size = file.size();
        if size > limit.min(MAX_RECORD) {
            return Err(format!("record {name} is {size} bytes, over its limit"));
        }
        let mut out = Vec::with_capacity(crate::limits::preallocation(size));
        file.take(size)
            .read_to_end(&mut out)
            .map_err(|e| format!("record {name}: {e}"))?;
        Ok(out)
    };
    let pkl = record(&pkl_name, MAX_RECORD).map_err(bad)?;
    let (object, _) = pickle_at(&pkl, 0).map_err(bad)?;
    let refs = storage_refs(&object);
    let mut storages = BTreeMap::new();
    for key in refs.keys() {
        let bytes = record(&format!("{prefix}data/{key}"), MAX_RECORD).map_err(bad)?;
        storages.insert(key.clone(), bytes);
    }
    build(object, "zip", |s: &StorageRef| {
        storages
            .get(&s.key)
            .map(|b| std::borrow::Cow::Borrowed(b.as_slice()))
            .ok_or_else(|| format!("storage {} is not in the archive", s.key))
    })
    .map_err(bad)
}

/// Every storage key a value's tensors use, with its element type.
fn storage_refs(v: &Value) -> BTreeMap<String, DType> {
    let mut out = BTreeMap::new();
    let mut stack = vec![v];
    while let Some(v) = stack.pop() {
        match v {
            Value::Tensor(t) => {
                out.insert(t.storage.key.clone(), t.storage.dtype);
            }
            Value::Storage(s) => {
                out.insert(s.key.clone(), s.dtype);
            }
            Value::Tuple(items) | Value::List(items) => stack.extend(items),
            Value::Dict(items) => stack.extend(items.iter().flat_map(|(k, v)| [k, v])),
            Value::Object { state, .. } => stack.push(state),
            _ => {}
        }
    }
    out
}

fn build<'a>(
    object: Value,
    format: &'static str,
    storage: impl Fn(&StorageRef) -> std::result::Result<std::borrow::Cow<'a, [u8]>, String>,
) -> std::result::Result<TorchFile, String> {
    let mut file = TorchFile {
        format,
        ..Default::default()
    };
    let mut named: Vec<(String, TensorRef)> = Vec::new();
    collect(&object, "", &mut named, &mut file.classes)?;
    if named.is_empty() {
        return Err("the file holds no tensors (neither a state dict nor a module)".into());
    }
    for (name, t) in named {
        let bytes = storage(&t.storage)?;
        let values = gather(&t, &bytes).map_err(|m| format!("{name}: {m}"))?;
        file.tensors.insert(
            name,
            Tensor {
                dtype: t.storage.dtype,
                shape: t.size.clone(),
                values,
            },
        );
    }
    Ok(file)
}

/// Named tensors of a state dict or a module tree.
fn collect(
    v: &Value,
    prefix: &str,
    out: &mut Vec<(String, TensorRef)>,
    classes: &mut BTreeMap<String, String>,
) -> std::result::Result<(), String> {
    let join = |name: &str| {
        if prefix.is_empty() {
            name.to_string()
        } else {
            format!("{prefix}.{name}")
        }
    };
    match v {
        // `torch.save(tensor)`: the object is the tensor itself, named "".
        Value::Tensor(t) if prefix.is_empty() => out.push((String::new(), t.clone())),
        Value::Object {
            module,
            name,
            state,
        } => {
            classes.insert(prefix.to_string(), format!("{module}.{name}"));
            for key in ["_parameters", "_buffers"] {
                if let Some(Value::Dict(items)) = state.get(key) {
                    for (k, t) in items {
                        if let (Value::Str(k), Value::Tensor(t)) = (k, t) {
                            out.push((join(k), t.clone()));
                        }
                    }
                }
            }
            if let Some(Value::Dict(items)) = state.get("_modules") {
                for (k, m) in items {
                    if let Value::Str(k) = k {
                        collect(m, &join(k), out, classes)?;
                    }
                }
            }
        }
        Value::Dict(items) => {
            for wrapped in ["state_dict", "model_state_dict", "model"] {
                if let Some(inner) = v.get(wrapped) {
                    if matches!(inner, Value::Dict(_) | Value::Object { .. }) {
                        return collect(inner, prefix, out, classes);
                    }
                }
            }
            for (k, t) in items {
                match (k, t) {
                    (Value::Str(k), Value::Tensor(t)) => out.push((join(k), t.clone())),
                    (Value::Str(k), inner @ (Value::Dict(_) | Value::Object { .. })) => {
                        collect(inner, &join(k), out, classes)?
                    }
                    _ => {}
                }
            }
        }
        _ => {}
    }
    Ok(())
}

/// The tensor's elements in row-major order, read through its offset and strides.
fn gather(t: &TensorRef, bytes: &[u8]) -> std::result::Result<Vec<f64>, String> {
    let size = t.storage.dtype.size();
    let base = t.storage.view_offset;
    let available = bytes.len() / size;
    if base + t.storage.numel > available {
        return Err(format!(
            "its storage holds {available} elements, the file says {}",
            base + t.storage.numel
        ));
    }
    let count: usize = t
        .size
        .iter()
        .try_fold(1usize, |a, &n| a.checked_mul(n))
        .filter(|&n| n <= t.storage.numel.max(1) * 64)
        .ok_or("its shape overflows")?;
    let mut out = Vec::with_capacity(count);
    let mut index = vec![0usize; t.size.len()];
    for _ in 0..count {
        let at = base
            + t.offset
            + index
                .iter()
                .zip(&t.stride)
                .map(|(i, s)| i * s)
                .sum::<usize>();
        if at >= base + t.storage.numel {
            return Err("an element outside its storage".into());
        }
        out.push(element(t.storage.dtype, &bytes[at * size..(at + 1) * size]));
        for d in (0..index.len()).rev() {
            index[d] += 1;
            if index[d] < t.size[d] {
                break;
            }
            index[d] = 0;
        }
    }
    Ok(out)
}

fn element(dtype: DType, b: &[u8]) -> f64 {
    match dtype {
        DType::F64 => f64::from_le_bytes(b.try_into().expect("8 bytes")),
        DType::F32 => f32::from_le_bytes(b.try_into().expect("4 bytes")) as f64,
        DType::F16 => half_to_f64(u16::from_le_bytes([b[0], b[1]])),
        DType::BF16 => f32::from_bits(u32::from(u16::from_le_bytes([b[0], b[1]])) << 16) as f64,
        DType::I64 => i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64,
        DType::I32 => i32::from_le_bytes(b.try_into().expect("4 bytes")) as f64,
        DType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
        DType::I8 => b[0] as i8 as f64,
        DType::U8 => b[0] as f64,
        DType::Bool => f64::from(u8::from(b[0] != 0)),
    }
}

fn half_to_f64(h: u16) -> f64 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = (h >> 10) & 0x1f;
    let frac = f64::from(h & 0x3ff);
    sign * match exp {
        0 => frac * 2f64.powi(-24),
        31 if frac == 0.0 => f64::INFINITY,
        31 => f64::NAN,
        e => (1.0 + frac / 1024.0) * 2f64.powi(i32::from(e) - 15),
    }
}

/// The one tensor a `torch.save(tensor)` file holds (Grasp-Anything's labels), from its bytes.
pub fn read_lone_tensor(path: &Path, data: &[u8]) -> Result<Tensor> {
    let mut file = read_bytes(path, data)?;
    match (file.tensors.remove(""), file.tensors.len()) {
        (Some(t), 0) => Ok(t),
        _ => Err(Error::format(
            path,
            "expected one saved tensor, found a state dict or a module",
        )),
    }
}

/// The tensors as candle tensors on `device` (floats as f32, integers as i64).
pub fn to_candle(
    file: &TorchFile,
    device: &candle_core::Device,
) -> Result<std::collections::HashMap<String, candle_core::Tensor>> {
    let mut tensors = std::collections::HashMap::new();
    for (name, t) in &file.tensors {
        let tensor = match t.dtype {
            DType::I64 | DType::I32 | DType::I16 | DType::I8 | DType::U8 | DType::Bool => {
                let v: Vec<i64> = t.values.iter().map(|&x| x as i64).collect();
                candle_core::Tensor::from_vec(v, t.shape.as_slice(), device)
            }
            _ => {
                let v: Vec<f32> = t.values.iter().map(|&x| x as f32).collect();
                candle_core::Tensor::from_vec(v, t.shape.as_slice(), device)
            }
        }
        .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
        tensors.insert(name.clone(), tensor);
    }
    Ok(tensors)
}

/// Writes the tensors as safetensors (floats as f32, integers as i64), atomically.
pub fn write_safetensors(path: &Path, file: &TorchFile) -> Result<()> {
    let tensors = to_candle(file, &candle_core::Device::Cpu)?;
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(&tensors, &tmp)
        .map_err(|e| Error::format(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halves_decode() {
        assert_eq!(half_to_f64(0x3c00), 1.0);
        assert_eq!(half_to_f64(0xc000), -2.0);
        assert_eq!(half_to_f64(0x0001), 2f64.powi(-24));
    }

    #[test]
    fn strided_tensors_are_gathered_in_row_major_order() {
        // A 2x3 storage read transposed (3x2, strides (1, 3)).
        let bytes: Vec<u8> = (0..6).flat_map(|i| (i as f32).to_le_bytes()).collect();
        let t = TensorRef {
            storage: StorageRef {
                dtype: DType::F32,
                key: "0".into(),
                numel: 6,
                view_offset: 0,
            },
            offset: 0,
            size: vec![3, 2],
            stride: vec![1, 3],
        };
        assert_eq!(gather(&t, &bytes).unwrap(), [0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
        let short = &bytes[..8];
        assert!(gather(&t, short).is_err());
    }
}
