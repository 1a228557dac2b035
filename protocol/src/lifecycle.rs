//! What an agent decided and did, as records of its own flight log (SPEC §6): the life of
//! each schedule, the requests it sent, the triggers it armed, and what it learnt of its peers.
//!
//! These are the agent's account of itself, typed, so that tests, benches and `score` read
//! what happened instead of matching log wording. Every record names the agent that wrote it
//! (`uav`) and the instant on its common clock at which it happened (`time`, ns).

use serde::{Deserialize, Serialize};

use crate::ids::{ScheduleId, UavId};
use crate::messages::{AbortReason, RejectReason, ReleaseCause, ScheduleStep, SpotRef, Window};
use crate::time::CommonTime;
use crate::validate::{self, Validation, nested};

/// Which side of a schedule the writing agent is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The UAV whose beam makes the spot.
    Owner,
    /// The UAV flying through it.
    Visitor,
}

/// One step in the life of a schedule, as one side saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleRecord {
    /// The agent that wrote the record.
    pub uav: UavId,
    pub time: CommonTime,
    pub role: Role,
    #[serde(flatten)]
    pub change: ScheduleChange,
}

/// What happened to the schedule. A schedule ends with `rejected`, `aborted` or `released`,
/// or with the switch-off of its last committed window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ScheduleChange {
    /// The visitor asked the owner for this window.
    Proposed { window: Window },
    /// The owner holds the proposal undecided until `decide_at`, when its allocation weighs it
    /// against the others it holds for the spot; the visitor asks again then.
    Pending { window: Window, decide_at: CommonTime },
    /// The owner holds the beam for this window until the commit deadline.
    Accepted { window: Window },
    /// The owner offered this window instead, and the visitor took it.
    Countered { window: Window },
    /// Both sides switch on and off at this window's edges.
    Committed { window: Window },
    /// A new epoch replaced `previous_epoch`.
    Revised { previous_epoch: u32, window: Window },
    /// The owner refused the request: the schedule is over.
    Rejected { step: ScheduleStep, reason: RejectReason },
    /// The visitor gave the schedule up: over.
    Aborted { step: ScheduleStep, reason: AbortReason },
    /// The owner no longer holds its beam for this epoch.
    Released { step: ScheduleStep, cause: ReleaseCause },
}

impl ScheduleChange {
    /// The schedule epoch the change is about.
    pub fn step(&self) -> ScheduleStep {
        match self {
            ScheduleChange::Proposed { window }
            | ScheduleChange::Pending { window, .. }
            | ScheduleChange::Accepted { window }
            | ScheduleChange::Countered { window }
            | ScheduleChange::Committed { window }
            | ScheduleChange::Revised { window, .. } => window.step(),
            ScheduleChange::Rejected { step, .. }
            | ScheduleChange::Aborted { step, .. }
            | ScheduleChange::Released { step, .. } => step.clone(),
        }
    }

    pub fn schedule(&self) -> &ScheduleId {
        match self {
            ScheduleChange::Proposed { window }
            | ScheduleChange::Pending { window, .. }
            | ScheduleChange::Accepted { window }
            | ScheduleChange::Countered { window }
            | ScheduleChange::Committed { window }
            | ScheduleChange::Revised { window, .. } => &window.schedule,
            ScheduleChange::Rejected { step, .. }
            | ScheduleChange::Aborted { step, .. }
            | ScheduleChange::Released { step, .. } => &step.schedule,
        }
    }

    /// The window the change is about; `None` for the changes that end an epoch.
    pub fn window(&self) -> Option<&Window> {
        match self {
            ScheduleChange::Proposed { window }
            | ScheduleChange::Pending { window, .. }
            | ScheduleChange::Accepted { window }
            | ScheduleChange::Countered { window }
            | ScheduleChange::Committed { window }
            | ScheduleChange::Revised { window, .. } => Some(window),
            ScheduleChange::Rejected { .. }
            | ScheduleChange::Aborted { .. }
            | ScheduleChange::Released { .. } => None,
        }
    }

    /// The `event` name the record carries in the log (`proposed`, `committed`, …).
    pub fn event(&self) -> &'static str {
        match self {
            ScheduleChange::Proposed { .. } => "proposed",
            ScheduleChange::Pending { .. } => "pending",
            ScheduleChange::Accepted { .. } => "accepted",
            ScheduleChange::Countered { .. } => "countered",
            ScheduleChange::Committed { .. } => "committed",
            ScheduleChange::Revised { .. } => "revised",
            ScheduleChange::Rejected { .. } => "rejected",
            ScheduleChange::Aborted { .. } => "aborted",
            ScheduleChange::Released { .. } => "released",
        }
    }

    /// Whether this change voids any trigger armed for its epoch: the schedule is over, or
    /// (a `released` by revision) a later epoch takes over.
    pub fn ends_epoch(&self) -> bool {
        matches!(
            self,
            ScheduleChange::Rejected { .. }
                | ScheduleChange::Aborted { .. }
                | ScheduleChange::Released { .. }
        )
    }

    /// Whether the whole schedule is over (not only one epoch replaced by a revision).
    pub fn ends_schedule(&self) -> bool {
        self.ends_epoch() && !matches!(self, ScheduleChange::Released { cause: ReleaseCause::Revised, .. })
    }

    fn validate(&self) -> Validation {
        if let ScheduleChange::Pending { decide_at, .. } = self {
            validate::time("decide_at", *decide_at)?;
        }
        self.window().map_or(Ok(()), |window| nested("window", window.validate()))
    }
}

/// What a schedule request asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RequestKind {
    Propose,
    Revise,
    Commit,
    Abort,
}

/// A schedule request the visitor sent (one record per copy sent, retries included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RequestRecord {
    pub uav: UavId,
    pub time: CommonTime,
    /// Whose schedule queryable it went to.
    pub owner: UavId,
    pub kind: RequestKind,
    pub step: ScheduleStep,
    /// Dropped on purpose by `[faults] drop_negotiation`: it never left the agent.
    pub dropped: bool,
}

/// A committed window handed to the trigger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmedRecord {
    pub uav: UavId,
    pub time: CommonTime,
    pub window: Window,
}

impl ArmedRecord {
    pub fn spot(&self) -> &SpotRef {
        &self.window.spot
    }
}

/// What the agent learnt about one peer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerRecord {
    pub uav: UavId,
    pub time: CommonTime,
    pub peer: UavId,
    #[serde(flatten)]
    pub change: PeerChange,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum PeerChange {
    /// Its liveliness token appeared.
    Alive,
    /// Its liveliness token went away: every schedule with it ends.
    Lost,
    /// Its clock is off this one's by more than the tolerance, ns: no schedules with it.
    ClocksDisagree { offset_ns: i64 },
    /// The clocks agree again, ns.
    ClocksAgree { offset_ns: i64 },
}

pub(crate) fn validate_schedule(record: &ScheduleRecord) -> Validation {
    validate::time("time", record.time)?;
    record.change.validate()
}

pub(crate) fn validate_request(record: &RequestRecord) -> Validation {
    validate::time("time", record.time)
}

pub(crate) fn validate_armed(record: &ArmedRecord) -> Validation {
    validate::time("time", record.time)?;
    nested("window", record.window.validate())
}

pub(crate) fn validate_peer(record: &PeerRecord) -> Validation {
    validate::time("time", record.time)
}
