//! Replay of a recorded JSON Lines flight log (SPEC §6) at real or accelerated speed.
//!
//! The log is read line by line as playback goes (a long flight is never held in memory); a
//! local file is read in buffered chunks, quick enough to do on the async task. Bad lines are
//! counted, logged with their line number, and skipped. Playback starts with this UAV's first
//! measurement in the log, at the moment the source is opened: the replay's [`PlaybackClock`]
//! reads that measurement's time then and runs at `speed`×. At speed 0 there is no waiting and
//! the clock is the time of the last event played.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::sync::Arc;

use ultraspot_protocol::UavId;
use ultraspot_protocol::log::{LogErrorKind, LogReader};

use super::{PlaybackClock, Source, SourceError, SourceEvent, wait_until};
use crate::clock::{Clock, ManualClock};

/// What the replay has read so far.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ReplayCounters {
    /// Events handed out.
    pub events: u64,
    /// Good records that are not this UAV's measurements (other UAVs, `meta`, `spot`, `truth`).
    pub skipped: u64,
    /// Lines that did not parse or failed their range checks.
    pub bad_lines: u64,
    /// 1-based number of the last bad line.
    pub last_bad_line: Option<u64>,
}

enum Pacing {
    /// Each event waits for its time on the clock.
    Timed(PlaybackClock),
    /// No waiting; the clock is moved to each event as it is played.
    AsFastAsPossible(ManualClock),
}

/// This UAV's measurements from a flight log.
pub struct ReplaySource {
    records: LogReader<BufReader<File>>,
    uav: UavId,
    /// The first event, read at open to set the clock.
    pending: Option<SourceEvent>,
    pacing: Pacing,
    counters: ReplayCounters,
}

impl ReplaySource {
    /// Opens `log` for `uav` at `speed` common-clock seconds per wall second (0: as fast as
    /// possible).
    pub fn open(log: &Path, uav: UavId, speed: f64) -> Result<ReplaySource, SourceError> {
        let file = File::open(log).map_err(|source| SourceError::Log { path: log.to_owned(), source })?;
        let mut replay = ReplaySource {
            records: LogReader::new(BufReader::new(file)),
            uav,
            pending: None,
            pacing: Pacing::AsFastAsPossible(ManualClock::default()),
            counters: ReplayCounters::default(),
        };
        replay.pending = replay.read_event();
        let first = replay.pending.as_ref().map_or_else(Default::default, SourceEvent::time);
        replay.pacing = if speed > 0.0 {
            Pacing::Timed(PlaybackClock::starting_now(first, speed))
        } else {
            Pacing::AsFastAsPossible(ManualClock::new(first))
        };
        Ok(replay)
    }

    /// The common clock of the replayed flight.
    pub fn clock(&self) -> Arc<dyn Clock> {
        match &self.pacing {
            Pacing::Timed(clock) => Arc::new(clock.clone()),
            Pacing::AsFastAsPossible(clock) => Arc::new(clock.clone()),
        }
    }

    pub fn counters(&self) -> ReplayCounters {
        self.counters.clone()
    }

    /// The next event of this UAV in the log, skipping everything else.
    fn read_event(&mut self) -> Option<SourceEvent> {
        loop {
            match self.records.next()? {
                Ok(record) => match SourceEvent::of_record(record, &self.uav) {
                    Some(event) => return Some(event),
                    None => self.counters.skipped += 1,
                },
                Err(e) if matches!(e.kind, LogErrorKind::Io(_)) => {
                    tracing::error!("replay: {e}; stopping");
                    return None;
                }
                Err(e) => {
                    tracing::warn!("replay: skipping {e}");
                    self.counters.bad_lines += 1;
                    self.counters.last_bad_line = Some(e.line);
                }
            }
        }
    }
}

impl Source for ReplaySource {
    async fn next(&mut self) -> Option<SourceEvent> {
        if self.pending.is_none() {
            self.pending = self.read_event();
        }
        // Left in `pending` until due, so that a `next` cancelled while it waits loses nothing.
        let due = self.pending.as_ref()?.time();
        match &self.pacing {
            Pacing::Timed(clock) => wait_until(clock, due).await,
            Pacing::AsFastAsPossible(clock) => clock.set(clock.now().max(due)),
        }
        self.counters.events += 1;
        self.pending.take()
    }
}
