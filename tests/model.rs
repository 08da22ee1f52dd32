//! The network: shapes of every variant and input, gradient flow to every parameter, checkpoint round
//! trip, and (in `tests/training.rs`) learning, resuming and evaluation on synthetic data.

use candle_core::{DType, Device, Tensor};
use cfra::input::Input;
use cfra::loader::checkpoint;
use cfra::model::cfra as net;
use cfra::model::{CfraSettings, Variant};
use cfra::train::adam;

#[test]
fn every_variant_and_input_gives_four_maps_of_the_input_size() {
    let dev = Device::Cpu;
    let cfg = CfraSettings {
        input_size: 64,
        ..CfraSettings::tiny()
    };
    for variant in Variant::ALL {
        for input in [Input::Rgb, Input::Depth, Input::Rgbd] {
            let (net, _) = net::build(&cfg, variant, input, 1, &dev).unwrap();
            let x = Tensor::zeros((2, input.channels(), 64, 64), DType::F32, &dev).unwrap();
            let y = net.forward_t(&x, false).unwrap();
            assert_eq!(y.dims(), &[2, 4, 64, 64], "{variant:?} {input:?}");
        }
    }
}

#[test]
fn every_parameter_gets_a_finite_nonzero_gradient() {
    let dev = Device::Cpu;
    let cfg = CfraSettings {
        input_size: 64,
        ..CfraSettings::tiny()
    };
    for variant in Variant::ALL {
        let (net, varmap) = net::build(&cfg, variant, Input::Rgb, 3, &dev).unwrap();
        let x = Tensor::randn(0f32, 1f32, (2, 3, 64, 64), &dev).unwrap();
        let target = Tensor::randn(0f32, 0.5f32, (2, 4, 64, 64), &dev).unwrap();
        let y = net.forward_t(&x, true).unwrap();
        let (loss, _) = net::train_loss(&y, &target).unwrap();
        let grads = loss.backward().unwrap();
        for (name, var) in adam::trainable(&varmap) {
            let g = grads
                .get(var.as_tensor())
                .unwrap_or_else(|| panic!("{variant:?}: no gradient for {name}"));
            let values: Vec<f32> = g.flatten_all().unwrap().to_vec1().unwrap();
            assert!(
                values.iter().all(|v| v.is_finite()),
                "{variant:?} {name}: non-finite gradient"
            );
            assert!(
                values.iter().any(|v| *v != 0.0),
                "{variant:?} {name}: zero gradient"
            );
        }
    }
}

#[test]
fn deterministic_initialisation_and_checkpoint_round_trip() {
    let dev = Device::Cpu;
    let cfg = CfraSettings {
        input_size: 64,
        ..CfraSettings::tiny()
    };
    let x = Tensor::randn(0f32, 1f32, (1, 3, 64, 64), &dev).unwrap();
    let (a, va) = net::build(&cfg, Variant::Full, Input::Rgb, 9, &dev).unwrap();
    let (b, _) = net::build(&cfg, Variant::Full, Input::Rgb, 9, &dev).unwrap();
    let ya = a.forward_t(&x, false).unwrap();
    let yb = b.forward_t(&x, false).unwrap();
    assert_eq!(
        ya.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        yb.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    candle_core::safetensors::save(&checkpoint::weights(&va), &path).unwrap();
    let (c, vc) = net::build(&cfg, Variant::Full, Input::Rgb, 10, &dev).unwrap();
    checkpoint::load_into(&vc, &path, &dev).unwrap();
    let yc = c.forward_t(&x, false).unwrap();
    assert_eq!(
        ya.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        yc.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    // Keys are the vb.pp paths.
    let keys: Vec<String> = checkpoint::weights(&va).into_keys().collect();
    for k in [
        "cf.coarse1.conv.weight",
        "ra.attention.mk.weight",
        "heads.q.bias",
        "fr0.b1_conv.bn.running_var",
    ] {
        assert!(keys.iter().any(|x| x == k), "{k} missing from {keys:?}");
    }
}
