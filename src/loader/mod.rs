//! One way to load a model: a run folder or checkpoint of ours ([`checkpoint`]: weights, optimiser
//! moments and a sidecar naming the network), or weights published by a baseline's authors
//! ([`published`]: GR-ConvNet, GG-CNN, GG-CNN2, a PyTorch file read without running it or its `cfra
//! import` safetensors). [`load`] decides which a path is and builds the one `GraspNet` that the
//! predictor runs alike, with what reports say of it ([`ModelInfo`]). The command line, `reproduce` and
//! `visualize` all load models here.

pub mod checkpoint;
pub mod published;

use crate::input::Input;
use crate::model::{Arch, GraspNet};
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// What the caller says of the model it names, beyond the path: each is checked against the file
/// where the file records it, and sizes published weights (which record none).
#[derive(Debug, Clone, Copy, Default)]
pub struct Request {
    /// The architecture (none: a sidecar's, else the one recognised by the names and shapes).
    pub arch: Option<Arch>,
    /// The input published weights take (checked against their first layer).
    pub input: Option<Input>,
    /// The size published weights run at (none: their authors', GG-CNN's 300, else 224).
    pub input_size: Option<usize>,
}

/// What a report says of the network it evaluated.
#[derive(Debug, Clone, Serialize)]
pub struct ModelInfo {
    /// `cfra`, `grconvnet`, `ggcnn` or `ggcnn2`.
    pub arch: String,
    /// The channels it reads: `rgb`, `depth` or `rgbd`.
    pub input: String,
    /// CFRA's ablation variant and preset, and the epoch its checkpoint was saved at.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint_epoch: Option<usize>,
    /// GR-ConvNet's channel width.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel_size: Option<usize>,
}

/// A loaded network, what reports say of it, its settings and weights by name (what PyTorch's twin is
/// built from and loads: Python's `Model.to_torch`), and its sidecar where it is a checkpoint of ours.
pub struct Loaded {
    pub net: Box<dyn GraspNet>,
    pub info: ModelInfo,
    /// For published weights: their architecture, input, input size and channel size, under the
    /// paper's preset (which the baselines read only for the input size).
    pub network: crate::model::NetworkSettings,
    pub weights: std::collections::HashMap<String, candle_core::Tensor>,
    pub sidecar: Option<checkpoint::Sidecar>,
}

/// The ONNX file of a loaded network (`cfra export`, Python's `Model.export_onnx`), its metadata
/// naming what it is and where it was loaded from (`crate::model::export`).
pub fn onnx_bytes(net: &dyn GraspNet, info: &ModelInfo, source: &Path) -> Result<Vec<u8>> {
    let mut extra = vec![("arch", info.arch.clone()), ("input", info.input.clone())];
    extra.extend(info.variant.clone().map(|v| ("variant", v)));
    extra.extend(info.preset.clone().map(|p| ("preset", p)));
    extra.push(("source", source.display().to_string()));
    Ok(crate::model::export::onnx_bytes(net, &extra)?)
}

/// Loads the network `model` names (a run folder, a checkpoint, or published weights), as `request`
/// says.
pub fn load(model: &Path, request: &Request, device: &candle_core::Device) -> Result<Loaded> {
    let (_, sidecar_path) = checkpoint::resolve(model)?;
    let given = request.arch;
    if sidecar_path.is_file() || given == Some(Arch::Cfra) {
        // A checkpoint of ours: its sidecar names the architecture.
        let (net, weights, sidecar) = checkpoint::load_model(model, device)?;
        let network = &sidecar.network;
        if let Some(arch) = given.filter(|&a| a != network.arch) {
            return Err(Error::Invalid(format!(
                "`arch` {arch} but {} holds {} (its sidecar says so)",
                model.display(),
                network.arch.title()
            )));
        }
        let cfra_only = |s: String| (network.arch == Arch::Cfra).then_some(s);
        let info = ModelInfo {
            arch: network.arch.name().into(),
            input: network.input.name().into(),
            variant: cfra_only(network.variant.name().into()),
            preset: cfra_only(network.config.preset.clone()),
            checkpoint_epoch: Some(sidecar.epoch),
            channel_size: network.channel_size,
        };
        return Ok(Loaded {
            net,
            info,
            network: sidecar.network.clone(),
            weights,
            sidecar: Some(sidecar),
        });
    }
    if let Some(size) = request.input_size {
        crate::limits::check_input_size(size, "`input_size`")?;
    }
    let published =
        published::load(model, given, request.input_size, device).map_err(|e| match given {
            None => Error::Invalid(format!(
                "{}: not a cfra run or checkpoint (no {}); as published weights: {e}",
                model.display(),
                sidecar_path.display()
            )),
            Some(_) => e,
        })?;
    let net = published.net;
    if let Some(input) = request.input.filter(|&i| i != net.input()) {
        return Err(Error::Invalid(format!(
            "`input` {} but {} takes {} channels ({})",
            input.name(),
            model.display(),
            net.input().channels(),
            net.input().name()
        )));
    }
    let info = ModelInfo {
        arch: net.arch().name().into(),
        input: net.input().name().into(),
        variant: None,
        preset: None,
        checkpoint_epoch: None,
        channel_size: published.channel_size,
    };
    let mut config = crate::model::CfraSettings::paper();
    config.input_size = net.input_size();
    let network = crate::model::NetworkSettings {
        arch: net.arch(),
        config,
        variant: crate::model::Variant::Full,
        input: net.input(),
        channel_size: published.channel_size,
        dropout: published.channel_size.map(|_| 0.0),
    };
    Ok(Loaded {
        net,
        info,
        network,
        weights: published.weights,
        sidecar: None,
    })
}
