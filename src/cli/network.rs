//! The networks a command can run from `--model`: a run or checkpoint of ours (any architecture, as its
//! sidecar says), or weights published by a baseline's authors (GR-ConvNet, GG-CNN, GG-CNN2: a PyTorch
//! file, read without running it, or its `cfra import` safetensors; `cfra::model::published`). Each loads into one `GraspNet`, which the predictor runs alike, with
//! what reports say of it.

use cfra::eval::ModelInfo;
use cfra::model::{Arch, GraspNet, Input};
use std::path::Path;

/// The flags that choose and size the network (`eval`, `predict`, `visualize`).
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// The model's architecture: cfra, grconvnet (its authors' version 3), ggcnn, ggcnn2, or auto: the
    /// one a run folder's or checkpoint's sidecar names, else published weights recognised by their
    /// parameter names and shapes (a PyTorch file or its `cfra import` output).
    #[arg(long, default_value = "auto", value_parser = ["auto", "cfra", "grconvnet", "ggcnn", "ggcnn2"])]
    pub arch: String,
    /// With published weights: the input they take (checked against them).
    #[arg(long)]
    pub input: Option<Input>,
    /// With published weights: the size they run at (default: GG-CNN's authors' 300, else 224).
    #[arg(long, value_parser = super::bounded(2048))]
    pub input_size: Option<usize>,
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
        if let Some(arch) = given.filter(|&a| a != sidecar.network.arch) {
            anyhow::bail!(
                "--arch {arch} but {} holds {} (its sidecar says so)",
                model.display(),
                sidecar.network.arch.title()
            );
        }
        let cfra_only = |s: String| (sidecar.network.arch == Arch::Cfra).then_some(s);
        let info = ModelInfo {
            arch: sidecar.network.arch.name().into(),
            input: sidecar.network.input.name().into(),
            variant: cfra_only(sidecar.network.variant.name().into()),
            preset: cfra_only(sidecar.network.config.preset.clone()),
            checkpoint_epoch: Some(sidecar.epoch),
            channel_size: sidecar.network.channel_size,
        };
        return Ok((net, info));
    }
    let size = args.input_size;
    if let Some(size) = size {
        cfra::limits::check_input_size(size, "--input-size")?;
    }
    let published = cfra::model::published::load(model, given, size, device).map_err(|e| {
        if given.is_none() {
            anyhow::anyhow!(
                "{}: not a cfra run or checkpoint (no {}); as published weights: {e}",
                model.display(),
                sidecar.display()
            )
        } else {
            e.into()
        }
    })?;
    let net = published.net;
    if let Some(input) = args.input.filter(|&i| i != net.input()) {
        anyhow::bail!(
            "--input {} but {} takes {} channels ({})",
            input.name(),
            model.display(),
            net.input().channels(),
            net.input().name()
        );
    }
    let info = ModelInfo {
        arch: net.arch().name().into(),
        input: net.input().name().into(),
        variant: None,
        preset: None,
        checkpoint_epoch: None,
        channel_size: published.channel_size,
    };
    Ok((net, info))
}
