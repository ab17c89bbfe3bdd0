//! The `piezolab` binary: one program for the lab's stage.
//!
//! Subcommands so far: `reproduce ming2018|yang2014` prints a paper's tables with the
//! simulated values beside the published ones; `identify` fits models to a recording
//! and writes `piezolab.model/1` files; `simulate` runs a model on a recorded input;
//! `bode` plots a model (and a measurement); `emulate` plays a stage over the UDP DAQ
//! protocol (docs/daq-udp.md); `run` runs a controller headless; `check-machine` says
//! whether the machine can hold a loop rate; `diagnose` finds the physics a
//! model lacks; `tune` and `retune` search a controller's gains on a model; `serve` is
//! the lab server; `token` manages its API tokens; `export` writes a run's recording
//! from the lab database as CSV, JSON, MAT or HDF5.

/// Prints a progress or result line to stdout; a closed stdout (e.g. `| head`) is not
/// an error: the command's work (the files it writes) goes on.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

mod bode_cmd;
mod check_machine_cmd;
mod cli_common;
mod diagnose_cmd;
mod emulate_cmd;
mod export_cmd;
mod identify_cmd;
mod reproduce;
mod run_cmd;
mod serve_cmd;
mod serve_config;
mod simulate_cmd;
mod stage_cmd;
mod tune_cmd;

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
    /// Identify a model from a recording and write it as a model file.
    #[command(subcommand)]
    Identify(identify_cmd::Command),
    /// Plot a model's Bode diagram (SVG), optionally with a measured response.
    Bode(bode_cmd::BodeArgs),
    /// Simulate a model on a recorded input and write t, u, y.
    Simulate(simulate_cmd::SimulateArgs),
    /// Play a stage (a model plus extra physics) over the UDP DAQ protocol.
    Emulate(emulate_cmd::EmulateArgs),
    /// Run a controller in closed loop on the simulator or a device, recording t,r,u,y.
    Run(run_cmd::RunArgs),
    /// Whether this machine can hold a loop rate: how often and how long the CPU is
    /// taken from a spinning thread with the loop's priority and CPU.
    CheckMachine(check_machine_cmd::CheckMachineArgs),
    /// Find where a model and a recording differ and the physics the model lacks.
    Diagnose(diagnose_cmd::DiagnoseArgs),
    /// The lab server: dashboard, REST API, live WebSocket streams, share links.
    Serve(serve_cmd::ServeArgs),
    /// API tokens for a server bound to a non-loopback address.
    #[command(subcommand)]
    Token(serve_cmd::TokenCommand),
    /// Search a controller's gains on a model's closed-loop simulation, within margins.
    Tune(tune_cmd::TuneArgs),
    /// Retune a controller on the augmented model `diagnose` wrote.
    Retune(tune_cmd::RetuneArgs),
    /// A stage's hard limits, set on the lab machine only.
    #[command(subcommand)]
    Stage(stage_cmd::StageCommand),
    /// Write a run's recording from the lab database as CSV, JSON, MAT or HDF5.
    Export(export_cmd::ExportArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Identify(cmd) => identify_cmd::run(&cmd),
        Command::Bode(args) => bode_cmd::run(&args),
        Command::Simulate(args) => simulate_cmd::run(&args),
        Command::Emulate(args) => emulate_cmd::run(&args),
        Command::Run(args) => run_cmd::run(&args),
        Command::CheckMachine(args) => check_machine_cmd::run(&args),
        Command::Diagnose(args) => diagnose_cmd::run(&args),
        Command::Serve(args) => serve_cmd::run(&args),
        Command::Token(cmd) => serve_cmd::token(&cmd),
        Command::Stage(cmd) => stage_cmd::run(&cmd),
        Command::Export(args) => export_cmd::run(&args),
        Command::Tune(args) => tune_cmd::run(&args),
        Command::Retune(args) => tune_cmd::retune(&args),
    }
}
