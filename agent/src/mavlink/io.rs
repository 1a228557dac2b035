//! The autopilot link's I/O: a UDP socket or a serial port around an [`Autopilot`].
//!
//! Endpoints are written as MAVProxy and pymavlink write them:
//!
//! - `udpin:0.0.0.0:14540`: listen; answer whoever sent the last frame (PX4 SITL sends its
//!   offboard stream to 14540, a mavlink-router endpoint can send anywhere).
//! - `udpout:127.0.0.1:14550`: send first (heartbeats) to an autopilot or router listening
//!   there, and read its answers.
//! - `serial:/dev/ttyACM0:921600`: a serial port (a flight controller's TELEM port or USB),
//!   reopened after a fixed pause when it goes away.
//!
//! One task owns the [`Autopilot`]: it feeds it datagrams or serial bytes, sends what it
//! polls, wakes at its timers, and passes poses on to [`MavlinkLink::next`].

use std::io::{ErrorKind, Read, Write};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tracing::{info, warn};
use ultraspot_protocol::{Guidance, Pose};

use super::autopilot::{Autopilot, AutopilotCounters};
use crate::clock::Clock;

/// Where the autopilot is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    UdpIn(SocketAddr),
    UdpOut(SocketAddr),
    Serial { path: String, baud: u32 },
}

impl Endpoint {
    /// Parses `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:PATH:BAUD`.
    pub fn parse(text: &str) -> Result<Endpoint, String> {
        let (kind, rest) = text.split_once(':').ok_or("expected udpin:…, udpout:… or serial:…")?;
        let address = |rest: &str| {
            rest.parse::<SocketAddr>().map_err(|e| format!("{rest:?} is not an IP address and port: {e}"))
        };
        match kind {
            "udpin" => Ok(Endpoint::UdpIn(address(rest)?)),
            "udpout" => Ok(Endpoint::UdpOut(address(rest)?)),
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or("expected serial:PATH:BAUD")?;
                let baud = baud.parse::<u32>().ok().filter(|b| *b > 0).ok_or("the baud rate must be > 0")?;
                if path.is_empty() {
                    return Err("the serial path is empty".into());
                }
                Ok(Endpoint::Serial { path: path.to_owned(), baud })
            }
            other => Err(format!("unknown link kind {other:?}: use udpin, udpout or serial")),
        }
    }
}

/// Poses that may wait for the agent's loop; a 50 Hz autopilot fills it in 20 s.
const QUEUE_POSES: usize = 1024;
/// Largest datagram read; a MAVLink 2 frame is at most 280 bytes, routers pack several.
const DATAGRAM_BYTES: usize = 2048;
/// Pause before a lost serial port is opened again.
const SERIAL_REOPEN: Duration = Duration::from_secs(1);
/// Longest a serial read blocks, which is also how late a queued frame may be written.
const SERIAL_READ_TIMEOUT: Duration = Duration::from_millis(20);

/// The running link: poses out, guidance in, counters to look at.
pub struct MavlinkLink {
    poses: mpsc::Receiver<Pose>,
    guidance: mpsc::UnboundedSender<Guidance>,
    counters: Arc<Mutex<AutopilotCounters>>,
}

/// Why the link could not start.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot bind the MAVLink UDP socket {address}: {source}")]
    Bind { address: SocketAddr, source: std::io::Error },
    #[error("cannot start the MAVLink serial thread: {0}")]
    Worker(std::io::Error),
}

impl MavlinkLink {
    /// Opens `endpoint` and starts the link's task on the current tokio runtime.
    pub async fn open(
        endpoint: &Endpoint,
        autopilot: Autopilot,
        clock: Arc<dyn Clock>,
    ) -> Result<MavlinkLink, LinkError> {
        let (pose_tx, poses) = mpsc::channel(QUEUE_POSES);
        let (guidance, guidance_rx) = mpsc::unbounded_channel();
        let counters = Arc::new(Mutex::new(AutopilotCounters::default()));
        let transport = match endpoint {
            Endpoint::UdpIn(address) => Transport::Udp { socket: bind(*address).await?, peer: None },
            Endpoint::UdpOut(address) => {
                let local = if address.ip().is_loopback() { "127.0.0.1:0" } else { "0.0.0.0:0" };
                let local: SocketAddr = local.parse().map_err(|_| LinkError::Bind {
                    address: *address,
                    source: std::io::Error::from(ErrorKind::InvalidInput),
                })?;
                Transport::Udp { socket: bind(local).await?, peer: Some(*address) }
            }
            Endpoint::Serial { path, baud } => Transport::Serial(SerialWorker::start(path, *baud)?),
        };
        info!(?endpoint, "MAVLink link open");
        if autopilot.sends_unsigned_setpoints() {
            warn!(
                "MAVLink: setpoints go out unsigned (mavlink.allow_unsigned_setpoints): anyone who reaches \
                 this link can send poses to the agent and setpoints to the autopilot; bench setups only"
            );
        }
        let task = LinkTask { autopilot, clock, transport, pose_tx, guidance_rx, counters: counters.clone() };
        tokio::spawn(task.run());
        Ok(MavlinkLink { poses, guidance, counters })
    }

    /// The next pose from the autopilot; `None` once the link's task has ended.
    pub async fn next(&mut self) -> Option<Pose> {
        self.poses.recv().await
    }

    /// Where to hand guidance to the link; it becomes a setpoint only if sending is enabled.
    pub fn guidance_sender(&self) -> mpsc::UnboundedSender<Guidance> {
        self.guidance.clone()
    }

    /// A snapshot of the link's counters.
    pub fn counters(&self) -> AutopilotCounters {
        *self.counters.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

async fn bind(address: SocketAddr) -> Result<UdpSocket, LinkError> {
    UdpSocket::bind(address).await.map_err(|source| LinkError::Bind { address, source })
}

enum Transport {
    /// `peer`: where frames go; for `udpin`, the sender of the last good datagram.
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
    },
    Serial(SerialWorker),
}

struct LinkTask {
    autopilot: Autopilot,
    clock: Arc<dyn Clock>,
    transport: Transport,
    pose_tx: mpsc::Sender<Pose>,
    guidance_rx: mpsc::UnboundedReceiver<Guidance>,
    counters: Arc<Mutex<AutopilotCounters>>,
}

impl LinkTask {
    async fn run(mut self) {
        let mut datagram = vec![0u8; DATAGRAM_BYTES];
        loop {
            let now = self.clock.now();
            if self.autopilot.poll_timeout() <= now {
                self.autopilot.handle_timeout(now);
            }
            self.flush().await;
            while let Some(pose) = self.autopilot.poll_pose() {
                if self.pose_tx.send(pose).await.is_err() {
                    return;
                }
            }
            *self.counters.lock().unwrap_or_else(PoisonError::into_inner) = self.autopilot.counters();
            let wait = u64::try_from(self.clock.host_nanos_until(self.autopilot.poll_timeout())).unwrap_or(0);
            let sleep = tokio::time::sleep(Duration::from_nanos(wait));
            match &mut self.transport {
                Transport::Udp { socket, peer } => tokio::select! {
                    received = socket.recv_from(&mut datagram) => match received {
                        Ok((n, from)) => {
                            let now = self.clock.now();
                            let before = self.autopilot.counters().frames.frames;
                            self.autopilot.handle_bytes(&datagram[..n], now);
                            self.autopilot.end_datagram();
                            // Only a sender of real frames becomes the peer: stray traffic
                            // must not divert the setpoints.
                            if self.autopilot.counters().frames.frames > before {
                                *peer = Some(from);
                            }
                        }
                        Err(e) => warn!("MAVLink UDP receive: {e}"),
                    },
                    Some(guidance) = self.guidance_rx.recv() => {
                        self.autopilot.handle_guidance(&guidance, self.clock.now());
                    }
                    () = sleep => {}
                },
                Transport::Serial(worker) => tokio::select! {
                    Some(bytes) = worker.received.recv() => {
                        self.autopilot.handle_bytes(&bytes, self.clock.now());
                    }
                    Some(guidance) = self.guidance_rx.recv() => {
                        self.autopilot.handle_guidance(&guidance, self.clock.now());
                    }
                    () = sleep => {}
                },
            }
        }
    }

    /// Sends every frame the autopilot core has queued.
    async fn flush(&mut self) {
        while let Some(frame) = self.autopilot.poll_transmit() {
            match &mut self.transport {
                Transport::Udp { socket, peer: Some(peer) } => {
                    if let Err(e) = socket.send_to(&frame, *peer).await {
                        warn!("MAVLink UDP send to {peer}: {e}");
                    }
                }
                // `udpin` before the autopilot spoke: nobody to send to yet.
                Transport::Udp { peer: None, .. } => {}
                Transport::Serial(worker) => {
                    let _ = worker.outgoing.send(frame);
                }
            }
        }
    }
}

/// A thread that owns a serial port: it reads bytes into a channel and writes queued frames
/// between reads.
struct SerialWorker {
    received: mpsc::Receiver<Vec<u8>>,
    outgoing: std::sync::mpsc::Sender<Vec<u8>>,
    stop: Arc<AtomicBool>,
}

impl SerialWorker {
    fn start(path: &str, baud: u32) -> Result<SerialWorker, LinkError> {
        let (bytes_tx, received) = mpsc::channel(QUEUE_POSES);
        let (outgoing, frames) = std::sync::mpsc::channel::<Vec<u8>>();
        let stop = Arc::new(AtomicBool::new(false));
        let (path, stopped) = (path.to_owned(), stop.clone());
        std::thread::Builder::new()
            .name("mavlink-serial".into())
            .spawn(move || {
                while !stopped.load(Ordering::Relaxed) {
                    let port = serialport::new(path.as_str(), baud).timeout(SERIAL_READ_TIMEOUT).open();
                    let mut port = match port {
                        Ok(port) => port,
                        Err(e) => {
                            warn!("MAVLink serial port {path}: cannot open ({e}); retrying");
                            std::thread::sleep(SERIAL_REOPEN);
                            continue;
                        }
                    };
                    info!("MAVLink serial port {path}: open");
                    let mut buf = [0u8; 512];
                    loop {
                        if stopped.load(Ordering::Relaxed) {
                            return;
                        }
                        match port.read(&mut buf) {
                            Ok(0) => break,
                            Ok(n) => {
                                if bytes_tx.blocking_send(buf[..n].to_vec()).is_err() {
                                    return;
                                }
                            }
                            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                            Err(e) => {
                                warn!("MAVLink serial port {path}: {e}; reopening");
                                break;
                            }
                        }
                        // Frames queued while the port was away are stale: they go with it.
                        if frames.try_iter().any(|frame| port.write_all(&frame).is_err()) {
                            break;
                        }
                    }
                    std::thread::sleep(SERIAL_REOPEN);
                }
            })
            .map_err(LinkError::Worker)?;
        Ok(SerialWorker { received, outgoing, stop })
    }
}

impl Drop for SerialWorker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_written_as_mavproxy_writes_them() {
        let udp: SocketAddr = "127.0.0.1:14540".parse().unwrap();
        assert_eq!(Endpoint::parse("udpin:127.0.0.1:14540"), Ok(Endpoint::UdpIn(udp)));
        assert_eq!(Endpoint::parse("udpout:127.0.0.1:14540"), Ok(Endpoint::UdpOut(udp)));
        assert_eq!(
            Endpoint::parse("serial:/dev/ttyACM0:921600"),
            Ok(Endpoint::Serial { path: "/dev/ttyACM0".into(), baud: 921_600 })
        );
        for bad in
            ["udp:1.2.3.4:5", "udpin:localhost", "serial:/dev/ttyS0", "serial::57600", "serial:/dev/x:0"]
        {
            assert!(Endpoint::parse(bad).is_err(), "{bad}");
        }
    }
}
