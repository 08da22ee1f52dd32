//! Median of 30 batch-1 forward passes (paper preset, 224) after a warm-up, in ms: a quick A/B probe
//! between builds (`cargo run --release --example forward_b1`).

use candle_core::{Device, Tensor};
use cfra::input::Input;
use cfra::model::{cfra as net, CfraSettings, Variant};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    cfra::prepare_own_process();
    let cfg = CfraSettings::paper();
    let (model, _varmap) = net::build(&cfg, Variant::Full, Input::Rgb, 0, &Device::Cpu)?;
    let x = Tensor::randn(
        0f32,
        1.,
        (1, 3, cfg.input_size, cfg.input_size),
        &Device::Cpu,
    )?;
    model.forward_t(&x, false)?;
    let ms = cfra::bench::median_ms(30, || {
        model.forward_t(&x, false).unwrap();
    });
    println!("{ms:.2}");
    Ok(())
}
