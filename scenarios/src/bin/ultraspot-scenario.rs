//! `ultraspot-scenario`: simulate the paper's experiments into per-UAV flight logs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use ultraspot_scenarios::logs::LogSet;
use ultraspot_scenarios::{Scenario, Simulation, Summary};
use ultraspot_viz::Recorder;

#[derive(Parser)]
#[command(version, about = "Simulate ultraspot scenarios: world, Wi-Wi channel, GNSS/RTK and ground truth")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario file and write one JSON Lines log per UAV.
    ///
    /// Logs go to <OUT>/<variant>/seed-<N>/<uav>.jsonl; a sweep file gives one variant per
    /// grid point. A summary (duration, reports and loss per device, true entry/exit) is
    /// printed for every run.
    Simulate {
        /// Scenario file (TOML), e.g. scenarios/files/hover-flyby.toml.
        file: PathBuf,
        /// Seed of the run; repeat for several. Default: the file's `seeds`.
        #[arg(long)]
        seed: Vec<u64>,
        /// Only the sweep variant with this label (e.g. `1m_s-alt50m`).
        #[arg(long)]
        variant: Option<String>,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Also write a Rerun recording of the run (open it with `rerun FILE`). With several
        /// runs, each gets its own file: `<stem>-<variant>-seed-<N>.rrd`.
        #[arg(long, value_name = "FILE")]
        rrd: Option<PathBuf>,
        /// Keep only the first SECONDS of each run (scenario time; logs and recording alike),
        /// e.g. to end a recording while the visitor is inside a spot. The run itself is
        /// the same as without the cut.
        #[arg(long, value_name = "SECONDS", value_parser = positive_seconds)]
        until: Option<f64>,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Simulate { file, seed, variant, out, rrd, until } => {
            simulate(&file, &seed, variant.as_deref(), &out, rrd.as_deref(), until)
        }
    }
}

fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 && s.is_finite() => Ok(s),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

fn simulate(
    file: &Path,
    seeds: &[u64],
    only: Option<&str>,
    out: &Path,
    rrd: Option<&Path>,
    until_s: Option<f64>,
) -> Result<()> {
    let scenario = Scenario::load(file)?;
    let variants: Vec<_> =
        scenario.variants().into_iter().filter(|v| only.is_none_or(|l| v.label == l)).collect();
    if variants.is_empty() {
        let labels: Vec<_> = scenario.variants().into_iter().map(|v| v.label).collect();
        bail!(
            "no variant {:?} in {}; it has: {}",
            only.unwrap_or_default(),
            file.display(),
            labels.join(", ")
        );
    }
    let runs: usize =
        variants.iter().map(|v| if seeds.is_empty() { v.scenario.seeds.len() } else { seeds.len() }).sum();
    for variant in &variants {
        let seeds = if seeds.is_empty() { &variant.scenario.seeds[..] } else { seeds };
        for &seed in seeds {
            let rrd = rrd
                .map(|path| if runs == 1 { path.to_owned() } else { run_file(path, &variant.label, seed) });
            let mut recorder = rrd
                .as_ref()
                .map(|path| create_recording(path).with_context(|| format!("creating {}", path.display())))
                .transpose()?;
            let dir = out.join(&variant.label).join(format!("seed-{seed}"));
            let started = Instant::now();
            let sim = Simulation::new(&variant.scenario, seed);
            let uavs: Vec<_> = variant.scenario.uavs.iter().map(|u| u.id.clone()).collect();
            let mut logs =
                LogSet::create(&dir, &uavs).with_context(|| format!("creating logs in {}", dir.display()))?;
            let mut summary = Summary::new(sim.span().0);
            let records: Box<dyn Iterator<Item = _>> = match until_s {
                Some(until_s) => Box::new(sim.records_until(until_s)),
                None => Box::new(sim.records()),
            };
            for record in records {
                logs.write(&record).with_context(|| format!("writing logs in {}", dir.display()))?;
                if let Some(recorder) = &mut recorder {
                    recorder.log_record(&record).context("writing the Rerun recording")?;
                }
                summary.observe(&record);
            }
            logs.finish().with_context(|| format!("writing logs in {}", dir.display()))?;
            if let (Some(recorder), Some(path)) = (&recorder, &rrd) {
                recorder.flush().with_context(|| format!("writing {}", path.display()))?;
            }
            let elapsed = started.elapsed().as_secs_f64();
            println!("{} seed {seed} → {}", variant.label, dir.display());
            if let Some(until_s) = until_s {
                println!("  cut after {until_s} s of {:.1} s", sim.duration_s());
            }
            print!("{summary}");
            if let Some(path) = &rrd {
                println!("  recording → {}", path.display());
            }
            println!(
                "  simulated in {elapsed:.2} s ({:.0} records/s)",
                summary.records as f64 / elapsed.max(1e-9)
            );
        }
    }
    Ok(())
}

/// A recording at `path`, its directory created if need be (it is often inside `--out`).
fn create_recording(path: &Path) -> Result<Recorder> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    Ok(Recorder::save(path)?)
}

/// `flights.rrd` → `flights-<variant>-seed-<N>.rrd`, one recording per run.
fn run_file(path: &Path, variant: &str, seed: u64) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_else(|| "rrd".into());
    path.with_file_name(format!("{stem}-{variant}-seed-{seed}.{ext}"))
}
