//! The `cfra eval --predictions` and `cfra grasps` commands, driven as a user would, on the project's
//! fixtures (`fixtures/`), the real samples in `../shared/datasets` (skipped when absent, an error under
//! `CI=true`), the golden maps, and broken inputs built in a temp dir.

mod common;

use common::*;
use std::fs;

/// Truth rectangles turned into predictions: `image,x,y,angle,width,height,quality`, one per sample.
fn truths_as_predictions(root: &std::path::Path, shift_x: f64, turn_deg: f64) -> String {
    let dataset = cfra::dataset::Dataset::open(root, cfra::dataset::FormatChoice::Auto).unwrap();
    let mut csv = String::from("image,x,y,angle,width,height,quality\n");
    for s in &dataset.samples {
        if let Some(r) = s.positives.first() {
            let g = r.to_grasp();
            csv.push_str(&format!(
                "{},{},{},{},{},{},1.0\n",
                s.id,
                g.x + shift_x,
                g.y,
                g.angle + turn_deg.to_radians(),
                g.opening,
                g.jaw
            ));
        }
    }
    csv
}

fn eval_json(
    dataset: &std::path::Path,
    predictions: &std::path::Path,
    extra: &[&str],
) -> serde_json::Value {
    let mut args = vec![
        "eval",
        "--dataset",
        dataset.to_str().unwrap(),
        "--predictions",
        predictions.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_str(&stdout(&out)).unwrap()
}

/// Every truth resubmitted matches; turned by 35 degrees or moved off the object, fewer do.
fn resubmitted_truths_match_and_perturbed_ones_do_not(name: &str, root: &std::path::Path) {
    let dir = tempfile::tempdir().unwrap();
    let dataset = cfra::dataset::Dataset::open(root, cfra::dataset::FormatChoice::Auto).unwrap();
    let with_truth = dataset
        .samples
        .iter()
        .filter(|s| !s.positives.is_empty())
        .count();
    // Every protocol, and `compat`, the alias of `grconvnet`.
    let names = cfra::protocol::ALL.map(|p| p.name());
    for protocol in names.into_iter().chain(["compat"]) {
        let exact = dir.path().join("exact.csv");
        fs::write(&exact, truths_as_predictions(root, 0.0, 0.0)).unwrap();
        let v = eval_json(root, &exact, &["--protocol", protocol]);
        assert_eq!(v["images"], dataset.samples.len(), "{name}");
        assert_eq!(
            v["correct"], with_truth,
            "{name} {protocol}: every truth resubmitted matches"
        );
        let canonical = if protocol == "compat" {
            "grconvnet"
        } else {
            protocol
        };
        assert_eq!(v["protocol"], canonical);
        // Turned by 35 degrees: beyond the 30 degree threshold, nothing may match the same rectangle.
        // Other truths of the same image may still match, so compare with a turn of 0 per image.
        let turned = dir.path().join("turned.csv");
        fs::write(&turned, truths_as_predictions(root, 0.0, 35.0)).unwrap();
        let t = eval_json(root, &turned, &["--protocol", protocol]);
        assert!(
            t["correct"].as_u64().unwrap() < v["correct"].as_u64().unwrap(),
            "{name}: turned"
        );
        // Moved sideways by a few hundred pixels: off the object.
        let moved = dir.path().join("moved.csv");
        fs::write(&moved, truths_as_predictions(root, 400.0, 0.0)).unwrap();
        let m = eval_json(root, &moved, &["--protocol", protocol]);
        assert!(
            m["correct"].as_u64().unwrap() * 4 < with_truth as u64,
            "{name}: moved {m}"
        );
        let sweep = v["sweep"].as_array().unwrap();
        assert_eq!(sweep.len(), 4);
    }
}

#[test]
fn truths_resubmitted_succeed_and_perturbed_ones_fail_on_every_real_dataset() {
    for name in ["cornell-sample", "jacquard-sample", "clutter-sample"] {
        let Some(root) = shared_dataset(name) else {
            return;
        };
        resubmitted_truths_match_and_perturbed_ones_do_not(name, &root);
    }
}

#[test]
fn truths_resubmitted_succeed_and_perturbed_ones_fail_on_every_fixture() {
    for name in [
        "cornell",
        "jacquard",
        "clutter",
        "ocid",
        "grasp-anything",
        "vmrd",
        "graspnet",
        "jacquard-v2",
    ] {
        resubmitted_truths_match_and_perturbed_ones_do_not(name, &fixture(name));
    }
}

/// `cfra eval --per-image` on the Cornell fixture (`fixtures/predictions/cornell.csv`). The IoUs are worked
/// out by hand from the fixture's axis-aligned rectangles; `compat` fills pixels as scikit-image does, a
/// pixel counting when its centre is inside or on the edge, so an axis-aligned rectangle from column c0 to
/// c1 and row r0 to r1 covers (c1 - c0 + 1)(r1 - r0 + 1) pixels; `strict` takes areas.
/// - pcd0100: truth columns 300..340, rows 220..240 (its other two truths are turned 90 degrees and 34.4
///   degrees, beyond the 30 degree gate); the best prediction (quality 0.9) is the same 40 x 20 rectangle
///   10 px to the right. compat: 31 x 21 shared of 41 x 21 each, 651 / (2 * 861 - 651) = 651 / 1071 =
///   0.607843; strict: 30 x 20 / (2 * 800 - 600) = 0.6. The second prediction (quality 0.4) is the truth
///   itself: IoU 1 under `--top-k 2`.
/// - pcd0101: the prediction sits on the truth at columns 250..290, rows 300..320, turned 35 degrees:
///   gated out; the truth at 63 degrees is within 30 degrees of it but 70 px away: IoU 0 everywhere.
/// - pcd0102: truth columns 400..440, rows 100..120, prediction 24 px to the right. compat: 17 x 21 shared,
///   357 / (2 * 861 - 357) = 17 / 65 = 0.261538 > 0.25, a success; strict: 16 / 64 = 0.25 exactly, not
///   above the threshold, a failure. The one decision where the protocols differ.
#[test]
fn fixture_eval_per_image_matches_hand_worked_ious() {
    let root = fixture("cornell");
    let predictions = fixture("predictions/cornell.csv");
    let dir = tempfile::tempdir().unwrap();
    let per_image = dir.path().join("per_image.csv");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--dataset",
            root.to_str().unwrap(),
            "--predictions",
            predictions.to_str().unwrap(),
            "--per-image",
            per_image.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = cfra(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        (out, fs::read_to_string(&per_image).unwrap())
    };
    let (out, text) = run(&[]);
    assert!(
        stderr(&out).contains("pcd0101cpos.txt:9"),
        "the NaN rectangle is reported: {}",
        stderr(&out)
    );
    assert!(
        stdout(&out).contains("3 images (cornell), grconvnet protocol, top-1: 2 correct"),
        "{}",
        stdout(&out)
    );
    assert!(
        stdout(&out).contains("truth rectangles skipped: 1"),
        "{}",
        stdout(&out)
    );
    assert_eq!(
        text,
        "image,success,best_iou\npcd0100,true,0.607843\npcd0101,false,0.000000\npcd0102,true,0.261538\n"
    );
    let (_, text) = run(&["--protocol", "strict"]);
    assert_eq!(
        text,
        "image,success,best_iou\npcd0100,true,0.600000\npcd0101,false,0.000000\npcd0102,false,0.250000\n"
    );
    let (_, text) = run(&["--top-k", "2"]);
    assert!(text.contains("pcd0100,true,1.000000\n"), "{text}");
    // The JSON report: 2 of 3 above 0.25 under compat; above 0.30, 0.35 and 0.40 only pcd0100.
    let v = eval_json(&root, &predictions, &[]);
    assert_eq!((&v["images"], &v["correct"]), (&3.into(), &2.into()));
    assert_eq!(
        (&v["without_predictions"], &v["skipped_truth_rectangles"]),
        (&0.into(), &1.into())
    );
    let sweep: Vec<u64> = v["sweep"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["correct"].as_u64().unwrap())
        .collect();
    assert_eq!(sweep, [2, 1, 1, 1]);
    let v = eval_json(&root, &predictions, &["--protocol", "strict"]);
    assert_eq!(v["correct"], 1);
}

/// Jacquard and multi-object fixtures: samples without a prediction fail and are counted. Jacquard view 0
/// of object A is predicted as its first grasp line exactly (512;512;0;80;20). `strict` scores in the file's
/// pixels: IoU 1. `compat` scores where the reference does, at 300/1024 with the truth's corners then
/// truncated: the truth columns 472..552 and rows 502..522 become 138..161 and 147..152 (24 x 6 = 144
/// pixels), the prediction 138.28..161.72 and 147.07..152.93 covers the pixel centres 139..161 and
/// 148..152 (23 x 5 = 115, all inside the truth): IoU 115 / 144 = 0.798611.
#[test]
fn fixture_eval_counts_samples_without_predictions() {
    let root = fixture("jacquard");
    let v = eval_json(&root, &fixture("predictions/jacquard.csv"), &[]);
    assert_eq!(
        (&v["images"], &v["without_predictions"]),
        (&3.into(), &1.into())
    );
    assert_eq!(v["format"], "jacquard");
    for (protocol, first) in [("compat", "0.798611"), ("strict", "1.000000")] {
        let dir = tempfile::tempdir().unwrap();
        let per_image = dir.path().join("p.csv");
        let out = cfra(&[
            "eval",
            "--dataset",
            root.to_str().unwrap(),
            "--predictions",
            fixture("predictions/jacquard.csv").to_str().unwrap(),
            "--protocol",
            protocol,
            "--per-image",
            per_image.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let text = fs::read_to_string(&per_image).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(
            lines[1],
            format!("0_a5e1b2c3d4e5f60718293a4b5c6d7e8f,true,{first}"),
            "{protocol}"
        );
        assert!(
            lines[3].ends_with(",false,0.000000"),
            "{protocol}: no prediction"
        );
    }
    let v = eval_json(
        &fixture("clutter"),
        &fixture("predictions/clutter.csv"),
        &[],
    );
    assert_eq!(
        (&v["images"], &v["without_predictions"]),
        (&2.into(), &1.into())
    );
    assert_eq!(v["correct"], 1);
}

#[test]
fn eval_reports_nan_rectangles_and_writes_per_image() {
    let Some(root) = shared_dataset("cornell-sample") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let per_image = dir.path().join("per_image.csv");
    let out = cfra(&[
        "eval",
        "--dataset",
        root.to_str().unwrap(),
        "--predictions",
        golden("cornell_predictions.csv").to_str().unwrap(),
        "--per-image",
        per_image.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("pcd0165cpos.txt:9"),
        "{}",
        stderr(&out)
    );
    assert!(stdout(&out).contains("80 images"), "{}", stdout(&out));
    let text = fs::read_to_string(&per_image).unwrap();
    assert!(text.starts_with("image,success,best_iou\npcd0100,true,"));
    assert_eq!(text.lines().count(), 81);
}

#[test]
fn samples_without_predictions_fail_and_unknown_ids_are_an_error() {
    let Some(root) = shared_dataset("cornell-sample") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("p.csv");
    fs::write(
        &csv,
        "image,x,y,angle,width,height,quality\npcd0100,320,240,0,40,20,0.9\n",
    )
    .unwrap();
    let v = eval_json(&root, &csv, &[]);
    assert_eq!(v["images"], 80);
    assert_eq!(v["without_predictions"], 79);
    fs::write(
        &csv,
        "image,x,y,angle,width,height,quality\npcd9999,1,1,0,1,1,1\npcd0100,1,1,0,1,1,1\n",
    )
    .unwrap();
    let out = cfra(&[
        "eval",
        "--dataset",
        root.to_str().unwrap(),
        "--predictions",
        csv.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("pcd9999"), "{}", stderr(&out));
}

#[test]
fn bad_prediction_rows_name_file_and_line() {
    let Some(root) = shared_dataset("cornell-sample") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("image,x,y,angle,width,height,quality\npcd0100,1,2,0,4,5,0.5\npcd0101,NaN,2,0,4,5,0.5\n", ":3:"),
        ("image,x,y,angle,width,height,quality\npcd0100,1,2,0,4,,0.5\n", "missing height"),
        ("image,x,y,angle,width,height\npcd0100,1,2,0,4,5\n", "quality"),
        ("image,x,y,angle,width,height,quality\npcd0100,1,2,zero,4,5,0.5\n", ":2:"),
    ];
    for (text, needle) in cases {
        let csv = dir.path().join("bad.csv");
        fs::write(&csv, text).unwrap();
        let out = cfra(&[
            "eval",
            "--dataset",
            root.to_str().unwrap(),
            "--predictions",
            csv.to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let err = stderr(&out);
        assert!(
            err.contains("bad.csv") && err.contains(needle),
            "{needle}: {err}"
        );
        assert!(!err.contains("panicked"));
    }
    let out = cfra(&[
        "eval",
        "--dataset",
        root.to_str().unwrap(),
        "--predictions",
        "/nonexistent/p.csv",
    ]);
    assert!(!out.status.success() && stderr(&out).contains("/nonexistent/p.csv"));
    let out = cfra(&[
        "eval",
        "--dataset",
        dir.path().to_str().unwrap(),
        "--predictions",
        "/x.csv",
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("no dataset found"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn grasps_prints_json_best_first() {
    let maps = golden("maps_c.npz");
    let out = cfra(&[
        "grasps",
        "--maps",
        maps.to_str().unwrap(),
        "--top-k",
        "3",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let list = v.as_array().unwrap();
    assert_eq!(list.len(), 3);
    let expected = read_csv(&golden("decode_c_compat.csv"));
    assert_eq!(list[0]["y"].as_f64().unwrap().to_string(), expected[0][0]);
    assert_eq!(list[0]["x"].as_f64().unwrap().to_string(), expected[0][1]);
    assert!(list[0]["quality"].as_f64() >= list[1]["quality"].as_f64());
    for key in ["x", "y", "angle", "width", "height", "quality"] {
        assert!(list[0].get(key).is_some(), "{key}");
    }
}

#[test]
fn grasps_rejects_bad_npz_with_the_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.npz");
    let (s, d) = ([4usize, 4], [0.5f32; 16]);
    cfra::npz::write_npz(&missing, &[("q", &s, &d), ("cos", &s, &d), ("sin", &s, &d)]).unwrap();
    let mismatched = dir.path().join("mismatched.npz");
    let (s2, d2) = ([2usize, 8], [0.5f32; 16]);
    cfra::npz::write_npz(
        &mismatched,
        &[
            ("q", &s, &d),
            ("cos", &s, &d),
            ("sin", &s2, &d2),
            ("width", &s, &d),
        ],
    )
    .unwrap();
    let garbage = dir.path().join("garbage.npz");
    fs::write(&garbage, b"not a zip").unwrap();
    for (path, needle) in [
        (&missing, "\"width\""),
        (&mismatched, "sin"),
        (&garbage, "zip"),
    ] {
        let out = cfra(&["grasps", "--maps", path.to_str().unwrap()]);
        assert!(!out.status.success());
        let err = stderr(&out);
        assert!(
            err.contains(path.file_name().unwrap().to_str().unwrap()) && err.contains(needle),
            "{err}"
        );
    }
}

/// `--split S --fold F` scores that fold's test images only: truths resubmitted for the test images
/// alone score 100% there (less over every image), predictions of the fold's training
/// images are left out and counted, and `--fold` without `--split` is a usage error naming it.
#[test]
fn eval_predictions_scores_the_folds_test_images() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split_path) = synth_with_split(dir.path(), 20, &[]);
    let split = cfra::dataset::split::Split::read(std::path::Path::new(&split_path)).unwrap();
    let test = &split.fold(0).unwrap().test;
    assert!(!test.is_empty() && test.len() < 20);
    let every = truths_as_predictions(std::path::Path::new(&ds), 0.0, 0.0);
    let only_test: String = every
        .lines()
        .enumerate()
        .filter(|(i, l)| *i == 0 || test.iter().any(|id| l.starts_with(&format!("{id},"))))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let predictions = dir.path().join("test.csv");
    fs::write(&predictions, only_test).unwrap();
    let ds = std::path::Path::new(&ds);
    let scored = eval_json(ds, &predictions, &["--split", &split_path, "--fold", "0"]);
    assert_eq!(scored["images"].as_u64().unwrap() as usize, test.len());
    assert_eq!(scored["accuracy"].as_f64().unwrap(), 1.0);
    assert_eq!(scored["without_predictions"].as_u64().unwrap(), 0);
    let unsplit = eval_json(ds, &predictions, &[]);
    assert_eq!(unsplit["images"].as_u64().unwrap(), 20);
    assert!(unsplit["accuracy"].as_f64().unwrap() < 1.0);

    let all_predictions = dir.path().join("all.csv");
    fs::write(&all_predictions, &every).unwrap();
    let args = [
        "eval",
        "--dataset",
        ds.to_str().unwrap(),
        "--predictions",
        all_predictions.to_str().unwrap(),
        "--split",
        &split_path,
    ];
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let note = format!("predictions of {} image(s) outside", 20 - test.len());
    assert!(stderr(&out).contains(&note), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("accuracy 100.00%"),
        "{}",
        stdout(&out)
    );

    let out = cfra(&[
        "eval",
        "--dataset",
        ds.to_str().unwrap(),
        "--predictions",
        all_predictions.to_str().unwrap(),
        "--fold",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--split"), "{}", stderr(&out));
}

/// A flag that only one mode uses is refused in the others, naming it: the network's flags without
/// `--model` (usage errors), `--jacquard-size` on a dataset that is not Jacquard's or under protocols
/// that score in the file's pixels.
#[test]
fn eval_refuses_flags_its_mode_would_ignore() {
    let dir = tempfile::tempdir().unwrap();
    let root = fixture("cornell");
    let predictions = dir.path().join("p.csv");
    fs::write(&predictions, truths_as_predictions(&root, 0.0, 0.0)).unwrap();
    let base = [
        "eval",
        "--dataset",
        root.to_str().unwrap(),
        "--predictions",
        predictions.to_str().unwrap(),
    ];
    for extra in [
        &["--batch", "4"][..],
        &["--device", "cpu"],
        &["--arch", "cfra"],
        &["--input-size", "224"],
        &["--input", "rgb"],
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let out = cfra(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(err.contains(extra[0]) && err.contains("--model"), "{err}");
    }
    let args: Vec<&str> = base
        .iter()
        .chain(&["--jacquard-size", "300"])
        .copied()
        .collect();
    let out = cfra(&args);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--jacquard-size applies to the resized layouts only"),
        "{}",
        stderr(&out)
    );

    let jacquard = fixture("jacquard");
    let predictions = dir.path().join("j.csv");
    fs::write(&predictions, truths_as_predictions(&jacquard, 0.0, 0.0)).unwrap();
    let mut args = vec![
        "eval",
        "--dataset",
        jacquard.to_str().unwrap(),
        "--predictions",
        predictions.to_str().unwrap(),
        "--jacquard-size",
        "224",
    ];
    assert!(cfra(&args).status.success());
    args.extend(["--protocol", "strict"]);
    let out = cfra(&args);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("does nothing under --protocol strict"),
        "{}",
        stderr(&out)
    );
}
