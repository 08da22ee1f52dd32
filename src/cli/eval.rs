//! `cfra eval`: score predictions against a dataset with the rectangle metric.

use anyhow::Context;
use cfra::dataset::Dataset;
use cfra::eval::{self, EvalSettings};
use cfra::protocol::ProtocolChoice;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Dataset folder (Cornell, Jacquard or multi-object layout).
    #[arg(long)]
    dataset: PathBuf,
    /// Predictions CSV: image,x,y,angle,width,height,quality.
    #[arg(long, required_unless_present = "model", conflicts_with = "model")]
    predictions: Option<PathBuf>,
    /// A trained model to run instead: a cfra run folder or checkpoint, or a baseline's published weights
    /// (GR-ConvNet, GG-CNN, GG-CNN2), a PyTorch file read without running it or its `cfra import`
    /// safetensors.
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    network: super::network::NetworkArgs,
    /// Split file: its fold's test images are scored (without a split, every sample); predictions of
    /// the fold's other images are left out and counted.
    #[arg(long)]
    split: Option<PathBuf>,
    /// The split's fold whose test images are scored.
    #[arg(long, default_value_t = 0, requires = "split")]
    fold: usize,
    /// Images per forward pass (with --model).
    #[arg(long, default_value_t = 8, value_parser = super::bounded(cfra::limits::MAX_BATCH))]
    batch: usize,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
    /// With --model: read the examples from an input cache (`cfra dataset cache`, made for this
    /// network's views and protocol) instead of decoding the pictures.
    #[arg(long, requires = "model")]
    cache: Option<PathBuf>,
    #[command(flatten)]
    format: super::flags::ReadingArgs,
    /// grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd or strict (`cfra protocols` lists
    /// their choices), or all: every protocol in one pass, with the images each pair decides apart.
    #[arg(long, default_value = "grconvnet")]
    protocol: ProtocolChoice,
    /// An image succeeds if any of its k best predictions matches.
    #[arg(long, default_value_t = 1, value_parser = super::bounded(cfra::limits::MAX_TOP_K))]
    top_k: usize,
    /// A match needs IoU strictly above this (default: the protocol's, 0.25).
    #[arg(long)]
    iou_threshold: Option<f64>,
    /// A match needs the angle within this many degrees, modulo 180 (default: the protocol's, 30; rgd
    /// 10).
    #[arg(long)]
    angle_threshold: Option<f64>,
    /// Resized layouts only (Jacquard, Grasp-Anything): grconvnet, grconvnet-0.2 and ggcnn score them in
    /// the frame of a network of this input size (truths and predictions scaled by N / 1024, or N /
    /// 416), as those pipelines do; exact, rgd and strict score in the file's pixels [default: 300].
    #[arg(long, value_name = "N")]
    jacquard_size: Option<usize>,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
    /// Write image,success,best_iou per image to this CSV.
    #[arg(long)]
    per_image: Option<PathBuf>,
}

/// The flags that only `--model` uses (clap's ids).
const NETWORK_FLAGS: [&str; 5] = ["batch", "device", "arch", "input", "input_size"];

pub fn run(args: EvalArgs, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    if args.model.is_none() {
        let why = "only applies with --model (no network runs when --predictions are scored)";
        if let Some(code) = super::flags::refuse_given(matches, &[(&NETWORK_FLAGS, why)]) {
            return Ok(code);
        }
    }
    if let Some(out) = &args.per_image {
        let inputs = [
            ("--dataset", Some(&args.dataset)),
            ("--predictions", args.predictions.as_ref()),
            ("--model", args.model.as_ref()),
            ("--split", args.split.as_ref()),
        ];
        let inputs: Vec<(&str, &std::path::Path)> = inputs
            .iter()
            .filter_map(|(flag, p)| p.map(|p| (*flag, p.as_path())))
            .collect();
        cfra::output::check_not_input(("--per-image", out), &inputs)?;
    }
    let dataset = super::kept_until_exit(
        Dataset::open(&args.dataset, args.format.reading())
            .with_context(|| format!("cannot read the dataset {}", args.dataset.display()))?,
    );
    let jacquard_size = jacquard_size(&args, dataset)?;
    let configs: Vec<EvalSettings> = args
        .protocol
        .protocols()
        .into_iter()
        .map(|p| {
            let mut config = EvalSettings::new(p);
            config.metric = config
                .metric
                .with_thresholds(args.iou_threshold, args.angle_threshold);
            config.metric.top_k = args.top_k.max(1);
            config.jacquard_size = jacquard_size;
            config
        })
        .collect();
    if args.cache.is_some() && configs.len() > 1 {
        anyhow::bail!(
            "--cache holds one protocol's views: give --protocol one protocol with it, or leave --cache out for all"
        );
    }
    let ids = scored_ids(&args, dataset)?;
    let scored = if let Some(model) = &args.model {
        run_model(&args, model, dataset, &ids, &configs)?
    } else {
        let predictions_path = args
            .predictions
            .as_ref()
            .expect("clap requires --predictions without --model");
        let fold = match args.split {
            Some(_) => Some(dataset.subset(&ids)?),
            None => None,
        };
        let scored_set = fold.as_ref().unwrap_or(dataset);
        let predictions = eval::stream_predictions(predictions_path, scored_set, dataset)
            .with_context(|| "cannot read the predictions".to_string())?;
        if predictions.outside > 0 && !args.json {
            eprintln!(
                "note: predictions of {} image(s) outside fold {}'s test set were not scored",
                predictions.outside, args.fold
            );
        }
        eval::evaluate_all(scored_set, super::kept_until_exit(predictions), &configs)?
    };
    if args.protocol == ProtocolChoice::All {
        return finish_all(&args, dataset, scored);
    }
    let (report, results) = scored.into_iter().next().expect("one protocol");
    finish(&args, dataset, &report, &results)
}

/// The frame size `--jacquard-size` gives, refused where nothing would use it: a dataset that is not
/// in a resized layout, or protocols that all score in the file's pixels.
fn jacquard_size(args: &EvalArgs, dataset: &Dataset) -> anyhow::Result<usize> {
    let Some(size) = args.jacquard_size else {
        return Ok(cfra::eval::JACQUARD_COMPAT_SIZE);
    };
    if size == 0 {
        anyhow::bail!("--jacquard-size must be at least 1");
    }
    if dataset.format.resized_from().is_none() {
        anyhow::bail!(
            "--jacquard-size applies to the resized layouts only (jacquard, grasp-anything); {} is {}",
            args.dataset.display(),
            dataset.format.name()
        );
    }
    if !args
        .protocol
        .protocols()
        .iter()
        .any(|p| p.scores_in_network_frame())
    {
        anyhow::bail!(
            "--jacquard-size does nothing under --protocol {}, which scores in the file's pixels",
            args.protocol.protocols()[0].name()
        );
    }
    Ok(size)
}

/// `--protocol all`: the per-image CSV (a row an image and protocol), then the comparison as JSON or as
/// a table of accuracies and one of decision changes.
fn finish_all(
    args: &EvalArgs,
    dataset: &Dataset,
    scored: Vec<(eval::EvalReport, Vec<eval::ImageResult>)>,
) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.per_image {
        eval::write_per_image_protocols(path, &scored)?;
    }
    let comparison = eval::Comparison::new(scored);
    if args.json {
        super::print_json(&comparison)?;
        return Ok(ExitCode::SUCCESS);
    }
    for p in &dataset.problems {
        eprintln!("warning: {p}");
    }
    let first = &comparison.reports[0];
    println!(
        "{} images ({}), top-{}, every protocol{}",
        first.images,
        first.format,
        first.top_k,
        model_words(first)
    );
    println!(
        "{:<14} {:>9}  {:<32} {:<20} {:>6}",
        "protocol", "accuracy", "IoU 0.25 / 0.30 / 0.35 / 0.40 %", "IoU", "angle"
    );
    for r in &comparison.reports {
        let sweep: Vec<String> = r
            .sweep
            .iter()
            .map(|s| format!("{:.2}", 100.0 * s.accuracy))
            .collect();
        let iou = serde_json::to_value(r.iou_mode)?;
        println!(
            "{:<14} {:>8.2}%  {:<32} {:<20} {:>6.0}",
            r.protocol.name(),
            100.0 * r.accuracy,
            sweep.join(" / "),
            iou.as_str().unwrap_or(""),
            r.angle_threshold_deg
        );
    }
    println!(
        "spread: {:.2} points between the highest and the lowest accuracy",
        100.0 * comparison.spread
    );
    println!("images decided differently (succeed under one protocol, fail under the other):");
    let names: Vec<&str> = comparison
        .reports
        .iter()
        .map(|r| r.protocol.name())
        .collect();
    print!("{:<14}", "");
    for n in &names {
        print!(" {n:>13}");
    }
    println!();
    for a in &names {
        print!("{a:<14}");
        for b in &names {
            let cell = comparison
                .changes
                .iter()
                .find(|c| {
                    (c.a.name(), c.b.name()) == (*a, *b) || (c.a.name(), c.b.name()) == (*b, *a)
                })
                .map_or("-".to_string(), |c| c.changed.to_string());
            print!(" {cell:>13}");
        }
        println!();
    }
    Ok(ExitCode::SUCCESS)
}

/// ", GR-ConvNet (16 channels)" or ", CFRA paper full" for a network's report, nothing for a CSV's.
fn model_words(report: &eval::EvalReport) -> String {
    match &report.model {
        Some(m) if m.arch == "grconvnet" => format!(
            ", GR-ConvNet ({} channels)",
            m.channel_size.unwrap_or_default()
        ),
        Some(m) => format!(
            ", {} {} {}",
            m.arch.to_uppercase(),
            m.preset.as_deref().unwrap_or("custom"),
            m.variant.as_deref().unwrap_or("")
        ),
        None => String::new(),
    }
}

/// Writes the per-image CSV and prints the report: JSON, or the text lines (the dataset's reading
/// problems first).
fn finish(
    args: &EvalArgs,
    dataset: &Dataset,
    report: &eval::EvalReport,
    results: &[eval::ImageResult],
) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.per_image {
        eval::write_per_image(path, results)?;
    }
    if args.json {
        super::print_json(report)?;
        return Ok(ExitCode::SUCCESS);
    }
    for p in &dataset.problems {
        eprintln!("warning: {p}");
    }
    let model = model_words(report);
    println!(
        "{} images ({}){model}, {} protocol, top-{}: {} correct, accuracy {:.2}% (IoU > {}, angle <= {} deg)",
        report.images,
        report.format,
        report.protocol,
        report.top_k,
        report.correct,
        100.0 * report.accuracy,
        report.iou_threshold,
        report.angle_threshold_deg
    );
    let sweep: Vec<String> = report
        .sweep
        .iter()
        .map(|s| format!("{:.2}: {:.2}%", s.iou_threshold, 100.0 * s.accuracy))
        .collect();
    println!("IoU sweep  {}", sweep.join("  "));
    println!(
        "without predictions: {}, without truth: {}, truth rectangles skipped: {}",
        report.without_predictions, report.without_truth, report.skipped_truth_rectangles
    );
    if let Some(t) = &report.timing {
        println!(
            "network {:.1} ms/image, end to end {:.1} ms/image",
            t.network_ms_per_image, t.end_to_end_ms_per_image
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The ids of the images to score: the split's fold's test set, every sample without a split.
fn scored_ids(args: &EvalArgs, dataset: &Dataset) -> anyhow::Result<Vec<String>> {
    Ok(match &args.split {
        Some(split_path) => {
            let split = cfra::dataset::split::Split::read(split_path)?;
            split.check_dataset(dataset)?;
            split.fold(args.fold)?.test.clone()
        }
        None => dataset.samples.iter().map(|s| s.id.clone()).collect(),
    })
}

/// `eval --model`: run the network on the images `ids` names and score it under each of `configs`.
fn run_model(
    args: &EvalArgs,
    model: &std::path::Path,
    dataset: &Dataset,
    ids: &[String],
    configs: &[EvalSettings],
) -> anyhow::Result<Vec<(eval::EvalReport, Vec<eval::ImageResult>)>> {
    let device = args.device.open()?;
    let cfra::loader::Loaded { net, info, .. } =
        super::network::load(model, &args.network, &device)?;
    let predictor = cfra::predictor::Predictor::new(net.as_ref(), &device);
    let cache = match &args.cache {
        Some(path) => {
            let cache = cfra::pipeline::cache::Cache::open(path)?;
            let samples = cfra::predictor::pick(dataset, ids)?;
            let policy = predictor.view_settings(configs[0].protocol);
            cache.check(dataset, &samples, net.input(), &policy)?;
            Some(cache)
        }
        None => None,
    };
    let source = cache
        .as_ref()
        .map_or(cfra::pipeline::Source::Files, cfra::pipeline::Source::Cache);
    let predictor = predictor.with_source(source);
    let mut scored = if configs.len() == 1 {
        vec![predictor.evaluate(dataset, ids, &configs[0], args.batch)?]
    } else {
        predictor.evaluate_protocols(dataset, ids, configs, args.batch)?
    };
    for (report, _) in &mut scored {
        report.model = Some(info.clone());
    }
    Ok(scored)
}
