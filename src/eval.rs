//! Scoring predictions against a dataset's truth rectangles: `cfra eval --predictions`.
//!
//! Predictions come as CSV, header `image,x,y,angle,width,height,quality` (columns in any order), one row
//! per predicted grasp in pixels of the original image, angle in radians. Every truth sample is scored: a
//! sample with no prediction fails, and so does one with no readable truth rectangle. A prediction naming a
//! sample the dataset does not have is an error that lists the unknown ids. A malformed row (a missing or
//! non-finite value) is an error naming file and line: a predictions file is machine output, so a bad row
//! means the producer is broken and the score would be wrong.
//!
//! Predictions of an image are ranked by decreasing quality; equal qualities keep file order. Under
//! `compat`, Cornell-format truth corners are rounded half to even as the reference reader rounds them,
//! and Jacquard is scored where the reference scores it: in the network's frame, truths and predictions
//! scaled by `jacquard_size / 1024` (300 in the CFRA paper's setting), the truths then truncated to
//! integers as the reference's test-time `rotate(0)` / `zoom(1)` leave them. `strict` scores in the file's
//! pixels (its exact IoU does not change under a uniform scaling).

use crate::dataset::Dataset;
use crate::grasp::{Grasp, Rect};
use crate::loader::ModelInfo;
pub use crate::metric::ImageResult;
use crate::metric::{self, MetricSettings, Summary, SweepPoint};
use crate::protocol::Protocol;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One predicted grasp and where it was read.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub grasp: Grasp,
    pub quality: f64,
}

/// Predictions per sample id, each list best first.
pub type Predictions = BTreeMap<String, Vec<Prediction>>;

const COLUMNS: [&str; 7] = ["image", "x", "y", "angle", "width", "height", "quality"];

/// Reads a predictions CSV into lists by id.
pub fn read_predictions(path: &Path) -> Result<Predictions> {
    let mut out: Predictions = BTreeMap::new();
    for_each_prediction(path, |image, prediction| match out.get_mut(image) {
        Some(list) => list.push(prediction),
        None => {
            out.insert(image.to_string(), vec![prediction]);
        }
    })?;
    for list in out.values_mut() {
        best_first(list);
    }
    Ok(out)
}

/// Streams a predictions CSV row by row (the file is never held whole): `row(image, prediction)` for
/// each, in file order; a malformed row is an error naming file and line.
fn for_each_prediction(path: &Path, mut row: impl FnMut(&str, Prediction)) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(std::io::BufReader::with_capacity(1 << 20, file));
    let headers = reader
        .headers()
        .map_err(|e| Error::parse(path, 1, format!("cannot read the header: {e}")))?
        .clone();
    let mut index = [0usize; 7];
    for (slot, name) in index.iter_mut().zip(COLUMNS) {
        *slot = headers.iter().position(|h| h == name).ok_or_else(|| {
            Error::parse(
                path,
                1,
                format!(
                    "header lacks column {name:?} (expected {})",
                    COLUMNS.join(",")
                ),
            )
        })?;
    }
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => return Ok(()),
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                return Err(Error::parse(path, line, format!("unreadable row: {e}")));
            }
        }
        let line = record.position().map_or(0, |p| p.line() as usize);
        let field = |k: usize| record.get(index[k]).unwrap_or("");
        let number = |k: usize| -> Result<f64> {
            let text = field(k);
            match text.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ if text.is_empty() => {
                    Err(Error::parse(path, line, format!("missing {}", COLUMNS[k])))
                }
                _ => Err(Error::parse(
                    path,
                    line,
                    format!("{} is {text:?}, not a finite number", COLUMNS[k]),
                )),
            }
        };
        let image = field(0);
        if image.is_empty() {
            return Err(Error::parse(path, line, "missing image id"));
        }
        let prediction = Prediction {
            grasp: Grasp {
                x: number(1)?,
                y: number(2)?,
                angle: number(3)?,
                opening: number(4)?,
                jaw: number(5)?,
            },
            quality: number(6)?,
        };
        let g = &prediction.grasp;
        crate::limits::check_grasp(g.x, g.y, g.opening, g.jaw)
            .map_err(|m| Error::parse(path, line, m))?;
        row(image, prediction);
    }
}

/// Predictions as scoring reads them: a sample's list (best first) by its position in the dataset
/// scored or by its id.
pub trait PredictionSet: Sync {
    /// The predictions of the sample at `position` with this `id`; `None` where it has none.
    fn of(&self, position: usize, id: &str) -> Option<&[Prediction]>;
    /// The ids of predicted images that `dataset` does not have, sorted.
    fn unknown(&self, dataset: &Dataset) -> Vec<String>;
}

impl PredictionSet for Predictions {
    fn of(&self, _position: usize, id: &str) -> Option<&[Prediction]> {
        self.get(id).map(Vec::as_slice)
    }

    fn unknown(&self, dataset: &Dataset) -> Vec<String> {
        self.keys()
            .filter(|id| dataset.sample(id).is_none())
            .cloned()
            .collect()
    }
}

/// A predictions CSV streamed into the samples of the dataset scored, by position (no id is kept for a
/// known image; [`stream_predictions`]).
#[derive(Debug, Default)]
pub struct Placed {
    lists: Vec<Vec<Prediction>>,
    unknown: std::collections::BTreeSet<String>,
    /// Images of the whole dataset outside the set scored (another fold's), whose rows were dropped.
    pub outside: usize,
}

impl PredictionSet for Placed {
    fn of(&self, position: usize, _id: &str) -> Option<&[Prediction]> {
        self.lists
            .get(position)
            .filter(|l| !l.is_empty())
            .map(Vec::as_slice)
    }

    fn unknown(&self, _dataset: &Dataset) -> Vec<String> {
        self.unknown.iter().cloned().collect()
    }
}

/// Streams the predictions CSV at `path` into the samples of `scored` (a fold of `whole`, or `whole`
/// itself): rows of images of `whole` outside `scored` are dropped and counted; rows of images `whole`
/// does not have are kept as unknown ids, which scoring refuses. Memory grows with the predictions of
/// the images scored, never with the file.
pub fn stream_predictions(path: &Path, scored: &Dataset, whole: &Dataset) -> Result<Placed> {
    let mut placed = Placed {
        lists: vec![Vec::new(); scored.samples.len()],
        ..Placed::default()
    };
    let mut outside = std::collections::HashSet::new();
    for_each_prediction(path, |image, prediction| match scored.position(image) {
        Some(at) => placed.lists[at].push(prediction),
        None if whole.position(image).is_some() => {
            if !outside.contains(image) {
                outside.insert(image.to_string());
            }
        }
        None => {
            if !placed.unknown.contains(image) {
                placed.unknown.insert(image.to_string());
            }
        }
    })?;
    placed.outside = outside.len();
    placed.lists.par_iter_mut().for_each(|l| best_first(l));
    Ok(placed)
}

/// Orders one image's predictions best quality first; equal qualities keep their order (the sort is
/// stable: a CSV's ties stay in file order).
pub fn best_first(list: &mut [Prediction]) {
    list.sort_by(|a, b| b.quality.total_cmp(&a.quality));
}

/// How to score.
#[derive(Debug, Clone)]
pub struct EvalSettings {
    pub protocol: Protocol,
    pub metric: MetricSettings,
    /// The network input size Jacquard is scored at under `compat`.
    pub jacquard_size: usize,
}

/// The CFRA paper's Jacquard input size, where `compat` scores Jacquard by default.
pub const JACQUARD_COMPAT_SIZE: usize = 300;

impl EvalSettings {
    pub fn new(protocol: Protocol) -> Self {
        EvalSettings {
            protocol,
            metric: protocol.metric(),
            jacquard_size: JACQUARD_COMPAT_SIZE,
        }
    }

    /// The factor from file pixels to the frame this protocol scores `format` in (1: the file's).
    pub fn scoring_scale(&self, format: crate::dataset::Format) -> f64 {
        match format.resized_from() {
            Some(side) if self.protocol.scores_in_network_frame() => {
                self.jacquard_size as f64 / side
            }
            _ => 1.0,
        }
    }
}

/// Truth rectangles already in a resized frame (Jacquard under the reference protocols), as the
/// reference holds them at test time: truncated to integers. Other formats and protocols keep them.
pub fn resized_truths(
    format: crate::dataset::Format,
    protocol: Protocol,
    truths: &[Rect],
) -> Vec<Rect> {
    if protocol.scores_in_network_frame() && format.resized_from().is_some() {
        truths.iter().map(Rect::truncated).collect()
    } else {
        truths.to_vec()
    }
}

/// What `cfra eval` reports, for predictions read from a CSV and for a network run here alike: one set of
/// JSON field names (docs/protocol.md lists them); `model` and `timing` appear for a network only.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub protocol: Protocol,
    pub format: String,
    pub images: usize,
    pub correct: usize,
    pub accuracy: f64,
    pub top_k: usize,
    pub iou_threshold: f64,
    pub angle_threshold_deg: f64,
    pub iou_mode: metric::IouMode,
    pub sweep: Vec<SweepPoint>,
    /// Scored samples that had no prediction at all (they count as failures).
    pub without_predictions: usize,
    /// Scored samples without any readable truth rectangle (they count as failures).
    pub without_truth: usize,
    /// Truth rectangles skipped as unreadable while reading the dataset.
    pub skipped_truth_rectangles: usize,
    /// The network that made the predictions, where one ran here.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelInfo>,
    /// How long the network took, where one ran here.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<Timing>,
}

/// Timing of a model evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// Median milliseconds per image of the network alone (forward of a batch / its size).
    pub network_ms_per_image: f64,
    /// Median milliseconds per image from reading the files to the score.
    pub end_to_end_ms_per_image: f64,
}

impl EvalReport {
    /// The report of `results`, scored under `config` on samples of `dataset`; `without_predictions` of
    /// them had no prediction.
    pub fn new(
        dataset: &Dataset,
        config: &EvalSettings,
        results: &[ImageResult],
        without_predictions: usize,
    ) -> EvalReport {
        let params = &config.metric;
        let summary = metric::summarize(results);
        let truthless: std::collections::HashSet<&str> = dataset
            .samples
            .iter()
            .filter(|s| s.positives.is_empty())
            .map(|s| s.id.as_str())
            .collect();
        EvalReport {
            protocol: config.protocol,
            format: dataset.format.name().to_string(),
            images: summary.images,
            correct: summary.correct,
            accuracy: summary.accuracy,
            top_k: params.top_k,
            iou_threshold: params.iou_threshold,
            angle_threshold_deg: params.angle_threshold_deg(),
            iou_mode: params.iou_mode,
            sweep: summary.sweep,
            without_predictions,
            without_truth: results
                .iter()
                .filter(|r| truthless.contains(r.image.as_str()))
                .count(),
            skipped_truth_rectangles: dataset.skipped,
            model: None,
            timing: None,
        }
    }

    /// The accuracy and the sweep.
    pub fn summary(&self) -> Summary {
        Summary {
            images: self.images,
            correct: self.correct,
            accuracy: self.accuracy,
            sweep: self.sweep.clone(),
        }
    }
}

/// Scores predictions against every sample of the dataset.
pub fn evaluate(
    dataset: &Dataset,
    predictions: &impl PredictionSet,
    config: &EvalSettings,
) -> Result<(EvalReport, Vec<ImageResult>)> {
    let unknown = predictions.unknown(dataset);
    if !unknown.is_empty() {
        let shown: Vec<&str> = unknown.iter().take(20).map(String::as_str).collect();
        return Err(Error::Invalid(format!(
            "predictions name {} image(s) the dataset {} does not have: {}{}",
            unknown.len(),
            dataset.root.display(),
            shown.join(", "),
            if unknown.len() > shown.len() {
                ", ..."
            } else {
                ""
            }
        )));
    }
    let params = &config.metric;
    let scale = config.scoring_scale(dataset.format);
    let results: Vec<ImageResult> = dataset
        .samples
        .par_iter()
        .enumerate()
        .map(|(at, sample)| {
            let predicted: Vec<Rect> = predictions
                .of(at, &sample.id)
                .map(|list| {
                    list.iter()
                        .take(params.top_k)
                        .map(|p| p.grasp.to_rect().scaled(scale))
                        .collect()
                })
                .unwrap_or_default();
            let truths: Vec<Rect> = config
                .protocol
                .truth_rects(dataset, sample)
                .iter()
                .map(|r| r.scaled(scale))
                .collect();
            let truths = resized_truths(dataset.format, config.protocol, &truths);
            metric::score_image(&sample.id, &predicted, &truths, params)
        })
        .collect();
    let without_predictions = dataset
        .samples
        .iter()
        .enumerate()
        .filter(|(at, s)| predictions.of(*at, &s.id).is_none())
        .count();
    let report = EvalReport::new(dataset, config, &results, without_predictions);
    Ok((report, results))
}

/// Writes `image,success,best_iou` atomically.
pub fn write_per_image(path: &Path, results: &[ImageResult]) -> Result<()> {
    let mut text = String::from("image,success,best_iou\n");
    for r in results {
        text.push_str(&format!("{},{},{:.6}\n", r.image, r.success, r.best_iou));
    }
    crate::files::write_atomic(path, text.as_bytes())
}

/// Writes `image,protocol,success,best_iou` atomically: a row an image and protocol, for several
/// protocols' results of the same images.
pub fn write_per_image_protocols(
    path: &Path,
    scored: &[(EvalReport, Vec<ImageResult>)],
) -> Result<()> {
    let mut text = String::from("image,protocol,success,best_iou\n");
    for (report, results) in scored {
        for r in results {
            let line = format!(
                "{},{},{},{:.6}\n",
                r.image, report.protocol, r.success, r.best_iou
            );
            text.push_str(&line);
        }
    }
    crate::files::write_atomic(path, text.as_bytes())
}

/// How many images two protocols decide differently.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct DecisionChanges {
    pub a: Protocol,
    pub b: Protocol,
    /// Images that succeed under one and fail under the other.
    pub changed: usize,
    /// Of those, the ones that succeed under `a` only.
    pub only_a: usize,
    pub only_b: usize,
}

/// One set of predictions (a CSV, or one network's maps) scored under several protocols: every
/// protocol's report and, for every pair, the images whose decision changes.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub reports: Vec<EvalReport>,
    pub changes: Vec<DecisionChanges>,
    /// Largest accuracy minus smallest, over the protocols (0 to 1).
    pub spread: f64,
}

impl Comparison {
    /// Compares protocols' per-image results of the same images (matched by image id).
    pub fn new(scored: Vec<(EvalReport, Vec<ImageResult>)>) -> Comparison {
        let decisions: Vec<BTreeMap<&str, bool>> = scored
            .iter()
            .map(|(_, results)| {
                results
                    .iter()
                    .map(|r| (r.image.as_str(), r.success))
                    .collect()
            })
            .collect();
        let mut changes = Vec::new();
        for i in 0..scored.len() {
            for j in i + 1..scored.len() {
                let (mut only_a, mut only_b) = (0, 0);
                for (id, &a) in &decisions[i] {
                    let b = decisions[j].get(id).copied().unwrap_or(false);
                    only_a += usize::from(a && !b);
                    only_b += usize::from(b && !a);
                }
                changes.push(DecisionChanges {
                    a: scored[i].0.protocol,
                    b: scored[j].0.protocol,
                    changed: only_a + only_b,
                    only_a,
                    only_b,
                });
            }
        }
        Comparison {
            spread: crate::stats::range(scored.iter().map(|(r, _)| r.accuracy)),
            reports: scored.into_iter().map(|(r, _)| r).collect(),
            changes,
        }
    }
}

/// Scores predictions under every one of `configs`.
pub fn evaluate_all(
    dataset: &Dataset,
    predictions: &impl PredictionSet,
    configs: &[EvalSettings],
) -> Result<Vec<(EvalReport, Vec<ImageResult>)>> {
    configs
        .iter()
        .map(|c| evaluate(dataset, predictions, c))
        .collect()
}
