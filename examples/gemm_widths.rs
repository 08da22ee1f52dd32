//! One-thread GFLOP/s of the `gemm` crate for the product shapes behind the convolution kernels' choice of
//! tile width (`gemm_width` in `src/model/kernels/conv.rs`): `cargo run --release --example gemm_widths`.
//! Each line is (outputs m, width n, reduction k) as a row-major m x k times k x n product into a
//! row-major m x n output, the layout of an im2col tile's product, a median of 15 timings of 20 products.

fn main() {
    let shapes = [
        // GR-ConvNet's last layer: one 225-wide row, against fast widths.
        [32, 224, 2592],
        [32, 225, 2592],
        [32, 240, 2592],
        // Multiples of 256 against their neighbours.
        [32, 240, 512],
        [32, 256, 512],
        [16, 1008, 147],
        [16, 1024, 147],
        // The residual blocks' shape.
        [128, 224, 1152],
    ];
    for [m, n, k] in shapes {
        let rate = cfra::bench::gemm_rate([m, n, k], 1, 15, 20);
        println!("m {m:>3}  n {n:>4}  k {k:>4}: {rate:5.1} GFLOP/s");
    }
}
