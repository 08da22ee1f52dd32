//! Helpers shared by the integration tests: where the golden files, the project's fixtures and the shared
//! real samples are, and running the binary.
//!
//! The genuine samples in `../shared/datasets` are not part of the repository: where they are missing a
//! test of them prints `skipped: ...` and returns, except under `CI=true` (CI always has them), where their
//! absence fails the test. The real formats are also covered on a fresh clone by `fixtures/`. The same
//! holds for the Python packages of the PyTorch-twin tests ([`python_has`]).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Output;

pub fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

/// `fixtures/<name>`: the project's own small files in the real formats (see `fixtures/README.md`).
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// Whether this is a CI run (`CI=true`), where the shared samples must be there.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

/// `../shared/datasets/<name>` if it is there; otherwise prints that the test skipped and returns None.
/// Under `CI=true` a missing folder panics instead: CI has the samples, so their absence is a broken
/// setup, never a silent pass.
pub fn shared_dataset(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/datasets")
        .join(name);
    if p.is_dir() {
        Some(p)
    } else if in_ci() {
        panic!(
            "{} is missing, and CI=true: CI runs with the real samples beside the repository \
             (../shared/datasets), so their absence is an error, not a skip",
            p.display()
        );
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

/// Starts `n` `cfra` processes with the same arguments at once and waits for them all; their outputs
/// in the order they were started.
pub fn cfra_at_once(n: usize, args: &[&str]) -> Vec<Output> {
    let children: Vec<_> = (0..n)
        .map(|_| {
            std::process::Command::new(env!("CARGO_BIN_EXE_cfra"))
                .args(args)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("the cfra binary starts")
        })
        .collect();
    children
        .into_iter()
        .map(|c| c.wait_with_output().expect("the cfra binary runs"))
        .collect()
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

/// Whether python3 with the given modules (e.g. "torch, safetensors") is installed; prints why a test
/// skips when not. Under `CI=true` a missing module panics instead: `.ci/run` makes the virtual
/// environment these tests use (python/requirements-ci.txt) and puts it first on the PATH, so a missing
/// package there is a broken setup, never a silent pass.
pub fn python_has(modules: &str) -> bool {
    let o = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output();
    let ok = o.as_ref().is_ok_and(|o| o.status.success());
    if !ok {
        let why = match &o {
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
            Err(e) => e.to_string(),
        };
        if in_ci() {
            panic!(
                "python3 with {modules} is not installed, and CI=true: .ci/run installs them \
                 (python/requirements-ci.txt); python3 said: {why}"
            );
        }
        eprintln!("skipped: python3 with {modules} is not installed");
    }
    ok
}

/// Trains the tiny network for 2 epochs; `extra` adds flags or overrides these.
pub fn train(ds: &str, split: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let defaults = [
        ("--preset", "tiny"),
        ("--input-size", "64"),
        ("--batch", "4"),
        ("--lr", "1e-3"),
        ("--epochs", "2"),
    ];
    let mut args = vec![
        "train",
        "--dataset",
        ds,
        "--split",
        split,
        "-o",
        out.to_str().unwrap(),
    ];
    for (flag, value) in defaults {
        if !extra.contains(&flag) {
            args.extend([flag, value]);
        }
    }
    args.extend_from_slice(extra);
    cfra(&args)
}

/// A generated Cornell-layout dataset of `images` samples (seed 11, no point clouds) in `dir/ds` and an
/// image-wise split of it with a quarter for testing (`split_extra` adds flags, e.g. a val fraction) in
/// `dir/split.json`; returns both paths.
pub fn synth_with_split(dir: &Path, images: usize, split_extra: &[&str]) -> (String, String) {
    let ds = dir.join("ds");
    let out = cfra(&[
        "synth",
        "--layout",
        "cornell",
        "--images",
        &images.to_string(),
        "--no-point-clouds",
        "--seed",
        "11",
        "-o",
        ds.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let split = dir.join("split.json");
    let mut args = vec![
        "split",
        "--dataset",
        ds.to_str().unwrap(),
        "--mode",
        "image-wise",
        "--test-fraction",
        "0.25",
    ];
    args.extend_from_slice(split_extra);
    args.extend(["-o", split.to_str().unwrap()]);
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    (
        ds.to_str().unwrap().to_string(),
        split.to_str().unwrap().to_string(),
    )
}
