//! One-thread GFLOP/s of the `gemm` crate for the product shapes behind the convolution kernels' choice of
//! tile width (`gemm_width` in `src/model/kernels/conv.rs`): `cargo run --release --example gemm_widths`.
//! Each line is (outputs m, width n, reduction k) as a row-major m x k times k x n product into a
//! row-major m x n output, the layout of an im2col tile's product, a median of 15 timings of 20 products.

fn gflops(m: usize, n: usize, k: usize) -> f64 {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0f32; m * n];
    let ms = cfra::bench::median_ms(15, || {
        for _ in 0..20 {
            // SAFETY: the three buffers hold the m x k, k x n and m x n matrices at these strides.
            unsafe {
                gemm::gemm(
                    m,
                    n,
                    k,
                    c.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    a.as_ptr(),
                    1,
                    k as isize,
                    b.as_ptr(),
                    1,
                    n as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                )
            }
        }
    });
    2.0 * (m * n * k * 20) as f64 / (ms * 1e6)
}

fn main() {
    let shapes = [
        // GR-ConvNet's last layer: one 225-wide row, against fast widths.
        (32, 224, 2592),
        (32, 225, 2592),
        (32, 240, 2592),
        // Multiples of 256 against their neighbours.
        (32, 240, 512),
        (32, 256, 512),
        (16, 1008, 147),
        (16, 1024, 147),
        // The residual blocks' shape.
        (128, 224, 1152),
    ];
    for (m, n, k) in shapes {
        println!(
            "m {m:>3}  n {n:>4}  k {k:>4}: {:5.1} GFLOP/s",
            gflops(m, n, k)
        );
    }
}
