//! `cfra train`: train (or resume) CFRA on a dataset split.

use cfra::model::{Config, Input, Variant};
use cfra::train::{self, TrainConfig};
use cfra::Protocol;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    #[arg(long)]
    dataset: PathBuf,
    #[arg(long)]
    split: PathBuf,
    #[arg(long, default_value_t = 0)]
    fold: usize,
    /// paper or tiny.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// Network input size (default: the preset's; 300 for Jacquard in the paper).
    #[arg(long)]
    input_size: Option<usize>,
    /// full, no-cf, no-fr or no-ra.
    #[arg(long, default_value = "full")]
    variant: Variant,
    /// rgb, depth or rgbd.
    #[arg(long, default_value = "rgb")]
    input: Input,
    #[arg(long, default_value_t = 50)]
    epochs: usize,
    #[arg(long, default_value_t = 8)]
    batch: usize,
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// compat (select epochs on the test set, as the reference) or strict (on the val set).
    #[arg(long, default_value = "compat")]
    protocol: Protocol,
    /// Turn off the training augmentation (zoom and quarter turns).
    #[arg(long)]
    no_augment: bool,
    /// Decay the learning rate as a half cosine to 0 over the run (default: constant, as the paper).
    #[arg(long)]
    cosine: bool,
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Continue from RUN_DIR/last.
    #[arg(long)]
    resume: bool,
    /// Stop after this many epochs (the run can be resumed).
    #[arg(long)]
    stop_after: Option<usize>,
    /// cpu or cuda (cuda needs the `cuda` feature).
    #[arg(long, default_value = "cpu")]
    device: String,
    #[arg(long)]
    json: bool,
}

pub fn run(args: TrainArgs) -> anyhow::Result<ExitCode> {
    let mut config = Config::preset(&args.preset).map_err(anyhow::Error::msg)?;
    if let Some(s) = args.input_size {
        config.input_size = s;
    }
    let cfg = TrainConfig {
        dataset: args.dataset,
        split: args.split,
        fold: args.fold,
        config,
        variant: args.variant,
        input: args.input,
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        seed: args.seed,
        protocol: args.protocol,
        out: args.output.clone(),
        resume: args.resume,
        augment: !args.no_augment,
        cosine: args.cosine,
        stop_after: args.stop_after,
    };
    let device = super::device(&args.device)?;
    let summary = train::train(&cfg, &device)?;
    if args.json {
        super::print_json(&summary)?;
    } else {
        println!(
            "{}: {} epochs, final loss {:.4}, best {} accuracy {:.1}% at epoch {}, {} parameters, {:.0}s",
            args.output.display(),
            summary.epochs,
            summary.final_loss,
            summary.val_set,
            100.0 * summary.best_val_accuracy,
            summary.best_epoch,
            summary.parameters,
            summary.seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}
