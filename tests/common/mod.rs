//! Helpers shared by the integration tests: where the golden files and the shared real samples are, and
//! running the binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Output;

pub fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

/// `../shared/datasets/<name>` if it is there; otherwise prints that the test skipped and returns None.
pub fn shared_dataset(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/datasets")
        .join(name);
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!(
            "skipped: {} is missing (the real samples live beside the repository)",
            p.display()
        );
        None
    }
}

/// Runs the `cfra` binary with arguments.
pub fn cfra(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_cfra"))
        .args(args)
        .output()
        .expect("the cfra binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Reads a small CSV with a header into rows of fields.
pub fn read_csv(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}
