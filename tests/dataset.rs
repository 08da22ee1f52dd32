//! The dataset layer: the real samples' quirks, the synthetic generator, depth from point clouds, splits
//! (the image-wise one against numpy's shuffle, `tests/golden/shuffle.json`), and broken inputs.

mod common;

use cfra::dataset::split::{make_split, shuffled_indices, SplitConfig, SplitMode};
use cfra::dataset::synth::{generate, Layout, SynthConfig};
use cfra::dataset::{check, images, Dataset, Format, FormatChoice};
use common::*;
use std::collections::BTreeSet;
use std::fs;
use std::path::Path;

fn synth(dir: &Path, layout: Layout, images: usize, seed: u64, point_clouds: bool) {
    let cfg = SynthConfig {
        layout,
        images,
        seed,
        point_clouds,
        annotations_only: false,
    };
    generate(dir, &cfg).unwrap();
}

#[test]
fn real_cornell_sample_counts_and_quirks() {
    let Some(root) = shared_dataset("cornell-sample") else {
        return;
    };
    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Cornell);
    assert_eq!(d.samples.len(), 80);
    assert_eq!(d.samples[0].id, "pcd0100");
    assert_eq!(d.samples[79].id, "pcd0179");
    assert_eq!(d.skipped, 1, "the NaN rectangle of pcd0165cpos.txt");
    assert!(d
        .problems
        .iter()
        .any(|p| p.file.ends_with("pcd0165cpos.txt") && p.line == Some(9)));
    let empty = d.sample("pcd0154").unwrap();
    assert!(empty.negatives.is_empty() && !empty.positives.is_empty());
    let report = check::check(&d);
    // Six samples have r.png and d.tiff; the other 74 miss both.
    assert_eq!(report.images_read, 12);
    assert_eq!(
        report
            .problems
            .iter()
            .filter(|p| p.message.contains("no RGB image"))
            .count(),
        74
    );
}

#[test]
fn real_jacquard_sample_reads_lzw_depth_and_keeps_duplicates() {
    let Some(root) = shared_dataset("jacquard-sample") else {
        return;
    };
    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Jacquard);
    assert_eq!(d.samples.len(), 25);
    let objects: BTreeSet<_> = d
        .samples
        .iter()
        .map(|s| s.object.clone().unwrap())
        .collect();
    assert_eq!(objects.len(), 5);
    let first = &d.samples[0];
    let lines = fs::read_to_string(&first.annotation)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .count();
    assert_eq!(
        first.positives.len(),
        lines,
        "every line is one rectangle, duplicates kept"
    );
    let report = check::check(&d);
    assert_eq!(
        report.images_read, 40,
        "2 complete objects x 5 views x 4 files"
    );
    let depth = images::read_depth_tiff(first.depth.as_ref().unwrap()).unwrap();
    assert_eq!((depth.width, depth.height), (1024, 1024));
    assert!(depth.data.iter().all(|v| v.is_finite()));
    let stereo = images::read_depth_tiff(first.stereo_depth.as_ref().unwrap()).unwrap();
    assert!(
        stereo.data.contains(&-1.0),
        "stereo depth marks missing values with -1"
    );
}

#[test]
fn real_clutter_sample_reads_without_images() {
    let Some(root) = shared_dataset("clutter-sample") else {
        return;
    };
    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Clutter);
    assert_eq!(d.samples.len(), 10);
    assert_eq!(d.samples[0].id, "rgb_0000");
    // Four lines a rectangle, none unreadable (the files hold 25 to 34 rectangles each).
    for s in &d.samples {
        let lines = fs::read_to_string(&s.annotation).unwrap().lines().count();
        assert_eq!(s.positives.len() * 4, lines, "{}", s.id);
    }
    assert_eq!(d.skipped, 0);
    let out = cfra(&["dataset", "check", root.to_str().unwrap(), "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["samples"], 10);
    assert_eq!(
        v["problems"].as_array().unwrap().len(),
        10,
        "one missing image each"
    );
    let strict = cfra(&["dataset", "check", root.to_str().unwrap(), "--strict"]);
    assert!(!strict.status.success());
}

#[test]
fn synthetic_cornell_is_deterministic_clean_and_consistent_with_its_point_clouds() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    synth(a.path(), Layout::Cornell, 5, 7, true);
    synth(b.path(), Layout::Cornell, 5, 7, true);
    for f in [
        "01/pcd0100r.png",
        "01/pcd0102cpos.txt",
        "01/pcd0104.txt",
        "01/pcd0103d.tiff",
        "objects.csv",
    ] {
        assert_eq!(
            fs::read(a.path().join(f)).unwrap(),
            fs::read(b.path().join(f)).unwrap(),
            "{f}"
        );
    }
    let d = Dataset::open(a.path(), FormatChoice::Auto).unwrap();
    let report = check::check(&d);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.samples, 5);
    assert!(report.positive >= 15 && report.negative >= 10);
    // Every pixel with a point has depth |xyz| / 1000, computed here independently of the library.
    let depth = images::read_depth_tiff(&a.path().join("01/pcd0101d.tiff")).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    let text = fs::read_to_string(a.path().join("01/pcd0101.txt")).unwrap();
    assert!(!text.contains("VERSION") && text.contains("VIEWPOINT"));
    let mut points = 0;
    for line in text.lines().skip_while(|l| !l.starts_with("DATA")).skip(1) {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let expected = ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() / 1000.0) as f32;
        assert_eq!(depth.data[v[4] as usize], expected);
        points += 1;
    }
    assert!(
        points > 640 * 480 * 3 / 4 && points < 640 * 480,
        "{points} points"
    );
    assert!(depth
        .data
        .iter()
        .all(|v| v.is_finite() && *v > 0.3 && *v < 1.0));
    // A different seed gives a different dataset.
    let c = tempfile::tempdir().unwrap();
    synth(c.path(), Layout::Cornell, 2, 8, false);
    assert_ne!(
        fs::read(a.path().join("01/pcd0100cpos.txt")).unwrap(),
        fs::read(c.path().join("01/pcd0100cpos.txt")).unwrap()
    );
    assert!(!c.path().join("01/pcd0100.txt").exists());
}

#[test]
fn synthetic_jacquard_is_clean_with_objects_in_several_views() {
    let a = tempfile::tempdir().unwrap();
    synth(a.path(), Layout::Jacquard, 10, 3, false);
    let d = Dataset::open(a.path(), FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Jacquard);
    let report = check::check(&d);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.objects, Some(2));
    assert_eq!(report.images_read, 40);
    let rgb = images::read_rgb(d.samples[0].rgb.as_ref().unwrap()).unwrap();
    assert_eq!((rgb.width, rgb.height), (1024, 1024));
    // Jaw-size duplicates: consecutive lines with the same x;y;theta.
    let text = fs::read_to_string(&d.samples[0].annotation).unwrap();
    let keys: Vec<String> = text
        .lines()
        .map(|l| l.rsplitn(3, ';').nth(2).unwrap().to_string())
        .collect();
    assert!(keys.windows(2).any(|w| w[0] == w[1]));
}

#[test]
fn dataset_depth_writes_skips_and_forces() {
    let a = tempfile::tempdir().unwrap();
    synth(a.path(), Layout::Cornell, 2, 1, true);
    let tiff = a.path().join("01/pcd0100d.tiff");
    let original = fs::read(&tiff).unwrap();
    fs::remove_file(&tiff).unwrap();
    let out = cfra(&[
        "dataset",
        "depth",
        a.path().to_str().unwrap(),
        "--jobs",
        "1",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("1 depth image(s) written, 1 kept"),
        "{}",
        stdout(&out)
    );
    assert_eq!(
        fs::read(&tiff).unwrap(),
        original,
        "the same depth as the generator wrote"
    );
    let out = cfra(&["dataset", "depth", a.path().to_str().unwrap(), "--force"]);
    assert!(
        stdout(&out).contains("2 depth image(s) written"),
        "{}",
        stdout(&out)
    );
    // A broken cloud is reported and the others are still converted.
    fs::write(
        a.path().join("01/pcd0101.txt"),
        "FIELDS x y rgb index\nDATA ascii\n1 2 3 4\n",
    )
    .unwrap();
    let out = cfra(&["dataset", "depth", a.path().to_str().unwrap(), "--force"]);
    assert!(out.status.success());
    assert!(
        stderr(&out).contains("pcd0101.txt") && stdout(&out).contains("1 depth image(s) written")
    );
}

#[test]
fn image_wise_split_is_numpys_shuffle() {
    let cases: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(golden("shuffle.json")).unwrap()).unwrap();
    for case in cases.as_array().unwrap() {
        let n = case["n"].as_u64().unwrap() as usize;
        let seed = case["seed"].as_u64().unwrap() as u32;
        let expected: Vec<usize> = case["indices"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(shuffled_indices(n, seed), expected, "n={n} seed={seed}");
    }
}

#[test]
fn splits_on_a_synthetic_dataset() {
    let a = tempfile::tempdir().unwrap();
    generate(
        a.path(),
        &SynthConfig {
            layout: Layout::Cornell,
            images: 40,
            seed: 2,
            point_clouds: false,
            annotations_only: true,
        },
    )
    .unwrap();
    let d = Dataset::open(a.path(), FormatChoice::Auto).unwrap();
    let objects = cfra::dataset::split::find_object_map(&d, None)
        .unwrap()
        .expect("objects.csv");
    let cfg = |mode, folds| SplitConfig {
        mode,
        folds,
        seed: 123,
        test_fraction: 0.1,
        val_fraction: Some(0.1),
    };
    let iw = make_split(&d, None, &cfg(SplitMode::ImageWise, 1)).unwrap();
    let order = shuffled_indices(40, 123);
    let ids: Vec<&str> = d.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(
        iw.folds[0].test,
        order[36..]
            .iter()
            .map(|&i| ids[i].to_string())
            .collect::<Vec<_>>()
    );
    assert_eq!(iw.folds[0].train.len() + iw.folds[0].val.len(), 36);
    assert_eq!(iw.folds[0].val.len(), 4);
    let seq = make_split(&d, None, &cfg(SplitMode::Sequential, 3)).unwrap();
    assert_eq!(
        seq.folds[0].test,
        ids[36..].iter().map(|s| s.to_string()).collect::<Vec<_>>()
    );
    assert_eq!(
        seq.folds[1].test,
        ids[32..36]
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    );
    let ow = make_split(&d, Some(&objects), &cfg(SplitMode::ObjectWise, 5)).unwrap();
    let mut tested = BTreeSet::new();
    for fold in &ow.folds {
        let test_objects: BTreeSet<&String> = fold.test.iter().map(|id| &objects[id]).collect();
        for id in fold.train.iter().chain(&fold.val) {
            assert!(!test_objects.contains(&objects[id]), "object on both sides");
        }
        for id in &fold.test {
            assert!(tested.insert(id.clone()), "{id} tested twice");
        }
        assert_eq!(fold.train.len() + fold.val.len() + fold.test.len(), 40);
    }
    assert_eq!(tested.len(), 40, "the folds partition the samples");
    // No mapping: a clear error.
    fs::remove_file(a.path().join("objects.csv")).unwrap();
    let out = cfra(&[
        "split",
        "--dataset",
        a.path().to_str().unwrap(),
        "--mode",
        "object-wise",
        "-o",
        a.path().join("s.json").to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("--objects"),
        "{}",
        stderr(&out)
    );
    // The CLI writes the JSON the issue describes.
    let out = cfra(&[
        "split",
        "--dataset",
        a.path().to_str().unwrap(),
        "--mode",
        "image-wise",
        "-o",
        a.path().join("s.json").to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let v: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(a.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(v["mode"], "image-wise");
    assert_eq!(v["folds"][0]["test"].as_array().unwrap().len(), 4);
    assert_eq!(v["dataset"].as_str().unwrap().len(), 16);
}

#[test]
fn broken_files_are_problems_and_good_samples_survive() {
    let a = tempfile::tempdir().unwrap();
    synth(a.path(), Layout::Cornell, 3, 4, false);
    let png = a.path().join("01/pcd0100r.png");
    let bytes = fs::read(&png).unwrap();
    fs::write(&png, &bytes[..bytes.len() / 3]).unwrap();
    fs::write(
        a.path().join("01/pcd0101cpos.txt"),
        b"1 2\r\n3 \xff\xfe\r\n5 6\r\n7 8\r\n",
    )
    .unwrap();
    fs::write(a.path().join("01/pcd0102d.tiff"), b"").unwrap();
    let d = Dataset::open(a.path(), FormatChoice::Auto).unwrap();
    assert_eq!(d.samples.len(), 3);
    let report = check::check(&d);
    let text: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
    assert!(text.iter().any(|t| t.contains("pcd0100r.png")), "{text:?}");
    assert!(
        text.iter().any(|t| t.contains("pcd0101cpos.txt:2")),
        "{text:?}"
    );
    assert!(text.iter().any(|t| t.contains("pcd0102d.tiff")), "{text:?}");
    let out = cfra(&["dataset", "check", a.path().to_str().unwrap()]);
    assert!(
        out.status.success(),
        "a readable dataset with problems exits 0"
    );
    let empty = tempfile::tempdir().unwrap();
    let out = cfra(&["dataset", "check", empty.path().to_str().unwrap()]);
    assert!(!out.status.success() && stderr(&out).contains("no dataset found"));
}
