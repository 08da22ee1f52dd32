//! `cfra maps`: a network's raw maps of a prepared input, for comparing implementations (the PyTorch
//! twins, the CPU kernels against a GPU): `x` of an npz, (B, C, S, S) in the pipeline's channel order
//! and normalisation, in; `y`, (B, 4, S, S) as q, cos 2 theta, sin 2 theta and width / the network's
//! width scale, out, from the network in inference mode on `--device`.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct MapsArgs {
    /// A run folder or checkpoint of ours, or a baseline's published weights.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    network: super::network::NetworkArgs,
    /// The npz holding `x`.
    x: PathBuf,
    /// Where to write `y` (npz, float32).
    #[command(flatten)]
    out: super::flags::OutputArgs,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
}

pub fn run(args: MapsArgs) -> anyhow::Result<ExitCode> {
    cfra::output::check_not_input(
        ("-o", &args.out.output),
        &[("X", &args.x), ("--model", &args.model)],
    )?;
    cfra::output::check_file_free(&args.out.output, args.out.overwrite)?;
    let device = args.device.open()?;
    let net = super::network::load(&args.model, &args.network, &device)?.net;
    let arrays = cfra::npz::read_npz(&args.x)?;
    let x = arrays
        .get("x")
        .ok_or_else(|| anyhow::anyhow!("{}: no array `x`", args.x.display()))?;
    let channels = net.input().channels();
    let &[b, c, h, w] = x.shape.as_slice() else {
        anyhow::bail!(
            "{}: `x` is {:?}, not (batch, channels, size, size)",
            args.x.display(),
            x.shape
        );
    };
    if c != channels || h != w || h != net.input_size() {
        anyhow::bail!(
            "{}: `x` is {:?}; the network takes (batch, {channels}, {s}, {s})",
            args.x.display(),
            x.shape,
            s = net.input_size()
        );
    }
    let values: Vec<f32> = x.data.iter().map(|&v| v as f32).collect();
    let x = candle_core::Tensor::from_vec(values, (b, c, h, w), &device)?;
    let y = net.infer_maps(&x)?.to_device(&candle_core::Device::Cpu)?;
    let shape = y.dims().to_vec();
    let data = y.flatten_all()?.to_vec1::<f32>()?;
    cfra::npz::write_npz(&args.out.output, &[("y", &shape, &data)])?;
    println!(
        "{}: maps {:?} of {} on {}",
        args.out.output.display(),
        shape,
        args.model.display(),
        cfra::bench::device_name(&device)
    );
    Ok(ExitCode::SUCCESS)
}
