//! `cfra reproduce` at test scale (the quick configuration's shape with a handful of images and epochs):
//! every table has all its rows with numbers, results.json holds them, a second run reuses every stage
//! and writes the same results, and `cfra ablate` writes Table III.

mod common;

use common::*;
use std::fs;

const CONFIG: &str = r#"
name = "test-scale reproduction"
panels = 2
baselines = ["grconvnet"]

[train]
preset = "tiny"
input_size = 64
epochs = 2
batch = 4
lr = 3e-3
augment = false
channel_size = 4

[cornell]
synthetic = { images = 12, seed = 1 }
test_fraction = 0.25
val_fraction = 0.25
splits = ["image-wise", { mode = "object-wise", epochs = 1 }]

[jacquard]
synthetic = { images = 6, seed = 2 }
test_fraction = 0.34
splits = ["image-wise"]
epochs = 1
batches_per_epoch = 3

[ablation]
datasets = ["cornell"]
epochs = 1
"#;

fn rows(v: &serde_json::Value, table: &str) -> Vec<serde_json::Value> {
    v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["table"] == table)
        .cloned()
        .collect()
}

#[test]
fn reproduction_at_test_scale_fills_every_table_and_reuses_its_stages() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("test.toml");
    fs::write(&config, CONFIG).unwrap();
    let out_dir = dir.path().join("out");
    let run = || {
        cfra(&[
            "reproduce",
            "--config",
            config.to_str().unwrap(),
            "-o",
            out_dir.to_str().unwrap(),
        ])
    };
    let out = run();
    assert!(out.status.success(), "{}", stderr(&out));
    let results: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out_dir.join("results.json")).unwrap()).unwrap();
    let t1 = rows(&results, "I");
    let t2 = rows(&results, "II");
    let t3 = rows(&results, "III");
    // Cornell image-wise and object-wise, CFRA and the GR-ConvNet baseline, each under compat and strict.
    assert_eq!(t1.len(), 8, "{t1:?}");
    assert_eq!(t2.len(), 4, "{t2:?}");
    // Four variants, each under compat and strict.
    assert_eq!(t3.len(), 8, "{t3:?}");
    for r in t1.iter().chain(&t2).chain(&t3) {
        let acc = r["accuracy"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&acc), "{r}");
        assert!(r["ms_per_image"].as_f64().unwrap() > 0.0, "{r}");
        for key in ["dataset", "split", "protocol", "variant"] {
            assert!(r[key].is_string(), "{key} in {r}");
        }
        assert!(r.get("paper_accuracy").is_some());
        assert_eq!(r["data"], "synthetic", "{r}");
        let fingerprint = r["dataset_fingerprint"].as_str().unwrap();
        assert_eq!(fingerprint.len(), 16, "{r}");
        assert!(r["steps"].as_u64().unwrap() > 0, "{r}");
        assert!(r["images_seen"].as_u64().unwrap() > 0, "{r}");
    }
    // Jacquard: one epoch of the reference's 3 batches is 2 optimiser steps.
    assert!(t2.iter().all(|r| r["steps"] == 2), "{t2:?}");
    // The true object-wise split goes beyond the paper: no paper value beside it.
    assert_eq!(t1[4]["split"], "object-wise");
    assert_eq!(t1[4]["beyond_paper"], true);
    assert!(t1[4]["paper_accuracy"].is_null());
    // The baseline's rows: its own network, trained with the same budget, beside its paper row.
    let networks: Vec<&str> = t1.iter().map(|r| r["network"].as_str().unwrap()).collect();
    assert_eq!(
        networks,
        [
            "cfra",
            "cfra",
            "grconvnet",
            "grconvnet",
            "cfra",
            "cfra",
            "grconvnet",
            "grconvnet"
        ]
    );
    assert_eq!(t1[2]["paper_accuracy"].as_f64(), Some(91.5));
    assert_eq!(t1[2]["steps"], t1[0]["steps"]);
    assert_ne!(t1[2]["parameters"], t1[0]["parameters"]);
    assert_eq!(t2[2]["paper_accuracy"].as_f64(), Some(91.8));
    // The Cornell ablation runs on the reference's OW split (`sequential`), beside Table III's 98.9.
    assert!(t3.iter().all(|r| r["split"] == "sequential"), "{t3:?}");
    assert_eq!(t3[0]["paper_accuracy"].as_f64(), Some(98.9));
    assert_eq!(
        t3[0]["paper_source"].as_str(),
        Some("Table III, CFRA (full), Cornell")
    );
    let protocols: Vec<&str> = t1.iter().map(|r| r["protocol"].as_str().unwrap()).collect();
    assert_eq!(protocols, ["grconvnet", "strict"].repeat(4));
    assert_eq!(t1[0]["paper_accuracy"].as_f64(), Some(94.4));
    let variants: Vec<&str> = t3
        .iter()
        .step_by(2)
        .map(|r| r["variant"].as_str().unwrap())
        .collect();
    assert_eq!(variants, ["full", "no-cf", "no-fr", "no-ra"]);
    // The grconvnet row of every run carries its best checkpoint under all six protocols and the
    // epochs each selection rule picks; Cornell's splits have a val fold, Jacquard's none.
    for r in t1.iter().chain(&t2).step_by(2) {
        let by = r["by_protocol"].as_array().unwrap();
        assert_eq!(by.len(), 6, "{r}");
        assert_eq!(by[0]["protocol"], "grconvnet");
        assert_eq!(
            by[0]["accuracy"].as_f64().map(|a| 100.0 * a),
            r["accuracy"].as_f64()
        );
        let sel = &r["selections"];
        assert!(sel["test"]["epoch"].as_u64().is_some() && sel["last"]["epoch"].as_u64().is_some());
        assert_eq!(sel["val"].is_null(), r["dataset"] == "jacquard", "{r}");
    }
    assert!(t1[1].get("by_protocol").is_none());
    let report = fs::read_to_string(out_dir.join("report.md")).unwrap();
    for needle in [
        "## Every protocol",
        "| dataset | split | network | grconvnet | grconvnet-0.2 | ggcnn | exact | rgd | strict | spread (points) |",
        "cornell (generated), image-wise: the protocols move one network's accuracy by up to",
        "points between the networks under grconvnet.",
        "## Model selection",
        "| jacquard (generated) | image-wise | CFRA | full |",
        "no val fold",
    ] {
        assert!(report.contains(needle), "report.md lacks {needle:?}:\n{report}");
    }
    for needle in [
        "Table I",
        "Table II",
        "Table III",
        "generated Cornell-layout data",
        "generated Jacquard-layout data",
        "| cornell (generated) | image-wise | CFRA | grconvnet |",
        "| cornell (generated) | image-wise | GR-ConvNet | grconvnet |",
        "| cornell (generated) | object-wise (beyond the paper) | CFRA | grconvnet |",
        "| jacquard (generated) | image-wise | GR-ConvNet | strict |",
        "| cornell (generated) | sequential | no-ra | grconvnet |",
        "panels.png",
        "curves.png",
        "cornell-image-wise-compare.png",
        "jacquard-image-wise-compare.png",
    ] {
        assert!(
            report.contains(needle),
            "report lacks {needle:?}:\n{report}"
        );
    }
    assert!(out_dir.join("table3.csv").is_file());

    // Every number says when it was computed.
    for row in results["rows"].as_array().unwrap() {
        assert!(
            row["computed"].as_str().is_some_and(|c| c.ends_with("UTC")),
            "{row}"
        );
    }
    // A second run trains nothing and writes the same results.
    let out = run();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!stderr(&out).contains("training "), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("0 stages run, 30 found done"),
        "{}",
        stdout(&out)
    );
    let again: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out_dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(results, again);

    // cfra ablate on the generated Cornell split writes Table III.
    let ablate_dir = dir.path().join("ablate");
    let out = cfra(&[
        "ablate",
        "--dataset",
        out_dir.join("data/cornell").to_str().unwrap(),
        "--split",
        out_dir
            .join("splits/cornell-image-wise.json")
            .to_str()
            .unwrap(),
        "--preset",
        "tiny",
        "--input-size",
        "64",
        "--epochs",
        "1",
        "--batch",
        "4",
        "--no-augment",
        "-o",
        ablate_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = fs::read_to_string(ablate_dir.join("table3.csv")).unwrap();
    assert_eq!(csv.lines().count(), 9, "{csv}");
    assert!(fs::read_to_string(ablate_dir.join("table3.md"))
        .unwrap()
        .contains("| cornell (generated) | image-wise | no-fr |"));

    // A bad configuration names the file and line.
    fs::write(&config, "[train]\nepochs = \"many\"\n").unwrap();
    let out = run();
    assert!(!out.status.success());
    assert!(stderr(&out).contains("test.toml:2"), "{}", stderr(&out));
}

#[test]
fn ctrl_c_stops_a_reproduction_and_the_same_command_finishes_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("test.toml");
    fs::write(&config, CONFIG).unwrap();
    let out_dir = dir.path().join("out");
    let args = [
        "reproduce",
        "--config",
        config.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
    ];
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_cfra"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the first training has started.
    let started = std::time::Instant::now();
    while !out_dir.join("runs").is_dir() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: signals the child this test spawned.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted: "), "{err}");
    assert!(
        err.contains("resume with: ") && err.contains(" reproduce "),
        "{err}"
    );
    assert!(!out_dir.join("report.md").exists());
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(out_dir.join("report.md").is_file());
}

#[test]
fn every_shipped_configuration_parses_and_names_what_it_trains() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut names = Vec::new();
    for entry in fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = fs::read_to_string(&path).unwrap();
            let cfg = cfra::reproduce::ReproSettings::parse(&text, &path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!cfg.datasets().is_empty(), "{}", path.display());
            names.push(path.file_name().unwrap().to_string_lossy().to_string());
        }
    }
    names.sort();
    assert!(names.contains(&"cornell-80.toml".to_string()), "{names:?}");
    // cornell-80 trains the three networks on the real samples beside the repository.
    let path = dir.join("cornell-80.toml");
    let cfg =
        cfra::reproduce::ReproSettings::parse(&fs::read_to_string(&path).unwrap(), &path).unwrap();
    use cfra::model::Arch;
    assert_eq!(cfg.baselines, [Arch::GrConvNet, Arch::GgCnn]);
    let data = dir.join(cfg.cornell.as_ref().unwrap().path.as_ref().unwrap());
    if let Some(shared) = shared_dataset("cornell-80") {
        assert_eq!(data.canonicalize().unwrap(), shared.canonicalize().unwrap());
    }
}

/// The newer layouts in a reproduction (generated OCID-grasp and VMRD data, their official splits), and
/// CFRA trained on Cornell evaluated on both (`[[cross]]`): the report's cross-dataset table.
#[test]
fn a_reproduction_trains_on_one_dataset_and_evaluates_on_others() {
    const CROSS: &str = r#"
name = "cross-dataset test"
panels = 1

[train]
preset = "tiny"
input_size = 64
epochs = 1
batch = 4
augment = false

[cornell]
synthetic = { images = 8, seed = 1 }
test_fraction = 0.25
splits = ["image-wise"]

[ocid]
synthetic = { images = 10, seed = 3 }
splits = ["official"]

[vmrd]
synthetic = { images = 5, seed = 4 }
splits = ["official"]

[ablation]
datasets = []

[[cross]]
train = "cornell"
on = ["ocid", "vmrd"]
"#;
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("cross.toml");
    fs::write(&config, CROSS).unwrap();
    let out_dir = dir.path().join("out");
    let (c, o) = (config.to_str().unwrap(), out_dir.to_str().unwrap());
    let plan = cfra(&["reproduce", "--config", c, "-o", o, "--plan", "--json"]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    let plan = stdout(&plan);
    assert!(plan.contains("cross-cornell-image-wise-on-vmrd"), "{plan}");
    let out = cfra(&["reproduce", "--config", c, "-o", o]);
    assert!(out.status.success(), "{}", stderr(&out));
    let results: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out_dir.join("results.json")).unwrap()).unwrap();
    let cross = results["cross"].as_array().unwrap();
    let targets: Vec<(&str, u64)> = cross
        .iter()
        .map(|r| {
            (
                r["evaluated_on"].as_str().unwrap(),
                r["images"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(targets, [("ocid", 10), ("vmrd", 5)]);
    for r in cross {
        assert_eq!(
            (r["trained_on"].as_str(), r["split"].as_str()),
            (Some("cornell"), Some("image-wise"))
        );
        for p in ["grconvnet", "strict"] {
            assert!((0.0..=1.0).contains(&r[p].as_f64().unwrap()), "{r}");
        }
    }
    // OCID-grasp and VMRD have their own Table I rows, on their official splits.
    let t1 = rows(&results, "I");
    for d in ["ocid", "vmrd"] {
        assert!(
            t1.iter()
                .any(|r| r["dataset"] == d && r["split"] == "official"),
            "{d}: {t1:?}"
        );
    }
    let report = fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(report.contains("## Across datasets"), "{report}");
    // The reproduction keeps its datasets' indexes in its own folder.
    assert!(out_dir.join("index").read_dir().unwrap().count() >= 3);
    // A second run reuses every stage, the cross-dataset ones included.
    let again = cfra(&["reproduce", "--config", c, "-o", o]);
    assert!(again.status.success(), "{}", stderr(&again));
    let status = cfra(&["reproduce", "--config", c, "-o", o, "--status", "--json"]);
    assert!(status.status.success(), "{}", stderr(&status));
    let status: serde_json::Value = serde_json::from_str(&stdout(&status)).unwrap();
    let stages = status["stages"].as_array().unwrap();
    let crosses: Vec<_> = stages
        .iter()
        .filter(|s| s["id"].as_str().unwrap().starts_with("cross-"))
        .collect();
    assert_eq!(crosses.len(), 2);
    assert!(crosses.iter().all(|s| s["state"] == "done"), "{crosses:?}");
    let bad = CROSS.replace(r#"on = ["ocid", "vmrd"]"#, r#"on = ["graspnet"]"#);
    fs::write(&config, bad).unwrap();
    let refused = cfra(&[
        "reproduce",
        "--config",
        c,
        "-o",
        dir.path().join("x").to_str().unwrap(),
        "--plan",
    ]);
    assert!(!refused.status.success());
    assert!(
        stderr(&refused).contains("not a configured dataset"),
        "{}",
        stderr(&refused)
    );
}
