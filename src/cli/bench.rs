//! `cfra bench`: print the speed figures (medians) as a table or JSON.

use cfra::bench;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Folder for generated inputs (default: a folder under the system's temp dir).
    #[arg(long)]
    scratch: Option<PathBuf>,
}

pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let scratch = args
        .scratch
        .unwrap_or_else(|| std::env::temp_dir().join("cfra-bench"));
    let data = bench::data(&scratch)?;
    let mut models = bench::model_sizes(&cfra::model::Config::paper())?;
    models.extend(bench::model_sizes(&cfra::model::Config::tiny())?);
    if args.json {
        super::print_json(&serde_json::json!({ "data": data, "models": models }))?;
    } else {
        for m in &models {
            println!(
                "{:>5} {:<6} {}x{}: {} parameters, {:.3} GMAC forward",
                m.preset,
                m.variant,
                m.input_size,
                m.input_size,
                m.parameters,
                m.forward_macs as f64 / 1e9
            );
        }
        println!("threads                       {}", data.threads);
        println!("decode_score_ms               {:.3}", data.decode_score_ms);
        println!("pcd_depth_ms                  {:.1}", data.pcd_depth_ms);
        println!("pcd_parse_ms                  {:.1}", data.pcd_parse_ms);
        println!(
            "annotation_scan_1000_ms       {:.1}",
            data.annotation_scan_1000_ms
        );
    }
    Ok(ExitCode::SUCCESS)
}
