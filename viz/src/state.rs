//! The discrete states the viewer shows: of a spot, and of a trigger schedule.

use ultraspot_protocol::PlanStatus;

/// The life of a spot as the swarm sees it. Later variants take precedence when several
/// apply: a committed spot that a visitor is inside is shown active.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SpotState {
    /// Offered by its owner; no visitor plans it.
    Announced,
    /// In some visitor's plan, no schedule yet.
    Ranked,
    /// A schedule is being negotiated.
    Scheduled,
    /// Both sides committed a trigger schedule.
    Committed,
    /// A visitor is inside the spot now.
    Active,
    /// Past its validity.
    Expired,
    /// Taken back by its owner.
    Withdrawn,
}

impl SpotState {
    pub const ALL: [SpotState; 7] = [
        SpotState::Announced,
        SpotState::Ranked,
        SpotState::Scheduled,
        SpotState::Committed,
        SpotState::Active,
        SpotState::Expired,
        SpotState::Withdrawn,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SpotState::Announced => "announced",
            SpotState::Ranked => "ranked",
            SpotState::Scheduled => "scheduled",
            SpotState::Committed => "committed",
            SpotState::Active => "active",
            SpotState::Expired => "expired",
            SpotState::Withdrawn => "withdrawn",
        }
    }
}

impl From<PlanStatus> for SpotState {
    fn from(status: PlanStatus) -> SpotState {
        match status {
            PlanStatus::Ranked => SpotState::Ranked,
            PlanStatus::Negotiating => SpotState::Scheduled,
            PlanStatus::Committed => SpotState::Committed,
        }
    }
}

/// The life of one trigger schedule (SPEC §5), as seen from its requests, replies and
/// triggers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScheduleState {
    Proposed,
    Countered,
    Accepted,
    Committed,
    /// The trigger switched the transceivers on.
    On,
    /// The trigger switched them off again: the pass is over.
    Done,
    Rejected,
    Aborted,
}

impl ScheduleState {
    pub const ALL: [ScheduleState; 8] = [
        ScheduleState::Proposed,
        ScheduleState::Countered,
        ScheduleState::Accepted,
        ScheduleState::Committed,
        ScheduleState::On,
        ScheduleState::Done,
        ScheduleState::Rejected,
        ScheduleState::Aborted,
    ];

    /// Whether the schedule has fired or ended: nothing the negotiation says changes it.
    pub fn is_over_or_firing(self) -> bool {
        matches!(
            self,
            ScheduleState::On | ScheduleState::Done | ScheduleState::Rejected | ScheduleState::Aborted
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            ScheduleState::Proposed => "proposed",
            ScheduleState::Countered => "countered",
            ScheduleState::Accepted => "accepted",
            ScheduleState::Committed => "committed",
            ScheduleState::On => "on",
            ScheduleState::Done => "done",
            ScheduleState::Rejected => "rejected",
            ScheduleState::Aborted => "aborted",
        }
    }

    /// The spot state this schedule puts its spot in, or `None` once it no longer holds it.
    pub fn spot_state(self) -> Option<SpotState> {
        match self {
            ScheduleState::Committed | ScheduleState::On => Some(SpotState::Committed),
            ScheduleState::Done | ScheduleState::Rejected | ScheduleState::Aborted => None,
            _ => Some(SpotState::Scheduled),
        }
    }
}
