//! Where an agent's measurements come from: a simulated world, Wi-Wi devices on serial ports,
//! or a recorded flight log. All three hand out [`SourceEvent`]s through one [`Source`] trait,
//! so the runtime's `select!` has one arm for its inputs whatever they are.
//!
//! ```text
//!  sim::SimSource        (scenario + seed, played at `speed`× on a PlaybackClock)  ─┐
//!  serial::SerialSource  ($WIWI lines, one port per device, reopened with backoff) ─┼─► Source::next()
//!  replay::ReplaySource  (JSON Lines log at `speed`×, or as fast as possible)       ─┘
//! ```
//!
//! A source yields only what this UAV itself measures: its poses, its GNSS/RTK fixes and the
//! reports of its own Wi-Wi devices. Other UAVs' data comes from them over Zenoh, and the spots
//! this UAV offers come from its `[[spot]]` configuration — in every mode, so a simulated swarm
//! exercises the same paths as a real one.
//!
//! Simulation and replay run on their own [`PlaybackClock`]: the common clock of the recorded or
//! simulated world, accelerated, which the runtime uses in place of the system clock so that
//! triggers fire in the same (accelerated) time as the measurements.
//! [`open`] builds the source and its clock from an [`AgentConfig`].

pub mod replay;
pub mod serial;
#[cfg(feature = "sim")]
pub mod sim;

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use ultraspot_protocol::{CommonTime, UavId};

use crate::clock::{Clock, SystemClock};
use crate::config::{AgentConfig, SourceConfig};

pub use replay::{ReplayCounters, ReplaySource};
pub use serial::{PortCounters, PortSpec, SerialSettings, SerialSource};
#[cfg(feature = "sim")]
pub use sim::SimSource;

pub use ultraspot_coordination::measurement::SourceEvent;

/// A stream of this UAV's measurements.
pub trait Source {
    /// The next event, returned once it is due on the source's clock; `None` when the source is
    /// exhausted (a simulation or log has ended; serial sources never end).
    ///
    /// Cancel safe: the runtime polls it in a `select!` beside the network, so a call dropped
    /// before it returns must leave its event for the next call.
    fn next(&mut self) -> impl Future<Output = Option<SourceEvent>> + Send;
}

/// Why a source could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Scenario(#[from] ultraspot_sim::ScenarioError),
    #[error(
        "[source.sim]: this agent was built without the simulator (cargo feature `sim`); use \
         [source.serial] or [source.replay], or build with the default features"
    )]
    NoSimulator,
    #[error("scenario {scenario} has no UAV {uav}")]
    UavNotInScenario { scenario: String, uav: UavId },
    #[error("cannot open the flight log {path}: {source}")]
    Log { path: std::path::PathBuf, source: std::io::Error },
    #[error("cannot start the source's worker thread: {0}")]
    Worker(std::io::Error),
    #[error("port {path}: no [[device]] {device} in the configuration")]
    UnknownDevice { path: std::path::PathBuf, device: String },
}

/// The common clock of a simulated or recorded world, played `speed` times faster than the
/// host's wall clock from a wall-clock origin:
///
/// `common = origin + (wall − wall_origin) × speed`
///
/// Agents that share `origin`, `wall_origin` and `speed` (the scenario start, a Unix time given
/// to all of them, the acceleration) read the same common time without talking to each other,
/// to the accuracy of their hosts' clocks. Wall time advances with `tokio::time::Instant` from
/// one anchor, so an NTP step cannot move it and tokio's paused test time drives it.
#[derive(Debug, Clone)]
pub struct PlaybackClock {
    anchor: tokio::time::Instant,
    /// Wall time at `anchor`, ns since the Unix epoch.
    anchor_unix_ns: i64,
    /// Wall time at which the world's time is `origin`, ns since the Unix epoch.
    wall_origin_unix_ns: i64,
    origin: CommonTime,
    /// Common-clock seconds per wall-clock second, > 0.
    speed: f64,
}

impl PlaybackClock {
    /// A clock that reads `origin` at wall-clock Unix time `wall_origin_unix_s` (s) and then runs
    /// at `speed`× (> 0).
    pub fn new(origin: CommonTime, wall_origin_unix_s: f64, speed: f64) -> PlaybackClock {
        PlaybackClock {
            anchor: tokio::time::Instant::now(),
            anchor_unix_ns: unix_now_ns(),
            wall_origin_unix_ns: (wall_origin_unix_s * 1e9).round() as i64,
            origin,
            speed,
        }
    }

    /// A clock that reads `origin` now and then runs at `speed`× (> 0).
    pub fn starting_now(origin: CommonTime, speed: f64) -> PlaybackClock {
        let clock = PlaybackClock::new(origin, 0.0, speed);
        PlaybackClock { wall_origin_unix_ns: clock.anchor_unix_ns, ..clock }
    }
}

impl Clock for PlaybackClock {
    fn now(&self) -> CommonTime {
        let elapsed_ns = i64::try_from(self.anchor.elapsed().as_nanos()).unwrap_or(i64::MAX);
        let wall_ns = self.anchor_unix_ns.saturating_add(elapsed_ns) - self.wall_origin_unix_ns;
        self.origin + (wall_ns as f64 * self.speed).round() as i64
    }

    fn uncertainty_ns(&self) -> i64 {
        0
    }

    fn rate(&self) -> f64 {
        self.speed
    }
}

fn unix_now_ns() -> i64 {
    let wall = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    i64::try_from(wall).unwrap_or(i64::MAX)
}

/// Waits until `clock` reads at least `due`. Sleeps host time (the span divided by the clock's
/// rate) and re-reads the clock on waking, so a late or early timer only costs another round.
async fn wait_until(clock: &dyn Clock, due: CommonTime) {
    loop {
        let Ok(host_ns @ 1..) = u64::try_from(clock.host_nanos_until(due)) else {
            return;
        };
        tokio::time::sleep(Duration::from_nanos(host_ns)).await;
    }
}

/// The configured source, as one type the runtime can hold.
pub enum AnySource {
    #[cfg(feature = "sim")]
    Sim(SimSource),
    Serial(SerialSource),
    /// Boxed: the log reader's buffer would make every variant as large.
    Replay(Box<ReplaySource>),
}

/// What a source counted, for the agent's exit report.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceCounters {
    /// Per port: lines by kind, reopenings, failed opens.
    Serial(Vec<PortCounters>),
    Replay(ReplayCounters),
}

impl AnySource {
    /// What the source counted so far; `None` for the simulator, which drops nothing.
    pub fn counters(&self) -> Option<SourceCounters> {
        match self {
            #[cfg(feature = "sim")]
            AnySource::Sim(_) => None,
            AnySource::Serial(s) => Some(SourceCounters::Serial(s.counters())),
            AnySource::Replay(r) => Some(SourceCounters::Replay(r.counters())),
        }
    }
}

impl Source for AnySource {
    async fn next(&mut self) -> Option<SourceEvent> {
        match self {
            #[cfg(feature = "sim")]
            AnySource::Sim(s) => s.next().await,
            AnySource::Serial(s) => s.next().await,
            AnySource::Replay(s) => s.next().await,
        }
    }
}

/// A started source and the common clock the agent runs on with it.
pub struct Opened {
    pub source: AnySource,
    /// The system clock shifted by `[clock] offset_ns` for serial sources; the source's
    /// [`PlaybackClock`] (or, for a replay at full speed, the time of the last event) otherwise.
    pub clock: Arc<dyn Clock>,
    /// The geodetic origin of the positions, when the source knows it (a scenario's).
    pub origin: Option<ultraspot_protocol::Geodetic>,
}

/// Starts the source of `config`. Sim and serial sources start their worker threads here, so
/// call it from within the tokio runtime.
pub fn open(config: &AgentConfig) -> Result<Opened, SourceError> {
    match &config.source {
        #[cfg(feature = "sim")]
        SourceConfig::Sim(sim) => {
            let source = SimSource::start(sim, &config.uav)?;
            Ok(Opened {
                clock: Arc::new(source.clock().clone()),
                origin: Some(source.origin()),
                source: AnySource::Sim(source),
            })
        }
        #[cfg(not(feature = "sim"))]
        SourceConfig::Sim(_) => Err(SourceError::NoSimulator),
        SourceConfig::Serial(serial) => {
            let ports = serial
                .ports
                .iter()
                .map(|port| {
                    let device = config.device(&port.device).ok_or_else(|| SourceError::UnknownDevice {
                        path: port.path.clone(),
                        device: port.device.to_string(),
                    })?;
                    Ok(PortSpec {
                        path: port.path.clone(),
                        device: device.id.clone(),
                        peer: device.peer.clone(),
                    })
                })
                .collect::<Result<Vec<_>, SourceError>>()?;
            let settings = SerialSettings { baud: serial.baud, ..SerialSettings::default() };
            let clock = SystemClock::new(config.clock.offset_ns, config.clock.uncertainty_ns);
            Ok(Opened {
                source: AnySource::Serial(SerialSource::open(config.uav.clone(), ports, settings)),
                clock: Arc::new(clock),
                origin: None,
            })
        }
        SourceConfig::Replay(replay) => {
            let source = ReplaySource::open(&replay.log, config.uav.clone(), replay.speed)?;
            Ok(Opened { clock: source.clock(), origin: None, source: AnySource::Replay(Box::new(source)) })
        }
    }
}
