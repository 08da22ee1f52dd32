//! The files of a dataset's folder: every file below the root (Cornell's `backgrounds/` left out) as
//! its path relative to the root (`/`-separated text) and its path, and, where asked, a stamp of the
//! whole listing: a hash of every file's and folder's relative path, size and modification time, which
//! the index ([`super::index`]) compares to know whether it is still current.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A folder's files, and the stamp of the listing where it was asked for.
#[derive(Debug, Clone)]
pub struct Listing {
    pub files: Vec<(String, PathBuf)>,
    pub stamp: Option<u64>,
}

/// FNV-1a, 64 bits, over `bytes`, continuing from `h` (from [`FNV_START`]); split files'
/// fingerprints use it too.
pub fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

pub const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// One entry's part of the stamp: its relative path, size and modification time, hashed and mixed
/// (splitmix64's finaliser), so that parts can be summed in any order.
fn entry_stamp(rel: &str, path: &Path) -> Result<u64> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let modified = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos() as u64);
    let mut h = fnv(FNV_START, rel.as_bytes());
    h = fnv(h, &meta.len().to_le_bytes());
    h = fnv(h, &modified.to_le_bytes());
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    Ok(h ^ (h >> 31))
}

/// Lists `root`; with `stamped`, every entry's metadata is read (in parallel) for the stamp: the sum of
/// the entries' parts, so the order the folder lists them in does not matter.
pub fn walk(root: &Path, stamped: bool) -> Result<Listing> {
    use rayon::prelude::*;
    if !root.is_dir() {
        return Err(Error::Invalid(format!(
            "{}: not a folder (a dataset is a folder of samples)",
            root.display()
        )));
    }
    let mut entries: Vec<(String, PathBuf, bool)> = Vec::new();
    let walker = walkdir::WalkDir::new(root)
        .follow_links(true)
        .into_iter()
        .filter_entry(|e| e.depth() == 0 || e.file_name() != "backgrounds");
    for entry in walker {
        let entry = entry.map_err(|e| {
            let path = e.path().unwrap_or(root).to_path_buf();
            Error::io(path, e.into())
        })?;
        let path = entry.path();
        let mut rel = path
            .strip_prefix(root)
            .unwrap_or(path)
            .to_string_lossy()
            .into_owned();
        if std::path::MAIN_SEPARATOR != '/' {
            rel = rel.replace(std::path::MAIN_SEPARATOR, "/");
        }
        let is_file = entry.file_type().is_file();
        entries.push((rel, entry.into_path(), is_file));
    }
    let stamp = if stamped {
        let parts: Vec<u64> = entries
            .par_iter()
            .map(|(rel, path, _)| entry_stamp(rel, path))
            .collect::<Result<_>>()?;
        Some(parts.iter().fold(FNV_START, |a, &b| a.wrapping_add(b)))
    } else {
        None
    };
    let files = entries
        .into_iter()
        .filter(|(_, _, is_file)| *is_file)
        .map(|(rel, path, _)| (rel, path))
        .collect();
    Ok(Listing { files, stamp })
}
