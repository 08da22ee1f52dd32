//! What the pictures are made from: a predictions CSV (grasps in original pixels, scored as
//! `cfra eval --predictions` scores them), saved maps (one npz an image, in the label-free `strict` view
//! that `cfra predict --maps` writes), or a trained model run here (in the view of the chosen protocol,
//! scored as `cfra eval --model` scores). Each gives one [`ImageView`] an image, in the view's frame.

use super::ImageView;
use crate::dataset::{Dataset, Sample};
use crate::decode::{decode_rects, Maps};
use crate::eval::Predictions;
use crate::metric::{score_image, MetricSettings};
use crate::model::GraspNet;
use crate::pipeline::{display_view, View};
use crate::predictor::Predictor;
use crate::protocol::Protocol;
use crate::Result;
use candle_core::Device;
use std::collections::BTreeMap;

fn metric(protocol: Protocol, top_k: usize) -> MetricSettings {
    let mut params = protocol.metric();
    params.top_k = top_k.max(1);
    params
}

/// Views of images with predictions from a CSV; images without predictions show none and fail.
pub fn from_predictions(
    dataset: &Dataset,
    samples: &[&Sample],
    predictions: &Predictions,
    protocol: Protocol,
    top_k: usize,
) -> Result<Vec<ImageView>> {
    let params = metric(protocol, top_k);
    samples
        .iter()
        .map(|s| {
            let (view, rgb, truths) =
                display_view(dataset, s, protocol, crate::input::CORNELL_CROP)?;
            let original: Vec<_> = predictions
                .get(&s.id)
                .map(|p| {
                    p.iter()
                        .take(params.top_k)
                        .map(|p| p.grasp.to_rect())
                        .collect()
                })
                .unwrap_or_default();
            let score = score_image(&s.id, &original, &protocol.truth_rects(dataset, s), &params);
            Ok(ImageView {
                id: s.id.clone(),
                rgb,
                truths,
                predicted: original.iter().map(|r| view.rect_to_view(r)).collect(),
                maps: None,
                success: score.success,
                best_iou: score.best_iou,
            })
        })
        .collect()
}

/// Decodes maps in a view and scores them there.
fn view_of_maps(
    id: &str,
    rgb: crate::dataset::images::Rgb,
    truths: Vec<crate::grasp::Rect>,
    maps: Maps,
    protocol: Protocol,
    params: &MetricSettings,
) -> ImageView {
    let predicted = decode_rects(&maps, &protocol.decode(), params.top_k);
    let score = score_image(id, &predicted, &truths, params);
    ImageView {
        id: id.to_string(),
        rgb,
        truths,
        predicted,
        maps: Some(maps),
        success: score.success,
        best_iou: score.best_iou,
    }
}

/// Views of images with saved maps (keyed by sample id), in the strict view at the maps' size.
pub fn from_maps(
    dataset: &Dataset,
    samples: &[&Sample],
    maps: &BTreeMap<String, Maps>,
    protocol: Protocol,
    top_k: usize,
) -> Result<Vec<ImageView>> {
    let params = metric(protocol, top_k);
    samples
        .iter()
        .map(|s| {
            let m = maps.get(&s.id).ok_or_else(|| {
                crate::Error::Invalid(format!("no maps were given for image {}", s.id))
            })?;
            let (_, rgb, truths) = display_view(dataset, s, Protocol::Strict, m.width)?;
            Ok(view_of_maps(
                &s.id,
                rgb,
                truths,
                m.clone(),
                protocol,
                &params,
            ))
        })
        .collect()
}

/// Views of images run through a model, in the protocol's view at the network's input size, each
/// decided as `cfra eval --model` decides it (the predictor's scoring).
pub fn from_model(
    dataset: &Dataset,
    samples: &[&Sample],
    net: &dyn GraspNet,
    protocol: Protocol,
    top_k: usize,
    device: &Device,
) -> Result<Vec<ImageView>> {
    let params = metric(protocol, top_k);
    let predictor = Predictor::new(net, device);
    let mut scored = Vec::with_capacity(samples.len());
    predictor.run(dataset, samples, protocol, &params, 8, |s| scored.push(s))?;
    samples
        .iter()
        .zip(scored)
        .map(|(s, scored)| {
            let (view, rgb, _): (View, _, _) =
                display_view(dataset, s, protocol, net.input_size())?;
            debug_assert_eq!(view, scored.example.view);
            Ok(ImageView {
                id: s.id.clone(),
                rgb,
                truths: scored.example.truths,
                predicted: scored.predicted,
                maps: Some(scored.maps),
                success: scored.result.success,
                best_iou: scored.result.best_iou,
            })
        })
        .collect()
}
