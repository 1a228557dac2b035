//! One-way latency of a signed pose over a Zenoh link on loopback, plain `tcp/` against mutual
//! TLS `tls/` (the swarm's certificates, as `ultraspot keys` writes them) and against mutual TLS
//! with the roster's access control on both nodes (`tls+acl`, as every `[tls]` agent runs
//! it, `security::acl::node_access_control`), in the same run: a
//! pair of peer sessions per transport, one listening and one connected to it, the first
//! putting and the second's subscriber callback taking the arrival time. Messages alternate
//! between the two pairs one by one, so both see the same machine load. The payload is sealed
//! once beforehand (signing is measured by `cargo bench -p ultraspot-protocol --bench
//! signed`); this is the link alone.
//!
//! `cargo bench -p ultraspot-tests --bench link_latency`

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use tokio::sync::mpsc;
use ultraspot_agent::security::keys::{self, KeySet, tls_files};
use ultraspot_agent::security::{RosterFile, acl};
use ultraspot_protocol::signed::{Signer, SigningKey};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::*;
use ultraspot_tests::free_port;

/// Timed messages per transport.
const MESSAGES: usize = 2000;
/// Untimed first messages per transport (routes, buffers, caches).
const WARM_UP: usize = 200;
/// Pause between messages: well above one latency, so each one crosses an idle link as a
/// 20 Hz pose does.
const GAP: Duration = Duration::from_millis(2);
/// Longest wait for one message.
const TIMEOUT: Duration = Duration::from_secs(5);
const KEY: &str = "swarm/a/pose";
/// Where the listening member is: an address of its own, not the router's (127.0.0.1).
const LISTENER: &str = "127.0.0.2";

struct Pair {
    name: &'static str,
    publisher: zenoh::Session,
    subscriber: zenoh::Session,
    arrivals: mpsc::UnboundedReceiver<Instant>,
    samples: Vec<Duration>,
}

impl Pair {
    /// A listening and a connected peer on `<scheme>/127.0.0.2:<free port>`, with the swarm's
    /// TLS settings of members `a` (which serves 127.0.0.2) and `b` when `keys` is given, and
    /// the roster's rules on both with `acl`.
    async fn open(name: &'static str, scheme: &str, keys: Option<&Path>, acl: bool) -> Result<Pair> {
        let rules = match keys {
            Some(dir) if acl => {
                let roster = RosterFile::load(&dir.join("roster.toml")).context("the key set's roster")?;
                Some(acl::node_access_control(&roster, &Keys::default()).to_string())
            }
            _ => None,
        };
        let endpoint = format!("[\"{scheme}/{LISTENER}:{}\"]", free_port());
        let config = |id: &str, listen: bool| -> Result<zenoh::Config> {
            let mut config = zenoh::Config::default();
            let mut settings = vec![
                ("mode", "\"peer\"".to_owned()),
                ("scouting/multicast/enabled", "false".to_owned()),
                (if listen { "listen/endpoints" } else { "connect/endpoints" }, endpoint.clone()),
            ];
            if let Some(dir) = keys {
                settings.extend(tls_files(dir, id).zenoh_settings());
            }
            if let Some(rules) = &rules {
                settings.push(("access_control", rules.clone()));
            }
            for (key, value) in settings {
                config.insert_json5(key, &value).map_err(|e| anyhow!("{key}: {e}"))?;
            }
            Ok(config)
        };
        let publisher = zenoh::open(config("a", true)?).await.map_err(|e| anyhow!("{name} listener: {e}"))?;
        let subscriber = zenoh::open(config("b", false)?).await.map_err(|e| anyhow!("{name} peer: {e}"))?;
        let (tx, arrivals) = mpsc::unbounded_channel();
        subscriber
            .declare_subscriber(KEY)
            .callback(move |_| {
                // The receiver lives as long as the pair; a send after it is gone is moot.
                let _ = tx.send(Instant::now());
            })
            .background()
            .await
            .map_err(|e| anyhow!("{name} subscriber: {e}"))?;
        Ok(Pair { name, publisher, subscriber, arrivals, samples: Vec::with_capacity(MESSAGES) })
    }

    /// Puts `payload` and waits for it at the subscriber; the put-to-callback time.
    async fn once(&mut self, payload: &[u8]) -> Result<Duration> {
        let sent = Instant::now();
        self.publisher
            .put(KEY, payload.to_vec())
            .encoding(signed::signed_encoding(WireFormat::Postcard))
            .await
            .map_err(|e| anyhow!("{} put: {e}", self.name))?;
        let arrived = tokio::time::timeout(TIMEOUT, self.arrivals.recv())
            .await
            .with_context(|| format!("{}: no message within {TIMEOUT:?}", self.name))?
            .ok_or_else(|| anyhow!("{}: subscriber gone", self.name))?;
        Ok(arrived.saturating_duration_since(sent))
    }

    /// Puts until the first one arrives: the subscription has reached the publisher.
    async fn wait_for_route(&mut self, payload: &[u8]) -> Result<()> {
        for _ in 0..50 {
            self.publisher.put(KEY, payload.to_vec()).await.map_err(|e| anyhow!("{} put: {e}", self.name))?;
            if tokio::time::timeout(Duration::from_millis(100), self.arrivals.recv()).await.is_ok() {
                // Drain any put that arrived late, so `once` pairs each put with its arrival.
                tokio::time::sleep(Duration::from_millis(200)).await;
                while self.arrivals.try_recv().is_ok() {}
                return Ok(());
            }
        }
        Err(anyhow!("{}: the subscription never reached the publisher", self.name))
    }

    fn report(&mut self) {
        self.samples.sort();
        let n = self.samples.len();
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        let mean = self.samples.iter().map(|d| us(*d)).sum::<f64>() / n as f64;
        println!(
            "| {:<4} | {n} | {:.0} | {:.0} | {:.0} | {:.0} |",
            self.name,
            us(self.samples[n / 2]),
            us(self.samples[n * 99 / 100]),
            mean,
            us(self.samples[n - 1]),
        );
    }
}

fn pose() -> Pose {
    Pose {
        uav: UavId::new("a").expect("a valid id"),
        time: CommonTime(1_767_225_600 * NANOS_PER_SEC),
        position: Enu::new(10.0, -5.0, 50.0),
        orientation: Quaternion::IDENTITY,
        velocity: Enu::new(1.0, 0.0, 0.0),
        fix: FixKind::Rtk,
    }
}

async fn run(dir: &Path) -> Result<()> {
    let uav = |id: &str| UavId::new(id).map_err(|e| anyhow!("{id}: {e}"));
    keys::generate(&KeySet {
        out: dir.to_owned(),
        uavs: vec![uav("a")?, uav("b")?],
        operators: vec![],
        router_hosts: vec![],
        listen_hosts: [(uav("a")?, vec![LISTENER.to_owned()])].into(),
        valid_days: 1,
        keys: Keys::default(),
        router_listen: vec![],
    })
    .context("writing a key set")?;
    let mut signer = Signer::new(SigningKey::from_seed(&[0xa; 32]), uav("a")?, 1);
    let payload = signer.seal(&pose(), KEY, WireFormat::Postcard, pose().time).context("sealing a pose")?;

    let mut pairs = [
        Pair::open("tcp", "tcp", None, false).await?,
        Pair::open("tls", "tls", Some(dir), false).await?,
        Pair::open("tls+acl", "tls", Some(dir), true).await?,
    ];
    for pair in &mut pairs {
        pair.wait_for_route(&payload).await?;
    }
    for i in 0..WARM_UP + MESSAGES {
        for pair in &mut pairs {
            let latency = pair.once(&payload).await?;
            if i >= WARM_UP {
                pair.samples.push(latency);
            }
            tokio::time::sleep(GAP).await;
        }
    }
    println!("signed pose, {} B, put → subscriber callback, µs", payload.len());
    println!("| link | messages | p50 | p99 | mean | max |");
    println!("|------|---------:|----:|----:|-----:|----:|");
    for pair in &mut pairs {
        pair.report();
    }
    for pair in pairs {
        pair.publisher.close().await.map_err(|e| anyhow!("close: {e}"))?;
        pair.subscriber.close().await.map_err(|e| anyhow!("close: {e}"))?;
    }
    Ok(())
}

fn main() -> Result<()> {
    // `cargo bench` passes `--bench`; nothing here takes arguments.
    let dir = std::env::temp_dir().join(format!("ultraspot-bench-keys-{}", std::process::id()));
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let result = runtime.block_on(run(&dir));
    let _ = std::fs::remove_dir_all(&dir);
    result
}
