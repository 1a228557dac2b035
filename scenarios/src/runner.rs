//! The scenario runner: every variant × seed of a scenario file simulated and evaluated.
//!
//! Runs are sequential on purpose: every (variant, seed) is already deterministic on its own,
//! and on the two shared cores of the project's machines a thread pool would not make a 20-seed
//! run noticeably shorter than the simulation of one seed is long.

use std::path::PathBuf;

use ultraspot_protocol::log::LogRecord;

use crate::evaluation::{EvalConfig, EvalError, Heard, PassEvaluation, evaluate};
use crate::live::{self, LiveError, LiveOptions, LivePass};
use crate::logs::LogSet;
use crate::scenario::{Scenario, Variant};
use crate::simulation::Simulation;

/// What to run, beyond the scenario file.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Seeds `1..=N` instead of the file's `seeds` (from [`RunOptions::first_seed`]).
    pub seeds: Option<u64>,
    /// With `seeds`, the first of them (`None`: 1): another draw of the same world.
    pub first_seed: Option<u64>,
    /// Overrides the loss of every unshadowed link: its long-run share of lost reports (0–1).
    pub loss: Option<f64>,
    pub eval: EvalConfig,
    /// How the in-process swarm of the live row is networked.
    pub live: LiveOptions,
    /// Also write each run's per-UAV logs to `<dir>/<variant>/seed-<N>/`.
    pub logs: Option<PathBuf>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{variant} seed {seed}: {source}")]
    Eval { variant: String, seed: u64, source: EvalError },
    #[error("writing logs to {path}: {source}")]
    Logs { path: PathBuf, source: std::io::Error },
    #[error("loss {0} is not a share in 0…1")]
    Loss(f64),
    #[error("{variant} seed {seed}: flying the agents: {source}")]
    Live { variant: String, seed: u64, source: Box<LiveError> },
}

/// The runs of one variant.
#[derive(Debug, Clone)]
pub struct VariantRun {
    pub label: String,
    /// The seeds run, in order.
    pub seeds: Vec<u64>,
    /// (seed, pass) for every pass of every seed that could be scored.
    pub passes: Vec<(u64, PassEvaluation)>,
    /// (seed, why) for every pass that could not.
    pub unscored: Vec<(u64, EvalError)>,
    /// (seed, pass) as the agents' own cores flew it, for every pass of every seed.
    pub live: Vec<(u64, LivePass)>,
    /// The first seed's records, kept for the plots.
    pub sample: Option<(u64, Vec<LogRecord>)>,
    /// The first seed as the agents' cores flew it: their schedule, armed and fired records
    /// (see [`live::LiveFlight`]), for the recording.
    pub sample_live: Vec<LogRecord>,
}

impl VariantRun {
    /// The first seed's records as its recording shows them ([`recorded`]), up to
    /// [`RECORDING_TAIL_NS`] after the last pass: a recording opens at its end, and there both
    /// UAVs are still in the pass view, rather than where the visitor's route ends.
    pub fn recorded_sample(&self) -> Option<(u64, Vec<LogRecord>)> {
        let (seed, records) = self.sample.as_ref()?;
        let passes = self.passes.iter().filter(|(s, _)| s == seed).map(|(_, p)| p);
        let mut records = recorded(records, passes, &self.sample_live);
        let last_exit = records
            .iter()
            .filter_map(|r| match r {
                LogRecord::Truth(t) => Some(t.exit_time),
                _ => None,
            })
            .max();
        if let Some(end) = last_exit.map(|t| t + RECORDING_TAIL_NS) {
            records.retain(|r| matches!(r, LogRecord::Truth(_)) || r.time().is_none_or(|t| t <= end));
        }
        Some((*seed, records))
    }
}

/// The records of one simulation as its recording shows them: the simulation's, every
/// method's predictions of each pass as the evaluation made them (`estimate` records, from the
/// lock to the exit), and the agents' schedule, armed and fired records from the live run
/// (`live`, see [`live::LiveFlight`]), merged by time (the simulation's own order kept).
pub fn recorded<'a>(
    records: &[LogRecord],
    passes: impl IntoIterator<Item = &'a PassEvaluation>,
    live: &[LogRecord],
) -> Vec<LogRecord> {
    let mut extra: Vec<LogRecord> = passes
        .into_iter()
        .flat_map(|pass| {
            pass.methods.iter().flat_map(|m| &m.track).map(|prediction| {
                LogRecord::Estimate(prediction.to_estimate(pass.truth.uav.clone(), pass.truth.spot.clone()))
            })
        })
        .chain(live.iter().cloned())
        .collect();
    extra.sort_by_key(LogRecord::time);
    merge_by_time(records, extra)
}

/// How long a run's recording goes on after the last pass, ns: the trigger's off edge and a
/// moment of the visitor leaving.
pub const RECORDING_TAIL_NS: i64 = 1_000_000_000;

/// `records` with `extra` (time-ordered) put before the first record of `records` that is
/// later; records without a time stay where they are.
fn merge_by_time(records: &[LogRecord], extra: Vec<LogRecord>) -> Vec<LogRecord> {
    let mut merged = Vec::with_capacity(records.len() + extra.len());
    let mut extra = extra.into_iter().peekable();
    for record in records {
        if let Some(time) = record.time() {
            while let Some(next) = extra.next_if(|e| e.time().is_none_or(|t| t < time)) {
                merged.push(next);
            }
        }
        merged.push(record.clone());
    }
    merged.extend(extra);
    merged
}

/// Everything a scenario file gave.
#[derive(Debug, Clone)]
pub struct ScenarioRun {
    pub name: String,
    pub loss: Option<f64>,
    pub variants: Vec<VariantRun>,
}

/// The variants of `scenario` with `options` applied, and the seeds of each.
pub fn plan(scenario: &Scenario, options: &RunOptions) -> Result<Vec<(Variant, Vec<u64>)>, RunError> {
    let mut variants = scenario.variants();
    if let Some(loss) = options.loss {
        if !(0.0..=1.0).contains(&loss) {
            return Err(RunError::Loss(loss));
        }
        for variant in &mut variants {
            variant.scenario.channel = variant.scenario.channel.with_clear_loss(loss);
        }
    }
    Ok(variants
        .into_iter()
        .map(|v| {
            let first = options.first_seed.unwrap_or(1);
            let seeds = options
                .seeds
                .map_or_else(|| v.scenario.seeds.clone(), |n| (first..first.saturating_add(n)).collect());
            (v, seeds)
        })
        .collect())
}

/// Simulates and evaluates every variant × seed; `on_seed` is called after each (for
/// progress).
pub fn run(
    scenario: &Scenario,
    options: &RunOptions,
    mut on_seed: impl FnMut(&str, u64),
) -> Result<ScenarioRun, RunError> {
    let mut variants = Vec::new();
    for (variant, seeds) in plan(scenario, options)? {
        let mut run = VariantRun {
            label: variant.label.clone(),
            seeds: Vec::new(),
            passes: Vec::new(),
            unscored: Vec::new(),
            live: Vec::new(),
            sample: None,
            sample_live: Vec::new(),
        };
        for seed in seeds {
            let records = simulate(&variant, seed, options)?;
            // The peers' poses as the visitor's agent heard them, on the variant's network.
            let heard = Some(Heard { network: variant.scenario.network.clone(), seed });
            let evaluated = match evaluate(&records, &EvalConfig { heard, ..options.eval.clone() }) {
                Ok(evaluated) => evaluated,
                // A calibration run (the turntable) has no pass to score; its plots still
                // show what it measured.
                Err(EvalError::NoTruth) => Default::default(),
                Err(source) => return Err(RunError::Eval { variant: variant.label.clone(), seed, source }),
            };
            let live_options = LiveOptions { seed, ..options.live.clone() };
            let flown = live::fly_logged(&variant.scenario, &records, &live_options).map_err(|source| {
                RunError::Live { variant: variant.label.clone(), seed, source: Box::new(source) }
            })?;
            run.seeds.push(seed);
            run.passes.extend(evaluated.passes.into_iter().map(|p| (seed, p)));
            run.unscored.extend(evaluated.unscored.into_iter().map(|why| (seed, why)));
            run.live.extend(flown.passes.into_iter().map(|p| (seed, p)));
            if run.sample.is_none() {
                run.sample = Some((seed, records));
                run.sample_live = flown.records;
            }
            on_seed(&variant.label, seed);
        }
        variants.push(run);
    }
    Ok(ScenarioRun { name: scenario.name.clone(), loss: options.loss, variants })
}

/// The record stream of one (variant, seed), written to logs if asked.
fn simulate(variant: &Variant, seed: u64, options: &RunOptions) -> Result<Vec<LogRecord>, RunError> {
    let records: Vec<LogRecord> = Simulation::new(&variant.scenario, seed).records().collect();
    if let Some(root) = &options.logs {
        let dir = root.join(&variant.label).join(format!("seed-{seed}"));
        let failed = |source| RunError::Logs { path: dir.clone(), source };
        let uavs: Vec<_> = variant.scenario.uavs.iter().map(|u| u.id.clone()).collect();
        let mut logs = LogSet::create(&dir, &uavs).map_err(failed)?;
        for record in &records {
            logs.write(record).map_err(failed)?;
        }
        logs.finish().map_err(failed)?;
    }
    Ok(records)
}
