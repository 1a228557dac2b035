//! # ultraspot-viz
//!
//! The Rerun side of ultraspot (SPEC §8): a pure mapping from protocol messages to Rerun
//! entities on the common-clock timeline, and the `ultraspot-viz` operator bridge that
//! subscribes to `<prefix>/**` and streams to a viewer or writes a `.rrd`.
//!
//! - [`mapping`]: [`SwarmView`], the incremental mapping from messages and log records.
//! - [`paths`]: every entity path and the timeline; [`blueprint`]: the default layout.
//! - [`style`]: colours and sizes; [`state`]: the spot and schedule states shown;
//!   [`shapes`]: beam cone, spot orientation and inside test.
//! - [`wire`]: the wire messages and their decoding from a Zenoh sample.
//! - [`recorder`]: [`Recorder`], a recording with the blueprint and the mapping attached,
//!   for the simulator, replays and the agent's optional `--rrd`.
//! - `bridge` (feature `bridge`, on by default): the Zenoh → Rerun bridge behind the
//!   `ultraspot-viz` binary. Without it the crate links no Zenoh: the simulator's runner
//!   writes recordings with the mapping alone.
//!
//! Writing a recording of a simulated or replayed log:
//!
//! ```no_run
//! # fn records() -> Vec<ultraspot_protocol::log::LogRecord> { vec![] }
//! let mut recorder = ultraspot_viz::Recorder::save("flight.rrd")?;
//! for record in records() {
//!     recorder.log_record(&record)?;
//! }
//! recorder.flush()?;
//! # Ok::<(), ultraspot_viz::Error>(())
//! ```
//!
//! Units: metres in the ENU frame of the swarm (Z up), time as a timestamp timeline from
//! [`ultraspot_protocol::CommonTime`] nanoseconds, RSSI in dBm, phase in radians.

pub mod blueprint;
#[cfg(feature = "bridge")]
pub mod bridge;
pub mod mapping;
pub mod paths;
pub mod recorder;
pub mod shapes;
pub mod state;
pub mod style;
pub mod wire;

pub use mapping::SwarmView;
pub use recorder::{Recorder, Sink};
pub use wire::WireMessage;

/// Why a recording or the bridge failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    #[error("flushing the recording: {0}")]
    Flush(#[from] rerun::sink::SinkFlushError),
    #[cfg(feature = "bridge")]
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
    #[cfg(feature = "bridge")]
    #[error("bad zenoh configuration: {0}")]
    Config(String),
}

pub type Result<T> = std::result::Result<T, Error>;
