//! `cfra reproduce` (the paper's tables from a configuration) and `cfra ablate` (Table III on one split).

use anyhow::{bail, Context};
use cfra::dataset::split::Split;
use cfra::dataset::Dataset;
use cfra::model::Variant;
use cfra::reproduce::{self, jobs, report, slurm, Local, Ran, ReproSettings, State, Store};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// A configuration file (TOML; see configs/ and docs/reproduction.md).
    #[arg(long, conflicts_with = "quick")]
    config: Option<PathBuf>,
    /// The embedded default: generated data, the tiny network, about 15 minutes on 2 cores.
    #[arg(long)]
    quick: bool,
    #[command(flatten)]
    out: super::flags::OutputArgs,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
    /// List every stage (id, kind, command line, inputs, outputs, what it waits for, what it needs,
    /// its cost, whether it is done) without running one.
    #[arg(long, group = "mode")]
    plan: bool,
    /// Run this stage alone (see --plan for the ids); refused while a stage it waits for is not done.
    #[arg(long, group = "mode", value_name = "ID")]
    stage: Option<String>,
    /// Run the stages as N processes at a time (each stage its own `--stage` process, its log in
    /// OUT/logs/).
    #[arg(long, group = "mode", value_name = "N", value_parser = super::bounded(cfra::limits::MAX_JOBS))]
    jobs: Option<usize>,
    /// With --jobs: the devices the stages that run a network take: cpu (up to N at once), or
    /// cuda:0,cuda:1,... (one stage each).
    #[arg(long, requires = "jobs", value_name = "LIST")]
    devices: Option<String>,
    /// Write a Slurm batch script a stage (OUT/slurm/) and submit.sh, which submits them with
    /// --dependency=afterok chains.
    #[arg(long, group = "mode")]
    slurm: bool,
    /// With --slurm: a line `#SBATCH ARG` in every script (repeat for more).
    #[arg(
        long,
        requires = "slurm",
        value_name = "ARG",
        allow_hyphen_values = true
    )]
    sbatch_arg: Vec<String>,
    /// With --slurm: submit the scripts with sbatch now and print the job ids.
    #[arg(long, requires = "slurm")]
    submit: bool,
    /// Every stage's state from OUT (and from squeue / sacct for submitted jobs).
    #[arg(long, group = "mode")]
    status: bool,
    /// With --plan or --status: JSON on standard output.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<ExitCode> {
    let (text, base, origin) = match (&args.config, args.quick) {
        (Some(p), false) => (
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?,
            p.parent().map(PathBuf::from).unwrap_or_default(),
            p.clone(),
        ),
        (None, true) => (
            reproduce::QUICK.to_string(),
            PathBuf::from("."),
            PathBuf::from("configs/quick.toml (embedded)"),
        ),
        _ => bail!("give --config FILE or --quick"),
    };
    if let Some(config) = &args.config {
        cfra::output::check_not_input(("-o", &args.out.output), &[("--config", config)])?;
    }
    if args.json && !(args.plan || args.status) {
        bail!("--json goes with --plan or --status");
    }
    let cfg = ReproSettings::parse(&text, &origin)?;
    // Only this process's own stages open the device: the plan, the status, the scripts and the
    // parent of --jobs run no network (a cluster's login node has no GPU).
    let runs_here =
        args.stage.is_some() || !(args.plan || args.status || args.slurm || args.jobs.is_some());
    let device = if runs_here {
        args.device.open()?
    } else {
        candle_core::Device::Cpu
    };
    let bars = super::progress::Bars::default();
    let out = std::path::absolute(&args.out.output)
        .with_context(|| format!("cannot resolve {}", args.out.output.display()))?;
    let store = Store::new(&cfg, &text, &base, &out);
    let local = Local {
        store: &store,
        device: &device,
        observer: &bars,
        overwrite: args.out.overwrite,
    };
    let command = stage_command(&args, &out)?;
    let started = std::time::Instant::now();
    if args.plan {
        return plan(&store, &command, &args);
    }
    if args.status {
        return status(&store, args.json);
    }
    if let Some(id) = &args.stage {
        let ran = local.run_stage(id)?;
        let how = match ran {
            Ran::Ran => format!("done in {:.0} s", started.elapsed().as_secs_f64()),
            Ran::Reused => "already done".to_string(),
        };
        println!("stage {id}: {how}");
        return Ok(ExitCode::SUCCESS);
    }
    if args.slurm {
        return slurm(&store, &command, &args);
    }
    let (tally, how) = match args.jobs {
        Some(n) => {
            let named = args.devices.as_deref().unwrap_or(&args.device.device);
            let devices = jobs::parse_devices(named)?;
            let pool = jobs::Pool {
                command: &command,
                jobs: n,
                devices: &devices,
                progress: &bars,
                overwrite: args.out.overwrite,
            };
            let tally = jobs::run(&store, &pool)?;
            (tally, format!("{n} jobs on {}", devices.join(",")))
        }
        None => (
            local.run_all()?,
            format!("one process, {} threads", rayon::current_num_threads()),
        ),
    };
    let outcome = local.outcome()?;
    print_outcome(
        &outcome,
        &tally,
        &how,
        started.elapsed().as_secs_f64(),
        &out,
    );
    Ok(ExitCode::SUCCESS)
}

/// The tables, notes and tally a whole reproduction prints at its end.
fn print_outcome(
    outcome: &reproduce::Outcome,
    tally: &reproduce::Tally,
    how: &str,
    seconds: f64,
    out: &std::path::Path,
) {
    println!(
        "## Table I\n\n{}",
        report::dataset_table(&outcome.rows, "I")
    );
    println!(
        "## Table II\n\n{}",
        report::dataset_table(&outcome.rows, "II")
    );
    println!("## Table III\n\n{}", report::ablation_table(&outcome.rows));
    for n in &outcome.notes {
        println!("note: {n}");
    }
    println!(
        "{} stages run, {} found done, in {:.0} s ({how})",
        tally.ran, tally.reused, seconds
    );
    println!(
        "report: {} (numbers also in {})",
        out.join("report.md").display(),
        out.join("results.json").display()
    );
}

/// The command line of one stage: this binary, `reproduce`, the configuration and the output folder
/// (absolute, so a job runs from anywhere), and the device.
fn stage_command(
    args: &ReproduceArgs,
    out: &std::path::Path,
) -> anyhow::Result<jobs::StageCommand> {
    let exe = std::env::current_exe().context("cannot find the cfra binary")?;
    let mut rest = vec!["reproduce".to_string()];
    match &args.config {
        Some(p) => {
            let p = std::path::absolute(p)?;
            rest.extend(["--config".into(), p.display().to_string()]);
        }
        None => rest.push("--quick".into()),
    }
    rest.extend(["-o".into(), out.display().to_string()]);
    if args.out.overwrite {
        rest.push("--overwrite".into());
    }
    Ok(jobs::StageCommand { exe, args: rest })
}

fn plan(
    store: &Store,
    command: &jobs::StageCommand,
    args: &ReproduceArgs,
) -> anyhow::Result<ExitCode> {
    let device = args.device.device.as_str();
    let gpu = device != "cpu";
    let stages = store.describe(gpu, &|stage| {
        let d = if stage.kind.runs_a_network() {
            device
        } else {
            "cpu"
        };
        command.command_line(&stage.id, d)
    })?;
    if args.json {
        super::print_json(&serde_json::json!({ "output": store.out, "stages": stages }))?;
        return Ok(ExitCode::SUCCESS);
    }
    let (mut steps, mut images) = (0u64, 0u64);
    for s in &stages {
        let cost = s.cost.as_ref().map_or(String::new(), |c| {
            if c.unit == "images" {
                images += c.amount;
            } else {
                steps += c.amount;
            }
            format!(
                ", {}{} {}",
                if c.estimated { "about " } else { "" },
                c.amount,
                c.unit
            )
        });
        println!(
            "{} ({}, {}{cost}){}",
            s.id,
            s.kind.name(),
            s.needs,
            if s.done { ": done" } else { "" }
        );
        if !s.waits_for.is_empty() {
            println!("  waits for: {}", s.waits_for.join(", "));
        }
        if !s.inputs.is_empty() {
            println!("  reads:     {}", s.inputs.join(", "));
        }
        println!("  writes:    {}", s.outputs.join(", "));
        println!("  run alone: {}", s.command);
    }
    let done = stages.iter().filter(|s| s.done).count();
    println!(
        "{} stages, {done} done; {steps} optimiser steps and {images} images in all (in {})",
        stages.len(),
        store.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn status(store: &Store, json: bool) -> anyhow::Result<ExitCode> {
    let submitted = slurm::submitted(&store.out);
    let ids: Vec<&str> = submitted.values().map(String::as_str).collect();
    let queue = slurm::job_states(&ids);
    let mut rows = Vec::new();
    for stage in &store.plan.stages {
        let state = store.state(stage)?;
        let job = submitted.get(&stage.id);
        let detail = match &state {
            State::Running(h) => format!("{h}"),
            State::Waiting(w) => format!("for {}", w.join(", ")),
            _ => String::new(),
        };
        rows.push(serde_json::json!({
            "id": stage.id,
            "kind": stage.kind,
            "state": state.name(),
            "detail": detail,
            "slurm_job": job,
            "slurm_state": job.and_then(|j| queue.get(j)),
        }));
    }
    if json {
        super::print_json(&serde_json::json!({ "output": store.out, "stages": rows }))?;
        return Ok(ExitCode::SUCCESS);
    }
    for r in &rows {
        let slurm = match (r["slurm_job"].as_str(), r["slurm_state"].as_str()) {
            (Some(j), Some(s)) => format!("  [slurm job {j}: {s}]"),
            (Some(j), None) => format!("  [slurm job {j}]"),
            _ => String::new(),
        };
        let detail = r["detail"].as_str().unwrap_or_default();
        println!(
            "{:<44} {:<8} {}{}{slurm}",
            r["id"].as_str().unwrap_or_default(),
            r["state"].as_str().unwrap_or_default(),
            detail,
            if detail.is_empty() { "" } else { " " }
        );
    }
    let done = rows.iter().filter(|r| r["state"] == "done").count();
    println!(
        "{done} of {} stages done in {}",
        rows.len(),
        store.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn slurm(
    store: &Store,
    command: &jobs::StageCommand,
    args: &ReproduceArgs,
) -> anyhow::Result<ExitCode> {
    let settings = slurm::SlurmSettings {
        sbatch_args: args.sbatch_arg.clone(),
        gpu: args.device.device != "cpu",
        overwrite: args.out.overwrite,
    };
    let scripts = slurm::write_scripts(store, command, &settings)?;
    let todo = scripts.iter().filter(|s| !s.done).count();
    let dir = slurm::folder(&store.out);
    println!(
        "{} batch scripts in {} ({todo} stages not done)",
        scripts.len(),
        dir.display()
    );
    if !args.submit {
        println!("submit them with: {}", dir.join("submit.sh").display());
        return Ok(ExitCode::SUCCESS);
    }
    let jobs = slurm::submit(store, &scripts)?;
    for (id, job) in &jobs {
        println!("{id}: job {job}");
    }
    println!(
        "{} jobs submitted (ids in {}); follow them with: cfra reproduce ... --status",
        jobs.len(),
        slurm::jobs_file(&store.out).display()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, clap::Args)]
pub struct AblateArgs {
    #[arg(long)]
    dataset: PathBuf,
    #[arg(long)]
    split: PathBuf,
    #[arg(long, default_value_t = 0)]
    fold: usize,
    /// The settings (and budget) of every variant.
    #[command(flatten)]
    options: super::train::TrainOptions,
    #[command(flatten)]
    out: super::flags::OutputArgs,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
}

pub fn ablate(args: AblateArgs, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    if let Some(code) = args.options.ignored_flags(matches) {
        return Ok(code);
    }
    let dataset = Dataset::open(&args.dataset, cfra::dataset::FormatChoice::Auto)
        .with_context(|| format!("cannot read the dataset {}", args.dataset.display()))?;
    let split = Split::read(&args.split)?;
    split.check_dataset(&dataset)?;
    let o = &args.options;
    let settings = o.settings()?;
    if settings.arch != cfra::model::Arch::Cfra {
        anyhow::bail!("--arch {}: ablate trains CFRA's variants", settings.arch);
    }
    cfra::output::check_not_input(
        ("-o", &args.out.output),
        &[("--dataset", &args.dataset), ("--split", &args.split)],
    )?;
    cfra::output::claim(&args.out.output, "ablate", args.out.overwrite)?;
    let device = args.device.open()?;
    let name = reproduce::paper_dataset(dataset.format);
    // `cfra ablate` knows how its dataset was made only by the marker the generator leaves.
    let kind = if cfra::dataset::synth::is_generated(&args.dataset) {
        reproduce::DataKind::Synthetic
    } else {
        reproduce::DataKind::Real
    };
    let prepared = reproduce::Prepared {
        name: name.to_string(),
        dir: args.dataset.clone(),
        data: reproduce::DataInfo::of(&dataset, kind),
        dataset,
    };
    let split = reproduce::SplitFile {
        path: args.split.clone(),
        split,
        fold: args.fold,
    };
    let bars = super::progress::Bars::default();
    let trainer = reproduce::Trainer {
        runs: args.out.output.join("runs"),
        device: &device,
        observer: &bars,
    };
    let mut results = Vec::new();
    for variant in Variant::ALL {
        let run = reproduce::Run {
            dataset: &prepared,
            split: &split,
            variant,
            settings: settings.clone(),
            label: "ablate".into(),
        };
        results.push((variant, trainer.train_and_evaluate(&run)?));
    }
    let split_name = reproduce::mode_name(split.mode());
    let rows = reproduce::ablation_rows(name, split_name, &prepared.data, &results);
    report::write_ablation(&args.out.output, &rows)?;
    print!("{}", report::ablation_table(&rows));
    println!(
        "Table III written to {} and {}",
        args.out.output.join("table3.md").display(),
        args.out.output.join("table3.csv").display()
    );
    Ok(ExitCode::SUCCESS)
}
