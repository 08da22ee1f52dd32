//! Crash safety of training: `cfra train` killed with SIGKILL at a dozen random moments of one run (saves
//! included), resumed after each kill, ends with weights equal bit for bit to an uninterrupted run's, and
//! after every kill the run's `last` checkpoint is whole (its weights, optimiser state and sidecar from
//! one epoch). The moments are drawn from a seed printed at the start; `CFRA_CRASH_SEED=N` replays one.
//! Ctrl-C (SIGINT) saves `last` at the current step, and resuming from it ends at the same weights.

mod common;

use common::*;
use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

/// Epochs of the run the tests train and kill.
const EPOCHS: usize = 16;

fn dataset(dir: &Path) -> (String, String) {
    synth_with_split(dir, 12, &[])
}

fn train_command(ds: &str, split: &str, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cfra"));
    c.args([
        "train",
        "--dataset",
        ds,
        "--split",
        split,
        "--preset",
        "tiny",
        "--input-size",
        "32",
        "--batch",
        "3",
        "--lr",
        "1e-3",
        "--epochs",
        &EPOCHS.to_string(),
        "--resume",
        "-o",
        out.to_str().unwrap(),
    ])
    .args(extra)
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    c
}

fn tensors(path: &Path) -> Vec<(String, Vec<u32>)> {
    let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu).unwrap();
    let mut v: Vec<(String, Vec<u32>)> = map
        .into_iter()
        .map(|(k, t)| {
            let values: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            (k, values.into_iter().map(f32::to_bits).collect())
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// SplitMix64, for the kill moments.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[test]
fn killed_at_random_moments_and_resumed_it_ends_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path());

    let straight = dir.path().join("straight");
    let start = Instant::now();
    let status = train_command(&ds, &split, &straight, &[]).status().unwrap();
    assert!(status.success());
    let whole = start.elapsed();

    // The checkpoint of every epoch, from a run stopped after each one.
    let stepped = dir.path().join("stepped");
    let mut by_epoch = vec![None];
    let mut steps = Vec::new();
    for _ in 0..EPOCHS {
        let start = Instant::now();
        let status = train_command(&ds, &split, &stepped, &["--stop-after", "1"])
            .status()
            .unwrap();
        assert!(status.success());
        steps.push(start.elapsed());
        by_epoch.push(Some((
            tensors(&stepped.join("last.safetensors")),
            tensors(&stepped.join("last.optim.safetensors")),
        )));
    }

    // One invocation that does one epoch: start-up, the epoch, its evaluation and its save; the epoch
    // alone from the uninterrupted run.
    steps.sort();
    let step = steps[steps.len() / 2];
    let epoch = whole.saturating_sub(step) / (EPOCHS as u32 - 1);
    let mut window = step.saturating_sub(epoch) + epoch.mul_f64(1.5);

    let mut seed: u64 = std::env::var("CFRA_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!(
        "uninterrupted run {whole:?}, one-epoch invocation {step:?}, kills within {window:?}; kill moments from CFRA_CRASH_SEED={seed}"
    );
    let killed = dir.path().join("killed");
    // Twelve kills of an unfinished run (a kill after the run finished does not count; at most 60 tries).
    let kills = 12;
    let mut epochs_seen: Vec<usize> = Vec::new();
    let mut attempts = 0;
    while epochs_seen.iter().filter(|&&e| e < EPOCHS).count() < kills && attempts < 60 {
        attempts += 1;
        let mut child = train_command(&ds, &split, &killed, &[]).spawn().unwrap();
        // Anywhere from start-up to one and a half epochs in, so kills land in start-up, in epochs and
        // in saves, and an invocation finishes at most one epoch: the run advances about one time in
        // three and cannot end before the last kill (fewer kills than epochs).
        let fraction = (next(&mut seed) % 10_000) as f64 / 10_000.0;
        std::thread::sleep(window.mul_f64(fraction));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        // Whatever the moment, `last` is a whole checkpoint: sidecar, weights and optimiser state of one
        // epoch, readable as the tool reads them.
        let last = killed.join("last.json");
        let committed = killed.join(".last.next/last.json").exists();
        if last.exists() || committed {
            let side = cfra::loader::checkpoint::read_sidecar(&last).unwrap();
            let (w, o, _) = cfra::loader::checkpoint::paths(&killed, "last");
            let device = candle_core::Device::Cpu;
            cfra::loader::checkpoint::load_tensors(&w, &device).unwrap();
            cfra::loader::checkpoint::load_tensors(&o, &device).unwrap();
            // Read as the tool reads them (a committed staging folder first), the weights and the
            // moments are those of the sidecar's epoch.
            let at = |path: &Path| {
                let name = path.file_name().unwrap();
                let staged = killed.join(".last.next").join(name);
                if committed && staged.exists() {
                    tensors(&staged)
                } else {
                    tensors(path)
                }
            };
            let expected = by_epoch[side.epoch].as_ref().unwrap();
            assert!(
                at(&w) == expected.0,
                "weights of another epoch than {}",
                side.epoch
            );
            assert!(
                at(&o) == expected.1,
                "moments of another epoch than {}",
                side.epoch
            );
            epochs_seen.push(side.epoch);
        } else {
            epochs_seen.push(0);
        }
        // The window comes from timings taken while other tests ran: where an invocation finished
        // two epochs or more, it was too long for this machine now, and shrinks.
        if let [.., before, now] = epochs_seen[..] {
            if now >= before + 2 {
                window = window.mul_f64(0.75);
            }
        }
    }
    eprintln!("epochs done at each kill: {epochs_seen:?}; the window at the end {window:?}");
    assert!(
        epochs_seen.iter().filter(|&&e| e < EPOCHS).count() >= kills,
        "only {epochs_seen:?} in {attempts} tries"
    );
    let status = train_command(&ds, &split, &killed, &[]).status().unwrap();
    assert!(status.success());
    assert_eq!(
        tensors(&straight.join("last.safetensors")),
        tensors(&killed.join("last.safetensors")),
        "weights after {kills} kills (epochs at each: {epochs_seen:?})"
    );
    assert_eq!(
        tensors(&straight.join("last.optim.safetensors")),
        tensors(&killed.join("last.optim.safetensors"))
    );
    // The log has each epoch once, and no staging folder or temporary file is left.
    let log = fs::read_to_string(killed.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), EPOCHS + 1, "{log}");
    let leftovers: Vec<String> = fs::read_dir(&killed)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn ctrl_c_stops_after_a_step_and_the_printed_command_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path());
    let straight = dir.path().join("straight");
    let start = Instant::now();
    assert!(train_command(&ds, &split, &straight, &[])
        .status()
        .unwrap()
        .success());
    let whole = start.elapsed();

    let run = dir.path().join("interrupted");
    let child = train_command(&ds, &split, &run, &[])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(whole.mul_f64(0.4));
    // SAFETY: sends SIGINT to the child we spawned (its pid is ours to signal).
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted: Ctrl-C after step"), "{err}");
    let resume = err
        .lines()
        .find_map(|l| l.strip_prefix("resume with: "))
        .unwrap_or_else(|| panic!("no resume command in {err}"));
    assert!(
        resume.contains(" train ") && resume.contains("--resume"),
        "{resume}"
    );
    // No temporary file or staging folder is left, and `last` is a whole checkpoint.
    let leftovers: Vec<String> = fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let side = cfra::loader::checkpoint::read_sidecar(&run.join("last.json")).unwrap();
    assert!(side.epoch < EPOCHS, "stopped at epoch {}", side.epoch);
    // Saved inside an epoch: the resume below continues that epoch from the step after it.
    let partial = side.partial.expect("a checkpoint taken at the step");
    assert!(partial.steps >= 1);

    // The printed command (its arguments after the program) continues to the same weights.
    let args: Vec<&str> = resume.split(' ').skip(1).collect();
    let out = Command::new(env!("CARGO_BIN_EXE_cfra"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        tensors(&straight.join("last.safetensors")),
        tensors(&run.join("last.safetensors"))
    );
}
