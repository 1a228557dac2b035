//! Two agents' links on loopback Zenoh: every inbound kind arrives decoded, a malformed payload
//! is counted and dropped, and a closed link is reported lost.

use std::collections::BTreeSet;
use std::time::Duration;

use tokio::time::timeout;
use ultraspot_agent::link::{Inbound, Inbox, SwarmLink};
use ultraspot_protocol::area::Cell;
use ultraspot_protocol::*;

const WAIT: Duration = Duration::from_secs(10);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).unwrap()
}

/// Peers reach each other only through endpoints they listen on (peers do not route for one
/// another), so every session listens, on a port of its own.
fn config(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    let listen = listen.or_else(|| Some(free_port()));
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let listen: Vec<String> = listen.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect();
    let connect: Vec<String> = connect.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect();
    c.insert_json5("listen/endpoints", &serde_json::to_string(&listen).unwrap()).unwrap();
    c.insert_json5("connect/endpoints", &serde_json::to_string(&connect).unwrap()).unwrap();
    c
}

fn uav(s: &str) -> UavId {
    UavId::new(s).unwrap()
}

fn spot() -> SpotAnnouncement {
    SpotAnnouncement {
        owner: uav("a"),
        spot: SpotId::new("s1").unwrap(),
        epoch: 1,
        beam_origin: Enu::new(0.0, 0.0, 55.0),
        centre: Enu::new(0.0, 5.0, 50.0),
        half_width_m: 0.9,
        half_depth_m: 1.0,
        valid_from: CommonTime(0),
        valid_until: CommonTime(i64::MAX / 2),
        withdrawn: false,
        transmitter_offset: None,
    }
}

async fn next(rx: &mut tokio::sync::mpsc::Receiver<Inbound>) -> Inbound {
    timeout(WAIT, rx.recv()).await.expect("inbound within 10 s").expect("link open")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_links_exchange_every_kind_of_message() {
    let port = free_port();
    let keys = Keys::default();
    let owner = SwarmLink::open(config(Some(port), None), uav("a"), keys.clone(), WireFormat::Postcard)
        .await
        .unwrap();
    let Inbox { inbound: mut owner_rx, poses: mut owner_poses, queryable: _serving, .. } =
        owner.inbound(true).await.unwrap();
    let visitor =
        SwarmLink::open(config(None, Some(port)), uav("b"), keys.clone(), WireFormat::Json).await.unwrap();
    let Inbox { inbound: mut visitor_rx, spots: mut visitor_spots, .. } =
        visitor.inbound(false).await.unwrap();
    // The visitor hears every spot (as an agent that draws the swarm does).
    visitor_spots.hear_everyone().await.unwrap();

    // Each sees the other's liveliness token (history covers tokens declared before).
    assert!(matches!(next(&mut owner_rx).await, Inbound::PeerAlive(u) if u == uav("b")));
    assert!(matches!(next(&mut visitor_rx).await, Inbound::PeerAlive(u) if u == uav("a")));

    // A malformed announcement is counted and dropped; the good one after it arrives.
    // A fresh session's first puts may go out before it learns the subscriptions, so repeat
    // the malformed one until the visitor has counted it.
    let raw = zenoh::open(config(None, Some(port))).await.unwrap();
    timeout(WAIT, async {
        while visitor.counters().bad_payloads() == 0 {
            raw.put("swarm/a/spot/s1", "{\"version\":1}").encoding("application/json").await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("the malformed payload reaches the visitor");
    let bad_before = visitor.counters().bad_payloads();
    let s = spot();
    owner.publish(&Topic::Spot { owner: s.owner.clone(), spot: s.spot.clone() }, &s).await.unwrap();
    match next(&mut visitor_rx).await {
        Inbound::Spot(got) => assert_eq!(got, s),
        other => panic!("expected the spot, got {other:?}"),
    }
    assert_eq!(visitor.counters().bad_payloads(), bad_before, "the good spot is not counted as bad");

    let pose = Pose {
        uav: uav("b"),
        time: CommonTime(5),
        position: Enu::new(-50.0, 5.0, 50.0),
        orientation: Quaternion::IDENTITY,
        velocity: Enu::new(1.0, 0.0, 0.0),
        fix: FixKind::Rtk,
    };
    // Poses come from followed peers only.
    owner_poses.follow(&BTreeSet::from([uav("b")])).await.unwrap();
    assert_eq!(owner_poses.followed(), BTreeSet::from([uav("b")]));
    // The new subscription takes a moment to reach the visitor: repeat the pose until heard.
    let got = timeout(WAIT, async {
        loop {
            visitor.publish(&Topic::Pose { uav: uav("b") }, &pose).await.unwrap();
            match timeout(Duration::from_millis(50), owner_rx.recv()).await {
                Ok(Some(Inbound::PeerPose(got))) => break got,
                Ok(Some(Inbound::PeerAlive(_))) | Err(_) => {} // the raw session has no token, but be lenient
                Ok(other) => panic!("expected b's pose, got {other:?}"),
            }
        }
    })
    .await
    .expect("b's pose within 10 s");
    assert_eq!(got, pose);

    // A schedule request goes to the owner's queryable and its reply comes back, across
    // formats (the visitor speaks JSON, the owner postcard).
    let step = ScheduleStep { schedule: ScheduleId::new("k").unwrap(), visitor: uav("b"), epoch: 1 };
    let request = ScheduleRequest::Commit(step.clone());
    let answer = tokio::spawn(async move {
        loop {
            match next(&mut owner_rx).await {
                Inbound::Request(req, query) => {
                    owner.reply(&query, &ScheduleReply::Accepted(step)).await.unwrap();
                    break (req, owner, owner_rx);
                }
                Inbound::PeerPose(_) => {} // a repeat of the pose above
                other => panic!("expected a request, got {other:?}"),
            }
        }
    });
    let reply = visitor.request(&uav("a"), &request, WAIT).await.unwrap();
    let (received, owner, mut owner_rx) = answer.await.unwrap();
    assert_eq!(received, request);
    assert!(matches!(reply, ScheduleReply::Accepted(s) if s.epoch == 1));

    // Closing the visitor's link withdraws its token.
    visitor.close().await.unwrap();
    loop {
        match next(&mut owner_rx).await {
            Inbound::PeerLost(u) => break assert_eq!(u, uav("b")),
            Inbound::PeerAlive(_) | Inbound::PeerPose(_) => continue,
            other => panic!("expected b lost, got {other:?}"),
        }
    }
    raw.close().await.unwrap();
    owner.close().await.unwrap();
}

/// Whether a pose of `from` arrives within `within`, skipping everything else.
async fn pose_arrives(rx: &mut tokio::sync::mpsc::Receiver<Inbound>, from: &UavId, within: Duration) -> bool {
    timeout(within, async {
        loop {
            match rx.recv().await {
                Some(Inbound::PeerPose(p)) if &p.uav == from => return,
                Some(_) => {}
                None => std::future::pending().await,
            }
        }
    })
    .await
    .is_ok()
}

/// a hovering at (0, 0, 55) m, its `k`-th pose (stamped `k` ns).
fn hovering_a(k: i64) -> Pose {
    Pose {
        uav: uav("a"),
        time: CommonTime(k),
        position: Enu::new(0.0, 0.0, 55.0),
        orientation: Quaternion::IDENTITY,
        velocity: Enu::ZERO,
        fix: FixKind::Rtk,
    }
}

/// Links of a (listening) and b (connected to a), both speaking postcard.
async fn a_and_b() -> (SwarmLink, SwarmLink) {
    let port = free_port();
    let keys = Keys::default();
    let a = SwarmLink::open(config(Some(port), None), uav("a"), keys.clone(), WireFormat::Postcard)
        .await
        .unwrap();
    let b = SwarmLink::open(config(None, Some(port)), uav("b"), keys, WireFormat::Postcard).await.unwrap();
    (a, b)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poses_arrive_from_followed_peers_only() {
    let (a, b) = a_and_b().await;
    let Inbox { inbound: mut rx, mut poses, .. } = b.inbound(false).await.unwrap();
    // a publishes its pose at 50 Hz throughout.
    let publisher = tokio::spawn(async move {
        for k in 0.. {
            a.publish(&Topic::Pose { uav: uav("a") }, &hovering_a(k)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let quiet = Duration::from_millis(500);
    assert!(!pose_arrives(&mut rx, &uav("a"), quiet).await, "a pose although nobody is followed");
    poses.follow(&BTreeSet::from([uav("a")])).await.unwrap();
    assert!(pose_arrives(&mut rx, &uav("a"), WAIT).await, "a followed, yet no pose of a");
    poses.follow(&BTreeSet::new()).await.unwrap();
    // Poses in flight when the subscription went may still arrive; after that, none.
    let _ = pose_arrives(&mut rx, &uav("a"), quiet).await;
    while rx.try_recv().is_ok() {}
    assert!(!pose_arrives(&mut rx, &uav("a"), quiet).await, "a pose after a was let go");
    poses.follow_everyone().await.unwrap();
    assert!(pose_arrives(&mut rx, &uav("a"), WAIT).await, "following everyone, yet no pose of a");
    publisher.abort();
}

/// Announces `spot` from `a` with rising epochs until `rx` delivers one of its epochs (new
/// subscriptions take a moment to reach a), and returns that epoch.
async fn announce_until_heard(
    a: &SwarmLink,
    rx: &mut tokio::sync::mpsc::Receiver<Inbound>,
    spot: &SpotAnnouncement,
) -> u32 {
    timeout(WAIT, async {
        for epoch in spot.epoch.. {
            a.announce(&SpotAnnouncement { epoch, ..spot.clone() }).await.unwrap();
            if let Ok(Some(Inbound::Spot(s))) = timeout(Duration::from_millis(100), rx.recv()).await
                && s.spot == spot.spot
            {
                return s.epoch;
            }
        }
        unreachable!()
    })
    .await
    .expect("b hears a's spot")
}

/// The epochs of `spot` that arrive within half a second.
async fn epochs_heard(rx: &mut tokio::sync::mpsc::Receiver<Inbound>, spot: &SpotId) -> Vec<u32> {
    tokio::time::sleep(Duration::from_millis(500)).await;
    std::iter::from_fn(|| rx.try_recv().ok())
        .filter_map(|inbound| match inbound {
            Inbound::Spot(s) if &s.spot == spot => Some(s.epoch),
            _ => None,
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spots_are_heard_from_the_cells_named_and_a_spot_leaving_one_is_heard_there() {
    let (a, b) = a_and_b().await;
    let Inbox { inbound: mut rx, mut spots, .. } = b.inbound(false).await.unwrap();
    // s1 at (0, 5) is in cell e0n0; s2, 100 m east, in e5n0.
    let near = spot();
    let far =
        SpotAnnouncement { spot: SpotId::new("s2").unwrap(), centre: Enu::new(100.0, 5.0, 50.0), ..spot() };
    let here = Cell::of(&near.centre);
    assert_eq!((here.to_string(), Cell::of(&far.centre).to_string()), ("e0n0".into(), "e5n0".into()));
    spots.hear(&BTreeSet::from([here])).await.unwrap();
    assert_eq!(spots.cells(), BTreeSet::from([here]));
    let heard = announce_until_heard(&a, &mut rx, &near).await;
    a.announce(&far).await.unwrap();
    assert_eq!(epochs_heard(&mut rx, &far.spot).await, [0_u32; 0], "s2 is in a cell b does not hear");
    // s1 moves into e5n0: its move is put under the cell it left, once.
    let moved = SpotAnnouncement { epoch: heard + 1, centre: far.centre, ..near.clone() };
    a.announce(&moved).await.unwrap();
    assert_eq!(epochs_heard(&mut rx, &near.spot).await, [heard + 1]);
    a.announce(&SpotAnnouncement { epoch: heard + 2, ..moved }).await.unwrap();
    assert_eq!(epochs_heard(&mut rx, &near.spot).await, [0_u32; 0], "s1 is no longer in a cell b hears");
    assert_eq!(b.counters().duplicates.load(std::sync::atomic::Ordering::Relaxed), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spot_heard_through_its_cell_and_the_whole_swarms_subscription_arrives_once() {
    let (a, b) = a_and_b().await;
    let Inbox { inbound: mut rx, mut spots, .. } = b.inbound(false).await.unwrap();
    spots.hear(&BTreeSet::from([Cell::of(&spot().centre)])).await.unwrap();
    spots.hear_everyone().await.unwrap();
    let heard = announce_until_heard(&a, &mut rx, &spot()).await;
    // Both subscriptions are up now: the next announcement comes through both, once.
    tokio::time::sleep(Duration::from_millis(300)).await;
    while rx.try_recv().is_ok() {}
    let duplicates = b.counters().duplicates.load(std::sync::atomic::Ordering::Relaxed);
    a.announce(&SpotAnnouncement { epoch: heard + 100, ..spot() }).await.unwrap();
    assert_eq!(epochs_heard(&mut rx, &spot().spot).await, [heard + 100], "one spot, delivered once");
    assert_eq!(b.counters().duplicates.load(std::sync::atomic::Ordering::Relaxed), duplicates + 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_beyond_a_full_inbound_queue_are_dropped_and_counted() {
    let (a, b) = a_and_b().await;
    let Inbox { inbound: mut rx, mut poses, .. } = b.inbound(false).await.unwrap();
    poses.follow(&BTreeSet::from([uav("a")])).await.unwrap();
    // Nobody reads b's queue: once it holds its 1024, every further pose is counted.
    let published = timeout(WAIT, async {
        for k in 0.. {
            a.publish(&Topic::Pose { uav: uav("a") }, &hovering_a(k)).await.unwrap();
            if b.counters().overflows() >= 100 {
                return k + 1;
            }
            if k % 64 == 0 {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
        unreachable!()
    })
    .await
    .expect("b's queue overflows");
    // Let what is in flight land (it takes the places the draining frees, or is counted).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut queued_poses = 0;
    while let Ok(inbound) = rx.try_recv() {
        queued_poses += usize::from(matches!(inbound, Inbound::PeerPose(_)));
    }
    let dropped = b.counters().overflows();
    assert!(queued_poses >= 1023, "{queued_poses} poses queued: the queue was full");
    assert!(
        queued_poses as u64 + dropped <= published as u64 && dropped >= 100,
        "{queued_poses} queued + {dropped} counted of {published} published"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_to_an_absent_owner_times_out() {
    let link =
        SwarmLink::open(config(Some(free_port()), None), uav("b"), Keys::default(), WireFormat::Postcard)
            .await
            .unwrap();
    let step = ScheduleStep { schedule: ScheduleId::new("k").unwrap(), visitor: uav("b"), epoch: 1 };
    let err = link
        .request(&uav("nobody"), &ScheduleRequest::Commit(step), Duration::from_millis(300))
        .await
        .unwrap_err();
    assert!(err.to_string().contains("no answer from nobody"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spot_under_a_cell_that_does_not_hold_it_is_dropped_and_counted() {
    let (port_a, port_b) = (free_port(), free_port());
    let keys = Keys::default();
    let open = |id: &str, listen, connect| {
        SwarmLink::open(config(Some(listen), connect), uav(id), keys.clone(), WireFormat::Postcard)
    };
    let a = open("a", port_a, None).await.unwrap();
    let b = open("b", port_b, Some(port_a)).await.unwrap();
    // A session on b's listener that may put under a's keys (as a itself, or anyone where no
    // access control runs).
    let raw = zenoh::open(config(None, Some(port_b))).await.unwrap();
    let Inbox { inbound: mut rx, mut spots, .. } = b.inbound(false).await.unwrap();
    // s1 is centred in e0n0; it is put under e7n7, where b listens and never heard it.
    let elsewhere = Cell { east: 7, north: 7 };
    spots.hear(&BTreeSet::from([elsewhere])).await.unwrap();
    let key = Keys::default().area_spot(elsewhere, &uav("a"), &spot().spot);
    let misfiled = || b.counters().misattributed();
    let put = |epoch: u32| {
        let bytes = encode(&SpotAnnouncement { epoch, ..spot() }, WireFormat::Postcard).unwrap();
        raw.put(key.clone(), bytes).encoding(WireFormat::Postcard.encoding())
    };
    // The subscription takes a moment to reach a.
    timeout(WAIT, async {
        for epoch in 1.. {
            put(epoch).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
            if misfiled() > 0 {
                break;
            }
        }
    })
    .await
    .expect("the misfiled spot reaches b");
    let before = misfiled();
    for epoch in 1000..1003 {
        put(epoch).await.unwrap();
    }
    assert_eq!(epochs_heard(&mut rx, &spot().spot).await, [0_u32; 0], "no misfiled copy is handed on");
    assert_eq!(misfiled(), before + 3, "each copy is counted");
    // Under the cell that holds it, the same spot arrives.
    spots.hear(&BTreeSet::from([elsewhere, Cell::of(&spot().centre)])).await.unwrap();
    let heard = announce_until_heard(&a, &mut rx, &spot()).await;
    assert!(heard >= 1);
    assert_eq!(misfiled(), before + 3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_spot_re_put_under_another_key_than_it_was_signed_for_is_refused() {
    use std::sync::Arc;
    use ultraspot_agent::clock::ManualClock;
    use ultraspot_agent::security::Auth;
    use ultraspot_protocol::signed::{Rejection, Roster, Signer, SigningKey, Verifier};

    let clock = ManualClock::new(CommonTime(1_767_225_600 * time::NANOS_PER_SEC));
    let key = |seed: u8| SigningKey::from_seed(&[seed; 32]);
    let roster = Roster([(uav("a"), key(0xa).public_key()), (uav("b"), key(0xb).public_key())].into());
    let auth = |seed: u8, id: &str| {
        let verifier = Verifier::new(roster.clone(), 5 * time::NANOS_PER_SEC);
        Auth::new(Signer::new(key(seed), uav(id), 1), verifier, Arc::new(clock.clone()))
    };
    let (port_a, port_b) = (free_port(), free_port());
    let keys = Keys::default();
    let open = |id: &str, listen, connect| {
        SwarmLink::open(config(Some(listen), connect), uav(id), keys.clone(), WireFormat::Postcard)
    };
    let a = open("a", port_a, None).await.unwrap().with_auth(auth(0xa, "a"));
    let b = open("b", port_b, Some(port_a)).await.unwrap().with_auth(auth(0xb, "b"));
    // A session that hears a's SPEC key and can put where b listens.
    let mut raw = config(None, None);
    let both = format!("[\"tcp/127.0.0.1:{port_a}\", \"tcp/127.0.0.1:{port_b}\"]");
    raw.insert_json5("connect/endpoints", &both).unwrap();
    let raw = zenoh::open(raw).await.unwrap();
    let spec = raw.declare_subscriber(keys.spot(&uav("a"), &spot().spot)).await.unwrap();
    let Inbox { inbound: mut rx, mut spots, .. } = b.inbound(false).await.unwrap();
    let cell = Cell::of(&spot().centre);
    spots.hear(&BTreeSet::from([cell])).await.unwrap();
    let heard = announce_until_heard(&a, &mut rx, &spot()).await;
    // a's genuine envelope, signed for its SPEC key. On a loaded machine the raw session's
    // subscription may reach a after b's did: announce on until it hears one too.
    let genuine = timeout(WAIT, async {
        for epoch in heard + 1.. {
            a.announce(&SpotAnnouncement { epoch, ..spot() }).await.unwrap();
            if let Ok(Ok(sample)) = timeout(Duration::from_millis(100), spec.recv_async()).await {
                return sample;
            }
        }
        unreachable!("epochs run out")
    })
    .await
    .expect("a's SPEC key is heard");
    // Announcements still in flight from those loops arrive, and are let go, before the re-puts.
    tokio::time::sleep(Duration::from_millis(300)).await;
    while rx.try_recv().is_ok() {}
    // Re-put under a's cell's key, where b listens: the very cell that holds the spot, so only
    // the signature can tell.
    let bad_signatures = || b.verify_counts().map(|c| c.rejected(Rejection::BadSignature));
    assert_eq!(bad_signatures(), Some(0));
    for _ in 0..3 {
        raw.put(keys.area_spot(cell, &uav("a"), &spot().spot), genuine.payload().clone())
            .encoding(genuine.encoding().clone())
            .await
            .unwrap();
        // Further apart than two subscriptions' copies of one sample.
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let handed_on = epochs_heard(&mut rx, &spot().spot).await;
    assert_eq!(bad_signatures(), Some(3), "each re-put copy is refused");
    assert!(handed_on.is_empty(), "and none is handed on: {handed_on:?}");
}
