//! `cfra import`: PyTorch files read without running them. The published GR-ConvNet weights in
//! `../shared/models` (a legacy-format whole-module pickle) give the parameter count its authors printed
//! (`arch.txt`: 479,156) and, where torch is installed, exactly the tensors `torch.load` gives, in both of
//! PyTorch's formats; hand-built files check the zip reader and the refusals on a fresh clone.

mod common;

use common::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

fn shared_model() -> Option<PathBuf> {
    let dir = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16")?;
    Some(dir.join("epoch_30_iou_0.97"))
}

/// Runs `cfra import FILE -o OUT --overwrite` with `extra` flags.
fn import(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "import",
        file.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--overwrite",
    ];
    args.extend_from_slice(extra);
    cfra(&args)
}

fn import_json(file: &Path, out: &Path) -> serde_json::Value {
    let o = import(file, out, &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&stdout(&o)).unwrap()
}

#[test]
fn published_grconvnet_weights_read_as_their_authors_count_them() {
    let Some(model) = shared_model() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gr.safetensors");
    let v = import_json(&model, &out);
    assert_eq!(v["format"], "legacy");
    assert_eq!(
        v["classes"][""],
        "inference.models.grconvnet3.GenerativeResnet"
    );
    let tensors = v["tensors"].as_object().unwrap();
    assert_eq!(tensors["conv1.weight"], serde_json::json!([16, 4, 9, 9]));
    let trainable: u64 = tensors
        .iter()
        .filter(|(k, _)| {
            !(k.ends_with("running_mean")
                || k.ends_with("running_var")
                || k.ends_with("num_batches_tracked"))
        })
        .map(|(_, s)| {
            s.as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap())
                .product::<u64>()
        })
        .sum();
    // arch.txt beside the weights, the authors' torchsummary table: "Trainable params: 479,156".
    assert_eq!(trainable, 479_156);

    if !python_has("torch, safetensors") {
        return;
    }
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/torch/import_check.py");
    let run = |file: &Path, ours: &Path, resave: bool| {
        let mut c = Command::new("python3");
        c.arg(&check).arg(file).arg(ours);
        if resave {
            c.arg("--resave").arg(dir.path());
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&model, &out, true);
    for name in ["zip", "legacy"] {
        let file = dir.path().join(format!("{name}.pt"));
        let ours = dir.path().join(format!("{name}.safetensors"));
        let v = import_json(&file, &ours);
        assert_eq!(v["format"], name);
        assert_eq!(v["tensors"].as_object().unwrap().len(), tensors.len());
        run(&file, &ours, false);
    }
}

/// A protocol-2 pickle of {"w": a 2x2 float tensor over storage "0", read transposed}, as PyTorch's zip
/// format writes a state dict (assembled by hand from the pickle opcodes).
fn state_dict_pickle() -> Vec<u8> {
    let mut p = vec![0x80, 2, b'}', b'(', b'X', 1, 0, 0, 0, b'w'];
    p.extend(b"ctorch._utils\n_rebuild_tensor_v2\n(");
    p.extend(b"(X\x07\x00\x00\x00storagectorch\nFloatStorage\nX\x01\x00\x00\x000X\x03\x00\x00\x00cpuK\x04tQ");
    p.extend(b"K\x00K\x02K\x02\x86K\x01K\x02\x86\x89ccollections\nOrderedDict\n)Rt");
    p.extend(b"Ru.");
    p
}

/// The storage of `state_dict_pickle`: 1, 2, 3, 4 as little-endian f32.
fn storage_bytes() -> Vec<u8> {
    [1f32, 2., 3., 4.]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

fn write_zip(path: &Path, pickle: &[u8], storage: &[u8]) {
    let mut z = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts: zip::write::SimpleFileOptions = Default::default();
    z.start_file("archive/data.pkl", opts).unwrap();
    z.write_all(pickle).unwrap();
    z.start_file("archive/data/0", opts).unwrap();
    z.write_all(storage).unwrap();
    z.finish().unwrap();
}

#[test]
fn a_zip_state_dict_reads_with_its_strides() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sd.pt");
    let storage = storage_bytes();
    write_zip(&file, &state_dict_pickle(), &storage);
    let out = dir.path().join("sd.safetensors");
    let v = import_json(&file, &out);
    assert_eq!(v["format"], "zip");
    assert_eq!(v["tensors"]["w"], serde_json::json!([2, 2]));
    let t = candle_core::safetensors::load(&out, &candle_core::Device::Cpu).unwrap();
    let w = t["w"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
    // Strides (1, 2): the storage read column by column.
    assert_eq!(w, [1., 3., 2., 4.]);

    // A storage shorter than the tensor needs is refused, naming the file.
    write_zip(&file, &state_dict_pickle(), &storage[..8]);
    let o = import(&file, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("sd.pt"), "{}", stderr(&o));
}

#[test]
fn malicious_truncated_and_foreign_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.safetensors");
    let cases: [(&str, Vec<u8>, &str); 4] = [
        // The classic: os.system("echo pwned") through REDUCE.
        (
            "evil.pt",
            b"\x80\x02cos\nsystem\nX\x0a\x00\x00\x00echo pwned\x85R.".to_vec(),
            "os.system",
        ),
        (
            "eval.pt",
            b"\x80\x02cbuiltins\neval\nX\x01\x00\x00\x001\x85R.".to_vec(),
            "builtins.eval",
        ),
        ("cut.pt", state_dict_pickle()[..40].to_vec(), "truncated"),
        (
            "text.pt",
            b"hello, not a checkpoint\n".to_vec(),
            "not a PyTorch file",
        ),
    ];
    for (name, bytes, needle) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).unwrap();
        let o = cfra(&[
            "import",
            path.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
        assert!(!out.exists(), "{name}: an output was written");
    }
    // The evil pickle inside a zip archive is refused the same way.
    let path = dir.path().join("evil.zip.pt");
    write_zip(&path, b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00idR.", b"");
    let o = cfra(&[
        "import",
        path.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(stderr(&o).contains("os.system"), "{}", stderr(&o));
    // An existing output is not replaced without --overwrite.
    std::fs::write(&out, b"mine").unwrap();
    let file = dir.path().join("sd.pt");
    let storage = storage_bytes();
    write_zip(&file, &state_dict_pickle(), &storage);
    let o = cfra(&[
        "import",
        file.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), b"mine");
}
