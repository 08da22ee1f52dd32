//! `cfra export`: a network as an ONNX model file (opset 17) that onnxruntime and TensorRT run, with
//! what a user needs to feed it in the file's metadata (docs/deploy.md).

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A run folder (its best checkpoint) or a checkpoint of ours, or a baseline's published weights.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    network: super::network::NetworkArgs,
    /// The ONNX file to write (-o), and whether to replace it (--overwrite).
    #[command(flatten)]
    out: super::flags::OutputArgs,
    /// Print what was written as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ExportArgs) -> anyhow::Result<ExitCode> {
    cfra::output::check_not_input(("-o", &args.out.output), &[("--model", &args.model)])?;
    cfra::output::check_file_free(&args.out.output, args.out.overwrite)?;
    let loaded = super::network::load(&args.model, &args.network, &candle_core::Device::Cpu)?;
    let info = &loaded.info;
    let bytes = cfra::loader::onnx_bytes(loaded.net.as_ref(), info, &args.model)?;
    cfra::files::write_atomic(&args.out.output, &bytes)?;
    let size = loaded.net.input_size();
    if args.json {
        super::print_json(&serde_json::json!({
            "output": args.out.output, "bytes": bytes.len(), "arch": info.arch,
            "input": info.input, "input_size": size, "opset": cfra::onnx::OPSET,
        }))?;
    } else {
        println!(
            "{}: {} ({} input, {size} x {size}), opset {}, {} bytes",
            args.out.output.display(),
            info.arch,
            info.input,
            cfra::onnx::OPSET,
            bytes.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
