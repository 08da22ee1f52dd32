//! Splits a batch-8 training step of the paper preset into its parts (forward in training mode, loss,
//! backward, Adam update) and times each: `cargo run --release --example step_parts [-- variant]`.

use candle_core::{Device, Tensor};
use cfra::input::Input;
use cfra::model::{cfra as net, CfraSettings, Variant};
use cfra::train::adam::Adam;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    cfra::allocator::keep_freed_memory();
    let variant: Variant = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "full".into())
        .parse()
        .map_err(anyhow::Error::msg)?;
    let dev = Device::Cpu;
    let cfg = CfraSettings::paper();
    let (model, varmap) = net::build(&cfg, variant, Input::Rgb, 0, &dev)?;
    let s = cfg.input_size;
    let x = Tensor::randn(0f32, 1., (8, 3, s, s), &dev)?;
    let y = Tensor::rand(0f32, 1., (8, 4, s, s), &dev)?;
    let mut adam = Adam::new(&varmap, 1e-4)?;
    let fwd = cfra::bench::median_ms(5, || {
        model.forward_t(&x, true).unwrap();
    });
    let pred = model.forward_t(&x, true)?;
    let loss = cfra::bench::median_ms(5, || {
        cfra::model::loss::loss(&pred, &y).unwrap();
    });
    let bwd = cfra::bench::median_ms(5, || {
        let pred = model.forward_t(&x, true).unwrap();
        let (total, _) = cfra::model::loss::loss(&pred, &y).unwrap();
        total.backward().unwrap();
    }) - fwd
        - loss;
    let step = cfra::bench::median_ms(5, || {
        let pred = model.forward_t(&x, true).unwrap();
        let (total, _) = cfra::model::loss::loss(&pred, &y).unwrap();
        adam.backward_step(&total).unwrap();
    });
    // One more step with the kernels' own timers on: what the ops cost, and what candle's graph adds.
    cfra::model::kernels::profile::enable(true);
    let start = std::time::Instant::now();
    let pred = model.forward_t(&x, true)?;
    let (total, _) = cfra::model::loss::loss(&pred, &y)?;
    adam.backward_step(&total)?;
    let whole = start.elapsed().as_secs_f64() * 1e3;
    cfra::model::kernels::profile::enable(false);
    let mut ops = 0.0;
    for (name, calls, ms) in cfra::model::kernels::profile::take() {
        println!("{name:<26} {calls:3} calls {ms:8.1} ms");
        ops += ms;
    }
    println!(
        "{:<26} {:>9} {:8.1} ms of {whole:.1} ms",
        "outside the ops",
        "",
        whole - ops
    );
    // The same for a batch-1 forward pass at inference (20 of them, per pass).
    let x1 = x.narrow(0, 0, 1)?;
    model.forward_t(&x1, false)?;
    cfra::model::kernels::profile::enable(true);
    let start = std::time::Instant::now();
    for _ in 0..20 {
        model.forward_t(&x1, false)?;
    }
    let whole = start.elapsed().as_secs_f64() * 1e3 / 20.0;
    cfra::model::kernels::profile::enable(false);
    let mut ops = 0.0;
    println!("inference, batch 1, per pass:");
    for (name, calls, ms) in cfra::model::kernels::profile::take() {
        println!("{name:<26} {:3} calls {:8.2} ms", calls / 20, ms / 20.0);
        ops += ms / 20.0;
    }
    println!(
        "{:<26} {:>9} {:8.2} ms of {whole:.2} ms",
        "outside the ops",
        "",
        whole - ops
    );
    println!(
        "forward {fwd:.1} ms  loss {loss:.1} ms  backward {bwd:.1} ms  adam {:.1} ms  step {step:.1} ms",
        step - fwd - loss - bwd
    );
    Ok(())
}
