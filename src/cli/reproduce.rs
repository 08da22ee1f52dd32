//! `cfra reproduce` (the paper's tables from a configuration) and `cfra ablate` (Table III on one split).

use anyhow::{bail, Context};
use cfra::dataset::split::Split;
use cfra::dataset::Dataset;
use cfra::model::Variant;
use cfra::reproduce::{self, report, ReproConfig};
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
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Write into a non-empty folder that is not an earlier reproduction, and let generated data replace
    /// a folder in its way (OUT_DIR/data/<name>).
    #[arg(long)]
    overwrite: bool,
    /// cpu, cuda or cuda:N (CUDA needs a build with the `cuda` feature).
    #[arg(long, default_value = "cpu")]
    device: String,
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
        cfra::output::check_not_input(("-o", &args.output), &[("--config", config)])?;
    }
    let cfg = ReproConfig::parse(&text, &origin)?;
    let device = super::device(&args.device)?;
    let outcome = reproduce::run(
        &cfg,
        &base,
        &args.output,
        args.overwrite,
        &device,
        &super::progress::Bars::default(),
    )?;
    let report_path = report::write_report(&args.output, &cfg.name, &outcome, &text)?;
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
        "report: {} (numbers also in {})",
        report_path.display(),
        args.output.join("results.json").display()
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
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Write into a non-empty folder that is not an earlier `cfra ablate` output.
    #[arg(long)]
    overwrite: bool,
    /// cpu, cuda or cuda:N (CUDA needs a build with the `cuda` feature).
    #[arg(long, default_value = "cpu")]
    device: String,
}

pub fn ablate(args: AblateArgs) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(&args.dataset, Default::default())
        .with_context(|| format!("cannot read the dataset {}", args.dataset.display()))?;
    let split = Split::read(&args.split)?;
    split.check_dataset(&dataset)?;
    let o = &args.options;
    let settings = o.settings()?;
    if settings.arch != cfra::model::Arch::Cfra {
        anyhow::bail!("--arch {}: ablate trains CFRA's variants", settings.arch);
    }
    cfra::output::check_not_input(
        ("-o", &args.output),
        &[("--dataset", &args.dataset), ("--split", &args.split)],
    )?;
    cfra::output::claim(&args.output, "ablate", args.overwrite)?;
    let device = super::device(&args.device)?;
    let name = reproduce::paper_dataset(dataset.format);
    let mut results = Vec::new();
    let bars = super::progress::Bars::default();
    for v in Variant::ALL {
        let e = reproduce::train_and_evaluate(
            &args.dataset,
            &dataset,
            &args.split,
            &split,
            args.fold,
            v,
            &settings,
            &args.output.join("runs"),
            "ablate",
            &device,
            &bars,
        )?;
        results.push((v, e));
    }
    let split_name = reproduce::mode_name(split.mode);
    // `cfra ablate` knows how its dataset was made only by the marker the generator leaves.
    let kind = if cfra::dataset::synth::is_generated(&args.dataset) {
        reproduce::DataKind::Synthetic
    } else {
        reproduce::DataKind::Real
    };
    let data = reproduce::DataInfo::of(&dataset, kind);
    let rows = reproduce::ablation_rows(name, split_name, &data, &results);
    report::write_ablation(&args.output, &rows)?;
    print!("{}", report::ablation_table(&rows));
    println!(
        "Table III written to {} and {}",
        args.output.join("table3.md").display(),
        args.output.join("table3.csv").display()
    );
    Ok(ExitCode::SUCCESS)
}
