//! Wi-Wi devices on serial ports: one port per device, `$WIWI,…*HH` lines (SPEC §6).
//!
//! Each port has its own thread, because serial reads block: it opens the port, feeds what it
//! reads to a [`Framer`], and sends every good report into a channel that
//! [`SerialSource::next`] drains. When the port goes away (unplugged, EOF, I/O error) the thread
//! reopens it with exponential backoff, so a loose USB cable costs samples, never the agent.
//! Garbage, partial and oversized lines are counted (see [`PortCounters`]), not fatal.

use std::io::ErrorKind;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use tokio::sync::mpsc;
use ultraspot_protocol::serial::{Framer, FramerCounters};
use ultraspot_protocol::{DeviceId, UavId, WiWiSample};

use super::{Source, SourceEvent};

/// One port and the device that reports on it.
#[derive(Debug, Clone, PartialEq)]
pub struct PortSpec {
    /// e.g. `/dev/ttyUSB0`.
    pub path: PathBuf,
    pub device: DeviceId,
    /// The UAV whose master the device is locked to.
    pub peer: UavId,
}

/// How ports are opened and reopened.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialSettings {
    pub baud: u32,
    /// Wait before the first reopen; doubled after each failed attempt.
    pub backoff_min: Duration,
    /// Longest wait between reopen attempts.
    pub backoff_max: Duration,
    /// Longest a read blocks: bounds how long a dropped source keeps its threads.
    pub read_timeout: Duration,
}

impl Default for SerialSettings {
    fn default() -> Self {
        SerialSettings {
            baud: 115_200,
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            read_timeout: Duration::from_millis(100),
        }
    }
}

/// What one port has seen since the source started.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PortCounters {
    pub path: PathBuf,
    pub device: Option<DeviceId>,
    /// Lines and bytes, as the framer counted them (`reports`, `bad_lines`, `oversized_lines`,
    /// `partial_lines`, `garbage_bytes`).
    pub framer: FramerCounters,
    /// Good reports of a device other than the port's (a miswired port); dropped.
    pub other_device_reports: u64,
    /// Successful opens after the first: how often the port came back.
    pub reopens: u64,
    /// Attempts to open the port that failed.
    pub failed_opens: u64,
    /// Whether the port is open now.
    pub connected: bool,
}

/// Samples waiting for [`SerialSource::next`]. Four devices at 20 Hz fill it in 50 s.
const QUEUE_SAMPLES: usize = 4096;

/// Wi-Wi reports from one serial port per device.
pub struct SerialSource {
    samples: mpsc::Receiver<WiWiSample>,
    counters: Vec<Arc<Mutex<PortCounters>>>,
    stop: Arc<AtomicBool>,
}

impl SerialSource {
    /// Starts one reader thread per port. Ports that cannot be opened yet are retried with
    /// backoff, so this never fails on a missing device. Samples are of `uav`'s devices.
    pub fn open(uav: UavId, ports: Vec<PortSpec>, settings: SerialSettings) -> SerialSource {
        let (sender, samples) = mpsc::channel(QUEUE_SAMPLES);
        let stop = Arc::new(AtomicBool::new(false));
        let counters = ports
            .into_iter()
            .map(|spec| {
                let counters = Arc::new(Mutex::new(PortCounters {
                    path: spec.path.clone(),
                    device: Some(spec.device.clone()),
                    ..PortCounters::default()
                }));
                let reader = PortReader {
                    spec,
                    uav: uav.clone(),
                    settings: settings.clone(),
                    sender: sender.clone(),
                    counters: counters.clone(),
                    stop: stop.clone(),
                };
                let name = format!("serial-{}", reader.spec.device);
                if let Err(e) = std::thread::Builder::new().name(name).spawn(move || reader.run()) {
                    tracing::error!("cannot start a serial reader thread: {e}");
                }
                counters
            })
            .collect();
        SerialSource { samples, counters, stop }
    }

    /// A snapshot of every port's counters, in the order the ports were given.
    pub fn counters(&self) -> Vec<PortCounters> {
        self.counters.iter().map(|c| lock(c).clone()).collect()
    }
}

impl Drop for SerialSource {
    fn drop(&mut self) {
        // The reader threads see this within one read timeout or backoff step and exit.
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Source for SerialSource {
    async fn next(&mut self) -> Option<SourceEvent> {
        self.samples.recv().await.map(SourceEvent::WiWi)
    }
}

fn lock(counters: &Mutex<PortCounters>) -> std::sync::MutexGuard<'_, PortCounters> {
    // Counters stay meaningful even if a holder panicked mid-update.
    counters.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The blocking side of one port.
struct PortReader {
    spec: PortSpec,
    uav: UavId,
    settings: SerialSettings,
    sender: mpsc::Sender<WiWiSample>,
    counters: Arc<Mutex<PortCounters>>,
    stop: Arc<AtomicBool>,
}

/// Why a reader stopped reading an open port.
enum Closed {
    /// The port went away: reopen it.
    Lost,
    /// The source was dropped: end the thread.
    Stopped,
}

impl PortReader {
    fn run(self) {
        let path = self.spec.path.display().to_string();
        let mut framer = Framer::default();
        let mut backoff = self.settings.backoff_min;
        let mut opened_before = false;
        while !self.stopped() {
            let port =
                serialport::new(path.as_str(), self.settings.baud).timeout(self.settings.read_timeout).open();
            let mut port = match port {
                Ok(port) => port,
                Err(e) => {
                    let failures = {
                        let mut c = lock(&self.counters);
                        c.failed_opens += 1;
                        c.failed_opens
                    };
                    // Log the first failure of an outage, not every retry.
                    if backoff == self.settings.backoff_min {
                        tracing::warn!("serial port {path}: cannot open ({e}); retrying with backoff");
                    } else {
                        tracing::debug!("serial port {path}: open attempt {failures} failed: {e}");
                    }
                    self.pause(backoff);
                    backoff = (backoff * 2).min(self.settings.backoff_max);
                    continue;
                }
            };
            {
                let mut c = lock(&self.counters);
                c.connected = true;
                c.reopens += u64::from(opened_before);
            }
            tracing::info!("serial port {path}: open for device {}", self.spec.device);
            opened_before = true;
            backoff = self.settings.backoff_min;
            let closed = self.read_until_closed(port.as_mut(), &mut framer, &path);
            // A line cut by the unplug is lost; the next one starts fresh.
            framer.reset_line();
            {
                let mut c = lock(&self.counters);
                c.connected = false;
                c.framer = framer.counters();
            }
            match closed {
                Closed::Stopped => return,
                Closed::Lost => self.pause(self.settings.backoff_min),
            }
        }
    }

    fn read_until_closed(
        &self,
        port: &mut dyn serialport::SerialPort,
        framer: &mut Framer,
        path: &str,
    ) -> Closed {
        let mut buf = [0u8; 512];
        loop {
            if self.stopped() {
                return Closed::Stopped;
            }
            let n = match port.read(&mut buf) {
                Ok(0) => {
                    tracing::warn!("serial port {path}: end of file; reopening");
                    return Closed::Lost;
                }
                Ok(n) => n,
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::Interrupted) => continue,
                Err(e) => {
                    tracing::warn!("serial port {path}: {e}; reopening");
                    return Closed::Lost;
                }
            };
            for frame in framer.push(&buf[..n]) {
                match frame {
                    Ok(report) if report.device == self.spec.device => {
                        let sample = report.into_sample(self.uav.clone(), self.spec.peer.clone());
                        if self.sender.blocking_send(sample).is_err() {
                            return Closed::Stopped;
                        }
                    }
                    Ok(report) => {
                        lock(&self.counters).other_device_reports += 1;
                        tracing::debug!("serial port {path}: report of device {} dropped", report.device);
                    }
                    Err(e) => tracing::debug!("serial port {path}: line skipped: {e}"),
                }
            }
            lock(&self.counters).framer = framer.counters();
        }
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Sleeps `total`, in steps short enough to notice a stop.
    fn pause(&self, total: Duration) {
        let step = self.settings.read_timeout;
        let mut left = total;
        while !left.is_zero() && !self.stopped() {
            let nap = left.min(step);
            std::thread::sleep(nap);
            left -= nap;
        }
    }
}
