//! One predictor: a network on a device, with the preprocessing of the protocol it runs under and the
//! decoding of its maps. Every command that runs a network goes through it: training's validation,
//! `eval --model`, `reproduce`, `visualize --model` (dataset samples, scored exactly as evaluation scores
//! them) and `predict` (a lone picture, no dataset and no labels).
//!
//! Samples are viewed as the protocol views them (`pipeline`), batched, run in inference mode, decoded
//! into the first `top_k` grasps and scored in the view's frame by `metric::score_image`, Jacquard's
//! truths truncated under `compat` as the reference holds them (`eval::resized_truths`). A lone
//! picture is viewed label-free (the `strict` view: centred crop or whole image) and its grasps are
//! mapped back to the picture's own pixels.

use crate::dataset::{Dataset, Sample};
use crate::decode::{decode, decode_rects, Maps, ScoredGrasp};
use crate::eval::{resized_truths, EvalReport, EvalSettings, ImageResult, Timing};
use crate::grasp::Rect;
use crate::metric::{self, MetricSettings};
use crate::model::GraspNet;
use crate::pipeline::{view_picture, Example, Framing, ImageFiles, Picture, Source, ViewSettings};
use crate::protocol::Protocol;
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use rayon::prelude::*;
use std::time::Instant;

/// A network ready to predict.
pub struct Predictor<'a> {
    net: &'a dyn GraspNet,
    device: &'a Device,
    /// Where dataset samples' examples come from (the pictures, or an input cache).
    source: Source<'a>,
}

/// One sample through the network: its example (view, truths in the view), maps, the decoded
/// rectangles (in the view's frame, best first) and the score.
pub struct Scored {
    pub example: Example,
    pub maps: Maps,
    pub predicted: Vec<Rect>,
    pub result: ImageResult,
}

impl<'a> Predictor<'a> {
    pub fn new(net: &'a dyn GraspNet, device: &'a Device) -> Predictor<'a> {
        Predictor {
            net,
            device,
            source: Source::Files,
        }
    }

    /// The same network reading dataset samples from `source` (an input cache checked for this
    /// network's views by `Cache::check`).
    pub fn with_source(self, source: Source<'a>) -> Predictor<'a> {
        Predictor { source, ..self }
    }

    /// How this network's inputs are viewed under `protocol` (no augmentation).
    pub fn view_settings(&self, protocol: Protocol) -> ViewSettings {
        ViewSettings::for_input(&self.net.network_input(), protocol, false)
    }

    /// The network's maps of a batch of examples (inference mode; the time includes moving the output
    /// to the CPU).
    pub fn maps(&self, examples: &[Example]) -> Result<Vec<Maps>> {
        let (x, _) = batch_tensors(examples, self.net.input().channels(), self.device)?;
        let out = self.net.infer_maps(&x)?.to_device(&Device::Cpu)?;
        (0..examples.len()).map(|i| maps_of(&out, i)).collect()
    }

    /// Runs samples in batches of `batch` and scores each as evaluation does, handing every image to
    /// `visit` in order; returns the timing.
    pub fn run(
        &self,
        dataset: &Dataset,
        samples: &[&Sample],
        protocol: Protocol,
        params: &MetricSettings,
        batch: usize,
        mut visit: impl FnMut(Scored),
    ) -> Result<Timing> {
        let decode_params = protocol.decode();
        self.run_maps(dataset, samples, protocol, batch, |_, example, maps| {
            let rects = decode_rects(&maps, &decode_params, params.top_k);
            let truths = resized_truths(dataset.format, protocol, &example.truths);
            let result = metric::score_image(&example.id, &rects, &truths, params);
            visit(Scored {
                example,
                maps,
                predicted: rects,
                result,
            });
        })
    }

    /// Runs samples in batches of `batch` in `protocol`'s view, handing every image's sample, example and
    /// maps to `visit` in order; returns the timing (`visit`'s work counts in the end-to-end time).
    fn run_maps(
        &self,
        dataset: &Dataset,
        samples: &[&Sample],
        protocol: Protocol,
        batch: usize,
        mut visit: impl FnMut(&Sample, Example, Maps),
    ) -> Result<Timing> {
        let policy = self.view_settings(protocol);
        let input = self.net.input();
        let source = self.source;
        let (mut net_ms, mut all_ms) = (Vec::new(), Vec::new());
        // The next batch's examples load while this one runs; a batch's end-to-end time counts its
        // loading as if it had not overlapped.
        let chunks: Vec<&[&Sample]> = samples.chunks(batch.max(1)).collect();
        let load = |k: usize| {
            let start = Instant::now();
            let examples = chunks[k]
                .par_iter()
                .map(|s| source.load(dataset, s, input, &policy, None))
                .collect::<Result<Vec<Example>>>()?;
            Ok::<_, Error>((examples, start.elapsed()))
        };
        crate::pipeline::one_ahead(0..chunks.len(), load, |k, (examples, loading)| {
            let start = Instant::now();
            let n = examples.len() as f64;
            let all_maps = self.maps(&examples)?;
            net_ms.push(start.elapsed().as_secs_f64() * 1e3 / n);
            for ((sample, example), maps) in chunks[k].iter().zip(examples).zip(all_maps) {
                visit(sample, example, maps);
            }
            all_ms.push((start.elapsed() + loading).as_secs_f64() * 1e3 / n);
            Ok(())
        })?;
        Ok(Timing {
            network_ms_per_image: crate::stats::median(&mut net_ms),
            end_to_end_ms_per_image: crate::stats::median(&mut all_ms),
        })
    }

    /// The per-image results of samples, and the timing.
    pub fn evaluate_samples(
        &self,
        dataset: &Dataset,
        samples: &[&Sample],
        protocol: Protocol,
        params: &MetricSettings,
        batch: usize,
    ) -> Result<(Vec<ImageResult>, Timing)> {
        let mut results = Vec::with_capacity(samples.len());
        let timing = self.run(dataset, samples, protocol, params, batch, |s| {
            results.push(s.result)
        })?;
        Ok((results, timing))
    }

    /// Evaluates the samples `ids` of a dataset under `config`: the report, with the timing, and the
    /// per-image results.
    pub fn evaluate(
        &self,
        dataset: &Dataset,
        ids: &[String],
        config: &EvalSettings,
        batch: usize,
    ) -> Result<(EvalReport, Vec<ImageResult>)> {
        let samples = pick(dataset, ids)?;
        let (results, timing) =
            self.evaluate_samples(dataset, &samples, config.protocol, &config.metric, batch)?;
        let mut report = EvalReport::new(dataset, config, &results, 0);
        report.timing = Some(timing);
        Ok((report, results))
    }

    /// Evaluates the samples `ids` under every one of `configs` (`eval --protocol all`): the network
    /// runs once for each distinct view among them ([`Protocol::view`]: the label-centred protocols
    /// share one pass; `strict`'s label-free crop needs its own, except where every protocol resizes
    /// the whole image), and each protocol decodes the maps and scores its own truths (its rounding,
    /// mapped through the example's view, truncated where it scores in the network's frame). Reports
    /// in the order of `configs`, each with the timing of its pass.
    pub fn evaluate_protocols(
        &self,
        dataset: &Dataset,
        ids: &[String],
        configs: &[EvalSettings],
        batch: usize,
    ) -> Result<Vec<(EvalReport, Vec<ImageResult>)>> {
        let samples = pick(dataset, ids)?;
        let mut results: Vec<Vec<ImageResult>> = vec![Vec::new(); configs.len()];
        let mut timings: Vec<Option<Timing>> = vec![None; configs.len()];
        let resized = dataset.format.framing() == Framing::Resize;
        let view_of = |p: Protocol| {
            if resized {
                Protocol::GrConvNet
            } else {
                p.view()
            }
        };
        let mut views: Vec<Protocol> = configs.iter().map(|c| view_of(c.protocol)).collect();
        views.sort();
        views.dedup();
        for view in views {
            let members: Vec<usize> = (0..configs.len())
                .filter(|&k| view_of(configs[k].protocol) == view)
                .collect();
            let decoders: Vec<_> = members
                .iter()
                .map(|&k| configs[k].protocol.decode())
                .collect();
            let timing =
                self.run_maps(dataset, &samples, view, batch, |sample, example, maps| {
                    for (&k, decoder) in members.iter().zip(&decoders) {
                        let (protocol, params) = (configs[k].protocol, &configs[k].metric);
                        let rects = decode_rects(&maps, decoder, params.top_k);
                        let in_view: Vec<Rect> = protocol
                            .truth_rects(dataset, sample)
                            .iter()
                            .map(|r| example.view.rect_to_view(r))
                            .collect();
                        let truths = resized_truths(dataset.format, protocol, &in_view);
                        results[k].push(metric::score_image(&example.id, &rects, &truths, params));
                    }
                })?;
            for &k in &members {
                timings[k] = Some(timing.clone());
            }
        }
        Ok(configs
            .iter()
            .zip(results)
            .zip(timings)
            .map(|((config, results), timing)| {
                let mut report = EvalReport::new(dataset, config, &results, 0);
                report.timing = timing;
                (report, results)
            })
            .collect())
    }

    /// The best `top_k` grasps of a lone picture, in its own pixels, decoded under `protocol`, and the
    /// raw maps. Without labels the picture is viewed label-free (the `strict` view).
    pub fn predict(
        &self,
        files: ImageFiles,
        framing: Framing,
        top_k: usize,
        protocol: Protocol,
    ) -> Result<(Vec<ScoredGrasp>, Maps)> {
        let picture = Picture::read(files, self.net.input())?;
        self.predict_picture(files.id, &picture, framing, top_k, protocol)
    }

    /// [`Predictor::predict`] of a picture held in memory (`id` names it in errors).
    pub fn predict_picture(
        &self,
        id: &str,
        picture: &Picture,
        framing: Framing,
        top_k: usize,
        protocol: Protocol,
    ) -> Result<(Vec<ScoredGrasp>, Maps)> {
        let policy = self.view_settings(Protocol::Strict);
        let ex = view_picture(id, picture, framing, self.net.input(), &policy)?;
        let maps = self
            .maps(std::slice::from_ref(&ex))?
            .pop()
            .expect("one map a picture");
        let grasps = decode(&maps, &protocol.decode(), top_k)
            .into_iter()
            .map(|g| ScoredGrasp {
                grasp: ex.view.grasp_to_original(&g.grasp),
                quality: g.quality,
            })
            .collect();
        Ok((grasps, maps))
    }
}

/// Stacks examples into (input, target) tensors.
pub fn batch_tensors(
    examples: &[Example],
    channels: usize,
    device: &Device,
) -> candle_core::Result<(Tensor, Tensor)> {
    let s = examples[0].view.size;
    let b = examples.len();
    let (input, target) = crate::pipeline::stacked(examples);
    Ok((
        Tensor::from_vec(input, (b, channels, s, s), device)?,
        Tensor::from_vec(target, (b, 4, s, s), device)?,
    ))
}

/// Maps of image `i` of a (B, 4, S, S) output.
pub fn maps_of(output: &Tensor, i: usize) -> Result<Maps> {
    let (_, _, h, w) = output.dims4()?;
    let planes: Vec<Vec<f32>> = (0..4)
        .map(|k| output.get(i)?.get(k)?.flatten_all()?.to_vec1::<f32>())
        .collect::<candle_core::Result<_>>()?;
    let widen = |v: &Vec<f32>| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    Maps::new(
        h,
        w,
        widen(&planes[0]),
        widen(&planes[1]),
        widen(&planes[2]),
        widen(&planes[3]),
    )
}

/// Samples of the dataset by id, in the order given.
pub fn pick<'a>(dataset: &'a Dataset, ids: &[String]) -> Result<Vec<&'a Sample>> {
    ids.iter()
        .map(|id| Ok(&dataset.samples[place(dataset, id)?]))
        .collect()
}

/// The place among the dataset's samples of the sample a split names.
pub fn place(dataset: &Dataset, id: &str) -> Result<usize> {
    dataset
        .position(id)
        .ok_or_else(|| Error::Invalid(format!("the split names {id}, which the dataset lacks")))
}
