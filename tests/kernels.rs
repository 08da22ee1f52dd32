//! The whole networks on the fast CPU kernels against candle's own ops: the same maps, gradients and
//! running statistics, and the same bits on any number of threads. The kernels' own tests, op by op,
//! are in crates/cfra-kernels/tests/kernels.rs, whose helpers this file shares.

#[path = "../crates/cfra-kernels/tests/common/mod.rs"]
mod kernel_common;

use candle_core::{Device, Tensor, Var};
use cfra::input::Input;
use cfra::model::cfra as net;
use cfra::model::kernels::{Ctx, Kernels};
use cfra::model::Variant;
use kernel_common::{max_diff, random, FAST};

/// The gradients of mean(a^2) and of mean(b^2) agree for every trainable variable of `vars`: sums over
/// whole batches of float32 terms in different orders, so within 1% of the largest. `twin` names the
/// variable of `b`'s network (the same one where both paths ran on one network). A gradient the fast
/// path does not give (a bias before a batch norm) must be zero on candle's side, up to rounding.
fn assert_same_gradients(
    a: &Tensor,
    b: &Tensor,
    vars: &candle_nn::VarMap,
    twin: &dyn Fn(&str, &Var) -> Var,
    what: &str,
) {
    let ga = a.sqr().unwrap().mean_all().unwrap().backward().unwrap();
    let gb = b.sqr().unwrap().mean_all().unwrap().backward().unwrap();
    let largest = |t: &Tensor| {
        t.abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    for (name, v) in cfra::train::adam::trainable(vars) {
        let q = gb.get(twin(&name, &v).as_tensor()).unwrap();
        let scale = largest(q);
        let d = match ga.get(v.as_tensor()) {
            Some(p) => max_diff(p, q),
            None => scale,
        };
        assert!(
            d <= 1e-6 + 1e-2 * scale.max(1e-4),
            "{what}: gradient of {name} differs by {d} (largest {scale})"
        );
    }
}

#[test]
fn the_network_gives_the_same_maps_and_gradients_on_both_paths() {
    let config = net::CfraSettings::tiny();
    for variant in Variant::ALL {
        let (model, varmap) = net::build(&config, variant, Input::Rgb, 3, &Device::Cpu).unwrap();
        let x = random(&[2, 3, 112, 112], 8);
        for train in [false, true] {
            let ctx = |kernels| Ctx { train, kernels };
            let a = model.run(&x, ctx(Kernels::Fast)).unwrap();
            let b = model.run(&x, ctx(Kernels::Candle)).unwrap();
            let d = max_diff(&a, &b);
            assert!(d < 1e-4, "{variant:?} train={train}: maps differ by {d}");
            if train {
                let what = format!("{variant:?}");
                assert_same_gradients(&a, &b, &varmap, &|_, v| v.clone(), &what);
            }
        }
    }
}

/// GR-ConvNet's layers have a bias before each batch norm: in training the fast path leaves it out (the
/// normalisation removes it, its gradient is zero) and adds it to the running mean.
#[test]
fn gr_convnet_gives_the_same_maps_gradients_and_statistics_on_both_paths() {
    use cfra::model::grconvnet::{self, GrConvNetSettings};
    let config = GrConvNetSettings {
        input_channels: 4,
        channel_size: 8,
    };
    // Seeded (its authors' initialisation), so the comparison is the same every run; the twin has the
    // same weights, so the two paths' running statistics can be compared after a training pass.
    let build = || grconvnet::build(config, 64, 0.0, 11, &Device::Cpu).unwrap();
    let (model, varmap) = build();
    let (twin, twin_vars) = build();
    let x = random(&[2, 4, 64, 64], 31);
    for train in [false, true] {
        let ctx = |kernels| Ctx { train, kernels };
        let a = model.run(&x, ctx(Kernels::Fast)).unwrap();
        let b = twin.run(&x, ctx(Kernels::Candle)).unwrap();
        assert_eq!(a.dims(), &[2, 4, 64, 64]);
        let d = max_diff(&a, &b);
        assert!(d < 1e-4, "train={train}: maps differ by {d}");
        if !train {
            continue;
        }
        let twins = twin_vars.data().lock().unwrap().clone();
        assert_same_gradients(
            &a,
            &b,
            &varmap,
            &|name, _| twins[name].clone(),
            "GR-ConvNet",
        );
        let vars = varmap.data().lock().unwrap().clone();
        let mut compared = 0;
        for (name, v) in vars.iter().filter(|(n, _)| n.contains("running_")) {
            let d = max_diff(v.as_tensor(), twins[name].as_tensor());
            assert!(d < 1e-4, "{name} differs by {d} after a training pass");
            compared += 1;
        }
        assert_eq!(
            compared,
            2 * 15,
            "running mean and variance of 15 batch norms"
        );
    }
}

#[test]
fn gg_cnn_and_gg_cnn2_give_the_same_maps_and_gradients_on_both_paths() {
    use cfra::model::{ggcnn, Arch};
    let (one, one_vars) = ggcnn::build(Arch::GgCnn, 1, 96, 5, &Device::Cpu).unwrap();
    let (two, two_vars) = ggcnn::build(Arch::GgCnn2, 1, 96, 6, &Device::Cpu).unwrap();
    let x = random(&[2, 1, 96, 96], 41);
    /// A network's name, its forward pass in a context, and its variables.
    type Net<'a> = (&'a str, &'a dyn Fn(Ctx) -> Tensor, &'a candle_nn::VarMap);
    let nets: [Net; 2] = [
        ("GG-CNN", &|ctx| one.run(&x, ctx).unwrap(), &one_vars),
        ("GG-CNN2", &|ctx| two.run(&x, ctx).unwrap(), &two_vars),
    ];
    for ((what, run, varmap), train) in nets.iter().flat_map(|n| [(n, false), (n, true)]) {
        let ctx = |kernels| Ctx { train, kernels };
        let a = run(ctx(Kernels::Fast));
        let b = run(ctx(Kernels::Candle));
        assert_eq!(a.dims(), &[2, 4, 96, 96]);
        let d = max_diff(&a, &b);
        assert!(d < 1e-4, "{what} train={train}: maps differ by {d}");
        if !train {
            continue;
        }
        assert_same_gradients(&a, &b, varmap, &|_, v| v.clone(), what);
    }
    // Their layers give back only a multiple of 12 (GG-CNN) or 4 (GG-CNN2).
    assert!(ggcnn::build(Arch::GgCnn, 1, 224, 5, &Device::Cpu).is_err());
    assert!(ggcnn::build(Arch::GgCnn2, 1, 226, 5, &Device::Cpu).is_err());
}

/// The fast path's maps and gradients do not depend on the pool's size, to the last bit: a
/// reproduction's stages train with whatever threads their job has (`--jobs 2` gives each one thread
/// of two), and their numbers must equal a serial run's.
#[test]
fn the_fast_path_gives_the_same_bits_on_one_and_three_threads() {
    let config = net::CfraSettings::tiny();
    let (model, varmap) = net::build(&config, Variant::Full, Input::Rgb, 3, &Device::Cpu).unwrap();
    let x = random(&[2, 3, 112, 112], 9);
    let bits = |t: &Tensor| -> Vec<u32> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.into_iter().map(f32::to_bits).collect()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let y = model.run(&x, FAST).unwrap();
            let grads = y.sqr().unwrap().mean_all().unwrap().backward().unwrap();
            let mut all = vec![bits(&y)];
            for (_, v) in cfra::train::adam::trainable(&varmap) {
                all.push(bits(grads.get(v.as_tensor()).expect("a gradient")));
            }
            all
        })
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(one.len(), three.len());
    for (i, (a, b)) in one.iter().zip(&three).enumerate() {
        assert!(a == b, "tensor {i} differs between 1 and 3 threads");
    }
}
