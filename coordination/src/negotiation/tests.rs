//! The negotiation end to end: one owner, visitors, a virtual clock and a lossy link.

use ultraspot_protocol::{AbortReason, CommonTime, RejectReason, TriggerEdge, TriggerEvent};

use super::harness::{Link, Swarm, at_ms, ms, prediction, schedule};
use super::{OverlapPolicy, OwnerConfig, OwnerEvent, Phase, ReleaseCause, Span, VisitorConfig, VisitorEvent};

fn swarm() -> Swarm {
    Swarm::new(OwnerConfig::default(), Link::default(), 1)
}

/// How far out of the stay the default visitor puts each edge for the harness's 10 ms σ and
/// 100 ns clock bound: k·σ + the guard + the clock.
fn edge_out_ns(sigma_ns: i64) -> i64 {
    let config = VisitorConfig::default();
    (config.window_sigmas * sigma_ns as f64).ceil() as i64 + config.guard_ns + 100
}

/// The edges of the window the default visitor proposes for a stay of `entry_ms`…`exit_ms`.
fn edges(entry_ms: i64, exit_ms: i64) -> (CommonTime, CommonTime) {
    (at_ms(entry_ms) - edge_out_ns(ms(10)), at_ms(exit_ms) + edge_out_ns(ms(10)))
}

/// What both sides fire for that window at `epoch`.
fn fired_edges(entry_ms: i64, exit_ms: i64, epoch: u32) -> [(TriggerEdge, CommonTime, u32); 2] {
    let (on, off) = edges(entry_ms, exit_ms);
    [(TriggerEdge::On, on, epoch), (TriggerEdge::Off, off, epoch)]
}

/// Asserts the UAV fired exactly `expected` as (edge, planned = actual time, epoch).
#[track_caller]
fn assert_fired(fired: &[TriggerEvent], expected: &[(TriggerEdge, CommonTime, u32)]) {
    let got: Vec<_> = fired.iter().map(|e| (e.edge, e.planned_time, e.epoch)).collect();
    assert_eq!(got, expected);
    assert!(fired.iter().all(|e| e.lateness_ns() == 0), "the virtual timer is exact: {fired:?}");
}

#[test]
fn happy_path_commits_in_two_round_trips_and_both_fire() {
    let mut s = swarm();
    let v = s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
    s.drive();

    let m = &s.members[v];
    assert!(
        matches!(m.events.as_slice(), [VisitorEvent::Accepted(_), VisitorEvent::Committed(_)]),
        "{:?}",
        m.events
    );
    assert_eq!(m.visitor.phase(), &Phase::Finished);
    println!("requests sent to commit without loss: {} (propose, commit)", m.sent);
    assert_eq!(m.sent, 2);
    let expected = fired_edges(3_000, 4_000, 1);
    assert_fired(&m.fired, &expected);
    assert_fired(&s.owner_fired, &expected);
}

#[test]
fn overlapping_window_is_rejected_naming_the_other_schedule() {
    let mut s = swarm();
    let first = s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
    s.drive_until(at_ms(100));
    let second = s.add_visitor(&prediction(3_900, 5_000), VisitorConfig::default());
    s.drive();

    assert_eq!(s.members[first].visitor.phase(), &Phase::Finished);
    assert_eq!(
        s.members[second].visitor.phase(),
        &Phase::Rejected(RejectReason::Overlap { other: schedule("s-0") })
    );
    assert!(s.members[second].fired.is_empty());
}

#[test]
fn counter_proposal_is_taken_and_both_windows_fire_apart() {
    let mut s = Swarm::new(
        OwnerConfig { on_overlap: OverlapPolicy::Counter, ..OwnerConfig::default() },
        Link::default(),
        1,
    );
    s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
    s.drive_until(at_ms(100));
    let second = s.add_visitor(&prediction(3_900, 5_000), VisitorConfig::default());
    s.drive();

    let m = &s.members[second];
    let Some(VisitorEvent::Countered(counter)) = m.events.first() else {
        panic!("no counter: {:?}", m.events)
    };
    let first_span = Span::of(s.members[0].visitor.window());
    assert_eq!(Span::of(counter).start, first_span.end, "earliest free window after the conflict");
    let (on, off) = edges(3_900, 5_000);
    assert_eq!(counter.off_time.nanos_since(counter.on_time), off.nanos_since(on), "same length as proposed");
    assert_eq!(m.visitor.phase(), &Phase::Finished);
    assert_eq!(m.fired.len(), 2);
    assert_eq!(s.owner_fired.len(), 4);
}

#[test]
fn duplicated_and_reordered_messages_change_nothing() {
    let link = Link { jitter_ns: ms(30), duplication: 0.5, ..Link::default() };
    for seed in 0..20 {
        let mut s = Swarm::new(OwnerConfig::default(), link.clone(), seed);
        let v = s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
        s.drive();
        let expected = fired_edges(3_000, 4_000, 1);
        assert_fired(&s.members[v].fired, &expected);
        assert_fired(&s.owner_fired, &expected);
        let commits = s.owner_events.iter().filter(|e| matches!(e, OwnerEvent::Committed(_))).count();
        assert_eq!(commits, 1, "seed {seed}: {:?}", s.owner_events);
    }
}

#[test]
fn replies_slower_than_the_deadline_never_lead_to_a_commit() {
    // 800 ms each way against a commit deadline 1.5 s away: the acceptance is back at 1.6 s,
    // after the deadline, so the visitor must abort instead of committing.
    let link = Link { latency_ns: ms(800), ..Link::default() };
    let mut s = Swarm::new(OwnerConfig::default(), link, 1);
    let v = s.add_visitor(&prediction(2_000, 3_000), VisitorConfig::default());
    s.drive();

    assert_eq!(s.members[v].visitor.phase(), &Phase::Aborted(AbortReason::CommitUnconfirmed));
    assert!(!s.owner_events.iter().any(|e| matches!(e, OwnerEvent::Committed(_))), "{:?}", s.owner_events);
    assert!(s.members[v].fired.is_empty() && s.owner_fired.is_empty());
}

#[test]
fn a_dead_visitor_releases_the_owner_and_a_dead_owner_aborts_the_visitor() {
    let mut s = swarm();
    let gone = s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
    let stays = s.add_visitor(&prediction(5_000, 6_000), VisitorConfig::default());
    s.drive_until(at_ms(1_000));
    s.kill_visitor(gone);
    assert!(s.owner_events.contains(&OwnerEvent::Released {
        step: s.members[gone].visitor.window().step(),
        cause: ReleaseCause::Aborted(AbortReason::PeerLost),
    }));
    s.drive_until(at_ms(4_500));
    s.kill_owner();
    s.drive();

    assert_eq!(s.members[stays].visitor.phase(), &Phase::Aborted(AbortReason::PeerLost));
    assert!(s.owner_fired.is_empty(), "{:?}", s.owner_fired);
    assert!(s.members[stays].fired.is_empty());
}

#[test]
fn a_tighter_estimate_revises_to_a_higher_epoch_and_only_that_fires() {
    let mut s = swarm();
    let v = s.add_visitor(&prediction(3_000, 4_000), VisitorConfig::default());
    s.drive_until(at_ms(1_000));
    assert_eq!(s.members[v].visitor.phase(), &Phase::Committed);
    let mut tighter = prediction(3_100, 3_900);
    tighter.entry_sigma_ns = ms(2);
    assert_eq!(s.members[v].visitor.revise(&tighter, s.now), Ok(true));
    s.drive();

    // The on edge k·2 ms + the guard + the clock before the new entry, the off edge as for 10 ms.
    let (_, off) = edges(3_100, 3_900);
    let expected = [(TriggerEdge::On, at_ms(3_100) - edge_out_ns(ms(2)), 2), (TriggerEdge::Off, off, 2)];
    assert_fired(&s.members[v].fired, &expected);
    assert_fired(&s.owner_fired, &expected);
}

#[test]
fn under_30_percent_loss_at_least_95_of_100_schedules_commit() {
    let link = Link { loss: 0.3, jitter_ns: ms(10), duplication: 0.05, ..Link::default() };
    let mut s = Swarm::new(OwnerConfig::default(), link, 0x5eed);
    // 200 ms stays every 400 ms, the first 2 s ahead: each window k·σ + guard wider on each
    // side (tens of ms) and its span a guard more, so the spans stay well apart and every
    // schedule that fails here fails because of the network.
    for i in 0..100 {
        let entry = 2_000 + 400 * i;
        s.add_visitor(&prediction(entry, entry + 200), VisitorConfig::default());
    }
    s.drive();

    let committed =
        s.members.iter().filter(|m| m.events.iter().any(|e| matches!(e, VisitorEvent::Committed(_)))).count();
    let sent: usize = s.members.iter().map(|m| m.sent).sum();
    println!(
        "30 % loss: {committed}/100 schedules committed, {:.2} requests sent per schedule",
        sent as f64 / 100.0
    );
    assert!(committed >= 95, "only {committed} of 100 committed");
    for m in s.members.iter().filter(|m| m.visitor.phase() == &Phase::Finished) {
        assert_eq!(m.fired.len(), 2, "a committed visitor fires both edges");
    }
}
