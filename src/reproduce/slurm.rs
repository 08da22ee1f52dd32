//! Stages handed to Slurm: one batch script a stage under `OUT/slurm/` (its log beside it), a
//! `submit.sh` that submits them in plan order with `--dependency=afterok:` on the jobs of the stages
//! each waits for, and, with `--submit`, the same submission done here with the user's `sbatch`
//! (`OUT/slurm/jobs.json` records the job ids). Nothing of the scheduler is ours: cfra writes scripts
//! and calls `sbatch`, `squeue` and `sacct`.
//!
//! A stage that runs a network asks for `--gres=gpu:1` when the reproduction's device is a GPU (and
//! runs on `cuda:0`, the GPU Slurm gives the job); the others ask for nothing but what `--sbatch-arg`
//! adds. A job's threads are the CPUs Slurm allocated it (`SLURM_CPUS_ON_NODE`), since without task
//! affinity every job would see, and oversubscribe, every core. Dependencies use `--kill-on-invalid-dep=yes`, so a failed stage cancels what waits for it
//! instead of leaving it pending. A stage already done is not submitted, and its dependents do not
//! wait for it.

use super::jobs::StageCommand;
use super::store::Store;
use crate::files::{read_json, write_atomic, write_json};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// How the scripts ask for resources.
#[derive(Debug, Clone)]
pub struct SlurmSettings {
    /// Lines added to every script as `#SBATCH ARG` (`--partition=gpu`, `--time=24:00:00`).
    pub sbatch_args: Vec<String>,
    /// Whether the stages that run a network run on a GPU.
    pub gpu: bool,
    /// The jobs may replace generated data in their way (their command lines say so too).
    pub overwrite: bool,
}

/// One stage's batch script.
#[derive(Debug, Clone)]
pub struct Script {
    pub id: String,
    pub path: PathBuf,
    pub log: PathBuf,
    pub done: bool,
}

/// The folder of the scripts.
pub fn folder(out: &Path) -> PathBuf {
    out.join("slurm")
}

/// Writes every stage's script and `submit.sh`; returns the scripts in plan order.
pub fn write_scripts(
    store: &Store,
    command: &StageCommand,
    settings: &SlurmSettings,
) -> Result<Vec<Script>> {
    for a in &settings.sbatch_args {
        if a.contains(['\n', '\r']) || !a.starts_with('-') {
            return Err(Error::Invalid(format!(
                "`sbatch-arg` {a:?}: give one sbatch option a flag (`--partition=gpu`), on one line"
            )));
        }
    }
    store.claim(settings.overwrite)?;
    let dir = folder(&store.out);
    let mut scripts = Vec::new();
    let mut submit = String::from(
        "#!/bin/bash\n# Submits every stage that is not done, in plan order, each after the stages it waits \
         for.\n# Written by `cfra reproduce --slurm`; `--submit` does the same and records the job ids.\n\
         set -euo pipefail\ncd \"$(dirname \"$0\")\"\n",
    );
    let mut var = BTreeMap::new();
    for (n, stage) in store.plan.stages.iter().enumerate() {
        let gpu = settings.gpu && stage.kind.runs_a_network();
        let device = if gpu { "cuda:0" } else { "cpu" };
        let path = dir.join(format!("{}.sh", stage.id));
        let log = dir.join(format!("{}.log", stage.id));
        let mut text = format!(
            "#!/bin/bash\n#SBATCH --job-name=cfra-{}\n#SBATCH --output={}\n",
            stage.id,
            log.display()
        );
        if gpu {
            text.push_str("#SBATCH --gres=gpu:1\n");
        }
        for a in &settings.sbatch_args {
            let _ = writeln!(text, "#SBATCH {a}");
        }
        let _ = write!(
            text,
            "# Stage {} ({}) of the reproduction in {}.\n\
             # Threads: the CPUs Slurm gave the job (without task affinity a job sees every core).\n\
             export RAYON_NUM_THREADS=\"${{RAYON_NUM_THREADS:-${{SLURM_CPUS_ON_NODE:-}}}}\"\n\
             exec {}\n",
            stage.id,
            stage.kind.name(),
            store.out.display(),
            command.command_line(&stage.id, device)
        );
        write_atomic(&path, text.as_bytes())?;
        make_executable(&path)?;
        let done = store.is_done(stage)?;
        if !done {
            let deps: Vec<String> = stage
                .deps
                .iter()
                .filter_map(|d| var.get(d).map(|v| format!("${v}")))
                .collect();
            let dependency = if deps.is_empty() {
                String::new()
            } else {
                format!(
                    "--dependency=afterok:{} --kill-on-invalid-dep=yes ",
                    deps.join(":")
                )
            };
            let v = format!("job{n}");
            let _ = writeln!(
                submit,
                "{v}=$(sbatch --parsable {dependency}{}.sh | cut -d';' -f1); echo \"{} ${v}\"",
                stage.id, stage.id,
            );
            var.insert(stage.id.clone(), v);
        }
        scripts.push(Script {
            id: stage.id.clone(),
            path,
            log,
            done,
        });
    }
    let path = dir.join("submit.sh");
    write_atomic(&path, submit.as_bytes())?;
    make_executable(&path)?;
    Ok(scripts)
}

fn make_executable(path: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| Error::io(path, e))
}

/// The job ids of a submission, by stage id (`OUT/slurm/jobs.json`).
pub fn jobs_file(out: &Path) -> PathBuf {
    folder(out).join("jobs.json")
}

/// Submits every script whose stage is not done with `sbatch`, in plan order, each with
/// `--dependency=afterok:` on the jobs of the stages it waits for; records and returns the job ids.
pub fn submit(store: &Store, scripts: &[Script]) -> Result<Vec<(String, String)>> {
    let mut ids: BTreeMap<String, String> = BTreeMap::new();
    let mut order = Vec::new();
    for script in scripts.iter().filter(|s| !s.done) {
        let stage = store.stage(&script.id)?;
        let deps: Vec<&str> = stage
            .deps
            .iter()
            .filter_map(|d| ids.get(d).map(String::as_str))
            .collect();
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable");
        if !deps.is_empty() {
            cmd.arg(format!("--dependency=afterok:{}", deps.join(":")));
            cmd.arg("--kill-on-invalid-dep=yes");
        }
        cmd.arg(&script.path);
        let out = cmd.output().map_err(|e| {
            Error::Invalid(format!(
                "cannot run sbatch ({e}): is Slurm installed here? The scripts are in {}",
                folder(&store.out).display()
            ))
        })?;
        if !out.status.success() {
            return Err(Error::Invalid(format!(
                "sbatch {} failed: {}",
                script.path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        let job = String::from_utf8_lossy(&out.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap_or_default()
            .to_string();
        if job.is_empty() || !job.chars().all(|c| c.is_ascii_digit()) {
            return Err(Error::Invalid(format!(
                "sbatch {} printed no job id: {:?}",
                script.path.display(),
                String::from_utf8_lossy(&out.stdout)
            )));
        }
        ids.insert(script.id.clone(), job.clone());
        order.push((script.id.clone(), job));
        // Recorded after each submission, so a failure part-way leaves the ids of what was submitted.
        write_json(&jobs_file(&store.out), &ids)?;
    }
    Ok(order)
}

/// The submitted jobs' ids by stage, when a submission was made.
pub fn submitted(out: &Path) -> BTreeMap<String, String> {
    read_json(&jobs_file(out)).unwrap_or_default()
}

/// What Slurm says of some jobs, by job id: `squeue` for those queued or running, `sacct` (where
/// accounting is kept) for the ended ones. Empty where neither command is there.
pub fn job_states(jobs: &[&str]) -> BTreeMap<String, String> {
    let mut states = BTreeMap::new();
    if jobs.is_empty() {
        return states;
    }
    let list = jobs.join(",");
    // sacct first: squeue's word for a job still in the queue is the newer one.
    let queries: [(&str, &[&str], char); 2] = [
        ("sacct", &["-n", "-P", "-X", "-o", "JobID,State", "-j"], '|'),
        ("squeue", &["-h", "-t", "all", "-o", "%i %T", "-j"], ' '),
    ];
    for (program, args, separator) in queries {
        let Ok(out) = Command::new(program).args(args).arg(&list).output() else {
            continue;
        };
        if !out.status.success() {
            continue;
        }
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            if let Some((id, state)) = line.split_once(separator) {
                states.insert(id.trim().to_string(), state.trim().to_lowercase());
            }
        }
    }
    states
}
