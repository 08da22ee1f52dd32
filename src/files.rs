//! Files, read and written safely: a whole file read with its path in the error, a write that is atomic
//! (a temporary beside the target, then a rename), the temporaries a killed write leaves, and JSON read
//! and written the same ways, a parse error naming the file and line. Every module that reads or writes
//! a file of its own (checkpoints, splits, the reproduction's records, images, logs) goes through here.

use crate::{Error, Result};
use serde::{de::DeserializeOwned, Serialize};
use std::path::Path;

/// Reads a whole file, naming it in the error.
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads a small file whole, refusing one over `max` bytes before reading it (a camera or pose
/// file given by mistake as a picture, say).
pub fn read_small(path: &Path, max: u64, what: &str) -> Result<Vec<u8>> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if len > max {
        return Err(Error::format(
            path,
            format!("{len} bytes: larger than a {what} ({max} bytes at most)"),
        ));
    }
    read_file(path)
}

/// Removes the temporary files [`write_atomic`] leaves in `dir` when a process is killed mid-write, for
/// the given file names only (`.log.csv.<pid>.tmp` for `log.csv`).
pub fn remove_stale_temporaries(dir: &Path, names: &[&str]) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(dir, e)),
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let file_name = file_name.to_string_lossy();
        let ours = names.iter().any(|n| {
            file_name
                .strip_prefix(&format!(".{n}."))
                .and_then(|rest| rest.strip_suffix(".tmp"))
                .is_some_and(|pid| pid.bytes().all(|b| b.is_ascii_digit()))
        });
        if ours {
            let path = entry.path();
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename, so a reader never sees
/// half a file and an interrupted write leaves the old one intact.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_through_temporary(path, bytes, true)
}

/// [`write_atomic`] without waiting for the disk: a crash can lose the file but never leaves half of
/// it under its name. For outputs made again from a seed (`cfra synth`'s annotation files, a million
/// of which would take hours to sync one by one).
pub fn write_atomic_unsynced(path: &Path, bytes: &[u8]) -> Result<()> {
    write_through_temporary(path, bytes, false)
}

/// [`write_atomic`] of what `write` writes, streamed to the temporary file (for outputs too large to
/// hold twice in memory, such as a dataset index of a million samples).
pub fn write_atomic_streamed(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<()> {
    use std::io::Write;
    let tmp = temporary_beside(path)?;
    let result = (|| {
        let mut f = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&tmp)?);
        write(&mut f)?;
        f.flush()?;
        f.get_ref().sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// The temporary file name [`write_atomic`] writes beside `path` (its folder made).
fn temporary_beside(path: &Path) -> Result<std::path::PathBuf> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::Invalid(format!("{}: not a file path", path.display())))?;
    Ok(path.with_file_name(format!(
        ".{}.{}.tmp",
        file_name.to_string_lossy(),
        std::process::id()
    )))
}

fn write_through_temporary(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    use std::io::Write;
    let tmp = temporary_beside(path)?;
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        if sync {
            f.sync_all()?;
        }
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Writes `bytes` whole to `tmp`, then hard-links it to `path`, which fails where `path` exists (on
/// local disks and on NFS alike), so a reader never sees half a file and of two writers one wins;
/// `tmp` is removed either way. `Ok(true)` when linked, `Ok(false)` when `path` was there; any other
/// error comes back as it is (`NotFound` too, where another process removed `tmp` meanwhile).
pub fn link_new(tmp: &Path, path: &Path, bytes: &[u8]) -> std::io::Result<bool> {
    use std::io::Write;
    let linked = (|| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::hard_link(tmp, path)
    })();
    let _ = std::fs::remove_file(tmp);
    match linked {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(e),
    }
}

/// Reads a JSON file; a syntax or shape error names the file and line.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = read_file(path)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::parse(path, e.line(), e.to_string()))
}

/// Writes `value` as pretty-printed JSON, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::format(path, format!("cannot serialise: {e}")))?;
    write_atomic(path, text.as_bytes())
}
