//! The operator bridge: every sample under `<prefix>/**` of a Zenoh swarm, drawn by a
//! [`Recorder`].
//!
//! [`run`] is the whole bridge; the `ultraspot-viz` binary only parses flags and opens the
//! recorder. Samples that do not parse (unknown key, bad payload) are skipped and counted in
//! [`Counts`]: a bridge must keep drawing whatever else the swarm says. Liveliness tokens
//! (`<prefix>/*/alive`, with history) mark UAVs online and offline.

use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;

use tracing::{info, warn};
use ultraspot_protocol::tls::{TlsFiles, is_tls_endpoint};
use ultraspot_protocol::{Keys, Topic};
use zenoh::sample::{Sample, SampleKind};

use crate::wire::WireMessage;
use crate::{Error, Recorder, Result};

/// How the bridge joins the swarm: the flags of the Zenoh examples.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Key prefix of the swarm (`swarm` by default).
    pub keys: Keys,
    /// A Zenoh configuration file (JSON5) to start from; the fields below override it.
    pub config_file: Option<PathBuf>,
    /// `peer` or `client`.
    pub mode: Option<String>,
    /// Endpoints to connect to, e.g. `tcp/10.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Whether to find peers by UDP multicast scouting (Zenoh's default).
    pub multicast_scouting: bool,
    /// Mutual TLS with the swarm's certificates (`ultraspot keys --operator ..`): needed to
    /// join a swarm whose router or agents only accept `tls/` links.
    pub tls: Option<TlsFiles>,
    /// Extra `KEY:JSON5` settings, applied last.
    pub extra: Vec<(String, String)>,
    /// How often the counts are summarised in the log.
    pub summary_period: Duration,
}

impl Default for BridgeConfig {
    fn default() -> BridgeConfig {
        BridgeConfig {
            keys: Keys::default(),
            config_file: None,
            mode: None,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: true,
            tls: None,
            extra: Vec::new(),
            summary_period: Duration::from_secs(10),
        }
    }
}

impl BridgeConfig {
    /// The Zenoh configuration these settings describe. With TLS, every endpoint given here
    /// must be `tls/`: a plain one would carry the swarm's traffic unencrypted.
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        if self.tls.is_some()
            && let Some(e) = self.connect.iter().chain(&self.listen).find(|e| !is_tls_endpoint(e))
        {
            return Err(Error::Config(format!(
                "{e} is not encrypted: with TLS every endpoint is tls/HOST:PORT"
            )));
        }
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &str, value: &str| {
            config.insert_json5(key, value).map_err(|e| Error::Config(format!("{key} = {value}: {e}")))
        };
        // JSON is JSON5, and serde_json does the quoting.
        if let Some(mode) = &self.mode {
            set("mode", &serde_json::Value::from(mode.as_str()).to_string())?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", &serde_json::Value::from(self.connect.clone()).to_string())?;
        }
        if !self.listen.is_empty() {
            set("listen/endpoints", &serde_json::Value::from(self.listen.clone()).to_string())?;
        }
        set("scouting/multicast/enabled", &self.multicast_scouting.to_string())?;
        for (key, value) in self.tls.iter().flat_map(TlsFiles::zenoh_settings) {
            set(key, &value)?;
        }
        for (key, value) in &self.extra {
            set(key, value)?;
        }
        Ok(config)
    }
}

/// What the bridge saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Samples received on `<prefix>/**`.
    pub received: u64,
    /// Messages drawn.
    pub logged: u64,
    /// Samples whose key is no ultraspot topic.
    pub bad_keys: u64,
    /// Samples whose payload did not decode.
    pub bad_payloads: u64,
    /// Liveliness changes (UAVs going online or offline).
    pub liveliness: u64,
}

impl std::fmt::Display for Counts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} samples received, {} drawn, {} skipped for an unknown key, {} for a bad payload; {} liveliness changes",
            self.received, self.logged, self.bad_keys, self.bad_payloads, self.liveliness
        )
    }
}

/// Individual warnings per kind of skip before only the periodic summary reports them.
const WARNINGS_PER_KIND: u64 = 10;

/// Runs the bridge until `shutdown` completes, then flushes the recorder and closes the
/// session. Returns what was seen.
pub async fn run(
    config: &BridgeConfig,
    recorder: &mut Recorder,
    shutdown: impl Future<Output = ()>,
) -> Result<Counts> {
    let session = zenoh::open(config.zenoh_config()?).await?;
    let everything = config.keys.everything();
    let samples = session.declare_subscriber(&everything).await?;
    let alive = session.liveliness().declare_subscriber(config.keys.all_alive()).history(true).await?;
    info!("bridge subscribed to {everything} and {}", config.keys.all_alive());

    let mut counts = Counts::default();
    let mut summary = tokio::time::interval(config.summary_period);
    summary.tick().await;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            sample = samples.recv_async() => match sample {
                Ok(sample) => handle_sample(&config.keys, recorder, &mut counts, &sample)?,
                Err(_) => break, // The session closed underneath us.
            },
            token = alive.recv_async() => match token {
                Ok(token) => handle_liveliness(&config.keys, recorder, &mut counts, &token)?,
                Err(_) => break,
            },
            _ = summary.tick() => info!("{counts}"),
        }
    }
    info!("bridge stopping: {counts}");
    recorder.flush()?;
    session.close().await?;
    Ok(counts)
}

fn handle_sample(keys: &Keys, recorder: &mut Recorder, counts: &mut Counts, sample: &Sample) -> Result<()> {
    counts.received += 1;
    if sample.kind() == SampleKind::Delete {
        return Ok(());
    }
    let key = sample.key_expr().as_str();
    let topic = match keys.parse(key) {
        Ok(topic) => topic,
        Err(e) => {
            counts.bad_keys += 1;
            if counts.bad_keys <= WARNINGS_PER_KIND {
                warn!("skipping sample #{} with an unknown key: {e}", counts.bad_keys);
            }
            return Ok(());
        }
    };
    let payload = sample.payload().to_bytes();
    match WireMessage::decode(&topic, &payload, &sample.encoding().to_string()) {
        Ok(Some(message)) => {
            recorder.log_message(&message)?;
            counts.logged += 1;
        }
        Ok(None) => {}
        Err(e) => {
            counts.bad_payloads += 1;
            if counts.bad_payloads <= WARNINGS_PER_KIND {
                warn!("skipping bad payload #{} on {key}: {e}", counts.bad_payloads);
            }
        }
    }
    Ok(())
}

fn handle_liveliness(
    keys: &Keys,
    recorder: &mut Recorder,
    counts: &mut Counts,
    token: &Sample,
) -> Result<()> {
    let Ok(Topic::Alive { uav }) = keys.parse(token.key_expr().as_str()) else {
        counts.bad_keys += 1;
        return Ok(());
    };
    counts.liveliness += 1;
    let online = token.kind() == SampleKind::Put;
    // A token carries no time: the change goes on the swarm's clock (simulated or not) at the
    // latest instant heard, never on this ground station's own clock.
    recorder.log_liveliness(&uav, online, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_tls(connect: &str) -> BridgeConfig {
        BridgeConfig {
            connect: vec![connect.to_owned()],
            tls: Some(TlsFiles {
                ca: "keys/ca.pem".into(),
                certificate: "keys/op/cert.pem".into(),
                private_key: "keys/op/key.pem".into(),
                mtls: true,
            }),
            ..BridgeConfig::default()
        }
    }

    #[test]
    fn tls_settings_reach_zenoh_and_plain_endpoints_are_refused_with_them() {
        let config = with_tls("tls/127.0.0.1:7447").zenoh_config().unwrap();
        assert_eq!(
            config.get_json("transport/link/tls/connect_certificate").unwrap(),
            r#""keys/op/cert.pem""#
        );
        assert_eq!(config.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
        let refused = with_tls("tcp/127.0.0.1:7447").zenoh_config().unwrap_err();
        assert!(refused.to_string().contains("tcp/127.0.0.1:7447 is not encrypted"), "{refused}");
    }
}
