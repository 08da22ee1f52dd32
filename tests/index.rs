//! The dataset index (`src/dataset/index.rs`): read back equal to a full reading, rebuilt when the
//! folder's listing or a file's modification time changes or the file is damaged, built once by
//! processes that start together, and never written into the dataset's folder.

mod common;

use cfra::dataset::index::{self, IndexSettings, Opened, Place};
use cfra::dataset::{Dataset, FormatChoice};
use common::*;
use std::path::Path;

fn at(file: &Path) -> IndexSettings {
    IndexSettings {
        place: Place::File(file.to_path_buf()),
        min_files: 0,
    }
}

fn same(a: &Dataset, b: &Dataset) {
    assert_eq!(a.format, b.format);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.problems, b.problems);
    assert_eq!((a.skipped, &a.notes), (b.skipped, &b.notes));
}

/// A copy of a fixture in a temporary folder (to edit it), with the folder's listing.
fn copy_fixture(name: &str, to: &Path) {
    for entry in walkdir::WalkDir::new(fixture(name)) {
        let entry = entry.unwrap();
        let rel = entry.path().strip_prefix(fixture(name)).unwrap();
        if entry.file_type().is_dir() {
            std::fs::create_dir_all(to.join(rel)).unwrap();
        } else {
            std::fs::copy(entry.path(), to.join(rel)).unwrap();
        }
    }
}

#[test]
fn an_index_reads_back_what_the_files_say_and_follows_their_changes() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "cornell",
        "jacquard",
        "ocid",
        "grasp-anything",
        "vmrd",
        "graspnet",
    ] {
        let file = dir.path().join(format!("{name}.cfra-index"));
        let scanned = Dataset::scan(&fixture(name), FormatChoice::Auto).unwrap();
        let (built, how) = index::open(&fixture(name), FormatChoice::Auto, &at(&file)).unwrap();
        assert_eq!(how, Opened::Built(file.clone()), "{name}");
        let (read, how) = index::open(&fixture(name), FormatChoice::Auto, &at(&file)).unwrap();
        assert_eq!(how, Opened::Read(file.clone()), "{name}");
        same(&scanned, &built);
        same(&scanned, &read);
        assert!(read.sample(&scanned.samples[0].id).is_some());
    }
    // Edits: a changed annotation, an added file, a damaged index: each rebuilds.
    let data = dir.path().join("vmrd");
    copy_fixture("vmrd", &data);
    let file = dir.path().join("edited.cfra-index");
    let open = || index::open(&data, FormatChoice::Auto, &at(&file)).unwrap();
    assert!(matches!(open().1, Opened::Built(_)));
    std::thread::sleep(std::time::Duration::from_millis(20));
    std::fs::write(
        data.join("Grasps/00002.txt"),
        "1 1 5 1 5 3 1 3 1 1\n9 9 15 9 15 13 9 13 1 1\n",
    )
    .unwrap();
    let (d, how) = open();
    assert!(matches!(how, Opened::Built(_)), "an edited file rebuilds");
    assert_eq!(d.sample("00002").unwrap().positives.len(), 2);
    assert!(matches!(open().1, Opened::Read(_)));
    std::fs::write(data.join("Grasps/00003.txt"), "1 1 5 1 5 3 1 3 1 1\n").unwrap();
    let (d, how) = open();
    assert!(matches!(how, Opened::Built(_)), "an added file rebuilds");
    assert_eq!(d.samples.len(), 3);
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    bytes.truncate(n - 5);
    std::fs::write(&file, &bytes).unwrap();
    let (again, how) = open();
    assert!(
        matches!(how, Opened::Built(_)),
        "a damaged index is rebuilt"
    );
    same(&d, &again);
}

#[test]
fn processes_that_start_together_build_the_index_once() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let synth = cfra(&[
        "synth",
        "--layout",
        "grasp-anything",
        "--images",
        "300",
        "--annotations-only",
        "-o",
        data.to_str().unwrap(),
    ]);
    assert!(synth.status.success(), "{}", stderr(&synth));
    let file = dir.path().join("ga.cfra-index");
    let outs = cfra_at_once(
        4,
        &[
            "dataset",
            "index",
            data.to_str().unwrap(),
            "-o",
            file.to_str().unwrap(),
            "--json",
        ],
    );
    let states: Vec<String> = outs
        .iter()
        .map(|o| {
            assert!(o.status.success(), "{}", stderr(o));
            let v: serde_json::Value = serde_json::from_str(&stdout(o)).unwrap();
            assert_eq!(v["samples"], 300);
            v["state"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(
        states.iter().filter(|s| *s == "built").count(),
        1,
        "{states:?}"
    );
    assert_eq!(
        states.iter().filter(|s| *s == "current").count(),
        3,
        "{states:?}"
    );
    // Nothing was written into the dataset's folder but what synth wrote; no lock is left.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 2, "{leftovers:?}");
    let inside = cfra(&[
        "dataset",
        "index",
        data.to_str().unwrap(),
        "-o",
        data.join("i.idx").to_str().unwrap(),
    ]);
    assert_eq!(inside.status.code(), Some(2));
    assert!(!data.join("i.idx").exists());
    // Also below a folder of it that does not exist yet, and through a cache folder inside it.
    let deeper = data.join("new/sub/i.idx");
    let inside = cfra(&[
        "dataset",
        "index",
        data.to_str().unwrap(),
        "-o",
        deeper.to_str().unwrap(),
    ]);
    assert_eq!(inside.status.code(), Some(2));
    assert!(!data.join("new").exists());
    let settings = IndexSettings {
        place: Place::Folder(data.join("cache")),
        min_files: 0,
    };
    let err = index::open(&data, FormatChoice::Auto, &settings)
        .unwrap_err()
        .to_string();
    assert!(err.contains("never written inside"), "{err}");
    assert!(!data.join("cache").exists());
}

#[test]
fn small_folders_are_read_directly_and_the_environment_is_honoured() {
    let settings = IndexSettings {
        place: Place::Folder(std::env::temp_dir().join("cfra-index-never")),
        min_files: 1_000_000,
    };
    let (_, how) = index::open(&fixture("ocid"), FormatChoice::Auto, &settings).unwrap();
    assert_eq!(how, Opened::Scanned);
    assert!(!std::env::temp_dir().join("cfra-index-never").exists());
    let off = IndexSettings {
        place: Place::Off,
        min_files: 0,
    };
    assert_eq!(
        index::open(&fixture("ocid"), FormatChoice::Auto, &off)
            .unwrap()
            .1,
        Opened::Scanned
    );
}
