//! Two `ultraspot agent` processes on loopback play the paper's hover fly-by from the sim
//! source at 10× speed: the visitor ranks the owner's spot, they negotiate and commit one
//! window, and both fire it, on and off, on the common clock.

use std::collections::BTreeMap;
use std::time::Duration;

use ultraspot_agent::node::ESTIMATE_PERIOD_NS;
use ultraspot_protocol::lifecycle::{ScheduleChange, ScheduleRecord};
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{Estimate, Plan, TriggerEdge, TriggerEvent};
use ultraspot_tests::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn owner_and_visitor_commit_one_window_and_both_fire_it() {
    let configs = workspace().join("configs/hover-flyby");
    let logs = std::env::temp_dir().join(format!("ultraspot-flyby-{}", std::process::id()));
    let (owner_port, visitor_port) = (free_port(), free_port());
    // The binary is built before the clock starts, so the lead only covers process start-up.
    let _ = ultraspot_binary();
    let start = format!("{}", sim_start_in(Duration::from_secs(3)));
    let owner = AgentProcess::start(
        "owner",
        &configs.join("owner.toml"),
        &["--listen".into(), endpoint(owner_port), "--sim-start".into(), start.clone()],
        &logs,
    );
    let visitor = AgentProcess::start(
        "visitor",
        &configs.join("visitor.toml"),
        &[
            "--listen".into(),
            endpoint(visitor_port),
            "--connect".into(),
            endpoint(owner_port),
            "--sim-start".into(),
            start,
        ],
        &logs,
    );
    let observer = Observer::connect(&[owner_port, visitor_port]).await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;
    let mut plans = observer.watch::<Plan>("swarm/b/plan").await;
    let mut estimates = observer.watch::<Estimate>("swarm/b/estimate/**").await;

    // The pass is at 55 s of scenario time: 5.5 s after the start at 10×, plus the lead.
    let fired: Vec<TriggerEvent> =
        collect(&mut triggers, 4, Duration::from_secs(40)).await.into_iter().map(|(_, e)| e).collect();
    // Every plan heard since the start: the subscription buffers them.
    let plans: Vec<Plan> = std::iter::from_fn(|| plans.try_recv().ok()).map(|(_, p)| p).collect();
    let estimates = collect(&mut estimates, 10, Duration::from_secs(1)).await;
    let (owner_log, visitor_log) = (owner.output(), visitor.output());
    let owner_exit = owner.stop(Duration::from_secs(5));
    let visitor_flight = visitor.flight_log.clone().expect("an agent has a flight log");
    let visitor_exit = visitor.stop(Duration::from_secs(5));
    let visitor_records = read_flight_log(&visitor_flight);
    observer.close().await;

    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");
    assert_eq!(fired.len(), 4, "two edges on each UAV; got {fired:#?}\n{context}");
    let mut by_uav: BTreeMap<&str, Vec<&TriggerEvent>> = BTreeMap::new();
    for event in &fired {
        by_uav.entry(event.uav.as_str()).or_default().push(event);
    }
    assert_eq!(by_uav.keys().copied().collect::<Vec<_>>(), ["a", "b"], "{context}");
    let edge = |uav: &str, edge: TriggerEdge| {
        *by_uav[uav].iter().find(|e| e.edge == edge).unwrap_or_else(|| panic!("{uav} fired no {edge:?}"))
    };
    let (a_on, a_off, b_on, b_off) = (
        edge("a", TriggerEdge::On),
        edge("a", TriggerEdge::Off),
        edge("b", TriggerEdge::On),
        edge("b", TriggerEdge::Off),
    );
    // One schedule, one window on both UAVs (a reshape applied by the owner just before the
    // switch-on may stamp its edge with the next epoch: the instants decide).
    assert_eq!(a_on.schedule, b_on.schedule);
    assert_eq!(a_on.planned_time, b_on.planned_time, "t_on agrees");
    assert_eq!(a_off.planned_time, b_off.planned_time, "t_off agrees");
    for (on, off) in [(a_on, a_off), (b_on, b_off)] {
        assert!(on.actual_time >= on.planned_time, "never early: {on:?}");
        assert!(on.actual_time < off.planned_time, "switched on inside the window: {on:?}");
        assert!(off.actual_time >= off.planned_time, "never early: {off:?}");
        let window_ns = off.planned_time.nanos_since(on.planned_time);
        assert!(off.actual_time.nanos_since(off.planned_time) < window_ns, "off near its instant: {off:?}");
        println!(
            "{} on {:+} ns, off {:+} ns (common clock, 10× sim)",
            on.uav,
            on.lateness_ns(),
            off.lateness_ns()
        );
    }
    // The spot passed, it may have left the plan; the visitor ranked it while it was ahead.
    let proposed: Vec<String> = visitor_records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Schedule(ScheduleRecord { change: ScheduleChange::Proposed { window }, .. }) => {
                Some(format!("{}/{}", window.spot.owner, window.spot.spot))
            }
            _ => None,
        })
        .collect();
    assert_eq!(proposed, ["a/s1"], "the visitor proposed one window, for a's spot\n{context}");
    // What observers see of the negotiation: each plan carries the window the visitor held for
    // the spot at that instant, the latest its flight log recorded.
    let logged_windows: Vec<(ultraspot_protocol::CommonTime, &ultraspot_protocol::Window)> = visitor_records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Schedule(s) => s.change.window().map(|w| (s.time, w)),
            _ => None,
        })
        .collect();
    let mut committed_in_plans = 0;
    for plan in &plans {
        for entry in &plan.entries {
            let Some(window) = &entry.window else { continue };
            let held =
                logged_windows.iter().rev().find(|(t, w)| *t <= plan.time && w.schedule == window.schedule);
            assert_eq!(
                held.map(|(_, w)| *w),
                Some(window),
                "plan at {} vs the flight log\n{context}",
                plan.time
            );
            assert_eq!(window.schedule, b_on.schedule, "one schedule\n{context}");
            committed_in_plans += usize::from(entry.status == ultraspot_protocol::PlanStatus::Committed);
        }
    }
    assert!(committed_in_plans > 0, "no plan of {} carried the committed window\n{context}", plans.len());
    println!(
        "plans seen: {} ({committed_in_plans} entries with the committed window); estimates: {}",
        plans.len(),
        estimates.len()
    );
    assert!(!estimates.is_empty(), "the visitor publishes its estimates\n{context}");
    // One spot: its estimates are at least a publishing period apart.
    let times: Vec<_> = estimates.iter().map(|(_, e)| e.time).collect();
    assert!(
        times.windows(2).all(|w| w[1].nanos_since(w[0]) >= ESTIMATE_PERIOD_NS),
        "at most one estimate per {ESTIMATE_PERIOD_NS} ns: {times:?}"
    );
    assert!(
        owner_exit.success() && visitor_exit.success(),
        "clean exits on SIGTERM: {owner_exit:?} {visitor_exit:?}\n{context}"
    );
}
