//! `cfra dataset check` and `cfra dataset depth`.

use anyhow::Context;
use cfra::dataset::{check, pcd, Dataset, Format, FormatChoice};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

#[derive(Debug, clap::Subcommand)]
enum DatasetCommand {
    /// Read every file of a dataset and report counts and problems.
    Check {
        dir: PathBuf,
        /// auto, cornell, jacquard or clutter.
        #[arg(long, default_value = "auto")]
        format: FormatChoice,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Exit non-zero when there is any problem.
        #[arg(long)]
        strict: bool,
    },
    /// Write pcdXXXXd.tiff (float32 480x640 depth) from every Cornell point cloud.
    Depth {
        dir: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, value_parser = super::bounded(cfra::limits::MAX_JOBS))]
        jobs: Option<usize>,
        /// Rewrite depth images that already exist.
        #[arg(long)]
        force: bool,
    },
}

pub fn run(args: DatasetArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        DatasetCommand::Check {
            dir,
            format,
            json,
            strict,
        } => {
            let dataset = Dataset::open(&dir, format)
                .with_context(|| format!("{} is not a readable dataset", dir.display()))?;
            let report = check::check(&dataset, &super::progress::Bars::default());
            if json {
                super::print_json(&report)?;
            } else {
                for p in &report.problems {
                    println!("problem: {p}");
                }
                println!(
                    "{}: {} dataset, {} samples, {} positive and {} negative rectangles, {} skipped, {} images read, {} problem(s){}",
                    report.root,
                    report.format,
                    report.samples,
                    report.positive,
                    report.negative,
                    report.skipped,
                    report.images_read,
                    report.problems.len(),
                    report.objects.map(|n| format!(", {n} objects")).unwrap_or_default()
                );
            }
            Ok(if strict && !report.problems.is_empty() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        DatasetCommand::Depth { dir, jobs, force } => {
            let dataset = Dataset::open(&dir, FormatChoice::Given(Format::Cornell))
                .with_context(|| format!("{} is not a Cornell dataset", dir.display()))?;
            let summary = super::with_threads(jobs, || {
                pcd::write_depth_images(&dataset, force, &super::progress::Bars::default())
            })?;
            for p in &summary.problems {
                eprintln!("problem: {p}");
            }
            println!(
                "{} depth image(s) written, {} kept (use --force to rewrite), {} sample(s) without a point cloud, {} problem(s)",
                summary.written,
                summary.kept,
                summary.without_cloud,
                summary.problems.len()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
