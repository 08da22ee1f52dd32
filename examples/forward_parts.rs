//! Where a batch-1 forward pass (inference) goes, op by op, for any architecture at its benchmark
//! size: `cargo run --release --example forward_parts -- grconvnet [channel size] [batch]` (batch 1 by
//! default). Prints the median of 20 passes and the kernels' own timers over 20 more.

use candle_core::{Device, Tensor};
use cfra::model::{Arch, Variant};
use cfra::train::TrainSettings;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    cfra::prepare_own_process();
    let mut args = std::env::args().skip(1);
    let arch: Arch = args
        .next()
        .unwrap_or_else(|| "cfra".into())
        .parse()
        .map_err(anyhow::Error::msg)?;
    let channel_size = args.next().map_or(Ok(32), |s| s.parse())?;
    let batch = args.next().map_or(Ok(1), |s| s.parse())?;
    let settings = TrainSettings {
        arch,
        input_size: cfra::model::ggcnn::authors_input_size(arch),
        channel_size,
        ..TrainSettings::default()
    };
    let spec = settings
        .network_settings(Variant::Full)
        .map_err(anyhow::Error::msg)?;
    let (net, _) = spec.build(0, &Device::Cpu)?;
    let s = net.input_size();
    let x = Tensor::randn(0f32, 1., (batch, 3, s, s), &Device::Cpu)?;
    let runs = 20;
    let median = cfra::bench::median_ms(runs, || {
        net.infer_maps(&x).unwrap();
    });
    println!(
        "{} at {s}, batch {batch}: median {median:.1} ms a pass",
        arch.title()
    );
    print!(
        "{}",
        cfra::model::kernels::profile::measure(runs, || {
            net.infer_maps(&x).unwrap();
        })
    );
    Ok(())
}
