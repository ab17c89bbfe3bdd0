//! The `piezolab` binary: one program for the lab's stage.
//!
//! Subcommands so far: `reproduce ming2018|yang2014` prints a paper's tables with the
//! simulated values beside the published ones.

mod reproduce;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// piezolab: lab control for piezo-actuated nanopositioning stages.
#[derive(Debug, Parser)]
#[command(name = "piezolab", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Reproduce a paper's tables on the built-in simulator.
    Reproduce(reproduce::Args),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Reproduce(args) => reproduce::run(&args),
    }
}
