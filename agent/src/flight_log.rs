//! The agent's own flight log (`ultraspot agent --log FILE`, or `[log] file`): JSON Lines in the
//! format of [`ultraspot_protocol::log`], written as the agent runs.
//!
//! It opens with a `meta` record (this UAV, its Wi-Wi master and slaves, its 60 GHz receiver),
//! then holds what the agent measured (its own `pose`, `gnss`, `wiwi`; left out with
//! `[log] measurements = false`), what it heard (peers' `pose` records, left out likewise;
//! `devices`, `spot` announcements), and what it decided and did (`estimate`, `schedule`,
//! `request`, `armed`, `fired`, `peer`), each as it happened, and ends with a `summary` of the
//! agent's counters. Tests and benches read these records instead of the agent's log text, and
//! `ultraspot-scenario score` scores the fired windows of such a log.
//!
//! The file is written by a thread of its own: the agent's loop only hands it each record, so
//! a disk that stalls (writeback under load takes tens of ms) never holds up the loop, its
//! inbound queue or its timers. Measurements are buffered and flushed at least every
//! [`FLUSH_PERIOD`], so a crash loses at most that much of them and `tail -f` follows a
//! running agent; what the agent decided and did (the rare lifecycle records) is flushed with
//! the batch that carries it, within [`BATCH_PERIOD`], so even a `SIGKILL` keeps every schedule
//! and trigger it had until then. A write that fails is
//! counted ([`FlightLog::errors`], in the stop summary) and said once, never silently dropped.

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::warn;
use ultraspot_protocol::log::{
    DeviceMount, LOG_VERSION, LogMeta, LogRecord, LogWriter, MASTER_DEVICE, RECEIVER_DEVICE,
};
use ultraspot_protocol::{BodyVector, DeviceId, Geodetic, WIWI_WAVELENGTH_M};

use crate::config::AgentConfig;

/// Longest time a measurement waits in the buffer, host time.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);
/// How often the writer takes what the agent handed it, host time. The writer sleeps between
/// batches instead of waking for every record: at hundreds of records a second, a wake-up per
/// record costs the loaded machine more than the writing does.
pub const BATCH_PERIOD: Duration = Duration::from_millis(20);

/// The flight log could not be created.
#[derive(Debug, thiserror::Error)]
#[error("cannot create the flight log {path}: {source}")]
pub struct CreateError {
    pub path: PathBuf,
    pub source: io::Error,
}

/// An open flight log, written by its own thread.
pub struct FlightLog {
    records: mpsc::Sender<LogRecord>,
    /// Whether poses, fixes and Wi-Wi reports are kept (`[log] measurements`).
    measurements: bool,
    writer: JoinHandle<()>,
    errors: Arc<AtomicU64>,
}

impl FlightLog {
    /// Creates (or truncates) `path`, writes the `meta` record of `config`'s UAV and starts the
    /// writer thread. `origin` is the geodetic point of the ENU frame when known; otherwise
    /// 0° 0° 0 m is written and the positions stay in the swarm's own ENU frame.
    pub fn create(
        path: &Path,
        config: &AgentConfig,
        origin: Option<Geodetic>,
    ) -> Result<FlightLog, CreateError> {
        let error = |source| CreateError { path: path.to_owned(), source };
        let file = File::create(path).map_err(error)?;
        let mut writer = LogWriter::new(BufWriter::new(file));
        writer.write(&LogRecord::Meta(meta(config, origin))).map_err(error)?;
        let (records, inbox) = mpsc::channel();
        let errors = Arc::new(AtomicU64::new(0));
        let (path, counted) = (path.to_owned(), errors.clone());
        let writer = std::thread::Builder::new()
            .name("flight-log".into())
            .spawn(move || write_all(writer, &inbox, &path, &counted))
            .map_err(error)?;
        Ok(FlightLog { records, measurements: config.log.measurements, writer, errors })
    }

    /// Hands one record to the writer; a measurement is left out of a decisions-only log.
    pub fn write(&self, record: LogRecord) {
        if !self.measurements
            && matches!(record, LogRecord::Pose(_) | LogRecord::Gnss(_) | LogRecord::Wiwi(_))
        {
            return;
        }
        if self.records.send(record).is_err() {
            // The writer is gone (it panicked): what it would have written is lost, and said so.
            self.errors.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records that could not be written so far.
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::Relaxed)
    }

    /// Writes the closing `summary` record, waits for the writer to flush everything, and
    /// returns how many records could not be written.
    pub fn finish(self, summary: serde_json::Value) -> u64 {
        self.write(LogRecord::Summary(summary));
        drop(self.records);
        if self.writer.join().is_err() {
            self.errors.fetch_add(1, Ordering::Relaxed);
        }
        self.errors.load(Ordering::Relaxed)
    }
}

/// The writer thread: every record from `inbox`, until the agent drops its end; then a flush.
///
/// It sleeps until a record comes (an agent with nothing to log costs nothing), then lets the
/// batch gather for [`BATCH_PERIOD`] and writes it: one wake-up per batch, not per record. A
/// batch with a lifecycle record is flushed at once; measurements within [`FLUSH_PERIOD`].
fn write_all(
    mut writer: LogWriter<BufWriter<File>>,
    inbox: &mpsc::Receiver<LogRecord>,
    path: &Path,
    errors: &AtomicU64,
) {
    let fail = |e: io::Error| {
        if errors.fetch_add(1, Ordering::Relaxed) == 0 {
            warn!("writing the flight log {}: {e} (further failures are counted)", path.display());
        }
    };
    let write = |writer: &mut LogWriter<BufWriter<File>>, record: &LogRecord| -> bool {
        if let Err(e) = writer.write(record) {
            fail(e);
        }
        matches!(
            record,
            LogRecord::Schedule(_)
                | LogRecord::Request(_)
                | LogRecord::Armed(_)
                | LogRecord::Fired(_)
                | LogRecord::Peer(_)
                | LogRecord::Summary(_)
        )
    };
    // When the oldest record not yet flushed was written, if there is one.
    let mut unflushed_since: Option<Instant> = None;
    loop {
        let first = match unflushed_since {
            None => inbox.recv().ok(),
            Some(since) => match inbox.recv_timeout(FLUSH_PERIOD.saturating_sub(since.elapsed())) {
                Ok(record) => Some(record),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if let Err(e) = writer.flush() {
                        fail(e);
                    }
                    unflushed_since = None;
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => None,
            },
        };
        let Some(first) = first else { break };
        std::thread::sleep(BATCH_PERIOD);
        let mut lifecycle = write(&mut writer, &first);
        let open = loop {
            match inbox.try_recv() {
                Ok(record) => lifecycle |= write(&mut writer, &record),
                Err(mpsc::TryRecvError::Empty) => break true,
                Err(mpsc::TryRecvError::Disconnected) => break false,
            }
        };
        let since = *unflushed_since.get_or_insert_with(Instant::now);
        if !open {
            break;
        }
        if lifecycle || since.elapsed() >= FLUSH_PERIOD {
            if let Err(e) = writer.flush() {
                fail(e);
            }
            unflushed_since = None;
        }
    }
    if let Err(e) = writer.flush() {
        fail(e);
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
