//! `cfra dataset examples`: training examples written out as `cfra train` builds them for one epoch
//! (the network-ready inputs and the four target maps, augmented from the seed, the epoch and the
//! sample), to see what a network is taught and to check other loaders against (Python's
//! `cfra.torch.GraspDataset` gives the same bytes).

use anyhow::Context;
use cfra::dataset::split::Split;
use cfra::dataset::Dataset;
use cfra::input::Input;
use cfra::model::Arch;
use cfra::protocol::Protocol;
use cfra::train::examples::TrainingExamples;
use cfra::train::TrainSettings;
use std::path::PathBuf;
use std::process::ExitCode;

/// The most examples one file holds.
const MAX_COUNT: usize = 4096;

#[derive(Debug, clap::Args)]
pub struct ExamplesArgs {
    dir: PathBuf,
    /// The split file (`cfra split`).
    #[arg(long)]
    split: PathBuf,
    /// The split's fold.
    #[arg(long, default_value_t = 0)]
    fold: usize,
    /// train, val or test: whose ids, in the split's order.
    #[arg(long, default_value = "train")]
    part: String,
    /// The network the examples are for (its view, normalisation and width target; not its layers):
    /// cfra, grconvnet, ggcnn or ggcnn2.
    #[arg(long, default_value_t = TrainSettings::default().arch, value_parser = super::flags::arch())]
    arch: Arch,
    /// CFRA's size: paper or tiny (its input size).
    #[arg(long, default_value_t = TrainSettings::default().preset)]
    preset: String,
    /// Network input size (default: the preset's).
    #[arg(long)]
    input_size: Option<usize>,
    /// rgb, depth or rgbd.
    #[arg(long, default_value_t = TrainSettings::default().input)]
    input: Input,
    /// The protocol: grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd or strict: its view and
    /// width target.
    #[arg(long, default_value = "grconvnet")]
    protocol: Protocol,
    /// The run's seed.
    #[arg(long, default_value_t = TrainSettings::default().seed)]
    seed: u64,
    /// The epoch the augmentation is drawn for (0 is the first; `cfra train --batches-per-epoch` runs
    /// several passes an epoch, `--pass` names one).
    #[arg(long, default_value_t = 0)]
    epoch: usize,
    /// The pass within the epoch.
    #[arg(long, default_value_t = 0)]
    pass: usize,
    /// Without the training augmentation (zoom and quarter turns).
    #[arg(long)]
    no_augment: bool,
    /// The first example: its place in the part, in the split's order.
    #[arg(long, default_value_t = 0)]
    start: usize,
    /// How many examples (at most 4096).
    #[arg(long, default_value_t = 16, value_parser = super::bounded(MAX_COUNT))]
    count: usize,
    /// The .npz to write: `x` (N, C, S, S) and `target` (N, 4, S, S: q, cos, sin, width), float32.
    #[command(flatten)]
    out: super::flags::OutputArgs,
    /// Print the ids and settings as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ExamplesArgs) -> anyhow::Result<ExitCode> {
    let output = &args.out.output;
    cfra::output::check_not_input(("-o", output), &[("DIR", &args.dir)])?;
    if output.exists() && !args.out.overwrite {
        anyhow::bail!(
            "{} exists (give --overwrite to replace it)",
            output.display()
        );
    }
    let dataset = Dataset::open(&args.dir, cfra::dataset::FormatChoice::Auto)
        .with_context(|| format!("{} is not a readable dataset", args.dir.display()))?;
    let split = Split::read(&args.split)?;
    let fold = split.folds.get(args.fold).with_context(|| {
        format!(
            "--fold {}: {} has {} fold(s)",
            args.fold,
            args.split.display(),
            split.folds.len()
        )
    })?;
    let ids = match args.part.as_str() {
        "train" => &fold.train,
        "val" => &fold.val,
        "test" => &fold.test,
        other => anyhow::bail!("--part {other}: expected train, val or test"),
    };
    let settings = TrainSettings {
        arch: args.arch,
        preset: args.preset.clone(),
        input_size: args.input_size,
        input: args.input,
        seed: args.seed,
        augment: !args.no_augment,
        ..TrainSettings::default()
    };
    let set = TrainingExamples::new(&dataset, ids, &settings, args.protocol)?;
    let end = (args.start + args.count).min(set.len());
    if args.start >= end {
        anyhow::bail!(
            "--start {}: the {} part has {} sample(s)",
            args.start,
            args.part,
            set.len()
        );
    }
    let examples = (args.start..end)
        .map(|i| set.example(i, args.epoch, args.pass))
        .collect::<cfra::Result<Vec<_>>>()?;
    let (n, c, s) = (examples.len(), args.input.channels(), examples[0].view.size);
    let (x, target) = cfra::pipeline::stacked(&examples);
    cfra::npz::write_npz(
        output,
        &[("x", &[n, c, s, s], &x), ("target", &[n, 4, s, s], &target)],
    )?;
    let ids: Vec<&str> = examples.iter().map(|e| e.id.as_str()).collect();
    if args.json {
        super::print_json(&serde_json::json!({
            "output": output, "ids": ids, "size": s, "channels": c,
            "target_width": set.view_settings().target_width, "network": set.network(),
        }))?;
    } else {
        println!(
            "{}: {n} example(s) of {} at {s}x{s}, epoch {}",
            output.display(),
            args.input,
            args.epoch
        );
    }
    Ok(ExitCode::SUCCESS)
}
