//! The networks a command can run from `--model`: a run or checkpoint of ours (any architecture, as its
//! sidecar says), or published GR-ConvNet weights (a PyTorch file, read without running it, or its
//! `cfra import` safetensors). Each loads into one `GraspNet`, which the predictor runs alike, with
//! what reports say of it.

use cfra::eval::ModelInfo;
use cfra::model::{Arch, GraspNet, Input};
use std::path::Path;

/// The flags that choose and size the network (`eval`, `predict`, `visualize`).
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// The model's architecture: cfra, grconvnet (its authors' version 3), or auto: the one a run
    /// folder's or checkpoint's sidecar names, else weights recognised by their parameter names and
    /// shapes (published GR-ConvNet weights, a PyTorch file or its `cfra import` output).
    #[arg(long, default_value = "auto", value_parser = ["auto", "cfra", "grconvnet", "ggcnn", "ggcnn2"])]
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
    let given = (args.arch != "auto").then(|| args.arch.parse::<Arch>());
    let given = given.transpose().map_err(anyhow::Error::msg)?;
    if sidecar.is_file() || given == Some(Arch::Cfra) {
        // A checkpoint of ours: its sidecar names the architecture.
        let (net, sidecar) = cfra::model::checkpoint::load_model(model, device)?;
        if let Some(arch) = given.filter(|&a| a != sidecar.arch) {
            anyhow::bail!(
                "--arch {arch} but {} holds {} (its sidecar says so)",
                model.display(),
                sidecar.arch.title()
            );
        }
        let cfra_only = |s: String| (sidecar.arch == Arch::Cfra).then_some(s);
        let info = ModelInfo {
            arch: sidecar.arch.name().into(),
            input: sidecar.input.name().into(),
            variant: cfra_only(sidecar.variant.name().into()),
            preset: cfra_only(sidecar.config.preset.clone()),
            checkpoint_epoch: Some(sidecar.epoch),
            channel_size: sidecar.channel_size,
        };
        return Ok((net, info));
    }
    let mut net = cfra::model::grconvnet::GrConvNet::load(model, device).map_err(|e| {
        if given.is_none() {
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
        arch: Arch::GrConvNet.name().into(),
        input: net.input().name().into(),
        variant: None,
        preset: None,
        checkpoint_epoch: None,
        channel_size: Some(net.config.channel_size),
    };
    Ok((Box::new(net), info))
}
