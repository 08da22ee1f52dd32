//! Every reader and the geometry on arbitrary input, as property tests the stable `cargo test` runs: no
//! panic, and bounded work (each case must finish; the raster is bounded by its canvas). This is not the
//! coverage-guided fuzzing docs/reliability.md asks for (that needs `cargo fuzz`), but it runs the same
//! entry points on random bytes and random floats, NaN, infinities and huge values included, on every
//! `cargo test`.

use cfra::grasp::{Grasp, Rect};
use cfra::metric::{iou, IouMode, Raster};
use proptest::prelude::*;
use std::path::Path;

/// Bytes that look like the format now and then: random text lines of numbers and words.
fn texty() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..400),
        proptest::collection::vec(
            prop_oneof![
                Just("1e12".to_string()),
                Just("-1e300".to_string()),
                Just("NaN".to_string()),
                Just("inf".to_string()),
                Just(";".to_string()),
                Just(" ".to_string()),
                Just("\n".to_string()),
                Just("\r\n".to_string()),
                Just(",".to_string()),
                (-1e6..1e6f64).prop_map(|v| v.to_string()),
                (0u32..5000).prop_map(|v| v.to_string()),
            ],
            0..120
        )
        .prop_map(|parts| parts.concat().into_bytes()),
    ]
}

/// Floats of every kind: ordinary, huge, tiny, NaN and infinite.
fn any_float() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e4..1e4f64,
        any::<f64>(),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e12),
        Just(-1e300),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn annotation_readers_never_panic(bytes in texty()) {
        let path = Path::new("x/pcd0100cpos.txt");
        let cornell = cfra::dataset::rects::parse_cornell(path, &bytes);
        for r in &cornell.rects {
            prop_assert!(r.corners.iter().flatten().all(|v| v.abs() <= cfra::limits::MAX_COORDINATE));
        }
        let jacquard = cfra::dataset::rects::parse_jacquard(path, &bytes);
        prop_assert!(jacquard.rects.len() <= bytes.len());
    }

    #[test]
    fn point_cloud_reader_never_panics(body in texty(), header in 0usize..3) {
        let head: &[u8] = match header {
            0 => b"",
            1 => b"# .PCD v.7\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nPOINTS 5\nDATA ascii\n",
            _ => b"FIELDS x y z index\nDATA ascii\n",
        };
        let bytes = [head, &body].concat();
        let _ = cfra::dataset::pcd::cloud_depth_from_bytes(Path::new("p.txt"), &bytes, 64, 48);
    }

    #[test]
    fn npy_reader_never_panics(body in proptest::collection::vec(any::<u8>(), 0..300),
                               shape in "\\([0-9, ]{0,40}\\)", descr in "[<>=|][fiu][1248]") {
        let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&body);
        if let Ok(a) = cfra::npz::parse_npy(&bytes) {
            prop_assert!(a.data.len() <= cfra::limits::MAX_ARRAY_ELEMENTS);
        }
        let _ = cfra::npz::parse_npy(&body);
    }

    #[test]
    fn file_readers_never_panic(bytes in texty()) {
        let dir = tempfile::tempdir().unwrap();
        let with_header = [b"image,x,y,angle,width,height,quality\n".as_slice(), &bytes].concat();
        for (name, content) in [("p.csv", &with_header), ("q.csv", &bytes)] {
            let path = dir.path().join(name);
            std::fs::write(&path, content).unwrap();
            let _ = cfra::eval::read_predictions(&path);
            let _ = cfra::train::read_log(&path);
            let _ = cfra::dataset::split::read_object_map(&path);
            let _ = cfra::dataset::split::Split::read(&path);
            let _ = cfra::loader::checkpoint::read_sidecar(&path);
            let _ = cfra::npz::read_npz(&path);
            let _ = cfra::dataset::images::read_rgb(&path);
            let _ = cfra::dataset::images::read_depth_tiff(&path);
        }
        let text = String::from_utf8_lossy(&bytes);
        let _ = cfra::reproduce::ReproSettings::parse(&text, Path::new("c.toml"));
    }

    #[test]
    fn geometry_and_iou_never_panic_and_stay_in_range(
        a in proptest::array::uniform5(any_float()),
        b in proptest::array::uniform5(any_float()),
    ) {
        let grasp = |v: [f64; 5]| Grasp { x: v[0], y: v[1], angle: v[2], opening: v[3], jaw: v[4] };
        let (ra, rb): (Rect, Rect) = (grasp(a).to_rect(), grasp(b).to_rect());
        for mode in [IouMode::Raster, IouMode::Exact] {
            let v = iou(&ra, &rb, mode);
            prop_assert!((0.0..=1.0).contains(&v), "{mode:?}: {v}");
        }
        let canvas = cfra::limits::RASTER_CANVAS;
        prop_assert!(Raster::fill(&ra.corners).area() <= canvas * canvas);
        let _ = ra.to_grasp();
        let _ = cfra::grasp::wrap_angle(a[2]);
        let _ = cfra::grasp::angle_difference(a[2], b[2]);
    }
}
