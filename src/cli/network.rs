//! The flags that name and size a model for `--model` (`eval`, `predict`, `maps`, `visualize`), turned
//! into the loader's request (`cfra::loader`, which decides what the file is and loads it).

use cfra::input::Input;
use cfra::loader::{Loaded, Request};
use cfra::model::Arch;
use std::path::Path;

/// The flags that choose and size the network (`eval`, `predict`, `maps`, `visualize`).
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// The model's architecture: cfra, grconvnet (its authors' version 3), ggcnn, ggcnn2, or auto: the
    /// one a run folder's or checkpoint's sidecar names, else published weights recognised by their
    /// parameter names and shapes (a PyTorch file or its `cfra import` output).
    #[arg(long, default_value = "auto", value_parser = super::flags::arch_or_auto())]
    pub arch: ::std::option::Option<Arch>,
    /// With published weights: the input they take (checked against them).
    #[arg(long)]
    pub input: Option<Input>,
    /// With published weights: the size they run at (default: GG-CNN's authors' 300, else 224).
    #[arg(long, value_parser = super::bounded(2048))]
    pub input_size: Option<usize>,
}

impl NetworkArgs {
    /// What the loader is asked for.
    pub fn request(&self) -> Request {
        Request {
            arch: self.arch,
            input: self.input,
            input_size: self.input_size,
        }
    }
}

/// Loads the network `model` names, as `args` say.
pub fn load(
    model: &Path,
    args: &NetworkArgs,
    device: &candle_core::Device,
) -> anyhow::Result<Loaded> {
    Ok(cfra::loader::load(model, &args.request(), device)?)
}
