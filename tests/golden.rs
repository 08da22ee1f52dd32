//! The metric and the decoding against golden files written by `tests/golden/make_golden.py`
//! (numpy 2.4 + scikit-image 0.26, the reference pipelines' post-processing and `GraspRectangle.iou`
//! restated there). Rerun that script to regenerate them; CI needs no Python.

mod common;

use cfra::dataset::{Dataset, FormatChoice};
use cfra::decode::{decode, load_maps, DecodeParams};
use cfra::eval::{evaluate, read_predictions, EvalConfig};
use cfra::grasp::Rect;
use cfra::metric::{prepare_all, IouMode, MetricParams, Raster};
use cfra::Protocol;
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
    let params = MetricParams::compat();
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
            ("compat", DecodeParams::compat()),
            ("strict", DecodeParams::strict()),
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
    let (report, results) =
        evaluate(&dataset, &predictions, &EvalConfig::new(Protocol::Compat)).unwrap();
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
