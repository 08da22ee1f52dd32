//! `cfra grasps`: decode an npz of network maps into grasps, best first.

use anyhow::Context;
use cfra::decode;
use cfra::protocol::Protocol;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct GraspsArgs {
    /// npz with arrays q, cos, sin, width (HxW, 1xHxW or 1x1xHxW; float32 or float64).
    #[arg(long)]
    maps: PathBuf,
    /// How many grasps at most.
    #[arg(long, default_value_t = 1, value_parser = super::bounded(cfra::limits::MAX_TOP_K))]
    top_k: usize,
    /// The protocol whose decoding is used: grconvnet (alias compat), grconvnet-0.2, ggcnn, exact, rgd
    /// or strict (`cfra protocols`; strict blurs cos and sin, the others the angle map, and grconvnet-0.2
    /// finds peaks at min_distance 10, threshold 0.02).
    #[arg(long, default_value = "grconvnet")]
    protocol: Protocol,
    /// Print a JSON array of {x, y, angle, width, height, quality}.
    #[arg(long)]
    json: bool,
}

pub fn run(args: GraspsArgs) -> anyhow::Result<ExitCode> {
    let maps = cfra::npz::load_maps(&args.maps).context("cannot read the maps")?;
    let grasps = decode::decode(&maps, &args.protocol.decode(), args.top_k);
    if args.json {
        super::print_json(&grasps)?;
    } else {
        println!(
            "{}: {}x{} maps, {} protocol, {} grasp(s)",
            args.maps.display(),
            maps.height,
            maps.width,
            args.protocol,
            grasps.len()
        );
        super::print_grasps(&grasps);
    }
    Ok(ExitCode::SUCCESS)
}
