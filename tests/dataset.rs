//! The dataset layer: the real formats' quirks on the project's fixtures (`fixtures/`, always) and on the
//! genuine samples (`../shared/datasets`: skipped when absent, an error under `CI=true`), the synthetic
//! generator, depth from point clouds, splits (the image-wise one against numpy's shuffle,
//! `tests/golden/shuffle.json`), and broken inputs.

mod common;

use cfra::dataset::split::{make_split, shuffled_indices, SplitMode, SplitSettings};
use cfra::dataset::synth::{generate, Layout, SynthSettings};
use cfra::dataset::{check, images, Dataset, Format, FormatChoice};
use cfra::progress::Quiet;
use common::*;
use std::collections::BTreeSet;
use std::fs;
use std::path::Path;

fn synth(dir: &Path, layout: Layout, images: usize, seed: u64, point_clouds: bool) {
    let cfg = SynthSettings {
        layout,
        images,
        seed,
        point_clouds,
        annotations_only: false,
    };
    generate(dir, &cfg, &Quiet).unwrap();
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
    let report = check::check(&d, &Quiet);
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
    let report = check::check(&d, &Quiet);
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
    let report = check::check(&d, &Quiet);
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
    let report = check::check(&d, &Quiet);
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
        &SynthSettings {
            layout: Layout::Cornell,
            images: 40,
            seed: 2,
            point_clouds: false,
            annotations_only: true,
        },
        &Quiet,
    )
    .unwrap();
    let d = Dataset::open(a.path(), FormatChoice::Auto).unwrap();
    let objects = cfra::dataset::split::find_object_map(&d, None)
        .unwrap()
        .expect("objects.csv");
    let cfg = |mode, folds| SplitSettings {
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
    let report = check::check(&d, &Quiet);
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

// The project's own fixtures (`fixtures/`, written by `tests/fixtures.rs`): the same formats and quirks
// as the genuine samples, on a fresh clone. Every expected count below is read off the fixture files as
// `tests/fixtures.rs` spells them out (four lines a Cornell rectangle, one line a Jacquard grasp).

/// Every line ending of `bytes` is CRLF, and there is at least one.
fn all_crlf(bytes: &[u8]) -> bool {
    let lf = bytes.iter().filter(|&&b| b == b'\n').count();
    lf > 0 && bytes.windows(2).filter(|w| w == b"\r\n").count() == lf
}

#[test]
fn fixture_cornell_quirks_counts_and_check() {
    let root = fixture("cornell");
    // The quirks are in the files themselves, so a generator that lost one fails here.
    for id in ["pcd0100", "pcd0101", "pcd0102"] {
        let cpos = fs::read(root.join(format!("01/{id}cpos.txt"))).unwrap();
        assert!(all_crlf(&cpos), "{id}: CRLF endings");
        assert!(
            cpos.windows(3).any(|w| w == b" \r\n"),
            "{id}: a trailing space after y"
        );
    }
    let nan = fs::read_to_string(root.join("01/pcd0101cpos.txt")).unwrap();
    assert_eq!(nan.lines().nth(8), Some("NaN NaN "), "line 9");
    assert_eq!(nan.lines().nth(11), Some("NaN NaN"), "line 12");
    assert_eq!(
        fs::metadata(root.join("01/pcd0102cneg.txt")).unwrap().len(),
        0
    );

    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Cornell);
    let ids: Vec<&str> = d.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["pcd0100", "pcd0101", "pcd0102"]);
    // cpos: 12, 16 and 4 lines, the NaN group of pcd0101 skipped; cneg: 4, 8 and 0 lines.
    let counts: Vec<(usize, usize)> = d
        .samples
        .iter()
        .map(|s| (s.positives.len(), s.negatives.len()))
        .collect();
    assert_eq!(counts, [(3, 1), (3, 2), (1, 0)]);
    assert_eq!(d.skipped, 1, "the NaN rectangle");
    assert_eq!(d.problems.len(), 1, "{:?}", d.problems);
    assert!(d.problems[0].file.ends_with("01/pcd0101cpos.txt"));
    assert_eq!(d.problems[0].line, Some(9));
    // Corners as written (trailing spaces gone, half pixels kept: compat rounds them when scoring), and
    // the rectangle after the NaN one read.
    let s0 = &d.samples[0];
    assert_eq!(
        s0.positives[0].corners,
        [
            [300.0, 220.0],
            [340.0, 220.0],
            [340.0, 240.0],
            [300.0, 240.0]
        ]
    );
    assert_eq!(s0.positives[1].corners[0], [320.5, 200.5]);
    assert_eq!(s0.positives[1].rounded().corners[0], [320.0, 200.0]);
    assert_eq!(s0.positives[1].rounded().corners[1], [320.0, 260.0]);
    assert_eq!(d.samples[1].positives[2].corners[0], [397.361, 144.17]);
    assert_eq!(d.samples[1].positives[2].corners[3], [389.691, 158.212]);
    // Files found beside the annotations.
    assert!(s0.rgb.is_some() && s0.depth.is_some() && s0.point_cloud.is_none());
    let s1 = &d.samples[1];
    assert!(s1.rgb.is_some() && s1.depth.is_none() && s1.point_cloud.is_some());
    assert!(d.samples[2].rgb.is_none() && d.samples[2].depth.is_none());
    let rgb = images::read_rgb(s0.rgb.as_ref().unwrap()).unwrap();
    assert_eq!((rgb.width, rgb.height), (640, 480));
    assert_eq!(&rgb.data[..3], &[156, 128, 96], "the table colour");
    let depth = images::read_depth_tiff(s0.depth.as_ref().unwrap()).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    assert_eq!((depth.at(0, 0), depth.at(230, 320)), (0.7, 0.65));

    // check: r.png + d.tiff of pcd0100, r.png + the point cloud of pcd0101 = 4 files read; problems: the
    // NaN line, pcd0101's missing d.tiff, pcd0102's missing r.png and d.tiff = 4.
    let report = check::check(&d, &Quiet);
    assert_eq!(report.images_read, 4);
    let text: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
    assert_eq!(text.len(), 4, "{text:?}");
    assert!(text
        .iter()
        .any(|t| t.contains("pcd0101 has no depth image") && t.contains("cfra dataset depth")));
    let out = cfra(&["dataset", "check", root.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(
        (
            &v["format"],
            &v["samples"],
            &v["positive"],
            &v["negative"],
            &v["skipped"]
        ),
        (
            &"cornell".into(),
            &3.into(),
            &7.into(),
            &3.into(),
            &1.into()
        )
    );
    assert_eq!(v["images_read"], 4);
    assert_eq!(v["problems"].as_array().unwrap().len(), 4);
}

#[test]
fn fixture_point_cloud_without_version_line_makes_its_depth_image() {
    let root = fixture("cornell");
    let text = fs::read_to_string(root.join("01/pcd0101.txt")).unwrap();
    let header: Vec<&str> = text.lines().take(10).collect();
    assert_eq!(header[0], "# .PCD v.7 - Point Cloud Data file format");
    assert_eq!(header[1], "FIELDS x y z rgb index");
    assert_eq!(header[9], "DATA ascii");
    assert!(header.contains(&"VIEWPOINT 0 0 0 1 0 0 0") && !text.contains("VERSION"));
    // `dataset depth` on a copy: the one cloud becomes pcd0101d.tiff, the other two samples have none.
    let dir = tempfile::tempdir().unwrap();
    fs::create_dir(dir.path().join("01")).unwrap();
    for entry in fs::read_dir(root.join("01")).unwrap() {
        let entry = entry.unwrap();
        fs::copy(entry.path(), dir.path().join("01").join(entry.file_name())).unwrap();
    }
    let out = cfra(&["dataset", "depth", dir.path().to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).starts_with(
            "1 depth image(s) written, 0 kept (use --force to rewrite), 2 sample(s) without a point cloud, 0 problem(s)"
        ),
        "{}",
        stdout(&out)
    );
    let depth = images::read_depth_tiff(&dir.path().join("01/pcd0101d.tiff")).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    // Each point's pixel holds |xyz| / 1000, and the fixture's points have norms of 600, 630 and 700 mm
    // (Pythagorean quadruples: 200-400-400, 280-280-490, 200-300-600).
    let mut points = 0;
    for line in text.lines().skip(10) {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let norm_mm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!([600.0, 630.0, 700.0].contains(&norm_mm), "{line}");
        assert_eq!(
            depth.data[v[4] as usize],
            (norm_mm / 1000.0) as f32,
            "{line}"
        );
        points += 1;
    }
    assert_eq!(points, 25);
    // Every other pixel is filled by averaging, so it lies between the nearest and farthest point.
    assert!(depth
        .data
        .iter()
        .all(|&d| (0.6 - 1e-6..=0.7 + 1e-6).contains(&d)));
}

#[test]
fn fixture_jacquard_keeps_repeated_lines_and_reads_stereo_minus_one() {
    let root = fixture("jacquard");
    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Jacquard);
    let a = "a5e1b2c3d4e5f60718293a4b5c6d7e8f";
    let b = "c0ffee00d15ea5e0fa11ab1e00b0a710";
    let ids: Vec<String> = d.samples.iter().map(|s| s.id.clone()).collect();
    assert_eq!(ids, [format!("0_{a}"), format!("1_{a}"), format!("0_{b}")]);
    let objects: BTreeSet<_> = d
        .samples
        .iter()
        .map(|s| s.object.clone().unwrap())
        .collect();
    assert_eq!(objects, BTreeSet::from([a.to_string(), b.to_string()]));
    for s in &d.samples {
        let bytes = fs::read(&s.annotation).unwrap();
        assert!(all_crlf(&bytes), "{}: CRLF", s.id);
        // x;y;theta of each line: some consecutive lines repeat it with another jaw size.
        let text = String::from_utf8(bytes).unwrap();
        let keys: Vec<&str> = text
            .lines()
            .map(|l| l.rsplitn(3, ';').nth(2).unwrap())
            .collect();
        assert!(keys.windows(2).any(|w| w[0] == w[1]), "{}", s.id);
    }
    // 6, 3 and 2 lines: one rectangle each, repeats kept.
    let counts: Vec<usize> = d.samples.iter().map(|s| s.positives.len()).collect();
    assert_eq!(counts, [6, 3, 2]);
    assert_eq!((d.skipped, d.problems.len()), (0, 0));
    // Line 1, 512;512;0;80;20: the opening runs along x, so the corners are 512 -/+ 40 and 512 -/+ 10.
    let first = &d.samples[0];
    assert_eq!(
        first.positives[0].corners,
        [
            [472.0, 502.0],
            [552.0, 502.0],
            [552.0, 522.0],
            [472.0, 522.0]
        ]
    );
    // Line 4, theta 90 degrees: angle -pi/2 (image y down), centre, opening and jaw as written.
    let g = first.positives[3].to_grasp();
    assert!((g.x - 430.25).abs() < 1e-9 && (g.y - 600.5).abs() < 1e-9);
    assert!((g.opening - 60.5).abs() < 1e-9 && (g.jaw - 24.0).abs() < 1e-9);
    assert!((g.angle.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    // The repeated lines differ in the jaw alone.
    assert_eq!(first.positives[0].to_grasp().jaw.round(), 20.0);
    assert_eq!(first.positives[1].to_grasp().jaw.round(), 40.0);

    // Images of view 0: 1024x1024; the object covers rows 472..552 and columns 452..572.
    let rgb = images::read_rgb(first.rgb.as_ref().unwrap()).unwrap();
    assert_eq!((rgb.width, rgb.height), (1024, 1024));
    let mask = images::read_gray_png(first.mask.as_ref().unwrap()).unwrap();
    assert!(mask.data.iter().all(|&v| v == 0.0 || v == 1.0));
    assert_eq!(mask.data.iter().filter(|&&v| v == 1.0).count(), 80 * 120);
    let perfect = images::read_depth_tiff(first.depth.as_ref().unwrap()).unwrap();
    assert_eq!((perfect.width, perfect.height), (1024, 1024));
    assert_eq!((perfect.at(0, 0), perfect.at(500, 500)), (1.5, 1.45));
    assert!(perfect.data.iter().all(|v| v.is_finite() && *v > 0.0));
    let stereo = images::read_depth_tiff(first.stereo_depth.as_ref().unwrap()).unwrap();
    // -1 where stereo saw nothing: the shadow band (12 rows x 120 columns) and a 4 x 10 patch.
    assert_eq!(
        stereo.data.iter().filter(|&&v| v == -1.0).count(),
        12 * 120 + 4 * 10
    );
    assert_eq!((stereo.at(560, 500), stereo.at(101, 905)), (-1.0, -1.0));
    assert!(stereo.data.iter().all(|&v| v == -1.0 || v > 1.0));

    // check: 4 files of view 0 read; view 1 of A and view 0 of B miss all 4 = 8 problems.
    let report = check::check(&d, &Quiet);
    assert_eq!((report.images_read, report.problems.len()), (4, 8));
    assert_eq!(report.objects, Some(2));
    assert_eq!(report.positive, 11);
    let out = cfra(&["dataset", "check", root.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!((&v["samples"], &v["objects"]), (&3.into(), &2.into()));
}

#[test]
fn fixture_clutter_reads_cornell_format_with_lf_and_finds_its_image() {
    let root = fixture("clutter");
    let d = Dataset::open(&root, FormatChoice::Auto).unwrap();
    assert_eq!(d.format, Format::Clutter);
    let ids: Vec<&str> = d.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["rgb_0000", "rgb_0001"]);
    for s in &d.samples {
        let bytes = fs::read(&s.annotation).unwrap();
        assert!(!bytes.contains(&b'\r') && !bytes.windows(2).any(|w| w == b" \n"));
        let lines = bytes.iter().filter(|&&b| b == b'\n').count();
        assert_eq!(s.positives.len() * 4, lines, "{}", s.id);
        assert!(s.negatives.is_empty());
    }
    assert_eq!(d.samples[0].positives.len(), 3);
    assert_eq!(d.samples[0].positives[1].corners[0], [401.5, 232.5]);
    assert_eq!(d.skipped, 0);
    assert!(d.samples[0]
        .rgb
        .as_ref()
        .is_some_and(|p| p.ends_with("images/rgb_0000.png")));
    assert!(d.samples[1].rgb.is_none());
    let report = check::check(&d, &Quiet);
    assert_eq!((report.images_read, report.problems.len()), (1, 1));
    assert!(report.problems[0]
        .message
        .contains("rgb_0001 has no RGB image"));
    let strict = cfra(&["dataset", "check", root.to_str().unwrap(), "--strict"]);
    assert!(!strict.status.success(), "a problem fails --strict");
}

/// Flags that a mode would ignore are usage errors naming them, and nothing is written: `split
/// --objects` outside object-wise splits, `synth --no-point-clouds` where no point cloud is written.
#[test]
fn split_and_synth_refuse_flags_their_mode_ignores() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    synth(&ds, Layout::Cornell, 4, 1, false);
    let map = dir.path().join("objects.csv");
    fs::write(&map, "image,object\n").unwrap();
    let split = dir.path().join("split.json");
    let out = cfra(&[
        "split",
        "--dataset",
        ds.to_str().unwrap(),
        "--mode",
        "image-wise",
        "--objects",
        map.to_str().unwrap(),
        "-o",
        split.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--objects"), "{}", stderr(&out));
    assert!(!split.exists());
    for extra in [
        &["--layout", "jacquard"][..],
        &["--layout", "cornell", "--annotations-only"],
    ] {
        let target = dir.path().join("synth");
        let mut args = vec!["synth", "--images", "2", "--no-point-clouds", "-o"];
        args.push(target.to_str().unwrap());
        args.extend_from_slice(extra);
        let out = cfra(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("--no-point-clouds"),
            "{}",
            stderr(&out)
        );
        assert!(!target.exists(), "{extra:?} wrote something");
    }
}
