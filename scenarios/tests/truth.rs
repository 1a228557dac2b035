//! Ground truth: entry and exit instants solved from the beam geometry.

mod common;

use common::two_uavs;
use ultraspot_scenarios::Simulation;

/// Asserts the simulation's only pass, in scenario seconds, within 1 µs.
#[track_caller]
fn assert_pass(sim: &Simulation, entry_s: f64, exit_s: f64) {
    let truth = sim.truth();
    assert_eq!(truth.len(), 1, "{truth:?}");
    let timebase = sim.scenario().timebase();
    let (entry, exit) = (timebase.seconds(truth[0].entry_time), timebase.seconds(truth[0].exit_time));
    assert!((entry - entry_s).abs() < 1e-6, "entry {entry} s, expected {entry_s} s");
    assert!((exit - exit_s).abs() < 1e-6, "exit {exit} s, expected {exit_s} s");
}

#[test]
fn straight_flyby_past_a_hovering_owner_matches_the_closed_form() {
    // B flies east at north = 5 m, 5 m above A; the beam axis (0, 1, 1)/√2 is perpendicular to
    // the track, so B's distance from the axis is |east| and it is inside for |east| ≤ 0.9 m.
    // From rest at 0.5 m/s² B reaches 1 m/s after 2 s and 1 m, so east(t) = −49 + (t − 2) =
    // t − 51 during the cruise: entry at t − 51 = −0.9 → 50.1 s, exit at +0.9 → 51.9 s.
    let scenario = two_uavs(
        "{ waypoints = [[0, 0, 50]] }",
        "{ waypoints = [[-50, 5, 55], [50, 5, 55]], speed_m_s = 1.0, accel_m_s2 = 0.5 }",
        "",
        "",
    );
    assert_pass(&Simulation::new(&scenario, 1), 50.1, 51.9);
}

#[test]
fn counter_directional_flyby_matches_the_closed_form() {
    // Both fly at 1 m/s from 25 m either side of the meeting point; in the cruise east_B =
    // t − 26 and east_A = 26 − t, so B's offset from the moving spot is 2t − 52: entry at
    // −0.9 → 25.55 s, exit at +0.9 → 26.45 s.
    let scenario = two_uavs(
        "{ waypoints = [[25, 0, 50], [-75, 0, 50]], speed_m_s = 1.0, accel_m_s2 = 0.5 }",
        "{ waypoints = [[-25, 5, 55], [75, 5, 55]], speed_m_s = 1.0, accel_m_s2 = 0.5 }",
        "",
        "",
    );
    assert_pass(&Simulation::new(&scenario, 1), 25.55, 26.45);
}

#[test]
fn a_track_that_misses_the_footprint_has_no_truth() {
    // Shifted by (0, 1, −1) m, across the beam: at closest √2 = 1.41 m from the axis.
    let scenario =
        two_uavs("{ waypoints = [[0, 0, 50]] }", "{ waypoints = [[-50, 6, 54], [50, 6, 54]] }", "", "");
    assert!(Simulation::new(&scenario, 1).truth().is_empty());
}

#[test]
fn truth_is_emitted_in_the_record_stream_at_its_exit() {
    let scenario =
        two_uavs("{ waypoints = [[0, 0, 50]] }", "{ waypoints = [[-5, 5, 55], [5, 5, 55]] }", "", "");
    let sim = Simulation::new(&scenario, 1);
    let streamed: Vec<_> = sim
        .records()
        .filter_map(|r| match r {
            ultraspot_protocol::log::LogRecord::Truth(t) => Some(t),
            _ => None,
        })
        .collect();
    assert_eq!(streamed, sim.truth());
}
