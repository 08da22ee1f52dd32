//! Times the three convolution kernels (forward, input gradient, weight gradient) of each
//! convolution shape of the paper preset on plain slices, at the batch given as the first argument:
//! `cargo run --release --example conv_parts -- 8`; `-- 1 grconvnet` takes GR-ConvNet's shapes (channel
//! size 32 at 224) instead, its transposed convolutions as the convolutions they are the adjoints of
//! (their forward pass is the `dx` column); a third argument keeps the layers whose names contain it,
//! a fourth sets the timed runs of each (5 by default; medians).

use cfra::model::kernels::conv::{self, ConvGeom};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    cfra::prepare_own_process();
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    // (name, cin, cout, k, stride, pad, dil, groups, size)
    let grconvnet = [
        ("conv1 9x9", 3, 32, 9, 1, 4, 1, 1, 224),
        ("conv2 4x4 s2", 32, 64, 4, 2, 1, 1, 1, 224),
        ("conv3 4x4 s2", 64, 128, 4, 2, 1, 1, 1, 112),
        ("res 3x3 (x10)", 128, 128, 3, 1, 1, 1, 1, 56),
        ("conv4 T 4x4 s2", 64, 128, 4, 2, 1, 1, 1, 113),
        ("conv5 T 4x4 s2", 32, 64, 4, 2, 2, 1, 1, 225),
        ("conv6 T 9x9", 32, 32, 9, 1, 4, 1, 1, 225),
        ("heads 2x2", 32, 4, 2, 1, 0, 1, 1, 225),
    ];
    let cfra = [
        ("coarse1 9x9", 3, 16, 9, 1, 4, 1, 1, 224),
        ("fine1 5x5", 3, 16, 5, 1, 2, 1, 1, 224),
        ("coarse2 7x7 s2", 16, 32, 7, 2, 3, 1, 1, 224),
        ("sk 3x3", 32, 32, 3, 1, 1, 1, 1, 112),
        ("sk_out 1x1", 32, 32, 1, 1, 0, 1, 1, 112),
        ("down 4x4 s2", 32, 64, 4, 2, 1, 1, 1, 112),
        ("fr 1x1", 64, 64, 1, 1, 0, 1, 1, 56),
        ("fr depthwise", 64, 64, 3, 1, 1, 1, 64, 56),
        ("ra 3x3", 64, 64, 3, 1, 1, 1, 1, 56),
        ("up2 as conv", 16, 32, 4, 2, 1, 1, 1, 224),
        ("heads 1x1", 16, 4, 1, 1, 0, 1, 1, 224),
    ];
    let layers: &[_] = match std::env::args().nth(2).as_deref() {
        Some("grconvnet") => &grconvnet,
        _ => &cfra,
    };
    let only = std::env::args().nth(3);
    let runs: usize = std::env::args().nth(4).map_or(5, |s| s.parse().unwrap());
    for &(name, cin, cout, k, stride, pad, dil, groups, s) in layers {
        if only.as_deref().is_some_and(|o| !name.contains(o)) {
            continue;
        }
        let g = ConvGeom::new(
            [b, cin, s, s],
            [cout, cin / groups, k, k],
            stride,
            pad,
            dil,
            groups,
        )
        .unwrap();
        let x: Vec<f32> = (0..g.input_len())
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect();
        let w: Vec<f32> = (0..g.weight_len())
            .map(|i| ((i * 104729) % 1000) as f32 / 1000.0 - 0.5)
            .collect();
        let dy: Vec<f32> = (0..g.output_len())
            .map(|i| ((i * 31) % 1000) as f32 / 1000.0 - 0.5)
            .collect();
        let fwd = cfra::bench::median_ms(runs, || {
            std::hint::black_box(conv::forward(&g, &x, &w));
        });
        let dx = cfra::bench::median_ms(runs, || {
            std::hint::black_box(conv::input_grad(&g, &dy, &w));
        });
        let dw = cfra::bench::median_ms(runs, || {
            std::hint::black_box(conv::weight_grad(&g, &x, &dy));
        });
        let gflop = 2.0 * (g.output_len() * (cin / groups) * k * k) as f64 / 1e9;
        println!(
            "{name:<16} fwd {fwd:7.2} ms ({:4.0} GFLOP/s)  dx {dx:7.2} ms ({:4.0})  dw {dw:7.2} ms ({:4.0})",
            gflop / fwd * 1e3,
            gflop / dx * 1e3,
            gflop / dw * 1e3
        );
    }
}
