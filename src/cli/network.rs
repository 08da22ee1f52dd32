//! The networks a command can run from `--model`: a CFRA run or checkpoint, or (`--arch grconvnet`)
//! GR-ConvNet weights (a PyTorch file, read without running it, or its `cfra import` safetensors). Each
//! loads into one `GraspNet`, which the predictor runs alike, with what reports say of it.

use cfra::eval::ModelInfo;
use cfra::model::{GraspNet, Input};
use std::path::Path;

/// The flags that choose and size the network (`eval`, `predict`, `visualize`).
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// The model's architecture: cfra, grconvnet (its authors' version 3, inference only), or auto:
    /// cfra where the model has a sidecar (a run folder or checkpoint), else weights recognised by their
    /// parameter names and shapes.
    #[arg(long, default_value = "auto", value_parser = ["auto", "cfra", "grconvnet"])]
    pub arch: String,
    /// With --arch grconvnet: the input the weights take (checked against them) and the size it runs at.
    #[arg(long)]
    pub input: Option<Input>,
    #[arg(long, default_value_t = 224, value_parser = super::bounded(2048))]
    pub input_size: usize,
}

/// Loads the network `model` names, as `args` say.
pub fn load(
    model: &Path,
    args: &NetworkArgs,
    device: &candle_core::Device,
) -> anyhow::Result<(Box<dyn GraspNet>, ModelInfo)> {
    let (_, sidecar) = cfra::model::checkpoint::resolve(model)?;
    let arch = match args.arch.as_str() {
        "auto" if sidecar.is_file() => "cfra",
        "auto" => "grconvnet",
        given => given,
    };
    if arch == "grconvnet" {
        let mut net = cfra::model::grconvnet::GrConvNet::load(model, device).map_err(|e| {
            if args.arch == "auto" {
                anyhow::anyhow!(
                    "{}: not a cfra run or checkpoint (no {}), and not weights of a known network: {e}",
                    model.display(),
                    sidecar.display()
                )
            } else {
                e.into()
            }
        })?;
        cfra::limits::check_input_size(args.input_size, "--input-size")?;
        net.input_size = args.input_size;
        if let Some(input) = args.input {
            if input != net.input() {
                anyhow::bail!(
                    "--input {input:?} but {} takes {} channels",
                    model.display(),
                    net.config.input_channels
                );
            }
        }
        let info = ModelInfo {
            arch: "grconvnet".into(),
            input: net.input().name().into(),
            variant: None,
            preset: None,
            checkpoint_epoch: None,
            channel_size: Some(net.config.channel_size),
        };
        Ok((Box::new(net), info))
    } else {
        let (net, sidecar) = cfra::model::checkpoint::load_model(model, device)?;
        let info = ModelInfo {
            arch: "cfra".into(),
            input: sidecar.input.name().into(),
            variant: Some(sidecar.variant.name().into()),
            preset: Some(sidecar.config.preset.clone()),
            checkpoint_epoch: Some(sidecar.epoch),
            channel_size: None,
        };
        Ok((Box::new(net), info))
    }
}
