//! Grasps in metres (`src/camera/`): the true rectangles of generated scenes whose geometry is known
//! (`cfra synth`'s OCID-grasp and GraspNet layouts, seen by the stated camera of their `camera.json`)
//! land on the jaw points `grasps3d.csv` records; the centre agrees with GR-ConvNet's back-projection
//! (`inference/grasp_generator.py` of skumra/robotic-grasping @ 0617b6d, restated here) up to its fixed
//! 4 cm; camera files in ROS's two YAML forms read as the JSON does, bad ones are refused with file and
//! line; `cfra predict --camera --camera-pose` reports each grasp in both frames.

mod common;

use cfra::camera::metres::{self, MetricGrasp};
use cfra::camera::{Camera, Pose};
use cfra::dataset::{Dataset, FormatChoice};
use common::*;
use std::collections::HashMap;
use std::path::Path;

fn synth(dir: &Path, layout: &str, images: &str) -> std::path::PathBuf {
    let out = dir.join(layout);
    let run = cfra(&[
        "synth",
        "--layout",
        layout,
        "--images",
        images,
        "--seed",
        "3",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    out
}

/// A recorded grasp: the jaws' midpoints, the opening and the jaw size (metres).
type Recorded = ([[f64; 3]; 2], f64, f64);

/// `grasps3d.csv` by (sample, grasp).
fn recorded(root: &Path) -> HashMap<(String, usize), Recorded> {
    let rows = read_csv(&root.join("grasps3d.csv"));
    rows.iter()
        .map(|r| {
            let v: Vec<f64> = r[2..].iter().map(|x| x.parse().unwrap()).collect();
            (
                (r[0].clone(), r[1].parse().unwrap()),
                ([[v[0], v[1], v[2]], [v[3], v[4], v[5]]], v[6], v[7]),
            )
        })
        .collect()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn true_rectangles_taken_to_metres_land_on_the_recorded_jaw_points() {
    let dir = tempfile::tempdir().unwrap();
    for (layout, images) in [("ocid", "12"), ("graspnet", "4")] {
        let root = synth(dir.path(), layout, images);
        let camera = Camera::read(&root.join("camera.json")).unwrap();
        let truth = recorded(&root);
        let dataset = Dataset::open(&root, FormatChoice::Auto).unwrap();
        let (mut checked, mut worst_mm, mut worst_opening) = (0, 0.0f64, 0.0f64);
        for sample in &dataset.samples {
            let depth_path = sample.depth.as_ref().unwrap();
            let depth = metres::read_depth(depth_path, &camera, None).unwrap();
            for (n, rect) in sample.positives.iter().enumerate() {
                let (jaws, opening, jaw) = truth[&(sample.id.clone(), n)];
                let m = metres::to_metres(&rect.to_grasp(), &depth, &camera, 5, None)
                    .unwrap_or_else(|| panic!("{} grasp {n}: no depth", sample.id));
                // The rectangle read back may name its jaws in the other order.
                let straight = distance(m.jaws[0], jaws[0]).max(distance(m.jaws[1], jaws[1]));
                let crossed = distance(m.jaws[0], jaws[1]).max(distance(m.jaws[1], jaws[0]));
                let mm = straight.min(crossed) * 1000.0;
                assert!(mm <= 2.0, "{layout} {} grasp {n}: {mm:.2} mm", sample.id);
                let off = (m.opening - opening).abs() / opening;
                assert!(
                    off <= 0.02,
                    "{layout} {} grasp {n}: opening off by {off}",
                    sample.id
                );
                assert!((m.jaw - jaw).abs() / jaw <= 0.02, "{} {n}: jaw", sample.id);
                worst_mm = worst_mm.max(mm);
                worst_opening = worst_opening.max(off);
                checked += 1;
            }
        }
        assert!(checked >= 20, "{layout}: {checked} grasps");
        eprintln!(
            "{layout}: {checked} grasps, worst jaw point {worst_mm:.3} mm, worst opening {:.3}%",
            worst_opening * 100.0
        );
    }
}

/// GR-ConvNet's back-projection (`grasp_generator.py` @ 0617b6d): the depth at the centre pixel times
/// the depth scale, less 0.04 m; `x = (col - ppx) z / fx`, `y = (row - ppy) z / fy`.
fn grconvnet_centre(depth_m: f64, (col, row): (f64, f64), camera: &Camera) -> [f64; 3] {
    let z = depth_m - 0.04;
    [
        (col - camera.cx) * z / camera.fx,
        (row - camera.cy) * z / camera.fy,
        z,
    ]
}

#[test]
fn the_centre_agrees_with_grconvnets_back_projection_up_to_its_four_centimetres() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth(dir.path(), "ocid", "4");
    let camera = Camera::read(&root.join("camera.json")).unwrap();
    let dataset = Dataset::open(&root, FormatChoice::Auto).unwrap();
    let mut compared = 0;
    for sample in &dataset.samples {
        let depth = metres::read_depth(sample.depth.as_ref().unwrap(), &camera, None).unwrap();
        for rect in &sample.positives {
            // The reference takes a peak's integer pixel.
            let mut g = rect.to_grasp();
            (g.x, g.y) = (g.x.round(), g.y.round());
            let at_pixel = f64::from(depth.at(g.y as usize, g.x as usize));
            let (window_z, _) = metres::depth_at(&depth, &camera, [g.x, g.y], 5).unwrap();
            if (window_z - at_pixel).abs() > 1e-9 {
                continue; // an edge: the window's median and the one pixel differ
            }
            let ours = metres::to_metres(&g, &depth, &camera, 5, None)
                .unwrap()
                .centre;
            let theirs = grconvnet_centre(at_pixel, (g.x, g.y), &camera);
            assert!((ours[2] - theirs[2] - 0.04).abs() < 1e-12);
            let scale = theirs[2] / ours[2];
            for i in 0..2 {
                assert!(
                    (ours[i] * scale - theirs[i]).abs() < 1e-12,
                    "{ours:?} {theirs:?}"
                );
            }
            compared += 1;
        }
    }
    assert!(compared >= 5, "{compared}");
}

#[test]
fn ros_calibration_and_camera_info_files_read_as_the_json_does() {
    let dir = tempfile::tempdir().unwrap();
    let cameras = fixture("cameras");
    let want = Camera::read(&cameras.join("camera.json")).unwrap();
    for name in [
        "calibration.yaml",
        "camera_info_ros1.yaml",
        "camera_info_ros2.yaml",
    ] {
        let mut got = Camera::read(&cameras.join(name)).unwrap();
        got.distortion.clear();
        assert_eq!(got, want, "{name}");
    }
    let ros1 = Camera::read(&cameras.join("camera_info_ros1.yaml")).unwrap();
    assert!(ros1.notes()[0].contains("distortion"));
    let calibration = Camera::read(&cameras.join("calibration.yaml")).unwrap();
    assert!(calibration.notes().is_empty());

    // Bad files: the file, the line and the field.
    let cases = [
        ("no-k.yaml", "height: 480\nwidth: 640\n", "camera_matrix"),
        (
            "short-k.yaml",
            "height: 480\nwidth: 640\nK: [1, 0, 2]\n",
            "9",
        ),
        (
            "text-k.yaml",
            "height: 480\nwidth: 640\nK: [a, 0, 2, 0, 1, 1, 0, 0, 1]\n",
            ":3:",
        ),
        (
            "zero-f.json",
            r#"{"width": 640, "height": 480, "fx": 0, "fy": 1, "cx": 1, "cy": 1}"#,
            "fx",
        ),
        (
            "typo.json",
            "{\"width\": 640, \"height\": 480, \"fx\": 1,\n \"fy\": 1, \"cx\": 1, \"cyy\": 1}",
            ":2:",
        ),
        ("broken.yaml", "height: 480\nK: [1, 2\n", "broken.yaml"),
    ];
    for (name, text, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let error = Camera::read(&path).unwrap_err().to_string();
        assert!(
            error.contains(name) && error.contains(expected),
            "{name}: {error}"
        );
    }
}

#[test]
fn a_pose_file_is_four_rows_of_four_and_bad_ones_name_their_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("camera_pose.txt");
    // GR-ConvNet's layout: space-separated rows (np.loadtxt(..., delimiter=' ')).
    std::fs::write(&good, "0 -1 0 0.5\n-1 0 0 0.1\n0 0 -1 0.9\n0 0 0 1\n").unwrap();
    let pose = Pose::read(&good).unwrap();
    assert_eq!(pose.apply([0.0, 0.0, 0.5]), [0.5, 0.1, 0.4]);
    for (name, text, expected) in [
        ("three.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0 0\n", ":3:"),
        ("last.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", ":4:"),
        (
            "skew.txt",
            "1 0.5 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
            "orthonormal",
        ),
        ("word.txt", "1 0 0 0\n0 one 0 0\n", ":2:"),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let error = Pose::read(&path).unwrap_err().to_string();
        assert!(
            error.contains(name) && error.contains(expected),
            "{name}: {error}"
        );
    }
}

#[test]
fn predict_reports_each_grasp_in_the_camera_and_the_robot_frame() {
    let Some(models) = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = synth(dir.path(), "ocid", "1");
    let dataset = Dataset::open(&root, FormatChoice::Auto).unwrap();
    let sample = &dataset.samples[0];
    let pose = fixture("cameras/camera_pose.txt");
    let args = [
        "predict",
        "--model",
        models.join("epoch_30_iou_0.97").to_str().unwrap(),
        "--arch",
        "grconvnet",
        sample.rgb.as_ref().unwrap().to_str().unwrap(),
        "--depth",
        sample.depth.as_ref().unwrap().to_str().unwrap(),
        "--camera",
        root.join("camera.json").to_str().unwrap(),
        "--camera-pose",
        pose.to_str().unwrap(),
        "--top-k",
        "3",
        "--json",
    ]
    .map(String::from);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let grasps: Vec<serde_json::Value> = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(!grasps.is_empty());
    let camera = Camera::read(&root.join("camera.json")).unwrap();
    let depth = metres::read_depth(sample.depth.as_ref().unwrap(), &camera, None).unwrap();
    let pose = Pose::read(&pose).unwrap();
    for g in &grasps {
        let grasp: cfra::grasp::Grasp = serde_json::from_value(g.clone()).unwrap();
        let want: MetricGrasp = metres::to_metres(&grasp, &depth, &camera, 5, Some(&pose)).unwrap();
        let m = &g["metres"];
        let close = |key: &serde_json::Value, want: [f64; 3]| {
            let got: Vec<f64> = serde_json::from_value(key.clone()).unwrap();
            assert!(
                got.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
                "{got:?} {want:?}"
            );
        };
        close(&m["centre"], want.centre);
        close(&m["robot"]["position"], pose.apply(want.centre));
        // The approach (the gripper's z) is the camera's axis, which the pose turns to -z.
        let rotation: Vec<Vec<f64>> =
            serde_json::from_value(m["robot"]["rotation"].clone()).unwrap();
        assert!((rotation[2][2] + 1.0).abs() < 1e-12, "{rotation:?}");
    }
    // A camera file for another picture size is refused.
    let small = dir.path().join("small.json");
    std::fs::write(
        &small,
        r#"{"width": 320, "height": 240, "fx": 300, "fy": 300, "cx": 160, "cy": 120}"#,
    )
    .unwrap();
    let mut args = args.clone();
    let at = args.iter().position(|a| *a == "--camera").unwrap();
    let small = small.to_str().unwrap().to_string();
    args[at + 1] = &small;
    let out = cfra(&args);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("320 x 240"), "{}", stderr(&out));
}

/// The example of docs/deploy.md, computed: a RealSense-like 640 x 480 camera (fx = fy = 615, centre
/// (320, 240)), a grasp 200 pixels right of the centre at 0.5 m, 60 pixels wide in a 300-pixel crop
/// that the network sees at 300. The figures the page quotes are checked here.
#[test]
fn the_documented_example_sets_cfra_beside_the_reference_formulas() {
    let camera = Camera {
        width: 640,
        height: 480,
        fx: 615.0,
        fy: 615.0,
        cx: 320.0,
        cy: 240.0,
        depth_unit: None,
        depth_along: cfra::camera::DepthAlong::Z,
        distortion: Vec::new(),
    };
    let depth = cfra::dataset::images::Gray::new(640, 480, 0.5);
    let grasp = cfra::grasp::Grasp {
        x: 520.0,
        y: 240.0,
        angle: 0.0,
        opening: 60.0,
        jaw: 30.0,
    };
    let ours = metres::to_metres(&grasp, &depth, &camera, 5, None).unwrap();
    let gr = grconvnet_centre(0.5, (520.0, 240.0), &camera);
    // mvp_grasp's ggcnn_service.py: width_m = width_px / 300 * 2 * depth * tan(fov * crop / H / 2),
    // fov the camera's vertical field of view in degrees.
    let fov = 2.0 * (240.0f64 / 615.0).atan().to_degrees();
    let mvp = 60.0 / 300.0 * 2.0 * 0.5 * (fov * 300.0 / 480.0 / 2.0).to_radians().tan();
    let r4 = |v: f64| (v * 1e4).round() / 1e4;
    assert_eq!((r4(ours.centre[0]), r4(ours.centre[2])), (0.1626, 0.5));
    assert_eq!((r4(gr[0]), r4(gr[2])), (0.1496, 0.46));
    assert_eq!(r4(ours.opening), 0.0488);
    assert_eq!((r4(fov), r4(mvp)), (42.6358, 0.0474));
    assert_eq!(((mvp / ours.opening - 1.0) * 1000.0).round() / 10.0, -2.9);
}
