//! `cfra synth`: generate a synthetic dataset in one of the datasets' layouts.

use cfra::dataset::synth::{self, Layout, SynthSettings};
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// cornell, jacquard, ocid, grasp-anything, vmrd or graspnet (each dataset's tree and file formats).
    #[arg(long)]
    layout: Layout,
    #[command(flatten)]
    out: super::flags::OutputArgs,
    /// Images to make: at most 100,000, or 2,000,000 with --annotations-only.
    #[arg(long, default_value_t = 40, value_parser = super::bounded(cfra::limits::MAX_SYNTH_ANNOTATIONS))]
    images: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Cornell: skip writing the point clouds (about 9 MB each); depth images are written either way.
    #[arg(long)]
    no_point_clouds: bool,
    /// Write the annotation files only (no images, depth or point clouds): for metric experiments.
    #[arg(long)]
    annotations_only: bool,
    #[arg(long)]
    json: bool,
}

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    if args.no_point_clouds && (args.layout != Layout::Cornell || args.annotations_only) {
        return Ok(super::flags::usage_error(
            "--no-point-clouds only applies to --layout cornell without --annotations-only \
             (nothing else writes point clouds)",
        ));
    }
    let cfg = SynthSettings {
        layout: args.layout,
        images: args.images,
        seed: args.seed,
        point_clouds: !args.no_point_clouds,
        annotations_only: args.annotations_only,
    };
    let summary = synth::generate_into(
        &args.out.output,
        &cfg,
        args.out.overwrite,
        &super::progress::Bars::default(),
    )?;
    if args.json {
        super::print_json(&summary)?;
    } else {
        println!(
            "{}: {} {} images of {} objects, {} positive and {} negative grasps",
            args.out.output.display(),
            summary.images,
            summary.layout.name(),
            summary.objects,
            summary.positive,
            summary.negative
        );
    }
    Ok(ExitCode::SUCCESS)
}
