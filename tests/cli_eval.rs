//! The `cfra eval --predictions` and `cfra grasps` commands, driven as a user would, on the real samples in
//! `../shared/datasets` (skipped when absent), the golden maps, and broken inputs built in a temp dir.

mod common;

use common::*;
use std::fs;

/// Truth rectangles turned into predictions: `image,x,y,angle,width,height,quality`, one per sample.
fn truths_as_predictions(root: &std::path::Path, shift_x: f64, turn_deg: f64) -> String {
    let dataset = cfra::dataset::Dataset::open(root, Default::default()).unwrap();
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

#[test]
fn truths_resubmitted_succeed_and_perturbed_ones_fail_on_every_real_dataset() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["cornell-sample", "jacquard-sample", "clutter-sample"] {
        let Some(root) = shared_dataset(name) else {
            return;
        };
        let dataset = cfra::dataset::Dataset::open(&root, Default::default()).unwrap();
        let with_truth = dataset
            .samples
            .iter()
            .filter(|s| !s.positives.is_empty())
            .count();
        for protocol in ["compat", "strict"] {
            let exact = dir.path().join("exact.csv");
            fs::write(&exact, truths_as_predictions(&root, 0.0, 0.0)).unwrap();
            let v = eval_json(&root, &exact, &["--protocol", protocol]);
            assert_eq!(v["images"], dataset.samples.len(), "{name}");
            assert_eq!(
                v["correct"], with_truth,
                "{name} {protocol}: every truth resubmitted matches"
            );
            assert_eq!(v["protocol"], protocol);
            // Turned by 35 degrees: beyond the 30 degree threshold, nothing may match the same rectangle.
            // Other truths of the same image may still match, so compare with a turn of 0 per image.
            let turned = dir.path().join("turned.csv");
            fs::write(&turned, truths_as_predictions(&root, 0.0, 35.0)).unwrap();
            let t = eval_json(&root, &turned, &["--protocol", protocol]);
            assert!(
                t["correct"].as_u64().unwrap() < v["correct"].as_u64().unwrap(),
                "{name}: turned"
            );
            // Moved sideways by a few hundred pixels: off the object.
            let moved = dir.path().join("moved.csv");
            fs::write(&moved, truths_as_predictions(&root, 400.0, 0.0)).unwrap();
            let m = eval_json(&root, &moved, &["--protocol", protocol]);
            assert!(
                m["correct"].as_u64().unwrap() * 4 < with_truth as u64,
                "{name}: moved {m}"
            );
            let sweep = v["sweep"].as_array().unwrap();
            assert_eq!(sweep.len(), 4);
        }
    }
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
