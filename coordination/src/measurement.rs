//! What a UAV measures itself, as its node takes it.

use ultraspot_protocol::log::{GnssFix, LogRecord};
use ultraspot_protocol::{CommonTime, Pose, UavId, WiWiSample};

/// One measurement of this UAV, stamped on the common clock.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    Pose(Pose),
    WiWi(WiWiSample),
    Gnss(GnssFix),
}

impl SourceEvent {
    /// When the measurement was taken.
    pub fn time(&self) -> CommonTime {
        match self {
            SourceEvent::Pose(p) => p.time,
            SourceEvent::WiWi(w) => w.time,
            SourceEvent::Gnss(g) => g.time,
        }
    }

    /// The UAV that measured it.
    pub fn uav(&self) -> &UavId {
        match self {
            SourceEvent::Pose(p) => &p.uav,
            SourceEvent::WiWi(w) => &w.uav,
            SourceEvent::Gnss(g) => &g.uav,
        }
    }

    /// The event of a log record measured by `uav`; `None` for other UAVs' records and for
    /// every record that is not a measurement (`meta`, `spot`, `truth`, and what an agent
    /// decided).
    pub fn of_record(record: LogRecord, uav: &UavId) -> Option<SourceEvent> {
        let event = match record {
            LogRecord::Pose(p) => SourceEvent::Pose(p),
            LogRecord::Wiwi(w) => SourceEvent::WiWi(w),
            LogRecord::Gnss(g) => SourceEvent::Gnss(g),
            _ => return None,
        };
        (event.uav() == uav).then_some(event)
    }
}
