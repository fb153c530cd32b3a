//! `controller`: the paper's controllers as a program. `simulate` runs the offline closed-loop
//! study against the plant model (no bus) and writes metrics, per-step CSVs and the paper's
//! Figs. 4 and 5; `sweep` runs the robustness sweep (named cases and Monte Carlo, in parallel,
//! shardable) and `sweep-merge` joins its shards; `run` puts the controller on a CAN bus;
//! `replay` feeds a candump log through the decoder; `command` sends the operator's
//! `RigCommand` (arm, disarm, reset).

mod bus;
mod command;
mod simulate;
mod sweep;
mod sweep_files;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ehps_cli::CommonArgs;

#[derive(Debug, Parser)]
#[command(name = "controller", version, about = "EHPS position controllers (PID, ACPID, adaptive BSMC, BSM-RBF)")]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Command,
}

// `Command::Command` is the `command` subcommand, named as the user types it
#[allow(clippy::enum_variant_names)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Offline closed-loop study against the plant model: metrics.json, <algorithm>.csv, figures.
    Simulate(simulate::SimulateArgs),
    /// Robustness sweep: named cases and Monte Carlo draws, every algorithm, in parallel; rows,
    /// summary, box plots, worst runs.
    Sweep(sweep::SweepArgs),
    /// Join the folders of a sharded sweep (`sweep --shard K/N`) into the whole sweep's files.
    SweepMerge(sweep::MergeArgs),
    /// Run on a CAN bus: one control step per Sensors frame, PumpCommand in the same period.
    Run(bus::RunArgs),
    /// Feed a candump log through the E2E checker and decoder; counts frames by class.
    Replay(bus::ReplayArgs),
    /// Send the operator's RigCommand (arm, disarm, reset) on a CAN bus.
    Command(command::CommandArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = cli.common.init_logging().and_then(|()| match &cli.command {
        Command::Simulate(args) => simulate::run(&cli.common, args),
        Command::Sweep(args) => sweep::run(&cli.common, args),
        Command::SweepMerge(args) => sweep::merge_shards(args),
        Command::Run(args) => bus::run(args),
        Command::Replay(args) => bus::replay(args),
        Command::Command(args) => command::run(args),
    });
    ehps_cli::exit_with(result)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
