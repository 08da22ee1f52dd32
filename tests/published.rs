//! Weights as GG-CNN's and GG-CNN2's authors publish them (a state dict in the zip format, a whole
//! pickled module in the legacy format, an `nn.DataParallel` state dict inside a dict), written by the
//! PyTorch twin (tools/torch/publish.py): read without a sidecar, recognised by their names and
//! shapes, and giving the twin's maps. Skips when python3 with torch and numpy is not installed.

mod common;

use candle_core::{Device, Tensor};
use cfra::loader::published;
use cfra::model::Arch;
use common::*;
use std::path::Path;
use std::process::Command;

const SIZE: usize = 48;

fn publish(arch: Arch, channels: usize, input: &Path, out: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/torch/publish.py");
    let o = Command::new("python3")
        .arg(script)
        .args([arch.name(), &channels.to_string(), "7"])
        .arg(input)
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn published_ggcnn_weights_are_recognised_and_give_their_authors_maps() {
    if !python_has("torch, numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dev = Device::Cpu;
    for (arch, channels) in [(Arch::GgCnn, 1), (Arch::GgCnn2, 1), (Arch::GgCnn, 4)] {
        let n = 2 * channels * SIZE * SIZE;
        let values: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let input = dir.path().join("x.npz");
        cfra::npz::write_npz(&input, &[("x", &[2, channels, SIZE, SIZE], &values)]).unwrap();
        let x = Tensor::from_vec(values, (2, channels, SIZE, SIZE), &dev).unwrap();
        let out = dir.path().join(format!("{}-{channels}", arch.name()));
        publish(arch, channels, &input, &out);
        let theirs = cfra::npz::read_npz(&out.join("maps.npz")).unwrap()["y"]
            .data
            .clone();
        for file in ["state_dict.pt", "module.pt", "parallel.pt"] {
            let p = published::load(&out.join(file), None, Some(SIZE), &dev).unwrap();
            assert_eq!(p.net.arch(), arch, "{file}");
            assert_eq!(p.net.input().channels(), channels, "{file}");
            let ours = p.net.infer_maps(&x).unwrap();
            let ours = ours.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(ours.len(), theirs.len());
            let diff = ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| (a - *b as f32).abs())
                .fold(0.0, f32::max);
            assert!(
                diff < 1e-4,
                "{} {file}: maps differ by {diff}",
                arch.title()
            );
        }
    }
    // The CLI: `import` names the network and writes our names; `--arch` that the weights contradict,
    // and a size GG-CNN's layers cannot take, are refused naming the file.
    let out = dir.path().join("ggcnn-1");
    let module = out.join("parallel.pt");
    let st = dir.path().join("gg.safetensors");
    let o = cfra(&[
        "import",
        module.to_str().unwrap(),
        "-o",
        st.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["arch"], "ggcnn");
    assert_eq!(v["input_channels"], 1);
    assert!(v["tensors"].get("conv1.weight").is_some(), "{v}");
    let p = published::load(&st, Some(Arch::GgCnn), None, &dev).unwrap();
    assert_eq!(p.net.input_size(), 300, "GG-CNN's authors' size by default");
    let e = published::load(&st, Some(Arch::GrConvNet), None, &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("gg.safetensors") && e.contains("GG-CNN's"),
        "{e}"
    );
    let e = published::load(&st, None, Some(224), &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("multiple of 12"), "{e}");
    // `eval --model` takes the authors' file as it is, as a depth network at 300.
    let (ds, split) = synth_with_split(dir.path(), 8, &[]);
    let model = out.join("module.pt");
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--model", model.to_str().unwrap(), "--dataset", &ds];
        args.extend_from_slice(extra);
        cfra(&args)
    };
    let o = eval(&["--split", &split, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["model"]["arch"], "ggcnn", "{v}");
    assert_eq!(v["model"]["input"], "depth", "{v}");
    assert_eq!(v["images"], 2, "{v}");
    let o = eval(&["--input", "rgb"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--input rgb"), "{}", stderr(&o));
}
