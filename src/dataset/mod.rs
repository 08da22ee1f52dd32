//! The dataset layer: discovering samples of the Cornell, Jacquard (V1 and V2), multi-object,
//! OCID-grasp, Grasp-Anything, VMRD and GraspNet-1Billion layouts, and reading their annotations with a
//! full account of what was skipped.
//!
//! A sample is identified by its annotation file: Cornell `NN/pcd0100cpos.txt` is `pcd0100`, Jacquard
//! `<hash>/0_<hash>_grasps.txt` is `0_<hash>`, multi-object `annotations/rgb_0000_annotations.txt` is
//! `rgb_0000`, OCID-grasp `<seq path>/Annotations/<img>.txt` is `<seq path>/<img>`, Grasp-Anything
//! `grasp_label_positive/<scene>_<obj>.pt` is `<scene>_<obj>`, VMRD `Grasps/<id>.txt` is `<id>`,
//! GraspNet `scenes/scene_0100/<camera>/rect/0000.npy` is `scene_0100/0000`. Samples are ordered by
//! the annotation file's path relative to the dataset root, compared as text, which is the order of
//! the reference's sorted `glob`. Cornell's `backgrounds/` folder is ignored.
//! A file that cannot be read, or a rectangle that cannot, is a [`Problem`] with file and line; the sample
//! or rectangle is skipped and counted and everything good is kept. Image and depth files are located here
//! (missing ones are `None`) but not opened: scoring needs the annotations alone.
//!
//! What differs between formats lives in one file a format (`cornell.rs`, `jacquard.rs`, `clutter.rs`,
//! `ocid.rs`, `grasp_anything.rs`, `vmrd.rs`, `graspnet.rs`, each a [`Layout`]); this module
//! discovers, reads and counts for all of them alike.

pub mod check;
pub mod clutter;
pub mod cornell;
pub mod grasp_anything;
pub mod graspnet;
pub mod images;
pub mod index;
pub mod jacquard;
pub mod layout;
pub mod listing;
pub mod ocid;
pub mod official;
pub mod pcd;
pub mod rects;
pub mod split;
pub mod synth;
pub mod vmrd;

use crate::grasp::Rect;
use crate::{Error, Result};
pub use layout::{Framing, FramingChoice, Layout};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The on-disk layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Cornell,
    Jacquard,
    /// The multi-object set of Chu, Xu and Vela (RA-L 2018), Cornell rectangle format.
    Clutter,
    Ocid,
    #[serde(rename = "grasp-anything")]
    GraspAnything,
    Vmrd,
    /// GraspNet-1Billion's rectangles of one camera.
    #[serde(rename = "graspnet-realsense")]
    GraspNetRealsense,
    #[serde(rename = "graspnet-kinect")]
    GraspNetKinect,
}

impl Format {
    /// Every format, in the order detection tries them (GraspNet: realsense before kinect).
    pub const ALL: [Format; 8] = [
        Format::Cornell,
        Format::Jacquard,
        Format::Clutter,
        Format::Ocid,
        Format::GraspAnything,
        Format::Vmrd,
        Format::GraspNetRealsense,
        Format::GraspNetKinect,
    ];

    /// Everything the tool knows of the format (its file in `dataset/`).
    pub fn layout(self) -> &'static dyn Layout {
        match self {
            Format::Cornell => &cornell::Cornell,
            Format::Jacquard => &jacquard::Jacquard,
            Format::Clutter => &clutter::Clutter,
            Format::Ocid => &ocid::Ocid,
            Format::GraspAnything => &grasp_anything::GraspAnything,
            Format::Vmrd => &vmrd::Vmrd,
            Format::GraspNetRealsense => &graspnet::REALSENSE,
            Format::GraspNetKinect => &graspnet::KINECT,
        }
    }

    pub fn name(self) -> &'static str {
        self.layout().name()
    }

    /// See [`Layout::resized_from`].
    pub fn resized_from(self) -> Option<f64> {
        self.layout().resized_from()
    }

    /// See [`Layout::rounds_corners`].
    pub fn rounds_corners(self) -> bool {
        self.layout().rounds_corners()
    }

    /// See [`Layout::framing`].
    pub fn framing(self) -> Framing {
        self.layout().framing()
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `--format` values: a layout, or detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FormatChoice {
    #[default]
    Auto,
    Given(Format),
}

impl std::str::FromStr for FormatChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        if s == "auto" {
            return Ok(FormatChoice::Auto);
        }
        Format::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .map(FormatChoice::Given)
            .ok_or_else(|| {
                let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
                format!(
                    "unknown format {s:?}: expected auto or {}",
                    names.join(", ")
                )
            })
    }
}

/// How a dataset is read: its format (or detection), and for GraspNet an optional score threshold.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    pub format: FormatChoice,
    /// GraspNet only: keep the rectangles whose score is at least this (`--min-score`); none keeps
    /// every row, as today's graspnetAPI returns the file. The API's old `fric_coef_thresh = t` is
    /// `min_score = 1.1 - t` (docs/datasets.md).
    pub min_score: Option<f64>,
}

impl From<FormatChoice> for Reading {
    fn from(format: FormatChoice) -> Reading {
        Reading {
            format,
            min_score: None,
        }
    }
}

impl Reading {
    /// What the index's stamp and name take in: the format chosen and the threshold.
    pub fn key(&self) -> String {
        let format = match self.format {
            FormatChoice::Auto => "auto",
            FormatChoice::Given(f) => f.name(),
        };
        match self.min_score {
            None => format.to_string(),
            Some(s) => format!("{format};min-score={:x}", s.to_bits()),
        }
    }
}

/// Something that was wrong with a file; the reader went on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub message: String,
}

impl Problem {
    pub fn at(file: &Path, line: usize, message: impl Into<String>) -> Self {
        Problem {
            file: file.to_path_buf(),
            line: Some(line),
            message: message.into(),
        }
    }

    /// The problem an error describes, at the error's own file and line when it names one.
    pub fn from_error(fallback: &Path, error: &Error) -> Self {
        match error {
            Error::Parse {
                path,
                line,
                message,
            } => Problem::at(path, *line, message.clone()),
            Error::Format { path, message } => Problem::file(path, message.clone()),
            Error::Io { path, source } => Problem::file(path, source.to_string()),
            other => Problem::file(fallback, other.to_string()),
        }
    }

    pub fn file(file: &Path, message: impl Into<String>) -> Self {
        Problem {
            file: file.to_path_buf(),
            line: None,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{line}: {}", self.file.display(), self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

/// One annotated image.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub id: String,
    /// The annotation file (positives).
    pub annotation: PathBuf,
    /// The object shown, where the layout says (Jacquard: the object folder) or a mapping gives it.
    pub object: Option<String>,
    pub rgb: Option<PathBuf>,
    pub depth: Option<PathBuf>,
    /// Cornell: the point cloud `pcdXXXX.txt`.
    pub point_cloud: Option<PathBuf>,
    /// Jacquard: stereo depth and mask.
    pub stereo_depth: Option<PathBuf>,
    pub mask: Option<PathBuf>,
    pub positives: Vec<Rect>,
    /// Cornell: `cneg.txt`.
    pub negatives: Vec<Rect>,
}

impl Sample {
    /// Its id with the exact bits of its positive and negative rectangles: what
    /// [`Dataset::annotation_fingerprint`] hashes.
    pub fn annotation_text(&self) -> String {
        let mut text = self.id.clone();
        for (sign, rects) in [('+', &self.positives), ('-', &self.negatives)] {
            for r in rects {
                text.push(sign);
                for v in r.corners.iter().flatten() {
                    text.push_str(&format!("{:x},", v.to_bits()));
                }
            }
        }
        text
    }

    /// The fingerprint of what its annotation file says (16 hex digits).
    pub fn annotation_fingerprint(&self) -> String {
        split::fingerprint([self.annotation_text().as_str()])
    }
}

/// A dataset as read: its samples, in reference order, and what could not be read.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub format: Format,
    pub samples: Vec<Sample>,
    /// Rectangles dropped as unreadable.
    pub skipped: usize,
    pub problems: Vec<Problem>,
    /// What the layout noted of the tree ([`Layout::notes`]).
    pub notes: Vec<String>,
    /// Sample positions by id, made on first use ([`Dataset::sample`]).
    by_id: std::sync::OnceLock<std::collections::HashMap<String, usize>>,
}

impl Dataset {
    /// Fingerprint of what the samples' annotation files say: each id with the exact bits of its
    /// positive and negative rectangles, in sample order (16 hex digits). An edited annotation changes
    /// it even where the ids stay; images are not read.
    pub fn annotation_fingerprint(&self) -> String {
        let texts: Vec<String> = self.samples.iter().map(Sample::annotation_text).collect();
        split::fingerprint(texts.iter().map(String::as_str))
    }

    /// Opens the dataset under `root` through its index ([`index::open`], settings from the
    /// environment: [`index::IndexSettings::from_env`]): read from the index where it is current, else
    /// read from the files (and the index written, for datasets large enough to need one).
    /// An index that cannot be written (a read-only cache folder) leaves a note saying so; the dataset
    /// is read from its files all the same.
    pub fn open(root: &Path, reading: impl Into<Reading>) -> Result<Dataset> {
        let settings = index::IndexSettings::from_env();
        let (mut dataset, opened) = index::open(root, reading.into(), &settings)?;
        if let index::Opened::Unwritten { path, why } = opened {
            dataset.notes.push(format!(
                "the index {} could not be written ({why}): every file was read",
                path.display()
            ));
        }
        Ok(dataset)
    }

    /// Discovers and reads the annotations under `root`, every file read (no index).
    pub fn scan(root: &Path, reading: impl Into<Reading>) -> Result<Dataset> {
        let listing = listing::walk(root, false)?;
        Dataset::from_files(root, reading.into(), listing.files)
    }

    /// Reads the dataset whose files below `root` are `files` (relative path text, path).
    pub fn from_files(
        root: &Path,
        reading: Reading,
        files: Vec<(String, PathBuf)>,
    ) -> Result<Dataset> {
        let format = match reading.format {
            FormatChoice::Given(f) => f,
            FormatChoice::Auto => detect(&files).ok_or_else(|| {
                Error::Invalid(format!(
                    "{}: no dataset found: no Cornell pcd*cpos.txt, Jacquard *_grasps.txt, \
                     multi-object annotations/*_annotations.txt, OCID-grasp Annotations/*.txt, \
                     Grasp-Anything grasp_label*/*.pt, VMRD Grasps/*.txt or GraspNet \
                     scenes/*/<camera>/rect/*.npy below it",
                    root.display()
                ))
            })?,
        };
        let layout = format.layout();
        if let Some(s) = reading.min_score {
            if !layout.has_scores() {
                return Err(Error::Invalid(format!(
                    "{}: a minimum score ({s}) applies to GraspNet's scored rectangles; {format} \
                     files have no scores",
                    root.display()
                )));
            }
        }
        let suffix = layout.annotation_suffix();
        let mut chosen: Vec<(String, PathBuf)> = files
            .into_iter()
            .filter(|(rel, _)| rel.ends_with(suffix) && layout.accepts(rel))
            .collect();
        chosen.sort();
        if chosen.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no {format} annotation files (*{suffix}) below it",
                root.display()
            )));
        }
        let rels: Vec<&str> = chosen.iter().map(|(rel, _)| rel.as_str()).collect();
        let mut notes = layout.notes(&rels);
        let read: Vec<_> = {
            use rayon::prelude::*;
            chosen
                .par_iter()
                .map(|(rel, path)| read_sample(format, reading.min_score, rel, path))
                .collect()
        };
        drop(rels);
        drop(chosen);
        let (mut samples, mut skipped, mut below, mut problems) =
            (Vec::with_capacity(read.len()), 0, 0, Vec::new());
        for r in read {
            skipped += r.skipped;
            below += r.below;
            problems.extend(r.problems);
            samples.extend(r.sample);
        }
        if let Some(s) = reading.min_score {
            notes.push(format!(
                "{below} rectangles scored below {s} were left out (minimum score {s})"
            ));
        }
        Ok(Dataset::new(
            root.to_path_buf(),
            format,
            samples,
            skipped,
            problems,
            notes,
        ))
    }

    /// A dataset of these parts (the samples in reference order).
    pub fn new(
        root: PathBuf,
        format: Format,
        samples: Vec<Sample>,
        skipped: usize,
        problems: Vec<Problem>,
        notes: Vec<String>,
    ) -> Dataset {
        Dataset {
            root,
            format,
            samples,
            skipped,
            problems,
            notes,
            by_id: std::sync::OnceLock::new(),
        }
    }

    /// The sample with this id, found in constant time ([`Dataset::position`]).
    pub fn sample(&self, id: &str) -> Option<&Sample> {
        self.position(id).map(|i| &self.samples[i])
    }

    /// Where the sample with this id stands in `samples`, in constant time (a map of ids made on the
    /// first call).
    pub fn position(&self, id: &str) -> Option<usize> {
        let by_id = self.by_id.get_or_init(|| {
            self.samples
                .iter()
                .enumerate()
                .map(|(i, s)| (s.id.clone(), i))
                .collect()
        });
        by_id.get(id).copied()
    }

    /// The same dataset restricted to the samples `ids` names, in the dataset's order (a split's fold,
    /// say); an id the dataset does not have is an error naming it. Reading problems and skip counts
    /// stay the whole dataset's.
    pub fn subset(&self, ids: &[String]) -> Result<Dataset> {
        let wanted: std::collections::HashSet<&str> = ids.iter().map(String::as_str).collect();
        if let Some(missing) = ids.iter().find(|id| self.sample(id).is_none()) {
            return Err(Error::Invalid(format!(
                "{}: no sample {missing:?}",
                self.root.display()
            )));
        }
        let samples = self
            .samples
            .iter()
            .filter(|s| wanted.contains(s.id.as_str()))
            .cloned()
            .collect();
        Ok(Dataset::new(
            self.root.clone(),
            self.format,
            samples,
            self.skipped,
            self.problems.clone(),
            self.notes.clone(),
        ))
    }

    /// Number of positive and negative rectangles.
    pub fn rect_counts(&self) -> (usize, usize) {
        self.samples.iter().fold((0, 0), |(p, n), s| {
            (p + s.positives.len(), n + s.negatives.len())
        })
    }
}

fn detect(files: &[(String, PathBuf)]) -> Option<Format> {
    Format::ALL.into_iter().find(|&f| {
        let layout = f.layout();
        files
            .iter()
            .any(|(rel, _)| rel.ends_with(layout.annotation_suffix()) && layout.accepts(rel))
    })
}

/// One annotation file's sample (`None` when the file cannot be read at all), what was skipped as
/// unreadable, and what fell below the minimum score.
#[derive(Default)]
struct SampleRead {
    sample: Option<Sample>,
    skipped: usize,
    below: usize,
    problems: Vec<Problem>,
}

/// Reads one sample's annotations.
fn read_sample(format: Format, min_score: Option<f64>, rel: &str, annotation: &Path) -> SampleRead {
    let layout = format.layout();
    let id = layout.id(rel);
    let dir = annotation.parent().unwrap_or(Path::new("."));
    let mut problems = Vec::new();
    let (mut skipped, mut below) = (0, 0);
    let bytes = match std::fs::read(annotation) {
        Ok(b) => b,
        Err(e) => {
            problems.push(Problem::file(annotation, format!("cannot read: {e}")));
            return SampleRead {
                problems,
                ..SampleRead::default()
            };
        }
    };
    let mut parse = |path: &Path, bytes: &[u8]| {
        let parsed = layout.parse_scored(path, bytes, min_score);
        skipped += parsed.skipped;
        below += parsed.below;
        problems.extend(parsed.problems);
        parsed.rects
    };
    let positives = parse(annotation, &bytes);
    let mut sample = Sample {
        id,
        annotation: annotation.to_path_buf(),
        object: None,
        rgb: None,
        depth: None,
        point_cloud: None,
        stereo_depth: None,
        mask: None,
        positives,
        negatives: Vec::new(),
    };
    let mut unreadable = Vec::new();
    let mut read_rects = |path: &Path| match std::fs::read(path) {
        Ok(b) => Some(parse(path, &b)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            unreadable.push(Problem::file(path, format!("cannot read: {e}")));
            None
        }
    };
    layout.locate(&mut sample, dir, &mut read_rects);
    problems.extend(unreadable);
    SampleRead {
        sample: Some(sample),
        skipped,
        below,
        problems,
    }
}
