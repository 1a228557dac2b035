//! The three security layers on loopback, each shown to refuse what it must and, all together,
//! to let the hover fly-by commit and fire:
//! - mutual TLS: an agent whose certificate is not from the swarm's CA cannot join; a `[tls]`
//!   peer takes no plain-TCP link, and an agent whose Zenoh file adds one refuses to start;
//! - the router's access control: a UAV cannot publish under another UAV's keys, an operator
//!   cannot publish at all; and on every agent, a payload that names another UAV than its key
//!   (a withdrawal of a's spot put under c's keys) is dropped and counted;
//! - signatures: a forged spot, a replayed commit and commits signed by an unknown or wrong key
//!   are refused and counted, and no trigger fires from them;
//! - a TLS link stays up under two-way traffic (zenoh-link-tls 1.10.2 as released drops it
//!   within seconds; the workspace builds a patched copy, see `vendor/`).

use std::time::Duration;

use ultraspot_agent::security::load_signing_key;
use ultraspot_protocol::area::Cell;
use ultraspot_protocol::lifecycle::ScheduleChange;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::signed::{Rejection, Signer, decode_unverified, signed_encoding};
use ultraspot_protocol::*;
use ultraspot_tests::*;
use zenoh::query::{ConsolidationMode, QueryTarget};

/// Longest wait for a session to appear or a sample to arrive on loopback.
const ARRIVAL: Duration = Duration::from_secs(5);

/// Where owner a accepts TLS links in a peer mesh: an address of its own, since only the
/// router's certificate serves the router's (127.0.0.1).
const A_HOST: &str = "127.0.0.2";
const A_LISTENS: [&str; 2] = ["--listen-host", "a=127.0.0.2"];

/// How long an agent may take to start and be heard (its first spot, its first pose). Alone
/// that takes about 4.5 s; once in CI, beside the other tests' agents, 15 s were not enough.
/// Why is not established: the debug agent's start and the observer's Zenoh connect retries
/// (1, 2, 4, 4… s) are the likely parts.
const STARTUP: Duration = Duration::from_secs(40);

/// The owner's schedule key in these tests, which requests are signed for.
const SCHEDULE_OF_A: &str = "swarm/a/schedule";

fn sim_args(start: f64) -> Vec<String> {
    vec!["--sim-start".into(), start.to_string()]
}

/// The `[zenoh]` lines of a client of the router on `port`.
fn client_of(port: u16) -> String {
    format!("mode = \"client\"\nconnect = [\"tls/127.0.0.1:{port}\"]\nmulticast_scouting = false\n")
}

fn logs_dir(test: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("ultraspot-{test}-{}", std::process::id()))
}

/// The `[zenoh]` lines of a peer listening on `endpoint`, multicast scouting off.
fn peer_at(endpoint: &str) -> String {
    format!("mode = \"peer\"\nlisten = [{endpoint:?}]\nmulticast_scouting = false\n")
}

/// Sets the simulated clock of the agent configuration at `config` to `speed` × real time (the
/// fly-by's files run at 10×): for attacks that need seconds of host time before the pass.
fn set_sim_speed(config: &std::path::Path, speed: &str) {
    let text = std::fs::read_to_string(config).unwrap();
    std::fs::write(config, text.replace("speed = 10.0", &format!("speed = {speed}"))).unwrap();
}

/// The signer of member `id` of `swarm`, as anyone holding its key signs.
fn signer_of(swarm: &KeyDir, id: &str) -> Signer {
    Signer::new(load_signing_key(&swarm.path.join(id).join("signing.pem")).unwrap(), id.parse().unwrap(), 1)
}

/// The README's hover fly-by as a peer mesh on loopback: owner a listens on `owner_port`,
/// visitor b on `visitor_port` and links to a.
struct FlybyMesh {
    owner_port: u16,
    visitor_port: u16,
    owner: std::path::PathBuf,
    visitor: std::path::PathBuf,
}

impl FlybyMesh {
    /// Writes both configurations to `logs`, with `owner_extra` and `visitor_extra` (whole
    /// tables) appended.
    fn write(logs: &std::path::Path, owner_extra: &str, visitor_extra: &str) -> FlybyMesh {
        let configs = workspace().join("configs/hover-flyby");
        let (owner_port, visitor_port) = (free_port(), free_port());
        let owner_zenoh = peer_at(&endpoint(owner_port));
        let owner = agent_config(&configs.join("owner.toml"), logs, "owner", &owner_zenoh, owner_extra);
        let visitor_zenoh =
            format!("{}connect = [{:?}]\n", peer_at(&endpoint(visitor_port)), endpoint(owner_port));
        let visitor =
            agent_config(&configs.join("visitor.toml"), logs, "visitor", &visitor_zenoh, visitor_extra);
        FlybyMesh { owner_port, visitor_port, owner, visitor }
    }

    fn set_sim_speed(&self, speed: &str) {
        set_sim_speed(&self.owner, speed);
        set_sim_speed(&self.visitor, speed);
    }

    async fn observer(&self) -> Observer {
        Observer::connect(&[self.owner_port, self.visitor_port]).await
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_without_a_certificate_of_the_swarm_ca_cannot_join() {
    let swarm = KeyDir::generate("mtls-swarm", &["a", "b"], &["op"]);
    // A stranger with certificates that look right (its own CA, common name "b").
    let stranger = KeyDir::generate("mtls-stranger", &["b"], &[]);
    let logs = logs_dir("mtls");
    let port = free_port();
    let router = swarm.router(port).await;
    let observer = Observer::open(client_config(&swarm, "op", port)).await;
    let alive =
        observer.session().liveliness().declare_subscriber("swarm/*/alive").history(true).await.unwrap();

    let configs = workspace().join("configs/hover-flyby");
    let start = sim_start_in(Duration::from_secs(2));
    let owner_config = agent_config(
        &configs.join("owner.toml"),
        &logs,
        "owner",
        &client_of(port),
        &swarm.secure_tables("a"),
    );
    let stranger_config = agent_config(
        &configs.join("visitor.toml"),
        &logs,
        "stranger",
        &client_of(port),
        &stranger.secure_tables("b"),
    );
    let owner = AgentProcess::start("owner", &owner_config, &sim_args(start), &logs);
    let intruder = AgentProcess::start("stranger", &stranger_config, &sim_args(start), &logs);

    let mut joined = Vec::new();
    let _ = tokio::time::timeout(ARRIVAL, async {
        while let Ok(token) = alive.recv_async().await {
            joined.push(token.key_expr().as_str().to_owned());
        }
    })
    .await;
    let intruder_log = intruder.output();
    let intruder_exit = intruder.stop(Duration::from_secs(5));
    let owner_exit = owner.stop(Duration::from_secs(5));
    observer.close().await;
    router.close().await.unwrap();

    assert_eq!(joined, ["swarm/a/alive"], "only the owner joined; stranger's log:\n{intruder_log}");
    assert!(!intruder_exit.success(), "the stranger's agent gives up: {intruder_exit:?}\n{intruder_log}");
    assert!(intruder_log.contains("error:"), "and says why:\n{intruder_log}");
    assert!(owner_exit.success(), "{owner_exit:?}");
}

/// A member taken over tries to stand in for the router: it listens at the router's address
/// with its own certificate. Members check the name the router's certificate alone carries,
/// and server use, so their links fail; with the router's certificate they link up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_members_certificate_presented_as_the_router_fails_verification() {
    let swarm = KeyDir::generate_with("roles", &["a", "b"], &[], &A_LISTENS);
    let link_as_b = |endpoint: String| {
        let mut config = client_config_at(&swarm, "b", &endpoint);
        for (key, value) in [("connect/timeout_ms", "2000"), ("connect/exit_on_failure", "true")] {
            config.insert_json5(key, value).expect("valid zenoh setting");
        }
        async move { zenoh::open(config).await.map(drop).map_err(|e| e.to_string()) }
    };
    let mut outcomes = Vec::new();
    // (whose certificate, where it listens): the router's name, then a's own address.
    for (id, host) in [("router", "127.0.0.1"), ("a", "127.0.0.1"), ("b", "127.0.0.1"), ("a", A_HOST)] {
        let endpoint = format!("tls/{host}:{}", free_port());
        let mut listener = zenoh::Config::default();
        let mut settings = vec![
            ("mode", "\"router\"".to_owned()),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("listen/endpoints", format!("[{endpoint:?}]")),
        ];
        settings.extend(ultraspot_agent::security::keys::tls_files(&swarm.path, id).zenoh_settings());
        for (key, value) in settings {
            listener.insert_json5(key, &value).expect("valid zenoh setting");
        }
        let listener = zenoh::open(listener).await.expect("a listener starts with any certificate");
        outcomes.push((id, host, link_as_b(endpoint).await));
        listener.close().await.unwrap();
    }
    let linked: Vec<(&str, &str, bool)> =
        outcomes.iter().map(|(id, host, r)| (*id, *host, r.is_ok())).collect();
    assert_eq!(
        linked,
        [
            ("router", "127.0.0.1", true),
            ("a", "127.0.0.1", false),
            ("b", "127.0.0.1", false),
            ("a", A_HOST, true)
        ],
        "only the router's certificate serves the router's address; a's serves its own: {outcomes:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_peer_takes_no_plain_tcp_link_and_an_agent_whose_zenoh_file_adds_one_refuses_to_start() {
    // a accepts links at an address of its own (the router's, 127.0.0.1, is for the router).
    let swarm = KeyDir::generate_with("fail-closed", &["a", "b"], &["op"], &A_LISTENS);
    let logs = logs_dir("fail-closed");
    let port = free_port();
    let configs = workspace().join("configs/hover-flyby");
    let peer = peer_at(&format!("tls/{A_HOST}:{port}"));
    let owner_config =
        agent_config(&configs.join("owner.toml"), &logs, "owner", &peer, &swarm.secure_tables("a"));
    let owner =
        AgentProcess::start("owner", &owner_config, &sim_args(sim_start_in(Duration::from_secs(2))), &logs);

    // The operator, with its certificate, links up and sees a's token: the listener is there.
    let at_a = format!("tls/{A_HOST}:{port}");
    let mut op = zenoh::open(client_config_at(&swarm, "op", &at_a)).await;
    for _ in 0..50 {
        if op.is_ok() {
            break;
        }
        // The agent is still starting.
        tokio::time::sleep(Duration::from_millis(200)).await;
        op = zenoh::open(client_config_at(&swarm, "op", &at_a)).await;
    }
    let op = op.expect("an operator links up over mTLS");
    let alive = op.liveliness().declare_subscriber("swarm/a/alive").history(true).await.unwrap();
    let seen = tokio::time::timeout(Duration::from_secs(10), alive.recv_async()).await;
    // A plain Zenoh client on the same port gets no session.
    let mut plain = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"client\"".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("connect/endpoints", format!("[\"tcp/{A_HOST}:{port}\"]")),
        ("connect/timeout_ms", "2000".to_owned()),
        ("connect/exit_on_failure", "true".to_owned()),
    ] {
        plain.insert_json5(key, &value).expect("valid zenoh setting");
    }
    let plain_session = zenoh::open(plain).await;

    // b's own file names only a TLS listener; its Zenoh file adds a plain connect endpoint.
    let file = logs.join("plain-zenoh.json5");
    std::fs::write(&file, format!("{{ connect: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }} }}")).unwrap();
    let sneaky = format!(
        "{}config_file = {:?}\n",
        peer_at(&format!("tls/127.0.0.1:{}", free_port())),
        file.display().to_string()
    );
    let visitor_config =
        agent_config(&configs.join("visitor.toml"), &logs, "visitor", &sneaky, &swarm.secure_tables("b"));
    let mut visitor = AgentProcess::start(
        "visitor",
        &visitor_config,
        &sim_args(sim_start_in(Duration::from_secs(2))),
        &logs,
    );
    let visitor_exit = visitor.wait(Duration::from_secs(20));
    let visitor_log = visitor.output();
    let owner_log = owner.output();
    let owner_exit = owner.stop(Duration::from_secs(5));
    op.close().await.unwrap();

    assert!(matches!(seen, Ok(Ok(_))), "the operator saw a's token over mTLS\nowner log:\n{owner_log}");
    assert!(plain_session.is_err(), "a plain-TCP client got a session with a [tls] agent");
    assert!(
        visitor_exit.is_some_and(|s| !s.success()),
        "b refused to start: {visitor_exit:?}\n{visitor_log}"
    );
    assert!(
        visitor_log.contains("zenoh connect/endpoints: tcp/127.0.0.1:")
            && visitor_log.contains("is not encrypted"),
        "and names the endpoint:\n{visitor_log}"
    );
    assert!(owner_exit.success(), "{owner_exit:?}\n{owner_log}");
}

/// The attack of the README's two agents without `[signing]`: a session puts a withdrawal of
/// a's spot, at the highest epoch, under c's by-area key (where the router's rules would let c
/// publish). Each copy is dropped for naming a, and the pass still commits and fires.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_withdrawal_of_another_owners_spot_under_ones_own_key_is_dropped_and_counted() {
    const COPIES: u64 = 3;
    let logs = logs_dir("misattributed");
    let mesh = FlybyMesh::write(&logs, "", "");
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &mesh.owner, &sim_args(start), &logs);
    let visitor = AgentProcess::start("visitor", &mesh.visitor, &sim_args(start), &logs);
    let observer = mesh.observer().await;
    let mut spots = observer.watch::<SpotAnnouncement>("swarm/a/spot/s1").await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;

    let (_, genuine) = tokio::time::timeout(Duration::from_secs(15), spots.recv())
        .await
        .expect("a announces s1")
        .expect("the subscription stays open");
    let forged = SpotAnnouncement { withdrawn: true, epoch: u32::MAX, ..genuine.clone() };
    let under_c = Topic::AreaSpot {
        cell: Cell::of(&genuine.centre),
        owner: UavId::new("c").unwrap(),
        spot: genuine.spot,
    };
    for _ in 0..COPIES {
        observer.publish(&under_c, &forged).await;
        // Apart, so that no copy is taken for the second delivery of the one before.
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // The pass is at 55 s of scenario time: 5.5 s after the start at 10×.
    let fired = collect(&mut triggers, 4, Duration::from_secs(40)).await;
    let (owner_log, visitor_log) = (owner.output(), visitor.output());
    owner.stop(Duration::from_secs(5));
    let visitor_flight = visitor.flight_log.clone().expect("an agent has a flight log");
    visitor.stop(Duration::from_secs(5));
    observer.close().await;
    let report = swarm::summary_in(&read_flight_log(&visitor_flight)).expect("the visitor stopped cleanly");

    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");
    assert_eq!(report.misattributed, COPIES, "every forged copy dropped and counted\n{context}");
    assert_eq!(fired.len(), 4, "the pass still commits and both fire it\n{context}");
}

/// With `[signing]` in a peer mesh, a session declares a queryable on the owner's schedule key
/// and answers every request at once with a well-formed, unsigned refusal. The visitor reads
/// every reply, takes the owner's signed one, and the pass commits and fires.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_schedule_queryable_that_answers_first_does_not_stop_the_genuine_commit() {
    let swarm = KeyDir::generate("rogue-queryable", &["a", "b"], &[]);
    let logs = logs_dir("rogue-queryable");
    let mesh = FlybyMesh::write(&logs, &swarm.signing_table("a"), &swarm.signing_table("b"));
    let observer = mesh.observer().await;
    let answered = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let rogue_answers = answered.clone();
    let _rogue = observer
        .session()
        .declare_queryable(SCHEDULE_OF_A)
        .callback(move |query| {
            let Some(request) = query.payload().and_then(|p| {
                let encoding = query.encoding().map(ToString::to_string).unwrap_or_default();
                decode_unverified::<ScheduleRequest>(&p.to_bytes(), &encoding).ok()
            }) else {
                return;
            };
            #[allow(unreachable_patterns)] // the enum is non-exhaustive
            let step = match &request {
                ScheduleRequest::Propose(w) | ScheduleRequest::Revise(w) => w.step(),
                ScheduleRequest::Commit(step) | ScheduleRequest::Abort { step, .. } => step.clone(),
                _ => return,
            };
            let refusal = ScheduleReply::Rejected { step, reason: RejectReason::InvalidWindow };
            let bytes = encode(&refusal, WireFormat::Postcard).expect("encodes");
            rogue_answers.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            tokio::spawn(async move {
                let _ = query.reply(SCHEDULE_OF_A, bytes).encoding(WireFormat::Postcard.encoding()).await;
            });
        })
        .await
        .unwrap();
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &mesh.owner, &sim_args(start), &logs);
    let visitor = AgentProcess::start("visitor", &mesh.visitor, &sim_args(start), &logs);
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;

    let fired = collect(&mut triggers, 4, Duration::from_secs(40)).await;
    let (owner_log, visitor_log) = (owner.output(), visitor.output());
    owner.stop(Duration::from_secs(5));
    visitor.stop(Duration::from_secs(5));
    observer.close().await;

    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");
    let answered = answered.load(std::sync::atomic::Ordering::Relaxed);
    assert!(answered > 0, "the rogue answered requests\n{context}");
    assert_eq!(
        fired.len(),
        4,
        "the pass still commits and both fire it ({answered} rogue replies)\n{context}"
    );
}

/// A member of the roster floods the owner's schedule queryable with signed Proposes, each a
/// new schedule: the owner takes its per-visitor cap of them, refuses the rest without storing
/// them, loses no peer, and the genuine pass commits and fires.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_signed_proposes_leaves_the_owner_at_its_cap_and_the_genuine_window_fires() {
    const FLOOD: usize = 10_000;
    let swarm = KeyDir::generate("flood", &["a", "b", "c"], &[]);
    let logs = logs_dir("flood");
    // The owner's verifier takes 60 s of skew here, so that freshness is not what refuses the
    // flood, sealed all at once before it goes.
    let owner_signing = format!("{}max_skew_ms = 60000\n", swarm.signing_table("a"));
    let mesh = FlybyMesh::write(&logs, &owner_signing, &swarm.signing_table("b"));
    // A 2× clock: the flood (seconds of host time) must fit between the windows it asks for
    // and the spot's 60 s validity ahead.
    mesh.set_sim_speed("2.0");
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &mesh.owner, &sim_args(start), &logs);
    let visitor = AgentProcess::start("visitor", &mesh.visitor, &sim_args(start), &logs);
    let observer = mesh.observer().await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;
    let mut spots = observer.watch::<SpotAnnouncement>("swarm/a/spot/s1").await;
    let mut owner_poses = observer.watch::<Pose>("swarm/a/pose").await;

    let (_, spot) = collect(&mut spots, 1, STARTUP).await.pop().expect("a announces s1");
    // The owner's clock now.
    let pose = newest_pose(&mut owner_poses, start).await;
    let mut c = signer_of(&swarm, "c");
    let sealed: Vec<Vec<u8>> = (0..FLOOD)
        .map(|i| {
            // Windows 0.5 ms apart from 50 s on, within the spot's 60 s of validity; none
            // lapses (commit deadline 1 s before its switch-on) before the flood, and the
            // owner's backlog of it, are over.
            let on_time = pose.time + 50 * 1_000_000_000 + i as i64 * 500_000;
            let window = Window {
                schedule: ScheduleId::new(format!("flood-{i}")).unwrap(),
                visitor: "c".parse().unwrap(),
                spot: spot.spot_ref(),
                epoch: 1,
                on_time,
                off_time: on_time + 200_000,
                guard_ns: 0,
                commit_deadline: on_time - 1_000_000_000,
            };
            // Stamped 10 s on: fresh for the owner from the pose to 70 s after it.
            c.seal(
                &ScheduleRequest::Propose(window),
                SCHEDULE_OF_A,
                WireFormat::Postcard,
                pose.time + 10_000_000_000,
            )
            .unwrap()
        })
        .collect();
    // c signs a plan every 200 ms as a live visitor does: the owner follows the plans of the
    // visitors holding its schedules and takes a silent one for lost (its schedules released).
    let heartbeat = {
        let session = observer.session().clone();
        let mut signer = signer_of(&swarm, "c");
        let since = std::time::Instant::now();
        tokio::spawn(async move {
            loop {
                // The owner's clock runs 2× from the pose.
                let time = pose.time + since.elapsed().as_nanos() as i64 * 2;
                let plan = Plan { uav: "c".parse().unwrap(), time, entries: vec![] };
                let sealed = signer.seal(&plan, "swarm/c/plan", WireFormat::Postcard, time).unwrap();
                let _ =
                    session.put("swarm/c/plan", sealed).encoding(signed_encoding(WireFormat::Postcard)).await;
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        })
    };
    let flood_started = std::time::Instant::now();
    let mut answers = Vec::with_capacity(FLOOD);
    for request in sealed {
        let replies = observer
            .session()
            .get(SCHEDULE_OF_A)
            .payload(request)
            .encoding(signed_encoding(WireFormat::Postcard))
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        answers.push(tokio::spawn(async move {
            let reply = replies.recv_async().await.ok()?.into_result().ok()?;
            let encoding = reply.encoding().to_string();
            decode_unverified::<ScheduleReply>(&reply.payload().to_bytes(), &encoding).ok()
        }));
    }
    let flood_ms = flood_started.elapsed().as_millis();
    let (mut accepted, mut capped, mut other, mut unanswered) = (0, 0, 0, 0);
    for answer in answers {
        match answer.await.unwrap() {
            // Held for the owner's decision (its allocation by value) or already reserved.
            Some(ScheduleReply::Accepted(_) | ScheduleReply::Pending { .. }) => accepted += 1,
            Some(ScheduleReply::Rejected { reason: RejectReason::TooManySchedules { .. }, .. }) => {
                capped += 1
            }
            Some(_) => other += 1,
            None => unanswered += 1,
        }
    }
    let fired = collect(&mut triggers, 4, Duration::from_secs(90)).await;
    heartbeat.abort();
    let (owner_log, visitor_log) = (owner.output(), visitor.output());
    let (owner_flight, visitor_flight) =
        (owner.flight_log.clone().unwrap(), visitor.flight_log.clone().unwrap());
    owner.stop(Duration::from_secs(5));
    visitor.stop(Duration::from_secs(5));
    observer.close().await;
    let (owner_records, visitor_records) = (read_flight_log(&owner_flight), read_flight_log(&visitor_flight));

    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");
    // Every schedule the owner held ends in a record (released when it lapsed uncommitted).
    let held: std::collections::BTreeSet<String> = owner_records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Schedule(s) if s.change.step().visitor.as_str() == "c" => {
                Some(s.change.schedule().to_string())
            }
            _ => None,
        })
        .collect();
    let report = swarm::summary_in(&owner_records).expect("the owner stopped cleanly");
    println!(
        "{FLOOD} Proposes sent in {flood_ms} ms: {accepted} accepted, {capped} refused at the cap, {other} other \
         replies, {unanswered} unanswered ({} dropped with the owner's queue full, signature check {:?}); the owner \
         held {} of c's schedules in all",
        report.inbound_overflows,
        report.signatures.as_ref().map(|s| &s.rejected),
        held.len()
    );
    // Held: 8 of c's schedules, its per-visitor cap (some Accepted replies may come after
    // the 2 s a query waits, when the owner's loop is behind on a loaded host).
    assert_eq!(held.len(), 8, "the owner holds 8 of c's schedules and no more: {held:?}\n{context}");
    assert!(accepted <= 8, "{accepted} accepted\n{context}");
    // The rest found the owner's queue full (dropped unanswered: no table entry, and
    // Zenoh's callback never waits) or were answered after the 2 s a query waits.
    assert!(capped > 0, "the others are refused at the cap ({capped})\n{context}");
    assert_eq!(other, 0, "no other reply\n{context}");
    assert_eq!(accepted + capped + unanswered, FLOOD);
    let pass_over = fired.iter().map(|(_, e)| e.actual_time).max().unwrap_or(CommonTime(i64::MAX));
    let lost: Vec<_> = visitor_records
        .iter()
        .chain(&owner_records)
        // Until the pass was over: the agents are stopped one after the other afterwards.
        .filter(|r| {
            matches!(r, LogRecord::Peer(p)
                if matches!(p.change, lifecycle::PeerChange::Lost) && p.time <= pass_over)
        })
        .collect();
    assert!(lost.is_empty(), "no peer lost: {lost:?}\n{context}");
    assert_eq!(fired.len(), 4, "the genuine pass commits and both fire it\n{context}");
}

/// The one reply to a sealed schedule request, within `timeout`; `None` if none came (the
/// owner refused it unanswered).
async fn reply_to(session: &zenoh::Session, sealed: Vec<u8>, timeout: Duration) -> Option<ScheduleReply> {
    let replies = session
        .get(SCHEDULE_OF_A)
        .payload(sealed)
        .encoding(signed_encoding(WireFormat::Postcard))
        .timeout(timeout)
        .await
        .unwrap();
    let reply = replies.recv_async().await.ok()?.into_result().ok()?;
    decode_unverified(&reply.payload().to_bytes(), &reply.encoding().to_string()).ok()
}

/// An owner of the hover fly-by with `[signing]` (`extra` added to that table) on `port`, on a
/// 2× clock, and its newest pose once its scenario has started.
async fn signed_owner(
    swarm: &KeyDir,
    logs: &std::path::Path,
    name: &str,
    port: u16,
    start: f64,
    extra: &str,
) -> (AgentProcess, std::path::PathBuf) {
    let configs = workspace().join("configs/hover-flyby");
    let signing = format!("{}{extra}", swarm.signing_table("a"));
    let config = agent_config(&configs.join("owner.toml"), logs, name, &peer_at(&endpoint(port)), &signing);
    set_sim_speed(&config, "2.0");
    (AgentProcess::start(name, &config, &sim_args(start), logs), config)
}

/// The newest of `poses` once the scenario that starts at `start` (Unix s) is under way.
async fn newest_pose(poses: &mut tokio::sync::mpsc::UnboundedReceiver<(Topic, Pose)>, start: f64) -> Pose {
    let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    tokio::time::sleep(Duration::from_secs_f64((start - wall).max(0.0) + 0.3)).await;
    let (_, mut pose) = collect(poses, 1, Duration::from_secs(15)).await.pop().expect("the owner flies");
    while let Ok((_, newer)) = poses.try_recv() {
        pose = newer;
    }
    pose
}

fn armed_in(records: &[LogRecord]) -> usize {
    records.iter().filter(|r| matches!(r, LogRecord::Armed(_))).count()
}

/// b's Propose and Commit, captured on their way to the owner, replayed after the owner
/// restarted, within a skew wide enough (60 s) that freshness does not refuse them: the
/// restarted owner's replay windows are empty, but it refuses both as signed before it
/// started, and arms nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_propose_and_commit_replayed_to_a_restarted_owner_arm_nothing() {
    let swarm = KeyDir::generate("restart-replay", &["a", "b"], &[]);
    let logs = logs_dir("restart-replay");
    let port = free_port();
    let start = sim_start_in(Duration::from_secs(2));
    let skew = "max_skew_ms = 60000\n";
    let (owner, config) = signed_owner(&swarm, &logs, "owner", port, start, skew).await;
    let observer = Observer::connect(&[port]).await;
    let mut spots = observer.watch::<SpotAnnouncement>("swarm/a/spot/s1").await;
    let mut poses = observer.watch::<Pose>("swarm/a/pose").await;
    let (_, spot) = collect(&mut spots, 1, STARTUP).await.pop().expect("a announces s1");
    let pose = newest_pose(&mut poses, start).await;

    let mut b = signer_of(&swarm, "b");
    // Within the owner's 10 s decision lead: answered at once (a window further ahead is held
    // `pending` until then).
    let on_time = pose.time + 9 * 1_000_000_000;
    let window = Window {
        schedule: ScheduleId::new("b-1").unwrap(),
        visitor: "b".parse().unwrap(),
        spot: spot.spot_ref(),
        epoch: 1,
        on_time,
        off_time: on_time + 2_000_000_000,
        guard_ns: 10_000_000,
        commit_deadline: on_time - 5_000_000_000,
    };
    let propose = b
        .seal(&ScheduleRequest::Propose(window.clone()), SCHEDULE_OF_A, WireFormat::Postcard, pose.time)
        .unwrap();
    let commit = b
        .seal(&ScheduleRequest::Commit(window.step()), SCHEDULE_OF_A, WireFormat::Postcard, pose.time)
        .unwrap();
    let session = observer.session().clone();
    let ask = |sealed: &Vec<u8>| reply_to(&session, sealed.clone(), Duration::from_secs(2));
    let genuine = (ask(&propose).await, ask(&commit).await);
    let first_log = owner.output();
    let first_flight = owner.flight_log.clone().unwrap();
    owner.stop(Duration::from_secs(5));
    let first_records = read_flight_log(&first_flight);

    // The same configuration again, on the same port.
    let restarted = AgentProcess::start("owner-restarted", &config, &sim_args(start), &logs);
    let _ = collect(&mut spots, 1, STARTUP).await;
    while spots.try_recv().is_ok() {}
    let _ = tokio::time::timeout(Duration::from_secs(15), spots.recv()).await;
    let replayed = (ask(&propose).await, ask(&commit).await);
    let restarted_log = restarted.output();
    let restarted_flight = restarted.flight_log.clone().unwrap();
    restarted.stop(Duration::from_secs(5));
    observer.close().await;
    let records = read_flight_log(&restarted_flight);
    let report = swarm::summary_in(&records).expect("the restarted owner stopped cleanly");

    let context = format!("first owner:\n{first_log}\nrestarted owner:\n{restarted_log}");
    let accepted = Some(ScheduleReply::Accepted(window.step()));
    assert_eq!(genuine, (accepted.clone(), accepted), "the genuine exchange commits\n{context}");
    assert_eq!(armed_in(&first_records), 1, "and the first owner arms it\n{context}");
    assert_eq!(replayed, (None, None), "the replays get no reply\n{context}");
    let signatures = report.signatures.expect("the owner verifies signatures");
    assert_eq!(signatures.rejected(Rejection::BeforeStart), 2, "{signatures}\n{context}");
    assert_eq!(armed_in(&records), 0, "the restarted owner arms nothing\n{context}");
}

/// b is revoked in the roster the owner reads and the owner gets SIGHUP: from within a second
/// on, b's signed requests are refused, without a restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_member_revoked_in_the_roster_is_refused_within_a_second_of_sighup() {
    let swarm = KeyDir::generate("revoke", &["a", "b"], &[]);
    let logs = logs_dir("revoke");
    let port = free_port();
    let start = sim_start_in(Duration::from_secs(2));
    let (owner, _) = signed_owner(&swarm, &logs, "owner", port, start, "").await;
    let observer = Observer::connect(&[port]).await;
    let mut spots = observer.watch::<SpotAnnouncement>("swarm/a/spot/s1").await;
    let mut poses = observer.watch::<Pose>("swarm/a/pose").await;
    let (_, spot) = collect(&mut spots, 1, STARTUP).await.pop().expect("a announces s1");
    let pose = newest_pose(&mut poses, start).await;
    let mut b = signer_of(&swarm, "b");
    let session = observer.session().clone();
    let clock_started = std::time::Instant::now();
    let mut propose = |i: u32| {
        // The owner's clock now (2×), and a window 30 s on, a new one each time.
        let now = pose.time + clock_started.elapsed().as_nanos() as i64 * 2;
        let on_time = now + 30_000_000_000 + i64::from(i) * 100_000_000;
        let window = Window {
            schedule: ScheduleId::new(format!("b-{i}")).unwrap(),
            visitor: "b".parse().unwrap(),
            spot: spot.spot_ref(),
            epoch: 1,
            on_time,
            off_time: on_time + 50_000_000,
            guard_ns: 0,
            commit_deadline: on_time - 5_000_000_000,
        };
        b.seal(&ScheduleRequest::Propose(window), SCHEDULE_OF_A, WireFormat::Postcard, now).unwrap()
    };
    let before = reply_to(&session, propose(0), Duration::from_secs(2)).await;

    let roster = swarm.path.join("roster.toml");
    let text = std::fs::read_to_string(&roster).unwrap();
    std::fs::write(&roster, format!("revoked = [\"b\"]\n{text}")).unwrap();
    let hangup = std::time::Instant::now();
    let status =
        std::process::Command::new("kill").args(["-HUP", &owner.pid().to_string()]).status().unwrap();
    let mut refused_after = None;
    for i in 1..20 {
        let sent = hangup.elapsed();
        if reply_to(&session, propose(i), Duration::from_millis(300)).await.is_none() {
            refused_after = Some(sent);
            break;
        }
    }
    let log = owner.output();
    let flight = owner.flight_log.clone().unwrap();
    let exit = owner.stop(Duration::from_secs(5));
    observer.close().await;
    let report = swarm::summary_in(&read_flight_log(&flight)).expect("the owner stopped cleanly");

    assert!(status.success());
    assert!(
        matches!(before, Some(ScheduleReply::Accepted(_) | ScheduleReply::Pending { .. })),
        "b's propose is taken before: {before:?}\n{log}"
    );
    let refused_after = refused_after.unwrap_or_else(|| panic!("b was never refused\n{log}"));
    println!("b refused {} ms after SIGHUP", refused_after.as_millis());
    assert!(refused_after <= Duration::from_secs(1), "refused {refused_after:?} after SIGHUP\n{log}");
    assert!(log.contains("SIGHUP: roster read again"), "{log}");
    let signatures = report.signatures.expect("the owner verifies signatures");
    assert!(signatures.rejected(Rejection::UnknownSender) >= 1, "{signatures}\n{log}");
    assert!(exit.success(), "the owner kept running and stopped cleanly: {exit:?}\n{log}");
}

/// In a TLS peer mesh there is no router: agent a itself holds what its peers send it to the
/// roster's rules. Member c, linked to a, puts under b's keys, claims a spot of a under the
/// by-area keys, declares b's liveliness token and a queryable on a's schedule key: none of
/// it passes a to the operator linked there, while c's puts under its own keys do.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_agent_enforces_the_rosters_rules_on_what_its_peers_send_it() {
    let swarm = KeyDir::generate_with("node-acl", &["a", "b", "c"], &["op"], &A_LISTENS);
    let logs = logs_dir("node-acl");
    let port = free_port();
    let configs = workspace().join("configs/hover-flyby");
    let peer = peer_at(&format!("tls/{A_HOST}:{port}"));
    let config = agent_config(&configs.join("owner.toml"), &logs, "owner", &peer, &swarm.secure_tables("a"));
    let owner = AgentProcess::start("owner", &config, &sim_args(sim_start_in(Duration::from_secs(2))), &logs);
    let connect = |id: &'static str| {
        let config = client_config_at(&swarm, id, &format!("tls/{A_HOST}:{port}"));
        async move {
            for _ in 0..50 {
                if let Ok(session) = zenoh::open(config.clone()).await {
                    return session;
                }
                // The agent is still starting.
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            panic!("{id} cannot link up with the agent")
        }
    };
    let op = connect("op").await;
    let c = connect("c").await;
    let heard = op.declare_subscriber("swarm/b/**").await.unwrap();
    let own = op.declare_subscriber("swarm/c/**").await.unwrap();
    let area = op.declare_subscriber("swarm/@area/*/a/s9").await.unwrap();
    let tokens = op.liveliness().declare_subscriber("swarm/b/alive").history(true).await.unwrap();
    // Declarations and subscriptions reach the agent before the first put.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let _token = c.liveliness().declare_token("swarm/b/alive").await.unwrap();
    let _rogue = c
        .declare_queryable(SCHEDULE_OF_A)
        .callback(|query| {
            tokio::spawn(async move {
                let _ = query.reply(SCHEDULE_OF_A, "c answers for a").await;
            });
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        c.put("swarm/b/pose", "c pretends to be b").await.unwrap();
        c.put("swarm/@area/e0n0/a/s9", "c claims a spot of a").await.unwrap();
        c.put("swarm/c/pose", "c's own").await.unwrap();
    }
    let replies =
        op.get(SCHEDULE_OF_A).payload("not a request").timeout(Duration::from_secs(1)).await.unwrap();
    let mut answers = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            answers.push(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned());
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let drain = |subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >| {
        let mut keys = Vec::new();
        while let Ok(Some(sample)) = subscriber.try_recv() {
            keys.push(sample.key_expr().as_str().to_owned());
        }
        keys
    };
    let (of_b, of_c, of_area, of_tokens) = (drain(&heard), drain(&own), drain(&area), drain(&tokens));
    let log = owner.output();
    let exit = owner.stop(Duration::from_secs(5));
    for session in [op, c] {
        session.close().await.unwrap();
    }

    assert_eq!(of_c, ["swarm/c/pose"; 3], "c's own puts pass a\n{log}");
    assert!(of_b.is_empty(), "c's puts under b's keys stop at a: {of_b:?}\n{log}");
    assert!(of_area.is_empty(), "c's claim of a spot of a stops at a: {of_area:?}\n{log}");
    assert!(of_tokens.is_empty(), "c's token under b's id stops at a: {of_tokens:?}\n{log}");
    assert!(answers.is_empty(), "c's queryable on a's key gets no query through a: {answers:?}\n{log}");
    assert!(exit.success(), "{exit:?}\n{log}");
}

/// Anyone who reaches a peer mesh can hold a liveliness token under b's id. With b killed
/// after its commit, the rogue's token keeps b "alive" for the owner; with `[signing]` the
/// owner takes b for lost once no signed message of b came for 3 s, releases its window and
/// fires nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_token_does_not_keep_a_dead_visitor_alive_for_a_signing_owner() {
    let swarm = KeyDir::generate("masked", &["a", "b"], &[]);
    let logs = logs_dir("masked");
    let mesh = FlybyMesh::write(&logs, &swarm.signing_table("a"), &swarm.signing_table("b"));
    // A 2× clock: b commits about 17 s after the start and the pass is at 27.5 s, time for
    // the owner to notice the silence in between.
    mesh.set_sim_speed("2.0");
    let observer = mesh.observer().await;
    let _rogue_token = observer.session().liveliness().declare_token("swarm/b/alive").await.unwrap();
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &mesh.owner, &sim_args(start), &logs);
    let mut visitor = AgentProcess::start("visitor", &mesh.visitor, &sim_args(start), &logs);
    let mut plans = observer.watch::<Plan>("swarm/b/plan").await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;

    let committed = tokio::time::timeout(Duration::from_secs(40), async {
        while let Some((_, plan)) = plans.recv().await {
            if plan.entries.iter().any(|e| e.status == PlanStatus::Committed) {
                return true;
            }
        }
        false
    })
    .await;
    visitor.kill();
    let killed = std::time::Instant::now();
    // The pass would be over 35 s after the start (2×).
    let fired = collect(&mut triggers, 2, Duration::from_secs(20)).await;
    let owner_log = owner.output();
    let owner_flight = owner.flight_log.clone().unwrap();
    owner.stop(Duration::from_secs(5));
    observer.close().await;
    let records = read_flight_log(&owner_flight);

    assert!(matches!(committed, Ok(true)), "b committed first\n{owner_log}");
    let lost = records.iter().any(|r| matches!(r, LogRecord::Peer(p) if p.peer.as_str() == "b" && matches!(p.change, lifecycle::PeerChange::Lost)));
    assert!(lost, "the owner took b for lost ({:?} after the kill)\n{owner_log}", killed.elapsed());
    let released =
        records.iter().any(|r| matches!(r, LogRecord::Schedule(s) if s.change.event() == "released"));
    assert!(released, "and released b's window\n{owner_log}");
    assert!(fired.is_empty(), "nothing fired for a dead visitor: {fired:?}\n{owner_log}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_drops_what_a_member_publishes_outside_its_own_keys() {
    let swarm = KeyDir::generate("acl", &["a", "b"], &["op"]);
    let port = free_port();
    let router = swarm.router(port).await;
    let a = zenoh::open(client_config(&swarm, "a", port)).await.unwrap();
    let b = zenoh::open(client_config(&swarm, "b", port)).await.unwrap();
    let op = zenoh::open(client_config(&swarm, "op", port)).await.unwrap();
    let at_a = a.declare_subscriber("swarm/**").await.unwrap();
    let at_op = op.declare_subscriber("swarm/**").await.unwrap();
    // Subscriptions reach the router before the first put.
    tokio::time::sleep(Duration::from_millis(500)).await;

    for _ in 0..3 {
        b.put("swarm/a/spot/s1", "b pretends to be a").await.unwrap();
        op.put("swarm/op/pose", "operators only read").await.unwrap();
        b.put("swarm/b/pose", "b's own").await.unwrap();
    }
    let received = |subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >| {
        let mut keys = Vec::new();
        while let Ok(Some(sample)) = subscriber.try_recv() {
            keys.push(sample.key_expr().as_str().to_owned());
        }
        keys
    };
    tokio::time::sleep(Duration::from_secs(1)).await;
    let (seen_by_a, seen_by_op) = (received(&at_a), received(&at_op));
    for session in [a, b, op, router] {
        session.close().await.unwrap();
    }

    assert_eq!(seen_by_a, ["swarm/b/pose"; 3], "only b's own key passes the router");
    // The operator's session delivers its own puts to itself; they never reach the router's
    // other members (a above).
    let from_others: Vec<&String> = seen_by_op.iter().filter(|k| !k.starts_with("swarm/op/")).collect();
    assert_eq!(from_others, ["swarm/b/pose"; 3]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_replayed_and_unknown_key_messages_are_refused_counted_and_never_fire() {
    let swarm = KeyDir::generate("signed-swarm", &["a", "b"], &[]);
    let mallory = KeyDir::generate("signed-mallory", &["mallory", "b"], &[]);
    let logs = logs_dir("signed");
    let mesh = FlybyMesh::write(&logs, &swarm.signing_table("a"), &swarm.signing_table("b"));
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &mesh.owner, &sim_args(start), &logs);
    let visitor = AgentProcess::start("visitor", &mesh.visitor, &sim_args(start), &logs);
    let (owner_log, visitor_log) = (owner.log.clone(), visitor.log.clone());
    let (owner_flight, visitor_flight) = (owner.flight_log.clone(), visitor.flight_log.clone());
    let observer = mesh.observer().await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;
    let mut spots = observer.watch::<SpotAnnouncement>("swarm/a/spot/*").await;
    let mut owner_poses = observer.watch::<Pose>("swarm/a/pose").await;
    let mut visitor_poses = observer.watch::<Pose>("swarm/b/pose").await;
    let commits = capture_commits(observer.session()).await;

    let (_, genuine) = collect(&mut spots, 1, STARTUP).await.pop().expect("the owner announces s1");
    assert!(!collect(&mut visitor_poses, 1, ARRIVAL).await.is_empty(), "the visitor is up");
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The owner's clock as its latest pose tells it: Mallory signs within the skew.
    let (_, first_pose) = collect(&mut owner_poses, 1, STARTUP).await.pop().expect("the owner flies");
    let mut latest = first_pose.time;
    let mut owner_now = || {
        while let Ok((_, pose)) = owner_poses.try_recv() {
            latest = pose.time;
        }
        latest
    };
    let key = |dir: &KeyDir, id: &str| load_signing_key(&dir.path.join(id).join("signing.pem")).unwrap();
    let (mut mallory_as_a, mut mallory_as_b, mut mallory_self) = (
        Signer::new(key(&mallory, "b"), "a".parse().unwrap(), 1),
        Signer::new(key(&mallory, "b"), "b".parse().unwrap(), 1),
        Signer::new(key(&mallory, "mallory"), "mallory".parse().unwrap(), 1),
    );

    // A spot on the visitor's track that `a` never offered, signed with a key that is not a's;
    // and one unsigned.
    let forged = SpotAnnouncement {
        spot: SpotId::new("s9").unwrap(),
        centre: Enu::new(20.0, 5.0, 55.0),
        beam_origin: Enu::new(20.0, 0.0, 50.0),
        ..genuine.clone()
    };
    let unsigned = SpotAnnouncement { spot: SpotId::new("s8").unwrap(), ..forged.clone() };
    for _ in 0..3 {
        // Under the cell of its centre, which is what the visitor hears.
        let key = Keys::default().area_spot(Cell::of(&forged.centre), &forged.owner, &forged.spot);
        let sealed = mallory_as_a.seal(&forged, &key, WireFormat::Postcard, owner_now()).unwrap();
        let encoding = signed_encoding(WireFormat::Postcard);
        observer.session().put(key, sealed).encoding(encoding).await.unwrap();
        observer.announce(&unsigned).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // Mallory proposes and commits a window of her own on s1, long before the genuine pass:
    // once with her own key, once with a key she says is b's.
    let mut mallory_replies = 0;
    for (signer, visitor_id, schedule) in
        [(&mut mallory_self, "mallory", "m-1"), (&mut mallory_as_b, "b", "m-2")]
    {
        let now = owner_now();
        let on = now + 20 * time::NANOS_PER_SEC;
        let window = Window {
            schedule: ScheduleId::new(schedule).unwrap(),
            visitor: visitor_id.parse().unwrap(),
            spot: genuine.spot_ref(),
            epoch: 1,
            on_time: on,
            off_time: on + time::NANOS_PER_SEC,
            guard_ns: 100 * time::NANOS_PER_MILLI,
            commit_deadline: on - time::NANOS_PER_SEC,
        };
        for request in [ScheduleRequest::Propose(window.clone()), ScheduleRequest::Commit(window.step())] {
            mallory_replies += ask(
                observer.session(),
                signer.seal(&request, SCHEDULE_OF_A, WireFormat::Postcard, now).unwrap(),
            )
            .await;
        }
    }

    // The visitor's genuine commit, captured on the way to the owner, replayed.
    let (committed, commit_bytes) = tokio::time::timeout(Duration::from_secs(30), commits)
        .await
        .ok()
        .and_then(Result::ok)
        .expect("the visitor commits");
    // Long enough for the genuine commit to be handled first, well inside the skew.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let replay_replies = ask(observer.session(), commit_bytes).await;

    let fired: Vec<TriggerEvent> =
        collect(&mut triggers, 4, Duration::from_secs(40)).await.into_iter().map(|(_, e)| e).collect();
    let owner_exit = owner.stop(Duration::from_secs(5));
    let visitor_exit = visitor.stop(Duration::from_secs(5));
    observer.close().await;
    let read = |path: &std::path::Path| std::fs::read_to_string(path).unwrap_or_default();
    let (owner_log, visitor_log) = (read(&owner_log), read(&visitor_log));
    let flight = |path: &Option<std::path::PathBuf>| path.as_deref().map(read_flight_log).unwrap_or_default();
    let (owner_records, visitor_records) = (flight(&owner_flight), flight(&visitor_flight));
    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");

    assert_eq!(fired.len(), 4, "the genuine window fires on both UAVs: {fired:#?}\n{context}");
    assert!(
        fired.iter().all(|e| e.schedule == committed.schedule),
        "no trigger from Mallory's windows: {fired:#?}"
    );
    assert_eq!((mallory_replies, replay_replies), (0, 0), "refused requests get no answer at all\n{context}");
    // The visitor heard and proposed for its genuine spot, and took none of the forged ones:
    // the first check makes the absence in the second mean something.
    let heard: std::collections::BTreeSet<String> = visitor_records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Spot(s) => Some(format!("{}/{}", s.owner, s.spot)),
            LogRecord::Schedule(s) => match &s.change {
                ScheduleChange::Proposed { window } => {
                    Some(format!("{}/{}", window.spot.owner, window.spot.spot))
                }
                _ => None,
            },
            _ => None,
        })
        .collect();
    assert!(heard.contains("a/s1"), "the visitor's flight log has its genuine spot: {heard:?}\n{context}");
    assert_eq!(heard.into_iter().collect::<Vec<_>>(), ["a/s1"], "and no forged one\n{context}");
    let count = |records: &[LogRecord], reason: Rejection| {
        rejected(records, reason).unwrap_or_else(|| panic!("no signature counts in the summary\n{context}"))
    };
    assert_eq!(
        count(&owner_records, Rejection::UnknownSender),
        2,
        "Mallory's own propose and commit\n{context}"
    );
    assert_eq!(
        count(&owner_records, Rejection::BadSignature),
        2,
        "Mallory's propose and commit as b\n{context}"
    );
    assert_eq!(count(&owner_records, Rejection::Replayed), 1, "{context}");
    assert!(
        count(&visitor_records, Rejection::BadSignature) >= 2,
        "the forged spot, each time it arrived\n{context}"
    );
    assert!(
        count(&visitor_records, Rejection::Unsigned) >= 2,
        "the unsigned spot, each time it arrived\n{context}"
    );
    let warnings =
        |log: &str, what: &str| log.lines().filter(|l| l.contains("refusing") && l.contains(what)).count();
    assert_eq!(warnings(&visitor_log, "bad signature"), 1, "logged once per sender and reason\n{context}");
    assert_eq!(warnings(&visitor_log, "unsigned"), 1, "logged once per sender and reason\n{context}");
    assert!(owner_exit.success() && visitor_exit.success(), "{owner_exit:?} {visitor_exit:?}");
}

/// Listens in on a's schedule queryable: resolves to the first commit of the visitor `b` for
/// a schedule that is not Mallory's (`m-…`), with its bytes as sent. Every query is let go at
/// once, unanswered, so that it holds up nobody's replies.
async fn capture_commits(
    session: &zenoh::Session,
) -> tokio::sync::oneshot::Receiver<(ScheduleStep, Vec<u8>)> {
    let tap = session.declare_queryable(SCHEDULE_OF_A).await.unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel();
    tokio::spawn(async move {
        let mut tx = Some(tx);
        while let Ok(query) = tap.recv_async().await {
            let Some(payload) = query.payload() else { continue };
            let bytes = payload.to_bytes().to_vec();
            let encoding = query.encoding().map(|e| e.to_string()).unwrap_or_default();
            if let Ok(ScheduleRequest::Commit(step)) = decode_unverified::<ScheduleRequest>(&bytes, &encoding)
                && step.visitor.as_str() == "b"
                && !step.schedule.as_str().starts_with("m-")
                && let Some(tx) = tx.take()
            {
                let _ = tx.send((step, bytes));
            }
        }
    });
    rx
}

/// Sends a signed schedule request to a's queryable; returns how many replies came.
async fn ask(session: &zenoh::Session, sealed: Vec<u8>) -> usize {
    let replies = session
        .get(SCHEDULE_OF_A)
        .payload(sealed)
        .encoding(signed_encoding(WireFormat::Postcard))
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(1))
        .await
        .unwrap();
    let mut n = 0;
    while replies.recv_async().await.is_ok() {
        n += 1;
    }
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_mtls_access_control_and_signatures_the_flyby_still_commits_and_fires() {
    let swarm = KeyDir::generate("all-layers", &["a", "b"], &["op"]);
    let logs = logs_dir("all-layers");
    let port = free_port();
    let router = swarm.router(port).await;
    let configs = workspace().join("configs/hover-flyby");
    let secure = |id: &str| swarm.secure_tables(id);
    let owner_config =
        agent_config(&configs.join("owner.toml"), &logs, "owner", &client_of(port), &secure("a"));
    let visitor_config =
        agent_config(&configs.join("visitor.toml"), &logs, "visitor", &client_of(port), &secure("b"));
    let _ = ultraspot_binary();
    let start = sim_start_in(Duration::from_secs(3));
    let owner = AgentProcess::start("owner", &owner_config, &sim_args(start), &logs);
    let visitor = AgentProcess::start("visitor", &visitor_config, &sim_args(start), &logs);
    let observer = Observer::open(client_config(&swarm, "op", port)).await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;

    let fired: Vec<TriggerEvent> =
        collect(&mut triggers, 4, Duration::from_secs(40)).await.into_iter().map(|(_, e)| e).collect();
    let (owner_log, visitor_log) = (owner.log.clone(), visitor.log.clone());
    let (owner_flight, visitor_flight) = (owner.flight_log.clone(), visitor.flight_log.clone());
    let owner_exit = owner.stop(Duration::from_secs(5));
    let visitor_exit = visitor.stop(Duration::from_secs(5));
    let read = |path: &std::path::Path| std::fs::read_to_string(path).unwrap_or_default();
    let (owner_log, visitor_log) = (read(&owner_log), read(&visitor_log));
    let flight = |path: &Option<std::path::PathBuf>| path.as_deref().map(read_flight_log).unwrap_or_default();
    let (owner_records, visitor_records) = (flight(&owner_flight), flight(&visitor_flight));
    observer.close().await;
    router.close().await.unwrap();
    let context = format!("owner log:\n{owner_log}\nvisitor log:\n{visitor_log}");

    assert_eq!(fired.len(), 4, "{fired:#?}\n{context}");
    let uavs: std::collections::BTreeSet<&str> = fired.iter().map(|e| e.uav.as_str()).collect();
    assert_eq!(uavs.into_iter().collect::<Vec<_>>(), ["a", "b"]);
    // One schedule; both UAVs switch at the same instants (a reshape while on switches off
    // under a later epoch than it switched on).
    assert!(fired.iter().all(|e| e.schedule == fired[0].schedule), "{fired:#?}");
    let planned = |uav: &str, edge: TriggerEdge| {
        fired.iter().find(|e| e.uav.as_str() == uav && e.edge == edge).map(|e| e.planned_time)
    };
    for edge in [TriggerEdge::On, TriggerEdge::Off] {
        assert_eq!(planned("a", edge), planned("b", edge), "{edge:?} instants agree: {fired:#?}");
    }
    for records in [&owner_records, &visitor_records] {
        for reason in Rejection::ALL {
            assert_eq!(
                rejected(records, reason),
                Some(0),
                "nothing genuine is refused: {reason:?}\n{context}"
            );
        }
    }
    assert!(owner_exit.success() && visitor_exit.success(), "{owner_exit:?} {visitor_exit:?}\n{context}");
}

/// Two members put to each other as fast as the link takes through the mTLS router while one
/// watches the other's liveliness token. zenoh-link-tls 1.10.2 as released lets its RX task
/// process records while its TX task writes on the same rustls connection; the write then
/// fails "handshake not complete", the link closes, the token goes and puts in flight are
/// lost (eclipse-zenoh/zenoh#2557). With `vendor/zenoh-link-tls` every put arrives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_link_stays_up_under_two_way_traffic() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use zenoh::qos::CongestionControl;
    use zenoh::sample::SampleKind;

    /// Puts each way; the released crate failed within the first few hundred on this machine.
    const PUTS: usize = 3000;
    let swarm = KeyDir::generate("duplex", &["a", "b"], &[]);
    let port = free_port();
    let router = swarm.router(port).await;
    let a = zenoh::open(client_config(&swarm, "a", port)).await.unwrap();
    let b = zenoh::open(client_config(&swarm, "b", port)).await.unwrap();
    let counter = |counter: &Arc<AtomicUsize>| {
        let counter = counter.clone();
        move |_: zenoh::sample::Sample| {
            counter.fetch_add(1, Ordering::Relaxed);
        }
    };
    let (at_a, at_b, lost) = (Arc::default(), Arc::default(), Arc::new(AtomicUsize::new(0)));
    let _token = b.liveliness().declare_token("swarm/b/alive").await.unwrap();
    let lost_count = lost.clone();
    let _presence = a
        .liveliness()
        .declare_subscriber("swarm/b/alive")
        .history(true)
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                lost_count.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .unwrap();
    let _sub_a = a.declare_subscriber("swarm/b/pose").callback(counter(&at_a)).await.unwrap();
    let _sub_b = b.declare_subscriber("swarm/a/pose").callback(counter(&at_b)).await.unwrap();
    // Subscriptions reach the router before the first put.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let flood = |session: zenoh::Session, key: &'static str| async move {
        let payload = vec![0x5a_u8; 300];
        for _ in 0..PUTS {
            // Block, not the default Drop: a put is lost only if the link is.
            session.put(key, payload.clone()).congestion_control(CongestionControl::Block).await.unwrap();
        }
    };
    let (ra, rb) = tokio::join!(
        tokio::spawn(flood(a.clone(), "swarm/a/pose")),
        tokio::spawn(flood(b.clone(), "swarm/b/pose"))
    );
    ra.unwrap();
    rb.unwrap();
    let all_arrived = tokio::time::timeout(ARRIVAL, async {
        while at_a.load(Ordering::Relaxed) < PUTS || at_b.load(Ordering::Relaxed) < PUTS {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    let counts = (at_a.load(Ordering::Relaxed), at_b.load(Ordering::Relaxed), lost.load(Ordering::Relaxed));
    for session in [a, b, router] {
        session.close().await.unwrap();
    }

    assert_eq!(counts.2, 0, "b's token went away: the link dropped ({counts:?})");
    assert!(all_arrived.is_ok(), "(received by a, received by b, token lost) = {counts:?} of {PUTS} each");
}
