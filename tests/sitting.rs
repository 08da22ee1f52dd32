//! tools/bench/sitting.py, the sitting beside PyTorch that the CPU targets are measured by: one small
//! round (the tiny preset, one timed run a figure) of this build's `cfra bench` and the PyTorch twin;
//! its table's ratios and targets against the runs' own files; a second `run` resumes without running
//! anything again; the machine both sides report (CPU, kernel path, PyTorch's capability) is in the
//! table; other settings in the same folder and a round left partial are refused. Skips when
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
    // The machine as both sides saw it: this build's kernel path is the one `cfra bench` reports.
    let machine = &table["machine"];
    let bench = read(&out.join("r1-cfra1-cfra.json"));
    assert_eq!(machine["kernel_paths"][0], bench["machine"]["kernel_path"]);
    assert!(
        ["avx512", "avx2", "portable"].contains(&machine["kernel_paths"][0].as_str().unwrap()),
        "{machine}"
    );
    assert_eq!(machine["cpu"], bench["machine"]["cpu"]);
    assert!(machine["pytorch_capability"].is_string(), "{machine}");
    let o = sitting(&["table", out_s]);
    assert!(
        stdout(&o).contains("cfra's kernel path 1: "),
        "{}",
        stdout(&o)
    );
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

/// `cfra bench --json` names the machine its figures come from, and the kernel path is the one the
/// kernels took: AVX2 by default where the CPU has it (on AVX-512 CPUs too), the one `CFRA_KERNEL_PATH`
/// names where the CPU has that. Runs without PyTorch.
/// The network's flags are usage errors where no network is timed, or where another network is.
#[test]
fn bench_refuses_flags_its_figures_ignore() {
    for args in [
        &["--no-model", "--runs", "1"][..],
        &["--no-model", "--arch", "ggcnn"],
        &["--arch", "ggcnn", "--variants", "all"],
        &["--channel-size", "16"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_cfra"))
            .arg("bench")
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let flag = args.iter().rev().find(|a| a.starts_with("--")).unwrap();
        assert!(stderr(&o).contains(flag), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn bench_names_the_cpu_and_the_kernel_path_it_took() {
    let bench = |path: Option<&str>| -> Value {
        let mut c = Command::new(env!("CARGO_BIN_EXE_cfra"));
        c.args(["bench", "--no-model", "--json"]);
        match path {
            Some(p) => c.env("CFRA_KERNEL_PATH", p),
            None => c.env_remove("CFRA_KERNEL_PATH"),
        };
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str(&stdout(&o)).unwrap()
    };
    let portable = bench(Some("portable"));
    assert_eq!(portable["machine"]["kernel_path"], "portable");
    let default = bench(None);
    let features: Vec<&str> = default["machine"]["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    let avx2 = if features.contains(&"avx2") && features.contains(&"fma") {
        "avx2"
    } else {
        "portable"
    };
    assert_eq!(default["machine"]["kernel_path"], avx2, "{features:?}");
    let avx512 = if features.contains(&"avx512f") && features.contains(&"avx512vl") {
        "avx512"
    } else {
        avx2
    };
    let asked = bench(Some("avx512"));
    assert_eq!(asked["machine"]["kernel_path"], avx512, "{features:?}");
    if cfg!(target_os = "linux") {
        assert!(default["machine"]["cpu"].is_string(), "{default}");
    }
}

/// tools/bench/cpu-check.sh, rehearsed here in small: the machine, the kernels' tests on every path
/// this CPU has (a few of them, from the test binary cargo built beside this one), a tiny sitting
/// (or, without PyTorch, `cfra bench` alone), one report. Run again over the same folder with kernel
/// tests that fail, it says FAILED for each path, exits 1, and resumes the sitting without rerunning it.
#[test]
fn the_cpu_check_reports_the_machine_the_kernels_and_the_sitting() {
    let deps = std::env::current_exe().unwrap();
    let deps = deps.parent().unwrap();
    // The newest `kernels-<hash>` executables cargo left beside this test binary that list `test`: the
    // kernels' own (crates/cfra-kernels, whose tests `.ci/run` runs first) and the networks' (this
    // crate's tests/kernels.rs).
    let newest_listing = |test: &str| {
        let mut found: Vec<_> = std::fs::read_dir(deps)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.starts_with("kernels-") && !name.contains('.')
            })
            .collect();
        found.sort_by_key(|e| std::cmp::Reverse(e.metadata().and_then(|m| m.modified()).ok()));
        found.into_iter().map(|e| e.path()).find(|p| {
            Command::new(p)
                .arg("--list")
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains(test))
        })
    };
    let (Some(kernels), Some(networks)) = (
        newest_listing("fused_element_wise_ops"),
        newest_listing("gg_cnn_and_gg_cnn2"),
    ) else {
        assert!(
            !in_ci(),
            "no kernels test binaries beside {}",
            deps.display()
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let check = |kernels: &Path| {
        Command::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench/cpu-check.sh"))
            .arg("run")
            .env("OUT", dir.path())
            .env("CHECK_BIN", env!("CARGO_BIN_EXE_cfra"))
            .env("CHECK_KERNELS", kernels)
            .env("CHECK_NETWORKS", &networks)
            .env(
                "CHECK_KERNEL_FILTER",
                "fused_element_wise_ops gg_cnn_and_gg_cnn2",
            )
            .env("CHECK_PRESET", "tiny")
            .env("CHECK_RUNS", "1")
            .env("CHECK_ROUNDS", "1")
            .env("CHECK_VARIANTS", "full")
            .env("CHECK_GRCONVNET", "0")
            .output()
            .unwrap()
    };
    let o = check(&kernels);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = std::fs::read_to_string(dir.path().join("cpu-check/report.md")).unwrap();
    let machine = read(&dir.path().join("cpu-check/machine.json"))["machine"].clone();
    let path = machine["kernel_path"].as_str().unwrap();
    assert!(
        report.contains(&format!("cfra's kernel path: {path};")),
        "{report}"
    );
    for suite in ["kernels", "networks"] {
        assert!(
            report.contains(&format!("| portable | {suite} | passed | ok. 1 passed;")),
            "{report}"
        );
        assert!(
            report.contains(&format!("| {path} | {suite} | passed |")),
            "{report}"
        );
    }
    let torch = python_has("torch, numpy");
    let avx512 = ["avx512f", "avx512vl"].iter().all(|f| {
        machine["features"]
            .as_array()
            .unwrap()
            .contains(&(*f).into())
    });
    assert_eq!(
        report.contains("| avx512 | kernels | passed |"),
        avx512,
        "{report}"
    );
    if torch {
        assert!(report.contains("| full | forward_b1_ms |"), "{report}");
        assert!(
            report.contains(&format!("cfra's kernel path 1: {path}")),
            "{report}"
        );
        // On an AVX-512 CPU the sitting times the AVX-512 path as a second build.
        assert_eq!(report.contains("2: avx512"), avx512, "{report}");
    } else {
        assert!(report.contains("No PyTorch on this machine"), "{report}");
    }

    let o = check(Path::new("/bin/false"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let report = std::fs::read_to_string(dir.path().join("cpu-check/report.md")).unwrap();
    assert!(
        report.contains("| portable | kernels | FAILED |"),
        "{report}"
    );
    if torch {
        assert!(stderr(&o).contains("0 runs made"), "{}", stderr(&o));
    }
}
