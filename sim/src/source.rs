//! The record source: what every model that emits log records implements, and what the
//! driver (`simulation`) merges into one time-ordered stream.

use ultraspot_protocol::CommonTime;
use ultraspot_protocol::log::LogRecord;

use crate::world::World;

/// Something that yields log records in non-decreasing time order.
pub trait Source {
    /// The next record and the instant it is emitted (a `spot` record's own times are its
    /// validity, not when it was sent), or `None` when the source is exhausted.
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)>;
}
