//! A network as an ONNX model file (`cfra export`): its inference pass as a graph (each network's
//! `export`, written beside its `run`), the input `x` in the pipeline's channel order, and in the
//! metadata what a user needs to feed it and read it.

use super::GraspNet;
use crate::input::{Input, Normalisation, WIDTH_SCALE};
use crate::onnx::{self, Graph, Metadata};
use candle_core::Result;

/// The channels of `x`, in order.
pub fn channel_order(input: Input) -> &'static str {
    match input {
        Input::Rgb => "R,G,B",
        Input::Depth => "depth",
        Input::Rgbd => "R,G,B,depth",
    }
}

/// How each channel of the input is made from a picture, as the pipeline makes it.
fn normalisation_text(input: Input, normalisation: Normalisation) -> String {
    let rgb = match normalisation {
        Normalisation::SharedMean => "R, G, B: value / 255 minus one mean over the three planes",
        Normalisation::PerChannelMean => "R, G, B: value / 255 minus each plane's own mean",
    };
    let depth = "depth: metres minus the view's mean, clipped to [-1, 1]";
    match input {
        Input::Rgb => rgb.to_string(),
        Input::Depth => depth.to_string(),
        Input::Rgbd => format!("{rgb}; {depth}"),
    }
}

/// The ONNX model file of `net`; `extra` adds metadata entries (what the network is: arch, variant).
pub fn onnx_bytes(net: &dyn GraspNet, extra: &[(&str, String)]) -> Result<Vec<u8>> {
    let mut graph = Graph::default();
    let maps = net.export(&mut graph, "x")?;
    let input = net.input();
    let size = net.input_size();
    let mut entries = vec![
        ("input_size".to_string(), size.to_string()),
        (
            "channel_order".to_string(),
            channel_order(input).to_string(),
        ),
        (
            "normalisation".to_string(),
            normalisation_text(input, net.normalisation()),
        ),
        ("width_scale".to_string(), WIDTH_SCALE.to_string()),
        (
            "window".to_string(),
            format!(
                "{}: the side of the window cut from a Cornell-style picture (then resampled to \
                 input_size); a resized dataset's picture is resampled whole",
                net.arch_settings().window
            ),
        ),
        (
            "outputs".to_string(),
            format!(
                "q, cos (of twice the angle), sin (of twice the angle), width: each (batch, 1, \
                 {size}, {size}); the opening in input pixels is width x {WIDTH_SCALE}"
            ),
        ),
    ];
    entries.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
    let name = net.arch().title();
    Ok(onnx::model_bytes(
        graph,
        &maps,
        input.channels(),
        size,
        name,
        &Metadata { entries },
    ))
}
