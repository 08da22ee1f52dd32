//! Times each convolution shape of the paper preset through the fast kernels (forward, and backward of
//! the sum), at the batch given as the first argument: `cargo run --release --example layer_times -- 8`.
//! The figures behind "where the time goes" in docs/performance.md.

use candle_core::{Device, Tensor, Var};
use candle_nn::{Conv2d, Conv2dConfig};
use cfra::model::kernels::{self, Ctx, Kernels};
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    cfra::allocator::keep_freed_memory();
    let dev = Device::Cpu;
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    // (name, cin, cout, k, stride, pad, dil, groups, size)
    let layers = [
        ("coarse1 9x9", 3, 16, 9, 1, 4, 1, 1, 224),
        ("fine1 5x5", 3, 16, 5, 1, 2, 1, 1, 224),
        ("coarse2 7x7 s2", 16, 32, 7, 2, 3, 1, 1, 224),
        ("sk 3x3", 32, 32, 3, 1, 1, 1, 1, 112),
        ("sk dil", 32, 32, 3, 1, 2, 2, 1, 112),
        ("down 4x4 s2", 32, 64, 4, 2, 1, 1, 1, 112),
        ("fr 1x1", 64, 64, 1, 1, 0, 1, 1, 56),
        ("fr dw", 64, 64, 3, 1, 1, 1, 64, 56),
        ("ra 3x3", 64, 64, 3, 1, 1, 1, 1, 56),
        ("head 1x1", 16, 4, 1, 1, 0, 1, 1, 224),
    ];
    let ctx = Ctx {
        train: true,
        kernels: Kernels::Fast,
    };
    for (name, cin, cout, k, stride, pad, dil, groups, s) in layers {
        let x = Var::from_tensor(&Tensor::randn(0f32, 1., (b, cin, s, s), &dev).unwrap()).unwrap();
        let w =
            Var::from_tensor(&Tensor::randn(0f32, 1., (cout, cin / groups, k, k), &dev).unwrap())
                .unwrap();
        let cfg = Conv2dConfig {
            padding: pad,
            stride,
            dilation: dil,
            groups,
            ..Default::default()
        };
        let layer = Conv2d::new(w.as_tensor().clone(), None, cfg);
        let fwd = cfra::bench::median_ms(5, || {
            kernels::conv2d(&layer, x.as_tensor(), ctx).unwrap();
        });
        let y = kernels::conv2d(&layer, x.as_tensor(), ctx).unwrap();
        let bwd = cfra::bench::median_ms(3, || {
            y.sum_all().unwrap().backward().unwrap();
        });
        let (_, _, oh, ow) = y.dims4().unwrap();
        let macs = (b * cout * oh * ow * (cin / groups) * k * k) as f64;
        println!(
            "{name:<16} fwd {fwd:7.2} ms ({:5.1} GFLOP/s)  backward {bwd:7.2} ms",
            2.0 * macs / fwd / 1e6
        );
    }
}
