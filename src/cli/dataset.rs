//! `cfra dataset check`, `cfra dataset index`, `cfra dataset depth`, `cfra dataset cache` and `cfra
//! dataset examples` (`super::examples`).

use anyhow::Context;
use cfra::dataset::{check, pcd, Dataset, Format, FormatChoice};
use cfra::input::Input;
use cfra::pipeline::cache::{self, CacheSettings};
use cfra::protocol::Protocol;
use std::path::{Path, PathBuf};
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
        #[command(flatten)]
        format: super::flags::ReadingArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Exit non-zero when there is any problem.
        #[arg(long)]
        strict: bool,
    },
    /// Build (or check) a dataset's index: one file of every sample's ids, paths and truths, which
    /// opening the dataset then reads instead of every annotation file (default: the user's cache
    /// folder, docs/datasets.md).
    Index {
        dir: PathBuf,
        /// Where to write the index (never inside DIR): default, the user's cache folder.
        #[arg(short = 'o', long)]
        output: Option<PathBuf>,
        #[command(flatten)]
        format: super::flags::ReadingArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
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
    /// Write every sample's network-ready view once (an input cache) for `train --cache` and
    /// `eval --model --cache` to read instead of decoding the pictures.
    Cache {
        dir: PathBuf,
        /// The cache file to write (-o), and whether to replace it (--overwrite).
        #[command(flatten)]
        out: super::flags::OutputArgs,
        /// The network's input size (the paper: 224 on Cornell, 300 on Jacquard).
        #[arg(long, value_parser = super::bounded(2048))]
        size: usize,
        /// rgb, depth or rgbd.
        #[arg(long, default_value = "rgb")]
        input: Input,
        /// The protocol whose view is cached: grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd
        /// or strict. Cornell-style crops take its window (strict: the image's centre; every other
        /// protocol: centred on the labels); a resized dataset (Jacquard) is viewed alike under all.
        #[arg(long, default_value = "grconvnet")]
        protocol: Protocol,
        /// Cornell-style crops: the window's side in image pixels (224; GG-CNN's authors crop 300).
        #[arg(long, default_value_t = cfra::input::CORNELL_CROP, value_parser = super::bounded(4096))]
        window: usize,
        #[command(flatten)]
        format: super::flags::ReadingArgs,
        /// Worker threads (default: all cores).
        #[arg(long, value_parser = super::bounded(cfra::limits::MAX_JOBS))]
        jobs: Option<usize>,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Write training examples as `cfra train` builds them for one epoch (.npz: `x` (N, C, S, S) and
    /// `target` (N, 4, S, S: q, cos, sin, width), float32).
    Examples(super::examples::ExamplesArgs),
}

pub fn run(args: DatasetArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        DatasetCommand::Check {
            dir,
            format,
            json,
            strict,
        } => check_dataset(&dir, format, json, strict),
        DatasetCommand::Index {
            dir,
            output,
            format,
            json,
        } => index_dataset(&dir, output, format, json),
        DatasetCommand::Examples(args) => super::examples::run(args),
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
        DatasetCommand::Cache {
            dir,
            out: super::flags::OutputArgs { output, overwrite },
            size,
            input,
            protocol,
            window,
            format,
            jobs,
            json,
        } => {
            cfra::output::check_not_input(("-o", &output), &[("DIR", &dir)])?;
            let dataset = Dataset::open(&dir, format.reading())
                .with_context(|| format!("{} is not a readable dataset", dir.display()))?;
            let spec = CacheSettings::new(dataset.format.framing(), input, size, protocol, window);
            let started = std::time::Instant::now();
            let summary = super::with_threads(jobs, || {
                cache::write(
                    &dataset,
                    &spec,
                    &output,
                    overwrite,
                    &super::progress::Bars::default(),
                )
            })??;
            let seconds = started.elapsed().as_secs_f64();
            if json {
                let mut v = serde_json::to_value(&summary)?;
                v["seconds"] = serde_json::json!(seconds);
                super::print_json(&v)?;
            } else {
                for p in &summary.problems {
                    eprintln!("problem: {p}");
                }
                println!(
                    "{}: {} of {} samples ({} at {}), {:.1} MB, {:.1} s ({:.1} images/s), {} problem(s)",
                    output.display(),
                    summary.samples,
                    dataset.samples.len(),
                    input,
                    size,
                    summary.bytes as f64 / 1e6,
                    seconds,
                    summary.samples as f64 / seconds.max(1e-9),
                    summary.problems.len()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `cfra dataset index`: the index built where it is not current, and what it holds.
fn index_dataset(
    dir: &Path,
    output: Option<PathBuf>,
    format: super::flags::ReadingArgs,
    json: bool,
) -> anyhow::Result<ExitCode> {
    use cfra::dataset::index::{self, IndexSettings, Opened, Place};
    let mut settings = IndexSettings::from_env();
    settings.min_files = 0;
    if let Some(file) = output {
        if index::lies_inside(&file, dir) {
            return Ok(super::flags::usage_error(&format!(
                "-o {}: the index is never written inside the dataset's folder",
                file.display()
            )));
        }
        settings.place = Place::File(file);
    }
    if settings.place == Place::Off {
        anyhow::bail!("CFRA_INDEX=off: no index to build (unset it, or give -o FILE)");
    }
    let started = std::time::Instant::now();
    let (dataset, opened) = index::open(dir, format.reading(), &settings)
        .with_context(|| format!("{} is not a readable dataset", dir.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    let dataset = super::kept_until_exit(dataset);
    let (what, path) = match &opened {
        Opened::Read(p) => ("current", p.clone()),
        Opened::Built(p) => ("built", p.clone()),
        Opened::Unwritten { path, why } => {
            anyhow::bail!("{}: cannot write the index: {why}", path.display())
        }
        Opened::Scanned => unreachable!("min_files 0 and a place"),
    };
    let (positive, negative) = dataset.rect_counts();
    if json {
        super::print_json(&serde_json::json!({
            "index": path, "state": what, "format": dataset.format, "samples": dataset.samples.len(),
            "positive": positive, "negative": negative, "problems": dataset.problems.len(),
            "seconds": seconds,
        }))?;
    } else {
        println!(
            "{}: {what}, {} {} samples, {positive} positive and {negative} negative rectangles, {} problem(s), {seconds:.2} s",
            path.display(),
            dataset.samples.len(),
            dataset.format,
            dataset.problems.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `cfra dataset check`: every file read, the counts and problems printed (as JSON with `json`); with
/// `strict` any problem makes the exit code 1.
fn check_dataset(
    dir: &Path,
    format: super::flags::ReadingArgs,
    json: bool,
    strict: bool,
) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(dir, format.reading())
        .with_context(|| format!("{} is not a readable dataset", dir.display()))?;
    let report = check::check(&dataset, &super::progress::Bars::default());
    if json {
        super::print_json(&report)?;
    } else {
        for p in &report.problems {
            println!("problem: {p}");
        }
        for n in &report.notes {
            println!("note: {n}");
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
