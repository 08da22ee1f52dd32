//! `cfra train`: train (or resume) a network (CFRA or GR-ConvNet) on a dataset split.

use cfra::model::{Arch, FrLayout, Variant};

use cfra::input::Input;
use cfra::protocol::Protocol;
use cfra::train::{self, RunSettings, TrainSettings};
use std::path::PathBuf;
use std::process::ExitCode;

/// The training settings `cfra train` and `cfra ablate` share.
#[derive(Debug, clap::Args)]
pub struct TrainOptions {
    /// The network: cfra or grconvnet (GR-ConvNet, its authors' version 3).
    #[arg(long, default_value_t = TrainSettings::default().arch, value_parser = super::flags::arch())]
    pub arch: Arch,
    /// CFRA's size: paper or tiny.
    #[arg(long, default_value_t = TrainSettings::default().preset)]
    pub preset: String,
    /// Network input size (default: the preset's; 300 for Jacquard in the paper).
    #[arg(long)]
    pub input_size: Option<usize>,
    /// rgb, depth or rgbd.
    #[arg(long, default_value_t = TrainSettings::default().input)]
    pub input: Input,
    #[arg(long, default_value_t = TrainSettings::default().epochs, value_parser = super::bounded(cfra::limits::MAX_EPOCHS))]
    pub epochs: usize,
    #[arg(long, default_value_t = TrainSettings::default().batch, value_parser = super::bounded(cfra::limits::MAX_BATCH))]
    pub batch: usize,
    #[arg(long, default_value_t = TrainSettings::default().lr)]
    pub lr: f64,
    #[arg(long, default_value_t = TrainSettings::default().seed)]
    pub seed: u64,
    /// Turn off the training augmentation (zoom and quarter turns).
    #[arg(long)]
    pub no_augment: bool,
    /// Decay the learning rate as a half cosine to 0 over the run (default: constant, as the paper).
    #[arg(long)]
    pub cosine: bool,
    /// An epoch of N batches drawn as the GR-ConvNet / GG-CNN scripts draw them (N - 1 optimiser steps,
    /// passes over the train set reshuffled); default: one pass over the train set.
    #[arg(long, value_name = "N")]
    pub batches_per_epoch: Option<usize>,
    /// The FR branches: eq5 (the paper's Eq. 5, the presets' default) or separable-pair (the first
    /// releases' layout).
    #[arg(long)]
    pub fr_layout: Option<FrLayout>,
    /// GR-ConvNet's channel size (its authors train 32; their published Cornell RGB-D weights have 16).
    #[arg(long, default_value_t = TrainSettings::default().channel_size, value_parser = super::bounded(cfra::limits::MAX_CHANNELS))]
    pub channel_size: usize,
    /// GR-ConvNet's dropout probability before each head in training (its authors': 0.1).
    #[arg(long, default_value_t = TrainSettings::default().dropout)]
    pub dropout: f64,
}

impl TrainOptions {
    /// A usage error for the flags of one architecture given for another: GR-ConvNet's channel size
    /// and dropout, CFRA's FR layout.
    pub fn ignored_flags(&self, matches: &clap::ArgMatches) -> Option<ExitCode> {
        let mut checks: Vec<(&[&str], &str)> = Vec::new();
        if self.arch != Arch::GrConvNet {
            checks.push((
                &["channel_size", "dropout"],
                "is GR-ConvNet's: give --arch grconvnet",
            ));
        }
        if self.arch != Arch::Cfra {
            checks.push((
                &["fr_layout"],
                "is CFRA's: it does nothing with another --arch",
            ));
        }
        super::flags::refuse_given(matches, &checks)
    }

    /// The settings the flags give (`TrainSettings`, whose defaults the flags show), checked.
    pub fn settings(&self) -> anyhow::Result<TrainSettings> {
        let settings = TrainSettings {
            arch: self.arch,
            preset: self.preset.clone(),
            input_size: self.input_size,
            input: self.input,
            epochs: self.epochs,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            cosine: self.cosine,
            augment: !self.no_augment,
            batches_per_epoch: self.batches_per_epoch,
            fr_layout: self.fr_layout,
            channel_size: self.channel_size,
            dropout: self.dropout,
        };
        settings
            .network_settings(Variant::Full)
            .map_err(anyhow::Error::msg)?;
        Ok(settings)
    }
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    #[arg(long)]
    dataset: PathBuf,
    #[arg(long)]
    split: PathBuf,
    #[arg(long, default_value_t = 0)]
    fold: usize,
    #[command(flatten)]
    options: TrainOptions,
    /// full, no-cf, no-fr or no-ra.
    #[arg(long, default_value = "full")]
    variant: Variant,
    /// The protocol: grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd or strict (`cfra
    /// protocols`): its view, width target and epoch selection; strict selects on the split's val set,
    /// the others on the test set as the reference does.
    #[arg(long, default_value = "grconvnet")]
    protocol: Protocol,
    #[command(flatten)]
    out: super::flags::OutputArgs,
    /// Continue from RUN_DIR/last (refused when a setting that decides the trajectory differs).
    #[arg(long, conflicts_with = "overwrite")]
    resume: bool,
    /// Stop after this many epochs (the run can be resumed).
    #[arg(long)]
    stop_after: Option<usize>,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
    /// Read the examples from an input cache (`cfra dataset cache`) instead of decoding the pictures
    /// (needs --no-augment: a cache holds unaugmented views).
    #[arg(long)]
    cache: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: TrainArgs, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    if let Some(code) = args.options.ignored_flags(matches) {
        return Ok(code);
    }
    cfra::output::check_not_input(
        ("-o", &args.out.output),
        &[("--dataset", &args.dataset), ("--split", &args.split)],
    )?;
    let settings = args.options.settings()?;
    let cfg = RunSettings {
        dataset: args.dataset,
        split: args.split,
        fold: args.fold,
        config: settings.network().map_err(anyhow::Error::msg)?,
        settings,
        variant: args.variant,
        protocol: args.protocol,
        out: args.out.output.clone(),
        resume: args.resume,
        overwrite: args.out.overwrite,
        stop_after: args.stop_after,
        cache: args.cache,
    };
    let device = args.device.open()?;
    let summary = train::train(&cfg, &device, &super::progress::Bars::default())?;
    if args.json {
        super::print_json(&summary)?;
    } else {
        println!(
            "{}: {} epochs ({} optimiser steps, {} images), final loss {:.4}, best {} accuracy {:.1}% at epoch {}, {} parameters, {:.0}s",
            args.out.output.display(),
            summary.epochs,
            summary.steps,
            summary.images_seen,
            summary.final_loss,
            summary.val_set,
            100.0 * summary.best_val_accuracy,
            summary.best_epoch,
            summary.parameters,
            summary.seconds
        );
        let s = &summary.selections;
        let show = |rule: &str, pick: &Option<cfra::train::Selected>| match pick {
            Some(p) => format!("{rule} epoch {} ({:.1}%)", p.epoch, 100.0 * p.test_accuracy),
            None => format!("{rule}: no val fold (make the split with --val-fraction)"),
        };
        println!(
            "test accuracy by selection: {}, {}, {}",
            show("test-selected", &s.test),
            show("val-selected", &s.val),
            show("last", &s.last)
        );
    }
    Ok(ExitCode::SUCCESS)
}
