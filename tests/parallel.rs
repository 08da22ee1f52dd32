//! Each rayon-parallel path of the dataset and evaluation layers gives what the serial one gives: the same
//! work run in a one-thread pool (serial: rayon runs every item in order on the one worker) and in a
//! four-thread pool must agree to the byte. Inputs are the project's fixtures and a small synthetic set.
//!
//! Covered: `Dataset::open` (samples read in parallel), `check::check`, `eval::evaluate`,
//! `synth::generate` (images rendered in parallel) and `pcd::write_depth_images`. Not here: the training
//! loop's parallel example loading and the CPU kernels (`tests/kernels.rs` compares those with references).

mod common;

use cfra::dataset::synth::{generate, Layout, SynthSettings};
use cfra::dataset::{check, pcd, Dataset, FormatChoice};
use cfra::eval::{evaluate, read_predictions, EvalSettings};
use cfra::progress::Quiet;
use cfra::protocol::Protocol;
use common::*;
use std::collections::BTreeMap;
use std::path::Path;

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// Runs `f` serially and on four threads and returns both results.
fn serial_and_parallel<T: Send>(f: impl Fn() -> T + Send + Sync) -> (T, T) {
    (in_pool(1, &f), in_pool(4, &f))
}

fn tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    walkdir::WalkDir::new(root)
        .into_iter()
        .map(Result::unwrap)
        .filter(|e| e.file_type().is_file())
        .map(|e| {
            let rel = e.path().strip_prefix(root).unwrap();
            (
                rel.to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

#[test]
fn dataset_check_and_eval_equal_their_serial_runs() {
    for name in ["cornell", "jacquard", "clutter"] {
        let root = fixture(name);
        let (a, b) = serial_and_parallel(|| Dataset::open(&root, FormatChoice::Auto).unwrap());
        assert_eq!(a.samples, b.samples, "{name}: samples");
        assert_eq!((a.skipped, &a.problems), (b.skipped, &b.problems), "{name}");
        assert!(!a.samples.is_empty());
        let (ca, cb) =
            serial_and_parallel(|| serde_json::to_string(&check::check(&a, &Quiet)).unwrap());
        assert_eq!(ca, cb, "{name}: check");
        let predictions = read_predictions(&fixture(&format!("predictions/{name}.csv"))).unwrap();
        for protocol in [Protocol::GrConvNet, Protocol::Strict] {
            let (ea, eb) = serial_and_parallel(|| {
                let (report, results) =
                    evaluate(&a, &predictions, &EvalSettings::new(protocol)).unwrap();
                (serde_json::to_string(&report).unwrap(), results)
            });
            assert_eq!(ea, eb, "{name} {protocol}: eval");
            assert_eq!(ea.1.len(), a.samples.len());
        }
    }
}

#[test]
fn synthetic_generation_and_depth_images_equal_their_serial_runs() {
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    for (dir, threads) in dirs.iter().zip([1, 4]) {
        let cfg = SynthSettings {
            layout: Layout::Cornell,
            images: 3,
            seed: 11,
            point_clouds: true,
            annotations_only: false,
        };
        in_pool(threads, || generate(dir.path(), &cfg, &Quiet).unwrap());
        // Depth images again from the point clouds, in the pool (they replace the generator's own).
        let dataset = Dataset::open(dir.path(), FormatChoice::Auto).unwrap();
        let summary = in_pool(threads, || pcd::write_depth_images(&dataset, true, &Quiet));
        assert_eq!((summary.written, summary.problems.len()), (3, 0));
    }
    let (a, b) = (tree(dirs[0].path()), tree(dirs[1].path()));
    assert_eq!(
        a.len(),
        3 * 5 + 1,
        "cpos, cneg, r.png, d.tiff, cloud an image, and objects.csv"
    );
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (rel, bytes) in &a {
        assert!(*bytes == b[rel], "{rel} differs between 1 and 4 threads");
    }
}
