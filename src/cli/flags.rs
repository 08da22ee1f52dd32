//! The flags several commands share, each written once as a clap group that the commands flatten:
//! where a command writes (`-o` and `--overwrite`), where networks run (`--device`), how a dataset is
//! read (`--format` and `--min-score`), and the parsers of
//! the flags' values that are the library's words (`--arch` into `Arch`).

use cfra::model::Arch;
use clap::builder::{PossibleValuesParser, TypedValueParser};
use std::path::PathBuf;

/// Where a command writes, and whether it may replace what is there.
#[derive(Debug, Clone, clap::Args)]
pub struct OutputArgs {
    /// Where to write.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Replace what is in the way: an existing output file, or a folder that holds other output than this
    /// command's (the command's description says what it removes and what it keeps).
    #[arg(long)]
    pub overwrite: bool,
}

/// How a dataset is read.
#[derive(Debug, Clone, clap::Args)]
pub struct ReadingArgs {
    /// auto, cornell, jacquard (V1 and V2), clutter, ocid, grasp-anything, vmrd, graspnet-realsense or
    /// graspnet-kinect (`docs/datasets.md`).
    #[arg(long, default_value = "auto")]
    pub format: cfra::dataset::FormatChoice,
    /// GraspNet: keep only rectangles whose score is at least this (default: every row, as today's
    /// graspnetAPI returns them; its old `fric_coef_thresh = t` is `1.1 - t`).
    #[arg(long, value_parser = finite)]
    pub min_score: Option<f64>,
}

impl ReadingArgs {
    pub fn reading(&self) -> cfra::dataset::Reading {
        cfra::dataset::Reading {
            format: self.format,
            min_score: self.min_score,
        }
    }
}

fn finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{s:?} is not a finite number")),
    }
}

/// Where networks run.
#[derive(Debug, Clone, clap::Args)]
pub struct DeviceArgs {
    /// cpu, cuda or cuda:N (CUDA needs a build with the `cuda` feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

impl DeviceArgs {
    /// The device the flag names, opened.
    pub fn open(&self) -> anyhow::Result<candle_core::Device> {
        super::device(&self.device)
    }
}

/// The flags among `ids` (clap's ids: the field names) that the command line gave, as the user wrote
/// them (`input_size` -> `--input-size`); defaults do not count.
pub fn given(matches: &clap::ArgMatches, ids: &[&str]) -> Vec<String> {
    ids.iter()
        .filter(|id| {
            matches!(
                matches.value_source(id),
                Some(clap::parser::ValueSource::CommandLine)
            )
        })
        .map(|id| format!("--{}", id.replace('_', "-")))
        .collect()
}

/// A usage error: `error: MESSAGE` on standard error, as clap prints its own, and exit code 2
/// (docs/reliability.md).
pub fn usage_error(message: &str) -> std::process::ExitCode {
    eprintln!("error: {message}");
    std::process::ExitCode::from(2)
}

/// The first of `checks` (clap ids of flags a mode ignores, and why) whose flags the command line
/// gave, as a usage error naming them, so no flag is silently dropped; `None` when none was given.
pub fn refuse_given(
    matches: &clap::ArgMatches,
    checks: &[(&[&str], &str)],
) -> Option<std::process::ExitCode> {
    checks.iter().find_map(|(ids, why)| {
        let given = given(matches, ids);
        (!given.is_empty()).then(|| usage_error(&format!("{} {why}", given.join(", "))))
    })
}

/// `--arch NAME` into the architecture it names; `--help` lists the names.
pub fn arch() -> impl TypedValueParser<Value = Arch> {
    PossibleValuesParser::new(Arch::ALL.map(Arch::name))
        .map(|name| name.parse::<Arch>().expect("a listed architecture"))
}

/// `--arch NAME|auto`: the architecture, or none for `auto` (the file decides).
pub fn arch_or_auto() -> impl TypedValueParser<Value = Option<Arch>> {
    let names = std::iter::once("auto").chain(Arch::ALL.map(Arch::name));
    PossibleValuesParser::new(names).map(|name| name.parse::<Arch>().ok())
}
