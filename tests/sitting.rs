//! tools/bench/sitting.py, the sitting beside PyTorch that the CPU targets are measured by: one small
//! round (the tiny preset, one timed run a figure) of this build's `cfra bench` and the PyTorch twin;
//! its table's ratios and targets against the runs' own files; a second `run` resumes without running
//! anything again; other settings in the same folder and a round left partial are refused. Skips when
//! python3 with torch and numpy is not installed.

mod common;

use common::*;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn sitting(args: &[&str]) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench/sitting.py");
    Command::new("python3")
        .arg(script)
        .args(args)
        .output()
        .unwrap()
}

fn read(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_sitting_runs_resumes_and_tabulates_its_own_files() {
    if !python_has("torch, numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sitting");
    let out_s = out.to_str().unwrap();
    let run = [
        "run",
        out_s,
        "--cfra",
        env!("CARGO_BIN_EXE_cfra"),
        "--rounds",
        "1",
        "--runs",
        "1",
        "--preset",
        "tiny",
        "--variants",
        "full",
        "--grconvnet-channels",
        "8",
    ];
    let o = sitting(&run);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("4 runs made"), "{}", stderr(&o));

    let o = sitting(&["table", out_s, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6, "two networks, three figures each");
    for row in rows {
        let (network, figure) = (
            row["network"].as_str().unwrap(),
            row["figure"].as_str().unwrap(),
        );
        let (ours, torch) = match network {
            "full" => ("r1-cfra1-cfra.json", "r1-torch-full.json"),
            _ => ("r1-cfra1-grconvnet.json", "r1-torch-grconvnet.json"),
        };
        let c = read(&out.join(ours))["speed"][0][figure].as_f64().unwrap();
        let t = read(&out.join(torch))[figure].as_f64().unwrap();
        let ratio = row["ratio"][0].as_f64().unwrap();
        assert!((ratio - c / t).abs() < 1e-9 * ratio, "{row}");
        let goal = match (network, figure) {
            ("full", "train_step_b8_s") => 0.8,
            ("full", _) => 0.6,
            (_, "train_step_b8_s") => 0.9,
            _ => 0.7,
        };
        assert_eq!(row["target"].as_f64().unwrap(), goal, "{row}");
        assert_eq!(row["met"][0].as_bool().unwrap(), ratio <= goal, "{row}");
    }
    assert!(table["data"][0]["decode_score_ms"].as_f64().unwrap() > 0.0);
    let o = sitting(&["table", out_s]);
    assert!(
        stdout(&o).contains("| full | forward_b1_ms |"),
        "{}",
        stdout(&o)
    );

    // The same command again finds every run's file and runs nothing; the files stay as they were.
    let before = std::fs::read(out.join("r1-torch-full.json")).unwrap();
    let o = sitting(&run);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("0 runs made"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(out.join("r1-torch-full.json")).unwrap(),
        before
    );

    // Other settings in the same folder would mix two sittings: refused, naming the record.
    let mut other = run.to_vec();
    let preset = other.iter().position(|&a| a == "--preset").unwrap() + 1;
    other[preset] = "paper";
    let o = sitting(&other);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("sitting.json"), "{}", stderr(&o));

    // A round with a side missing is not a round: the table has nothing to show, and says so.
    std::fs::remove_file(out.join("r1-torch-grconvnet.json")).unwrap();
    let o = sitting(&["table", out_s]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no whole round"), "{}", stderr(&o));
}
