//! The metric and the decoding against golden files written by `tests/golden/make_golden.py`
//! (numpy 2.4 + scikit-image 0.26, the reference pipelines' post-processing and `GraspRectangle.iou`
//! restated there). Rerun that script to regenerate them; CI needs no Python. The decisions on the
//! project's fixtures come from the same script run with `--fixtures`.

mod common;

use cfra::dataset::{Dataset, FormatChoice};
use cfra::decode::decode;
use cfra::eval::{evaluate, read_predictions, EvalSettings};
use cfra::grasp::Rect;
use cfra::metric::{prepare_all, IouMode, MetricSettings, Raster};
use cfra::npz::load_maps;
use cfra::protocol::Protocol;
use common::*;

fn rect_from_rows_cols(v: &[f64]) -> Rect {
    Rect {
        corners: [[v[1], v[0]], [v[3], v[2]], [v[5], v[4]], [v[7], v[6]]],
    }
}

#[test]
fn raster_iou_equals_scikit_image() {
    let rows = read_csv(&golden("raster_iou.csv"));
    assert_eq!(rows.len(), 400);
    let params = MetricSettings::reference();
    let mut overlapping = 0;
    for (i, row) in rows.iter().enumerate() {
        let v: Vec<f64> = row.iter().map(|s| s.parse().unwrap()).collect();
        let a = rect_from_rows_cols(&v[0..8]);
        let b = rect_from_rows_cols(&v[8..16]);
        assert_eq!(
            Raster::fill(&a.corners).area(),
            v[16] as i64,
            "case {i}: pixel count"
        );
        let truths = prepare_all(&[b], IouMode::Raster);
        let got = cfra::metric::max_iou(&prepare_all(&[a], IouMode::Raster)[0], &truths, &params);
        assert!(
            (got - v[17]).abs() < 1e-12,
            "case {i}: iou {got} vs {}",
            v[17]
        );
        overlapping += usize::from(v[17] > 0.0);
    }
    assert!(
        overlapping > 150,
        "the golden pairs should mostly overlap ({overlapping})"
    );
}

#[test]
fn decoding_equals_scikit_image() {
    for name in ["a", "b", "c"] {
        let maps = load_maps(&golden(&format!("maps_{name}.npz"))).unwrap();
        for (proto, params) in [
            ("compat", cfra::protocol::Protocol::GrConvNet.decode()),
            ("strict", cfra::protocol::Protocol::Strict.decode()),
        ] {
            let expected = read_csv(&golden(&format!("decode_{name}_{proto}.csv")));
            assert!(!expected.is_empty());
            let got = decode(&maps, &params, 10);
            assert_eq!(
                got.len(),
                expected.len(),
                "{name} {proto}: number of grasps"
            );
            for (g, e) in got.iter().zip(&expected) {
                let e: Vec<f64> = e.iter().map(|s| s.parse().unwrap()).collect();
                assert_eq!(
                    (g.grasp.y, g.grasp.x),
                    (e[0], e[1]),
                    "{name} {proto}: peak position"
                );
                assert!((g.grasp.angle - e[2]).abs() < 1e-9, "{name} {proto}: angle");
                assert!(
                    (g.grasp.opening - e[3]).abs() < 1e-9,
                    "{name} {proto}: width"
                );
                assert!((g.grasp.jaw - e[3] / 2.0).abs() < 1e-9);
                assert!((g.quality - e[4]).abs() < 1e-12, "{name} {proto}: quality");
            }
        }
    }
}

#[test]
fn real_cornell_decisions_equal_the_reference() {
    let Some(root) = shared_dataset("cornell-sample") else {
        return;
    };
    let dataset = Dataset::open(&root, FormatChoice::Auto).unwrap();
    let predictions = read_predictions(&golden("cornell_predictions.csv")).unwrap();
    let (report, results) = evaluate(
        &dataset,
        &predictions,
        &EvalSettings::new(Protocol::GrConvNet),
    )
    .unwrap();
    let expected = read_csv(&golden("cornell_expected.csv"));
    assert_eq!(results.len(), expected.len());
    let mut correct = 0;
    for (r, e) in results.iter().zip(&expected) {
        assert_eq!(r.image, e[0]);
        let best: f64 = e[1].parse().unwrap();
        assert!(
            (r.best_iou - best).abs() < 1e-12,
            "{}: {} vs {best}",
            r.image,
            r.best_iou
        );
        correct += usize::from(best > 0.25);
    }
    assert_eq!(report.correct, correct);
}

/// Jacquard under `compat` is scored where the reference scores it: truths loaded at 300 / 1024 and
/// truncated by its test-time `rotate(0)` / `zoom(1)`, predictions (given in the file's 1024 pixels)
/// scaled the same way. `jacquard_compat.csv` holds near-miss predictions over the real samples and the
/// best IoU the restated reference (`make_golden.py`, `load_jacquard`) gives each.
#[test]
fn real_jacquard_compat_decisions_equal_the_reference() {
    use cfra::eval::Prediction;
    use cfra::grasp::Grasp;
    use std::collections::BTreeMap;
    let Some(root) = shared_dataset("jacquard-sample") else {
        return;
    };
    let dataset = Dataset::open(&root, FormatChoice::Auto).unwrap();
    let rows = read_csv(&golden("jacquard_compat.csv"));
    assert_eq!(rows.len(), 750);
    let mut rounds: BTreeMap<usize, Vec<&Vec<String>>> = BTreeMap::new();
    for r in &rows {
        rounds.entry(r[0].parse().unwrap()).or_default().push(r);
    }
    let config = EvalSettings::new(Protocol::GrConvNet);
    let (mut decisions, mut unscaled_differ, mut near_threshold) = (0, 0, 0);
    for round in rounds.values() {
        let predictions: BTreeMap<String, Vec<Prediction>> = round
            .iter()
            .map(|r| {
                let v: Vec<f64> = r[2..8].iter().map(|s| s.parse().unwrap()).collect();
                let grasp = Grasp {
                    x: v[0],
                    y: v[1],
                    angle: v[2],
                    opening: v[3],
                    jaw: v[4],
                };
                let p = Prediction {
                    grasp,
                    quality: v[5],
                };
                (r[1].clone(), vec![p])
            })
            .collect();
        let (_, results) = evaluate(&dataset, &predictions, &config).unwrap();
        let unscaled = EvalSettings {
            jacquard_size: 1024,
            ..config.clone()
        };
        let (_, in_file_pixels) = evaluate(&dataset, &predictions, &unscaled).unwrap();
        for (r, u) in results.iter().zip(&in_file_pixels) {
            let expected = round.iter().find(|row| row[1] == r.image).unwrap();
            let best: f64 = expected[8].parse().unwrap();
            assert!(
                (r.best_iou - best).abs() < 1e-12,
                "{}: {} vs the reference's {best}",
                r.image,
                r.best_iou
            );
            assert_eq!(r.success, best > 0.25, "{}", r.image);
            decisions += 1;
            unscaled_differ += usize::from(u.success != r.success);
            near_threshold += usize::from((best - 0.25).abs() < 0.05);
        }
    }
    assert_eq!(decisions, 750);
    // The golden set must exercise the threshold, or agreement would say little.
    assert!(
        near_threshold >= 20,
        "only {near_threshold} decisions near 0.25"
    );
    eprintln!(
        "jacquard compat: {decisions} decisions equal the reference's; scored at 1024 (truncated there) \
         {unscaled_differ} would differ ({near_threshold} within 0.05 of the threshold)"
    );
}

/// The fixtures' decisions against `tests/golden/fixtures_expected.csv`, which `make_golden.py --fixtures`
/// computes with the reference readers (`int(round(float))` Cornell corners, NaN rectangles skipped;
/// Jacquard loaded at 300 / 1024 and truncated, predictions scaled the same way, as the test above) and
/// scikit-image's `GraspRectangle.iou`.
/// A fresh clone runs this; the genuine-sample test above needs `../shared`.
#[test]
fn fixture_decisions_equal_the_reference() {
    let expected = read_csv(&golden("fixtures_expected.csv"));
    for name in ["cornell", "jacquard", "clutter"] {
        let dataset = Dataset::open(&fixture(name), FormatChoice::Auto).unwrap();
        let predictions = read_predictions(&fixture(&format!("predictions/{name}.csv"))).unwrap();
        let (report, results) = evaluate(
            &dataset,
            &predictions,
            &EvalSettings::new(Protocol::GrConvNet),
        )
        .unwrap();
        let rows: Vec<&Vec<String>> = expected.iter().filter(|e| e[0] == name).collect();
        assert_eq!(results.len(), rows.len(), "{name}");
        let mut correct = 0;
        for (r, e) in results.iter().zip(&rows) {
            assert_eq!(r.image, e[1], "{name}");
            let best: f64 = e[2].parse().unwrap();
            assert!(
                (r.best_iou - best).abs() < 1e-12,
                "{name} {}: {} vs {best}",
                r.image,
                r.best_iou
            );
            assert_eq!(r.success, best > 0.25, "{name} {}", r.image);
            correct += usize::from(best > 0.25);
        }
        assert_eq!(report.correct, correct, "{name}");
        assert!(correct > 0, "{name}: some prediction should match");
    }
}
