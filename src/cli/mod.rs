//! Command-line parsing: one file a subcommand, each turning its flags into the library's settings; the
//! flags several commands share are clap groups written once (`flags`, `network`).

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod bench;
mod dataset;
mod eval;
mod examples;
mod export;
mod flags;
mod grasps;
mod import;
mod maps;
mod network;
mod predict;
mod progress;
mod protocols;
mod reproduce;
mod split;
mod synth;
mod train;
mod visualize;

/// Planar robotic grasp detection toolkit: datasets, splits, the rectangle metric and the CFRA network.
#[derive(Debug, Parser)]
#[command(name = "cfra", version = concat!(env!("CARGO_PKG_VERSION"), " ", env!("CFRA_GIT_COMMIT")), about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Score predictions (CSV) against a dataset's truth rectangles.
    Eval(eval::EvalArgs),
    /// Decode network output maps (npz) into grasps.
    Grasps(grasps::GraspsArgs),
    /// List every evaluation protocol's choices, with their sources.
    Protocols(protocols::ProtocolsArgs),
    /// A PyTorch checkpoint (zip or legacy format) to safetensors, read without running it
    /// (--overwrite replaces the output file).
    Import(import::ImportArgs),
    /// A network's raw maps of a prepared input (npz), for comparing implementations (--overwrite
    /// replaces the output file).
    Maps(maps::MapsArgs),
    /// Check a dataset, or make Cornell depth images from point clouds.
    Dataset(dataset::DatasetArgs),
    /// Make image-wise, sequential or object-wise splits.
    Split(split::SplitArgs),
    /// Generate a synthetic dataset in one of the layouts cfra reads (--overwrite: into a non-empty folder
    /// that is not an earlier `cfra synth` output; files of the same names are replaced, nothing else is
    /// removed).
    Synth(synth::SynthArgs),
    /// Train CFRA (or a variant, or a baseline) on a split (--overwrite: start again in a folder that
    /// holds a run; its run files, best.*, last.* and log.csv, are removed).
    Train(train::TrainArgs),
    /// Grasps for one image from a trained model.
    Predict(predict::PredictArgs),
    /// A network as an ONNX file that onnxruntime and TensorRT run (--overwrite replaces the output
    /// file).
    Export(export::ExportArgs),
    /// Measure speed: medians of repeated runs.
    Bench(bench::BenchArgs),
    /// Draw rectangles and Q / angle / width maps, model comparisons and training curves (--overwrite:
    /// into a non-empty folder that is not an earlier `cfra visualize` output).
    Visualize(visualize::VisualizeArgs),
    /// Train and evaluate the four variants on one split: Table III (--overwrite: into a non-empty folder
    /// that is not an earlier `cfra ablate` output).
    Ablate(reproduce::AblateArgs),
    /// The paper's Tables I-III from a configuration (or --quick, on generated data) (--overwrite: into a
    /// non-empty folder that is not an earlier reproduction, and generated data may replace a folder in
    /// its way, OUT_DIR/data/<name>).
    Reproduce(reproduce::ReproduceArgs),
}

/// Runs the command; `matches` is what clap parsed, for the commands that ask which flags were given
/// (`flags::given`).
pub fn run(cli: Cli, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
    let sub = matches
        .subcommand()
        .map_or(matches, |(_, sub_matches)| sub_matches);
    // Commands that train stop at a safe point on Ctrl-C; every other command keeps its default action
    // (its writes are atomic, so a plain interrupt loses nothing).
    if matches!(
        cli.command,
        Command::Train(_) | Command::Ablate(_) | Command::Reproduce(_)
    ) {
        cfra::interrupt::install();
    }
    match cli.command {
        Command::Eval(args) => eval::run(args, sub),
        Command::Grasps(args) => grasps::run(args),
        Command::Protocols(args) => protocols::run(args),
        Command::Import(args) => import::run(args),
        Command::Maps(args) => maps::run(args),
        Command::Dataset(args) => dataset::run(args),
        Command::Split(args) => split::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Bench(args) => bench::run(args, sub),
        Command::Train(args) => train::run(args, sub),
        Command::Predict(args) => predict::run(args),
        Command::Export(args) => export::run(args),
        Command::Visualize(args) => visualize::run(args, sub),
        Command::Ablate(args) => reproduce::ablate(args, sub),
        Command::Reproduce(args) => reproduce::run(args),
    }
}

/// A count flag's parser: `1..=max` (the limits of `cfra::limits`), so a value past it is a usage error
/// naming the flag (exit code 2) instead of an allocation that cannot succeed.
pub fn bounded(max: usize) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(1..=max as u64)
}

/// The command line that continues an interrupted run: this one, with `--resume` for `train` and
/// without `--overwrite` (the output is this command's own by now).
pub fn resume_command() -> String {
    let mut args: Vec<String> = std::env::args().filter(|a| a != "--overwrite").collect();
    if args.get(1).is_some_and(|c| c == "train") && !args.iter().any(|a| a == "--resume") {
        args.push("--resume".into());
    }
    args.iter()
        .map(|a| {
            if a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./=:,".contains(c))
            {
                a.clone()
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// A value the command keeps until the process exits: a dataset of a million samples, whose freeing
/// one allocation at a time would add most of a second to the end of a command for nothing.
pub fn kept_until_exit<T>(value: T) -> &'static T {
    Box::leak(Box::new(value))
}

/// Prints a value as pretty JSON on stdout.
pub fn print_json(value: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// Runs `f` on a thread pool of `jobs` threads (all cores when None).
pub fn with_threads<T: Send>(
    jobs: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> anyhow::Result<T> {
    match jobs {
        None => Ok(f()),
        Some(n) => Ok(rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()?
            .install(f)),
    }
}

/// The device named by `--device`: `cpu`, `cuda` (the first GPU) or `cuda:N`.
pub fn device(name: &str) -> anyhow::Result<candle_core::Device> {
    let ordinal = match name {
        "cpu" => return Ok(candle_core::Device::Cpu),
        "cuda" => 0,
        other => match other.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => n,
            _ => anyhow::bail!("`--device {other}`: expected cpu, cuda or cuda:N"),
        },
    };
    if !candle_core::utils::cuda_is_available() {
        anyhow::bail!(
            "`--device {name}`: this cfra was built without CUDA; build it with \
             `cargo build --release --features cuda` (tools/gpu/setup.sh installs the compiler)"
        );
    }
    candle_core::Device::new_cuda(ordinal).map_err(|e| {
        anyhow::anyhow!("`--device {name}`: no CUDA device {ordinal} could be opened: {e}")
    })
}

/// Prints grasps as a table, best first.
pub fn print_grasps(grasps: &[cfra::decode::ScoredGrasp]) {
    println!(
        "{:>7} {:>7} {:>9} {:>8} {:>8} {:>8}",
        "x", "y", "angle_deg", "width", "height", "quality"
    );
    for g in grasps {
        println!(
            "{:>7.1} {:>7.1} {:>9.2} {:>8.2} {:>8.2} {:>8.4}",
            g.grasp.x,
            g.grasp.y,
            g.grasp.angle.to_degrees(),
            g.grasp.opening,
            g.grasp.jaw,
            g.quality
        );
    }
}

/// The long flags of the subcommand `path` (`["dataset", "check"]`) and of the subcommands below it.
fn long_flags(path: &[&str]) -> Vec<String> {
    use clap::CommandFactory;
    let mut command = Cli::command();
    for name in path {
        match command.find_subcommand(name) {
            Some(sub) => command = sub.clone(),
            None => break,
        }
    }
    fn collect(command: &clap::Command, out: &mut Vec<String>) {
        out.extend(
            command
                .get_arguments()
                .filter_map(|a| a.get_long().map(String::from)),
        );
        for sub in command.get_subcommands() {
            collect(sub, out);
        }
    }
    let mut out = Vec::new();
    collect(&command, &mut out);
    out
}

/// A library message for the command line: each setting it names in backticks (`cfra::error`) that is
/// a flag of the running command (`args`: the command line) becomes the flag, `val_fraction` ->
/// `--val-fraction`; other backticked names stay as they are (a configuration's key, a command).
pub fn flag_names(message: &str, args: &[String]) -> String {
    let path: Vec<&str> = args
        .iter()
        .skip(1)
        .take_while(|a| !a.starts_with('-'))
        .map(String::as_str)
        .collect();
    let flags = long_flags(&path);
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(open) = rest.find('`') {
        let Some(close) = rest[open + 1..].find('`') else {
            break;
        };
        let name = &rest[open + 1..open + 1 + close];
        let flag = name.replace('_', "-");
        out.push_str(&rest[..open]);
        if flags.contains(&flag) {
            out.push_str("--");
            out.push_str(&flag);
        } else {
            out.push_str(&rest[open..open + close + 2]);
        }
        rest = &rest[open + close + 2..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::{device, flag_names};

    #[test]
    fn devices_are_named_cpu_cuda_or_cuda_n() {
        assert!(device("cpu").unwrap().is_cpu());
        let message = device("gpu").unwrap_err().to_string();
        assert!(
            message.contains("`--device gpu`: expected cpu, cuda or cuda:N"),
            "{message}"
        );
        assert!(device("cuda:x").is_err());
        // Without the feature, or without a GPU, the flag is named and the reason given.
        for name in ["cuda", "cuda:1"] {
            if let Err(e) = device(name) {
                let message = e.to_string();
                assert!(
                    message.starts_with(&format!("`--device {name}`: ")),
                    "{message}"
                );
                if !candle_core::utils::cuda_is_available() {
                    assert!(message.contains("built without CUDA"), "{message}");
                }
            }
        }
    }

    #[test]
    fn settings_become_the_running_commands_flags() {
        let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let message = "give `resume` to continue, `overwrite` to restart; `cfra synth` wrote it";
        assert_eq!(
            flag_names(message, &args(&["cfra", "train", "--dataset", "d"])),
            "give --resume to continue, --overwrite to restart; `cfra synth` wrote it"
        );
        // `reproduce` has no --resume: the configuration's key stays.
        assert_eq!(
            flag_names("`resume` and `val_fraction`", &args(&["cfra", "reproduce"])),
            "`resume` and `val_fraction`"
        );
        assert_eq!(
            flag_names("a `val_fraction`", &args(&["cfra", "split"])),
            "a --val-fraction"
        );
        assert_eq!(
            flag_names("one ` only", &args(&["cfra", "split"])),
            "one ` only"
        );
    }
}
