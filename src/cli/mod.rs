//! Command-line parsing: one file a subcommand, each turning its flags into the library's config structs.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod eval;
mod grasps;

/// Planar robotic grasp detection toolkit: datasets, splits, the rectangle metric and the CFRA network.
#[derive(Debug, Parser)]
#[command(name = "cfra", version, about)]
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
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Eval(args) => eval::run(args),
        Command::Grasps(args) => grasps::run(args),
    }
}

/// Prints a value as pretty JSON on stdout.
pub fn print_json(value: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}
