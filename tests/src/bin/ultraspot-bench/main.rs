//! `ultraspot-bench`: the benchmarks of BENCHMARKS.md, measured on the machine it runs on.
//!
//! ```sh
//! cargo run --release -p ultraspot-tests --bin ultraspot-bench -- latency
//! cargo run --release -p ultraspot-tests --bin ultraspot-bench -- scale --agents 2,10,50,100
//! cargo run --release -p ultraspot-tests --bin ultraspot-bench -- skew
//! cargo run --release -p ultraspot-tests --bin ultraspot-bench -- negotiation
//! cargo run --release -p ultraspot-tests --bin ultraspot-bench -- contention
//! ```
//!
//! Each command prints its table and writes it into its own section of `BENCHMARKS.md` (at
//! the workspace root, or `--out`), together with the command line and the machine it ran on,
//! so sections measured at different times keep their own context. Everything runs on
//! 127.0.0.1 with multicast scouting off; agent processes are the release `ultraspot` binary
//! beside this one, stopped by their process ids.

mod contention;
mod latency;
mod negotiation;
mod report;
mod scale;
mod skew;

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(about = "Benchmarks of the ultraspot agent on localhost; writes BENCHMARKS.md")]
struct Args {
    /// The file whose sections are written (created if missing).
    #[arg(long, global = true)]
    out: Option<PathBuf>,
    #[command(subcommand)]
    bench: Bench,
}

#[derive(Subcommand)]
enum Bench {
    /// (a) Pose publish → peer receive: raw Zenoh pub/sub vs the agent's link, one run.
    Latency(latency::LatencyArgs),
    /// (b) Swarms of agent processes through a router: CPU per agent, messages/s, latency,
    /// commits.
    Scale(scale::ScaleArgs),
    /// (c) Trigger lateness vs the scheduled instant, in-process.
    Skew(skew::SkewArgs),
    /// (d) Round trips and time to commit at injected loss, between agent processes.
    Negotiation(negotiation::NegotiationArgs),
    /// (e) Beam time under contention: first come, by value and the offline optimum, in
    /// process.
    Contention(contention::ContentionArgs),
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.out.unwrap_or_else(|| ultraspot_tests::workspace().join("BENCHMARKS.md"));
    let command = report::command_line();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let machine = report::Machine::now();
    let section = runtime.block_on(async {
        match args.bench {
            Bench::Latency(a) => latency::run(&a).await,
            Bench::Scale(a) => scale::run(&a).await,
            Bench::Skew(a) => skew::run(&a).await,
            Bench::Negotiation(a) => negotiation::run(&a).await,
            Bench::Contention(a) => contention::run(&a).await,
        }
    })?;
    let text = section.render(&command, &machine);
    println!("{text}");
    report::write_section(&out, section.key, &text).with_context(|| format!("writing {}", out.display()))?;
    println!("written to {}", out.display());
    Ok(())
}
