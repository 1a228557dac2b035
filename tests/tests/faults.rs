//! Swarms under injected faults: negotiation messages lost or held back, an owner killed
//! mid-negotiation, the router killed and restarted, a visitor's clock skewed. Whatever happens, [`check_windows`] holds: nothing fires outside
//! its window, for one side only, or after its schedule ended.

use std::time::{Duration, UNIX_EPOCH};

use ultraspot_protocol::lifecycle::{PeerChange, ScheduleChange};
use ultraspot_protocol::{AbortReason, PlanStatus};
use ultraspot_tests::scenarios;
use ultraspot_tests::swarm::*;
use ultraspot_tests::workspace;

/// Zenoh's default link lease (`transport/link/tx/lease`), within which a peer that vanished
/// without a word must be noticed.
const LEASE: Duration = Duration::from_secs(10);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_30_percent_loss_at_least_95_percent_of_schedules_commit() {
    // Every agent drops 30 % of the requests and replies it sends: a round trip survives
    // with probability 0.49.
    let faults = Faults { drop_negotiation: 0.3, ..Faults::default() };
    // The same host-load allowance on the clock check as the thirteen-agent swarm (see
    // `scenarios::ten_by_three_plan`): loss, not the check, is under test here.
    let plan =
        SwarmPlan::new(workspace().join("scenarios/files/three-ground-spots.toml"), 10.0, Topology::Router)
            .with_faults_everywhere(&faults)
            .with_peer_tolerance_ns(2_000_000_000);
    let mut swarm = Swarm::start("loss-30", &plan).await;
    swarm.run_until(62.0).await;
    let logs = swarm.stop().await;
    let windows = check_windows(&logs.all_fired(), &logs);
    let proposed =
        logs.schedules("b").iter().filter(|r| matches!(r.change, ScheduleChange::Proposed { .. })).count();
    let dropped: Vec<(&String, u64)> =
        logs.records.keys().filter_map(|uav| Some((uav, logs.summary(uav)?.negotiation_dropped))).collect();
    println!(
        "{} of {proposed} schedules committed and fired at 30 % loss; dropped {dropped:?}",
        windows.len()
    );
    // The loss must have happened: a fault injection that drops nothing passes the rest.
    let dropped_total: u64 = dropped.iter().map(|(_, n)| n).sum();
    assert!(
        dropped.len() >= 4 && dropped_total > 0,
        "each of the four agents reports its drops, and some were dropped: {dropped:?}\n{}",
        logs.context()
    );
    assert!(proposed >= 3, "b proposed for each of the three spots\n{}", logs.context());
    assert!(
        windows.len() * 100 >= proposed * 95,
        "{} of {proposed} schedules fired\n{}",
        windows.len(),
        logs.context()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_owner_s_schedule_is_aborted_within_the_lease_and_never_fires() {
    let plan = SwarmPlan::new(workspace().join("scenarios/files/hover-flyby.toml"), 10.0, Topology::Peers);
    let mut swarm = Swarm::start("kill-owner", &plan).await;
    // Negotiation starts 20 s before the pass (at about 55 s): kill a once b's plan shows it.
    let negotiating = swarm
        .wait_for_plan("b", 50.0, |e| matches!(e.status, PlanStatus::Negotiating | PlanStatus::Committed))
        .await;
    assert!(negotiating.is_some(), "b negotiates with a before the pass");
    let killed = swarm.kill("a");
    swarm.run_until(60.0).await;
    let logs = swarm.stop().await;
    let fired = logs.all_fired();
    check_windows(&fired, &logs);
    let aborted = logs
        .ended("b")
        .into_iter()
        .find(|e| matches!(e.change, ScheduleChange::Aborted { reason: AbortReason::PeerLost, .. }));
    let Some(aborted) = aborted else { panic!("b aborted its schedule when a vanished\n{}", logs.context()) };
    let killed_s = killed.duration_since(UNIX_EPOCH).expect("after 1970").as_secs_f64();
    let latency =
        Duration::from_secs_f64(logs.host_s_between(logs.common_at(killed_s), aborted.time).max(0.0));
    println!("b aborted {} {latency:?} after a was killed (lease {LEASE:?})", aborted.schedule);
    assert!(latency < LEASE, "aborted {latency:?} after the kill, beyond the {LEASE:?} lease");
    assert!(
        fired.iter().all(|e| e.schedule != aborted.schedule),
        "nothing fired for the aborted schedule: {fired:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_visitor_whose_clock_is_skewed_beyond_the_tolerance_never_commits() {
    let dir = test_dir("skew-scenario");
    let scenario = write_scenario(&dir, "two-visitors-in-turn", &scenarios::two_visitors_in_turn());
    // c's clock reads 3 s of common time ahead: 300 ms at 10×, beyond the 100 ms tolerance.
    let plan = SwarmPlan::new(scenario, 10.0, Topology::Peers)
        .with_faults("c", Faults { clock_skew_ns: 3_000_000_000, ..Faults::default() });
    let mut swarm = Swarm::start("skew", &plan).await;
    swarm.run_until(52.0).await;
    let logs = swarm.stop().await;
    let windows = check_windows(&logs.all_fired(), &logs);
    let visitors: Vec<&str> = windows.iter().map(|w| w.visitor.as_str()).collect();
    assert_eq!(visitors, ["b"], "b, on time, commits; c never does\n{}", logs.context());
    assert!(
        logs.peers("c").iter().any(|p| matches!(p.change, PeerChange::ClocksDisagree { .. })),
        "c finds out\n{}",
        logs.context()
    );
    assert!(logs.armed("c").is_empty(), "c arms nothing");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_the_router_is_killed_and_restarted_the_clients_reconnect_and_commit_again() {
    // b passes the spots of a, c and d at about 51, 54 and 57 s and negotiates from about
    // 20 s before each; the router dies once b's plan shows a schedule open or committed
    // (about 31 s; later when the host is loaded and b lags), and is back 5 s (0.5 s of host
    // time) later on the same port.
    let plan =
        SwarmPlan::new(workspace().join("scenarios/files/three-ground-spots.toml"), 10.0, Topology::Router);
    let mut swarm = Swarm::start("router-restart", &plan).await;
    let open = swarm
        .wait_for_plan("b", 45.0, |e| matches!(e.status, PlanStatus::Negotiating | PlanStatus::Committed))
        .await;
    assert!(open.is_some(), "b negotiates a schedule before the router goes");
    let killed = swarm.kill_router();
    tokio::time::sleep(Duration::from_millis(500)).await;
    swarm.restart_router();
    let restarted = std::time::SystemTime::now();
    swarm.run_until(62.0).await;
    let logs = swarm.stop().await;
    let windows = check_windows(&logs.all_fired(), &logs);
    let to_unix_s =
        |t: std::time::SystemTime| t.duration_since(UNIX_EPOCH).expect("after 1970").as_secs_f64();
    let restarted_common = logs.common_at(to_unix_s(restarted));
    let lost: Vec<Ended> = logs
        .ended("b")
        .into_iter()
        .filter(|e| {
            matches!(e.change, ScheduleChange::Aborted { .. }) && e.time >= logs.common_at(to_unix_s(killed))
        })
        .collect();
    let after: Vec<&FiredWindow> = windows.iter().filter(|w| w.on.planned_time > restarted_common).collect();
    println!(
        "router killed at scenario {:.1} s and back at {:.1} s; b aborted {lost:?}; {} of {} windows fired after the restart",
        logs.scenario_s_at(to_unix_s(killed)),
        logs.scenario_s_at(to_unix_s(restarted)),
        after.len(),
        windows.len()
    );
    assert!(
        !lost.is_empty(),
        "losing the router loses every peer: b aborts what it had open\n{}",
        logs.context()
    );
    assert!(!after.is_empty(), "after the restart b commits and fires again\n{}", logs.context());
    let fired = logs.all_fired();
    for aborted in &lost {
        assert!(
            fired.iter().all(|e| e.schedule != aborted.schedule || e.visitor.as_str() != "b"),
            "nothing fired for {}, aborted when the router went: {fired:?}",
            aborted.schedule
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn negotiation_messages_held_back_still_commit_and_fire_in_the_window() {
    // Every request and reply waits 50 ms of host time (0.5 s of the 10× common clock).
    let faults = Faults { delay_negotiation_ms: 50, ..Faults::default() };
    let plan = SwarmPlan::new(workspace().join("scenarios/files/hover-flyby.toml"), 10.0, Topology::Router)
        .with_faults_everywhere(&faults);
    let mut swarm = Swarm::start("delay-50ms", &plan).await;
    swarm.run_until(60.0).await;
    let logs = swarm.stop().await;
    let windows = check_windows(&logs.all_fired(), &logs);
    assert_eq!(windows.len(), 1, "the pass still gets its window: {windows:#?}\n{}", logs.context());
}
