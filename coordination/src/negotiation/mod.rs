//! Trigger-schedule negotiation (SPEC §5), sans I/O.
//!
//! A visitor proposes a [`Window`] to the owner of a spot; the owner accepts, rejects or
//! counter-proposes; the visitor commits before the window's deadline; both then arm a trigger
//! ([`crate::trigger::TriggerPlan`]). [`Owner`] is the schedule table of one UAV's beams;
//! [`Visitor`] is one schedule seen from the visitor. Neither reads a clock or a socket: a driver
//! feeds `handle_*(.., now)`, sends what `poll_transmit` yields, acts on `poll_event`, and calls
//! `handle_timeout(now)` once `poll_timeout()` has passed.
//!
//! Rules both sides build on:
//! - The owner's answer to an epoch is final: a retried request gets the same answer and changes
//!   nothing, which is what lets the visitor simply retransmit under loss.
//! - Only a higher epoch changes a window. A revision replaces the whole window, so a refused
//!   revision ends the schedule rather than silently keeping the old one.
//! - A window holds its beam over its [`Span`], [on − guard, off + guard]; the spans of two
//!   windows on one spot never overlap, and no trigger fires outside its span.

mod owner;
mod visitor;

#[cfg(test)]
pub(crate) mod harness;
#[cfg(test)]
mod tests;

pub use owner::{OverlapPolicy, Owner, OwnerConfig, OwnerEvent, ReleaseCause};
pub(crate) use visitor::WindowEdges;
pub use visitor::{Edges, Phase, Prediction, Transmit, Visitor, VisitorConfig, VisitorEvent};

use ultraspot_protocol::messages::MAX_GUARD_NS;
use ultraspot_protocol::{CommonTime, ScheduleRequest, Window};

/// Why a negotiation call was refused. Refusals by the peer are protocol replies, not errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NegotiationError {
    /// A request variant from a newer protocol version.
    #[error("unsupported schedule request: {0:?}")]
    UnsupportedRequest(Box<ScheduleRequest>),
    #[error("prediction is unusable: {0}")]
    InvalidPrediction(&'static str),
    #[error("guard of {guard_ns} ns exceeds the protocol limit of {MAX_GUARD_NS} ns")]
    GuardTooLarge { guard_ns: i64 },
    /// k·σ would widen the window by more than the protocol's longest guard: the prediction
    /// says too little to reserve a beam on.
    #[error("a σ of {sigma_ns} ns is too unsure to size a window on (k·σ beyond {MAX_GUARD_NS} ns)")]
    TooUnsure { sigma_ns: i64 },
    /// The commit deadline such a window would need has already passed.
    #[error("too late to propose: the commit deadline {deadline} is not in the future")]
    TooLate { deadline: CommonTime },
}

pub type Result<T, E = NegotiationError> = std::result::Result<T, E>;

/// The closed interval [on − guard, off + guard] a window holds its beam, and outside of which
/// none of its triggers may fire. Spans that only touch do not overlap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub start: CommonTime,
    pub end: CommonTime,
}

impl Span {
    pub fn of(window: &Window) -> Self {
        Self { start: window.on_time - window.guard_ns, end: window.off_time + window.guard_ns }
    }

    pub fn overlaps(&self, other: &Span) -> bool {
        self.start < other.end && other.start < self.end
    }

    pub fn contains(&self, t: CommonTime) -> bool {
        self.start <= t && t <= self.end
    }
}

/// What every side checks before trusting a window: not before the epoch, commit deadline no
/// later than switch-on, a non-empty window, and a guard within the protocol's bound.
pub(crate) fn is_well_formed(window: &Window) -> bool {
    CommonTime::EPOCH <= window.commit_deadline
        && window.commit_deadline <= window.on_time
        && window.on_time < window.off_time
        && (0..=MAX_GUARD_NS).contains(&window.guard_ns)
}
