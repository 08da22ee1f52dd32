//! `cfra visualize`: panels and grids of rectangles and maps, a comparison of models, training curves.

use anyhow::{bail, Context};
use cfra::dataset::{Dataset, Sample};
use cfra::protocol::Protocol;
use cfra::visualize::{self, sources, ImageView};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct VisualizeArgs {
    /// Dataset folder (not needed with --run).
    #[arg(long, required_unless_present = "run")]
    dataset: Option<PathBuf>,
    /// Predictions CSV (image,x,y,angle,width,height,quality): the rectangle row only.
    #[arg(long, conflicts_with_all = ["maps", "model"])]
    predictions: Option<PathBuf>,
    /// Maps npz files as `cfra predict --maps` writes them, each named <image id>.npz.
    #[arg(long, num_args = 1.., conflicts_with = "model")]
    maps: Vec<PathBuf>,
    /// Trained models (run folders or checkpoints, or GR-ConvNet weights with --arch grconvnet); two or
    /// more also give compare.png.
    #[arg(long, num_args = 1..)]
    model: Vec<PathBuf>,
    #[command(flatten)]
    network: super::network::NetworkArgs,
    /// A training run folder: draw its log as curves.png.
    #[arg(long)]
    run: Option<PathBuf>,
    /// Image ids (comma-separated).
    #[arg(long, value_delimiter = ',')]
    images: Vec<String>,
    /// Take the images from this split's test set.
    #[arg(long)]
    split: Option<PathBuf>,
    /// The split's fold whose test images are drawn.
    #[arg(long, default_value_t = 0, requires = "split")]
    fold: usize,
    /// How many images (from the split's test set, or the dataset's first).
    #[arg(long, default_value_t = 8, value_parser = super::bounded(cfra::limits::MAX_PANELS))]
    count: usize,
    /// Predicted rectangles drawn (and scored) per image.
    #[arg(long, default_value_t = 1, value_parser = super::bounded(cfra::limits::MAX_TOP_K))]
    top_k: usize,
    /// The protocol: grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd or strict (`cfra
    /// protocols`): the view, the decoding and the metric.
    #[arg(long, default_value = "grconvnet")]
    protocol: Protocol,
    #[command(flatten)]
    format: super::flags::ReadingArgs,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
    #[command(flatten)]
    out: super::flags::OutputArgs,
}

fn chosen<'a>(args: &VisualizeArgs, dataset: &'a Dataset) -> anyhow::Result<Vec<&'a Sample>> {
    let ids: Vec<String> = if !args.images.is_empty() {
        args.images.clone()
    } else if let Some(split) = &args.split {
        let split = cfra::dataset::split::Split::read(split)?;
        split.fold(args.fold)?.test.clone()
    } else if !args.maps.is_empty() {
        args.maps.iter().map(|p| stem(p)).collect()
    } else {
        let drawable = dataset.samples.iter().filter(|s| s.rgb.is_some());
        drawable.map(|s| s.id.clone()).collect()
    };
    let ids: Vec<String> = if args.images.is_empty() {
        ids.into_iter().take(args.count).collect()
    } else {
        ids
    };
    let picked = cfra::predictor::pick(dataset, &ids)?;
    let (with, without): (Vec<&Sample>, Vec<&Sample>) =
        picked.into_iter().partition(|s| s.rgb.is_some());
    if !without.is_empty() {
        let names: Vec<&str> = without.iter().map(|s| s.id.as_str()).collect();
        eprintln!(
            "skipped {} images without an RGB image: {}",
            names.len(),
            names.join(", ")
        );
    }
    if with.is_empty() {
        bail!("none of the chosen images has an RGB image to draw on");
    }
    Ok(with)
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A model's name in pictures: its run folder's name, or the checkpoint's file stem.
fn model_name(p: &Path) -> String {
    if p.is_dir() {
        p.file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    } else {
        stem(p)
    }
}

fn write_views(dir: &Path, views: &[ImageView], written: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for v in views {
        let path = dir.join(format!("{}.png", v.id));
        visualize::save_png(&path, &visualize::panel(v))?;
        written.push(path);
    }
    let path = dir.join("grid.png");
    visualize::save_png(&path, &visualize::grid(views))?;
    written.push(path);
    Ok(())
}

/// A usage error for each flag the chosen mode would ignore: the network's flags without `--model`,
/// the picking and drawing flags without `--dataset` (a run's curves alone), `--split` and `--count`
/// beside `--images` (which names the images itself).
fn ignored_flags(args: &VisualizeArgs, matches: &clap::ArgMatches) -> Option<ExitCode> {
    let mut checks: Vec<(&[&str], &str)> = Vec::new();
    if args.model.is_empty() {
        checks.push((
            &["device", "arch", "input", "input_size"],
            "only applies with --model",
        ));
    }
    if args.dataset.is_none() {
        let drawing: &[&str] = &[
            "images",
            "split",
            "count",
            "top_k",
            "protocol",
            "format",
            "min_score",
        ];
        checks.push((
            drawing,
            "only applies with --dataset (--run alone draws curves)",
        ));
    }
    if !args.images.is_empty() {
        checks.push((
            &["split", "count"],
            "does nothing with --images, which names the images",
        ));
    }
    super::flags::refuse_given(matches, &checks)
}

pub fn run(args: VisualizeArgs, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    if let Some(code) = ignored_flags(&args, matches) {
        return Ok(code);
    }
    let mut written = Vec::new();
    cfra::output::claim(&args.out.output, "visualize", args.out.overwrite)?;
    if let Some(run) = &args.run {
        let log = cfra::train::read_log(&run.join("log.csv"))?;
        if log.is_empty() {
            bail!(
                "{}: the log has no epochs yet",
                run.join("log.csv").display()
            );
        }
        let path = args.out.output.join("curves.png");
        visualize::save_png(&path, &visualize::curves(&log))?;
        written.push(path);
    }
    if let Some(root) = &args.dataset {
        let dataset = Dataset::open(root, args.format.reading())
            .with_context(|| format!("cannot read the dataset {}", root.display()))?;
        let samples = chosen(&args, &dataset)?;
        if let Some(csv) = &args.predictions {
            let predictions = cfra::eval::read_predictions(csv)?;
            let views = sources::from_predictions(
                &dataset,
                &samples,
                &predictions,
                args.protocol,
                args.top_k,
            )?;
            write_views(&args.out.output, &views, &mut written)?;
        } else if !args.maps.is_empty() {
            let mut maps = BTreeMap::new();
            for p in &args.maps {
                maps.insert(stem(p), cfra::npz::load_maps(p)?);
            }
            let views = sources::from_maps(&dataset, &samples, &maps, args.protocol, args.top_k)?;
            write_views(&args.out.output, &views, &mut written)?;
        } else if !args.model.is_empty() {
            let device = args.device.open()?;
            let mut models = Vec::new();
            for m in &args.model {
                let cfra::loader::Loaded { net, info, .. } =
                    super::network::load(m, &args.network, &device)
                        .with_context(|| format!("cannot load the model {}", m.display()))?;
                let views = sources::from_model(
                    &dataset,
                    &samples,
                    net.as_ref(),
                    args.protocol,
                    args.top_k,
                    &device,
                )?;
                let dir = if args.model.len() == 1 {
                    args.out.output.clone()
                } else {
                    args.out.output.join(model_name(m))
                };
                write_views(&dir, &views, &mut written)?;
                let arch = info
                    .arch
                    .parse::<cfra::model::Arch>()
                    .map_or("?", |a| a.title());
                models.push((format!("{arch} {}", model_name(m)), views));
            }
            if models.len() > 1 {
                let path = args.out.output.join("compare.png");
                visualize::save_png(&path, &visualize::comparison(&models))?;
                written.push(path);
            }
        } else {
            bail!("give --predictions, --maps or --model (or --run for training curves)");
        }
    }
    for p in &written {
        println!("{}", p.display());
    }
    eprintln!(
        "{} pictures written to {}",
        written.len(),
        args.out.output.display()
    );
    Ok(ExitCode::SUCCESS)
}
