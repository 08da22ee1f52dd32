//! Every subcommand on bad input, driven through the binary: the exit code is 1 (an error) or 2 (a usage
//! error), never 101 (a panic) or a signal, and the message names the file or the flag at fault. Also:
//! nothing the user did not ask to be written is deleted or overwritten (docs/reliability.md).

mod common;

use common::*;
use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

/// Runs `cfra args`, checks it failed with `code` within `limit`, and that stderr names `names`.
fn fails(args: &[&str], code: i32, names: &str) {
    let start = Instant::now();
    let out = cfra(args);
    let took = start.elapsed();
    let err = stderr(&out);
    assert_eq!(
        out.status.code(),
        Some(code),
        "cfra {}: expected exit {code}, got {:?}\nstderr: {err}",
        args.join(" "),
        out.status
    );
    assert!(
        err.contains(names),
        "cfra {}: the message does not name {names:?}: {err}",
        args.join(" ")
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        took < Duration::from_secs(60),
        "cfra {} took {took:?}",
        args.join(" ")
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A small annotations-only Cornell dataset.
fn dataset(dir: &Path) -> std::path::PathBuf {
    let ds = dir.join("ds");
    let out = cfra(&[
        "synth",
        "--layout",
        "cornell",
        "--images",
        "8",
        "--annotations-only",
        "-o",
        s(&ds),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    ds
}

#[test]
fn bad_inputs_give_errors_that_name_the_file_or_flag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = dataset(d);
    let missing = d.join("missing");
    let garbage = d.join("garbage.bin");
    fs::write(&garbage, b"\x00\x01 not any format \xff").unwrap();

    // eval: the issue's row (a jaw of 1e12 pixels) is refused at its line, at once.
    let predictions = d.join("predictions.csv");
    fs::write(
        &predictions,
        "image,x,y,angle,width,height,quality\npcd0100,300,200,0.1,50,1e12,0.9\n",
    )
    .unwrap();
    fails(
        &[
            "eval",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&predictions),
        ],
        1,
        "predictions.csv:2",
    );
    fails(
        &["eval", "--dataset", s(&ds), "--predictions", s(&garbage)],
        1,
        "garbage.bin",
    );
    fails(
        &[
            "eval",
            "--dataset",
            s(&missing),
            "--predictions",
            s(&garbage),
        ],
        1,
        "missing",
    );
    fails(
        &[
            "eval",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&predictions),
            "--top-k",
            "18446744073709551615",
        ],
        2,
        "--top-k",
    );
    fails(
        &[
            "eval",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&predictions),
            "--per-image",
            s(&predictions),
        ],
        1,
        "--predictions",
    );

    // grasps: the issue's capacity overflow, missing and broken maps, a hostile npz shape.
    fails(
        &[
            "grasps",
            "--maps",
            s(&garbage),
            "--top-k",
            "18446744073709551615",
        ],
        2,
        "--top-k",
    );
    fails(&["grasps", "--maps", s(&missing)], 1, "missing");
    fails(&["grasps", "--maps", s(&garbage)], 1, "garbage.bin");
    let hostile = d.join("hostile.npz");
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    write_stored_zip(&hostile, "q.npy", &npy);
    fails(&["grasps", "--maps", s(&hostile)], 1, "hostile.npz");

    // dataset, split, synth.
    fails(&["dataset", "check", s(&missing)], 1, "missing");
    fails(&["dataset", "check", s(&garbage)], 1, "garbage.bin");
    fails(&["dataset", "depth", s(&missing)], 1, "missing");
    let split = d.join("split.json");
    fails(
        &[
            "split",
            "--dataset",
            s(&ds),
            "--mode",
            "image-wise",
            "--folds",
            "18446744073709551615",
            "-o",
            s(&split),
        ],
        2,
        "--folds",
    );
    fails(
        &[
            "split",
            "--dataset",
            s(&ds),
            "--mode",
            "image-wise",
            "--folds",
            "50",
            "-o",
            s(&split),
        ],
        1,
        "--folds",
    );
    fails(
        &[
            "synth",
            "--layout",
            "cornell",
            "--images",
            "0",
            "-o",
            s(&missing),
        ],
        2,
        "--images",
    );

    // train: hostile sizes, a broken split, and an output that is an input.
    fails(
        &[
            "train",
            "--dataset",
            s(&ds),
            "--split",
            s(&garbage),
            "--input-size",
            "4000000000",
            "-o",
            s(&d.join("run")),
        ],
        1,
        "--input-size",
    );
    fails(
        &[
            "train",
            "--dataset",
            s(&ds),
            "--split",
            s(&garbage),
            "--batch",
            "0",
            "-o",
            s(&d.join("run")),
        ],
        2,
        "--batch",
    );
    fails(
        &[
            "train",
            "--dataset",
            s(&ds),
            "--split",
            s(&garbage),
            "-o",
            s(&d.join("run")),
        ],
        1,
        "garbage.bin",
    );

    // predict: a checkpoint whose sidecar asks for a gigantic network.
    let ckpt = d.join("ckpt");
    fs::create_dir_all(&ckpt).unwrap();
    fs::write(ckpt.join("best.safetensors"), b"").unwrap();
    fs::write(
        ckpt.join("best.json"),
        r#"{"config": {"preset": "paper", "stem": 16, "cf": 32, "mid": 64, "memory": 4000000000,
            "decoder": 32, "input_size": 224}, "variant": "full", "input": "rgb", "protocol": "compat",
            "split_dataset": "", "fold": 0, "epoch": 1, "optimiser_step": 1, "seed": 0,
            "val_accuracy": null, "val_set": "test", "best_epoch": 1, "best_val_accuracy": null,
            "train_loss": 0.0}"#,
    )
    .unwrap();
    fails(
        &["predict", "--model", s(&ckpt), s(&garbage)],
        1,
        "best.json",
    );
    fails(
        &["predict", "--model", s(&missing), s(&garbage)],
        1,
        "missing",
    );
    fails(
        &[
            "predict",
            "--model",
            s(&ckpt),
            s(&garbage),
            "--top-k",
            "18446744073709551615",
        ],
        2,
        "--top-k",
    );

    // visualize, ablate, reproduce, bench.
    fails(
        &[
            "visualize",
            "--dataset",
            s(&missing),
            "--predictions",
            s(&predictions),
            "-o",
            s(&d.join("vis")),
        ],
        1,
        "missing",
    );
    fails(
        &[
            "ablate",
            "--dataset",
            s(&ds),
            "--split",
            s(&missing),
            "-o",
            s(&d.join("abl")),
        ],
        1,
        "missing",
    );
    let toml = d.join("bad.toml");
    fs::write(&toml, "name = \"x\"\n[train]\nepochs = \"many\"\n").unwrap();
    fails(
        &["reproduce", "--config", s(&toml), "-o", s(&d.join("rep"))],
        1,
        "bad.toml:3",
    );
    fails(&["bench", "--runs", "0"], 2, "--runs");
    fails(&["no-such-command"], 2, "no-such-command");
}

/// A zip archive with one stored (uncompressed) member, written by hand so the test needs no zip crate.
fn write_stored_zip(path: &Path, name: &str, data: &[u8]) {
    fn crc32(data: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = (crc >> 1) ^ (0xedb8_8320 & (!(crc & 1)).wrapping_add(1));
            }
        }
        !crc
    }
    let (crc, size, nlen) = (crc32(data), data.len() as u32, name.len() as u16);
    let mut z = Vec::new();
    z.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
    z.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    z.extend_from_slice(&crc.to_le_bytes());
    z.extend_from_slice(&size.to_le_bytes());
    z.extend_from_slice(&size.to_le_bytes());
    z.extend_from_slice(&nlen.to_le_bytes());
    z.extend_from_slice(&0u16.to_le_bytes());
    z.extend_from_slice(name.as_bytes());
    z.extend_from_slice(data);
    let central = z.len() as u32;
    z.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
    z.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
    z.extend_from_slice(&crc.to_le_bytes());
    z.extend_from_slice(&size.to_le_bytes());
    z.extend_from_slice(&size.to_le_bytes());
    z.extend_from_slice(&nlen.to_le_bytes());
    z.extend_from_slice(&[0; 12]);
    z.extend_from_slice(&0u32.to_le_bytes());
    z.extend_from_slice(name.as_bytes());
    let central_len = z.len() as u32 - central;
    z.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    z.extend_from_slice(&[0, 0, 0, 0, 1, 0, 1, 0]);
    z.extend_from_slice(&central_len.to_le_bytes());
    z.extend_from_slice(&central.to_le_bytes());
    z.extend_from_slice(&0u16.to_le_bytes());
    fs::write(path, z).unwrap();
}

#[test]
fn nothing_is_deleted_or_overwritten_unasked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    // synth into a user's folder: refused, the file stays; --overwrite writes beside it.
    let user = d.join("user");
    fs::create_dir_all(&user).unwrap();
    fs::write(user.join("notes.txt"), "mine").unwrap();
    let synth = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "synth",
            "--layout",
            "cornell",
            "--images",
            "4",
            "--annotations-only",
            "-o",
            s(out),
        ];
        args.extend_from_slice(extra);
        cfra(&args)
    };
    fails(
        &[
            "synth",
            "--layout",
            "cornell",
            "--images",
            "4",
            "--annotations-only",
            "-o",
            s(&user),
        ],
        1,
        "--overwrite",
    );
    assert_eq!(fs::read_to_string(user.join("notes.txt")).unwrap(), "mine");
    assert!(synth(&user, &["--overwrite"]).status.success());
    assert_eq!(fs::read_to_string(user.join("notes.txt")).unwrap(), "mine");

    // synth over its own output: replaced whole, no stale file left (8 images, then 4).
    let own = d.join("own");
    let out = cfra(&[
        "synth",
        "--layout",
        "cornell",
        "--images",
        "8",
        "--annotations-only",
        "-o",
        s(&own),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(own.join("01/pcd0107cpos.txt").is_file());
    assert!(synth(&own, &[]).status.success());
    assert!(!own.join("01/pcd0107cpos.txt").exists());
    assert!(own.join("01/pcd0103cpos.txt").is_file());

    // reproduce into a project folder: refused before anything is written.
    let project = d.join("project");
    fs::create_dir_all(project.join("data/cornell")).unwrap();
    fs::write(project.join("data/cornell/real.txt"), "real data").unwrap();
    fails(
        &["reproduce", "--quick", "-o", s(&project)],
        1,
        "--overwrite",
    );
    assert!(project.join("data/cornell/real.txt").is_file());
    // ... and, in a folder an earlier reproduction owns, a data folder it did not generate is kept.
    fs::write(project.join(".cfra-reproduce.json"), "{}").unwrap();
    fails(
        &["reproduce", "--quick", "-o", s(&project)],
        1,
        "data/cornell",
    );
    assert_eq!(
        fs::read_to_string(project.join("data/cornell/real.txt")).unwrap(),
        "real data"
    );
}
