//! What a dataset format is: one [`Layout`] a format, in a file of its own (`cornell.rs`, `jacquard.rs`,
//! `clutter.rs`, `ocid.rs`, `grasp_anything.rs`, `vmrd.rs`, `graspnet.rs`), holding everything the tool knows of it: its annotation files' suffix and the layout
//! rules beyond it, how its rectangles are read, which files sit beside an annotation, which of them
//! `cfra dataset check` requires, how the reference scores it (corners rounded, a resized frame) and how
//! its pictures become the network's square (cropped or resized).
//!
//! Adding a format: write its file with a unit struct implementing [`Layout`], and register it in
//! `dataset/mod.rs` (a `Format` variant and its arm in `Format::layout`, an entry of `Format::ALL`).

use super::rects::Parsed;
use super::Sample;
use crate::grasp::Rect;
use crate::input::CORNELL_CROP;
use std::path::{Path, PathBuf};

/// How a picture becomes the network's square input: a [`CORNELL_CROP`]-pixel window (640 x 480
/// pictures of one small scene) or the whole image resized (Jacquard's 1024 x 1024 renders).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    Crop,
    Resize,
}

impl Framing {
    /// A guess for a picture of no known dataset (`cfra predict --framing auto`): a square image larger
    /// than the window is resized whole (Jacquard's renders are square), anything else cropped.
    pub fn guess(width: usize, height: usize) -> Framing {
        if width == height && width > CORNELL_CROP {
            Framing::Resize
        } else {
            Framing::Crop
        }
    }
}

/// How a lone picture is to be framed (`cfra predict --framing`, Python's `Model.predict`): as given,
/// or guessed from its size ([`Framing::guess`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FramingChoice {
    #[default]
    Auto,
    Given(Framing),
}

impl std::str::FromStr for FramingChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "auto" => Ok(FramingChoice::Auto),
            "crop" => Ok(FramingChoice::Given(Framing::Crop)),
            "resize" => Ok(FramingChoice::Given(Framing::Resize)),
            other => Err(format!(
                "unknown framing {other:?}: expected auto, crop or resize"
            )),
        }
    }
}

impl FramingChoice {
    /// The framing; `size` gives the picture's (width, height), asked only when it is to be guessed.
    pub fn resolve<E>(
        self,
        size: impl FnOnce() -> std::result::Result<(usize, usize), E>,
    ) -> std::result::Result<Framing, E> {
        match self {
            FramingChoice::Given(f) => Ok(f),
            FramingChoice::Auto => size().map(|(w, h)| Framing::guess(w, h)),
        }
    }
}

/// What kind of file a required file is, so `check` can decode it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    Rgb,
    /// Depth: a float TIFF, or a 16-bit PNG of millimetres.
    Depth,
    Mask,
}

/// A file `cfra dataset check` requires of a sample: what it is, where it was found (or not), the name
/// it is expected under (with a hint where one helps), and how to decode it.
#[derive(Debug, Clone)]
pub struct Required {
    pub what: &'static str,
    pub path: Option<PathBuf>,
    pub expected: String,
    pub kind: FileKind,
}

/// One dataset format.
pub trait Layout: Sync {
    /// Its name: the `--format` value and what reports print.
    fn name(&self) -> &'static str;

    /// The suffix of its annotation files; a sample's id is the file name without it.
    fn annotation_suffix(&self) -> &'static str;

    /// Whether an annotation file with the suffix is one of this layout's (rules beyond the suffix);
    /// `rel` is its path below the dataset's root, `/`-separated.
    fn accepts(&self, _rel: &str) -> bool {
        true
    }

    /// A sample's id from its annotation file's path below the root (`/`-separated): the file name
    /// without the suffix, unless the layout's names repeat across folders (OCID-grasp, GraspNet).
    fn id(&self, rel: &str) -> String {
        let name = rel.rsplit('/').next().unwrap_or(rel);
        name.strip_suffix(self.annotation_suffix())
            .unwrap_or(name)
            .to_string()
    }

    /// What the layout notes of the tree it found, from its annotation files' paths below the root
    /// (`/`-separated, in order): the edition a tree is (Jacquard V1 or V2), files the authors' loader
    /// would miss. `cfra dataset check` prints them.
    fn notes(&self, _rels: &[&str]) -> Vec<String> {
        Vec::new()
    }

    /// The rectangles of one of its annotation files, with what was skipped.
    fn parse(&self, path: &Path, bytes: &[u8]) -> Parsed;

    /// Whether its rectangles carry scores a minimum can be asked of ([`super::Reading::min_score`]).
    fn has_scores(&self) -> bool {
        false
    }

    /// [`Layout::parse`], keeping only rectangles scored at least `min_score` where the layout has
    /// scores (the rest counted in [`Parsed::below`]).
    fn parse_scored(&self, path: &Path, bytes: &[u8], _min_score: Option<f64>) -> Parsed {
        self.parse(path, bytes)
    }

    /// Fills in the files beside a sample's annotation (in `dir`): images, depth, extra annotations, which
    /// `read_rects` reads (a missing file gives `None`, an unreadable one a problem).
    fn locate(
        &self,
        sample: &mut Sample,
        dir: &Path,
        read_rects: &mut dyn FnMut(&Path) -> Option<Vec<Rect>>,
    );

    /// The files `cfra dataset check` requires of a sample.
    fn required(&self, sample: &Sample) -> Vec<Required>;

    /// Whether the reference reader rounds its corners to integers.
    fn rounds_corners(&self) -> bool;

    /// The side of its images where the reference scores in a resized frame instead of the file's
    /// pixels (truths scaled by input size / side), if it does.
    fn resized_from(&self) -> Option<f64> {
        None
    }

    /// How its pictures become the network's input.
    fn framing(&self) -> Framing;
}

/// `path` where it is a file.
pub fn existing(path: PathBuf) -> Option<PathBuf> {
    path.is_file().then_some(path)
}

/// The name of the folder holding `rel` (a `/`-separated path), if it has one.
pub fn parent_name(rel: &str) -> Option<&str> {
    let mut parts = rel.rsplit('/');
    parts.next();
    parts.next()
}
