//! Replays the inputs kept from fuzzing through the fuzz targets' own bodies (`fuzz/harness.rs`), on the
//! stable toolchain: every input a fuzzer found a fault with (`fuzz/regressions/<target>/`, each fixed),
//! and the fixtures the fuzzers start from. A body asserts what must hold for any input (no panic, sizes
//! within the limits, IoUs in [0, 1]), so a fault that comes back fails here, naming the file. An input
//! that makes the tool ask for one block of more than [`MAX_BLOCK`] bytes fails too, as libFuzzer's
//! malloc limit fails it (this file's allocator records the largest request), although the system
//! would grant it lazily.

#[path = "../fuzz/harness.rs"]
mod harness;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The largest single allocation an input may ask for: far above what any kept input needs, far below
/// the gigabytes a lying header asks for.
const MAX_BLOCK: usize = 1 << 30;

/// The system allocator, recording the largest block asked for since the last reset.
struct Recording;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Recording {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static ALLOCATOR: Recording = Recording;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `body` on each file, collecting the names of those that panic.
fn replay(
    target: &str,
    body: fn(&harness::Context, &[u8]),
    files: &[PathBuf],
    failures: &mut Vec<String>,
) {
    let scratch = tempfile::tempdir().unwrap();
    let cx = harness::Context::new(scratch.path().to_path_buf(), root().join("fixtures"));
    for file in files {
        let bytes = std::fs::read(file).unwrap();
        LARGEST.store(0, Ordering::Relaxed);
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| body(&cx, &bytes)));
        let largest = LARGEST.load(Ordering::Relaxed);
        if run.is_err() {
            failures.push(format!("{target}: {}", file.display()));
        } else if largest > MAX_BLOCK {
            failures.push(format!(
                "{target}: {}: asked for a block of {largest} bytes",
                file.display()
            ));
        }
    }
}

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn every_kept_fuzz_finding_stays_fixed() {
    let regressions = root().join("fuzz/regressions");
    let mut failures = Vec::new();
    let mut replayed = 0;
    for (name, body) in harness::TARGETS {
        let files = files_in(&regressions.join(name));
        replayed += files.len();
        replay(name, *body, &files, &mut failures);
    }
    // A folder under fuzz/regressions that names no target would be replayed by nothing.
    for dir in std::fs::read_dir(&regressions)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir())
    {
        let name = dir.file_name().to_string_lossy().into_owned();
        assert!(
            harness::TARGETS.iter().any(|(n, _)| *n == name),
            "fuzz/regressions/{name} is no fuzz target"
        );
    }
    assert!(
        replayed > 0,
        "no kept input was found under {}",
        regressions.display()
    );
    assert!(
        failures.is_empty(),
        "kept fuzz inputs fail again:\n{}",
        failures.join("\n")
    );
}

/// The fixtures, each as the input of the target that reads its format: the bodies accept what the
/// project's own files hold, so a body that broke on valid input would show here first.
#[test]
fn fixtures_run_clean_through_the_fuzz_bodies() {
    let fx = root().join("fixtures");
    let with = |ext: &str| -> Vec<PathBuf> {
        walkdir::WalkDir::new(&fx)
            .sort_by_file_name()
            .into_iter()
            .flatten()
            .map(|e| e.into_path())
            .filter(|p| p.to_string_lossy().ends_with(ext))
            .collect()
    };
    let mut failures = Vec::new();
    let of = |name: &str| harness::TARGETS.iter().find(|(n, _)| *n == name).unwrap().1;
    replay(
        "jacquard",
        of("jacquard"),
        &with("_grasps.txt"),
        &mut failures,
    );
    replay(
        "predictions",
        of("predictions"),
        &with(".csv"),
        &mut failures,
    );
    replay(
        "grasp_anything",
        of("grasp_anything"),
        &with(".pt"),
        &mut failures,
    );
    replay("graspnet", of("graspnet"), &with(".npy"), &mut failures);
    let ocid: Vec<PathBuf> = with(".txt")
        .into_iter()
        .filter(|p| p.to_string_lossy().contains("/Annotations/"))
        .collect();
    replay("ocid", of("ocid"), &ocid, &mut failures);
    replay(
        "images",
        of("images"),
        &[with(".png"), with(".tiff")].concat(),
        &mut failures,
    );
    replay(
        "config",
        of("config"),
        &files_in(&root().join("configs")),
        &mut failures,
    );
    assert!(
        failures.is_empty(),
        "fixtures fail a fuzz body:\n{}",
        failures.join("\n")
    );
}
