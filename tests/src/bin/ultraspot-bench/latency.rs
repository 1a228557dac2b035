//! (a) Pose publish → peer receive on loopback: the agent's [`SwarmLink`] (postcard encode,
//! put, subscriber, decode and checks, the inbound channel the agent loop reads) against raw
//! Zenoh pub/sub of a payload of the same size, interleaved in one run so that both see the
//! same machine.

use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use ultraspot_agent::link::{Inbound, SwarmLink};
use ultraspot_protocol::{CommonTime, Enu, FixKind, Keys, Pose, Quaternion, Topic, UavId, WireFormat};
use ultraspot_tests::{endpoint, free_port};
use zenoh::qos::CongestionControl;

use ultraspot_tests::swarm::percentiles;

use crate::report::{Section, met, us};

#[derive(clap::Args)]
pub struct LatencyArgs {
    /// Samples per path, after a warm-up of one second.
    #[arg(long, default_value_t = 3000)]
    samples: usize,
    /// Poses per second on each path (SPEC §4: 10–50 Hz per UAV; more gives a bigger sample).
    #[arg(long, default_value_t = 100.0)]
    rate_hz: f64,
}

/// The agents' target: their latency at most this many times raw Zenoh's.
const TARGET_RATIO: f64 = 1.5;
const RAW_KEY: &str = "bench/raw";

fn unix_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

/// A peer session on loopback: listening on `listen`, or connecting to `connect`.
async fn session_config(listen: Option<u16>, connect: Option<u16>) -> anyhow::Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    let mut set =
        |k: &str, v: String| config.insert_json5(k, &v).map_err(|e| anyhow::anyhow!("zenoh {k}: {e}"));
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    if let Some(port) = listen {
        set("listen/endpoints", format!("[\"{}\"]", endpoint(port)))?;
    }
    if let Some(port) = connect {
        set("connect/endpoints", format!("[\"{}\"]", endpoint(port)))?;
    }
    Ok(config)
}

fn pose(uav: &UavId, seq: usize) -> Pose {
    Pose {
        uav: uav.clone(),
        time: CommonTime(unix_ns()),
        position: Enu { east: seq as f64 * 0.01, north: 5.0, up: 55.0 },
        orientation: Quaternion { w: 1.0, x: 0.0, y: 0.0, z: 0.0 },
        velocity: Enu { east: 1.0, north: 0.0, up: 0.0 },
        fix: FixKind::Rtk,
    }
}

pub async fn run(args: &LatencyArgs) -> anyhow::Result<Section> {
    let (raw_port, agent_port) = (free_port(), free_port());
    let raw_pub = zenoh::open(session_config(Some(raw_port), None).await?)
        .await
        .map_err(|e| anyhow::anyhow!("raw publisher: {e}"))?;
    let raw_sub = zenoh::open(session_config(None, Some(raw_port)).await?)
        .await
        .map_err(|e| anyhow::anyhow!("raw subscriber: {e}"))?;
    let (a, b) = (UavId::new("a")?, UavId::new("b")?);
    let sender = SwarmLink::open(
        session_config(Some(agent_port), None).await?,
        a.clone(),
        Keys::default(),
        WireFormat::Postcard,
    )
    .await
    .context("the sending agent's link")?;
    let receiver = SwarmLink::open(
        session_config(None, Some(agent_port)).await?,
        b,
        Keys::default(),
        WireFormat::Postcard,
    )
    .await
    .context("the receiving agent's link")?;

    let payload_len = ultraspot_protocol::encode(&pose(&a, 0), WireFormat::Postcard)?.len();
    let raw: Arc<Mutex<Vec<i64>>> = Arc::default();
    let agent: Arc<Mutex<Vec<i64>>> = Arc::default();

    let subscriber = raw_sub.declare_subscriber(RAW_KEY).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let raw_seen = raw.clone();
    tokio::spawn(async move {
        while let Ok(sample) = subscriber.recv_async().await {
            let now = unix_ns();
            let bytes = sample.payload().to_bytes();
            if let Some(sent) = bytes.get(..8).and_then(|b| <[u8; 8]>::try_from(b).ok())
                && let Ok(mut v) = raw_seen.lock()
            {
                v.push(now - i64::from_le_bytes(sent));
            }
        }
    });
    let ultraspot_agent::link::Inbox { mut inbound, mut poses, .. } = receiver.inbound(false).await?;
    poses.follow(&std::collections::BTreeSet::from([a.clone()])).await?;
    let agent_seen = agent.clone();
    tokio::spawn(async move {
        while let Some(message) = inbound.recv().await {
            if let Inbound::PeerPose(pose) = message {
                let now = unix_ns();
                if let Ok(mut v) = agent_seen.lock() {
                    v.push(now - pose.time.as_nanos());
                }
            }
        }
    });

    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let warm_up = args.rate_hz.ceil() as usize;
    let topic = Topic::Pose { uav: a.clone() };
    let mut ticks = tokio::time::interval(period);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    for seq in 0..warm_up + args.samples {
        if seq == warm_up {
            // What arrived while routes were being set up is not part of the sample.
            tokio::time::sleep(Duration::from_millis(100)).await;
            if let Ok(mut v) = raw.lock() {
                v.clear();
            }
            if let Ok(mut v) = agent.lock() {
                v.clear();
            }
        }
        ticks.tick().await;
        // Raw and agent take turns going first, so neither always waits for the other.
        let raw_put = async {
            let mut bytes = vec![0u8; payload_len];
            bytes[..8].copy_from_slice(&unix_ns().to_le_bytes());
            raw_pub
                .put(RAW_KEY, bytes)
                .encoding(WireFormat::Postcard.encoding())
                .congestion_control(CongestionControl::Drop)
                .await
                .map_err(|e| anyhow::anyhow!("raw put: {e}"))
        };
        if seq % 2 == 0 {
            raw_put.await?;
            sender.publish(&topic, &pose(&a, seq)).await?;
        } else {
            sender.publish(&topic, &pose(&a, seq)).await?;
            raw_put.await?;
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut raw = raw.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.clone();
    let mut agent = agent.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.clone();
    let (raw_n, agent_n) = (raw.len(), agent.len());
    let (raw_p50, raw_p99, raw_max) = percentiles(&mut raw);
    let (agent_p50, agent_p99, agent_max) = percentiles(&mut agent);

    let mut section = Section::new(
        "latency",
        "(a) Pose publish → peer receive latency: agent vs raw Zenoh",
        &["path", "received / sent", "p50 µs", "p99 µs", "max µs"],
    );
    let row = |name: &str, n: usize, p50, p99, max| {
        vec![name.to_owned(), format!("{n} / {}", args.samples), us(p50), us(p99), us(max)]
    };
    section.rows.push(row(
        &format!("raw Zenoh put → subscriber ({payload_len} B)"),
        raw_n,
        raw_p50,
        raw_p99,
        raw_max,
    ));
    section.rows.push(row(
        "agent `SwarmLink::publish` → `Inbound::PeerPose`",
        agent_n,
        agent_p50,
        agent_p99,
        agent_max,
    ));
    let ratio = |agent: i64, raw: i64| agent as f64 / raw.max(1) as f64;
    let (r50, r99) = (ratio(agent_p50, raw_p50), ratio(agent_p99, raw_p99));
    section.verdicts.push(format!(
        "agent latency ≤ {TARGET_RATIO} × raw Zenoh: p50 {} ({r50:.2}×), p99 {} ({r99:.2}×)",
        met(r50 <= TARGET_RATIO),
        met(r99 <= TARGET_RATIO)
    ));
    section.notes.push(format!(
        "Two pairs of Zenoh peer sessions in one process on 127.0.0.1 (one pair raw, one pair \
         the agent's `SwarmLink`), {} Hz on each path, the two paths interleaved tick by tick. \
         Latency is the receiver's wall clock minus the sender's at the call (the same host \
         clock). The agent path includes postcard encoding, decoding with range checks, and the \
         hop through the inbound channel that the agent loop reads; the raw path is a put of \
         the same number of bytes and the subscriber's `recv_async`.",
        args.rate_hz
    ));
    drop(sender);
    drop(receiver);
    let _ = raw_pub.close().await;
    let _ = raw_sub.close().await;
    Ok(section)
}
