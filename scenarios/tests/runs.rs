//! Whole runs: reproducible from the seed, and lossless through the log format.

use std::io::Cursor;
use std::path::Path;

use ultraspot_protocol::log::{LogReader, LogRecord, LogWriter};
use ultraspot_scenarios::logs::{LogSet, belongs_to, log_path};
use ultraspot_scenarios::world::UavModel;
use ultraspot_scenarios::{Scenario, Simulation, measurements};

/// The shipped hover fly-by, cut to its first `seconds` s.
fn hover_flyby(seconds: f64) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("files/hover-flyby.toml");
    let mut scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    scenario.duration_s = Some(seconds);
    scenario
}

fn run(scenario: &Scenario, seed: u64) -> Vec<LogRecord> {
    Simulation::new(scenario, seed).records().collect()
}

/// Equality of record lists that reports the first difference instead of both lists.
#[track_caller]
fn assert_same(left: &[LogRecord], right: &[LogRecord], what: &str) {
    if let Some(i) = (0..left.len().min(right.len())).find(|&i| left[i] != right[i]) {
        panic!("{what}: record {i} differs:\n  {:?}\n  {:?}", left[i], right[i]);
    }
    assert_eq!(left.len(), right.len(), "{what}: lengths differ");
}

#[test]
fn the_same_seed_gives_identical_records_and_another_seed_different_ones() {
    let scenario = hover_flyby(20.0);
    let first = run(&scenario, 7);
    assert!(first.len() > 2000, "{}", first.len());
    assert_same(&first, &run(&scenario, 7), "seed 7 twice");
    assert_ne!(first, run(&scenario, 8));
}

#[test]
fn a_uav_alone_moves_exactly_as_in_the_whole_world() {
    // What lets agent processes each recompute the shared world: a UAV depends on its own
    // spec, its wind and the seed, not on the other UAVs.
    let scenario = hover_flyby(20.0);
    let sim = Simulation::new(&scenario, 3);
    let b = &scenario.uavs[1];
    let alone = UavModel::new(b, b.wind.as_ref().unwrap_or(&scenario.wind), 3);
    for t in [0.0, 4.99, 7.5, 55.3, 101.0] {
        assert_eq!(alone.state(t), sim.world().state(1, t), "at {t} s");
    }
}

#[test]
fn a_uavs_own_measurements_are_its_records_of_the_whole_run() {
    // What a simulated agent plays (`agent::source::sim`) without simulating anyone else: b's
    // Wi-Wi reports depend on a's trajectory, yet come out record for record as in the run.
    let scenario = hover_flyby(20.0);
    let whole = run(&scenario, 5);
    let world = ultraspot_scenarios::World::new(&scenario, 5);
    for uav in &scenario.uavs {
        let own: Vec<LogRecord> = whole
            .iter()
            .filter(|r| match r {
                LogRecord::Pose(p) => p.uav == uav.id,
                LogRecord::Gnss(g) => g.uav == uav.id,
                LogRecord::Wiwi(w) => w.uav == uav.id,
                _ => false,
            })
            .cloned()
            .collect();
        let measured: Vec<LogRecord> = measurements(&scenario, &world, 5, &uav.id).collect();
        assert!(own.len() > 300, "{}: {} records", uav.id, own.len());
        assert_same(&measured, &own, uav.id.as_str());
    }
}

#[test]
fn records_come_in_time_order_with_meta_first() {
    let records = run(&hover_flyby(20.0), 1);
    assert!(matches!(records[0], LogRecord::Meta(_)));
    let times: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Pose(p) => Some(p.time),
            LogRecord::Gnss(g) => Some(g.time),
            LogRecord::Wiwi(w) => Some(w.time),
            _ => None,
        })
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn a_log_written_and_read_back_gives_identical_records() {
    let records = run(&hover_flyby(20.0), 2);
    let mut writer = LogWriter::new(Vec::new());
    for r in &records {
        writer.write(r).unwrap_or_else(|e| panic!("{e}: {r:?}"));
    }
    let bytes = writer.into_inner();
    let back: Vec<LogRecord> =
        LogReader::new(Cursor::new(bytes)).map(|r| r.unwrap_or_else(|e| panic!("{e}"))).collect();
    assert_same(&back, &records, "read back");
}

#[test]
fn each_uav_log_holds_shared_records_and_only_its_own_reports() {
    let scenario = hover_flyby(10.0);
    let sim = Simulation::new(&scenario, 4);
    let dir = std::env::temp_dir().join(format!("ultraspot-logs-{}", std::process::id()));
    let uavs: Vec<_> = scenario.uavs.iter().map(|u| u.id.clone()).collect();
    let mut logs = LogSet::create(&dir, &uavs).unwrap_or_else(|e| panic!("{e}"));
    let records: Vec<_> = sim.records().collect();
    records.iter().for_each(|r| logs.write(r).unwrap_or_else(|e| panic!("{e}")));
    logs.finish().unwrap_or_else(|e| panic!("{e}"));
    for uav in &uavs {
        let file = std::fs::File::open(log_path(&dir, uav)).unwrap_or_else(|e| panic!("{e}"));
        let read: Vec<_> = LogReader::new(std::io::BufReader::new(file))
            .map(|r| r.unwrap_or_else(|e| panic!("{e}")))
            .collect();
        let expected: Vec<_> = records.iter().filter(|r| belongs_to(r, uav)).cloned().collect();
        assert_same(&read, &expected, &format!("log of {}", uav.as_str()));
    }
    // The owner's log has no Wi-Wi reports; the visitor's has them.
    let count = |uav: usize| {
        records.iter().filter(|r| belongs_to(r, &uavs[uav]) && matches!(r, LogRecord::Wiwi(_))).count()
    };
    assert_eq!(count(0), 0);
    assert!(count(1) > 100);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_cut_mid_pass_is_the_start_of_the_full_run_plus_the_truth_of_that_pass() {
    // The visitor is inside the spot from 55.17 s to 56.67 s; the run lasts 60 s.
    let sim = Simulation::new(&hover_flyby(60.0), 1);
    let full: Vec<LogRecord> = sim.records().collect();
    let cut: Vec<LogRecord> = sim.records_until(55.5).collect();
    let (last, start) = cut.split_last().expect("records before the cut");

    assert_same(start, &full[..start.len()], "the cut run against the full one");
    let LogRecord::Truth(truth) = last else { panic!("the cut run ends with {last:?}, not the truth") };
    let cut_at = sim.scenario().timebase().time(55.5);
    assert!(truth.entry_time <= cut_at && cut_at < truth.exit_time, "{truth:?}");
    assert!(!start.iter().any(|r| matches!(r, LogRecord::Truth(_))), "no pass was complete before it");
}

#[test]
fn another_draw_of_seeds_starts_where_it_is_asked_and_the_report_says_so() {
    use ultraspot_scenarios::report::Report;
    use ultraspot_scenarios::runner::{RunOptions, plan};
    let scenario = hover_flyby(20.0);
    let seeds = |first_seed| {
        let options = RunOptions { seeds: Some(20), first_seed, ..RunOptions::default() };
        plan(&scenario, &options).unwrap_or_else(|e| panic!("{e}")).remove(0).1
    };
    assert_eq!(seeds(None), (1..=20).collect::<Vec<u64>>());
    assert_eq!(seeds(Some(21)), (21..=40).collect::<Vec<u64>>());
    let title = |first| Report::new("hover-flyby", None, 20, []).from_seed(first).to_text();
    assert!(title(21).starts_with("hover-flyby: 20 seed(s) from 21\n"), "{}", title(21));
    assert!(title(1).starts_with("hover-flyby: 20 seed(s)\n"), "{}", title(1));
}
