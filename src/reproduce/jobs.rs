//! Stages handed to processes on one machine (`--jobs N [--devices ...]`): each stage runs as its own
//! `cfra reproduce ... --stage ID` process, up to N at a time, as soon as the stages it waits for are
//! done. A stage that runs a network takes a device: the CPU holds up to N such jobs, each GPU one. The
//! CPU's threads are divided among the jobs (`RAYON_NUM_THREADS`); training is bit-identical on any
//! number of threads, so the numbers equal a serial run's. Each job's output goes to `OUT/logs/<id>.log`;
//! this process shows one progress display and stops launching at the first failure, waits for the
//! jobs under way, and names the failed stage and its log.
//!
//! The processes are the `cfra` binary itself ([`Launcher`]), so a job is exactly the command line the
//! plan prints, and a library user (the Python module) names the binary to run.

use super::plan::Step;
use super::work::Workspace;
use super::Tally;
use crate::progress::Progress;
use crate::{Error, Result};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The command line that runs one stage: `exe` with `args` (`reproduce --config F -o OUT`), then
/// `--stage ID --device D`.
#[derive(Debug, Clone)]
pub struct Launcher {
    pub exe: PathBuf,
    pub args: Vec<String>,
}

impl Launcher {
    /// The arguments after the executable for stage `id` on `device`.
    pub fn stage_args(&self, id: &str, device: &str) -> Vec<String> {
        let mut args = self.args.clone();
        args.extend([
            "--stage".into(),
            id.into(),
            "--device".into(),
            device.into(),
        ]);
        args
    }

    /// The command line for stage `id` on `device`, quoted for a POSIX shell.
    pub fn command_line(&self, id: &str, device: &str) -> String {
        std::iter::once(self.exe.display().to_string())
            .chain(self.stage_args(id, device))
            .map(|a| shell_quote(&a))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// `a` quoted for a POSIX shell where it needs it.
pub fn shell_quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c))
    {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// The devices a stage that runs a network may take: `cpu` (holding up to `jobs` such stages) or GPUs
/// (`cuda:0`, `cuda:1`: one stage each).
pub fn parse_devices(text: &str) -> Result<Vec<String>> {
    let devices: Vec<String> = text.split(',').map(|d| d.trim().to_string()).collect();
    for d in &devices {
        let gpu = d
            .strip_prefix("cuda:")
            .is_some_and(|n| n.parse::<usize>().is_ok());
        if d != "cpu" && !gpu {
            return Err(Error::Invalid(format!(
                "`devices`: {d:?} is not cpu or cuda:N (give cpu, or cuda:0,cuda:1,...)"
            )));
        }
    }
    let unique: BTreeSet<&String> = devices.iter().collect();
    if unique.len() != devices.len() {
        return Err(Error::Invalid(format!(
            "`devices`: {text} names a device twice"
        )));
    }
    Ok(devices)
}

struct Running<'p> {
    step: &'p Step,
    child: Child,
    device: String,
    started: Instant,
}

/// Runs every stage that is not done as its own process, `jobs` at a time on `devices`.
pub fn run(
    ws: &Workspace,
    launcher: &Launcher,
    jobs: usize,
    devices: &[String],
    progress: &dyn Progress,
) -> Result<Tally> {
    super::claim(ws)?;
    let jobs = jobs.clamp(1, crate::limits::MAX_JOBS);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    let logs = ws.out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let mut done = BTreeSet::new();
    let mut pending = Vec::new();
    for step in &ws.plan.steps {
        if ws.is_done(step)? {
            done.insert(step.id.as_str());
        } else {
            pending.push(step);
        }
    }
    let tally_reused = done.len();
    progress.start("stages", pending.len() as u64);
    let mut running: Vec<Running> = Vec::new();
    let mut failure: Option<String> = None;
    let mut ran = 0;
    loop {
        // Collect the jobs that ended.
        let mut k = 0;
        while k < running.len() {
            let status = running[k]
                .child
                .try_wait()
                .map_err(|e| Error::Invalid(format!("cannot watch a stage's process: {e}")))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let job = running.swap_remove(k);
            let log = logs.join(format!("{}.log", job.step.id));
            if status.success() && ws.is_done(job.step)? {
                done.insert(job.step.id.as_str());
                ran += 1;
                progress.advance(1);
                progress.note(&format!(
                    "done: {} on {} in {:.0} s",
                    job.step.id,
                    job.device,
                    job.started.elapsed().as_secs_f64()
                ));
            } else if failure.is_none() {
                failure = Some(format!(
                    "stage {} failed ({status}); its log, {}, ends:\n{}",
                    job.step.id,
                    log.display(),
                    tail(&log, 8)
                ));
            }
        }
        let interrupted = crate::interrupt::requested();
        if interrupted {
            for job in &running {
                // SAFETY: signals a child this process started and has not yet reaped.
                unsafe {
                    libc::kill(job.child.id() as libc::pid_t, libc::SIGINT);
                }
            }
        }
        if failure.is_some() || interrupted {
            if running.is_empty() {
                progress.finish();
                return Err(match failure {
                    Some(f) => Error::Invalid(f),
                    None => Error::Interrupted(
                        "every finished stage is kept; the same command goes on".into(),
                    ),
                });
            }
        } else {
            // Launch what is ready, in plan order, while there are slots.
            let mut launched = Vec::new();
            for (i, step) in pending.iter().enumerate() {
                if running.len() >= jobs {
                    break;
                }
                if !step.deps.iter().all(|d| done.contains(d.as_str())) {
                    continue;
                }
                let Some(device) = free_device(step, devices, &running, jobs) else {
                    continue;
                };
                let log = logs.join(format!("{}.log", step.id));
                let file = std::fs::File::create(&log).map_err(|e| Error::io(&log, e))?;
                let err = file.try_clone().map_err(|e| Error::io(&log, e))?;
                let child = Command::new(&launcher.exe)
                    .args(launcher.stage_args(&step.id, &device))
                    .env("RAYON_NUM_THREADS", threads.to_string())
                    .stdin(Stdio::null())
                    .stdout(file)
                    .stderr(err)
                    .spawn()
                    .map_err(|e| Error::io(&launcher.exe, e))?;
                progress.note(&format!(
                    "started: {} on {device} ({threads} threads), log {}",
                    step.id,
                    log.display()
                ));
                running.push(Running {
                    step,
                    child,
                    device,
                    started: Instant::now(),
                });
                launched.push(i);
            }
            for i in launched.into_iter().rev() {
                pending.remove(i);
            }
            if pending.is_empty() && running.is_empty() {
                progress.finish();
                return Ok(Tally {
                    ran,
                    reused: tally_reused,
                });
            }
            if running.is_empty() {
                let ids: Vec<&str> = pending.iter().map(|s| s.id.as_str()).collect();
                return Err(Error::Invalid(format!(
                    "no stage can start: {} wait for stages that are not in the plan",
                    ids.join(", ")
                )));
            }
            let names: Vec<&str> = running.iter().map(|j| j.step.id.as_str()).collect();
            progress.status(&names.join(", "));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The device a stage may run on now: any for a stage that runs no network (it takes the CPU); for
/// one that does, the CPU while fewer than `jobs` network stages use it, or a GPU none uses.
fn free_device(
    step: &Step,
    devices: &[String],
    running: &[Running],
    jobs: usize,
) -> Option<String> {
    if !step.kind.runs_a_network() {
        return Some("cpu".into());
    }
    devices
        .iter()
        .find(|d| {
            let using = running
                .iter()
                .filter(|j| j.step.kind.runs_a_network() && &j.device == *d)
                .count();
            using < if *d == "cpu" { jobs } else { 1 }
        })
        .cloned()
}

/// The last `lines` lines of a log file.
fn tail(path: &std::path::Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}
