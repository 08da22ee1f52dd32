//! The newer layouts (OCID-grasp, Grasp-Anything, VMRD, GraspNet-1Billion's rectangles, Jacquard V2) read
//! from the project's hand-made fixtures (`fixtures/`, written by `tests/common/newer_fixtures.rs`) and from
//! `cfra synth`, each checked against what its authors' loader makes of the same file. Expected values
//! are worked out here by hand from the cited code (andvg3/Grasp-Anything `utils/dataset_processing/
//! grasp.py` and `utils/data/*_data.py`, graspnetAPI `grasp.py`), not by calling cfra's own conversions.

mod common;

#[path = "common/newer_fixtures.rs"]
#[allow(dead_code)]
mod newer;

use cfra::dataset::index::{self, IndexSettings, Opened, Place};
use cfra::dataset::{Dataset, Format, FormatChoice, Reading};
use cfra::eval::EvalSettings;
use cfra::protocol::Protocol;
use common::*;

fn open(name: &str) -> Dataset {
    Dataset::open(&fixture(name), FormatChoice::Auto).unwrap()
}

fn close(a: [f64; 2], b: [f64; 2]) -> bool {
    (a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3
}

#[test]
fn ocid_ids_name_the_sequence_and_corners_round_as_cornell() {
    let d = open("ocid");
    assert_eq!(d.format, Format::Ocid);
    let ids: Vec<&str> = d.samples.iter().map(|s| s.id.as_str()).collect();
    // Sorted by path: ARID10 before ARID20.
    assert_eq!(ids, [newer::OCID_B_ID, newer::OCID_A_ID]);
    let a = d.sample(newer::OCID_A_ID).unwrap();
    assert_eq!(a.positives.len(), 2);
    assert_eq!(d.skipped, 1, "the three-line group");
    assert_eq!(d.problems[0].line, Some(9));
    assert!(a
        .rgb
        .as_ref()
        .unwrap()
        .ends_with("seq08/rgb/result_2018-08-21-14-44-31.png"));
    let depth = cfra::dataset::images::read_depth(a.depth.as_ref().unwrap()).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    assert_eq!((depth.at(0, 0), depth.at(240, 5)), (0.7, 0.65));
    // `_gr_text_to_no`: int(round(float)), half to even: 250.5 -> 250, 300.5 -> 300, 262.5 -> 262,
    // 340.5 -> 340.
    let rounded = Protocol::GrConvNet.truth_rects(&d, a);
    assert_eq!(
        rounded[1].corners,
        [
            [250.0, 300.0],
            [250.0, 340.0],
            [262.0, 340.0],
            [262.0, 300.0]
        ]
    );
    assert_eq!(
        Protocol::Exact.truth_rects(&d, a)[1].corners[0],
        [250.5, 300.5]
    );
    assert!(d.notes[0].starts_with("1 of 2 annotation files lie outside"));
}

#[test]
fn grasp_anything_rows_flip_theta_and_score_in_the_resized_frame() {
    let d = open("grasp-anything");
    assert_eq!(d.format, Format::GraspAnything);
    let a = d.sample(&format!("{}_0", newer::GA_SCENE_A)).unwrap();
    assert_eq!(a.positives.len(), 4);
    assert!(a
        .rgb
        .as_ref()
        .unwrap()
        .ends_with(format!("image/{}.jpg", newer::GA_SCENE_A)));
    // The object numbered 12 shares scene A's picture; the loader's `_\d.pt` lookup would miss it.
    let twelve = d.sample(&format!("{}_12", newer::GA_SCENE_A)).unwrap();
    assert_eq!(twelve.rgb, a.rgb);
    assert!(d
        .notes
        .iter()
        .any(|n| n.starts_with("1 samples' object numbers")));
    // The [6]-shaped tensor: a problem, no truth.
    let b = d.sample(&format!("{}_1", newer::GA_SCENE_B)).unwrap();
    assert!(b.positives.is_empty());
    assert!(d.problems.iter().any(|p| p.message.contains("M x 6")));
    // The reference, by hand: Grasp(center=[y, x], angle=-theta/180*pi, length=w, width=h).as_gr gives
    // points (row, col); then scale(300 / 416) and, at test time, rotate(0) and zoom(1), each
    // `.astype(int)` (truncation toward zero).
    let config = EvalSettings::new(Protocol::GrConvNet);
    let scale = config.scoring_scale(d.format);
    assert_eq!(scale, 300.0 / 416.0);
    let truths = cfra::eval::resized_truths(
        d.format,
        Protocol::GrConvNet,
        &a.positives
            .iter()
            .map(|r| r.scaled(scale))
            .collect::<Vec<_>>(),
    );
    for (row, truth) in newer::GA_ROWS.iter().zip(&truths) {
        let [_, x, y, w, h, theta] = row.map(f64::from);
        let angle = -theta / 180.0 * std::f64::consts::PI;
        let (xo, yo) = (angle.cos(), angle.sin());
        let (y1, x1) = (y + w / 2.0 * yo, x - w / 2.0 * xo);
        let (y2, x2) = (y - w / 2.0 * yo, x + w / 2.0 * xo);
        let points = [
            [y1 - h / 2.0 * xo, x1 - h / 2.0 * yo],
            [y2 - h / 2.0 * xo, x2 - h / 2.0 * yo],
            [y2 + h / 2.0 * xo, x2 + h / 2.0 * yo],
            [y1 + h / 2.0 * xo, x1 + h / 2.0 * yo],
        ];
        for (p, c) in points.iter().zip(truth.corners) {
            let (row, col) = ((p[0] * scale) as i64 as f64, (p[1] * scale) as i64 as f64);
            assert_eq!([col, row], c, "{row:?}");
        }
    }
    // In the file's pixels under `exact`.
    assert_eq!(
        EvalSettings::new(Protocol::Exact).scoring_scale(d.format),
        1.0
    );
}

#[test]
fn vmrd_reads_eight_numbers_and_names_the_object_set() {
    let d = open("vmrd");
    assert_eq!(d.format, Format::Vmrd);
    let one = d.sample("00001").unwrap();
    assert_eq!(
        one.positives.len(),
        2,
        "the doubled space and the tab are read"
    );
    assert_eq!(one.positives[0].corners[0], [100.4, 200.6]);
    assert_eq!(one.positives[1].corners[0], [500.0, 300.0]);
    assert_eq!(d.problems[0].line, Some(3));
    assert_eq!(one.object.as_deref(), Some("apple+knife"));
    assert_eq!(d.sample("00002").unwrap().object.as_deref(), Some("apple"));
    // `load_from_vmrd_file`: int(round(float)) of each: 100.4 -> 100, 200.6 -> 201.
    let rounded = Protocol::GrConvNet.truth_rects(&d, one);
    assert_eq!(
        rounded[0].corners,
        [
            [100.0, 201.0],
            [140.0, 201.0],
            [140.0, 221.0],
            [100.0, 221.0]
        ]
    );
}

#[test]
fn graspnet_rows_make_rectangles_around_the_opening_axis() {
    let d = open("graspnet");
    assert_eq!(
        d.format,
        Format::GraspNetRealsense,
        "detection takes realsense"
    );
    let ids: Vec<&str> = d.samples.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids, ["scene_0100/0000", "scene_0160/0003"]);
    let s = d.sample("scene_0100/0000").unwrap();
    assert_eq!(
        (s.positives.len(), d.skipped),
        (2, 1),
        "the degenerate row is skipped"
    );
    // RectGrasp: axis = open - centre = (-52.62, -29.9); the opening is 2 |axis|, the jaw the height.
    let g = s.positives[0].to_grasp();
    let half = (52.62f64).hypot(29.9);
    assert!((g.opening - 2.0 * half).abs() < 1e-3 && (g.jaw - 26.99).abs() < 1e-3);
    // The negative centre: centre (-3.5, 200), axis (20, 0), normal (0, 10).
    let c = s.positives[1].corners;
    assert!(
        close(c[0], [-23.5, 190.0]) && close(c[2], [16.5, 210.0]),
        "{c:?}"
    );
    let kinect = Dataset::open(
        &fixture("graspnet"),
        FormatChoice::Given(Format::GraspNetKinect),
    )
    .unwrap();
    assert_eq!(kinect.samples.len(), 1);
    assert_eq!(kinect.samples[0].positives.len(), 1);
}

#[test]
fn a_minimum_score_leaves_out_graspnet_rows_below_it_and_counts_them() {
    // Scores 0.5, 0.9 and 0.3 (the degenerate row) in scene 100, 0.5 in scene 160.
    let dir = tempfile::tempdir().unwrap();
    let reading = |min_score| Reading {
        format: FormatChoice::Auto,
        min_score,
    };
    let settings = IndexSettings {
        place: Place::Folder(dir.path().to_path_buf()),
        min_files: 0,
    };
    let (all, _) = index::open(&fixture("graspnet"), reading(None), &settings).unwrap();
    let (kept, how) = index::open(&fixture("graspnet"), reading(Some(0.6)), &settings).unwrap();
    assert!(matches!(how, Opened::Built(_)), "its own index: {how:?}");
    assert_eq!(all.rect_counts().0, 3);
    let counts: Vec<usize> = kept.samples.iter().map(|s| s.positives.len()).collect();
    assert_eq!(counts, [1, 0], "a view keeps its sample with no truth left");
    assert_eq!(kept.samples[0].positives[0], all.samples[0].positives[1]);
    assert_eq!(
        kept.skipped, 0,
        "a row below the minimum is left out before it is read"
    );
    assert!(
        kept.notes
            .iter()
            .any(|n| n.starts_with("3 rectangles scored below 0.6")),
        "{:?}",
        kept.notes
    );
    let (again, how) = index::open(&fixture("graspnet"), reading(Some(0.6)), &settings).unwrap();
    assert!(matches!(how, Opened::Read(_)));
    assert_eq!(again.samples, kept.samples);
    let error = Dataset::open(&fixture("cornell"), reading(Some(0.6))).unwrap_err();
    assert!(error.to_string().contains("no scores"), "{error}");
}

#[test]
fn jacquard_v2_is_read_by_the_jacquard_reader_and_its_tree_named() {
    let d = open("jacquard-v2");
    assert_eq!(d.format, Format::Jacquard);
    assert_eq!(d.samples[0].positives.len(), 2);
    assert_eq!(
        d.samples[0].object.as_deref(),
        Some(newer::JACQUARD_V2_OBJECT)
    );
    assert!(d.notes[0].contains("Jacquard V2"), "{:?}", d.notes);
    let g = d.samples[0].positives[0].to_grasp();
    assert!((g.x - 575.0).abs() < 1e-9 && (g.opening - 131.095).abs() < 1e-9);
    let out = cfra(&["dataset", "check", fixture("jacquard-v2").to_str().unwrap()]);
    assert!(
        stdout(&out).contains("note: tree: Jacquard V2"),
        "{}",
        stdout(&out)
    );
}

/// `cfra synth` writes each newer layout as the reader reads it: the ids, counts and files, and (where
/// torch is installed) `torch.load` reads the `.pt` labels and numpy the `.npy` rectangles.
#[test]
fn synthetic_layouts_read_back() {
    let dir = tempfile::tempdir().unwrap();
    for (layout, format, files) in [
        ("ocid", Format::Ocid, 2),
        ("grasp-anything", Format::GraspAnything, 1),
        ("vmrd", Format::Vmrd, 1),
        ("graspnet", Format::GraspNetRealsense, 2),
    ] {
        let out = dir.path().join(layout);
        let run = cfra(&[
            "synth",
            "--layout",
            layout,
            "--images",
            "6",
            "-o",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert!(run.status.success(), "{}", stderr(&run));
        let summary: serde_json::Value = serde_json::from_str(&stdout(&run)).unwrap();
        let d = Dataset::open(&out, FormatChoice::Auto).unwrap();
        assert_eq!(d.format, format);
        assert_eq!(d.samples.len(), 6);
        assert!(d.problems.is_empty(), "{:?}", d.problems);
        assert_eq!(
            d.rect_counts().0 as u64,
            summary["positive"].as_u64().unwrap()
        );
        let report = cfra::dataset::check::check(&d, &cfra::progress::Quiet);
        assert_eq!(
            report.images_read,
            6 * files,
            "{layout}: {:?}",
            report.problems
        );
        assert!(
            report.problems.is_empty(),
            "{layout}: {:?}",
            report.problems
        );
    }
    if !python_has("torch, numpy") {
        return;
    }
    let script = "import sys, glob, torch, numpy\n\
        pt = sorted(glob.glob(sys.argv[1] + '/grasp-anything/grasp_label_positive/*.pt'))\n\
        npy = sorted(glob.glob(sys.argv[1] + '/graspnet/scenes/*/realsense/rect/*.npy'))\n\
        print(sum(torch.load(f, weights_only=True).shape[0] for f in pt), sum(numpy.load(f).shape[0] for f in npy))\n";
    let out = std::process::Command::new("python3")
        .args(["-c", script, dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let counts = |layout: &str| {
        Dataset::open(&dir.path().join(layout), FormatChoice::Auto)
            .unwrap()
            .rect_counts()
            .0
    };
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("{} {}", counts("grasp-anything"), counts("graspnet"))
    );
}

#[test]
fn official_splits_read_the_datasets_lists() {
    use cfra::dataset::official::official_split;
    let (ocid, counts) = official_split(&open("ocid"), None, None).unwrap();
    assert_eq!(ocid.folds.len(), 1);
    assert_eq!(ocid.folds[0].train, [newer::OCID_B_ID]);
    assert_eq!(ocid.folds[0].test, [newer::OCID_A_ID]);
    assert_eq!((counts.unknown, counts.unlisted), (0, 0));
    let (vmrd, _) = official_split(&open("vmrd"), None, None).unwrap();
    assert_eq!(
        (
            vmrd.folds[0].train.as_slice(),
            vmrd.folds[0].test.as_slice()
        ),
        (&["00001".to_string()][..], &["00002".to_string()][..])
    );
    // GraspNet: scene 100 is in the seen test set (fold 0), 160 in the novel one (fold 2).
    let (graspnet, _) = official_split(&open("graspnet"), None, None).unwrap();
    let tests: Vec<&[String]> = graspnet.folds.iter().map(|f| f.test.as_slice()).collect();
    assert_eq!(
        tests,
        [
            &["scene_0100/0000".to_string()][..],
            &[][..],
            &["scene_0160/0003".to_string()][..]
        ]
    );
    assert!(graspnet.folds.iter().all(|f| f.train.is_empty()));
    // Cornell has none; Grasp-Anything needs --lists.
    assert!(official_split(&open("cornell"), None, None).is_err());
    let err = official_split(&open("grasp-anything"), None, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--lists"), "{err}");
}

/// The authors' genuine seen / unseen lists (`../shared/datasets/grasp-anything-splits`), read by the
/// restricted pickle reader, on a dataset whose label files carry the first ids of each list.
#[test]
fn grasp_anything_official_split_reads_the_genuine_lists() {
    let Some(lists) = shared_dataset("grasp-anything-splits") else {
        return;
    };
    let seen = cfra::dataset::official::pickled_ids(&lists.join("seen.obj")).unwrap();
    let unseen = cfra::dataset::official::pickled_ids(&lists.join("unseen.obj")).unwrap();
    assert_eq!((seen.len(), unseen.len()), (15_089, 8_009));
    let dir = tempfile::tempdir().unwrap();
    let labels = dir.path().join("grasp_label_positive");
    std::fs::create_dir_all(&labels).unwrap();
    let pt = std::fs::read(
        fixture("grasp-anything/grasp_label_positive").join(format!("{}_0.pt", newer::GA_SCENE_A)),
    )
    .unwrap();
    let chosen: Vec<&String> = seen.iter().take(3).chain(unseen.iter().take(2)).collect();
    for id in &chosen {
        std::fs::write(labels.join(format!("{id}.pt")), &pt).unwrap();
    }
    std::fs::write(labels.join("0000_9.pt"), &pt).unwrap();
    let d = Dataset::open(dir.path(), FormatChoice::Auto).unwrap();
    let (split, counts) = cfra::dataset::official::official_split(&d, Some(&lists), None).unwrap();
    let mut train = split.folds[0].train.clone();
    let mut test = split.folds[0].test.clone();
    train.sort();
    test.sort();
    let mut want_train: Vec<String> = seen.iter().take(3).cloned().collect();
    let mut want_test: Vec<String> = unseen.iter().take(2).cloned().collect();
    want_train.sort();
    want_test.sort();
    assert_eq!((train, test), (want_train, want_test));
    assert_eq!((counts.unknown, counts.unlisted), (15_089 + 8_009 - 5, 1));
    let out = dir.path().join("split.json");
    let run = cfra(&[
        "split",
        "--dataset",
        dir.path().to_str().unwrap(),
        "--mode",
        "official",
        "--lists",
        lists.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stdout(&run).contains("23093 list entries name no sample"),
        "{}",
        stdout(&run)
    );
}
