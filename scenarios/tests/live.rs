//! The agents' own cores, flown in process on the scenario clock (`live`): their fired windows
//! cover the passes, the owner fires what the visitor fires, and a seed flies the same way twice.

use std::path::Path;

use ultraspot_scenarios::live::{LiveOptions, LivePass, fly};
use ultraspot_scenarios::{NetworkConfig, Scenario, Simulation};

fn load(file: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("files").join(file);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn flown(scenario: &Scenario, seed: u64) -> Vec<LivePass> {
    flown_with(scenario, seed, &LiveOptions::default())
}

fn flown_with(scenario: &Scenario, seed: u64, options: &LiveOptions) -> Vec<LivePass> {
    let records: Vec<_> = Simulation::new(scenario, seed).records().collect();
    fly(scenario, &records, &LiveOptions { seed, ..options.clone() }).unwrap_or_else(|e| panic!("{e}"))
}

/// Where `pass`'s fired window put its edges against the true ones, for a failure's message.
fn edges(pass: &LivePass) -> String {
    let ms = |ns: Option<i64>| ns.map(|ns| ns as f64 / 1e6);
    format!(
        "{}'s pass through {}/{}: on {:?} ms, off {:?} ms from the true edges",
        pass.truth.uav,
        pass.truth.spot.owner,
        pass.truth.spot.spot,
        ms(pass.on_error_ns()),
        ms(pass.off_error_ns())
    )
}

/// Both sides fired the same window for `pass`, with less than `max_waste` of its beam time
/// spent with nobody inside.
#[track_caller]
fn assert_fired_by_both(pass: &LivePass, what: &str, max_waste: f64) {
    assert!(
        pass.fired.is_some() && pass.owner_fired == pass.fired,
        "{what}: {}: fired {:?}, the owner {:?}",
        edges(pass),
        pass.fired,
        pass.owner_fired
    );
    assert!(
        pass.waste().is_some_and(|w| w < max_waste),
        "{what}: {}: {:?} of the beam time wasted",
        edges(pass),
        pass.waste()
    );
}

/// Every pass is covered whole, both sides firing the same window with less than
/// `max_waste` of its beam time wasted.
#[track_caller]
fn assert_covered(passes: &[LivePass], what: &str, max_waste: f64) {
    for pass in passes {
        assert_fired_by_both(pass, what, max_waste);
        assert!(pass.covered(), "{what}: {} is not covered whole", edges(pass));
    }
}

#[test]
fn the_windows_the_agents_fire_cover_the_passes_of_both_fly_bys() {
    // Each edge of a window is 2σ of an honest σ out: about one pass in fifty loses a few ms of
    // an edge. So of these ten passes (seeds 1–5 of each fly-by) at most one is not covered
    // whole, and none loses more than 2 % of its stay (at 1 m/s a miss of 36 ms, three σ
    // beyond the window's edge), while both sides fire the same window every time.
    let mut uncovered = Vec::new();
    for file in ["hover-flyby.toml", "counter-flyby.toml"] {
        let scenario = load(file);
        for seed in 1..=5 {
            let passes = flown(&scenario, seed);
            assert_eq!(passes.len(), 1, "{file} seed {seed}");
            let pass = &passes[0];
            let what = format!("{file} seed {seed}");
            assert_fired_by_both(pass, &what, 0.3);
            assert!(
                pass.covered_share() >= 0.98,
                "{what}: {}: {:.3} of the stay covered",
                edges(pass),
                pass.covered_share()
            );
            if !pass.covered() {
                uncovered.push(format!("{what}: {}", edges(pass)));
            }
        }
    }
    assert!(uncovered.len() <= 1, "not covered whole: {uncovered:#?}");
}

#[test]
fn with_rtk_lost_after_the_lock_the_schedule_outlives_the_wandering_gnss_placement() {
    // From 8 s both UAVs fly on plain GNSS poses, metres off: placed from them, the 0.9 m spot
    // moved off and back onto the visitor's route, and each time the schedule was abandoned
    // (1 of 20 seeds fired before the ranking widened the footprint by the placement error).
    // Every seed now fires one window on both sides, and covers the whole pass: without RTK
    // the cross-track offsets are known to decimetres, and until each edge's σ carried them
    // through the chord's slope a pass in four to seven was predicted too short, entry late
    // and exit early (scenarios/README.md).
    for file in ["hover-flyby-rtk-lost.toml", "counter-flyby-rtk-lost.toml"] {
        let scenario = load(file);
        for seed in 1..=5 {
            let passes = flown(&scenario, seed);
            assert_eq!(passes.len(), 1, "{file} seed {seed}");
            assert_covered(&passes, &format!("{file} seed {seed}"), 0.4);
        }
    }
}

#[test]
fn a_switch_on_moved_too_late_to_commit_keeps_the_committed_window() {
    // Seed 13 on plain GNSS: 3.4 s before the committed switch-on the estimate moved it 3.2 s
    // earlier, 0.34 s ahead. The revision that asked for it had 37 ms to commit and lapsed on
    // both sides: nothing fired. The committed window holds now, and covers the pass.
    let file = "hover-flyby-gnss-only.toml";
    let passes = flown(&load(file), 13);
    assert_eq!(passes.len(), 1, "{file} seed 13");
    assert_covered(&passes, &format!("{file} seed 13"), 0.5);
}

#[test]
fn with_rtk_lost_a_heading_from_two_gnss_antennas_narrows_the_windows_it_still_covers() {
    // Without RTK the cross-track offsets near the spot come from the bearing the devices
    // measure in the body frame, turned into the world by the autopilot's heading: 2° off at
    // 7 m is 25 cm. Told its heading errs by 0.5°, not 2°, the agent's σ and its windows
    // shrink (20 seeds: waste 25 → 14 % in hover, 21 → 13 % in counter; scenarios/README.md).
    for base in ["hover-flyby-rtk-lost", "counter-flyby-rtk-lost"] {
        let mean_waste = |file: &str| -> f64 {
            let scenario = load(file);
            let wastes: Vec<f64> = (1..=5)
                .map(|seed| {
                    let passes = flown(&scenario, seed);
                    assert_eq!(passes.len(), 1, "{file} seed {seed}");
                    // Any waste: its mean is what the two headings compare.
                    assert_covered(&passes, &format!("{file} seed {seed}"), 1.0);
                    passes[0].waste().unwrap_or(1.0)
                })
                .collect();
            wastes.iter().sum::<f64>() / wastes.len() as f64
        };
        let magnetometer = mean_waste(&format!("{base}.toml"));
        let two_antennas = mean_waste(&format!("{base}-gnss-heading.toml"));
        assert!(
            two_antennas < 0.75 * magnetometer,
            "{base}: mean waste {two_antennas:.3} with a 0.5° heading against {magnetometer:.3} with 2°"
        );
    }
}

#[test]
fn the_ground_stations_spots_ranged_against_the_first_stations_master_are_all_flown() {
    // B's devices lock to A's master only; C's and D's spots lie 3 and 6 m further along.
    let scenario = load("three-ground-spots.toml");
    let passes = flown(&scenario, 1);
    let owners: Vec<&str> = passes.iter().map(|p| p.truth.spot.owner.as_str()).collect();
    assert_eq!(owners, ["a", "c", "d"]);
    assert_covered(&passes, "three-ground-spots seed 1", 0.3);
}

#[test]
fn on_a_link_slower_than_the_commit_lock_allows_for_the_committed_window_is_reshaped_not_lost() {
    // 60 ms each way (within the peer-clock check's 100 ms): a revision and its commit take
    // 240 ms, more than the 100 ms between the commit lock (400 ms before switch-on) and the
    // commit deadline (300 ms). Revising that late would release the committed window on both
    // sides and miss the deadline; the visitor reshapes it instead.
    let scenario = load("hover-flyby.toml");
    let network = NetworkConfig { latency_ms: 60.0, jitter_ms: 0.0, ..NetworkConfig::default() };
    let slow = LiveOptions { network: Some(network), ..LiveOptions::default() };
    for seed in 1..=3 {
        let passes = flown_with(&scenario, seed, &slow);
        assert_eq!(passes.len(), 1, "seed {seed}");
        assert_covered(&passes, &format!("hover-flyby seed {seed}, 60 ms each way"), 0.3);
    }
}

#[test]
fn over_the_default_fading_link_95_percent_of_passes_are_covered_whole() {
    // 20 ms, 10 ms of mean jitter and a tenth of the peers' poses lost in half-second bursts.
    // Before the fusion stopped integrating the anchor's held velocity over lost poses, 74 of
    // these 80 passes were covered whole (counter-flyby 36 of 40); then 79; with the chord's
    // slope in σ, 80.
    let mut covered = 0;
    let mut passes = 0;
    for file in ["hover-flyby.toml", "counter-flyby.toml"] {
        let scenario = load(file);
        for seed in 1..=40 {
            let flown = flown(&scenario, seed);
            assert_eq!(flown.len(), 1, "{file} seed {seed}");
            passes += 1;
            covered += usize::from(flown[0].covered());
        }
    }
    assert!(covered * 100 >= passes * 95, "{covered} of {passes} passes covered whole");
}

#[test]
fn a_seed_flies_the_same_way_twice() {
    let scenario = load("hover-flyby.toml");
    assert_eq!(flown(&scenario, 3), flown(&scenario, 3));
}
