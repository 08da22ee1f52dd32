//! Golden images of `cfra visualize`'s pictures on small synthetic cases (`REGENERATE=1 cargo test
//! --test visualize` rewrites them after an intended change; look at them before committing), and the
//! command on a generated dataset.

mod common;

use cfra::train::EpochLog;
use cfra::visualize::{self, synthetic_view};
use common::*;
use image::RgbImage;

fn check(name: &str, img: &RgbImage) {
    let path = golden(&format!("visualize/{name}.png"));
    if std::env::var_os("REGENERATE").is_some() {
        visualize::save_png(&path, img).unwrap();
        return;
    }
    let want = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (REGENERATE=1 writes it)", path.display()))
        .to_rgb8();
    assert_eq!(want.dimensions(), img.dimensions(), "{name}: size");
    let differing = want
        .pixels()
        .zip(img.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(
        differing,
        0,
        "{name}: {differing} pixels differ from {}",
        path.display()
    );
}

#[test]
fn pictures_match_their_golden_images() {
    let a = synthetic_view("img-a", 96, 2);
    let b = synthetic_view("img-b", 96, 3);
    check("panel", &visualize::panel(&a));
    check("grid", &visualize::grid(&[a.clone(), b.clone()]));
    let mut no_maps = b.clone();
    no_maps.maps = None;
    check("grid-rectangles", &visualize::grid(&[no_maps]));
    // A second network's output on the same two pictures: other predictions and maps.
    let other = |v: &visualize::ImageView, seed: u64| visualize::ImageView {
        rgb: v.rgb.clone(),
        truths: v.truths.clone(),
        ..synthetic_view(&v.id, 96, seed)
    };
    let (a2, b2) = (other(&a, 4), other(&b, 5));
    check(
        "compare",
        &visualize::comparison(&[
            ("model-a".into(), vec![a.clone(), b.clone()]),
            ("model-b".into(), vec![a2, b2]),
        ]),
    );
    let log: Vec<EpochLog> = (1..=12)
        .map(|e| {
            let f = 1.0 / e as f64;
            EpochLog {
                epoch: e,
                loss: 0.5 * f,
                loss_q: 0.1 * f,
                loss_cos: 0.2 * f,
                loss_sin: 0.15 * f,
                loss_width: 0.05 * f * f,
                val_accuracy: 1.0 - f,
                val_set: "val".into(),
                test_accuracy: None,
                val_fold_accuracy: None,
                seconds: 1.0,
            }
        })
        .collect();
    check("curves", &visualize::curves(&log));
}

#[test]
fn the_same_inputs_give_the_same_pixels() {
    let v = synthetic_view("x", 80, 5);
    assert_eq!(
        visualize::grid(std::slice::from_ref(&v)),
        visualize::grid(&[v])
    );
}

#[test]
fn visualize_draws_predictions_and_runs_and_reports_bad_sources() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let out = cfra(&[
        "synth",
        "--layout",
        "cornell",
        "--images",
        "3",
        "--no-point-clouds",
        "--seed",
        "4",
        "-o",
        ds.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = dir.path().join("p.csv");
    std::fs::write(
        &csv,
        "image,x,y,angle,width,height,quality\npcd0100,320,240,0.3,40,20,0.9\n",
    )
    .unwrap();
    let pics = dir.path().join("pics");
    let out = cfra(&[
        "visualize",
        "--dataset",
        ds.to_str().unwrap(),
        "--predictions",
        csv.to_str().unwrap(),
        "-o",
        pics.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    for name in ["pcd0100.png", "pcd0101.png", "pcd0102.png", "grid.png"] {
        let img = image::open(pics.join(name)).unwrap();
        assert!(img.width() >= visualize::CELL, "{name}");
    }
    // A maps file for an image the dataset lacks is an error that names it.
    let out = cfra(&[
        "visualize",
        "--dataset",
        ds.to_str().unwrap(),
        "--maps",
        "nope.npz",
        "-o",
        pics.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("nope"), "{}", stderr(&out));
    // Flags the chosen mode would ignore are usage errors naming them, and nothing is drawn.
    let refused = dir.path().join("refused");
    let base = [
        "visualize",
        "--dataset",
        ds.to_str().unwrap(),
        "--predictions",
        csv.to_str().unwrap(),
        "-o",
        refused.to_str().unwrap(),
    ];
    for (extra, flag) in [
        (&["--device", "cpu"][..], "--device"),
        (&["--arch", "cfra"], "--arch"),
        (&["--images", "pcd0100", "--count", "2"], "--count"),
        (&["--fold", "1"], "--split"),
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let out = cfra(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(flag), "{extra:?}: {}", stderr(&out));
        assert!(!refused.exists(), "{extra:?} drew something");
    }
}
