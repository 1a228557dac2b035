//! A recording with the ultraspot blueprint and a [`SwarmView`] attached: what a simulator,
//! a replay tool or an agent needs to write a recording with one call per message.

use std::path::Path;

use rerun::sink::MemorySinkStorage;
use rerun::{RecordingStream, RecordingStreamBuilder};
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{CommonTime, UavId};

use crate::mapping::SwarmView;
use crate::wire::WireMessage;
use crate::{Result, blueprint};

/// Application id of every ultraspot recording; the viewer keeps one blueprint per id.
pub const APP_ID: &str = "ultraspot";

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// A `.rrd` file.
    Save(std::path::PathBuf),
    /// A running viewer, `rerun+http://HOST:PORT/proxy`.
    Connect(String),
    /// A new `rerun` viewer process started from `PATH`.
    Spawn,
}

/// A recording stream and the mapping that feeds it.
pub struct Recorder {
    stream: RecordingStream,
    view: SwarmView,
}

impl Recorder {
    /// Writes a `.rrd` file at `path`.
    pub fn save(path: impl AsRef<Path>) -> Result<Recorder> {
        Recorder::open(&Sink::Save(path.as_ref().to_owned()))
    }

    pub fn open(sink: &Sink) -> Result<Recorder> {
        let builder = builder();
        let stream = match sink {
            Sink::Save(path) => builder.save(path)?,
            Sink::Connect(url) => builder.connect_grpc_opts(url.as_str())?,
            Sink::Spawn => builder.spawn()?,
        };
        Recorder::new(stream)
    }

    /// Keeps the recording in memory (tests): the storage yields its messages.
    pub fn memory() -> Result<(Recorder, MemorySinkStorage)> {
        let (stream, storage) = builder().memory()?;
        Ok((Recorder::new(stream)?, storage))
    }

    fn new(stream: RecordingStream) -> Result<Recorder> {
        blueprint::send(&stream)?;
        Ok(Recorder { stream, view: SwarmView::new() })
    }

    pub fn log_record(&mut self, record: &LogRecord) -> Result<()> {
        Ok(self.view.log_record(&self.stream, record)?)
    }

    pub fn log_message(&mut self, message: &WireMessage) -> Result<()> {
        Ok(self.view.log_message(&self.stream, message)?)
    }

    /// See [`SwarmView::log_liveliness`]: without a `time`, at the swarm's latest instant.
    pub fn log_liveliness(&mut self, uav: &UavId, online: bool, time: Option<CommonTime>) -> Result<()> {
        Ok(self.view.log_liveliness(&self.stream, uav, online, time)?)
    }

    /// Blocks until everything logged so far reached the sink (the file is complete up to
    /// here, or the viewer has it).
    pub fn flush(&self) -> Result<()> {
        Ok(self.stream.flush_blocking()?)
    }

    pub fn stream(&self) -> &RecordingStream {
        &self.stream
    }
}

fn builder() -> RecordingStreamBuilder {
    RecordingStreamBuilder::new(APP_ID)
}
