//! Whole swarms on loopback, one `ultraspot agent` process per UAV, in a peer mesh and as
//! clients of an `ultraspot router`: the paper's fly-bys, three ground-station spots in a row,
//! two visitors competing for one beam, and ten visitors past three owners. Every run is also
//! held to the invariants of [`check_windows`]: nothing fires outside its window, both sides of
//! a schedule fire the same instants, and no two windows of one beam overlap.

use ultraspot_protocol::lifecycle::ScheduleChange;
use ultraspot_tests::scenarios::{self, TEN_VISITORS, TEN_VISITORS_END_S, THREE_OWNERS, ten_by_three_plan};
use ultraspot_tests::swarm::*;
use ultraspot_tests::workspace;

fn paper(file: &str) -> std::path::PathBuf {
    workspace().join("scenarios/files").join(file)
}

/// Runs `plan` until scenario time `until_s` and returns the visitors' windows and the logs.
async fn fly(name: &str, plan: &SwarmPlan, until_s: f64) -> (Vec<FiredWindow>, SwarmLogs) {
    let mut swarm = Swarm::start(name, plan).await;
    let published = swarm.run_until(until_s).await.len();
    let logs = swarm.stop().await;
    let fired = logs.all_fired();
    let windows = check_windows(&fired, &logs);
    let mut lateness: Vec<i64> = fired.iter().map(|e| e.lateness_ns()).collect();
    let (p50, p99, max) = percentiles(&mut lateness);
    println!(
        "{name}: {} windows fired by visitors, {} edges ({published} of their events received); lateness \
         p50 {p50} ns, p99 {p99} ns, max {max} ns (common clock at {}×)",
        windows.len(),
        fired.len(),
        plan.speed
    );
    (windows, logs)
}

/// The one window of the paper's fly-bys: b passes a's spot s1, both fire it.
async fn one_window(name: &str, file: &str, topology: Topology, until_s: f64) {
    let (windows, logs) = fly(name, &SwarmPlan::new(paper(file), 10.0, topology), until_s).await;
    assert_eq!(windows.len(), 1, "one pass, one window: {windows:#?}\n{}", logs.context());
    let w = &windows[0];
    assert_eq!((w.visitor.as_str(), w.owner.as_str(), w.spot.as_str()), ("b", "a", "s1"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hover_flyby_in_a_peer_mesh() {
    // The pass is at about 55 s of scenario time.
    one_window("hover-peers", "hover-flyby.toml", Topology::Peers, 60.0).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hover_flyby_through_a_router() {
    one_window("hover-router", "hover-flyby.toml", Topology::Router, 60.0).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn counter_flyby_in_a_peer_mesh() {
    // Both fly from 25 m out at 1 m/s from 5 s on: they meet at about 31 s.
    one_window("counter-peers", "counter-flyby.toml", Topology::Peers, 37.0).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn counter_flyby_through_a_router() {
    one_window("counter-router", "counter-flyby.toml", Topology::Router, 37.0).await;
}

/// b passes the spots of a, c and d, 3 m apart, at about 51, 54 and 57 s: three schedules,
/// fired in that order.
async fn three_ground_spots(name: &str, topology: Topology) {
    let plan = SwarmPlan::new(paper("three-ground-spots.toml"), 10.0, topology);
    let (mut windows, logs) = fly(name, &plan, 62.0).await;
    windows.sort_by_key(|w| w.on.planned_time);
    let owners: Vec<&str> = windows.iter().map(|w| w.owner.as_str()).collect();
    assert_eq!(owners, ["a", "c", "d"], "three schedules in the order of the spots\n{}", logs.context());
    for pair in windows.windows(2) {
        let gap_s = pair[1].on.planned_time.secs_since(pair[0].on.planned_time);
        // 3 m at 1 m/s. Only b's devices lock to a, so only a's window may have been revised
        // from a Wi-Wi estimate, and only to within the coordinator's gate of the route's:
        // 3 combined σ, below 3·√2 · 300 ms = 1.27 s since the estimate is surer than the route.
        assert!((1.7..4.3).contains(&gap_s), "spots 3 m apart at 1 m/s are about 3 s apart: {gap_s} s");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_ground_spots_in_a_peer_mesh() {
    three_ground_spots("three-spots-peers", Topology::Peers).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_ground_spots_through_a_router() {
    three_ground_spots("three-spots-router", Topology::Router).await;
}

/// b and c want a's beam at overlapping times: one is granted it, the other is refused with
/// the overlap and fires nothing.
async fn competing_visitors(name: &str, topology: Topology) {
    let dir = test_dir(&format!("{name}-scenario"));
    let scenario = write_scenario(&dir, "competing-visitors", &scenarios::competing_visitors());
    let (windows, logs) = fly(name, &SwarmPlan::new(scenario, 10.0, topology), 42.0).await;
    assert_eq!(windows.len(), 1, "the beam serves one visitor: {windows:#?}\n{}", logs.context());
    let winner = windows[0].visitor.as_str();
    let loser = if winner == "b" { "c" } else { "b" };
    let refused = logs.ended(loser);
    assert!(
        refused.iter().any(|e| matches!(
            e.change,
            ScheduleChange::Rejected { reason: ultraspot_protocol::RejectReason::Overlap { .. }, .. }
        )),
        "{loser} was refused for the overlap: {refused:?}\n{}",
        logs.context()
    );
    println!("{winner} got the beam; {loser} was refused: {refused:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn competing_visitors_in_a_peer_mesh() {
    competing_visitors("competing-peers", Topology::Peers).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn competing_visitors_through_a_router() {
    competing_visitors("competing-router", Topology::Router).await;
}

/// Thirteen agents: every visitor gets every spot, 30 windows, none overlapping.
async fn ten_visitors_three_owners(name: &str, topology: Topology) {
    let dir = test_dir(&format!("{name}-scenario"));
    let scenario = write_scenario(&dir, "ten-by-three", &scenarios::ten_visitors_three_owners());
    let (windows, logs) = fly(name, &ten_by_three_plan(scenario, topology, 2.0), TEN_VISITORS_END_S).await;
    let expected = TEN_VISITORS * THREE_OWNERS.len();
    assert_eq!(windows.len(), expected, "every visitor through every spot\n{}", logs.context());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_visitors_three_owners_in_a_peer_mesh() {
    ten_visitors_three_owners("ten-by-three-peers", Topology::Peers).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_visitors_three_owners_through_a_router() {
    ten_visitors_three_owners("ten-by-three-router", Topology::Router).await;
}
