//! Output folders a command owns, and the rule that nothing else is replaced unasked.
//!
//! A command that writes a folder (`synth -o`, `reproduce -o`, `ablate -o`) first claims it: an absent or
//! empty folder gets a marker file, `.cfra-<command>.json`, and from then on is that command's own
//! output, which it may replace or refill. A folder that is neither empty nor marked by the same command
//! is someone else's: writing into it is an error naming the folder and `overwrite` (`--overwrite`), the setting that
//! allows it. A training run is recognised by its own files instead (`last.json`, `log.csv`, ...; see
//! [`existing_run`]). [`check_not_input`] refuses an output path that is one of the command's inputs,
//! [`check_file_free`] an output file that exists (unless `overwrite`).
//!
//! Not covered: a file inside an owned folder that the user put there after the command ran is replaced
//! if it has the name of one of the command's outputs.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The marker of `command`'s output in `dir`.
pub fn marker(dir: &Path, command: &str) -> PathBuf {
    dir.join(format!(".cfra-{command}.json"))
}

/// Whether `dir` holds `command`'s marker.
pub fn is_owned(dir: &Path, command: &str) -> bool {
    marker(dir, command).is_file()
}

/// Whether `dir` is absent or an empty folder.
pub fn is_empty_or_absent(dir: &Path) -> Result<bool> {
    match std::fs::read_dir(dir) {
        Ok(mut entries) => Ok(entries.next().is_none()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(true),
        Err(e) => Err(Error::io(dir, e)),
    }
}

/// Claims `dir` as `command`'s output: creates it and its marker when it is absent or empty, accepts it
/// when the marker is there, and otherwise refuses unless `overwrite`. Returns whether the folder was
/// already this command's output.
///
/// Many processes may claim one new folder at once (eight `cfra reproduce -o OUT` started together):
/// the marker is written whole to a temporary file and hard-linked into place, so it appears complete
/// or not at all, and a folder that holds nothing but this command's claims in flight is still
/// claimable. Exactly one link wins; the others find the marker and take the folder as claimed.
pub fn claim(dir: &Path, command: &str, overwrite: bool) -> Result<bool> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::Invalid(format!(
            "{}: exists and is not a folder",
            dir.display()
        )));
    }
    let owned = is_owned(dir, command);
    // Another process writes into the folder only after its marker is linked, so a folder that holds
    // more than claims by the end of the scan shows the marker to a second look if it is being claimed.
    let claimable =
        || -> Result<bool> { Ok(holds_only_claims(dir, command)? || is_owned(dir, command)) };
    if !owned && !overwrite && !claimable()? {
        return Err(Error::Invalid(format!(
            "{}: the folder is not empty and was not written by `cfra {command}` (no {}); \
             choose another output folder or give `overwrite` to write into it",
            dir.display(),
            marker(dir, command)
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    if !owned {
        let text = serde_json::json!({
            "command": command,
            "version": crate::VERSION,
        });
        // One claim's link wins; the others find the marker there, which is as good.
        let marker = marker(dir, command);
        crate::files::link_new(
            &claim_file(dir, command),
            &marker,
            text.to_string().as_bytes(),
        )
        .map_err(|e| Error::io(&marker, e))?;
    }
    Ok(owned)
}

/// A temporary file of this process's own (pid and a count) that `command`'s marker is written to
/// before it is linked into `dir`.
fn claim_file(dir: &Path, command: &str) -> PathBuf {
    static CLAIMS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = CLAIMS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    dir.join(format!(
        "{}{}-{n}.tmp",
        claim_prefix(command),
        std::process::id()
    ))
}

/// The start of the name of every process's claim file for `command`.
fn claim_prefix(command: &str) -> String {
    format!(".cfra-{command}.json.claim.")
}

/// Whether `dir` is absent or holds nothing but claims of `command`: temporary marker files of
/// processes claiming it at this moment, and the marker one of them has just linked.
fn holds_only_claims(dir: &Path, command: &str) -> Result<bool> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(true),
        Err(e) => return Err(Error::io(dir, e)),
    };
    let prefix = claim_prefix(command);
    let marker = marker(dir, command);
    let marker = marker.file_name().unwrap_or_default();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name();
        if name == marker {
            continue;
        }
        let name = name.to_string_lossy();
        if !(name.starts_with(&prefix) && name.ends_with(".tmp")) {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Removes `dir` only when it holds `command`'s marker (it is that command's output); a folder without it
/// is refused unless `overwrite`.
pub fn remove_owned(dir: &Path, command: &str, overwrite: bool) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    if !is_owned(dir, command) && !is_empty_or_absent(dir)? && !overwrite {
        return Err(Error::Invalid(format!(
            "{}: exists and was not written by `cfra {command}` (no {}); \
             move it away or give `overwrite` to replace it",
            dir.display(),
            marker(dir, command)
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
        )));
    }
    std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// The files that make `dir` a training run, those present.
pub fn existing_run(dir: &Path) -> Vec<PathBuf> {
    RUN_FILES
        .iter()
        .map(|f| dir.join(f))
        .filter(|p| p.exists())
        .collect()
}

/// What `cfra train` writes in a run folder (and nothing else).
pub const RUN_FILES: [&str; 7] = [
    "last.json",
    "last.safetensors",
    "last.optim.safetensors",
    "best.json",
    "best.safetensors",
    "best.optim.safetensors",
    "log.csv",
];

/// The absolute, symlink-free form of `path`, also when it does not exist yet (its nearest existing
/// ancestor is resolved and the rest appended).
pub fn resolved(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    let mut tail = Vec::new();
    let mut head = absolute.as_path();
    loop {
        if let Ok(real) = head.canonicalize() {
            let mut out = real;
            for part in tail.iter().rev() {
                out.push(part);
            }
            return out;
        }
        match (head.parent(), head.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_os_string());
                head = parent;
            }
            _ => return absolute,
        }
    }
}

/// Refuses to replace an existing output file unless `overwrite` is set (the setting named in the
/// error: `--overwrite` on the command line).
pub fn check_file_free(path: &Path, overwrite: bool) -> Result<()> {
    if path.exists() && !overwrite {
        return Err(Error::Invalid(format!(
            "{} exists; `overwrite` replaces it",
            path.display()
        )));
    }
    Ok(())
}

/// Refuses an output that is one of the inputs (the same file or folder, however spelled).
/// `output` is `(flag, path)`; each input is `(flag, path)`.
pub fn check_not_input(output: (&str, &Path), inputs: &[(&str, &Path)]) -> Result<()> {
    let out = resolved(output.1);
    for (flag, input) in inputs {
        if resolved(input) == out {
            return Err(Error::Invalid(format!(
                "{} {}: the output is the input given to {flag}",
                output.0,
                output.1.display()
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_file_is_replaced_only_when_told() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("out.bin");
        assert!(check_file_free(&file, false).is_ok());
        std::fs::write(&file, b"theirs").unwrap();
        let e = check_file_free(&file, false).unwrap_err().to_string();
        assert!(
            e.contains("out.bin exists") && e.contains("`overwrite`"),
            "{e}"
        );
        assert!(check_file_free(&file, true).is_ok());
    }

    #[test]
    fn claims_empty_and_own_folders_only() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("out");
        assert!(!claim(&dir, "synth", false).unwrap());
        assert!(claim(&dir, "synth", false).unwrap());
        // Another command's output, or a user's folder, is refused without `overwrite`.
        let e = claim(&dir, "reproduce", false).unwrap_err().to_string();
        assert!(e.contains("`overwrite`") && e.contains("out"), "{e}");
        let user = tmp.path().join("user");
        std::fs::create_dir_all(&user).unwrap();
        std::fs::write(user.join("notes.txt"), "mine").unwrap();
        assert!(claim(&user, "synth", false).is_err());
        assert!(remove_owned(&user, "synth", false).is_err());
        assert!(user.join("notes.txt").is_file());
        assert!(!claim(&user, "synth", true).unwrap());
        assert!(user.join("notes.txt").is_file());
    }

    #[test]
    fn many_claims_of_one_new_folder_all_succeed() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("new");
        for _ in 0..20 {
            let _ = std::fs::remove_dir_all(&dir);
            let claims: Vec<bool> = std::thread::scope(|s| {
                let handles: Vec<_> = (0..8)
                    .map(|_| s.spawn(|| claim(&dir, "reproduce", false).unwrap()))
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            assert!(claims.iter().filter(|owned| !**owned).count() >= 1);
            assert!(is_owned(&dir, "reproduce"));
            let names: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
            assert_eq!(names.len(), 1, "only the marker stays");
        }
        // A claim in flight of another command still makes the folder someone else's.
        let other = tmp.path().join("other");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join(".cfra-synth.json.claim.1.tmp"), "{}").unwrap();
        assert!(claim(&other, "reproduce", false).is_err());
        assert!(!claim(&other, "synth", false).unwrap());
    }

    #[test]
    fn output_may_not_be_an_input() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a.csv");
        std::fs::write(&a, "x").unwrap();
        let same = tmp.path().join(".").join("a.csv");
        let e = check_not_input(("--per-image", &same), &[("--predictions", &a)]).unwrap_err();
        assert!(e.to_string().contains("--predictions"), "{e}");
        let other = tmp.path().join("b.csv");
        assert!(check_not_input(("--per-image", &other), &[("--predictions", &a)]).is_ok());
        let e = check_not_input(("-o", tmp.path()), &[("--dataset", tmp.path())]).unwrap_err();
        assert!(e.to_string().contains("--dataset"), "{e}");
    }
}
