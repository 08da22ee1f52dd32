//! `cfra bench`: print the speed figures (medians) as a table or JSON.

use cfra::bench;
use cfra::model::{Arch, CfraSettings, Variant};
use cfra::train::TrainSettings;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Folder for generated inputs, kept for the next run (default: a folder of this process's own
    /// under the system's temp dir, removed at the end).
    #[arg(long)]
    scratch: Option<PathBuf>,
    /// Preset whose network speed is measured.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// Variants to time (comma-separated; `all` for the four).
    #[arg(long, default_value = "full")]
    variants: String,
    /// Timed runs of each network figure (after one warm-up).
    #[arg(long, default_value_t = 5, value_parser = super::bounded(cfra::limits::MAX_BENCH_RUNS))]
    runs: usize,
    /// Skip the network timings (data figures and sizes only).
    #[arg(long)]
    no_model: bool,
    /// The network timed: cfra (the variants above), grconvnet (at the preset's input size), ggcnn or
    /// ggcnn2 (at their authors' 300).
    #[arg(long, default_value = "cfra", value_parser = super::flags::arch())]
    arch: Arch,
    /// GR-ConvNet's channel size.
    #[arg(long, default_value_t = cfra::model::grconvnet::DEFAULT_CHANNEL_SIZE, value_parser = super::bounded(cfra::limits::MAX_CHANNELS))]
    channel_size: usize,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
    /// Also time the forward pass and the training step at this batch (the GPU check: 16).
    #[arg(long, value_parser = super::bounded(cfra::limits::MAX_BATCH))]
    batch: Option<usize>,
    /// Also write each network timed as an ONNX file into this folder (`<arch>-<variant>.onnx`, the
    /// same weights), for tools/bench/onnx_speed.py to time in onnxruntime.
    #[arg(long)]
    onnx: Option<PathBuf>,
}

fn variants(list: &str) -> anyhow::Result<Vec<Variant>> {
    if list == "all" {
        return Ok(Variant::ALL.to_vec());
    }
    list.split(',')
        .map(|v| v.trim().parse::<Variant>().map_err(anyhow::Error::msg))
        .collect()
}

/// A usage error for the flags the chosen figures would ignore: every network flag with --no-model,
/// --variants for a network that is not CFRA, --channel-size for one that is not GR-ConvNet.
fn ignored_flags(args: &BenchArgs, matches: &clap::ArgMatches) -> Option<ExitCode> {
    let mut checks: Vec<(&[&str], &str)> = Vec::new();
    if args.no_model {
        let network: &[&str] = &[
            "variants",
            "runs",
            "arch",
            "channel_size",
            "device",
            "batch",
            "onnx",
        ];
        checks.push((network, "times a network: it does nothing with --no-model"));
    }
    if args.arch != Arch::Cfra {
        checks.push((
            &["variants"],
            "names CFRA's variants: it does nothing with another --arch",
        ));
    }
    if args.arch != Arch::GrConvNet {
        checks.push((
            &["channel_size"],
            "is GR-ConvNet's: it does nothing with another --arch",
        ));
    }
    super::flags::refuse_given(matches, &checks)
}

pub fn run(args: BenchArgs, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    if let Some(code) = ignored_flags(&args, matches) {
        return Ok(code);
    }
    // Without --scratch, a folder of this process's own (benches may run side by side), removed after.
    let own_scratch = args.scratch.is_none();
    let scratch = args
        .scratch
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("cfra-bench-{}", std::process::id())));
    // The preset is checked before any timing, also with --no-model.
    CfraSettings::preset(&args.preset).map_err(anyhow::Error::msg)?;
    let device = args.device.open()?;
    let data = bench::data(&scratch);
    if own_scratch {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    let data = data?;
    let mut models = bench::model_sizes(&CfraSettings::paper())?;
    models.extend(bench::model_sizes(&CfraSettings::tiny())?);
    let mut speed = Vec::new();
    let gemm_gflops = (!args.no_model).then(bench::gemm_gflops);
    if !args.no_model {
        let variants = match args.arch {
            Arch::Cfra => variants(&args.variants)?,
            _ => vec![Variant::Full],
        };
        // The network as training would build it (RGB); a GG-CNN at its authors' size.
        let settings = TrainSettings {
            arch: args.arch,
            preset: args.preset.clone(),
            input_size: cfra::model::ggcnn::authors_input_size(args.arch),
            channel_size: args.channel_size,
            ..TrainSettings::default()
        };
        for variant in variants {
            let spec = settings
                .network_settings(variant)
                .map_err(anyhow::Error::msg)?;
            speed.push(bench::model_speed(
                &spec,
                args.runs,
                &device,
                args.batch,
                args.onnx.as_deref(),
            )?);
        }
    }
    if args.json {
        // The fast-CPU issue's keys sit at the top level for the first variant timed.
        let mut top = serde_json::json!({
            "data": data,
            "models": models,
            "speed": speed,
            "machine": bench::machine(),
        });
        if let Some(first) = speed.first() {
            top["threads"] = data.threads.into();
            top["forward_b1_ms"] = first.forward_b1_ms.into();
            top["forward_b8_ms_per_image"] = first.forward_b8_ms_per_image.into();
            top["train_step_b8_s"] = first.train_step_b8_s.into();
            top["decode_score_ms"] = data.decode_score_ms.into();
        }
        if let Some(g) = gemm_gflops {
            top["gemm_gflops"] = g.into();
        }
        super::print_json(&top)?;
    } else {
        print_text(&models, &data, &speed, gemm_gflops);
    }
    Ok(ExitCode::SUCCESS)
}

/// The figures as text lines: the networks' sizes, the machine, the data path, each network's speed.
fn print_text(
    models: &[bench::ModelSize],
    data: &bench::DataBench,
    speed: &[bench::ModelSpeed],
    gemm_gflops: Option<f64>,
) {
    for m in models {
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
    let machine = bench::machine();
    println!(
        "cpu                           {}",
        machine.cpu.as_deref().unwrap_or("unknown")
    );
    println!(
        "cpu_features                  {}",
        machine.features.join(" ")
    );
    println!("kernel_path                   {}", machine.kernel_path);
    println!("threads                       {}", data.threads);
    if let Some(g) = gemm_gflops {
        println!("gemm_gflops (1024^3 sgemm)    {g:.0}");
    }
    println!("decode_score_ms               {:.3}", data.decode_score_ms);
    println!("pcd_depth_ms                  {:.1}", data.pcd_depth_ms);
    println!("pcd_parse_ms                  {:.1}", data.pcd_parse_ms);
    println!(
        "annotation_scan_1000_ms       {:.1}",
        data.annotation_scan_1000_ms
    );
    println!(
        "visualize_grid_ms             {:.1}",
        data.visualize_grid_ms
    );
    println!(
        "input images/s (jacquard rgbd 300)  files {:.1}, cache {:.1}",
        data.input_from_files_per_s, data.input_from_cache_per_s
    );
    for s in speed {
        println!(
            "{} {} {} {}x{} on {}: forward_b1_ms {:.1}, forward_b8_ms_per_image {:.1}, train_step_b8_s {:.2}",
            s.arch, s.preset, s.variant, s.input_size, s.input_size, s.device, s.forward_b1_ms,
            s.forward_b8_ms_per_image, s.train_step_b8_s
        );
        if let (Some(b), Some(f), Some(t)) =
            (s.batch, s.forward_batch_ms_per_image, s.train_step_batch_s)
        {
            println!("  batch {b}: forward_ms_per_image {f:.2}, train_step_s {t:.3}");
        }
    }
}
