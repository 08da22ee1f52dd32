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

/// FNV-1a, 64 bits, over `bytes`, continuing from `h`.
pub fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

pub const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// Lists `root`; with `stamped`, every entry's metadata is read for the stamp.
pub fn walk(root: &Path, stamped: bool) -> Result<Listing> {
    if !root.is_dir() {
        return Err(Error::Invalid(format!(
            "{}: not a folder (a dataset is a folder of samples)",
            root.display()
        )));
    }
    let mut files = Vec::new();
    let mut stamp = FNV_START;
    let walker = walkdir::WalkDir::new(root)
        .follow_links(true)
        .sort_by_file_name()
        .into_iter()
        .filter_entry(|e| e.depth() == 0 || e.file_name() != "backgrounds");
    for entry in walker {
        let entry = entry.map_err(|e| {
            let path = e.path().unwrap_or(root).to_path_buf();
            Error::io(path, e.into())
        })?;
        let path = entry.path();
        let rel = path
            .strip_prefix(root)
            .unwrap_or(path)
            .to_string_lossy()
            .replace('\\', "/");
        if stamped {
            let meta = entry.metadata().map_err(|e| Error::io(path, e.into()))?;
            let modified = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos() as u64);
            stamp = fnv(stamp, rel.as_bytes());
            stamp = fnv(stamp, &[0]);
            stamp = fnv(stamp, &meta.len().to_le_bytes());
            stamp = fnv(stamp, &modified.to_le_bytes());
        }
        if entry.file_type().is_file() {
            files.push((rel, path.to_path_buf()));
        }
    }
    Ok(Listing {
        files,
        stamp: stamped.then_some(stamp),
    })
}
