//! What the kernels' tests share: the two contexts, seeded random tensors, and the comparisons of the
//! fast ops with candle's own (values and gradients) and with finite differences. The network tests of
//! the `cfra` crate (tests/kernels.rs there) include this file too.

#![allow(dead_code)]

use candle_core::{Device, Tensor, Var};
use cfra_kernels::{Ctx, Kernels};

pub const FAST: Ctx = Ctx {
    train: true,
    kernels: Kernels::Fast,
};
pub const CANDLE: Ctx = Ctx {
    train: true,
    kernels: Kernels::Candle,
};

pub fn random(dims: &[usize], seed: u64) -> Tensor {
    // SplitMix64 from the seed, its top 24 bits scaled to [-1, 1).
    let mut state = seed;
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

pub fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// The gradients of sum(y * probe).
pub fn probed(y: &Tensor, probe: &Tensor) -> candle_core::backprop::GradStore {
    (y * probe).unwrap().sum_all().unwrap().backward().unwrap()
}

/// Output and the gradients of sum(output * probe) with respect to `vars`, for one path.
pub fn output_and_grads(
    f: &dyn Fn(Ctx) -> Tensor,
    ctx: Ctx,
    vars: &[&Var],
    seed: u64,
) -> (Tensor, Vec<Tensor>) {
    let y = f(ctx);
    let probe = random(y.dims(), seed);
    let grads = probed(&y, &probe);
    let g = vars
        .iter()
        .map(|v| grads.get(v.as_tensor()).expect("a gradient").clone())
        .collect();
    (y, g)
}

pub fn compare(f: &dyn Fn(Ctx) -> Tensor, vars: &[&Var], what: &str) {
    let (ya, ga) = output_and_grads(f, FAST, vars, 99);
    let (yb, gb) = output_and_grads(f, CANDLE, vars, 99);
    assert!(max_diff(&ya, &yb) < 1e-4, "{what}: outputs differ");
    for (i, (a, b)) in ga.iter().zip(&gb).enumerate() {
        let scale = 1.0
            + b.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
        let d = max_diff(a, b);
        assert!(d < 1e-4 * scale, "{what}: gradient {i} differs by {d}");
    }
}

/// Central finite differences of sum(output * probe) at a few entries of `var`, against the gradient.
pub fn finite_differences(f: &dyn Fn(Ctx) -> Tensor, var: &Var, what: &str) {
    let probe = random(f(FAST).dims(), 5);
    let objective = || {
        (f(FAST) * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .to_dtype(candle_core::DType::F64)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    let grad = (f(FAST) * &probe)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap()
        .get(var.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let base = var
        .as_tensor()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let eps = 1e-2f32;
    for idx in [0, base.len() / 3, base.len() - 1] {
        let at = |delta: f32| {
            let mut v = base.clone();
            v[idx] += delta;
            var.set(&Tensor::from_vec(v, var.dims(), &Device::Cpu).unwrap())
                .unwrap();
            objective()
        };
        let numeric = (at(eps) - at(-eps)) / (2.0 * eps as f64);
        at(0.0);
        let analytic = grad[idx] as f64;
        assert!(
            (numeric - analytic).abs() < 2e-2 * (1.0 + analytic.abs()),
            "{what}: entry {idx}: finite difference {numeric}, gradient {analytic}"
        );
    }
}

pub fn var(dims: &[usize], seed: u64) -> Var {
    Var::from_tensor(&random(dims, seed)).unwrap()
}
