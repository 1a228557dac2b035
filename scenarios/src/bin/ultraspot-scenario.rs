//! `ultraspot-scenario`: simulate the paper's experiments, score every estimator on them, and
//! score recorded logs the same way.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ultraspot_coordination::settings::WindowConfig;
use ultraspot_protocol::log::LogRecord;
use ultraspot_scenarios::evaluation::{EvalConfig, EvalError, Heard, PassEvaluation, evaluate};
use ultraspot_scenarios::live::{self, LiveOptions};
use ultraspot_scenarios::logs::{LogSet, read_log};
use ultraspot_scenarios::report::Report;
use ultraspot_scenarios::runner::{self, RunOptions, ScenarioRun};
use ultraspot_scenarios::scored_logs;
use ultraspot_scenarios::{Scenario, Simulation, Summary, plots};
use ultraspot_viz::Recorder;

#[derive(Parser)]
#[command(
    version,
    about = "Simulate ultraspot scenarios and score the spot-pass estimators on them",
    long_about = "Simulate ultraspot scenarios (world, Wi-Wi channel, GNSS/RTK, ground truth) and \
                  score the spot-pass estimators: the paper's baseline, the project's fusion, and \
                  the RTK and GNSS extrapolation baselines.\n\n\
                  Start with `run scenarios/files/hover-flyby.toml`; `score` does the same for \
                  recorded logs.\n\n\
                  RUST_LOG=ultraspot_coordination=info shows the agents' decisions in the live \
                  flight on stderr (what the `ultraspot agent` binary logs), without timestamps: \
                  they would be the host's, not the scenario's."
)]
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
        /// Also write a Rerun recording of the run, with each method's predictions and the
        /// agents' cores negotiating on it (open it with `rerun FILE`). With several
        /// runs, each gets its own file: `<stem>-<variant>-seed-<N>.rrd`.
        #[arg(long, value_name = "FILE")]
        rrd: Option<PathBuf>,
        /// Keep only the first SECONDS of each run (scenario time; logs and recording alike),
        /// e.g. to end a recording while the visitor is inside a spot. The run itself is
        /// the same as without the cut.
        #[arg(long, value_name = "SECONDS", value_parser = positive_seconds)]
        until: Option<f64>,
    },
    /// Simulate every variant × seed of a scenario file and score every estimator on it.
    ///
    /// Each estimator (paper baseline for the pass's scenario, fusion, RTK, GNSS) is fed the
    /// same records and asked at the estimator start instant, 2.2–3.7 s (the file's
    /// `estimation.lead_s`) before the true entry. Prints the summary table and writes to OUT:
    /// report.json, report.md, and PNG plots of the first seed of each variant.
    ///
    /// Example: run scenarios/files/hover-flyby.toml --seeds 20 --loss 0.5
    Run {
        /// Scenario file (TOML), e.g. scenarios/files/counter-flyby.toml.
        file: PathBuf,
        /// Run seeds 1..=N instead of the file's `seeds`.
        #[arg(long, value_name = "N")]
        seeds: Option<u64>,
        /// With --seeds N, run the N seeds from S on instead of 1..=N: another draw of the same world,
        /// to see how much a figure owes to the seeds (e.g. --seeds 20 --first-seed 21).
        #[arg(long, value_name = "S", requires = "seeds", value_parser = clap::value_parser!(u64).range(1..))]
        first_seed: Option<u64>,
        /// Loss rate of every unshadowed Wi-Wi link, 0–1 (e.g. 0.8 for 80 %); shadowed links
        /// still lose more. Default: the file's channel.
        #[arg(long, value_name = "SHARE")]
        loss: Option<f64>,
        /// Fly every UAV with a route of two or more waypoints at each of these cruise speeds,
        /// m/s, one variant each (e.g. 0.5,1,2,2.5), instead of the file's `[sweep]` speeds.
        #[arg(long, value_name = "M_S,…", value_delimiter = ',')]
        speeds: Option<Vec<f64>>,
        /// Output directory. Default: out/<scenario name>[-loss<P>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write each run's per-UAV logs to OUT/logs/<variant>/seed-<N>/ (for `score`).
        #[arg(long)]
        logs: bool,
        /// Skip the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// Skip the Rerun recordings (by default OUT/recordings/<variant>-seed-<N>.rrd, of the
        /// first seed of each variant with its predictions and live negotiation, ending 1 s
        /// after its last pass; open one with `rerun FILE`).
        #[arg(long)]
        no_recording: bool,
        /// The agents' `[window] sigmas` for the live row: each window edge k·σ out.
        #[arg(long, value_name = "K")]
        window_sigmas: Option<f64>,
        /// The agents' `[window] guard_ms`.
        #[arg(long, value_name = "MS")]
        window_guard_ms: Option<f64>,
        /// The agents' `[window] commit_lock_ms`: no revision later than this before switch-on.
        #[arg(long, value_name = "MS")]
        commit_lock_ms: Option<f64>,
        /// The agents' `[window] commit_lead_ms`: the commit deadline before switch-on.
        #[arg(long, value_name = "MS")]
        commit_lead_ms: Option<f64>,
    },
    /// Score logs (JSON Lines, SPEC §6) with every estimator, as `run` does; for an agent's
    /// own flight log (`ultraspot agent --log`), also the windows it fired (the `live` table).
    ///
    /// Each log must hold a `meta` record, the spot's announcements, poses (and RTK fixes, for
    /// the RTK baseline) of both UAVs, the owner's Wi-Wi master (in `meta` or a `devices`
    /// record), the visitor's `wiwi` reports and one `truth` record per pass to score: a
    /// visitor's log written by `simulate` or `run --logs` has them all; an agent's own log
    /// has all but the truth, which --truth gives. Unknown record types are an error with their
    /// line number; records the scoring does not need are ignored.
    ///
    /// Example (the visitor of the README's fly-by, seed 1):
    ///   ultraspot agent --config configs/hover-flyby/visitor.toml --log b.jsonl …
    ///   ultraspot-scenario simulate scenarios/files/hover-flyby.toml --seed 1 --out sim
    ///   ultraspot-scenario score b.jsonl --truth sim/hover-flyby/seed-1/b.jsonl
    Score {
        /// Log files, e.g. out/hover-flyby/logs/hover-flyby/seed-1/b.jsonl.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Take the `truth` records of logs without their own from this log (repeatable),
        /// e.g. the one `simulate` wrote for the same scenario and seed.
        #[arg(long, value_name = "LOG")]
        truth: Vec<PathBuf>,
        /// Range of the estimator start instant before the true entry, s.
        #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], default_values_t = [2.2, 3.7])]
        lead_s: Vec<f64>,
        /// Write report.json and report.md here too.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() -> Result<()> {
    // Silent unless asked: at 100 seeds the agents' warnings would bury the report.
    if let Ok(filter) = tracing_subscriber::EnvFilter::try_from_default_env() {
        tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(std::io::stderr().is_terminal())
            .without_time()
            .init();
    }
    match Cli::parse().command {
        Command::Simulate { file, seed, variant, out, rrd, until } => {
            simulate(&file, &seed, variant.as_deref(), &out, rrd.as_deref(), until)
        }
        Command::Run {
            file,
            seeds,
            first_seed,
            loss,
            speeds,
            out,
            logs,
            no_plots,
            no_recording,
            window_sigmas,
            window_guard_ms,
            commit_lock_ms,
            commit_lead_ms,
        } => {
            let default = WindowConfig::default();
            let window = WindowConfig {
                sigmas: window_sigmas.unwrap_or(default.sigmas),
                guard_ms: window_guard_ms.unwrap_or(default.guard_ms),
                commit_lock_ms: commit_lock_ms.unwrap_or(default.commit_lock_ms),
                commit_lead_ms: commit_lead_ms.unwrap_or(default.commit_lead_ms),
                ..default
            };
            run(&file, seeds, first_seed, loss, speeds, out, logs, !no_plots, !no_recording, window)
        }
        Command::Score { logs, truth, lead_s, out } => score(&logs, &truth, &lead_s, out.as_deref()),
    }
}

#[allow(clippy::too_many_arguments)]
fn run(
    file: &Path,
    seeds: Option<u64>,
    first_seed: Option<u64>,
    loss: Option<f64>,
    speeds: Option<Vec<f64>>,
    out: Option<PathBuf>,
    logs: bool,
    plots: bool,
    recording: bool,
    window: WindowConfig,
) -> Result<()> {
    let started = Instant::now();
    let mut scenario = Scenario::load(file)?;
    if let Some(speeds) = speeds {
        scenario = scenario.with_sweep_speeds(speeds, "--speeds")?;
    }
    let out = out.unwrap_or_else(|| {
        let suffix = loss.map_or(String::new(), |l| format!("-loss{:.0}", 100.0 * l));
        Path::new("out").join(format!("{}{suffix}", scenario.name))
    });
    let eval = EvalConfig::of(&scenario);
    let live = LiveOptions { window, ..LiveOptions::default() };
    let options = RunOptions { seeds, first_seed, loss, eval, live, logs: logs.then(|| out.join("logs")) };
    let total: usize = runner::plan(&scenario, &options)?.iter().map(|(_, seeds)| seeds.len()).sum();
    let progress = progress_bar(total as u64);
    let result = runner::run(&scenario, &options, |variant, seed| {
        progress.set_message(format!("{variant} seed {seed}"));
        progress.inc(1);
    })?;
    progress.finish_and_clear();
    let first = result.variants.first();
    let seeds = first.map_or(0, |v| v.seeds.len());
    let report = Report::new(
        &result.name,
        result.loss,
        seeds,
        result.variants.iter().map(|v| (v.label.as_str(), v.passes.iter().map(|(_, p)| p).collect())),
    )
    .with_live(result.variants.iter().map(|v| (v.label.as_str(), v.live.iter().map(|(_, p)| p).collect())))
    .flown_over(options.live.network.as_ref().unwrap_or(&scenario.network))
    .from_seed(first.and_then(|v| v.seeds.first().copied()).unwrap_or(1))
    .with_unscored(
        result.variants.iter().flat_map(|v| v.unscored.iter().map(|(_, why)| (v.label.as_str(), why))),
    );
    write_report(&report, &out)?;
    if plots {
        write_plots(&result, &out)?;
    }
    if recording {
        write_recordings(&result, &out)?;
    }
    print!("{}", report.to_text());
    if result.variants.iter().all(|v| v.passes.is_empty() && v.unscored.is_empty()) {
        println!(
            "no spot pass to score: {} is a calibration run; its RSSI and phase per device are in the plots",
            result.name
        );
    }
    println!("wrote {} in {:.1} s", out.display(), started.elapsed().as_secs_f64());
    Ok(())
}

/// A bar on a terminal; nothing when stderr is a file or a pipe (CI logs stay clean).
fn progress_bar(len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    if let Ok(style) =
        ProgressStyle::with_template("{bar:30} {pos}/{len} runs, {elapsed} elapsed, ETA {eta}  {msg}")
    {
        bar.set_style(style);
    }
    bar
}

fn write_report(report: &Report, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = serde_json::to_string_pretty(report).context("encoding report.json")?;
    for (name, text) in [("report.json", json), ("report.md", report.to_markdown())] {
        let path = out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn write_plots(result: &ScenarioRun, out: &Path) -> Result<()> {
    for variant in &result.variants {
        let dir = out.join("plots").join(&variant.label);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let passes: Vec<&PassEvaluation> = variant.passes.iter().map(|(_, p)| p).collect();
        let Some((seed, records)) = &variant.sample else { continue };
        if passes.is_empty() {
            plots::calibration_plots(records, &dir, &format!("{}, seed {seed}", variant.label))?;
            continue;
        }
        plots::error_cdf(&passes, &dir.join("entry-error-cdf.png"))?;
        if let Some((_, pass)) = variant.passes.iter().find(|(s, _)| s == seed) {
            plots::pass_plots(records, pass, &dir)?;
        }
    }
    Ok(())
}

fn score(logs: &[PathBuf], truth_logs: &[PathBuf], lead_s: &[f64], out: Option<&Path>) -> Result<()> {
    let [min, max] = lead_s else { bail!("--lead-s takes two values, MIN and MAX") };
    let config = EvalConfig { lead_s: [*min, *max], ..EvalConfig::default() };
    let mut truth = Vec::new();
    for path in truth_logs {
        let records = read_log(path)?;
        let before = truth.len();
        truth.extend(records.into_iter().filter_map(|r| match r {
            LogRecord::Truth(t) => Some(t),
            _ => None,
        }));
        if truth.len() == before {
            bail!("--truth {}: no `truth` record in it", path.display());
        }
    }
    let mut scored = Vec::new();
    for path in logs {
        let name = path.display().to_string();
        let log = scored_logs::score_log(&name, read_log(path)?, &truth, &config)
            .with_context(|| format!("scoring {name}"))?;
        scored.push(log);
    }
    let report = scored_logs::report(&scored);
    if let Some(out) = out {
        write_report(&report, out)?;
    }
    print!("{}", report.to_text());
    Ok(())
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
            // Streamed to the logs; kept in memory only for a recording, which needs them all.
            let mut kept = Vec::new();
            for record in records {
                logs.write(&record).with_context(|| format!("writing logs in {}", dir.display()))?;
                summary.observe(&record);
                if recorder.is_some() {
                    kept.push(record);
                }
            }
            logs.finish().with_context(|| format!("writing logs in {}", dir.display()))?;
            if let (Some(recorder), Some(path)) = (&mut recorder, &rrd) {
                for record in recorded(&variant.scenario, &kept, seed) {
                    recorder.log_record(&record).context("writing the Rerun recording")?;
                }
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

/// One Rerun recording per variant, of the seed whose records the run kept, with its
/// predictions and its live negotiation (`runner::VariantRun::recorded_sample`).
fn write_recordings(result: &ScenarioRun, out: &Path) -> Result<()> {
    for variant in &result.variants {
        let Some((seed, records)) = variant.recorded_sample() else { continue };
        let path = out.join("recordings").join(format!("{}-seed-{seed}.rrd", variant.label));
        let mut recorder = create_recording(&path).with_context(|| format!("creating {}", path.display()))?;
        for record in &records {
            recorder.log_record(record).context("writing the Rerun recording")?;
        }
        recorder.flush().with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// A simulation's records with what its recording shows beside them: each method's
/// predictions and the agents' live negotiation (`runner::recorded`). What cannot be
/// computed (a calibration run has no pass) is left out and said.
fn recorded(scenario: &Scenario, records: &[LogRecord], seed: u64) -> Vec<LogRecord> {
    // As `run` scores the seed: the peers' poses as the visitor heard them, the swarm's
    // network draws seeded by it.
    let heard = Some(Heard { network: scenario.network.clone(), seed });
    let eval = EvalConfig { heard, ..EvalConfig::of(scenario) };
    let passes = match evaluate(records, &eval) {
        Ok(evaluated) => {
            for why in &evaluated.unscored {
                eprintln!("warning: the recording has no predictions for one pass: {why}");
            }
            evaluated.passes
        }
        Err(EvalError::NoTruth) => Vec::new(),
        Err(e) => {
            eprintln!("warning: the recording has no predictions: {e}");
            Vec::new()
        }
    };
    let live = match live::fly_logged(scenario, records, &LiveOptions { seed, ..LiveOptions::default() }) {
        Ok(flight) => flight.records,
        Err(e) => {
            eprintln!("warning: the recording has no negotiation: {e}");
            Vec::new()
        }
    };
    runner::recorded(records, &passes, &live)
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
