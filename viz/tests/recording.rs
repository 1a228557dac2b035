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

#[test]
fn a_simulated_fly_by_draws_uavs_beam_spot_links_and_plots() {
    let sim = Simulation::new(&short_flyby(), 1);
    let records: Vec<LogRecord> = sim.records().collect();
    let path = std::env::temp_dir().join(format!("ultraspot-viz-flyby-{}.rrd", std::process::id()));
    {
        let mut recorder = Recorder::save(&path).unwrap();
        for record in &records {
            recorder.log_record(record).unwrap();
        }
        recorder.flush().unwrap();
    }
    let contents = Contents::from_file(&path);
    std::fs::remove_file(&path).ok();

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
