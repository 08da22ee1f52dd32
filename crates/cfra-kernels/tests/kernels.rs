//! The fast CPU kernels against candle's own ops (the reference path): forward values and gradients,
//! plus finite differences of the fast ops themselves, on small shapes, on every vector path the CPU
//! has. The whole networks both ways are the `cfra` crate's tests (its tests/kernels.rs).

mod common;

use candle_core::{Device, Tensor, Var};
use candle_nn::{BatchNorm, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use cfra_kernels::{self as kernels, Ctx, Kernels};
use common::*;

#[test]
fn convolutions_match_candle_and_finite_differences() {
    // (cin, cout, k, stride, pad, dilation, groups, h, w)
    let cases = [
        (3, 4, 3, 1, 1, 1, 1, 7, 7),
        (3, 5, 9, 1, 4, 1, 1, 12, 12),
        (4, 6, 7, 2, 3, 1, 1, 11, 11),
        (4, 4, 4, 2, 1, 1, 1, 8, 8),
        (5, 3, 1, 1, 0, 1, 1, 6, 5),
        (4, 4, 3, 1, 2, 2, 1, 9, 9),
        (6, 6, 3, 1, 1, 1, 6, 8, 8),
        (6, 6, 3, 2, 1, 1, 6, 9, 9),
        (4, 6, 3, 1, 1, 1, 2, 6, 6),
        // Kernel smaller than the stride: input phases no tap reaches get a zero gradient.
        (3, 4, 1, 2, 0, 1, 1, 7, 7),
        // Rows 16 wide: tall kernels take the banded product (forward and input gradient), a
        // dilated one does not.
        (3, 5, 9, 1, 4, 1, 1, 10, 16),
        (4, 3, 5, 1, 1, 1, 1, 9, 32),
        (9, 4, 5, 1, 4, 2, 1, 12, 16),
        // 3x3 with 16 channels or more: Winograd's F(4x4, 3x3), forward and input gradient, on sides
        // that are not whole tiles.
        (16, 18, 3, 1, 1, 1, 1, 9, 11),
    ];
    for (i, &(cin, cout, k, stride, pad, dil, groups, h, w)) in cases.iter().enumerate() {
        let x = var(&[2, cin, h, w], i as u64);
        let wt = var(&[cout, cin / groups, k, k], 100 + i as u64);
        let b = var(&[cout], 200 + i as u64);
        let cfg = Conv2dConfig {
            padding: pad,
            stride,
            dilation: dil,
            groups,
            ..Default::default()
        };
        let f = |ctx: Ctx| {
            let layer = Conv2d::new(wt.as_tensor().clone(), Some(b.as_tensor().clone()), cfg);
            kernels::conv2d(&layer, x.as_tensor(), ctx).unwrap()
        };
        let what = format!("conv case {i}");
        compare(&f, &[&x, &wt, &b], &what);
        finite_differences(&f, &wt, &what);
        finite_differences(&f, &x, &what);
    }
}

/// Each vector path of the Winograd layers against candle's convolution: outputs (plain and with an
/// epilogue) and input gradients, on shapes with partial tiles and output channels that do not fill the
/// product kernel's rows: F(4x4, 3x3) for the 3x3 layers, F(3x3, 3x3) on 3x3 sub-kernels for the
/// larger ones (kernels that are not a multiple of 3, padding other than half the kernel).
#[test]
fn winograd_layers_match_candle_on_every_path() {
    // (batch, cin, cout, kernel, padding, h, w)
    for (i, &case) in [
        (2, 16, 16, 3, 1, 8, 8),
        (2, 16, 23, 3, 1, 13, 10),
        (1, 33, 17, 3, 1, 5, 7),
        (3, 64, 64, 3, 1, 14, 14),
        (1, 70, 64, 3, 1, 9, 75),
        (2, 64, 65, 3, 1, 13, 10),
        (2, 32, 40, 3, 1, 11, 9),
        (2, 16, 16, 9, 4, 17, 19),
        (1, 16, 16, 9, 4, 12, 25),
        (2, 18, 17, 5, 2, 11, 9),
        (1, 16, 20, 7, 1, 10, 13),
        (1, 20, 16, 9, 0, 20, 14),
        (1, 16, 32, 6, 3, 9, 8),
    ]
    .iter()
    .enumerate()
    {
        winograd_case(i, case, 1);
    }
}

#[test]
fn strided_winograd_layers_match_candle_on_every_path() {
    // Stride 2 through the input's phases: F(3x3, 4x4) for 7x7 and 8x8 kernels, F(5x5, 2x2) for 3x3
    // and 4x4 ones; odd and even sides, partial tiles and blocks, paddings from 0 to 3, 4 input
    // channels (16 phase channels) and more; the weight gradients of the 7x7 and 8x8 ones with 32
    // phase and output channels.
    for (i, &case) in [
        (1, 16, 32, 7, 3, 20, 20),
        (2, 4, 16, 7, 3, 13, 11),
        (1, 5, 17, 8, 3, 18, 15),
        (1, 16, 16, 7, 0, 15, 16),
        (2, 6, 20, 7, 2, 9, 12),
        (1, 32, 64, 4, 1, 24, 24),
        (2, 4, 16, 4, 1, 13, 17),
        (1, 16, 24, 4, 0, 12, 11),
        (1, 8, 16, 3, 1, 15, 14),
        (1, 16, 18, 4, 3, 9, 10),
        (1, 16, 16, 4, 1, 12, 180),
        (2, 8, 40, 7, 3, 19, 23),
        (1, 9, 32, 8, 3, 18, 21),
    ]
    .iter()
    .enumerate()
    {
        winograd_case(100 + i, case, 2);
    }
}

/// One layer (batch, cin, cout, kernel, padding, h, w) at `stride` through `winograd` on every path
/// against candle's convolution: the forward pass, with the inference epilogue, the input gradient,
/// and (where `winograd` computes it) the weight gradient.
fn winograd_case(
    i: usize,
    (n, cin, cout, k, pad, h, w): (usize, usize, usize, usize, usize, usize, usize),
    stride: usize,
) {
    use cfra_kernels::conv::{winograd, ConvGeom, Epilogue};
    use cfra_kernels::simd::Path;
    let paths = Path::available();
    assert!(paths.contains(&Path::Portable));
    let x = var(&[n, cin, h, w], 300 + i as u64);
    let wt = var(&[cout, cin, k, k], 400 + i as u64);
    let y = x
        .as_tensor()
        .conv2d(wt.as_tensor(), pad, stride, 1, 1)
        .unwrap();
    // The input gradient: candle's backward at stride 1; at stride 2 (where its backward fails on odd
    // sides) its transposed convolution, one row and column longer than the input, cut to it.
    let probe = random(y.dims(), 500 + i as u64);
    let dx = match stride {
        1 => probed(&y, &probe).get(x.as_tensor()).unwrap().clone(),
        _ => probe
            .conv_transpose2d(wt.as_tensor(), pad, stride - 1, stride, 1)
            .unwrap()
            .narrow(2, 0, h)
            .unwrap()
            .narrow(3, 0, w)
            .unwrap(),
    };
    // The weight gradient: the input, batch and channels swapped, correlated with the output gradient
    // dilated by the stride (candle's backward fails at stride 2 on odd sides), cut to the kernel.
    let swap = |t: &Tensor| t.transpose(0, 1).unwrap().contiguous().unwrap();
    let dw = swap(
        &swap(x.as_tensor())
            .conv2d(&swap(&probe), pad, 1, stride, 1)
            .unwrap()
            .narrow(2, 0, k)
            .unwrap()
            .narrow(3, 0, k)
            .unwrap(),
    );
    // An inference epilogue for `t`'s channels: its scales and shifts, and `t` with it applied.
    let epilogue = |t: &Tensor| {
        let channels = t.dim(1).unwrap();
        let scale: Vec<f32> = (0..channels)
            .map(|c| 0.5 + c as f32 / channels as f32)
            .collect();
        let shift: Vec<f32> = (0..channels).map(|c| c as f32 / 7.0 - 1.0).collect();
        let st = |v: &[f32]| Tensor::from_slice(v, (1, channels, 1, 1), &Device::Cpu).unwrap();
        let applied = t
            .broadcast_mul(&st(&scale))
            .unwrap()
            .broadcast_add(&st(&shift))
            .unwrap()
            .relu()
            .unwrap();
        (scale, shift, applied)
    };
    let (scale, shift, y_ep) = epilogue(&y);
    let (scale_in, shift_in, dx_ep) = epilogue(&dx);
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let g = ConvGeom::new([n, cin, h, w], [cout, cin, k, k], stride, pad, 1, 1).unwrap();
    assert!(
        winograd::applies(&g)
            && winograd::input_grad_applies(&g)
            && winograd::weight_grad_applies(&g)
                == match stride {
                    1 => k == 3 && cin.min(cout) >= 32,
                    _ => k >= 7 && (4 * cin).min(cout) >= 32,
                },
        "case {i}"
    );
    let (xs, ws, ps) = (flat(x.as_tensor()), flat(wt.as_tensor()), flat(&probe));
    let close = |got: &[f32], want: &Tensor, what: &str| {
        let want = flat(want);
        let top = want.iter().fold(0f32, |m, v| m.max(v.abs()));
        let d = got
            .iter()
            .zip(&want)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            d < 1e-5 * (1.0 + top),
            "case {i} {what}: differs by {d} (scale {top})"
        );
    };
    for &path in &paths {
        let what = path.name();
        close(
            &winograd::forward(path, &g, &xs, &ws, None),
            &y,
            &format!("{what} forward"),
        );
        let ep = Epilogue {
            scale: Some(&scale),
            shift: &shift,
            relu: true,
        };
        close(
            &winograd::forward(path, &g, &xs, &ws, Some(ep)),
            &y_ep,
            &format!("{what} epilogue"),
        );
        close(
            &winograd::input_grad(path, &g, &ps, &ws, None),
            &dx,
            &format!("{what} input grad"),
        );
        let ep = Epilogue {
            scale: Some(&scale_in),
            shift: &shift_in,
            relu: true,
        };
        close(
            &winograd::input_grad(path, &g, &ps, &ws, Some(ep)),
            &dx_ep,
            &format!("{what} input grad, epilogue"),
        );
        if winograd::weight_grad_applies(&g) {
            close(
                &winograd::weight_grad(path, &g, &xs, &ps),
                &dw,
                &format!("{what} weight grad"),
            );
        }
    }
}

#[test]
fn transposed_convolution_matches_candle() {
    // (cin, cout, k, stride, pad, h, the weights' amplitude)
    for (i, &(cin, cout, k, stride, pad, h, amplitude)) in [
        (4, 3, 4, 2, 1, 5, 1.0),
        (3, 2, 3, 1, 1, 6, 1.0),
        (2, 3, 4, 2, 1, 7, 1.0),
        (3, 4, 9, 1, 4, 16, 1.0),
        // 16 channels and more: the Winograd sub-kernel path (forward and input gradient). Smaller
        // weights keep its outputs, sums of 1,296 products, at the scale the other cases' bound is for.
        (16, 17, 9, 1, 4, 11, 1.0 / 16.0),
    ]
    .iter()
    .enumerate()
    {
        let x = var(&[2, cin, h, h], 10 + i as u64);
        let wt =
            Var::from_tensor(&(random(&[cin, cout, k, k], 20 + i as u64) * amplitude).unwrap())
                .unwrap();
        let cfg = ConvTranspose2dConfig {
            padding: pad,
            stride,
            ..Default::default()
        };
        let f = |ctx: Ctx| {
            let layer = ConvTranspose2d::new(wt.as_tensor().clone(), None, cfg);
            kernels::conv_transpose2d(&layer, x.as_tensor(), ctx).unwrap()
        };
        let what = format!("transposed case {i}");
        compare(&f, &[&x, &wt], &what);
        finite_differences(&f, &wt, &what);
        finite_differences(&f, &x, &what);
    }
}

#[test]
fn convolution_and_batch_norm_match_candle_in_training_and_inference() {
    let x = var(&[3, 4, 6, 6], 1);
    let conv_w = var(&[5, 4, 3, 3], 6);
    let transposed_w = var(&[4, 5, 4, 4], 7);
    let gamma = var(&[5], 2);
    let beta = var(&[5], 3);
    let conv_cfg = Conv2dConfig {
        padding: 1,
        stride: 2,
        ..Default::default()
    };
    let transposed_cfg = ConvTranspose2dConfig {
        padding: 1,
        stride: 2,
        ..Default::default()
    };
    for (transposed, relu) in [(false, false), (false, true), (true, true)] {
        let make = || {
            let mean = Var::from_tensor(&(random(&[5], 4) * 0.1).unwrap()).unwrap();
            let var = Var::from_tensor(&(random(&[5], 5).abs().unwrap() + 0.5).unwrap()).unwrap();
            BatchNorm::new(
                5,
                mean.as_tensor().clone(),
                var.as_tensor().clone(),
                gamma.as_tensor().clone(),
                beta.as_tensor().clone(),
                1e-5,
            )
            .unwrap()
        };
        let (fast_bn, candle_bn) = (make(), make());
        let run = |ctx: Ctx, bn: &BatchNorm| {
            if transposed {
                let layer =
                    ConvTranspose2d::new(transposed_w.as_tensor().clone(), None, transposed_cfg);
                kernels::conv_transpose_bn(&layer, bn, relu, x.as_tensor(), ctx).unwrap()
            } else {
                let layer = Conv2d::new(conv_w.as_tensor().clone(), None, conv_cfg);
                kernels::conv_bn(&layer, bn, relu, x.as_tensor(), ctx).unwrap()
            }
        };
        let f = |ctx: Ctx| {
            let bn = if ctx.kernels == Kernels::Fast {
                &fast_bn
            } else {
                &candle_bn
            };
            run(ctx, bn)
        };
        let w = if transposed { &transposed_w } else { &conv_w };
        let what = format!("batch norm transposed={transposed} relu={relu}");
        compare(&f, &[&x, w, &gamma, &beta], &what);
        assert!(max_diff(fast_bn.running_mean(), candle_bn.running_mean()) < 1e-6);
        assert!(max_diff(fast_bn.running_var(), candle_bn.running_var()) < 1e-5);
        let infer = |kernels: Kernels, bn: &BatchNorm| {
            let ctx = Ctx {
                train: false,
                kernels,
            };
            run(ctx, bn)
        };
        let d = max_diff(
            &infer(Kernels::Fast, &fast_bn),
            &infer(Kernels::Candle, &candle_bn),
        );
        assert!(d < 1e-5, "{what}: inference differs by {d}");
        // Last, as each evaluation moves the fast path's running statistics; without the ReLU, whose
        // kinks a finite step of gamma crosses.
        if !relu {
            finite_differences(&f, &gamma, &what);
            finite_differences(&f, w, &what);
        }
    }
}

#[test]
fn fused_element_wise_ops_match_candle_and_finite_differences() {
    let dims = [2, 3, 5, 4];
    let (a, b, c) = (var(&dims, 21), var(&dims, 22), var(&dims, 23));
    let (la, lb) = (var(&[2, 3], 24), var(&[2, 3], 25));
    let add_relu = |ctx: Ctx| kernels::add_relu(a.as_tensor(), b.as_tensor(), ctx).unwrap();
    let add = |ctx: Ctx| kernels::add(a.as_tensor(), b.as_tensor(), ctx).unwrap();
    let merge =
        |ctx: Ctx| kernels::cf_merge(a.as_tensor(), b.as_tensor(), c.as_tensor(), ctx).unwrap();
    let mix = |ctx: Ctx| {
        let (x1, x2) = (a.as_tensor(), b.as_tensor());
        kernels::branch_mix(x1, x2, la.as_tensor(), lb.as_tensor(), ctx).unwrap()
    };
    let means = |ctx: Ctx| kernels::pooled_sum(a.as_tensor(), b.as_tensor(), ctx).unwrap();
    let pooled = |ctx: Ctx| {
        kernels::pooled_mix_add(c.as_tensor(), a.as_tensor(), b.as_tensor(), ctx).unwrap()
    };
    // Targets 1.5 apart from a's entries on average: both pieces of the smooth L1 are exercised.
    let target = (random(&dims, 26) * 2.0).unwrap();
    let loss = |ctx: Ctx| kernels::smooth_l1_means(a.as_tensor(), &target, ctx.kernels).unwrap();
    compare(&add_relu, &[&a, &b], "add-relu");
    compare(&add, &[&a, &b], "add");
    compare(&merge, &[&a, &b, &c], "cf-merge");
    compare(&mix, &[&a, &b, &la, &lb], "branch-mix");
    compare(&pooled, &[&a, &b, &c], "pooled-mix-add");
    compare(&means, &[&a, &b], "pooled-sum");
    compare(&loss, &[&a], "smooth-l1");
    let (pointwise, bias) = (var(&[3, 3, 1, 1], 29), var(&[3], 27));
    let bias_add = |ctx: Ctx| {
        let (w, b) = (pointwise.as_tensor().clone(), bias.as_tensor().clone());
        let layer = Conv2d::new(w, Some(b), Default::default());
        kernels::conv2d(&layer, a.as_tensor(), ctx).unwrap()
    };
    let logits = var(&[2, 7, 3], 28);
    let attention = |ctx: Ctx| kernels::attention_norm(logits.as_tensor(), ctx).unwrap();
    compare(&bias_add, &[&a, &pointwise, &bias], "conv + bias");
    compare(&attention, &[&logits], "attention-norm");
    for (f, v, what) in [
        (&add_relu as &dyn Fn(Ctx) -> Tensor, &b, "add-relu"),
        (&add, &a, "add"),
        (&merge, &c, "cf-merge"),
        (&mix, &a, "branch-mix x1"),
        (&mix, &lb, "branch-mix logits"),
        (&pooled, &a, "pooled-mix-add x1"),
        (&pooled, &b, "pooled-mix-add x2"),
        (&pooled, &c, "pooled-mix-add x"),
        (&means, &b, "pooled-sum"),
        (&loss, &a, "smooth-l1"),
        (&bias_add, &bias, "bias"),
        (&attention, &logits, "attention-norm"),
    ] {
        finite_differences(f, v, what);
    }
}

/// A chain of layers in one op gives the bits its layers give one at a time on the fast path (maps,
/// every gradient, the running statistics), and candle's maps and gradients.
#[test]
fn a_chain_of_layers_gives_what_its_layers_give_one_at_a_time() {
    let x = var(&[2, 6, 12, 12], 40);
    let dw = var(&[6, 1, 3, 3], 41);
    let pw = var(&[8, 6, 1, 1], 42);
    let down = var(&[8, 8, 3, 3], 43);
    let up = var(&[8, 5, 4, 4], 44);
    let affine: Vec<(Var, Var)> = [8, 8, 5]
        .iter()
        .enumerate()
        .map(|(i, &c)| (var(&[c], 50 + i as u64), var(&[c], 60 + i as u64)))
        .collect();
    let norms = || -> Vec<BatchNorm> {
        affine
            .iter()
            .enumerate()
            .map(|(i, (g, b))| {
                let c = g.dims()[0];
                let mean = (random(&[c], 70 + i as u64) * 0.1).unwrap();
                let var = (random(&[c], 80 + i as u64).abs().unwrap() + 0.5).unwrap();
                let (mean, var) = (
                    Var::from_tensor(&mean).unwrap(),
                    Var::from_tensor(&var).unwrap(),
                );
                let (g, b) = (g.as_tensor().clone(), b.as_tensor().clone());
                BatchNorm::new(
                    c,
                    mean.as_tensor().clone(),
                    var.as_tensor().clone(),
                    g,
                    b,
                    1e-5,
                )
                .unwrap()
            })
            .collect()
    };
    let depthwise = Conv2dConfig {
        padding: 1,
        groups: 6,
        ..Default::default()
    };
    let strided = Conv2dConfig {
        padding: 1,
        stride: 2,
        ..Default::default()
    };
    let doubling = ConvTranspose2dConfig {
        padding: 1,
        stride: 2,
        ..Default::default()
    };
    let layers = (
        Conv2d::new(dw.as_tensor().clone(), None, depthwise),
        Conv2d::new(pw.as_tensor().clone(), None, Default::default()),
        Conv2d::new(down.as_tensor().clone(), None, strided),
        ConvTranspose2d::new(up.as_tensor().clone(), None, doubling),
    );
    type Layers = (Conv2d, Conv2d, Conv2d, ConvTranspose2d);
    fn chain_of<'a>(layers: &'a Layers, bn: &'a [BatchNorm]) -> [kernels::Link<'a>; 4] {
        [
            kernels::Link::Conv(&layers.0),
            kernels::Link::ConvBn(&layers.1, &bn[0], true),
            kernels::Link::ConvBn(&layers.2, &bn[1], false),
            kernels::Link::UpBn(&layers.3, &bn[2], true),
        ]
    }
    let links = |bn| chain_of(&layers, bn);
    let (chained_bn, single_bn, candle_bn) = (norms(), norms(), norms());
    let chained = kernels::chain(&links(&chained_bn), x.as_tensor(), FAST).unwrap();
    let single = links(&single_bn)
        .iter()
        .try_fold(x.as_tensor().clone(), |y, link| {
            kernels::chain(std::slice::from_ref(link), &y, FAST)
        })
        .unwrap();
    let reference = kernels::chain(&links(&candle_bn), x.as_tensor(), CANDLE).unwrap();
    assert_eq!(chained.dims(), &[2, 5, 12, 12]);
    let bits = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(bits(&chained), bits(&single), "maps");
    assert!(
        max_diff(&chained, &reference) < 1e-4,
        "maps against candle's"
    );
    let probe = random(chained.dims(), 90);
    let (gc, gs, gr) = (
        probed(&chained, &probe),
        probed(&single, &probe),
        probed(&reference, &probe),
    );
    let mut vars = vec![&x, &dw, &pw, &down, &up];
    vars.extend(affine.iter().flat_map(|(g, b)| [g, b]));
    for (i, v) in vars.iter().enumerate() {
        let [c, s, r] = [&gc, &gs, &gr].map(|g| g.get(v.as_tensor()).expect("a gradient").clone());
        assert_eq!(bits(&c), bits(&s), "gradient {i}");
        let scale = 1.0
            + r.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
        let d = max_diff(&c, &r);
        assert!(
            d < 1e-4 * scale,
            "gradient {i} differs from candle's by {d}"
        );
    }
    for ((c, s), r) in chained_bn.iter().zip(&single_bn).zip(&candle_bn) {
        assert_eq!(bits(c.running_mean()), bits(s.running_mean()));
        assert_eq!(bits(c.running_var()), bits(s.running_var()));
        assert!(max_diff(c.running_mean(), r.running_mean()) < 1e-6);
        assert!(max_diff(c.running_var(), r.running_var()) < 1e-5);
    }
}

/// External attention as one op: candle's maps and gradients (input and both memories) at batch 1
/// (each image's GEMMs on all threads) and batch 3 (the images in parallel), and finite differences.
#[test]
fn external_attention_matches_candle_and_finite_differences() {
    let mk = var(&[7, 5], 21);
    let mv = var(&[5, 7], 22);
    let layers = (
        candle_nn::Linear::new(mk.as_tensor().clone(), None),
        candle_nn::Linear::new(mv.as_tensor().clone(), None),
    );
    for batch in [1, 3] {
        let x = var(&[batch, 5, 6, 9], 23 + batch as u64);
        let f = |ctx: Ctx| {
            kernels::external_attention(x.as_tensor(), &layers.0, &layers.1, ctx).unwrap()
        };
        let what = format!("external attention, batch {batch}");
        compare(&f, &[&x, &mk, &mv], &what);
        finite_differences(&f, &mk, &what);
        finite_differences(&f, &x, &what);
    }
}
