//! The agent's own flight log (`ultraspot agent --log FILE`, or `[log] file`): JSON Lines in the
//! format of [`ultraspot_protocol::log`], written as the agent runs.
//!
//! It opens with a `meta` record (this UAV, its Wi-Wi master and slaves, its 60 GHz receiver),
//! then holds what the agent measured (its own `pose`, `gnss`, `wiwi`), what it heard (peers'
//! `pose` records, `spot` announcements), and what it decided and did (`estimate`, `schedule`,
//! `request`, `armed`, `fired`, `peer`), each as it happened, and ends with a `summary` of the
//! agent's counters. Tests and benches read these records instead of the agent's log text, and
//! `ultraspot-scenario score` scores the fired windows of such a log.
//!
//! Measurements are buffered and flushed at least every [`FLUSH_PERIOD`], so a crash loses at
//! most that much of them and `tail -f` follows a running agent; what the agent decided and did
//! (the rare lifecycle records) is flushed at once, so even a `SIGKILL` keeps every schedule
//! and trigger it had. A write that fails is counted ([`FlightLog::errors`], in the stop
//! summary) and said once, never silently dropped.

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tracing::warn;
use ultraspot_protocol::log::{
    DeviceMount, LOG_VERSION, LogMeta, LogRecord, LogWriter, MASTER_DEVICE, RECEIVER_DEVICE,
};
use ultraspot_protocol::{BodyVector, DeviceId, Geodetic, WIWI_WAVELENGTH_M};

use crate::config::AgentConfig;

/// Longest time a record waits in the buffer, host time.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);

/// The flight log could not be created.
#[derive(Debug, thiserror::Error)]
#[error("cannot create the flight log {path}: {source}")]
pub struct CreateError {
    pub path: PathBuf,
    pub source: io::Error,
}

/// An open flight log.
pub struct FlightLog {
    writer: LogWriter<BufWriter<File>>,
    path: PathBuf,
    last_flush: Instant,
    errors: u64,
}

impl FlightLog {
    /// Creates (or truncates) `path` and writes the `meta` record of `config`'s UAV. `origin`
    /// is the geodetic point of the ENU frame when known; otherwise 0° 0° 0 m is written and
    /// the positions stay in the swarm's own ENU frame.
    pub fn create(
        path: &Path,
        config: &AgentConfig,
        origin: Option<Geodetic>,
    ) -> Result<FlightLog, CreateError> {
        let error = |source| CreateError { path: path.to_owned(), source };
        let file = File::create(path).map_err(error)?;
        let mut log = FlightLog {
            writer: LogWriter::new(BufWriter::new(file)),
            path: path.to_owned(),
            last_flush: Instant::now(),
            errors: 0,
        };
        log.writer.write(&LogRecord::Meta(meta(config, origin))).map_err(error)?;
        Ok(log)
    }

    /// Appends one record; flushes a lifecycle record at once, any other when the last flush
    /// is [`FLUSH_PERIOD`] old.
    pub fn write(&mut self, record: &LogRecord) {
        let lifecycle = matches!(
            record,
            LogRecord::Schedule(_)
                | LogRecord::Request(_)
                | LogRecord::Armed(_)
                | LogRecord::Fired(_)
                | LogRecord::Peer(_)
        );
        let result = self.writer.write(record).and_then(|()| {
            if lifecycle || self.last_flush.elapsed() >= FLUSH_PERIOD {
                self.last_flush = Instant::now();
                self.writer.flush()
            } else {
                Ok(())
            }
        });
        if let Err(e) = result {
            if self.errors == 0 {
                warn!("writing the flight log {}: {e} (further failures are counted)", self.path.display());
            }
            self.errors += 1;
        }
    }

    /// Records that could not be written.
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// Writes the closing `summary` record and flushes.
    pub fn finish(mut self, summary: serde_json::Value) -> io::Result<()> {
        self.writer.write(&LogRecord::Summary(summary))?;
        self.writer.flush()
    }
}

/// This UAV as a log's `meta` record lists it: its master, slaves and receiver.
fn meta(config: &AgentConfig, origin: Option<Geodetic>) -> LogMeta {
    let mount =
        |device: DeviceId, offset: BodyVector| DeviceMount { uav: config.uav.clone(), device, offset };
    let mut devices = Vec::new();
    if let (Some(offset), Ok(id)) = (config.master, DeviceId::new(MASTER_DEVICE)) {
        devices.push(mount(id, offset));
    }
    devices.extend(config.devices.iter().map(|d| mount(d.id.clone(), d.offset)));
    if let Ok(id) = DeviceId::new(RECEIVER_DEVICE)
        && config.receiver != BodyVector::default()
    {
        devices.push(mount(id, config.receiver));
    }
    LogMeta {
        version: LOG_VERSION,
        lambda_m: WIWI_WAVELENGTH_M,
        origin: origin.unwrap_or(Geodetic::new(0.0, 0.0, 0.0)),
        uavs: vec![config.uav.clone()],
        devices,
    }
}
