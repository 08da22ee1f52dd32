//! The dataset index: one file holding every sample of a dataset (ids, file paths, truths, what the
//! reading skipped and noted), so that opening a dataset of a million samples reads one file instead of
//! a million, and every stage process of a reproduction does not read them again.
//!
//! Where: never inside the dataset's folder, which may be read-only and is not cfra's. By default in the
//! user's cache folder, `$CFRA_INDEX_DIR`, else `$XDG_CACHE_HOME/cfra/index`, else
//! `$HOME/.cache/cfra/index`, one file a dataset folder and format choice (named by a hash of the
//! folder's canonical path); a reproduction keeps its own under its output (`OUT/index/`), and `cfra
//! dataset index DIR -o FILE` writes one where told. `CFRA_INDEX=off` turns it off.
//!
//! Current: the index records the stamp of the folder's listing (every file's and folder's relative
//! path, size and modification time, [`super::listing`]) and of this reader's version; opening walks
//! the folder (no file is opened) and reads the index only where both stamps agree, else reads the
//! files and writes the index again. An edit that keeps a file's size and modification time (`touch
//! -r`) goes unseen. Written atomically (a temporary file, then a rename) under a lock beside it
//! (`<index>.lock`, [`crate::lock`]), so stages that start together build it once: the others wait, then
//! read it. Folders of fewer than [`MIN_FILES`] files (`$CFRA_INDEX_MIN_FILES`) are read directly: their
//! walk costs about what reading them does.
//!
//! The file: `CFRAIDX1`, then little-endian fields (counts as u64, strings as a u32 length and UTF-8,
//! an absent string as length `u32::MAX`, coordinates as f64 bits, exactly as read). Paths are stored
//! relative to the root. It is written and read as a stream, so a million samples are never held twice.
//! A file that does not decode whole is rebuilt, never trusted; a count is checked against the bytes
//! left before anything is allocated for it, and a corner against the coordinate limit.

use super::listing::{self, fnv, FNV_START};
use super::{Dataset, Format, Problem, Reading, Sample};
use crate::grasp::Rect;
use crate::{Error, Result};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Folders with fewer files than this are read directly.
pub const MIN_FILES: usize = 2_000;

const MAGIC: &[u8; 8] = b"CFRAIDX1";

/// Changes whenever a reader would read a file differently, so old indexes are rebuilt.
const READER_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "/readers-2");

/// Where the index lives.
#[derive(Debug, Clone, PartialEq)]
pub enum Place {
    /// No index: every file read.
    Off,
    /// A file of this folder, named by the dataset.
    Folder(PathBuf),
    /// This file.
    File(PathBuf),
}

#[derive(Debug, Clone, PartialEq)]
pub struct IndexSettings {
    pub place: Place,
    /// Folders with fewer files are read directly.
    pub min_files: usize,
}

impl IndexSettings {
    /// The user's: `CFRA_INDEX=off`, `CFRA_INDEX_DIR`, `XDG_CACHE_HOME`, `HOME`, `CFRA_INDEX_MIN_FILES`.
    pub fn from_env() -> IndexSettings {
        let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
        let place = if var("CFRA_INDEX").is_some_and(|v| v == "off") {
            Place::Off
        } else if let Some(dir) = var("CFRA_INDEX_DIR") {
            Place::Folder(dir.into())
        } else if let Some(dir) = var("XDG_CACHE_HOME") {
            Place::Folder(PathBuf::from(dir).join("cfra").join("index"))
        } else if let Some(home) = var("HOME") {
            Place::Folder(
                PathBuf::from(home)
                    .join(".cache")
                    .join("cfra")
                    .join("index"),
            )
        } else {
            Place::Off
        };
        let min_files = var("CFRA_INDEX_MIN_FILES")
            .and_then(|v| v.to_str()?.parse().ok())
            .unwrap_or(MIN_FILES);
        IndexSettings { place, min_files }
    }

    /// Index files in `dir`, for every folder whatever its size (a reproduction's `OUT/index`).
    pub fn in_folder(dir: &Path) -> IndexSettings {
        IndexSettings {
            place: Place::Folder(dir.to_path_buf()),
            min_files: IndexSettings::from_env().min_files,
        }
    }
}

/// How a dataset was opened.
#[derive(Debug, Clone, PartialEq)]
pub enum Opened {
    /// Every file read, no index (turned off, or a small folder).
    Scanned,
    /// From this index, current.
    Read(PathBuf),
    /// Every file read and this index written (it was absent, stale or unreadable).
    Built(PathBuf),
    /// Every file read; the index could not be written there (a read-only cache folder, say).
    Unwritten { path: PathBuf, why: String },
}

/// Opens the dataset under `root` as `settings` say.
pub fn open(
    root: &Path,
    reading: impl Into<Reading>,
    settings: &IndexSettings,
) -> Result<(Dataset, Opened)> {
    let reading = reading.into();
    if settings.place == Place::Off {
        return Dataset::scan(root, reading).map(|d| (d, Opened::Scanned));
    }
    let choice_name = reading.key();
    let path = match index_path(root, &settings.place, &choice_name) {
        Ok(path) => path,
        // A root that is no folder: the walk's error says so.
        Err(e) => return Err(listing::walk(root, false).err().unwrap_or(e)),
    };
    let inside = lies_inside(&path, root);
    // The index is decoded while the folder is walked and stamped (the walk is mostly waiting on the
    // file system), and its stamp compared after.
    let (listing, held) = rayon::join(
        || listing::walk(root, true),
        || (!inside).then(|| read_stamped(&path, root, None)).flatten(),
    );
    let listing = listing?;
    if listing.files.len() < settings.min_files {
        drop(held);
        return Dataset::from_files(root, reading, listing.files).map(|d| (d, Opened::Scanned));
    }
    if inside {
        return Err(Error::Invalid(format!(
            "{}: the index is never written inside the dataset's folder {}",
            path.display(),
            root.display()
        )));
    }
    let stamp = [READER_VERSION, choice_name.as_str()]
        .iter()
        .fold(listing.stamp.expect("stamped"), |h, s| fnv(h, s.as_bytes()));
    // The listing is walked again if the index must be built: holding a million paths while the index
    // is built would add to what building needs.
    drop(listing);
    // A stale index read beside the walk is dropped here, before the dataset is built.
    if let Some((_, d)) = held.filter(|(held_stamp, _)| *held_stamp == stamp) {
        return Ok((d, Opened::Read(path)));
    }
    let lock_path = path.with_extension("cfra-index.lock");
    let lock = match crate::lock::Lock::wait_for(
        &lock_path,
        &format!("the index of {}", root.display()),
        std::time::Duration::from_millis(200),
        &|_| {},
    ) {
        Err(e @ Error::Interrupted(_)) => return Err(e),
        other => other,
    };
    if lock.is_ok() {
        if let Some((_, d)) = read_stamped(&path, root, Some(stamp)) {
            return Ok((d, Opened::Read(path)));
        }
    }
    let dataset = Dataset::from_files(root, reading, listing::walk(root, false)?.files)?;
    let written = lock.and_then(|_lock| {
        crate::files::write_atomic_streamed(&path, |out| encode(&dataset, stamp, out))
    });
    let opened = match written {
        Ok(()) => Opened::Built(path),
        Err(e) => Opened::Unwritten {
            path,
            why: e.to_string(),
        },
    };
    Ok((dataset, opened))
}

/// Whether `path` (which need not exist yet) lies inside the folder `root`, links resolved.
pub fn lies_inside(path: &Path, root: &Path) -> bool {
    crate::output::resolved(path).starts_with(crate::output::resolved(root))
}

/// Where the index of the dataset at `root`, read as `choice_name` says, lives.
fn index_path(root: &Path, place: &Place, choice_name: &str) -> Result<PathBuf> {
    match place {
        Place::File(f) => Ok(f.clone()),
        Place::Folder(dir) => {
            let canonical = std::fs::canonicalize(root).map_err(|e| Error::io(root, e))?;
            let key = fnv(
                fnv(FNV_START, canonical.to_string_lossy().as_bytes()),
                choice_name.as_bytes(),
            );
            Ok(dir.join(format!("{key:016x}.cfra-index")))
        }
        Place::Off => unreachable!("an index is opened only where it has a place"),
    }
}

/// The dataset the index at `path` holds and its stamp, where it is readable (and carries `stamp`,
/// where one is asked for).
fn read_stamped(path: &Path, root: &Path, stamp: Option<u64>) -> Option<(u64, Dataset)> {
    let file = std::fs::File::open(path).ok()?;
    let left = file.metadata().ok()?.len();
    let mut r = Reader {
        input: std::io::BufReader::with_capacity(1 << 20, file),
        left,
    };
    decode_stamped(&mut r, root, stamp)
}

fn rel(root: &Path, path: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .to_string_lossy()
        .into_owned()
}

struct Writer<'a>(&'a mut dyn Write);

impl Writer<'_> {
    fn u64(&mut self, v: u64) -> std::io::Result<()> {
        self.0.write_all(&v.to_le_bytes())
    }
    fn str(&mut self, s: &str) -> std::io::Result<()> {
        self.0.write_all(&(s.len() as u32).to_le_bytes())?;
        self.0.write_all(s.as_bytes())
    }
    fn opt(&mut self, s: Option<&str>) -> std::io::Result<()> {
        match s {
            Some(s) => self.str(s),
            None => self.0.write_all(&u32::MAX.to_le_bytes()),
        }
    }
    fn rects(&mut self, rects: &[Rect]) -> std::io::Result<()> {
        self.u64(rects.len() as u64)?;
        for v in rects.iter().flat_map(|r| r.corners.iter().flatten()) {
            self.u64(v.to_bits())?;
        }
        Ok(())
    }
}

/// Writes the index of `d`, whose listing has stamp `stamp`, to `out`.
pub fn encode(d: &Dataset, stamp: u64, out: &mut dyn Write) -> std::io::Result<()> {
    let mut w = Writer(out);
    w.0.write_all(MAGIC)?;
    w.u64(stamp)?;
    w.str(d.format.name())?;
    w.u64(d.skipped as u64)?;
    w.u64(d.problems.len() as u64)?;
    for p in &d.problems {
        w.str(&rel(&d.root, &p.file))?;
        w.u64(p.line.map_or(0, |l| l as u64 + 1))?;
        w.str(&p.message)?;
    }
    w.u64(d.notes.len() as u64)?;
    for n in &d.notes {
        w.str(n)?;
    }
    w.u64(d.samples.len() as u64)?;
    for s in &d.samples {
        w.str(&s.id)?;
        w.str(&rel(&d.root, &s.annotation))?;
        w.opt(s.object.as_deref())?;
        for p in [&s.rgb, &s.depth, &s.point_cloud, &s.stereo_depth, &s.mask] {
            w.opt(p.as_ref().map(|p| rel(&d.root, p)).as_deref())?;
        }
        w.rects(&s.positives)?;
        w.rects(&s.negatives)?;
    }
    Ok(())
}

/// Reads an index file, never past the `left` bytes it holds.
pub struct Reader<R> {
    pub input: R,
    pub left: u64,
}

impl<R: Read> Reader<R> {
    fn take(&mut self, n: usize) -> Option<Vec<u8>> {
        self.left = self.left.checked_sub(n as u64)?;
        let mut out = vec![0; n];
        self.input.read_exact(&mut out).ok()?;
        Some(out)
    }
    fn u64(&mut self) -> Option<u64> {
        self.left = self.left.checked_sub(8)?;
        let mut b = [0; 8];
        self.input.read_exact(&mut b).ok()?;
        Some(u64::from_le_bytes(b))
    }
    /// A count, at most what the rest of the file could hold at `size` bytes an item.
    fn count(&mut self, size: u64) -> Option<usize> {
        let n = self.u64()?;
        (n.checked_mul(size)? <= self.left).then_some(n as usize)
    }
    fn opt(&mut self) -> Option<Option<String>> {
        self.left = self.left.checked_sub(4)?;
        let mut b = [0; 4];
        self.input.read_exact(&mut b).ok()?;
        let len = u32::from_le_bytes(b);
        if len == u32::MAX {
            return Some(None);
        }
        String::from_utf8(self.take(len as usize)?).ok().map(Some)
    }
    fn str(&mut self) -> Option<String> {
        self.opt()?
    }
    fn rects(&mut self) -> Option<Vec<Rect>> {
        let n = self.count(64)?;
        (0..n)
            .map(|_| {
                let mut corners = [[0.0; 2]; 4];
                for v in corners.iter_mut().flatten() {
                    *v = f64::from_bits(self.u64()?);
                    // A reader never keeps a corner past the limit, so an index holding one is not
                    // one cfra wrote (a fuzzing finding).
                    if !(v.is_finite() && v.abs() <= crate::limits::MAX_COORDINATE) {
                        return None;
                    }
                }
                Some(Rect { corners })
            })
            .collect()
    }
}

/// The dataset an index holds, opened at `root`; `None` unless it decodes whole and carries `stamp`.
pub fn decode<R: Read>(r: &mut Reader<R>, root: &Path, stamp: u64) -> Option<Dataset> {
    decode_stamped(r, root, Some(stamp)).map(|(_, d)| d)
}

/// The dataset an index holds with its stamp; `None` unless it decodes whole (and carries `stamp`
/// where one is given: another stops at the header).
fn decode_stamped<R: Read>(
    r: &mut Reader<R>,
    root: &Path,
    stamp: Option<u64>,
) -> Option<(u64, Dataset)> {
    if r.take(8)? != MAGIC {
        return None;
    }
    let held = r.u64()?;
    if stamp.is_some_and(|s| s != held) {
        return None;
    }
    let name = r.str()?;
    let format = Format::ALL.into_iter().find(|f| f.name() == name)?;
    let skipped = usize::try_from(r.u64()?).ok()?;
    let problems = (0..r.count(16)?)
        .map(|_| {
            let file = root.join(r.str()?);
            let line = r.u64()?;
            let message = r.str()?;
            Some(Problem {
                file,
                line: line.checked_sub(1).map(|l| l as usize),
                message,
            })
        })
        .collect::<Option<Vec<_>>>()?;
    let notes = (0..r.count(4)?)
        .map(|_| r.str())
        .collect::<Option<Vec<_>>>()?;
    let n = r.count(4 * 7 + 16)?;
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.str()?;
        let annotation = root.join(r.str()?);
        let object = r.opt()?;
        let mut path = || r.opt().map(|p| p.map(|p| root.join(p)));
        let (rgb, depth, point_cloud, stereo_depth, mask) =
            (path()?, path()?, path()?, path()?, path()?);
        samples.push(Sample {
            id,
            annotation,
            object,
            rgb,
            depth,
            point_cloud,
            stereo_depth,
            mask,
            positives: r.rects()?,
            negatives: r.rects()?,
        });
    }
    (r.left == 0).then(|| {
        let d = Dataset::new(
            root.to_path_buf(),
            format,
            samples,
            skipped,
            problems,
            notes,
        );
        (held, d)
    })
}
