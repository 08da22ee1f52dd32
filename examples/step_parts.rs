//! Splits a batch-8 training step of the paper preset into its parts (forward in training mode, loss,
//! backward, Adam update) and times each, then where the step's time goes by kernel and by layer (the
//! kernels' own timers over three steps), and the same for a batch-1 forward pass at inference:
//! `cargo run --release --example step_parts [-- variant]`.

use candle_core::{Device, Tensor};
use cfra::input::Input;
use cfra::model::kernels::profile;
use cfra::model::{cfra as net, CfraSettings, Variant};
use cfra::train::adam::Adam;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Runs `f` `runs` times with the kernels' timers on and prints their table and what is left outside.
fn profiled(title: &str, runs: usize, f: impl FnMut()) {
    println!(
        "{title}, per run (mean of {runs}):\n{}",
        profile::measure(runs, f)
    );
}

fn main() -> anyhow::Result<()> {
    cfra::prepare_own_process();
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
    let (total, _) = cfra::model::loss::loss(&pred, &y)?;
    let grads = total.backward()?;
    let update = cfra::bench::median_ms(5, || adam.update(&grads).unwrap());
    let step = cfra::bench::median_ms(5, || {
        let pred = model.forward_t(&x, true).unwrap();
        let (total, _) = cfra::model::loss::loss(&pred, &y).unwrap();
        adam.backward_step(&total).unwrap();
    });
    println!(
        "medians of 5: forward {fwd:.1} ms  loss {loss:.1} ms  backward {bwd:.1} ms  \
         adam {update:.1} ms  step {step:.1} ms\n"
    );
    profiled("training step, batch 8", 3, || {
        let pred = model.forward_t(&x, true).unwrap();
        let (total, _) = cfra::model::loss::loss(&pred, &y).unwrap();
        adam.backward_step(&total).unwrap();
    });
    let x1 = x.narrow(0, 0, 1)?;
    model.forward_t(&x1, false)?;
    profiled("inference, batch 1", 20, || {
        model.forward_t(&x1, false).unwrap();
    });
    Ok(())
}
