//! `ultraspot-scenario score`: logs scored as `run` scores a simulation, and, for an agent's
//! own flight log (`ultraspot agent --log`), the windows it fired against the truth.
//!
//! An agent's log holds what that agent measured and heard (its peers' poses and devices at
//! the latency they arrived with), so the offline estimators are scored on exactly the inputs
//! the agent had, beside the windows its trigger fired. Its passes' truth comes from another
//! log (`--truth`, e.g. the visitor's log from `simulate` with the same scenario and seed).

use ultraspot_protocol::TriggerEvent;
use ultraspot_protocol::log::{LogRecord, Truth};

use crate::evaluation::{EvalConfig, EvalError, Evaluated, PassEvaluation, evaluate};
use crate::live::{LivePass, fired_window};
use crate::report::Report;

/// One log and what scoring it gave.
pub struct ScoredLog {
    pub name: String,
    pub passes: Vec<PassEvaluation>,
    /// The passes that could not be scored, with why.
    pub unscored: Vec<EvalError>,
    /// The windows the log's agent fired for its passes; empty when the log holds no `fired`
    /// record (a simulated log).
    pub live: Vec<LivePass>,
}

/// Scores `records`, adding the `truth` records of its UAVs' passes (by visitor) when the log
/// has none of its own.
pub fn score_log(
    name: &str,
    mut records: Vec<LogRecord>,
    truth: &[Truth],
    config: &EvalConfig,
) -> Result<ScoredLog, EvalError> {
    if !records.iter().any(|r| matches!(r, LogRecord::Truth(_))) {
        let uavs: Vec<_> = records
            .iter()
            .find_map(|r| match r {
                LogRecord::Meta(m) => Some(m.uavs.clone()),
                _ => None,
            })
            .unwrap_or_default();
        records.extend(truth.iter().filter(|t| uavs.contains(&t.uav)).cloned().map(LogRecord::Truth));
    }
    let Evaluated { passes, unscored } = evaluate(&records, config)?;
    let fired: Vec<TriggerEvent> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Fired(e) => Some(e.clone()),
            _ => None,
        })
        .collect();
    let live = if fired.is_empty() {
        Vec::new()
    } else {
        passes
            .iter()
            .map(|pass| {
                let truth = &pass.truth;
                LivePass {
                    fired: fired_window(&fired, &truth.uav, truth),
                    owner_fired: fired_window(&fired, &truth.spot.owner, truth),
                    owner_seen: fired.iter().any(|e| e.uav == truth.spot.owner),
                    truth: truth.clone(),
                }
            })
            .collect()
    };
    Ok(ScoredLog { name: name.to_owned(), passes, unscored, live })
}

/// The report of several scored logs: one estimator table over all of them and, when any was
/// an agent's own log, the `live` row of the windows fired.
pub fn report(scored: &[ScoredLog]) -> Report {
    let report = Report::new(
        "logs",
        None,
        scored.len(),
        scored.iter().map(|log| (log.name.as_str(), log.passes.iter().collect())),
    );
    report
        .with_live([("logs", scored.iter().flat_map(|log| &log.live).collect())])
        .with_unscored(scored.iter().flat_map(|log| log.unscored.iter().map(|why| (log.name.as_str(), why))))
}
