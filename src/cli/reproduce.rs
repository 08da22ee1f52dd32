//! `cfra reproduce` (the paper's tables from a configuration) and `cfra ablate` (Table III on one split).

use anyhow::{bail, Context};
use cfra::dataset::split::Split;
use cfra::dataset::Dataset;
use cfra::model::Variant;
use cfra::reproduce::{self, report, ReproSettings};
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
    let cfg = ReproSettings::parse(&text, &origin)?;
    let device = args.device.open()?;
    let outcome = reproduce::run(
        &cfg,
        &base,
        &args.out.output,
        args.out.overwrite,
        &device,
        &super::progress::Bars::default(),
    )?;
    let report_path = report::write_report(&args.out.output, &cfg.name, &outcome, &text)?;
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
        args.out.output.join("results.json").display()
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
    let runner = reproduce::Runner {
        runs: args.out.output.join("runs"),
        device: &device,
        observer: &bars,
    };
    let mut results = Vec::new();
    for variant in Variant::ALL {
        let stage = reproduce::Stage {
            dataset: &prepared,
            split: &split,
            variant,
            settings: settings.clone(),
            label: "ablate".into(),
        };
        results.push((variant, runner.run(&stage)?));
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
