//! `score` of an agent's own log: the truth comes from another log, and the windows the
//! agent fired are scored against it.

use std::path::Path;

use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{CommonTime, ScheduleId, TriggerEdge, TriggerEvent, UavId};
use ultraspot_scenarios::evaluation::{EvalConfig, EvalError};
use ultraspot_scenarios::logs::belongs_to;
use ultraspot_scenarios::scored_logs::{report, score_log};
use ultraspot_scenarios::{Scenario, Simulation};

const MS: i64 = 1_000_000;

/// b's log of seed 1 of the shipped hover fly-by, without its truth, and that truth.
fn visitor_log() -> (Vec<LogRecord>, Vec<Truth>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("files/hover-flyby.toml");
    let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let b = UavId::new("b").unwrap_or_else(|e| panic!("{e}"));
    let (mut records, mut truth) = (Vec::new(), Vec::new());
    for record in Simulation::new(&scenario, 1).records().filter(|r| belongs_to(r, &b)) {
        match record {
            LogRecord::Truth(t) => truth.push(t),
            other => records.push(other),
        }
    }
    (records, truth)
}

fn edge(truth: &Truth, edge: TriggerEdge, at: CommonTime) -> LogRecord {
    LogRecord::Fired(TriggerEvent {
        uav: truth.uav.clone(),
        schedule: ScheduleId::new("s1-1").unwrap_or_else(|e| panic!("{e}")),
        visitor: truth.uav.clone(),
        spot: truth.spot.clone(),
        epoch: 3,
        edge,
        planned_time: at,
        actual_time: at,
    })
}

#[test]
fn an_agents_fired_window_is_scored_against_the_truth_of_another_log() {
    let (mut records, truth) = visitor_log();
    assert_eq!(truth.len(), 1, "one pass of b through a's spot");
    let pass = &truth[0];
    // Switched on 50 ms before the visitor entered and off 30 ms after it left.
    records.push(edge(pass, TriggerEdge::On, pass.entry_time - 50 * MS));
    records.push(edge(pass, TriggerEdge::Off, pass.exit_time + 30 * MS));
    let scored =
        score_log("b.jsonl", records, &truth, &EvalConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(scored.passes.len(), 1, "the pass is scored by every estimator too");
    let [live] = scored.live.as_slice() else { panic!("one fired pass: {:?}", scored.live) };
    assert_eq!((live.on_error_ns(), live.off_error_ns()), (Some(-50 * MS), Some(30 * MS)));
    assert!(live.covered() && !live.owner_seen, "{live:?}");
    let logs = report(std::slice::from_ref(&scored));
    let row = &logs.live[0];
    assert_eq!((row.fired, row.passes, row.covered, row.disagreements), (1, 1, 1.0, 0));
    // A log's windows were not flown here, over any network: the report says whence they came.
    assert_eq!(logs.live_network, None);
    assert!(logs.to_markdown().contains("the windows their flight logs say they fired"));
    let stay_ms = pass.exit_time.nanos_since(pass.entry_time) as f64 / 1e6;
    let waste = row.waste.unwrap_or_else(|| panic!("a fired window has a waste"));
    assert!((waste - 80.0 / (stay_ms + 80.0)).abs() < 1e-9, "80 ms of {stay_ms} + 80 ms without the visitor");
}

#[test]
fn a_log_without_truth_or_fired_windows_says_what_is_missing() {
    let (records, _) = visitor_log();
    let error = score_log("b.jsonl", records.clone(), &[], &EvalConfig::default()).err();
    assert!(
        matches!(&error, Some(EvalError::NoTruth))
            && error.is_some_and(|e| e.to_string().contains("--truth")),
        "names the flag that gives it"
    );
    let (_, truth) = visitor_log();
    let scored =
        score_log("b.jsonl", records, &truth, &EvalConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(scored.live.is_empty(), "a simulated log fired nothing: no live row");
    assert!(report(&[scored]).live.is_empty());
}
