//! The input cache (`cfra dataset cache`, `pipeline::cache`): a record read back gives the example the
//! pictures give (RGB within its 8-bit rounding, depth within its 16-bit one; the view, truths and
//! targets exactly), for Cornell-style crops under both protocols and for resized Jacquard pictures;
//! training and evaluation read it; and a cache that does not fit the run is refused naming why.

mod common;

use cfra::dataset::{Dataset, FormatChoice};
use cfra::input::Input;
use cfra::input::{Normalisation, WIDTH_SCALE};
use cfra::pipeline::cache::{self, Cache, CacheSettings};
use cfra::pipeline::{load_example, ViewSettings};
use cfra::progress::Quiet;
use cfra::protocol::Protocol;
use common::*;
use std::path::Path;

fn synth(dir: &Path, layout: &str, images: usize) -> Dataset {
    let ds = dir.join(layout);
    let images = images.to_string();
    let mut args = vec!["synth", "--layout", layout, "--images", &images];
    // Only the Cornell layout writes point clouds (the flag is refused for the others).
    if layout == "cornell" {
        args.push("--no-point-clouds");
    }
    args.extend(["--seed", "5", "-o", ds.to_str().unwrap()]);
    let o = cfra(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    Dataset::open(&ds, FormatChoice::Auto).unwrap()
}

fn policy(protocol: Protocol, size: usize) -> ViewSettings {
    ViewSettings {
        protocol,
        input_size: size,
        augment: false,
        normalisation: Normalisation::SharedMean,
        target_width: WIDTH_SCALE,
        window: cfra::input::CORNELL_CROP,
    }
}

#[test]
fn records_give_the_examples_the_pictures_give() {
    let dir = tempfile::tempdir().unwrap();
    let cornell = synth(dir.path(), "cornell", 6);
    let jacquard = synth(dir.path(), "jacquard", 4);
    for (dataset, protocol, input) in [
        (&cornell, Protocol::GrConvNet, Input::Rgbd),
        (&cornell, Protocol::Strict, Input::Rgb),
        (&jacquard, Protocol::GrConvNet, Input::Rgbd),
        (&jacquard, Protocol::Strict, Input::Depth),
    ] {
        let policy = policy(protocol, 64);
        let spec = CacheSettings::of(dataset.format.framing(), input, &policy);
        let path = dir.path().join("c.cache");
        let summary = cache::write(dataset, &spec, &path, true, &Quiet).unwrap();
        assert_eq!(summary.samples, dataset.samples.len());
        assert!(summary.problems.is_empty());
        let cache = Cache::open(&path).unwrap();
        let all: Vec<_> = dataset.samples.iter().collect();
        cache.check(dataset, &all, input, &policy).unwrap();
        let plane = 64 * 64;
        for s in &dataset.samples {
            let want = load_example(dataset, s, input, &policy, None).unwrap();
            let got = cache.load(dataset, s, &policy).unwrap();
            assert_eq!(got.view, want.view, "{}", s.id);
            assert_eq!(got.truths, want.truths);
            assert_eq!(got.target, want.target);
            assert_eq!(got.input.len(), want.input.len());
            let rgb = if input == Input::Depth { 0 } else { 3 * plane };
            let worst = |range: std::ops::Range<usize>| {
                range
                    .map(|i| (got.input[i] - want.input[i]).abs())
                    .fold(0.0, f32::max)
            };
            // Rounding to 8 bits moves a value by at most 0.5 / 255, and the plane's mean as much.
            assert!(worst(0..rgb) <= 1.0 / 255.0 + 1e-6, "{}: rgb", s.id);
            assert!(worst(rgb..got.input.len()) <= 1e-3, "{}: depth", s.id);
        }
    }
}

#[test]
fn a_cache_that_does_not_fit_the_run_is_refused_naming_why() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = synth(dir.path(), "cornell", 4);
    let all: Vec<_> = dataset.samples.iter().collect();
    let compat = policy(Protocol::GrConvNet, 48);
    let spec = CacheSettings::of(dataset.format.framing(), Input::Rgb, &compat);
    let path = dir.path().join("c.cache");
    cache::write(&dataset, &spec, &path, false, &Quiet).unwrap();
    let e = cache::write(&dataset, &spec, &path, false, &Quiet).unwrap_err();
    assert!(e.to_string().contains("`overwrite`"), "{e}");
    let c = Cache::open(&path).unwrap();
    let refused = |input: Input, policy: &ViewSettings, dataset: &Dataset| {
        let all: Vec<_> = dataset.samples.iter().collect();
        c.check(dataset, &all, input, policy)
            .unwrap_err()
            .to_string()
    };
    let e = refused(Input::Rgbd, &compat, &dataset);
    assert!(e.contains("c.cache") && e.contains("rgb at 48"), "{e}");
    let e = refused(Input::Rgb, &policy(Protocol::Strict, 48), &dataset);
    assert!(e.contains("strict crops"), "{e}");
    let e = refused(Input::Rgb, &policy(Protocol::GrConvNet, 64), &dataset);
    assert!(e.contains("at 64"), "{e}");
    let augmenting = ViewSettings {
        augment: true,
        ..compat.clone()
    };
    let e = refused(Input::Rgb, &augmenting, &dataset);
    assert!(e.contains("`no_augment`"), "{e}");
    // An annotation edited after the cache was made, and a sample it never saw.
    let mut edited = dataset.clone();
    edited.samples[1].positives[0].corners[0][0] += 1.0;
    let e = refused(Input::Rgb, &compat, &edited);
    assert!(
        e.contains(&edited.samples[1].annotation.display().to_string()) && e.contains("changed"),
        "{e}"
    );
    let mut grown = dataset.clone();
    grown.samples[0].id = "pcd9999".into();
    let e = refused(Input::Rgb, &compat, &grown);
    assert!(e.contains("no record of pcd9999"), "{e}");
    assert!(c.check(&dataset, &all, Input::Rgb, &compat).is_ok());
    // A truncated file, and one that is not a cache.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.cache");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let e = Cache::open(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.cache") && e.contains("truncated"), "{e}");
    let foreign = dir.path().join("x.cache");
    std::fs::write(&foreign, vec![7u8; 5000]).unwrap();
    let e = Cache::open(&foreign).unwrap_err().to_string();
    assert!(e.contains("not a cfra input cache"), "{e}");
}

#[test]
fn train_and_eval_read_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = synth_with_split(dir.path(), 8, &[]);
    let cache = dir.path().join("ds.cache");
    let c = cache.to_str().unwrap();
    let o = cfra(&[
        "dataset", "cache", &ds, "-o", c, "--size", "48", "--input", "rgb", "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["samples"], 8);
    let run = dir.path().join("run");
    let cached_run = |extra: &[&str]| {
        let mut args = vec!["--input-size", "48", "--epochs", "1", "--cache", c];
        args.extend_from_slice(extra);
        train(&ds, &split, &run, &args)
    };
    let o = cached_run(&[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--no-augment"), "{}", stderr(&o));
    let o = cached_run(&["--no-augment"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let eval = |extra: &[&str]| {
        let model = run.to_str().unwrap();
        let mut args = vec!["eval", "--model", model, "--dataset", &ds, "--json"];
        args.extend_from_slice(extra);
        cfra(&args)
    };
    let o = eval(&["--split", &split, "--cache", c]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cached: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(cached["images"], 2);
    assert_eq!(cached["model"]["arch"], "cfra");
    // Strict views are centred crops, which this compat cache does not hold.
    let o = eval(&["--protocol", "strict", "--cache", c]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("strict crops"), "{}", stderr(&o));
}
