//! The input cache: every sample's view resampled once, so that training and evaluation read a record
//! instead of decoding a PNG and a TIFF and resampling them (a 1024 x 1024 Jacquard picture costs far
//! more than a GPU's step). `cfra dataset cache` writes it; `train --cache`, `eval --model --cache` and
//! a reproduction's `cache` read it.
//!
//! What a record holds is the output of [`super::resampled`] for the unaugmented view: the RGB planes
//! as 8-bit values (the pictures' own precision; the bilinear samples rounded, at most 0.5 / 255 off)
//! and the depth plane minus its mean as 16-bit floats (relative error at most 2^-11, so a centred
//! value in [-1, 1] is within 5e-4). Normalisation, the truths in the view and the targets are made
//! when a record is read, so one cache serves every network that views the data alike. A view depends
//! on the input size and, for Cornell-style crops, on the protocol (`compat` centres the window on the
//! labels) and the window's side; a resized dataset (Jacquard) is viewed alike under both protocols.
//! Augmentation changes the view every epoch, so it cannot come from a cache: a run that augments is
//! refused one.
//!
//! The file: 8 bytes of magic (`CFRACCH1`), the header's offset and length (u64 little-endian), the
//! records from byte 4096 on, each the same size, then the header (JSON: what views were made, and per
//! sample its id, its annotation's fingerprint and its view). Fixed-size records at an aligned offset
//! make it mappable; it is read with positioned reads (no `mmap`: a file truncated by someone else
//! while mapped would kill the process with SIGBUS instead of giving an error). A sample whose
//! annotation changed since the cache was made, or that the cache lacks, is an error naming it. The
//! file is written beside its final name and renamed into place when complete.

use super::{
    example, normalise, resampled, to_8_bits, Example, ImageFiles, Input, View, ViewSettings,
    CORNELL_CROP,
};
use crate::dataset::{Dataset, Framing, Problem, Sample};
use crate::progress::Progress;
use crate::protocol::Protocol;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"CFRACCH1";
/// Where the records start.
const DATA_OFFSET: u64 = 4096;
/// Largest header read (a Jacquard-sized cache's is about 10 MB).
const MAX_HEADER: u64 = 1 << 30;
/// Samples decoded at a time while writing (bounds the memory the write holds).
const CHUNK: usize = 64;

/// What views a cache holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheSettings {
    pub input: Input,
    pub size: usize,
    /// For Cornell-style crops: the protocol whose window was cropped, and its side in image pixels
    /// (none for a dataset that is resized whole).
    pub crop: Option<(Protocol, usize)>,
}

impl CacheSettings {
    /// The views of a dataset framed as `framing` at `size`; `protocol` and `window` matter only for
    /// Cornell-style crops.
    pub fn new(
        framing: Framing,
        input: Input,
        size: usize,
        protocol: Protocol,
        window: usize,
    ) -> CacheSettings {
        CacheSettings {
            input,
            size,
            crop: (framing == Framing::Crop).then_some((protocol, window)),
        }
    }

    /// The views `policy` makes of a dataset framed as `framing`.
    pub fn of(framing: Framing, input: Input, policy: &ViewSettings) -> CacheSettings {
        let p = policy;
        CacheSettings::new(framing, input, p.input_size, p.protocol, p.window)
    }

    fn view_settings(&self) -> ViewSettings {
        let (protocol, window) = self.crop.unwrap_or((Protocol::GrConvNet, CORNELL_CROP));
        ViewSettings {
            protocol,
            input_size: self.size,
            augment: false,
            normalisation: Default::default(),
            target_width: super::WIDTH_SCALE,
            window,
        }
    }

    fn record_bytes(&self) -> u64 {
        let plane = (self.size * self.size) as u64;
        let rgb = if self.input == Input::Depth { 0 } else { 3 };
        let depth = if self.input.needs_depth() { 2 } else { 0 };
        plane * (rgb + depth)
    }

    fn describe(&self) -> String {
        let crop = match self.crop {
            Some((p, w)) => format!(", {w}-pixel {} crops", p.name()),
            None => String::new(),
        };
        format!("{} at {}{crop}", self.input.name(), self.size)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Entry {
    id: String,
    annotation: String,
    view: View,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    version: u32,
    made_by: String,
    format: String,
    root: PathBuf,
    spec: CacheSettings,
    record_bytes: u64,
    samples: Vec<Entry>,
}

/// What writing a cache did.
#[derive(Debug, Clone, Serialize)]
pub struct CacheSummary {
    pub path: PathBuf,
    pub spec: CacheSettings,
    pub samples: usize,
    pub bytes: u64,
    /// Samples left out because a picture could not be read (each with its file).
    pub problems: Vec<Problem>,
}

/// A record of resampled planes: RGB in 8 bits, depth centred (the pipeline's `normalise` without its
/// clip) in 16-bit floats.
fn encode(spec: &CacheSettings, mut planar: Vec<f32>) -> Vec<u8> {
    let plane = spec.size * spec.size;
    let mut out = Vec::with_capacity(spec.record_bytes() as usize);
    let mut at = 0;
    if spec.input != Input::Depth {
        out.extend(planar[..3 * plane].iter().map(|&v| to_8_bits(v)));
        at = 3 * plane;
    }
    if spec.input.needs_depth() {
        let depth = &mut planar[at..at + plane];
        normalise(depth, false);
        for &v in depth.iter() {
            out.extend(half::f16::from_f32(v).to_le_bytes());
        }
    }
    out
}

fn decode(spec: &CacheSettings, record: &[u8]) -> Vec<f32> {
    let plane = spec.size * spec.size;
    let mut planar = Vec::with_capacity(plane * spec.input.channels());
    let mut at = 0;
    if spec.input != Input::Depth {
        planar.extend(record[..3 * plane].iter().map(|&b| b as f32 / 255.0));
        at = 3 * plane;
    }
    if spec.input.needs_depth() {
        planar.extend(
            record[at..at + 2 * plane]
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()),
        );
    }
    planar
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::format(path, e.to_string())
}

/// Writes the cache of every sample of `dataset` as `spec` says to `out` (an existing file is replaced
/// only with `overwrite`). A sample whose picture cannot be read is left out and reported.
pub fn write(
    dataset: &Dataset,
    spec: &CacheSettings,
    out: &Path,
    overwrite: bool,
    progress: &dyn Progress,
) -> Result<CacheSummary> {
    crate::limits::check_input_size(spec.size, "`size`")?;
    crate::output::check_file_free(out, overwrite)?;
    if out.is_dir() {
        return Err(Error::Invalid(format!(
            "{} is a folder, not a cache file",
            out.display()
        )));
    }
    let partial = PathBuf::from(format!("{}.partial", out.display()));
    let policy = spec.view_settings();
    let framing = dataset.format.framing();
    let file = File::create(&partial).map_err(io(&partial))?;
    let mut w = BufWriter::new(file);
    w.seek(SeekFrom::Start(DATA_OFFSET)).map_err(io(&partial))?;
    let mut entries = Vec::new();
    let mut problems = Vec::new();
    progress.start("cache", dataset.samples.len() as u64);
    for chunk in dataset.samples.chunks(CHUNK) {
        let records: Vec<Result<(View, Vec<u8>)>> = chunk
            .par_iter()
            .map(|sample| {
                let truths = policy.protocol.truth_rects(dataset, sample);
                let files = ImageFiles::of(sample);
                let (view, planar) = resampled(files, framing, &truths, spec.input, &policy, None)?;
                progress.advance(1);
                Ok((view, encode(spec, planar)))
            })
            .collect();
        for (sample, record) in chunk.iter().zip(records) {
            match record {
                Ok((view, bytes)) => {
                    w.write_all(&bytes).map_err(io(&partial))?;
                    entries.push(Entry {
                        id: sample.id.clone(),
                        annotation: sample.annotation_fingerprint(),
                        view,
                    });
                }
                Err(e) => problems.push(Problem::from_error(&sample.annotation, &e)),
            }
        }
        if crate::interrupt::requested() {
            progress.finish();
            drop(w);
            let _ = std::fs::remove_file(&partial);
            return Err(Error::Interrupted(format!(
                "Ctrl-C while writing the cache; {} was left as it was",
                out.display()
            )));
        }
    }
    progress.finish();
    let header = Header {
        version: 1,
        made_by: crate::build_id(),
        format: dataset.format.name().into(),
        root: dataset.root.clone(),
        spec: spec.clone(),
        record_bytes: spec.record_bytes(),
        samples: entries,
    };
    let json = serde_json::to_vec(&header).map_err(|e| Error::Invalid(e.to_string()))?;
    let header_at = DATA_OFFSET + header.samples.len() as u64 * header.record_bytes;
    w.write_all(&json).map_err(io(&partial))?;
    w.seek(SeekFrom::Start(0)).map_err(io(&partial))?;
    w.write_all(MAGIC).map_err(io(&partial))?;
    w.write_all(&header_at.to_le_bytes())
        .map_err(io(&partial))?;
    w.write_all(&(json.len() as u64).to_le_bytes())
        .map_err(io(&partial))?;
    let file = w.into_inner().map_err(|e| io(&partial)(e.into_error()))?;
    file.sync_all().map_err(io(&partial))?;
    let bytes = file.metadata().map_err(io(&partial))?.len();
    drop(file);
    std::fs::rename(&partial, out).map_err(io(out))?;
    Ok(CacheSummary {
        path: out.to_path_buf(),
        spec: spec.clone(),
        samples: header.samples.len(),
        bytes,
        problems,
    })
}

/// A cache opened for reading.
#[derive(Debug)]
pub struct Cache {
    path: PathBuf,
    file: File,
    header: Header,
    index: HashMap<String, usize>,
}

impl Cache {
    /// Opens a cache, checking its layout against the file's size.
    pub fn open(path: &Path) -> Result<Cache> {
        let bad = |m: String| Error::format(path, m);
        let file = File::open(path).map_err(io(path))?;
        let len = file.metadata().map_err(io(path))?.len();
        let mut head = [0u8; 24];
        if len < DATA_OFFSET || file.read_exact_at(&mut head, 0).is_err() || &head[..8] != MAGIC {
            return Err(bad(
                "not a cfra input cache (made by `cfra dataset cache`)".into()
            ));
        }
        let at = u64::from_le_bytes(head[8..16].try_into().expect("8 bytes"));
        let n = u64::from_le_bytes(head[16..24].try_into().expect("8 bytes"));
        if n > MAX_HEADER || at < DATA_OFFSET || at.checked_add(n) != Some(len) {
            return Err(bad(format!(
                "the header ({n} bytes at {at}) does not fit the file ({len} bytes): truncated?"
            )));
        }
        let mut json = vec![0u8; n as usize];
        file.read_exact_at(&mut json, at).map_err(io(path))?;
        let header: Header = serde_json::from_slice(&json)
            .map_err(|e| bad(format!("the header is not readable: {e}")))?;
        let spec = &header.spec;
        crate::limits::check_input_size(spec.size, "the cache's size")
            .map_err(|e| bad(e.to_string()))?;
        let records = header.samples.len() as u64;
        if header.version != 1
            || header.record_bytes != spec.record_bytes()
            || DATA_OFFSET + records * header.record_bytes != at
        {
            return Err(bad(format!(
                "version {} with {records} records of {} bytes does not match its layout",
                header.version, header.record_bytes
            )));
        }
        let index = header
            .samples
            .iter()
            .enumerate()
            .map(|(i, e)| (e.id.clone(), i))
            .collect();
        Ok(Cache {
            path: path.to_path_buf(),
            file,
            header,
            index,
        })
    }

    pub fn spec(&self) -> &CacheSettings {
        &self.header.spec
    }

    /// The index of `sample`'s record, or the error that it has none.
    fn record_of(&self, sample: &Sample) -> Result<usize> {
        self.index
            .get(&sample.id)
            .copied()
            .ok_or_else(|| Error::format(&self.path, format!("it has no record of {}", sample.id)))
    }

    /// Whether it holds what a run viewing `samples` of `dataset` as `policy` says needs: the same
    /// views, every sample, each with the annotation it was made from.
    pub fn check(
        &self,
        dataset: &Dataset,
        samples: &[&Sample],
        input: Input,
        policy: &ViewSettings,
    ) -> Result<()> {
        let bad = |m: String| Error::format(&self.path, m);
        if policy.augment {
            return Err(bad(
                "a cache holds unaugmented views: train with `no_augment` (augmentation decodes the \
                 pictures every epoch)"
                    .into(),
            ));
        }
        let wanted = CacheSettings::of(dataset.format.framing(), input, policy);
        if wanted != *self.spec() || dataset.format.name() != self.header.format {
            return Err(bad(format!(
                "it holds {} views of {} ({}); this run needs {} views of {}: make a cache for it \
                 with `cfra dataset cache`",
                self.header.format,
                self.spec().describe(),
                self.header.root.display(),
                dataset.format.name(),
                wanted.describe()
            )));
        }
        for s in samples {
            let entry = &self.header.samples[self.record_of(s)?];
            if entry.annotation != s.annotation_fingerprint() {
                return Err(bad(format!(
                    "{} changed since the cache was made (its rectangles differ); make the cache \
                     again",
                    s.annotation.display()
                )));
            }
        }
        Ok(())
    }

    /// The example of `sample` (checked by [`Cache::check`]), normalised as `policy` says.
    pub fn load(
        &self,
        dataset: &Dataset,
        sample: &Sample,
        policy: &ViewSettings,
    ) -> Result<Example> {
        let i = self.record_of(sample)?;
        let spec = self.spec();
        let mut record = vec![0u8; self.header.record_bytes as usize];
        let at = DATA_OFFSET + i as u64 * self.header.record_bytes;
        self.file
            .read_exact_at(&mut record, at)
            .map_err(io(&self.path))?;
        let planar = decode(spec, &record);
        let truths = policy.protocol.truth_rects(dataset, sample);
        let view = self.header.samples[i].view;
        Ok(example(
            &sample.id, planar, view, &truths, spec.input, policy,
        ))
    }
}
