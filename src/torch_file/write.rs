//! Writing `torch.save(tensor)` files for one float32 tensor, in the zip format PyTorch 1.6 and later
//! write: records `NAME/data.pkl` (protocol 2, the opcodes `torch.save` emits: a `_rebuild_tensor_v2`
//! call on a persistent storage id), `NAME/.format_version`, `NAME/.storage_alignment`,
//! `NAME/byteorder`, `NAME/data/0` (the little-endian values), `NAME/version` and
//! `NAME/.data/serialization_id`, stored uncompressed with each record's data aligned to 64 bytes, in
//! the order PyTorch writes them. `cfra synth --layout grasp-anything` writes its labels with it, and
//! `torch.load` reads them (tests/datasets_newer.rs checks it where torch is installed).

use std::io::Write;

/// The pickle `torch.save` writes for a contiguous float32 tensor of `shape` in storage `"0"`.
fn tensor_pickle(shape: &[usize]) -> Vec<u8> {
    let mut p = vec![0x80, 2];
    let mut memo = 0u8;
    let mut put = |p: &mut Vec<u8>| {
        p.extend([b'q', memo]);
        memo = memo.wrapping_add(1);
    };
    let global = |p: &mut Vec<u8>, module: &str, name: &str| {
        p.push(b'c');
        p.extend(format!("{module}\n{name}\n").bytes());
    };
    let unicode = |p: &mut Vec<u8>, s: &str| {
        p.push(b'X');
        p.extend((s.len() as u32).to_le_bytes());
        p.extend(s.bytes());
    };
    let int = |p: &mut Vec<u8>, v: usize| match v {
        0..=0xff => p.extend([b'K', v as u8]),
        0x100..=0xffff => {
            p.push(b'M');
            p.extend((v as u16).to_le_bytes());
        }
        _ => {
            p.push(b'J');
            p.extend((v as i32).to_le_bytes());
        }
    };
    let tuple = |p: &mut Vec<u8>, items: &[usize]| match items.len() {
        0 => p.push(b')'),
        n @ 1..=3 => {
            for &v in items {
                int(p, v);
            }
            p.push([0x85, 0x86, 0x87][n - 1]);
        }
        _ => {
            p.push(b'(');
            for &v in items {
                int(p, v);
            }
            p.push(b't');
        }
    };
    let numel: usize = shape.iter().product();
    let mut stride = vec![1usize; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        stride[d] = stride[d + 1] * shape[d + 1];
    }
    global(&mut p, "torch._utils", "_rebuild_tensor_v2");
    put(&mut p);
    p.extend(b"((");
    unicode(&mut p, "storage");
    put(&mut p);
    global(&mut p, "torch", "FloatStorage");
    put(&mut p);
    unicode(&mut p, "0");
    put(&mut p);
    unicode(&mut p, "cpu");
    put(&mut p);
    int(&mut p, numel);
    p.push(b't');
    put(&mut p);
    p.push(b'Q');
    int(&mut p, 0);
    tuple(&mut p, shape);
    put(&mut p);
    tuple(&mut p, &stride);
    put(&mut p);
    p.push(0x89);
    global(&mut p, "collections", "OrderedDict");
    put(&mut p);
    p.extend(b")R");
    put(&mut p);
    p.push(b't');
    put(&mut p);
    p.push(b'R');
    put(&mut p);
    p.push(b'.');
    p
}

/// The bytes of a `torch.save`d float32 tensor of `shape` holding `values` (row-major); `name` is the
/// archive's folder (PyTorch uses the file's stem) and `serial` its 40-digit serialization id's seed.
pub fn tensor_file_bytes(name: &str, shape: &[usize], values: &[f32], serial: u64) -> Vec<u8> {
    debug_assert_eq!(shape.iter().product::<usize>(), values.len());
    let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let serial_id = format!("{serial:020}{:020}", serial.rotate_left(17) % 10u64.pow(19));
    let records: [(&str, &[u8]); 7] = [
        ("data.pkl", &tensor_pickle(shape)),
        (".format_version", b"1"),
        (".storage_alignment", b"64"),
        ("byteorder", b"little"),
        ("data/0", &data),
        ("version", b"3\n"),
        (".data/serialization_id", serial_id.as_bytes()),
    ];
    let mut out = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .with_alignment(64)
        .last_modified_time(zip::DateTime::default());
    for (record, bytes) in records {
        out.start_file(format!("{name}/{record}"), options)
            .and_then(|()| out.write_all(bytes).map_err(Into::into))
            .expect("writing to memory");
    }
    out.finish().expect("writing to memory").into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_written_tensor_reads_back() {
        let values = [
            0.17622f32, 348.05, 177.32, 165.32, 37.644, 173.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0,
        ];
        let bytes = tensor_file_bytes("abc_1", &[2, 6], &values, 7);
        let t = super::super::read_lone_tensor(Path::new("abc_1.pt"), &bytes).unwrap();
        assert_eq!(t.shape, vec![2, 6]);
        let back: Vec<f32> = t.values.iter().map(|&v| v as f32).collect();
        assert_eq!(back, values);
        let empty = tensor_file_bytes("e", &[0, 6], &[], 1);
        let t = super::super::read_lone_tensor(Path::new("e.pt"), &empty).unwrap();
        assert_eq!((t.shape, t.values.len()), (vec![0, 6], 0));
    }
}
