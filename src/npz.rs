//! Reading and writing `.npz` archives of float arrays (numpy's `savez` / `savez_compressed`).
//!
//! Written here rather than taken from a crate so that every failure names the file and the array
//! (`maps.npz: array "q": expected float32 or float64, found <i8`). Supported: `.npy` format versions 1-3,
//! little- or big-endian float32 / float64, C or Fortran order (Fortran arrays are transposed into C
//! order on reading), stored or deflated archive members. Arrays are widened to f64 on reading; writing
//! produces float32 arrays in an uncompressed archive, which numpy's `np.load` reads.
//! [`load_maps`] reads the four output maps (`q`, `cos`, `sin`, `width`) that `cfra maps` writes.

use crate::decode::Maps;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

/// One array: its shape and its values in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Reads every array of an `.npz` file, keyed by name without the `.npy` suffix.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, Array>> {
    read_npz_within(path, crate::limits::MAX_MEMBER_BYTES)
}

/// [`read_npz`] with members of at most `limit` uncompressed bytes.
fn read_npz_within(path: &Path, limit: u64) -> Result<BTreeMap<String, Array>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut archive = zip::ZipArchive::new(file)
        .map_err(|e| Error::format(path, format!("not an npz (zip) archive: {e}")))?;
    let mut out = BTreeMap::new();
    for i in 0..archive.len() {
        let mut member = archive
            .by_index(i)
            .map_err(|e| Error::format(path, format!("archive member {i}: {e}")))?;
        let name = member.name().to_string();
        // Never trust the declared size alone: read at most the limit plus one byte, so a member that
        // inflates past it (whatever its header says) is refused without being held in memory.
        if member.size() > limit {
            return Err(Error::format(
                path,
                format!(
                    "member {name:?}: {} bytes uncompressed, over the limit of {limit}",
                    member.size()
                ),
            ));
        }
        let mut bytes = Vec::with_capacity(crate::limits::preallocation(member.size()));
        (&mut member)
            .take(limit + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| Error::format(path, format!("member {name:?}: {e}")))?;
        if bytes.len() as u64 > limit {
            return Err(Error::format(
                path,
                format!("member {name:?}: inflates past the limit of {limit} bytes"),
            ));
        }
        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let array = parse_npy(&bytes)
            .map_err(|message| Error::format(path, format!("array {key:?}: {message}")))?;
        out.insert(key, array);
    }
    Ok(out)
}

/// Parses one `.npy` file's bytes.
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<Array, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an .npy array (bad magic)".into());
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated header".into());
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start.saturating_add(header_len))
        .ok_or("truncated header")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    let descr = header_value(header, "descr").ok_or("header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let fortran = header_value(header, "fortran_order")
        .ok_or("header has no 'fortran_order'")?
        .starts_with("True");
    let shape_text = header_value(header, "shape").ok_or("header has no 'shape'")?;
    let shape = parse_shape(shape_text)?;
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .filter(|&c| c <= crate::limits::MAX_ARRAY_ELEMENTS)
        .ok_or_else(|| {
            format!(
                "shape {shape:?} has more than {} elements",
                crate::limits::MAX_ARRAY_ELEMENTS
            )
        })?;
    let payload = &bytes[start + header_len..];
    let (size, big_endian, is_f32) = match descr {
        "<f4" | "=f4" => (4, false, true),
        ">f4" => (4, true, true),
        "<f8" | "=f8" => (8, false, false),
        ">f8" => (8, true, false),
        other => return Err(format!("expected float32 or float64, found {other}")),
    };
    if payload.len() < count * size {
        return Err(format!(
            "shape {shape:?} needs {} bytes of data, file has {}",
            count * size,
            payload.len()
        ));
    }
    let mut data: Vec<f64> = payload[..count * size]
        .chunks_exact(size)
        .map(|c| match (is_f32, big_endian) {
            (true, false) => f32::from_le_bytes(c.try_into().unwrap()) as f64,
            (true, true) => f32::from_be_bytes(c.try_into().unwrap()) as f64,
            (false, false) => f64::from_le_bytes(c.try_into().unwrap()),
            (false, true) => f64::from_be_bytes(c.try_into().unwrap()),
        })
        .collect();
    if fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(Array { shape, data })
}

/// The text after `'key':` in a header dict, up to the next top-level comma.
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = &header[pos + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    if rest.starts_with('(') {
        let end = rest.find(')')?;
        Some(&rest[..=end])
    } else {
        let end = rest.find([',', '}']).unwrap_or(rest.len());
        Some(rest[..end].trim())
    }
}

fn parse_shape(text: &str) -> std::result::Result<Vec<usize>, String> {
    let inner = text.trim().trim_start_matches('(').trim_end_matches(')');
    if inner.matches(',').count() > 32 {
        return Err(format!("shape {text} has more than 32 dimensions"));
    }
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape {text}")))
        .collect()
}

fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = shape.len();
    let mut out = vec![0.0; data.len()];
    let mut index = vec![0usize; n];
    for (c_pos, slot) in out.iter_mut().enumerate() {
        let mut rem = c_pos;
        for d in (0..n).rev() {
            index[d] = rem % shape[d];
            rem /= shape[d];
        }
        let mut f_pos = 0;
        for d in (0..n).rev() {
            f_pos = f_pos * shape[d] + index[d];
        }
        *slot = data[f_pos];
    }
    out
}

/// Serialises one float32 array as `.npy` (version 1).
pub fn npy_bytes(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Pad so that magic + version + length + header is a multiple of 64, ending in a newline.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes float32 arrays as an uncompressed `.npz`, atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, &[usize], &[f32])]) -> Result<()> {
    let mut buffer = std::io::Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut buffer);
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        for (name, shape, data) in arrays {
            zip.start_file(format!("{name}.npy"), options)
                .map_err(|e| Error::format(path, e.to_string()))?;
            zip.write_all(&npy_bytes(shape, data))
                .map_err(|e| Error::io(path, e))?;
        }
        zip.finish()
            .map_err(|e| Error::format(path, e.to_string()))?;
    }
    crate::files::write_atomic(path, &buffer.into_inner())
}

/// Reads maps from an `.npz` holding `q`, `cos`, `sin` and `width` (float32 or float64), each of shape
/// HxW, 1xHxW or 1x1xHxW, all the same.
pub fn load_maps(path: &Path) -> Result<Maps> {
    let mut arrays = read_npz(path)?;
    let mut take = |name: &str| -> Result<(usize, usize, Vec<f64>)> {
        let a = arrays.remove(name).ok_or_else(|| {
            Error::format(
                path,
                format!("no array {name:?} (expected q, cos, sin and width)"),
            )
        })?;
        let hw = match a.shape.as_slice() {
            [h, w] | [1, h, w] | [1, 1, h, w] => (*h, *w),
            other => {
                return Err(Error::format(
                    path,
                    format!("array {name:?} has shape {other:?}; expected HxW, 1xHxW or 1x1xHxW"),
                ))
            }
        };
        if a.data.iter().any(|v| !v.is_finite()) {
            return Err(Error::format(
                path,
                format!("array {name:?} holds NaN or infinite values"),
            ));
        }
        Ok((hw.0, hw.1, a.data))
    };
    let (h, w, q) = take("q")?;
    let mut rest = Vec::new();
    for name in ["cos", "sin", "width"] {
        let (mh, mw, data) = take(name)?;
        if (mh, mw) != (h, w) {
            return Err(Error::format(
                path,
                format!("array {name:?} is {mh}x{mw} but q is {h}x{w}"),
            ));
        }
        rest.push(data);
    }
    let opening = rest.pop().unwrap();
    let sin = rest.pop().unwrap();
    let cos = rest.pop().unwrap();
    Maps::new(h, w, q, cos, sin, opening)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip() {
        let data = [1.0f32, 2.5, -3.0, 4.0, 5.0, 6.0];
        let a = parse_npy(&npy_bytes(&[2, 3], &data)).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, data.map(f64::from).to_vec());
    }

    #[test]
    fn fortran_order_is_transposed() {
        // A 2x3 array [[1,2,3],[4,5,6]] stored column-major is 1,4,2,5,3,6.
        assert_eq!(
            fortran_to_c(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0], &[2, 3]),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
    }

    #[test]
    fn bad_arrays_say_why() {
        assert!(parse_npy(b"garbage").unwrap_err().contains("magic"));
        let mut b = npy_bytes(&[4, 4], &[0.0; 16]);
        b.truncate(b.len() - 8);
        assert!(parse_npy(&b).unwrap_err().contains("needs 64 bytes"));
    }

    #[test]
    fn hostile_shapes_are_refused_without_allocating() {
        // 2^32 x 2^32 overflows usize on multiplication; 2^20 x 2^20 is past the element limit.
        for shape in ["(4294967296, 4294967296)", "(1048576, 1048576)"] {
            let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend_from_slice(&(header.len() as u16).to_le_bytes());
            b.extend_from_slice(header.as_bytes());
            let e = parse_npy(&b).unwrap_err();
            assert!(e.contains("more than"), "{shape}: {e}");
        }
        // A header length past the end of the bytes.
        let mut b = b"\x93NUMPY\x02\x00".to_vec();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(parse_npy(&b).unwrap_err().contains("truncated"));
    }

    #[test]
    fn members_past_the_size_limit_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.npz");
        write_npz(&path, &[("q", &[64, 64], &[0.5; 64 * 64])]).unwrap();
        assert!(read_npz_within(&path, 1 << 20).is_ok());
        let e = read_npz_within(&path, 1000).unwrap_err().to_string();
        assert!(e.contains("big.npz") && e.contains("limit"), "{e}");
    }
}
