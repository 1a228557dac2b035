//! Beam time allocated by value, flown in process by the agents' own cores on the contention
//! files: what it delivers against first come and the offline optimum, that it changes nothing
//! where nothing contends, and that it holds under negotiation loss.

use ultraspot_coordination::allocation::{LinkModel, Policy};
use ultraspot_protocol::log::LogRecord;
use ultraspot_scenarios::Scenario;
use ultraspot_scenarios::contention::{commitments, delivered, optimum};
use ultraspot_scenarios::live::{LiveFlight, LiveOptions, fly_logged};
use ultraspot_sim::simulation::Simulation;

fn scenario(name: &str) -> Scenario {
    let path = ultraspot_tests::workspace().join("scenarios/files").join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn records(scenario: &Scenario, seed: u64) -> Vec<LogRecord> {
    Simulation::new(scenario, seed).records().collect()
}

fn fly(scenario: &Scenario, records: &[LogRecord], policy: Policy, loss: f64) -> LiveFlight {
    let mut options = LiveOptions { negotiation_loss: loss, seed: 7, ..LiveOptions::default() };
    options.allocation.policy = policy;
    fly_logged(scenario, records, &options).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn by_value_the_beam_goes_to_the_passes_worth_most_and_reaches_the_offline_optimum() {
    let link = LinkModel::default();
    for name in ["contention-crossing", "contention-ten-by-three"] {
        let scenario = scenario(name);
        let records = records(&scenario, 1);
        let first_come = fly(&scenario, &records, Policy::FirstCome, 0.0);
        let by_value = fly(&scenario, &records, Policy::Value, 0.0);
        let first = delivered(&scenario, &records, &first_come, &link).unwrap_or_else(|e| panic!("{e}"));
        let value = delivered(&scenario, &records, &by_value, &link).unwrap_or_else(|e| panic!("{e}"));
        let (best, contended) =
            optimum(&scenario, &records, &first_come, &link).unwrap_or_else(|e| panic!("{e}"));
        assert!(contended > 0, "{name}: its passes contend");
        assert!(
            value.bits >= 0.95 * best.bits,
            "{name}: {:.1} Gbit by value, {:.1} at best",
            value.bits / 1e9,
            best.bits / 1e9
        );
        assert!(
            value.bits > 1.05 * first.bits,
            "{name}: {:.1} Gbit by value, {:.1} first come",
            value.bits / 1e9,
            first.bits / 1e9
        );
        assert!(commitments(&by_value).violations.is_empty(), "{:?}", commitments(&by_value).violations);
    }
}

#[test]
fn where_nothing_contends_by_value_fires_every_window_first_come_does() {
    let text = ultraspot_tests::scenarios::ten_visitors_three_owners();
    let scenario = Scenario::parse(&text, "ten-visitors-three-owners").unwrap_or_else(|e| panic!("{e}"));
    let records = records(&scenario, 1);
    let first_come = fly(&scenario, &records, Policy::FirstCome, 0.0);
    let by_value = fly(&scenario, &records, Policy::Value, 0.0);
    let link = LinkModel::default();
    let (_, contended) = optimum(&scenario, &records, &first_come, &link).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(contended, 0);
    assert_eq!(by_value.passes.len(), 30);
    assert_eq!(by_value.passes.iter().filter(|p| p.fired.is_some()).count(), 30);
    for (a, b) in first_come.passes.iter().zip(&by_value.passes) {
        assert_eq!((a.fired, a.owner_fired), (b.fired, b.owner_fired), "{:?}", a.truth);
    }
}

#[test]
fn under_30_percent_loss_the_allocated_passes_commit_and_nothing_fires_outside_its_window() {
    let scenario = scenario("contention-ten-by-three");
    let records = records(&scenario, 2);
    let lossy = commitments(&fly(&scenario, &records, Policy::Value, 0.3));
    assert!(lossy.allocated >= 15, "{lossy:?}");
    assert!(lossy.committed as f64 >= 0.95 * lossy.allocated as f64, "{lossy:?}");
    assert!(lossy.violations.is_empty(), "{:?}", lossy.violations);
    // The loss is real: with every message lost nothing is allocated.
    let lost = commitments(&fly(&scenario, &records, Policy::Value, 1.0));
    assert_eq!((lost.allocated, lost.committed), (0, 0));
}
