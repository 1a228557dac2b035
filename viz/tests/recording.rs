//! A recording of a simulated fly-by, written to a `.rrd` and read back as the viewer would.

mod support;

use std::path::PathBuf;

use support::Contents;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{DeviceId, SpotId, SpotRef, UavId};
use ultraspot_scenarios::{Scenario, Simulation};
use ultraspot_viz::Recorder;
use ultraspot_viz::paths::{self, Edge};

/// The paper's hover fly-by, shortened: 8 m at 2 m/s through the spot instead of 100 m.
fn short_flyby() -> Scenario {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/files/hover-flyby.toml");
    let text = std::fs::read_to_string(&file).expect("hover-flyby.toml is in the repository");
    let long_route = "route = { waypoints = [[-50, 5, 55], [50, 5, 55]], start_s = 5.0, speed_m_s = 1.0, accel_m_s2 = 0.5 }";
    assert!(text.contains(long_route), "hover-flyby.toml changed its route; update this test");
    let text = text.replace(
        long_route,
        "route = { waypoints = [[-4, 5, 55], [4, 5, 55]], start_s = 0.5, speed_m_s = 2.0, accel_m_s2 = 2.0 }",
    );
    Scenario::parse(&text, "short fly-by").expect("the shortened scenario parses")
}

fn id(s: &str) -> UavId {
    UavId::new(s).unwrap()
}

/// Writes `records` to a `.rrd` named after the test (tests run in parallel), checks it with the
/// stock viewer's reader (`rerun rrd verify`: the path of `run`, `simulate` and an agent's
/// `--rrd`) and reads it back.
fn record(test: &str, records: &[LogRecord]) -> Contents {
    let path = std::env::temp_dir().join(format!("ultraspot-viz-{test}-{}.rrd", std::process::id()));
    {
        let mut recorder = Recorder::save(&path).unwrap();
        for record in records {
            recorder.log_record(record).unwrap();
        }
        recorder.flush().unwrap();
    }
    support::verify_with_rerun(&path);
    let contents = Contents::from_file(&path);
    std::fs::remove_file(&path).ok();
    contents
}

#[test]
fn a_simulated_fly_by_draws_uavs_beam_spot_links_and_plots() {
    let sim = Simulation::new(&short_flyby(), 1);
    let records: Vec<LogRecord> = sim.records().collect();
    let contents = record("flyby", &records);

    let (a, b) = (id("a"), id("b"));
    let spot = SpotRef { owner: a.clone(), spot: SpotId::new("s1").unwrap() };
    let devices: Vec<DeviceId> = ["w1", "w2", "w3", "w4"].map(|d| DeviceId::new(d).unwrap()).into();
    let count = |f: &dyn Fn(&LogRecord) -> bool| records.iter().filter(|r| f(r)).count();

    // Every UAV is a hexacopter that moves with its poses, one transform per pose.
    for uav in [&a, &b] {
        assert_eq!(contents.statics[&paths::body(uav).to_string()]["Boxes3D:half_sizes"], 1);
        assert_eq!(contents.statics[&paths::arms(uav).to_string()]["LineStrips3D:strips"], 1);
        assert_eq!(contents.statics[&paths::rotors(uav).to_string()]["Cylinders3D:lengths"], 1);
        let poses = count(&|r| matches!(r, LogRecord::Pose(p) if p.uav == *uav));
        assert_eq!(contents.count(&paths::uav(uav), "Transform3D:translation"), poses, "{uav}");
    }
    // The visitor's trail is decimated: far fewer re-logs than poses, yet it is drawn.
    let b_poses = count(&|r| matches!(r, LogRecord::Pose(p) if p.uav == b));
    let trail_logs = contents.count(&paths::trail(&b), "LineStrips3D:strips");
    assert!(trail_logs > 0 && trail_logs * 5 < b_poses, "{trail_logs} trail logs for {b_poses} poses");
    // The recent trail, for the pass view, is drawn whenever the full one is.
    assert_eq!(contents.count(&paths::recent_trail(&b), "LineStrips3D:strips"), trail_logs);

    // The beam and the spot of the owner, the spot lit up while the visitor was inside.
    assert!(contents.count(&paths::beam(&spot), "Mesh3D:vertex_positions") >= 1);
    assert!(contents.count(&paths::spot(&spot), "Ellipsoids3D:half_sizes") >= 3);
    assert_eq!(
        contents.texts(&paths::spot_state(&spot)),
        ["announced", "active", "announced"],
        "the spot's state timeline"
    );
    let events = contents.texts(&paths::EVENTS.into());
    assert!(events.iter().any(|e| e == "spot a/s1: announced → active"), "{events:#?}");
    assert!(events.iter().any(|e| e.starts_with("truth: b leaves a/s1 after")), "{events:#?}");

    // Each Wi-Wi report is an RSSI and a phase point; links are drawn once both poses exist.
    for device in &devices {
        let reports = count(&|r| matches!(r, LogRecord::Wiwi(w) if w.uav == b && w.device == *device));
        assert!(reports > 0);
        assert_eq!(contents.count(&paths::rssi(&b, device), "Scalars:scalars"), reports, "{device}");
        assert_eq!(contents.count(&paths::phase(&b, device), "Scalars:scalars"), reports, "{device}");
        let links = contents.count(&paths::link(&b, device), "LineStrips3D:strips");
        assert!(links > 0 && links <= reports, "{device}: {links} links for {reports} reports");
    }
    assert!(contents.count(&paths::pose_distance(&b, &a), "Scalars:scalars") > 0);
    // Ground truth: two points per line, entry and exit.
    for edge in [Edge::Entry, Edge::Exit] {
        assert_eq!(contents.count(&paths::true_timing(&b, &spot, edge), "Scalars:scalars"), 2);
    }
    assert!(contents.count(&paths::gnss(&b), "Points3D:positions") > 0);
}

/// The recording `ultraspot-scenario run` writes of the README's fly-by (one seed), read
/// back: every panel of the blueprint has data under its origin, and the pass tells its
/// story on the timing plot and the visitor's lane.
#[test]
fn a_run_records_the_predictions_windows_and_truth_of_the_pass_on_one_scale() {
    use ultraspot_scenarios::runner::{self, RunOptions};

    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/files/hover-flyby.toml");
    let scenario = Scenario::load(&file).unwrap();
    let run =
        runner::run(&scenario, &RunOptions { seeds: Some(1), ..RunOptions::default() }, |_, _| {}).unwrap();
    let (_, records) = run.variants[0].recorded_sample().expect("seed 1 is kept");
    let contents = record("run", &records);

    // Every panel the operator sees has something under its origin.
    for (name, class) in [
        ("Pass", "3D"),
        ("Swarm", "3D"),
        ("Events", "TextLog"),
        ("States", "StateTimeline"),
        (ultraspot_viz::blueprint::TIMING_FUSION_VIEW, "TimeSeries"),
        (ultraspot_viz::blueprint::TIMING_ALL_VIEW, "TimeSeries"),
        ("Distance to the owner (m)", "TimeSeries"),
        ("Wi-Wi range to the master: from phase vs from poses (m)", "TimeSeries"),
        ("RSSI (dBm)", "TimeSeries"),
        ("Wi-Wi phase, wrapped (rad)", "TimeSeries"),
    ] {
        let view = contents.view(name);
        assert_eq!(view.class, class, "{name}");
        let origin = view.origin.trim_end_matches('/');
        assert!(
            contents.rows.keys().any(|e| e == origin || e.starts_with(&format!("{origin}/"))),
            "{name}: nothing logged under {}",
            view.origin
        );
    }

    let (a, b) = (id("a"), id("b"));
    let spot = SpotRef { owner: a.clone(), spot: SpotId::new("s1").unwrap() };
    let truth = records
        .iter()
        .find_map(|r| match r {
            LogRecord::Truth(t) => Some(t.clone()),
            _ => None,
        })
        .expect("the pass's truth");
    // The recording's zero: its first instant, a spot announcement's validity start if it
    // came before any timed record.
    let start = records
        .iter()
        .find_map(|r| match r {
            LogRecord::Spot(spot) => Some(spot.valid_from),
            r => r.time(),
        })
        .unwrap();
    let s = |t: ultraspot_protocol::CommonTime| t.nanos_since(start) as f64 * 1e-9;

    // Each method's predictions, and only those whose σ is worth plotting.
    for method in [ultraspot_protocol::EstimateMethod::Fusion, ultraspot_protocol::EstimateMethod::Rtk] {
        let rows = contents.scalars(&paths::predicted_timing(&b, &spot, method, Edge::Entry));
        assert!(rows.len() > 10, "{method:?}: {} predictions plotted", rows.len());
        for (_, v) in rows {
            let [low, at, high] = v[..] else { panic!("{v:?}: −σ, the instant, +σ") };
            assert!(low <= at && at <= high && high - low <= 4.0, "{method:?}: {v:?}");
        }
        // The last prediction before the entry is within a second of it, on the same scale.
        let before_entry = truth.entry_time.as_nanos();
        let (_, last) = rows.iter().rfind(|(t, _)| *t < before_entry).unwrap();
        assert!(
            (last[1] - s(truth.entry_time)).abs() < 1.0,
            "{method:?}: {last:?} vs {}",
            s(truth.entry_time)
        );
    }
    // The truth: flat lines at the true instants.
    for (edge, instant) in [(Edge::Entry, truth.entry_time), (Edge::Exit, truth.exit_time)] {
        let rows = contents.scalars(&paths::true_timing(&b, &spot, edge));
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|(_, v)| (v[0] - s(instant)).abs() < 1e-6), "{rows:?}");
    }
    // The windows from the live run: proposed, committed until fired, and the edges fired at
    // the committed instants.
    assert!(!contents.scalars(&paths::window_timing(&b, &spot, paths::WindowSeries::Proposed)).is_empty());
    let committed = contents.scalars(&paths::window_timing(&b, &spot, paths::WindowSeries::Committed));
    let (_, last_committed) = committed.last().expect("a committed window");
    let fired = contents.scalars(&paths::window_timing(&b, &spot, paths::WindowSeries::Fired));
    assert_eq!(fired.len(), 2, "on and off: {fired:?}");
    for ((_, edge), planned) in fired.iter().zip(last_committed) {
        assert!((edge[0] - planned).abs() < 0.005, "fired {edge:?}, committed {last_committed:?}");
    }
    // The stay inside on the timing plot: the diagonal between the true entry and exit.
    let inside = contents.scalars(&paths::inside_timing(&b, &spot));
    assert!(inside.len() >= 10, "{} poses inside", inside.len());
    for (_, v) in inside {
        assert!(v[0] >= s(truth.entry_time) - 0.1 && v[0] <= s(truth.exit_time) + 0.1, "{v:?} vs {truth:?}");
    }
    // The visitor's lane: outside from its first pose, inside at the true entry, out at the exit.
    let lane = contents.states(&paths::inside_state(&b, &spot));
    let states: Vec<&str> = lane.iter().map(|(_, s)| s.as_str()).collect();
    assert_eq!(states, ["outside", "inside", "outside"], "{lane:?}");
    let pose_period_ns = 100_000_000;
    assert!((lane[1].0 - truth.entry_time.as_nanos()).abs() <= pose_period_ns, "{lane:?} vs {truth:?}");
    assert!((lane[2].0 - truth.exit_time.as_nanos()).abs() <= pose_period_ns, "{lane:?} vs {truth:?}");
    // Wi-Wi: every device tracked from its phase, anchored at least once, against the poses.
    for device in ["w1", "w2", "w3", "w4"].map(|d| DeviceId::new(d).unwrap()) {
        let tracked = contents.scalars(&paths::range(&b, &device, paths::RangeSeries::Tracked));
        let geometric = contents.scalars(&paths::range(&b, &device, paths::RangeSeries::Geometric));
        assert_eq!(tracked.len(), geometric.len(), "{device}");
        // Anchored at the first sample, after each gap of over a second, and after each slip:
        // the paper's unwrapper loses count when the range moves λ/2 between two reports that
        // arrived, which a loss burst of the shadowed rear antennas does while approaching. A
        // wrong sign or wavelength would part from the poses by λ/2 within two reports at the
        // visitor's 1 m/s and slip at every second or third one (545 slips in 1377 reports of
        // w1, tried).
        let anchors = contents.scalars(&paths::range(&b, &device, paths::RangeSeries::Anchor));
        let slips = anchors
            .iter()
            .filter(|(at, _)| {
                let previous = tracked.iter().map(|(t, _)| *t).filter(|t| t < at).max();
                previous.is_some_and(|p| at - p <= ultraspot_viz::mapping::RANGE_GAP_NS)
            })
            .count();
        println!("{device}: {} reports, {} anchors, {slips} slips", tracked.len(), anchors.len());
        assert!(!anchors.is_empty(), "{device}: tracking starts with an anchor");
        // The front antennas face the owner on the way in and are not shadowed: they track the
        // whole approach (seed 1: no slip in ~1190 reports; the rear ones slip 15 and 65 times).
        if ["w1", "w4"].contains(&device.as_str()) {
            assert!(slips * 50 < tracked.len(), "{device}: {slips} slips in {} reports", tracked.len());
        }
    }
}
