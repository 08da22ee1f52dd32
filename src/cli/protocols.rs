//! `cfra protocols`: every protocol's choices, as a table or as JSON.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct ProtocolsArgs {
    /// Print the choices as one JSON array.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ProtocolsArgs) -> anyhow::Result<ExitCode> {
    let all = cfra::protocol::choices::all();
    if args.json {
        super::print_json(&all)?;
        return Ok(ExitCode::SUCCESS);
    }
    for c in &all {
        let alias = if c.aliases.is_empty() {
            String::new()
        } else {
            format!(" (alias {})", c.aliases.join(", "))
        };
        println!("{}{alias}: {}", c.name, c.pipeline);
        println!(
            "  peaks: min_distance {}, threshold_abs {}; blur Q {} / angle {} / width {}, {}",
            c.peak_min_distance,
            c.peak_threshold_abs,
            c.q_sigma,
            c.angle_sigma,
            c.width_sigma,
            c.angle_order
        );
        println!(
            "  width: decoded x {}; trained on {}",
            c.width_scale, c.width_target
        );
        println!("  crop: {}; window: {}", c.crop, c.window);
        println!(
            "  truths: {}; Jacquard frame: {}",
            c.truth_corners, c.jacquard_frame
        );
        println!(
            "  match: IoU ({:?}) > {}, angle {} ({} deg), top-{}, {}",
            c.iou, c.iou_threshold, c.angle_test, c.angle_threshold_deg, c.top_k, c.truths_counted
        );
        println!("  epochs: {}", c.epoch_selection);
        for s in &c.sources {
            println!(
                "  source: {} ({} {} @ {})",
                s.choice, s.repository, s.file, s.commit
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
