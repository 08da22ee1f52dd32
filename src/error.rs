//! Typed errors of the library.
//!
//! Every variant that concerns a file carries its path (and the line, where there is one), so a message
//! printed at the top level always says where the problem is: `01/pcd0165cpos.txt:9: expected two numbers`.
//! The binary wraps these in `anyhow` with more context; the library never prints.
//!
//! A message that asks for a setting names it as the settings structs and TOML files spell it, in
//! backticks: "give `overwrite` to replace it", "make the split with a `val_fraction`". The same code runs
//! from flags and from a `reproduce` configuration, so the library cannot know which the user wrote; the
//! command line turns each backticked name that is one of the running command's flags into the flag
//! (`--overwrite`, `--val-fraction`), and leaves the rest as the configuration's key (`cli::flag_names`).

use std::path::{Path, PathBuf};

/// What can go wrong in the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file's content is wrong at a given line (1-based).
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A file's content is wrong as a whole (no line to point at).
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// Arguments or data that do not fit together.
    #[error("{0}")]
    Invalid(String),
    /// Ctrl-C stopped the work at a safe point; the message says what is kept.
    #[error("interrupted: {0}")]
    Interrupted(String),
    /// An error from the tensor library.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A parse error at `path:line`.
    pub fn parse(path: impl AsRef<Path>, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.as_ref().to_path_buf(),
            line,
            message: message.into(),
        }
    }

    /// A format error in `path` as a whole.
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }
}

/// Reads a whole file, naming it in the error.
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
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
    use std::io::Write;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::Invalid(format!("{}: not a file path", path.display())))?;
    let tmp = path.with_file_name(format!(
        ".{}.{}.tmp",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}
