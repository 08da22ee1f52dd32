//! `cfra split`: write a split file.

use anyhow::Context;
use cfra::dataset::official;
use cfra::dataset::split::{self, SplitMode, SplitSettings};
use cfra::dataset::Dataset;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct SplitArgs {
    #[arg(long)]
    dataset: PathBuf,
    #[command(flatten)]
    format: super::flags::ReadingArgs,
    /// image-wise (the reference's shuffled split), sequential (the reference's "object-wise": file
    /// order), object-wise (grouped by object id) or official (the dataset's own lists: OCID-grasp,
    /// Grasp-Anything with --lists, VMRD, GraspNet's seen / similar / novel folds).
    #[arg(long)]
    mode: SplitMode,
    /// --mode official on Grasp-Anything: the folder of the authors' seen.obj and unseen.obj.
    #[arg(long)]
    lists: Option<PathBuf>,
    #[arg(long, default_value_t = 1, value_parser = super::bounded(cfra::limits::MAX_FOLDS))]
    folds: usize,
    #[arg(long, default_value_t = 123)]
    seed: u32,
    #[arg(long, default_value_t = 0.1)]
    test_fraction: f64,
    /// Carve a validation set of this fraction from each fold's train set.
    #[arg(long)]
    val_fraction: Option<f64>,
    /// image,object CSV for layouts without object ids (default: objects.csv or z.txt in the dataset).
    #[arg(long)]
    objects: Option<PathBuf>,
    #[arg(short = 'o', long)]
    output: PathBuf,
}

pub fn run(args: SplitArgs) -> anyhow::Result<ExitCode> {
    if args.objects.is_some() && args.mode != SplitMode::ObjectWise {
        let why = "--objects only applies to --mode object-wise (the other modes split samples)";
        return Ok(super::flags::usage_error(why));
    }
    if args.lists.is_some() && args.mode != SplitMode::Official {
        return Ok(super::flags::usage_error(
            "--lists only applies to --mode official (Grasp-Anything's seen / unseen lists)",
        ));
    }
    let mut inputs = vec![("--dataset", args.dataset.as_path())];
    if let Some(objects) = &args.objects {
        inputs.push(("--objects", objects.as_path()));
    }
    cfra::output::check_not_input(("-o", &args.output), &inputs)?;
    let dataset = Dataset::open(&args.dataset, args.format.reading())
        .with_context(|| format!("cannot read the dataset {}", args.dataset.display()))?;
    let cfg = SplitSettings {
        mode: args.mode,
        folds: args.folds,
        seed: args.seed,
        test_fraction: args.test_fraction,
        val_fraction: args.val_fraction,
    };
    let split = if args.mode == SplitMode::Official {
        let (split, counts) =
            official::official_split(&dataset, args.lists.as_deref(), args.val_fraction)?;
        if counts.unknown + counts.unlisted > 0 {
            println!(
                "{} list entries name no sample of the dataset (left out); {} samples are in no list",
                counts.unknown, counts.unlisted
            );
        }
        split
    } else {
        split::split_dataset(&dataset, args.objects.as_deref(), &cfg)?
    };
    split.write(&args.output)?;
    for (f, fold) in split.folds.iter().enumerate() {
        println!(
            "fold {f}: {} train, {} val, {} test",
            fold.train.len(),
            fold.val.len(),
            fold.test.len()
        );
    }
    println!(
        "{} samples, dataset {}, written to {}",
        dataset.samples.len(),
        split.dataset,
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}
