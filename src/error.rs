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
