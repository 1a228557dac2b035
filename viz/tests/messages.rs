//! The agents' own messages — estimates, plans with the windows they negotiate, and triggers —
//! as the bridge hands them to a recording, written to a `.rrd` and read back.

mod support;

use support::Contents;
use ultraspot_protocol::{
    CommonTime, Enu, Estimate, EstimateMethod, Plan, PlanEntry, PlanStatus, ScheduleId, SpotAnnouncement,
    SpotId, SpotRef, TriggerEdge, TriggerEvent, UavId, Window,
};
use ultraspot_viz::paths::{self, Edge};
use ultraspot_viz::{Recorder, WireMessage};

/// Scenario time 0 on the common clock, ns.
const START_NS: i64 = 1_735_689_600_000_000_000;

fn at(t_s: f64) -> CommonTime {
    CommonTime::from_nanos(START_NS + (t_s * 1e9) as i64)
}

fn id(s: &str) -> UavId {
    UavId::new(s).unwrap()
}

/// One pass of visitor `b` through spot `a/s1`, as the agents would publish it: the spot,
/// estimates by two methods, a plan that ranks it, one with the proposed window, one with the
/// committed window, the trigger on and off, and a last plan without the spot.
struct Pass {
    owner: UavId,
    visitor: UavId,
    spot: SpotRef,
    schedule: ScheduleId,
}

/// Estimates made by each method, one per second from 1 s.
const FUSION_ESTIMATES: usize = 5;
const RTK_ESTIMATES: usize = 3;

impl Pass {
    fn new() -> Pass {
        let owner = id("a");
        Pass {
            spot: SpotRef { owner: owner.clone(), spot: SpotId::new("s1").unwrap() },
            owner,
            visitor: id("b"),
            schedule: ScheduleId::new("k1").unwrap(),
        }
    }

    fn estimate(&self, method: EstimateMethod, t_s: f64) -> WireMessage {
        WireMessage::Estimate(Estimate {
            uav: self.visitor.clone(),
            spot: self.spot.clone(),
            method,
            time: at(t_s),
            entry_time: at(8.0),
            exit_time: at(9.5),
            entry_sigma_ns: 50_000_000,
            exit_sigma_ns: 80_000_000,
            distance_m: 10.0 - t_s,
        })
    }

    fn plan(&self, t_s: f64, entries: Vec<PlanEntry>) -> WireMessage {
        WireMessage::Plan(Plan { uav: self.visitor.clone(), time: at(t_s), entries })
    }

    fn trigger(&self, edge: TriggerEdge, planned_s: f64) -> WireMessage {
        WireMessage::Trigger(TriggerEvent {
            uav: self.owner.clone(),
            schedule: self.schedule.clone(),
            visitor: self.visitor.clone(),
            spot: self.spot.clone(),
            epoch: 1,
            edge,
            planned_time: at(planned_s),
            actual_time: at(planned_s + 12e-6),
        })
    }

    fn messages(&self) -> Vec<WireMessage> {
        let spot = SpotAnnouncement {
            owner: self.owner.clone(),
            spot: self.spot.spot.clone(),
            epoch: 1,
            beam_origin: Enu::new(0.0, 0.0, 50.0),
            centre: Enu::new(0.0, 5.0, 55.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: at(0.0),
            valid_until: at(60.0),
            withdrawn: false,
            transmitter_offset: None,
        };
        let window = Window {
            schedule: self.schedule.clone(),
            visitor: self.visitor.clone(),
            spot: self.spot.clone(),
            epoch: 1,
            on_time: at(8.0),
            off_time: at(9.5),
            guard_ns: 50_000_000,
            commit_deadline: at(7.0),
        };
        let entry = |status, window| PlanEntry {
            spot: self.spot.clone(),
            entry_time: at(8.0),
            exit_time: at(9.5),
            status,
            window,
        };
        let mut messages = vec![WireMessage::Spot(spot)];
        for k in 0..FUSION_ESTIMATES {
            messages.push(self.estimate(EstimateMethod::Fusion, 1.0 + k as f64));
            if k < RTK_ESTIMATES {
                messages.push(self.estimate(EstimateMethod::Rtk, 1.0 + k as f64));
            }
        }
        messages.extend([
            self.plan(5.5, vec![entry(PlanStatus::Ranked, None)]),
            self.plan(6.0, vec![entry(PlanStatus::Negotiating, Some(window.clone()))]),
            // The same proposal a second later: told once.
            self.plan(6.5, vec![entry(PlanStatus::Negotiating, Some(window.clone()))]),
            self.plan(7.0, vec![entry(PlanStatus::Committed, Some(window))]),
            self.trigger(TriggerEdge::On, 8.0),
            self.trigger(TriggerEdge::Off, 9.5),
            self.plan(10.0, vec![]),
        ]);
        messages
    }
}

/// Writes `messages` to a `.rrd` named after the test (tests run in parallel) and reads it back.
fn record(test: &str, messages: &[WireMessage]) -> Contents {
    let path = std::env::temp_dir().join(format!("ultraspot-viz-{test}-{}.rrd", std::process::id()));
    {
        let mut recorder = Recorder::save(&path).unwrap();
        for message in messages {
            recorder.log_message(message).unwrap();
        }
        recorder.flush().unwrap();
    }
    let contents = Contents::from_file(&path);
    std::fs::remove_file(&path).ok();
    contents
}

/// What the live bridge writes, wire messages only, is a recording the stock viewer reads.
#[test]
fn a_recording_of_wire_messages_passes_rerun_verify() {
    let path = std::env::temp_dir().join(format!("ultraspot-viz-verify-{}.rrd", std::process::id()));
    {
        let mut recorder = Recorder::save(&path).unwrap();
        recorder.log_liveliness(&id("a"), true, None).unwrap();
        for message in &Pass::new().messages() {
            recorder.log_message(message).unwrap();
        }
        recorder.flush().unwrap();
    }
    support::verify_with_rerun(&path);
    std::fs::remove_file(&path).ok();
}

#[test]
fn estimates_are_plotted_per_visitor_spot_method_and_edge() {
    let pass = Pass::new();
    let contents = record("estimates", &pass.messages());
    let (b, spot) = (&pass.visitor, &pass.spot);

    assert_eq!(
        paths::predicted_timing(b, spot, EstimateMethod::Fusion, Edge::Entry).to_string(),
        "/plots/timing/fusion/b/a/s1/entry",
        "the layout of the timing plots"
    );
    let timing: Vec<&str> =
        contents.rows.keys().map(String::as_str).filter(|p| p.starts_with("/plots/timing/")).collect();
    assert_eq!(
        timing,
        [
            "/plots/timing/fusion/b/a/s1/entry",
            "/plots/timing/fusion/b/a/s1/exit",
            "/plots/timing/rtk/b/a/s1/entry",
            "/plots/timing/rtk/b/a/s1/exit",
            "/plots/timing/window/b/a/s1/committed",
            "/plots/timing/window/b/a/s1/proposed",
        ]
    );
    // One row per estimate, each the predicted instant and its ±σ band.
    for (method, estimates) in
        [(EstimateMethod::Fusion, FUSION_ESTIMATES), (EstimateMethod::Rtk, RTK_ESTIMATES)]
    {
        for edge in [Edge::Entry, Edge::Exit] {
            let path = paths::predicted_timing(b, spot, method, edge);
            assert_eq!(contents.count(&path, "Scalars:scalars"), estimates, "{path}");
            assert_eq!(contents.statics[&path.to_string()]["SeriesLines:names"], 1, "{path} is styled once");
        }
        let distance = paths::estimated_distance(b, &pass.owner, method);
        assert_eq!(contents.count(&distance, "Scalars:scalars"), estimates, "{distance}");
    }
}

#[test]
fn a_negotiated_and_fired_schedule_is_a_state_timeline_and_a_story_in_the_events() {
    let pass = Pass::new();
    let contents = record("schedule", &pass.messages());

    let schedule = paths::schedule_state(&pass.visitor, &pass.schedule);
    assert_eq!(schedule.to_string(), "/states/schedules/b/k1");
    assert_eq!(
        contents.texts(&schedule),
        ["proposed", "committed", "on", "done"],
        "the schedule's life, as the plans tell it"
    );
    // The spot follows the plan and the schedule, and falls back once the plan lets it go.
    assert_eq!(
        contents.texts(&paths::spot_state(&pass.spot)),
        ["announced", "ranked", "scheduled", "committed", "announced"],
        "the spot's state timeline"
    );
    assert_eq!(contents.count(&paths::route(&pass.visitor), "LineStrips3D:strips"), 5, "one route per plan");

    let events = contents.texts(&paths::EVENTS.into());
    for expected in [
        "plan of b: a/s1 ranked in 2.5 s",
        "b proposes k1 for a/s1 (epoch 1): on in 2.000 s for 1.500 s, guard 50 ms",
        "b commits k1 for a/s1 (epoch 1): on in 1.000 s for 1.500 s, guard 50 ms",
        "spot a/s1: scheduled → committed",
        "a switched on for k1 (b → a/s1), +12.0 µs from plan",
        "a switched off for k1 (b → a/s1), +12.0 µs from plan",
    ] {
        assert!(events.iter().any(|e| e == expected), "no event {expected:?} in {events:#?}");
    }
}

/// Every row of a timing series of the pass: (ns, values).
fn timing_rows(contents: &Contents, path: rerun::EntityPath) -> Vec<Vec<f64>> {
    contents.scalars(&path).iter().map(|(_, v)| v.clone()).collect()
}

#[test]
fn predictions_windows_and_fired_edges_are_instants_on_one_scale() {
    let pass = Pass::new();
    let mut messages = pass.messages();
    // The visitor's own trigger edges, as the owner's.
    let visitor = pass.visitor.clone();
    for message in &mut messages {
        if let WireMessage::Trigger(t) = message {
            t.uav = visitor.clone();
        }
    }
    let contents = record("instants", &messages);
    let (b, spot) = (&pass.visitor, &pass.spot);

    // The spot's validity start (scenario second 0) is the recording's first instant: the
    // fusion's entry at second 8 is 8 s on the plot, σ 50 ms either side.
    let entry = timing_rows(&contents, paths::predicted_timing(b, spot, EstimateMethod::Fusion, Edge::Entry));
    assert_eq!(entry.len(), FUSION_ESTIMATES);
    for row in &entry {
        assert!(row.iter().zip([7.95, 8.0, 8.05]).all(|(v, want)| (v - want).abs() < 1e-9), "{row:?}");
    }
    let window = |series| timing_rows(&contents, paths::window_timing(b, spot, series));
    assert_eq!(window(paths::WindowSeries::Proposed), [vec![8.0, 9.5]], "the proposal, once");
    // Committed when a plan first carried it committed, then drawn on to each edge fired.
    assert_eq!(window(paths::WindowSeries::Committed), vec![vec![8.0, 9.5]; 3]);
    let fired = window(paths::WindowSeries::Fired);
    assert_eq!(fired.len(), 2);
    assert!((fired[0][0] - 8.000012).abs() < 1e-9 && (fired[1][0] - 9.500012).abs() < 1e-9, "{fired:?}");
}

#[test]
fn a_prediction_with_seconds_of_sigma_is_not_plotted() {
    let pass = Pass::new();
    let WireMessage::Estimate(mut vague) = pass.estimate(EstimateMethod::Route, 1.0) else { unreachable!() };
    vague.entry_sigma_ns = 5_000_000_000;
    let contents = record("vague", &[pass.messages()[0].clone(), WireMessage::Estimate(vague)]);
    let path = paths::predicted_timing(&pass.visitor, &pass.spot, EstimateMethod::Route, Edge::Entry);
    assert_eq!(contents.count(&path, "Scalars:scalars"), 0);
    assert_eq!(
        contents.count(
            &paths::estimated_distance(&pass.visitor, &pass.owner, EstimateMethod::Route),
            "Scalars:scalars"
        ),
        0
    );
}

#[test]
fn liveliness_goes_on_the_swarms_clock_and_waits_for_it() {
    let (mut recorder, storage) = Recorder::memory().unwrap();
    let pass = Pass::new();
    // Heard before any message: no instant of the swarm's clock is known yet.
    recorder.log_liveliness(&pass.owner, true, None).unwrap();
    for message in &pass.messages()[..2] {
        recorder.log_message(message).unwrap();
    }
    recorder.log_liveliness(&pass.owner, false, None).unwrap();
    recorder.flush().unwrap();
    let contents = Contents::from_messages(storage.take());
    let online = contents.states(&paths::uav_state(&pass.owner));
    // Online at the first message's instant (the spot, second 0), offline at the latest one
    // (the first estimate, second 1): nothing on the ground station's own clock.
    assert_eq!(
        online,
        [(at(0.0).as_nanos(), "online".to_owned()), (at(1.0).as_nanos(), "offline".to_owned())]
    );
}

#[test]
fn a_window_that_leaves_the_plan_unfired_is_aborted_and_one_the_log_told_is_not_told_again() {
    let pass = Pass::new();
    let mut messages: Vec<WireMessage> =
        pass.messages().into_iter().filter(|m| !matches!(m, WireMessage::Trigger(_))).collect();
    // The plan at second 7 (committed) is told again: nothing new.
    let repeated = messages.iter().rfind(|m| matches!(m, WireMessage::Plan(p) if !p.entries.is_empty()));
    let repeated = repeated.cloned().unwrap();
    messages.insert(messages.len() - 1, repeated);
    let contents = record("unfired", &messages);
    assert_eq!(
        contents.texts(&paths::schedule_state(&pass.visitor, &pass.schedule)),
        ["proposed", "committed", "aborted"],
        "the last plan has no window for k1, which never fired"
    );
    let events = contents.texts(&paths::EVENTS.into());
    assert_eq!(events.iter().filter(|e| e.starts_with("b commits k1")).count(), 1, "{events:#?}");
    assert!(events.iter().any(|e| e == "b k1 (epoch 1): left the plan before it fired"), "{events:#?}");
}
