//! The reproduction as stages (docs/scale.md): the plan, one stage alone, `--jobs 2` and a real Slurm
//! give the numbers a serial run gives, and the locks keep two writers out of one output.
//!
//! The Slurm part submits through the local one-node cluster that `tools/slurm/local-cluster.sh start`
//! brings up (`.ci/run` starts it); under `CI=true` a missing cluster fails the test, elsewhere it is
//! skipped with a line saying so.

mod common;

use common::*;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

/// A small reproduction: one Cornell-layout split, CFRA and GR-ConvNet, the ablation on the same
/// split at its own budget (so its four variants are stages of their own).
const CONFIG: &str = r#"
name = "scale test"
panels = 1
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
synthetic = { images = 10, seed = 3 }
test_fraction = 0.3
splits = ["image-wise"]

[ablation]
datasets = ["cornell"]
split = "image-wise"
epochs = 1
"#;

fn reproduce(config: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "reproduce",
        "--config",
        config.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    cfra(&args)
}

fn json(o: &std::process::Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// What must be the same however the stages ran: results.json without its timings (`ms_per_image`,
/// `computed`), report.md without its millisecond columns, and every run's checkpoints (bytes) and
/// training summary without its seconds.
fn numbers(out: &Path) -> BTreeMap<String, String> {
    let mut all = BTreeMap::new();
    let mut results: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    for row in results["rows"].as_array_mut().unwrap() {
        let row = row.as_object_mut().unwrap();
        assert!(row.remove("ms_per_image").is_some());
        assert!(row.remove("computed").is_some());
    }
    all.insert("results.json".into(), results.to_string());
    all.insert(
        "report.md".into(),
        without_timings(&fs::read_to_string(out.join("report.md")).unwrap()),
    );
    for run in fs::read_dir(out.join("runs")).unwrap() {
        let run = run.unwrap().path();
        let name = run.file_name().unwrap().to_string_lossy().into_owned();
        for file in ["last.safetensors", "best.safetensors"] {
            let bytes = fs::read(run.join(file)).unwrap();
            all.insert(format!("{name}/{file}"), format!("{:?}", bytes));
        }
        let mut summary: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
        summary.as_object_mut().unwrap().remove("seconds");
        all.insert(format!("{name}/summary.json"), summary.to_string());
    }
    all
}

/// report.md with the cells of its "(this CPU)" millisecond columns blanked.
fn without_timings(md: &str) -> String {
    let mut header: Vec<String> = Vec::new();
    let mut lines = Vec::new();
    for line in md.lines() {
        if !line.starts_with('|') {
            lines.push(line.to_string());
            continue;
        }
        let cells: Vec<&str> = line.split('|').collect();
        if cells.iter().any(|c| c.contains("(this CPU)")) {
            header = cells.iter().map(|c| c.to_string()).collect();
            lines.push(line.to_string());
            continue;
        }
        let masked: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(i, c)| match header.get(i) {
                Some(h) if h.contains("(this CPU)") => " * ".to_string(),
                _ => c.to_string(),
            })
            .collect();
        lines.push(masked.join("|"));
    }
    lines.join("\n")
}

fn assert_same(a: &BTreeMap<String, String>, b: &BTreeMap<String, String>, how: &str) {
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{how}: other files"
    );
    for (k, v) in a {
        assert!(v == &b[k], "{how}: {k} differs from the serial run's");
    }
}

/// Whether the local Slurm cluster answers.
fn slurm_up() -> bool {
    std::process::Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            o.status.success() && {
                let s = String::from_utf8_lossy(&o.stdout);
                s.contains("idle") || s.contains("mixed") || s.contains("alloc")
            }
        })
}

#[test]
fn serial_jobs_and_slurm_give_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("scale.toml");
    fs::write(&config, CONFIG).unwrap();

    // The plan: every stage, none done, nothing written.
    let serial = dir.path().join("serial");
    let plan = json(&reproduce(&config, &serial, &["--plan", "--json"]));
    assert!(!serial.exists(), "the plan writes nothing");
    let stages = plan["stages"].as_array().unwrap();
    let ids: Vec<&str> = stages.iter().map(|s| s["id"].as_str().unwrap()).collect();
    for id in [
        "data-cornell",
        "split-cornell-image-wise",
        "train-cornell-image-wise",
        "eval-cornell-image-wise",
        "train-cornell-image-wise-grconvnet",
        "figures-cornell-image-wise",
        "ablate-cornell-image-wise-no-cf",
        "eval-cornell-image-wise-no-cf",
        "report",
    ] {
        assert!(ids.contains(&id), "{id} not in {ids:?}");
    }
    let train = stages
        .iter()
        .find(|s| s["id"] == "train-cornell-image-wise")
        .unwrap();
    assert_eq!(train["kind"], "train");
    assert_eq!(train["needs"], "cpu");
    assert_eq!(train["waits_for"][0], "split-cornell-image-wise");
    assert_eq!(train["cost"]["unit"], "optimiser steps");
    // 10 images, 3 for the test: 7 train images in batches of 4 are 2 steps an epoch.
    assert_eq!(train["cost"]["amount"], 4);
    assert!(train["command"]
        .as_str()
        .unwrap()
        .contains("--stage train-cornell-image-wise --device cpu"));
    assert!(stages.iter().all(|s| s["done"] == false));

    // One stage alone waits for nothing it needs: a training before its split is refused.
    let out = reproduce(&config, &serial, &["--stage", "train-cornell-image-wise"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("waits for split-cornell-image-wise"),
        "{}",
        stderr(&out)
    );
    let out = reproduce(&config, &serial, &["--stage", "data-cornell"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = reproduce(&config, &serial, &["--stage", "data-cornell"]);
    assert!(
        stdout(&out).contains("stage data-cornell: already done"),
        "{}",
        stdout(&out)
    );

    // The serial run (it finds the data stage done), then the plan says every stage is done.
    let out = reproduce(&config, &serial, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("found done"), "{}", stdout(&out));
    let plan = json(&reproduce(&config, &serial, &["--plan", "--json"]));
    assert!(plan["stages"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["done"] == true));
    let status = json(&reproduce(&config, &serial, &["--status", "--json"]));
    assert!(status["stages"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["state"] == "done"));
    let expected = numbers(&serial);

    // Two processes at a time.
    let jobs = dir.path().join("jobs");
    let out = reproduce(&config, &jobs, &["--jobs", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(jobs.join("logs/train-cornell-image-wise.log").is_file());
    assert_same(&expected, &numbers(&jobs), "--jobs 2");

    // Slurm: scripts, submission, and the same numbers.
    if !slurm_up() {
        assert!(
            !in_ci(),
            "the local Slurm cluster is not up (tools/slurm/local-cluster.sh start)"
        );
        eprintln!("skipped: the Slurm part (no cluster: tools/slurm/local-cluster.sh start)");
        return;
    }
    let cluster = dir.path().join("slurm");
    let out = reproduce(&config, &cluster, &["--slurm", "--submit"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("jobs submitted"), "{}", stdout(&out));
    let script = fs::read_to_string(cluster.join("slurm/eval-cornell-image-wise.sh")).unwrap();
    assert!(script.contains("#SBATCH --output="), "{script}");
    assert!(
        script.contains("--stage eval-cornell-image-wise"),
        "{script}"
    );
    let started = Instant::now();
    loop {
        let status = json(&reproduce(&config, &cluster, &["--status", "--json"]));
        let report = &status["stages"].as_array().unwrap().last().unwrap().clone();
        if report["state"] == "done" {
            break;
        }
        let failed: Vec<String> = status["stages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| {
                [
                    "failed",
                    "cancelled",
                    "timeout",
                    "node_fail",
                    "out_of_memory",
                ]
                .contains(&s["slurm_state"].as_str().unwrap_or_default())
            })
            .map(|s| s["id"].to_string())
            .collect();
        assert!(failed.is_empty(), "Slurm jobs failed: {failed:?}");
        assert!(
            started.elapsed() < Duration::from_secs(900),
            "the Slurm jobs did not finish in 15 minutes: {status}"
        );
        std::thread::sleep(Duration::from_secs(2));
    }
    assert_same(&expected, &numbers(&cluster), "Slurm");
}

#[test]
fn a_configuration_past_a_limit_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("huge.toml");
    let out_dir = dir.path().join("out");
    for (text, needle) in [
        (
            CONFIG.replace("epochs = 2", "epochs = 1000000000000"),
            "`epochs` is 1000000000000",
        ),
        (
            CONFIG.replace("images = 10", "images = 100000000"),
            "`synthetic.images` is 100000000",
        ),
        (CONFIG.replace("lr = 3e-3", "lr = -1.0"), "`lr` is -1"),
    ] {
        fs::write(&config, text).unwrap();
        for mode in [&["--plan"][..], &[]] {
            let out = reproduce(&config, &out_dir, mode);
            assert_eq!(out.status.code(), Some(1));
            assert!(stderr(&out).contains(needle), "{}", stderr(&out));
            assert!(stderr(&out).contains("huge.toml"), "{}", stderr(&out));
            assert!(!out_dir.exists(), "nothing is written");
        }
    }
}

#[test]
fn one_training_folder_one_writer() {
    use cfra::lock::{Holder, Lock};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let split = dir.path().join("split.json");
    let out = cfra(&[
        "synth",
        "--layout",
        "cornell",
        "-o",
        data.to_str().unwrap(),
        "--images",
        "6",
        "--no-point-clouds",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = cfra(&[
        "split",
        "--dataset",
        data.to_str().unwrap(),
        "--mode",
        "image-wise",
        "-o",
        split.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let run = dir.path().join("run");
    let args = [
        "train",
        "--dataset",
        data.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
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
        run.to_str().unwrap(),
    ];
    let train = || cfra(&args);
    let train_command = || {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_cfra"));
        c.args(args);
        c
    };
    // While another process holds the folder's lock (here: this test), a training waits, naming it,
    // and trains once the lock is free.
    let lock_path = run.join(cfra::train::RUN_LOCK);
    let held = Lock::take(&lock_path, "training in run").unwrap();
    let child = train_command()
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        !run.join("last.json").exists(),
        "it waits while the lock is held"
    );
    drop(held);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let message = stderr(&out);
    assert!(
        message.contains(&format!("by pid {}", std::process::id())),
        "{message}"
    );
    assert!(run.join("last.json").is_file());
    for f in cfra::output::RUN_FILES {
        fs::remove_file(run.join(f)).unwrap();
    }
    // A lock left by a process that is gone (a start time no live process has) is taken over.
    let dead = Holder {
        what: "training in run".into(),
        host: cfra::lock::host_name(),
        pid: 1,
        process_start: Some(u64::MAX),
        taken: 0,
        renewed: 0,
        lease_s: 300,
        token: "gone".into(),
    };
    assert!(dead.is_stale());
    fs::write(&lock_path, serde_json::to_string(&dead).unwrap()).unwrap();
    let out = train();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(run.join("last.json").is_file());
    assert!(!lock_path.exists(), "the training released its lock");
    // Four trainings started at once on one new folder: one trains, the others wait for it and then
    // continue its run, which they find done; the log has its one epoch once.
    let shared = dir.path().join("shared");
    let mut shared_args = args;
    *shared_args.last_mut().unwrap() = shared.to_str().unwrap();
    for out in cfra_at_once(4, &shared_args) {
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let log = fs::read_to_string(shared.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 2, "header + 1 epoch: {log}");
}

#[test]
fn a_stage_held_by_another_process_is_waited_for() {
    use cfra::lock::Lock;
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("scale.toml");
    fs::write(&config, CONFIG).unwrap();
    let out_dir = dir.path().join("out");
    let stage = |id: &str| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_cfra"));
        c.args(["reproduce", "--config", config.to_str().unwrap(), "-o"])
            .arg(&out_dir)
            .args(["--stage", id]);
        c
    };
    assert!(stage("data-cornell").status().unwrap().success());
    // Another process holds the split's stage: this one waits, then runs it once it is free.
    let id = "split-cornell-image-wise";
    let held = Lock::take(&out_dir.join(format!("locks/{id}.lock")), "stage x").unwrap();
    let child = stage(id)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        !out_dir.join(format!("stages/{id}.json")).exists(),
        "it waits while the stage is held"
    );
    drop(held);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("waiting for stage x by pid"),
        "{}",
        stderr(&out)
    );
    assert!(out_dir.join(format!("stages/{id}.json")).is_file());
}

/// Eight processes started at once on one new output folder, twenty times: each claims the folder
/// (none refuses it as another's while another cfra process is creating it) and the stage's lock lets
/// one generate the data while the others wait and find it done.
#[test]
fn many_processes_started_at_once_on_a_new_folder_share_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("scale.toml");
    fs::write(&config, CONFIG).unwrap();
    let started = Instant::now();
    for round in 0..20 {
        let out_dir = dir.path().join(format!("out-{round}"));
        let args = [
            "reproduce",
            "--config",
            config.to_str().unwrap(),
            "-o",
            out_dir.to_str().unwrap(),
            "--stage",
            "data-cornell",
        ];
        for out in cfra_at_once(8, &args) {
            assert!(out.status.success(), "round {round}: {}", stderr(&out));
        }
        assert!(out_dir.join("stages/data-cornell.json").is_file());
        assert!(cfra::output::is_owned(&out_dir, "reproduce"));
    }
    eprintln!("20 rounds of 8 processes in {:.1?}", started.elapsed());
}
