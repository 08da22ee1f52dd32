//! Stages handed to processes on one machine (`--jobs N [--devices ...]`): each stage runs as its own
//! `cfra reproduce ... --stage ID` process, up to N at a time, as soon as the stages it waits for are
//! done. A stage that runs a network takes a device: the CPU holds up to N such jobs, each GPU one. The
//! CPU's threads are divided among the jobs (`RAYON_NUM_THREADS`); training is bit-identical on any
//! number of threads, so the numbers equal a serial run's. Each job's output goes to `OUT/logs/<id>.log`;
//! this process shows one progress display and stops launching at the first failure, waits for the
//! jobs under way, and names the failed stage and its log.
//!
//! The processes are the `cfra` binary itself ([`StageCommand`]), so a job is exactly the command line the
//! plan prints, and a library user (the Python module) names the binary to run.

use super::plan::Stage;
use super::store::Store;
use super::Tally;
use crate::progress::Progress;
use crate::{Error, Result};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The command line that runs one stage: `exe` with `args` (`reproduce --config F -o OUT`), then
/// `--stage ID --device D`.
#[derive(Debug, Clone)]
pub struct StageCommand {
    pub exe: PathBuf,
    pub args: Vec<String>,
}

impl StageCommand {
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
    stage: &'p Stage,
    child: Child,
    device: String,
    started: Instant,
}

/// How stages are handed to processes: at most `jobs` at a time, each with `threads` threads, a stage
/// that runs a network on one of `devices`, every process's output in `logs`.
pub struct Pool<'a> {
    pub command: &'a StageCommand,
    pub jobs: usize,
    pub devices: &'a [String],
    pub progress: &'a dyn Progress,
    /// The children may replace generated data in their way (their command lines say so too).
    pub overwrite: bool,
}

/// The pool's bookkeeping while it runs: what is done, waits, runs and failed.
struct Books<'p> {
    done: BTreeSet<&'p str>,
    pending: Vec<&'p Stage>,
    running: Vec<Running<'p>>,
    failure: Option<String>,
    ran: usize,
}

/// Runs every stage that is not done as its own process, `pool.jobs` at a time on `pool.devices`.
pub fn run(store: &Store, pool: &Pool) -> Result<Tally> {
    store.claim(pool.overwrite)?;
    let jobs = pool.jobs.clamp(1, crate::limits::MAX_JOBS);
    let pool = Pool { jobs, ..*pool };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    let logs = store.out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let mut books = Books {
        done: BTreeSet::new(),
        pending: Vec::new(),
        running: Vec::new(),
        failure: None,
        ran: 0,
    };
    for stage in &store.plan.stages {
        if store.is_done(stage)? {
            books.done.insert(stage.id.as_str());
        } else {
            books.pending.push(stage);
        }
    }
    let reused = books.done.len();
    pool.progress.start("stages", books.pending.len() as u64);
    loop {
        books.collect_ended(store, &pool, &logs)?;
        let interrupted = crate::interrupt::requested();
        if interrupted {
            books.interrupt();
        }
        if books.failure.is_some() || interrupted {
            if books.running.is_empty() {
                pool.progress.finish();
                return Err(match books.failure {
                    Some(f) => Error::Invalid(f),
                    None => Error::Interrupted(
                        "every finished stage is kept; the same command goes on".into(),
                    ),
                });
            }
        } else {
            books.launch_ready(&pool, &logs, threads)?;
            if books.pending.is_empty() && books.running.is_empty() {
                pool.progress.finish();
                return Ok(Tally {
                    ran: books.ran,
                    reused,
                });
            }
            if books.running.is_empty() {
                let ids: Vec<&str> = books.pending.iter().map(|s| s.id.as_str()).collect();
                return Err(Error::Invalid(format!(
                    "no stage can start: {} wait for stages that are not in the plan",
                    ids.join(", ")
                )));
            }
            let names: Vec<&str> = books.running.iter().map(|j| j.stage.id.as_str()).collect();
            pool.progress.status(&names.join(", "));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

impl<'p> Books<'p> {
    /// Takes in the processes that ended: a stage done, or the first failure with its log's tail.
    fn collect_ended(&mut self, store: &Store, pool: &Pool, logs: &Path) -> Result<()> {
        let mut k = 0;
        while k < self.running.len() {
            let status = self.running[k]
                .child
                .try_wait()
                .map_err(|e| Error::Invalid(format!("cannot watch a stage's process: {e}")))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let job = self.running.swap_remove(k);
            let log = logs.join(format!("{}.log", job.stage.id));
            if status.success() && store.is_done(job.stage)? {
                self.done.insert(job.stage.id.as_str());
                self.ran += 1;
                pool.progress.advance(1);
                pool.progress.note(&format!(
                    "done: {} on {} in {:.0} s",
                    job.stage.id,
                    job.device,
                    job.started.elapsed().as_secs_f64()
                ));
            } else if self.failure.is_none() {
                self.failure = Some(format!(
                    "stage {} failed ({status}); its log, {}, ends:\n{}",
                    job.stage.id,
                    log.display(),
                    tail(&log, 8)
                ));
            }
        }
        Ok(())
    }

    /// Passes Ctrl-C on to every process under way.
    fn interrupt(&self) {
        for job in &self.running {
            // SAFETY: signals a child this process started and has not yet reaped.
            unsafe {
                libc::kill(job.child.id() as libc::pid_t, libc::SIGINT);
            }
        }
    }

    /// Starts what is ready, in plan order, while there are slots and devices.
    fn launch_ready(&mut self, pool: &Pool, logs: &Path, threads: usize) -> Result<()> {
        let mut launched = Vec::new();
        for (i, stage) in self.pending.iter().enumerate() {
            if self.running.len() >= pool.jobs {
                break;
            }
            if !stage.deps.iter().all(|d| self.done.contains(d.as_str())) {
                continue;
            }
            let Some(device) = free_device(stage, pool.devices, &self.running, pool.jobs) else {
                continue;
            };
            let log = logs.join(format!("{}.log", stage.id));
            let file = std::fs::File::create(&log).map_err(|e| Error::io(&log, e))?;
            let err = file.try_clone().map_err(|e| Error::io(&log, e))?;
            let command = pool.command;
            let child = Command::new(&command.exe)
                .args(command.stage_args(&stage.id, &device))
                .env("RAYON_NUM_THREADS", threads.to_string())
                .stdin(Stdio::null())
                .stdout(file)
                .stderr(err)
                .spawn()
                .map_err(|e| Error::io(&command.exe, e))?;
            pool.progress.note(&format!(
                "started: {} on {device} ({threads} threads), log {}",
                stage.id,
                log.display()
            ));
            self.running.push(Running {
                stage,
                child,
                device,
                started: Instant::now(),
            });
            launched.push(i);
        }
        for i in launched.into_iter().rev() {
            self.pending.remove(i);
        }
        Ok(())
    }
}

/// The device a stage may run on now: any for a stage that runs no network (it takes the CPU); for
/// one that does, the CPU while fewer than `jobs` network stages use it, or a GPU none uses.
fn free_device(
    stage: &Stage,
    devices: &[String],
    running: &[Running],
    jobs: usize,
) -> Option<String> {
    if !stage.kind.runs_a_network() {
        return Some("cpu".into());
    }
    devices
        .iter()
        .find(|d| {
            let using = running
                .iter()
                .filter(|j| j.stage.kind.runs_a_network() && &j.device == *d)
                .count();
            using < if *d == "cpu" { jobs } else { 1 }
        })
        .cloned()
}

/// The last `lines` lines of a log file.
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}
