//! `ultraspot`: the agent that runs on every UAV of the swarm, and its tools.

mod inspect;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The ultraspot agent: Wi-Wi ranging, ultra-spot prediction and common-time trigger schedules
/// for 60 GHz links between UAVs.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Read a JSON Lines flight log and summarise it: UAVs, devices, packet loss per device,
    /// RSSI, spots and ground truth. Every bad line is reported with its line number.
    ///
    /// Example: ultraspot inspect protocol/testdata/sample-flight.jsonl
    Inspect {
        /// The flight log (SPEC §6 format), or `-` for standard input.
        log: PathBuf,
        /// Exit with an error if any line is malformed (default: report and go on).
        #[arg(long)]
        strict: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { log, strict } => inspect::run(&log, strict),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
