//! Scenario files the multi-agent tests generate, beside the paper's in `scenarios/files/`.
//!
//! Visitors here carry no Wi-Wi devices: they negotiate from their routes, as every visitor
//! does until an owner is in Wi-Wi range, which keeps a dozen agents light enough for two
//! cores. Nothing wanders: wind is off, so each route-based window is the truth.

use std::fmt::Write as _;

/// Poses at 10 Hz, the low end of SPEC §4: every agent hears every other's, and no visitor
/// here needs them for an estimator.
const HEADER: &str = "origin = { lat_deg = 35.71, lon_deg = 139.49, alt_m = 40.0 }\n\
                      [wind]\nhorizontal_rms_m = 0.0\nvertical_rms_m = 0.0\n\
                      [sensors]\npose_rate_hz = 10.0\n";

/// An owner hovering at `at` (ENU, m) whose spot `spot` is 5 m north and 5 m above it.
fn owner(text: &mut String, id: &str, spot: &str, at: [f64; 3]) {
    let _ = write!(
        text,
        "\n[[uav]]\nid = \"{id}\"\nroute = {{ waypoints = [{at:?}] }}\n\
         \n[[spot]]\nid = \"{spot}\"\nowner = \"{id}\"\ncentre = {{ east = 0.0, north = 5.0, up = 5.0 }}\n"
    );
}

/// A visitor flying from `from` to `to` (ENU, m), leaving at scenario time `start_s`.
fn visitor(text: &mut String, id: &str, from: [f64; 3], to: [f64; 3], start_s: f64, speed_m_s: f64) {
    let _ = write!(
        text,
        "\n[[uav]]\nid = \"{id}\"\nroute = {{ waypoints = [{from:?}, {to:?}], start_s = {start_s:?}, \
         speed_m_s = {speed_m_s:?}, accel_m_s2 = 1.0 }}\n"
    );
}

/// Two visitors crossing owner `a`'s spot (0, 5, 55) m from opposite sides about one second
/// apart: their windows overlap, so the beam can serve only one of them.
pub fn competing_visitors() -> String {
    let mut text = format!("name = \"competing-visitors\"\n{HEADER}");
    owner(&mut text, "a", "s1", [0.0, 0.0, 50.0]);
    // b is at the spot 5 + 1 + 30 = 36 s in, c about a second later from the other side.
    visitor(&mut text, "b", [-30.0, 5.0, 55.0], [30.0, 5.0, 55.0], 5.0, 1.0);
    visitor(&mut text, "c", [31.0, 5.0, 55.3], [-31.0, 5.0, 55.3], 5.0, 1.0);
    text
}

/// Two visitors through owner `a`'s spot ten seconds apart: no conflict between them.
pub fn two_visitors_in_turn() -> String {
    let mut text = format!("name = \"two-visitors-in-turn\"\n{HEADER}");
    owner(&mut text, "a", "s1", [0.0, 0.0, 50.0]);
    visitor(&mut text, "b", [-30.0, 5.0, 55.0], [30.0, 5.0, 55.0], 5.0, 1.0);
    visitor(&mut text, "c", [-30.0, 5.0, 55.3], [30.0, 5.0, 55.3], 15.0, 1.0);
    text
}

/// Owners `a`, `c`, `d` hover 20 m apart along east with one spot each; visitors `v0`…`v9`
/// fly east through all three spots at 2 m/s, leaving 4 s after one another. Visitor i is at
/// the spot of the owner at east = x at 6 + 4i + (x + 10)/2 s: 30 passes, each window with its
/// guards (2.7 s) clear of the next visitor's.
pub const TEN_VISITORS: usize = 10;
pub const THREE_OWNERS: [&str; 3] = ["a", "c", "d"];

pub fn ten_visitors_three_owners() -> String {
    fleet("ten-visitors-three-owners", 1, THREE_OWNERS.len(), TEN_VISITORS)
}

/// `lanes` copies of the ten-by-three layout side by side, 40 m apart along north (so that
/// no visitor's route passes another lane's spots), each with `owners` owners 20 m apart
/// and `visitors` visitors leaving 4 s after one another. Owners are `a`, `c`, `d`, then
/// `o3`, `o4`, … in the first lane and `l<lane>o<i>` in the others; visitors `v<i>` and
/// `l<lane>v<i>`. Every lane ends by [`fleet_end_s`].
pub fn fleet(name: &str, lanes: usize, owners: usize, visitors: usize) -> String {
    let mut text = format!("name = \"{name}\"\n{HEADER}");
    let east_end = 20.0 * owners.saturating_sub(1) as f64 + 10.0;
    for lane in 0..lanes {
        let north = 40.0 * lane as f64;
        for i in 0..owners {
            let id = match (lane, THREE_OWNERS.get(i)) {
                (0, Some(id)) => (*id).to_owned(),
                (0, None) => format!("o{i}"),
                _ => format!("l{lane}o{i}"),
            };
            owner(&mut text, &id, "s1", [20.0 * i as f64, north, 50.0]);
        }
        for i in 0..visitors {
            let id = if lane == 0 { format!("v{i}") } else { format!("l{lane}v{i}") };
            let (from, to) = ([-10.0, north + 5.0, 55.0], [east_end, north + 5.0, 55.0]);
            visitor(&mut text, &id, from, to, 5.0 + 4.0 * i as f64, 2.0);
        }
    }
    text
}

/// Scenario time, s, by which every pass of a [`fleet`] lane of `owners` and `visitors` is
/// over: the last visitor leaves at 5 + 4 (visitors − 1) s, flies the 20 (owners − 1) + 10 m
/// to the last spot at 2 m/s, plus 1 s of ramp and 3 s for the last window and its guard.
pub const fn fleet_end_s(owners: usize, visitors: usize) -> f64 {
    6.0 + 4.0 * visitors.saturating_sub(1) as f64 + 10.0 * owners as f64 - 5.0 + 3.0
}

/// Scenario time, s, by which every pass of [`ten_visitors_three_owners`] is over.
pub const TEN_VISITORS_END_S: f64 = fleet_end_s(THREE_OWNERS.len(), TEN_VISITORS);

/// How the thirteen agents of [`ten_visitors_three_owners`] run on a two-core machine: with
/// the common clock at `speed`× (debug-built agents at 4× lose commits to starved loops once
/// anything else runs beside them; 2× held 30 of 30 at load average 8; the release-built
/// benchmark runs at 4×), and with a peer-clock tolerance of 2 s, since every clock is the
/// same host's: on a shared two-core machine (load average 12–15 measured) the agents' loops
/// lagged by up to 0.5 s of host time, which the clock check cannot tell from a skew. The
/// trigger task is woken late too: 17 ms of host time once in eight runs of the suite, beyond
/// the default 10 ms tolerance; 100 ms here (the windows of a spot are seconds apart).
pub fn ten_by_three_plan(
    scenario: std::path::PathBuf,
    topology: crate::swarm::Topology,
    speed: f64,
) -> crate::swarm::SwarmPlan {
    crate::swarm::SwarmPlan::new(scenario, speed, topology)
        .with_peer_tolerance_ns(2_000_000_000)
        .with_trigger_tolerance_ms(100.0)
}
