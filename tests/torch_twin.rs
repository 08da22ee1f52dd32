//! The PyTorch twins (`cfra.torch.models`, python/cfra/torch/models, run by tools/torch/maps.py) against
//! the Candle networks: the same checkpoint gives the same maps on both sides, and weights written back
//! by PyTorch load here and give them again. Skips when python3 with torch and safetensors is not installed.

mod common;

use candle_core::{Device, Tensor};
use cfra::input::Input;
use cfra::loader::checkpoint::{self, Sidecar};
use cfra::model::cfra as net;
use cfra::model::{CfraSettings, FrLayout, Variant};
use common::python_has;
use std::path::Path;
use std::process::Command;

fn sidecar(config: &CfraSettings, variant: Variant, input: Input) -> Sidecar {
    let network = cfra::model::NetworkSettings {
        arch: cfra::model::Arch::Cfra,
        config: config.clone(),
        variant,
        input,
        channel_size: None,
        dropout: None,
    };
    Sidecar::untrained(network, cfra::protocol::Protocol::GrConvNet)
}

fn maps_of_python(dir: &Path, stem: &str, input: &Path, resave: &Path) -> Vec<f32> {
    let out = dir.join(format!("{stem}.maps.npz"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/torch/maps.py");
    let ckpt = dir.join(format!("{stem}.safetensors"));
    let o = Command::new("python3")
        .arg(&script)
        .arg(&ckpt)
        .arg(input)
        .arg(&out)
        .arg("--resave")
        .arg(resave)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let arrays = cfra::npz::read_npz(&out).unwrap();
    arrays["y"].data.iter().map(|&v| v as f32).collect()
}

/// The network's inference maps of `x`, flattened.
fn maps(net: &dyn cfra::model::GraspNet, x: &Tensor) -> Vec<f32> {
    let y = net.infer_maps(x).unwrap();
    y.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn pytorch_twin_gives_the_same_maps_both_ways() {
    if !python_has("torch, safetensors, numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dev = Device::Cpu;
    // Every variant with the paper's FR (Eq. 5), and the full model with the first releases' layout.
    let cases = Variant::ALL
        .into_iter()
        .map(|v| (v, FrLayout::Eq5))
        .chain([(Variant::Full, FrLayout::SeparablePair)]);
    for (k, (variant, fr)) in cases.enumerate() {
        let config = CfraSettings {
            fr,
            ..CfraSettings::tiny()
        };
        let s = config.input_size;
        let input = if k == 3 { Input::Rgbd } else { Input::Rgb };
        let (model, varmap) = net::build(&config, variant, input, 11 + k as u64, &dev).unwrap();
        let c = input.channels();
        let x = Tensor::randn(0f32, 1f32, (2, c, s, s), &dev).unwrap();
        // A few training-mode passes give the batch norms non-trivial running statistics.
        for _ in 0..3 {
            model.forward_t(&(&x * 1.5).unwrap(), true).unwrap();
        }
        let stem = &format!("{}-{}", variant.name(), fr.name());
        checkpoint::save(
            dir.path(),
            stem,
            &varmap,
            &Default::default(),
            &sidecar(&config, variant, input),
        )
        .unwrap();
        let input_path = dir.path().join(format!("{stem}.input.npz"));
        let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        cfra::npz::write_npz(&input_path, &[("x", &[2, c, s, s], &xs)]).unwrap();
        let resaved = dir.path().join(format!("{stem}-torch.safetensors"));
        let theirs = maps_of_python(dir.path(), stem, &input_path, &resaved);
        let ours = maps(&model, &x);
        let d = max_diff(&ours, &theirs);
        assert!(
            d <= 1e-4,
            "{variant:?} {fr:?}: Candle and PyTorch maps differ by {d}"
        );

        // The weights as PyTorch wrote them, loaded here.
        std::fs::copy(
            dir.path().join(format!("{stem}.json")),
            dir.path().join(format!("{stem}-torch.json")),
        )
        .unwrap();
        let (back, _, _) = checkpoint::load_model(&resaved, &dev).unwrap();
        let again = maps(back.as_ref(), &x);
        assert!(
            max_diff(&again, &ours) <= 1e-6,
            "{variant:?}: resaved weights differ"
        );
    }
}

#[test]
fn gr_convnet_twin_gives_the_same_maps_both_ways() {
    if !python_has("torch, safetensors, numpy") {
        return;
    }
    use cfra::model::{Arch, NetworkSettings};
    let dir = tempfile::tempdir().unwrap();
    let dev = Device::Cpu;
    for (k, input) in [Input::Rgbd, Input::Rgb, Input::Depth]
        .into_iter()
        .enumerate()
    {
        let config = CfraSettings {
            input_size: 64,
            ..CfraSettings::tiny()
        };
        let spec = NetworkSettings {
            arch: Arch::GrConvNet,
            config: config.clone(),
            variant: Variant::Full,
            input,
            channel_size: Some(8),
            dropout: Some(0.1),
        };
        let (model, varmap) = spec.build(21 + k as u64, &dev).unwrap();
        let c = input.channels();
        let x = Tensor::randn(0f32, 1f32, (2, c, 64, 64), &dev).unwrap();
        // Training-mode passes (dropout on) give the batch norms non-trivial running statistics.
        for step in 0..3 {
            model.train_maps(&(&x * 1.5).unwrap(), step).unwrap();
        }
        let stem = &format!("grconvnet-{}", input.name());
        let side = Sidecar {
            network: spec.clone(),
            ..sidecar(&config, Variant::Full, input)
        };
        checkpoint::save(dir.path(), stem, &varmap, &Default::default(), &side).unwrap();
        let input_path = dir.path().join(format!("{stem}.input.npz"));
        let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        cfra::npz::write_npz(&input_path, &[("x", &[2, c, 64, 64], &xs)]).unwrap();
        let resaved = dir.path().join(format!("{stem}-torch.safetensors"));
        let theirs = maps_of_python(dir.path(), stem, &input_path, &resaved);
        let ours = maps(model.as_ref(), &x);
        let d = max_diff(&ours, &theirs);
        assert!(
            d <= 1e-4,
            "{input:?}: Candle and PyTorch maps differ by {d}"
        );
        std::fs::copy(
            dir.path().join(format!("{stem}.json")),
            dir.path().join(format!("{stem}-torch.json")),
        )
        .unwrap();
        let (back, _, _) = checkpoint::load_model(&resaved, &dev).unwrap();
        assert!(max_diff(&maps(back.as_ref(), &x), &ours) <= 1e-6);
    }
}

#[test]
fn gg_cnn_twins_give_the_same_maps() {
    if !python_has("torch, safetensors, numpy") {
        return;
    }
    use cfra::model::{Arch, NetworkSettings};
    let dir = tempfile::tempdir().unwrap();
    let dev = Device::Cpu;
    let config = CfraSettings {
        input_size: 96,
        ..CfraSettings::tiny()
    };
    for arch in [Arch::GgCnn, Arch::GgCnn2] {
        let spec = NetworkSettings {
            arch,
            config: config.clone(),
            variant: Variant::Full,
            input: Input::Depth,
            channel_size: None,
            dropout: None,
        };
        let (model, varmap) = spec.build(31, &dev).unwrap();
        let x = Tensor::randn(0f32, 1f32, (2, 1, 96, 96), &dev).unwrap();
        let side = Sidecar {
            network: spec.clone(),
            ..sidecar(&config, Variant::Full, Input::Depth)
        };
        let stem = arch.name();
        checkpoint::save(dir.path(), stem, &varmap, &Default::default(), &side).unwrap();
        let input_path = dir.path().join(format!("{stem}.input.npz"));
        let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        cfra::npz::write_npz(&input_path, &[("x", &[2, 1, 96, 96], &xs)]).unwrap();
        let resaved = dir.path().join(format!("{stem}-torch.safetensors"));
        let theirs = maps_of_python(dir.path(), stem, &input_path, &resaved);
        let ours = maps(model.as_ref(), &x);
        let d = max_diff(&ours, &theirs);
        assert!(d <= 1e-4, "{arch}: Candle and PyTorch maps differ by {d}");
    }
}
