//! Replay and simulated sources: events arrive at their time on an accelerated clock, bad log
//! lines are skipped and counted, and independent simulated agents share one world.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
use std::time::Duration;

use tokio::time::{Instant, timeout};
use ultraspot_agent::clock::Clock;
use ultraspot_agent::source::{PlaybackClock, ReplayCounters, ReplaySource, SimSource, Source, SourceEvent};
use ultraspot_agent::trigger::PreciseSleep;
use ultraspot_protocol::log::{GnssFix, LogRecord};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::{CommonTime, DeviceId, Enu, FixKind, Pose, Quaternion, UavId, WiWiSample};
use ultraspot_sim::Scenario;

/// Longest any single await may take before the test fails instead of hanging.
const PATIENCE: Duration = Duration::from_secs(30);

const T0: CommonTime = CommonTime(1_735_689_600 * NANOS_PER_SEC);

fn uav(id: &str) -> UavId {
    UavId::new(id).unwrap_or_else(|e| panic!("{e}"))
}

fn at(seconds: f64) -> CommonTime {
    T0 + (seconds * 1e9).round() as i64
}

fn pose(id: &str, seconds: f64) -> LogRecord {
    LogRecord::Pose(Pose {
        uav: uav(id),
        time: at(seconds),
        position: Enu::new(seconds, 0.0, 50.0),
        orientation: Quaternion::IDENTITY,
        velocity: Enu::new(1.0, 0.0, 0.0),
        fix: FixKind::Rtk,
    })
}

fn wiwi(seconds: f64) -> LogRecord {
    LogRecord::Wiwi(WiWiSample {
        uav: uav("b"),
        device: DeviceId::new("w1").unwrap_or_else(|e| panic!("{e}")),
        peer: uav("a"),
        seq: 7,
        time: at(seconds),
        phase_rad: 0.5,
        rssi_dbm: -60.0,
    })
}

fn gnss(seconds: f64) -> LogRecord {
    LogRecord::Gnss(GnssFix {
        uav: uav("b"),
        time: at(seconds),
        lat_deg: 35.7,
        lon_deg: 139.5,
        alt_m: 90.0,
        fix: FixKind::Rtk,
    })
}

/// B's measurements at 0, 1 and 3 s among lines the replay must skip: line 1 is not JSON,
/// line 3 is another UAV's pose, line 5 a Wi-Wi report with a phase outside (−π, π].
fn flight_log(name: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("ultraspot-{name}-{}.jsonl", std::process::id()));
    let record = |r: &LogRecord| serde_json::to_string(r).unwrap_or_else(|e| panic!("{e}"));
    let bad_phase = record(&wiwi(2.0)).replace("\"phase_rad\":0.5", "\"phase_rad\":7.5");
    let lines = [
        "this is not JSON".to_owned(),
        record(&pose("b", 0.0)),
        record(&pose("a", 0.5)),
        record(&wiwi(1.0)),
        bad_phase,
        record(&gnss(3.0)),
    ];
    std::fs::write(&path, lines.join("\n") + "\n").unwrap_or_else(|e| panic!("{e}"));
    path
}

async fn next_within(source: &mut impl Source) -> Option<SourceEvent> {
    timeout(PATIENCE, source.next()).await.unwrap_or_else(|_| panic!("no event within {PATIENCE:?}"))
}

#[tokio::test(start_paused = true)]
async fn a_replay_at_4x_plays_each_event_a_quarter_of_its_log_time_after_the_first() {
    let log = flight_log("replay-4x");
    let mut replay = ReplaySource::open(&log, uav("b"), 4.0).unwrap_or_else(|e| panic!("{e}"));
    let clock = replay.clock();
    let started = Instant::now();
    // Log times 0, 1 and 3 s → wall 0, 0.25 and 0.75 s; tokio's paused timer is exact to 1 ms.
    for (log_s, wall_s) in [(0.0, 0.0), (1.0, 0.25), (3.0, 0.75)] {
        let event = next_within(&mut replay).await.unwrap_or_else(|| panic!("log ended before {log_s} s"));
        assert_eq!(event.time(), at(log_s));
        let wall = started.elapsed().as_secs_f64();
        assert!(
            (wall - wall_s).abs() < 0.002,
            "event of {log_s} s played after {wall} s, expected {wall_s} s"
        );
        let late_s = clock.now().secs_since(event.time());
        assert!((0.0..0.01).contains(&late_s), "clock {late_s} s past the event");
    }
    assert_eq!(next_within(&mut replay).await, None);
    assert_eq!(
        replay.counters(),
        ReplayCounters { events: 3, skipped: 1, bad_lines: 2, last_bad_line: Some(5) }
    );
    let _ = std::fs::remove_file(log);
}

#[tokio::test(start_paused = true)]
async fn a_replay_at_speed_0_plays_at_once_and_its_clock_follows_the_events() {
    let log = flight_log("replay-asap");
    let mut replay = ReplaySource::open(&log, uav("b"), 0.0).unwrap_or_else(|e| panic!("{e}"));
    let clock = replay.clock();
    let started = Instant::now();
    let mut times = Vec::new();
    while let Some(event) = next_within(&mut replay).await {
        assert_eq!(clock.now(), event.time());
        times.push(event.time());
    }
    assert_eq!(times, [at(0.0), at(1.0), at(3.0)]);
    assert_eq!(started.elapsed(), Duration::ZERO);
    let _ = std::fs::remove_file(log);
}

/// Every event of `source`, polled as the runtime polls it: in a `select!` beside a timer
/// of `tick` that wins whenever the next event is not yet due, dropping that call of `next`.
async fn drained_beside_a_timer(source: &mut impl Source, tick: Duration) -> (Vec<SourceEvent>, usize) {
    let (mut events, mut cancelled) = (Vec::new(), 0);
    let deadline = Instant::now() + PATIENCE;
    loop {
        tokio::select! {
            event = source.next() => match event {
                Some(event) => events.push(event),
                None => return (events, cancelled),
            },
            () = tokio::time::sleep(tick) => cancelled += 1,
        }
        assert!(Instant::now() < deadline, "source not drained within {PATIENCE:?}");
    }
}

#[tokio::test(start_paused = true)]
async fn a_replay_polled_beside_a_timer_loses_no_event() {
    let log = flight_log("replay-cancelled");
    let mut replay = ReplaySource::open(&log, uav("b"), 4.0).unwrap_or_else(|e| panic!("{e}"));
    let (events, cancelled) = drained_beside_a_timer(&mut replay, Duration::from_millis(10)).await;
    let times: Vec<CommonTime> = events.iter().map(SourceEvent::time).collect();
    assert_eq!(times, [at(0.0), at(1.0), at(3.0)]);
    // Events at wall 0.25 and 0.75 s: the 10 ms timer won about 75 times in between.
    assert!(cancelled >= 70, "{cancelled} calls cancelled");
    assert_eq!(replay.counters().events, 3);
    let _ = std::fs::remove_file(log);
}

#[tokio::test]
async fn a_simulated_source_polled_beside_a_timer_loses_no_event() {
    // 5 s of the fly-by at 2×: about 500 events a few ms of host time apart, and a 1 ms timer
    // that cancels most waits (the agent's loop is woken as often by its peers' messages).
    let scenario = hover_flyby(5.0);
    let clock = PlaybackClock::starting_now(scenario.timebase().time(0.0), 2.0);
    let mut source =
        SimSource::with_clock(scenario.clone(), 1, uav("b"), clock).unwrap_or_else(|e| panic!("{e}"));
    let (events, cancelled) = drained_beside_a_timer(&mut source, Duration::from_millis(1)).await;
    assert!(cancelled > 100, "only {cancelled} calls cancelled: the test does not exercise cancellation");
    let all = simulated(&scenario, 1, "b").await;
    assert_eq!(events.len(), all.len(), "events lost to cancelled calls");
    assert!(events == all, "the same events in the same order");
}

#[test]
fn a_missing_log_is_an_error_that_names_it() {
    let missing = Path::new("/nonexistent/flight.jsonl");
    let error = ReplaySource::open(missing, uav("b"), 1.0).err().map(|e| e.to_string());
    assert!(error.is_some_and(|e| e.contains("/nonexistent/flight.jsonl")));
}

/// The shipped hover fly-by, cut to `seconds` s.
fn hover_flyby(seconds: f64) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/files/hover-flyby.toml");
    let mut scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    scenario.duration_s = Some(seconds);
    scenario
}

/// Every event `uav` gets in `scenario` with `seed`, played so fast that it takes no time.
async fn simulated(scenario: &Scenario, seed: u64, id: &str) -> Vec<SourceEvent> {
    let clock = PlaybackClock::starting_now(scenario.timebase().time(0.0), 1e6);
    let mut source =
        SimSource::with_clock(scenario.clone(), seed, uav(id), clock).unwrap_or_else(|e| panic!("{e}"));
    let mut events = Vec::new();
    while let Some(event) = next_within(&mut source).await {
        events.push(event);
    }
    events
}

#[tokio::test]
async fn two_simulated_agents_of_one_uav_see_the_same_stream() {
    let scenario = hover_flyby(20.0);
    let (first, second) = tokio::join!(simulated(&scenario, 1, "b"), simulated(&scenario, 1, "b"));
    assert_eq!(first.len(), second.len());
    if let Some(i) = (0..first.len()).find(|&i| first[i] != second[i]) {
        panic!("event {i} differs:\n  {:?}\n  {:?}", first[i], second[i]);
    }
    // 20 s of poses at 20 Hz, RTK at 10 Hz and GNSS at 5 Hz, and four devices at 20 Hz with loss.
    let count = |f: fn(&SourceEvent) -> bool| first.iter().filter(|e| f(e)).count();
    assert_eq!(count(|e| matches!(e, SourceEvent::Pose(_))), 400);
    assert_eq!(count(|e| matches!(e, SourceEvent::Gnss(_))), 300);
    let samples = count(|e| matches!(e, SourceEvent::WiWi(_)));
    assert!((800..1600).contains(&samples), "{samples} Wi-Wi samples of 1600 slots");
    assert!(first.iter().all(|e| e.uav() == &uav("b")), "only B's own measurements");
    assert!(first.windows(2).all(|w| w[0].time() <= w[1].time()), "events in time order");
}

#[tokio::test]
async fn the_visitors_phases_follow_the_owners_simulated_trajectory() {
    // Phase is φ = wrap(φ0 − 2π·d/λ + noise) (SPEC §3), so wrap(φ + 2π·d/λ) stays near the
    // constant φ0 when d is the distance between the two agents' own poses: its circular mean
    // resultant length R is near 1 (pose noise of ~2 cm costs ~0.4 rad). Against the owner of
    // another seed, which the wind moved differently by decimetres, R collapses. The shipped
    // file is calibrated to the paper's calm day (5 cm gusts); the simulator's default wind
    // (15 cm) makes two seeds' worlds clearly distinct.
    let mut scenario = hover_flyby(30.0);
    scenario.wind = ultraspot_sim::WindConfig::default();
    let lambda_m = scenario.channel.wavelength_m;
    let visitor = simulated(&scenario, 1, "b").await;
    let same_world = simulated(&scenario, 1, "a").await;
    let other_world = simulated(&scenario, 2, "a").await;
    let device = scenario.uav(&uav("b")).map(|b| b.devices[0].clone());
    let device = device.unwrap_or_else(|| panic!("the scenario's visitor has devices"));
    let master = scenario.uav(&uav("a")).and_then(|a| a.master).unwrap_or_default();

    let poses = |events: &[SourceEvent]| -> Vec<Pose> {
        events
            .iter()
            .filter_map(|e| if let SourceEvent::Pose(p) = e { Some(p.clone()) } else { None })
            .collect()
    };
    let visitor_poses = poses(&visitor);
    let resultant = |owner: &[Pose]| {
        let (mut sum_cos, mut sum_sin, mut n) = (0.0, 0.0, 0.0);
        for event in &visitor {
            let SourceEvent::WiWi(sample) = event else { continue };
            if sample.device != device.id {
                continue;
            }
            let (Some(b), Some(a)) = (pose_at(&visitor_poses, sample.time), pose_at(owner, sample.time))
            else {
                continue;
            };
            let antenna = b.position.add(&b.orientation.rotate(&device.offset));
            let d = antenna.distance(&a.position.add(&a.orientation.rotate(&master)));
            let residual = sample.phase_rad + TAU * d / lambda_m;
            sum_cos += residual.cos();
            sum_sin += residual.sin();
            n += 1.0;
        }
        assert!(n > 200.0, "only {n} samples of {}", device.id);
        f64::hypot(sum_cos, sum_sin) / n
    };
    let (same, other) = (resultant(&poses(&same_world)), resultant(&poses(&other_world)));
    assert!(same > 0.8, "R = {same} against the owner of the same world");
    assert!(other < 0.5, "R = {other} against the owner of another world");
}

/// The pose at `t`, interpolated linearly between the poses around it (attitude of the first).
fn pose_at(poses: &[Pose], t: CommonTime) -> Option<Pose> {
    let i = poses.partition_point(|p| p.time <= t);
    let (before, after) = (poses.get(i.checked_sub(1)?)?, poses.get(i)?);
    let k = t.secs_since(before.time) / after.time.secs_since(before.time);
    let position = before.position.add(&after.position.sub(&before.position).scale(k));
    Some(Pose { position, time: t, ..before.clone() })
}

#[tokio::test]
async fn a_playback_clock_maps_wall_time_and_the_precise_sleep_honours_its_speed() {
    // Scenario time 0 played two wall seconds ago at 10×: the clock reads 20 s.
    let now_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    let clock = PlaybackClock::new(T0, now_unix_s - 2.0, 10.0);
    let reading = clock.now().secs_since(T0);
    assert!((reading - 20.0).abs() < 0.05, "reads {reading} s");
    assert_eq!(clock.rate(), 10.0);
    // One common second at 10× is a tenth of a wall second.
    let started = std::time::Instant::now();
    let deadline = clock.now() + NANOS_PER_SEC;
    let woke = timeout(PATIENCE, PreciseSleep::default().until(&clock, deadline))
        .await
        .unwrap_or_else(|_| panic!("the sleep never ended"));
    let wall = started.elapsed().as_secs_f64();
    assert!(woke >= deadline);
    assert!((0.095..0.3).contains(&wall), "slept {wall} s of wall time for 1 s at 10×");
}

#[tokio::test]
async fn the_visitor_example_opens_a_simulated_source_on_its_accelerated_clock() {
    use ultraspot_agent::config::{AgentConfig, Overrides};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/hover-flyby/visitor.toml");
    // Scenario time 0 played 3 wall seconds ago at 10×: the world is at 30 s, B in flight.
    let now_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    let overrides = Overrides { sim_start_unix_s: Some(now_unix_s - 3.0), ..Overrides::default() };
    let config = AgentConfig::load(&path, &overrides).unwrap_or_else(|e| panic!("{e}"));
    let mut opened = ultraspot_agent::source::open(&config).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(opened.clock.rate(), 10.0);
    let world_s = opened.clock.now().secs_since(T0);
    assert!((world_s - 30.0).abs() < 0.5, "the world is at {world_s} s");
    let first = next_within(&mut opened.source).await.unwrap_or_else(|| panic!("no event"));
    assert_eq!(first.uav(), &uav("b"));
}
