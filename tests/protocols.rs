//! The named protocols against facts: hand-worked cases whose decision under each protocol is derived
//! here from the cited source (docs/protocol.md gives repository, file and commit), property tests, and
//! `cfra protocols` / `cfra eval --protocol all` end to end.
//!
//! The sources, as this file uses them:
//! - GR-ConvNet v0.3.0 and later (robotic-grasping `utils/dataset_processing/grasp.py`, 9eec736): IoU 0 when
//!   `abs((a - b + pi/2) % pi - pi/2) > pi/6`, success when `max_iou > 0.25`; `skimage.draw.polygon` fills;
//!   peaks `peak_local_max(min_distance=20, threshold_abs=0.2)`; the angle is taken, then blurred.
//! - v0.2.x (19734c5 .. 08efed7): peaks at `min_distance=10, threshold_abs=0.02`; cfra's `grconvnet-0.2`
//!   takes scikit-image's fill before 0.18 (PR #5029): pnpoly's half-open test, so of an axis-aligned
//!   rectangle with integer corners the left and top edges are in, the right and bottom out.
//! - GG-CNN (dougsm/ggcnn, after PR #15, 69e2823): GR-ConvNet's test.
//! - grasp_det_seg_cnn `calc_jacc_IOU` (2492d5e): shapely areas, `|d| < 30 or ||d| - 180| < 30`, `> .25`.
//! - ivalab's `eval_graspRGD.py~` (51ebccf): shapely areas, folded angle `< 10` degrees, `> 0.25`.
//! - strict (ours): exact areas, at most 30 degrees, cos and sin blurred before the angle.

mod common;

use cfra::decode::{decode_rects, Maps};
use cfra::grasp::{Grasp, Point, Rect};
use cfra::metric::{score_image, Raster};
use cfra::protocol::{Protocol, ALL};
use common::{cfra, fixture, read_csv, stdout};
use proptest::prelude::*;

fn grasp(x: f64, y: f64, angle_deg: f64, opening: f64, jaw: f64) -> Grasp {
    Grasp {
        x,
        y,
        angle: angle_deg.to_radians(),
        opening,
        jaw,
    }
}

/// A truth as the protocol holds it: Cornell-format corners rounded where it rounds them.
fn as_truth(p: Protocol, r: Rect) -> Rect {
    if p.rounds_cornell_corners() {
        r.rounded()
    } else {
        r
    }
}

/// `fixtures/protocols/rects.csv`: one truth and one prediction a case, and the decision of every
/// protocol. Each case, derived from the sources above:
/// - `rotated-5`, `rotated-20`, `rotated-35`: a 60 x 30 rectangle and itself turned about its centre by
///   5, 20 and 35 degrees. Their areas overlap by 0.90, 0.71 and 0.59 of the union (well above 0.25 by
///   any fill), so the angle decides: 5 passes every test; 20 passes 30 degrees but not RGD's 10; 35
///   fails all.
/// - `wrap-4`: truth at 88 degrees, prediction at -88: 4 degrees apart across the +-90 wrap, which
///   GR-ConvNet's `(a - b + pi/2) % pi - pi/2`, the OCID test's `||d| - 180| < 30` and RGD's fold all
///   take; IoU 0.92. Every protocol succeeds.
/// - `one-row-shift`: truth rows 50..51, columns 100..110 (a 10 x 1 rectangle); the prediction one row
///   down (51..52). Exact: they share only an edge, IoU 0: `exact`, `rgd`, `strict` fail. scikit-image
///   0.18+ keeps edge pixels: each fills 2 rows x 11 columns = 22 pixels and they share row 51 (11):
///   IoU 11 / 33 = 0.33 > 0.25: `grconvnet` and `ggcnn` succeed. Before 0.18 (pnpoly, half-open): the
///   truth fills row 50 alone, the prediction row 51 alone, 10 pixels each, nothing shared: `grconvnet-0.2`
///   fails.
/// - `far`: 100 pixels apart: no overlap under any protocol.
#[test]
fn hand_worked_rectangles_decide_as_each_source_says() {
    let path = fixture("protocols/rects.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows = read_csv(&path);
    assert_eq!(rows.len(), 6, "six cases");
    for row in &rows {
        let num = |k: usize| row[k].parse::<f64>().unwrap();
        let truth = grasp(num(1), num(2), num(3), num(4), num(5)).to_rect();
        let predicted = grasp(num(6), num(7), num(8), num(9), num(10)).to_rect();
        for p in ALL {
            let expected = row[column(p.name())] == "1";
            let got = score_image(&row[0], &[predicted], &[as_truth(p, truth)], &p.metric());
            assert_eq!(
                got.success, expected,
                "case {} under {p}: best IoU {}",
                row[0], got.best_iou
            );
        }
    }
}

#[test]
fn fills_of_an_integer_rectangle_follow_each_scikit_image_rule() {
    // Columns 3..8, rows 2..6: 0.18+ keeps edges, (5 + 1) x (4 + 1) pixels; before 0.18 the half-open
    // test keeps the left and top edges only, 5 x 4.
    let corners: [Point; 4] = [[3.0, 2.0], [8.0, 2.0], [8.0, 6.0], [3.0, 6.0]];
    assert_eq!(Raster::fill(&corners).area(), 30);
    let old = Raster::fill_before_018(&corners);
    assert_eq!(old.area(), 20);
    let pixels: Vec<(i64, i64)> = old.pixels().collect();
    assert_eq!(pixels.first(), Some(&(2, 3)));
    assert_eq!(pixels.last(), Some(&(5, 7)));
}

/// Maps `size` x `size` with Q = `q` on a disc of radius 6 around the centre (0 elsewhere), the
/// opening 30 pixels everywhere (0.2 x 150), and cos / sin of twice the angle from `angle2(row, col)`.
fn disc_maps(size: usize, q: f64, angle2: impl Fn(usize, usize) -> f64) -> Maps {
    let c = (size / 2) as f64;
    let n = size * size;
    let (mut qm, mut cos, mut sin) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for r in 0..size {
        for k in 0..size {
            let i = r * size + k;
            if (r as f64 - c).hypot(k as f64 - c) <= 6.0 {
                qm[i] = q;
            }
            cos[i] = angle2(r, k).cos();
            sin[i] = angle2(r, k).sin();
        }
    }
    Maps::new(size, size, qm, cos, sin, vec![0.2; n]).unwrap()
}

/// The decision of `p` on maps against one truth, its rectangles decoded as `p` decodes.
fn decides(p: Protocol, maps: &Maps, truth: Rect) -> bool {
    let params = p.metric();
    let rects = decode_rects(maps, &p.decode(), params.top_k);
    score_image("maps", &rects, &[truth], &params).success
}

#[test]
fn a_weak_peak_counts_under_grconvnet_0_2_only() {
    // Q = 0.1 on the disc: after the sigma-2 blur the peak is at most 0.1, below v0.3.0's
    // threshold_abs 0.2 (no peak: the image fails) and above v0.2.x's 0.02 (a peak at the centre, angle
    // 0, opening 30, jaw 15: the truth itself).
    let maps = disc_maps(100, 0.1, |_, _| 0.0);
    let truth = grasp(50.0, 50.0, 0.0, 30.0, 15.0).to_rect();
    for p in ALL {
        assert_eq!(decides(p, &maps, truth), p == Protocol::GrConvNet02, "{p}");
    }
}

#[test]
fn an_angle_map_across_the_wrap_is_read_by_strict_only() {
    // The angle alternates +89 and -89 degrees in a checkerboard (2 theta = +-178): the same grasp
    // direction, 2 degrees apart across the wrap. Blurring the angle (the reference order) averages +89
    // and -89 to about 0, 89 degrees from the truth at 90: every protocol but strict fails. strict
    // blurs cos 2theta (-0.9994 everywhere) and sin 2theta (+-0.035, averaging to about 0), so
    // atan2 / 2 is about +-90: it succeeds.
    let maps = disc_maps(100, 0.9, |r, k| {
        let sign = if (r + k) % 2 == 0 { 1.0 } else { -1.0 };
        sign * 178f64.to_radians()
    });
    let truth = grasp(50.0, 50.0, 90.0, 30.0, 15.0).to_rect();
    for p in ALL {
        assert_eq!(decides(p, &maps, truth), p == Protocol::Strict, "{p}");
    }
}

/// The area of the intersection of two convex quadrilaterals, computed another way than the library's
/// clipping: the vertices of each inside the other and every crossing of their edges, sorted by angle
/// about their mean, then the shoelace formula.
fn independent_intersection(a: &[Point; 4], b: &[Point; 4]) -> f64 {
    let cross = |o: Point, p: Point, q: Point| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    let inside = |p: Point, poly: &[Point; 4]| {
        let signs: Vec<f64> = (0..4)
            .map(|i| cross(poly[i], poly[(i + 1) % 4], p))
            .collect();
        signs.iter().all(|&s| s >= -1e-9) || signs.iter().all(|&s| s <= 1e-9)
    };
    let mut pts: Vec<Point> = Vec::new();
    pts.extend(a.iter().filter(|&&p| inside(p, b)));
    pts.extend(b.iter().filter(|&&p| inside(p, a)));
    for i in 0..4 {
        let (p, p2) = (a[i], a[(i + 1) % 4]);
        for j in 0..4 {
            let (q, q2) = (b[j], b[(j + 1) % 4]);
            let r = [p2[0] - p[0], p2[1] - p[1]];
            let s = [q2[0] - q[0], q2[1] - q[1]];
            let denom = r[0] * s[1] - r[1] * s[0];
            if denom.abs() < 1e-12 {
                continue;
            }
            let t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / denom;
            let u = ((q[0] - p[0]) * r[1] - (q[1] - p[1]) * r[0]) / denom;
            if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
                pts.push([p[0] + t * r[0], p[1] + t * r[1]]);
            }
        }
    }
    if pts.len() < 3 {
        return 0.0;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    pts.sort_by(|p, q| {
        let ap = (p[1] - my).atan2(p[0] - mx);
        let aq = (q[1] - my).atan2(q[0] - mx);
        ap.total_cmp(&aq)
    });
    let mut twice = 0.0;
    for i in 0..pts.len() {
        let (p, q) = (pts[i], pts[(i + 1) % pts.len()]);
        twice += p[0] * q[1] - q[0] * p[1];
    }
    twice.abs() / 2.0
}

fn any_grasp() -> impl Strategy<Value = Grasp> {
    (
        50.0..150.0f64,
        50.0..150.0f64,
        -89.0..89.0f64,
        5.0..80.0f64,
        5.0..40.0f64,
    )
        .prop_map(|(x, y, a, o, j)| grasp(x, y, a, o, j))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn exact_and_rgd_agree_with_an_independent_polygon_area(t in any_grasp(), p in any_grasp()) {
        let (tr, pr) = (t.to_rect(), p.to_rect());
        let inter = independent_intersection(&tr.corners, &pr.corners);
        let union = t.opening * t.jaw + p.opening * p.jaw - inter;
        let iou = inter / union;
        for protocol in [Protocol::Exact, Protocol::Rgd] {
            let params = protocol.metric();
            let got = score_image("p", &[pr], &[tr], &params);
            let angle = cfra::grasp::angle_difference(t.angle, p.angle);
            if got.best_iou > 0.0 {
                prop_assert!((got.best_iou - iou).abs() < 1e-7, "{protocol}: {} vs {iou}", got.best_iou);
            }
            // Away from the thresholds' last bits, the decision is the sources' test.
            if (iou - 0.25).abs() > 1e-7 && (angle - params.angle_threshold).abs() > 1e-9 {
                prop_assert_eq!(got.success, iou > 0.25 && angle < params.angle_threshold);
            }
        }
    }

    #[test]
    fn no_protocol_depends_on_the_order_of_predictions(
        truths in proptest::collection::vec(any_grasp(), 1..4),
        predicted in proptest::collection::vec(any_grasp(), 1..6),
        turn in 0usize..6,
    ) {
        let truths: Vec<Rect> = truths.iter().map(Grasp::to_rect).collect();
        let rects: Vec<Rect> = predicted.iter().map(Grasp::to_rect).collect();
        let mut turned = rects.clone();
        turned.rotate_left(turn % rects.len());
        turned.reverse();
        for p in ALL {
            let mut params = p.metric();
            params.top_k = rects.len();
            let truths: Vec<Rect> = truths.iter().map(|&r| as_truth(p, r)).collect();
            let a = score_image("p", &rects, &truths, &params);
            let b = score_image("p", &turned, &truths, &params);
            prop_assert_eq!(a.success, b.success, "{}", p);
            prop_assert_eq!(a.best_iou, b.best_iou, "{}", p);
        }
    }
}

#[test]
fn protocols_lists_every_protocol_with_its_choices() {
    let out = cfra(&["protocols", "--json"]);
    assert!(out.status.success());
    let list: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let names: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "grconvnet",
            "grconvnet-0.2",
            "ggcnn",
            "exact",
            "rgd",
            "strict"
        ]
    );
    let rgd = &list[4];
    assert_eq!(
        rgd["angle_threshold_deg"].as_f64().map(f64::round),
        Some(10.0)
    );
    assert_eq!(rgd["iou"].as_str(), Some("exact"));
    assert_eq!(list[1]["peak_min_distance"].as_u64(), Some(10));
    assert_eq!(list[0]["aliases"][0].as_str(), Some("compat"));
    assert!(list.as_array().unwrap()[..5]
        .iter()
        .all(|c| !c["sources"].as_array().unwrap().is_empty()));
    let text = cfra(&["protocols"]);
    assert!(stdout(&text).contains("grconvnet-0.2: GR-ConvNet v0.1.0 .. v0.2.2"));
}

#[test]
fn eval_all_scores_as_each_protocol_alone_and_counts_the_changes() {
    let dataset = fixture("cornell");
    let predictions = fixture("predictions/cornell.csv");
    let (d, pr) = (dataset.to_str().unwrap(), predictions.to_str().unwrap());
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--dataset", d, "--predictions", pr];
        args.extend_from_slice(extra);
        cfra(&args)
    };
    let out = eval(&["--protocol", "all", "--json"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let all: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let reports = all["reports"].as_array().unwrap();
    assert_eq!(reports.len(), 6);
    assert_eq!(all["changes"].as_array().unwrap().len(), 15);
    let mut decisions = Vec::new();
    for (report, p) in reports.iter().zip(ALL) {
        assert_eq!(report["protocol"].as_str(), Some(p.name()));
        let dir = tempfile::tempdir().unwrap();
        let per_image = dir.path().join("per-image.csv");
        let alone = eval(&[
            "--protocol",
            p.name(),
            "--json",
            "--per-image",
            per_image.to_str().unwrap(),
        ]);
        let alone: serde_json::Value = serde_json::from_str(&stdout(&alone)).unwrap();
        assert_eq!(alone["correct"], report["correct"], "{p}");
        assert_eq!(alone["sweep"], report["sweep"], "{p}");
        let rows = read_csv(&per_image);
        decisions.push(rows.iter().map(|r| r[1] == "true").collect::<Vec<bool>>());
    }
    let mut k = 0;
    for i in 0..6 {
        for j in i + 1..6 {
            let changed = decisions[i]
                .iter()
                .zip(&decisions[j])
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(all["changes"][k]["changed"].as_u64(), Some(changed as u64));
            k += 1;
        }
    }
    let text = eval(&["--protocol", "all"]);
    assert!(stdout(&text).contains("images decided differently"));
    let cached = cfra(&[
        "eval",
        "--dataset",
        d,
        "--model",
        "x",
        "--cache",
        "y",
        "--protocol",
        "all",
    ]);
    assert!(!cached.status.success());
    assert!(common::stderr(&cached).contains("--cache holds one protocol's views"));
}
