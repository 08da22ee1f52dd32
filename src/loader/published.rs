//! Weights published by a network's authors, loaded without a sidecar: a PyTorch file (read by
//! `crate::torch_file`, nothing executed) or its `cfra import` safetensors. The architecture is
//! recognised from the parameter names and shapes ([`recognise`]): GR-ConvNet by its 9x9 `conv1` and
//! residual blocks (`res1.conv1.weight`), GG-CNN by its `conv1` and transposed convolutions
//! (`convt3.weight`), GG-CNN2 by its 11x11 `features.0.weight`; the input channels are those of the
//! first convolution. Our parameter names are their authors' names, so the only mapping is dropping
//! the `module.` prefix that `nn.DataParallel` adds. A file whose names fit no architecture, or that
//! lacks a tensor the recognised one needs, is refused naming what is missing.

use crate::model::ggcnn::{self, GgCnn};
use crate::model::grconvnet::GrConvNet;
use crate::model::{Arch, GraspNet};
use crate::{Error, Result};
use candle_core::{DType, Device};
use candle_nn::VarBuilder;
use std::collections::HashMap;
use std::path::Path;

/// A published network as loaded, with what reports say of it.
pub struct Published {
    pub net: Box<dyn GraspNet>,
    /// The tensors it was built from, by our names.
    pub weights: HashMap<String, candle_core::Tensor>,
    /// GR-ConvNet's channel size (none for the other architectures).
    pub channel_size: Option<usize>,
}

/// The prefix `nn.DataParallel` puts before every name of the module it wraps.
const DATA_PARALLEL: &str = "module.";

/// The names as our networks have them: `module.` dropped where every name has it.
pub fn map_names<M, V>(tensors: M) -> M
where
    M: IntoIterator<Item = (String, V)> + FromIterator<(String, V)>,
    for<'a> &'a M: IntoIterator<Item = (&'a String, &'a V)>,
{
    let names: Vec<&String> = (&tensors).into_iter().map(|(k, _)| k).collect();
    if !names.is_empty() && names.iter().all(|k| k.starts_with(DATA_PARALLEL)) {
        tensors
            .into_iter()
            .map(|(k, v)| (k[DATA_PARALLEL.len()..].to_string(), v))
            .collect()
    } else {
        tensors
    }
}

/// The architecture whose names and shapes `shapes` has, with the channels its first layer takes.
pub fn recognise(shapes: &HashMap<String, Vec<usize>>) -> Option<(Arch, usize)> {
    let kernel = |name: &str, k: usize| match shapes.get(name).map(Vec::as_slice) {
        Some(&[_, cin, kh, kw]) if kh == k && kw == k => Some(cin),
        _ => None,
    };
    let has = |name: &str| shapes.contains_key(name);
    if let Some(cin) = kernel("conv1.weight", 9) {
        if has("res1.conv1.weight") {
            return Some((Arch::GrConvNet, cin));
        }
        if has("convt3.weight") {
            return Some((Arch::GgCnn, cin));
        }
    }
    kernel("features.0.weight", 11).map(|cin| (Arch::GgCnn2, cin))
}

/// Loads the published weights at `path`, as `given` (or the architecture recognised), run at
/// `input_size` (none: the architecture's authors' size, 224 for GR-ConvNet).
pub fn load(
    path: &Path,
    given: Option<Arch>,
    input_size: Option<usize>,
    device: &Device,
) -> Result<Published> {
    let bad = |m: String| Error::format(path, m);
    let tensors = if path.extension().is_some_and(|e| e == "safetensors") {
        candle_core::safetensors::load(path, device).map_err(|e| bad(e.to_string()))?
    } else {
        crate::torch_file::to_candle(&crate::torch_file::read(path)?, device)?
    };
    let tensors = map_names(tensors);
    let shapes = tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.dims().to_vec()))
        .collect();
    let (arch, channels) = recognise(&shapes).ok_or_else(|| {
        bad(format!(
            "not weights of a known network: no GR-ConvNet `conv1.weight` (9x9) with \
             `res1.conv1.weight`, no GG-CNN `conv1.weight` with `convt3.weight`, no GG-CNN2 \
             `features.0.weight` (11x11) among its {} tensors",
            tensors.len()
        ))
    })?;
    if let Some(given) = given.filter(|&g| g != arch) {
        return Err(bad(format!(
            "given as {} but its parameters are {}'s",
            given.title(),
            arch.title()
        )));
    }
    let size = input_size
        .or(ggcnn::authors_input_size(arch))
        .unwrap_or(crate::input::CORNELL_CROP);
    if ![1, 3, 4].contains(&channels) {
        return Err(bad(format!(
            "its first layer takes {channels} channels; cfra feeds 1 (depth), 3 (RGB) or 4 (RGB-D)"
        )));
    }
    ggcnn::check_input_size(arch, size).map_err(&bad)?;
    let weights = tensors.clone();
    let vb = VarBuilder::from_tensors(tensors, DType::F32, device);
    let missing = |e: candle_core::Error| bad(format!("not {} weights: {e}", arch.title()));
    Ok(match arch {
        Arch::GrConvNet => {
            let config = GrConvNet::config_of(&vb)
                .ok_or_else(|| bad("not GR-ConvNet weights (no 9x9 `conv1.weight`)".into()))?;
            let mut net = GrConvNet::new(config, vb).map_err(missing)?;
            net.input_size = size;
            Published {
                net: Box::new(net),
                weights,
                channel_size: Some(config.channel_size),
            }
        }
        Arch::GgCnn | Arch::GgCnn2 => Published {
            net: Box::new(GgCnn::new(arch, channels, size, vb).map_err(missing)?),
            weights,
            channel_size: None,
        },
        Arch::Cfra => unreachable!("`recognise` never names CFRA"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Tensor;

    fn shapes(entries: &[(&str, &[usize])]) -> HashMap<String, Vec<usize>> {
        entries
            .iter()
            .map(|(k, s)| (k.to_string(), s.to_vec()))
            .collect()
    }

    #[test]
    fn each_architecture_is_told_by_its_names_and_shapes() {
        let gr = shapes(&[
            ("conv1.weight", &[16, 4, 9, 9]),
            ("res1.conv1.weight", &[128, 128, 3, 3]),
        ]);
        assert_eq!(recognise(&gr), Some((Arch::GrConvNet, 4)));
        let gg = shapes(&[
            ("conv1.weight", &[32, 1, 9, 9]),
            ("convt3.weight", &[16, 32, 9, 9]),
        ]);
        assert_eq!(recognise(&gg), Some((Arch::GgCnn, 1)));
        let gg2 = shapes(&[("features.0.weight", &[16, 3, 11, 11])]);
        assert_eq!(recognise(&gg2), Some((Arch::GgCnn2, 3)));
        // A 9x9 first layer alone, or an 11x11 one under another name, is none of them.
        assert_eq!(
            recognise(&shapes(&[("conv1.weight", &[32, 1, 9, 9])])),
            None
        );
        assert_eq!(
            recognise(&shapes(&[("conv1.weight", &[16, 1, 11, 11])])),
            None
        );
        assert_eq!(recognise(&HashMap::new()), None);
    }

    #[test]
    fn data_parallel_names_lose_their_prefix_only_when_all_have_it() {
        let t = Tensor::zeros(1, DType::F32, &Device::Cpu).unwrap();
        let wrapped: HashMap<_, _> = [("module.conv1.weight", t.clone()), ("module.x", t.clone())]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        let mut names: Vec<_> = map_names(wrapped).into_keys().collect::<Vec<_>>();
        names.sort();
        assert_eq!(names, ["conv1.weight", "x"]);
        let mixed: HashMap<_, _> = [("module.conv1.weight", t.clone()), ("conv2.weight", t)]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        assert!(map_names(mixed).contains_key("module.conv1.weight"));
    }
}
