//! Every message that crosses the wire (SPEC §4).
//!
//! Units are in the field names or their docs: positions in metres in the swarm's ENU frame,
//! times as [`CommonTime`] nanoseconds, spans as signed nanoseconds (`*_ns`), angles in
//! radians, RSSI in dBm. Each type implements [`Message`], which gives its wire version and
//! the range checks that every decoder applies.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::geo::{BodyVector, Enu, Quaternion};
use crate::ids::{DeviceId, ScheduleId, SpotId, UavId};
use crate::time::CommonTime;
use crate::validate::{self, Validation, nested};

/// A type that crosses the wire: serde shape, version and range checks.
pub trait Message: Serialize + DeserializeOwned {
    /// Short name used in errors and schemas, e.g. `"pose"`.
    const KIND: &'static str;
    /// Wire version of this type. Bump on any incompatible change; decoders refuse others.
    const VERSION: u16;
    /// Range checks beyond what serde enforces. Errors name the offending field.
    fn validate(&self) -> Validation;
}

/// How a position was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FixKind {
    /// No satellite fix (dead reckoning, or a simulated pose without sensor noise).
    None,
    /// Plain GNSS: metre-level.
    Gnss,
    /// RTK-GNSS: centimetre-level.
    Rtk,
}

/// Where a UAV is, `swarm/<uav>/pose`, 10–50 Hz.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub uav: UavId,
    /// When the pose was valid.
    pub time: CommonTime,
    /// Body centre, m, ENU.
    pub position: Enu,
    /// Body (Forward-Left-Up) to ENU.
    pub orientation: Quaternion,
    /// m/s, ENU.
    pub velocity: Enu,
    pub fix: FixKind,
}

impl Message for Pose {
    const KIND: &'static str = "pose";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        validate::enu("position", &self.position)?;
        validate::quaternion("orientation", &self.orientation)?;
        validate::enu("velocity", &self.velocity)
    }
}

/// One Wi-Wi report from a slave device, `swarm/<uav>/wiwi/<device>`, 20 Hz.
///
/// Dropped packets are simply missing sequence numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WiWiSample {
    /// The UAV that carries the device.
    pub uav: UavId,
    pub device: DeviceId,
    /// The UAV whose Wi-Wi master this device is locked to.
    pub peer: UavId,
    /// Report counter of the device; wraps at `u32::MAX`.
    pub seq: u32,
    pub time: CommonTime,
    /// Carrier phase φ in radians, (−π, π]. Range d = −(λ/2)(φ/π + K) (SPEC §3).
    pub phase_rad: f64,
    /// Received signal strength, dBm, −130…0.
    pub rssi_dbm: f64,
}

impl Message for WiWiSample {
    const KIND: &'static str = "wiwi";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        validate::phase("phase_rad", self.phase_rad)?;
        validate::rssi("rssi_dbm", self.rssi_dbm)
    }
}

/// A spot named across the swarm: spot ids are unique per owner.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SpotRef {
    pub owner: UavId,
    pub spot: SpotId,
}

/// Widest spot accepted, half-width in metres. A 60 GHz ultra-spot is about 1.6 m wide; 50 m
/// leaves room for test geometries while catching unit mistakes (mm for m).
pub const MAX_SPOT_HALF_SIZE_M: f64 = 50.0;

/// An ultra-spot offered by its owner, `swarm/<owner>/spot/<spot>`, on change and at 1 Hz.
///
/// The spot is the part of the owner's 60 GHz beam around `centre`: points within
/// `half_width_m` of the beam axis and within `half_depth_m` of `centre` along it. The beam
/// axis runs from `beam_origin` (the transmitter) through `centre`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotAnnouncement {
    pub owner: UavId,
    pub spot: SpotId,
    /// Raised by the owner on every change; receivers keep the highest.
    pub epoch: u32,
    /// Transmitter position, m, ENU.
    pub beam_origin: Enu,
    /// Centre of the spot, m, ENU.
    pub centre: Enu,
    /// Radius across the beam, m (the paper's w = 0.9 m).
    pub half_width_m: f64,
    /// Half extent along the beam, m.
    pub half_depth_m: f64,
    pub valid_from: CommonTime,
    pub valid_until: CommonTime,
    /// True when the owner takes the spot back before `valid_until`.
    pub withdrawn: bool,
    /// Where the transmitter sits relative to the owner's body centre, m, ENU, when the owner
    /// carries the beam: the spot then moves with the owner, and at the owner's pose `p` it is
    /// centred at `p + transmitter_offset + (centre − beam_origin)` (a gimbal keeps the beam's
    /// direction, so the offset is not rotated with the body). `None`, or absent from a JSON
    /// form: the spot is fixed in the swarm's frame (a ground station, or a beam steered to
    /// hold its footprint). Added in version 2.
    #[serde(default)]
    pub transmitter_offset: Option<Enu>,
}

impl SpotAnnouncement {
    pub fn spot_ref(&self) -> SpotRef {
        SpotRef { owner: self.owner.clone(), spot: self.spot.clone() }
    }

    /// Unit vector from the transmitter through the spot centre.
    pub fn beam_axis(&self) -> Enu {
        let d = self.centre.sub(&self.beam_origin);
        d.scale(1.0 / d.norm())
    }

    /// Distance from the transmitter to the spot centre, m.
    pub fn range_m(&self) -> f64 {
        self.centre.distance(&self.beam_origin)
    }

    /// The spot centre relative to the owner's body centre, m, ENU, when the owner carries the
    /// beam ([`SpotAnnouncement::transmitter_offset`]); `None` for a spot fixed in the frame.
    pub fn centre_from_owner(&self) -> Option<Enu> {
        self.transmitter_offset.map(|t| t.add(&self.centre.sub(&self.beam_origin)))
    }

    /// Where the spot is centred while its owner's body centre is at `owner_position`, m, ENU:
    /// the announced centre for a fixed spot, carried along with the owner otherwise.
    pub fn centre_with_owner_at(&self, owner_position: &Enu) -> Enu {
        self.centre_from_owner().map_or(self.centre, |offset| owner_position.add(&offset))
    }
}

/// Farthest a radio may be mounted from its UAV's body centre, m: a multirotor's arms are well
/// inside this, so a larger value is a unit mistake (mm or cm for m).
pub const MAX_MOUNT_OFFSET_M: f64 = 10.0;

/// Closest a spot centre may be to its transmitter, m; below this the beam axis is undefined.
pub const MIN_SPOT_RANGE_M: f64 = 0.1;

impl Message for SpotAnnouncement {
    const KIND: &'static str = "spot";
    /// 2: `transmitter_offset`, so that a moving owner's spot can be placed from its pose.
    const VERSION: u16 = 2;
    fn validate(&self) -> Validation {
        validate::enu("beam_origin", &self.beam_origin)?;
        validate::enu("centre", &self.centre)?;
        if let Some(offset) = &self.transmitter_offset {
            let components = [("east", offset.east), ("north", offset.north), ("up", offset.up)];
            validate::mount("transmitter_offset", components, MAX_MOUNT_OFFSET_M)?;
        }
        if self.range_m() < MIN_SPOT_RANGE_M {
            return Err(validate::InvalidField {
                field: "centre".into(),
                problem: format!("is within {MIN_SPOT_RANGE_M} m of `beam_origin`: no beam axis"),
            });
        }
        validate::in_range("half_width_m", self.half_width_m, 0.0, MAX_SPOT_HALF_SIZE_M, "m")?;
        validate::positive("half_width_m", self.half_width_m, "m")?;
        validate::in_range("half_depth_m", self.half_depth_m, 0.0, MAX_SPOT_HALF_SIZE_M, "m")?;
        validate::positive("half_depth_m", self.half_depth_m, "m")?;
        validate::ordered("valid_from", self.valid_from, "valid_until", self.valid_until)
    }
}

/// Which estimator produced an [`Estimate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum EstimateMethod {
    /// The paper's scenario 1: the owner hovers, the visitor flies by.
    PaperHovering,
    /// The paper's scenario 2: both fly, in opposite directions.
    PaperCounterDirectional,
    /// The project's own multi-device fusion of Wi-Wi (and pose when available).
    Fusion,
    /// Position and velocity extrapolation from RTK-GNSS fixes.
    Rtk,
    /// Position and velocity extrapolation from plain GNSS fixes.
    Gnss,
    /// The planned route alone, before any Wi-Wi lock.
    Route,
}

/// A prediction of when the visitor enters and leaves a spot, `swarm/<uav>/estimate/<spot>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The visitor making the prediction.
    pub uav: UavId,
    pub spot: SpotRef,
    pub method: EstimateMethod,
    /// When the estimate was made.
    pub time: CommonTime,
    pub entry_time: CommonTime,
    pub exit_time: CommonTime,
    /// One standard deviation of `entry_time`, ns.
    pub entry_sigma_ns: i64,
    /// One standard deviation of `exit_time`, ns.
    pub exit_sigma_ns: i64,
    /// Estimated distance from the visitor to the owner's Wi-Wi master at `time`, m.
    pub distance_m: f64,
}

impl Message for Estimate {
    const KIND: &'static str = "estimate";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        validate::ordered("entry_time", self.entry_time, "exit_time", self.exit_time)?;
        validate::non_negative_nanos("entry_sigma_ns", self.entry_sigma_ns)?;
        validate::non_negative_nanos("exit_sigma_ns", self.exit_sigma_ns)?;
        validate::finite("distance_m", self.distance_m)?;
        validate::in_range("distance_m", self.distance_m, 0.0, f64::MAX, "m")
    }
}

/// Where an upcoming spot stands for the visitor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    /// Feasible and ranked, no schedule yet.
    Ranked,
    /// A schedule is proposed or accepted, not yet committed.
    Negotiating,
    /// Both sides committed a trigger schedule.
    Committed,
}

/// One upcoming spot in a [`Plan`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanEntry {
    pub spot: SpotRef,
    /// Predicted entry and exit along the remaining route.
    pub entry_time: CommonTime,
    pub exit_time: CommonTime,
    pub status: PlanStatus,
    /// The window of the visitor's schedule for this pass: the one it proposed or the owner
    /// accepted while `negotiating`, the committed one (reshapes included) once `committed`;
    /// none while `ranked`. An addition to SPEC §4 (version 2): the schedule queryable's
    /// requests and replies reach no one else, so this is how observers see the windows.
    #[serde(default)]
    pub window: Option<Window>,
}

impl PlanEntry {
    fn validate(&self) -> Validation {
        validate::ordered("entry_time", self.entry_time, "exit_time", self.exit_time)?;
        match &self.window {
            Some(w) if w.spot != self.spot => Err(validate::InvalidField {
                field: "window.spot".into(),
                problem: format!(
                    "is {}/{}, the entry is for {}/{}",
                    w.spot.owner, w.spot.spot, self.spot.owner, self.spot.spot
                ),
            }),
            Some(w) => nested("window", w.validate()),
            None => Ok(()),
        }
    }
}

/// Most entries a plan may hold.
pub const MAX_PLAN_ENTRIES: usize = 64;

/// The visitor's ranked list of upcoming spots, `swarm/<uav>/plan`, 1 Hz. Ranked by entry
/// time, ties broken by the longer dwell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub uav: UavId,
    pub time: CommonTime,
    pub entries: Vec<PlanEntry>,
}

impl Message for Plan {
    const KIND: &'static str = "plan";
    const VERSION: u16 = 2;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        validate::max_len("entries", self.entries.len(), MAX_PLAN_ENTRIES)?;
        for (i, e) in self.entries.iter().enumerate() {
            nested(&format!("entries[{i}]"), e.validate())?;
        }
        Ok(())
    }
}

/// A proposed trigger window: both transceivers switch on at `on_time` and off at `off_time`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    pub schedule: ScheduleId,
    pub visitor: UavId,
    pub spot: SpotRef,
    /// Raised on every revision; the owner ignores epochs lower than the one it holds.
    pub epoch: u32,
    pub on_time: CommonTime,
    pub off_time: CommonTime,
    /// Margin around the window that no other visitor's window may enter, and outside of
    /// which no trigger may fire, ns.
    pub guard_ns: i64,
    /// The visitor must commit before this instant or the window lapses.
    pub commit_deadline: CommonTime,
}

/// Names one epoch of one schedule.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ScheduleStep {
    pub schedule: ScheduleId,
    pub visitor: UavId,
    pub epoch: u32,
}

/// Why a schedule is abandoned.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum AbortReason {
    /// The visitor's route or estimate no longer reaches the spot.
    SpotMissed,
    /// The agent is shutting down.
    Shutdown,
    /// The other side's liveliness token went away.
    PeerLost,
    /// The clocks disagree by more than the guard allows.
    ClockUncertain,
    /// Anything else, in words.
    Other(String),
    /// The visitor got no answer to its commit before the commit deadline, so it cannot know
    /// whether the owner armed its trigger; aborting makes both sides agree on "not armed".
    CommitUnconfirmed,
}

/// Why an owner stopped holding its beam for a window.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ReleaseCause {
    /// Accepted but not committed before its deadline.
    Lapsed,
    Aborted(AbortReason),
    /// Replaced by a higher epoch of the same schedule.
    Revised,
    /// The spot was withdrawn, or its validity no longer covers the window.
    SpotUnavailable,
    /// The owner's clock uncertainty grew beyond the guard before the commit.
    ClockUncertain,
}

/// A visitor's request to an owner's `swarm/<owner>/schedule` queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ScheduleRequest {
    Propose(Window),
    /// Same schedule, higher epoch, tighter window.
    Revise(Window),
    Commit(ScheduleStep),
    Abort {
        step: ScheduleStep,
        reason: AbortReason,
    },
    /// A first proposal with what the pass is worth to the visitor, so that an owner can
    /// allocate its beam among contending visitors by the data they would get, not by who
    /// asked first. Otherwise a [`ScheduleRequest::Propose`]. Appended after the variants
    /// above, whose postcard indices (0…3) stay as they were; an owner built before it cannot
    /// decode this request and never answers it.
    Bid {
        window: Window,
        value: PassValue,
    },
}

/// What a pass is worth to the visitor that bids for it ([`ScheduleRequest::Bid`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PassValue {
    /// The data the pass is expected to deliver, bits: the link rate integrated over the
    /// predicted stay inside the spot, times the probability that the window covers the stay.
    pub expected_bits: f64,
}

/// Most data a [`PassValue`] may claim, bits: 10 Gbit/s for a minute, above what a 60 GHz link
/// carries over the longest window; a larger figure is a unit mistake or a lie.
pub const MAX_PASS_BITS: f64 = 6.0e11;

impl PassValue {
    fn validate(&self) -> Validation {
        validate::finite("expected_bits", self.expected_bits)?;
        validate::in_range("expected_bits", self.expected_bits, 0.0, MAX_PASS_BITS, "bit")
    }
}

/// Why an owner refuses a request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RejectReason {
    /// The window with its guard overlaps another visitor's window on the same beam.
    Overlap { other: ScheduleId },
    /// The owner announces no such spot.
    UnknownSpot,
    /// The window falls outside the spot's validity, or the spot was withdrawn.
    SpotUnavailable,
    /// The request's epoch is lower than the one the owner holds.
    StaleEpoch { current: u32 },
    /// The commit arrived after the window's commit deadline.
    DeadlinePassed,
    /// Commit or abort for a schedule the owner does not hold.
    UnknownSchedule,
    /// The owner's clock is not trusted to the guard.
    ClockUncertain,
    /// The window is malformed (off before on, negative guard, deadline after on).
    InvalidWindow,
    /// A new schedule would exceed what the owner holds, from this visitor or from all of them:
    /// `limit` schedules. The proposal was not kept; the visitor may propose again once one of
    /// its schedules there has ended. Appended after the variants above, whose postcard indices
    /// (0…7) stay as they were; an agent built before it cannot decode this reply.
    TooManySchedules { limit: u32 },
}

/// The owner's answer to a [`ScheduleRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ScheduleReply {
    Accepted(ScheduleStep),
    Rejected {
        step: ScheduleStep,
        reason: RejectReason,
    },
    /// The owner offers this window instead.
    Counter(Window),
    /// The owner holds the proposal undecided until `decide_at`, when it allocates its beam
    /// among the proposals it holds by their value; ask again then. The answer to the epoch is
    /// final once given, as any other. Appended after the variants above (indices 0…2 kept);
    /// a visitor built before it cannot decode this reply.
    Pending {
        step: ScheduleStep,
        decide_at: CommonTime,
    },
}

/// Longest guard accepted, ns: one minute. Larger guards would block a beam for no reason.
pub const MAX_GUARD_NS: i64 = 60 * crate::time::NANOS_PER_SEC;

impl Window {
    pub fn step(&self) -> ScheduleStep {
        ScheduleStep { schedule: self.schedule.clone(), visitor: self.visitor.clone(), epoch: self.epoch }
    }

    pub(crate) fn validate(&self) -> Validation {
        validate::ordered("on_time", self.on_time, "off_time", self.off_time)?;
        validate::time("commit_deadline", self.commit_deadline)?;
        validate::non_negative_nanos("guard_ns", self.guard_ns)?;
        if self.guard_ns > MAX_GUARD_NS {
            return Err(validate::InvalidField {
                field: "guard_ns".into(),
                problem: format!("is {} ns, the limit is {MAX_GUARD_NS} ns", self.guard_ns),
            });
        }
        Ok(())
    }
}

impl ScheduleRequest {
    /// The schedule epoch the request is about.
    pub fn step(&self) -> ScheduleStep {
        match self {
            ScheduleRequest::Propose(w)
            | ScheduleRequest::Revise(w)
            | ScheduleRequest::Bid { window: w, .. } => w.step(),
            ScheduleRequest::Commit(step) | ScheduleRequest::Abort { step, .. } => step.clone(),
        }
    }

    /// The visitor the request speaks for.
    pub fn visitor(&self) -> &UavId {
        match self {
            ScheduleRequest::Propose(w) | ScheduleRequest::Revise(w) => &w.visitor,
            ScheduleRequest::Commit(step) | ScheduleRequest::Abort { step, .. } => &step.visitor,
            ScheduleRequest::Bid { window, .. } => &window.visitor,
        }
    }
}

impl Message for ScheduleRequest {
    const KIND: &'static str = "schedule-request";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        match self {
            ScheduleRequest::Propose(w) => nested("propose", w.validate()),
            ScheduleRequest::Revise(w) => nested("revise", w.validate()),
            ScheduleRequest::Commit(_) | ScheduleRequest::Abort { .. } => Ok(()),
            ScheduleRequest::Bid { window, value } => {
                nested("bid.window", window.validate())?;
                nested("bid.value", value.validate())
            }
        }
    }
}

impl Message for ScheduleReply {
    const KIND: &'static str = "schedule-reply";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        match self {
            ScheduleReply::Counter(w) => nested("counter", w.validate()),
            ScheduleReply::Accepted(_) | ScheduleReply::Rejected { .. } => Ok(()),
            ScheduleReply::Pending { decide_at, .. } => validate::time("decide_at", *decide_at),
        }
    }
}

/// Which edge of the window a trigger is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerEdge {
    On,
    Off,
}

/// A trigger that fired, `swarm/<uav>/trigger`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TriggerEvent {
    /// The UAV whose transceiver switched.
    pub uav: UavId,
    pub schedule: ScheduleId,
    pub visitor: UavId,
    pub spot: SpotRef,
    pub epoch: u32,
    pub edge: TriggerEdge,
    /// The instant the schedule asked for.
    pub planned_time: CommonTime,
    /// The instant the trigger was measured to fire.
    pub actual_time: CommonTime,
}

impl TriggerEvent {
    /// How late the trigger fired, ns (negative if early).
    pub fn lateness_ns(&self) -> i64 {
        self.actual_time.nanos_since(self.planned_time)
    }
}

impl Message for TriggerEvent {
    const KIND: &'static str = "trigger";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        validate::time("planned_time", self.planned_time)?;
        validate::time("actual_time", self.actual_time)
    }
}

/// Largest heading correction a [`Guidance`] may carry, rad: half a turn. Anything beyond is
/// not a correction but a unit mistake (degrees for radians).
pub const MAX_HEADING_CORRECTION_RAD: f64 = std::f64::consts::PI;

/// Fastest approach speed a [`Guidance`] may carry, m/s; multirotors of this class fly far
/// slower, so a larger value is a unit mistake (km/h for m/s).
pub const MAX_APPROACH_SPEED_M_S: f64 = 50.0;

/// What the visitor's autopilot should do to pass through a spot, `swarm/<uav>/guidance`, at
/// the guidance rate while a fresh estimate of the pass exists (paper §II: the pose cost J1
/// and the safe-approach cost J2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Guidance {
    /// The UAV being guided.
    pub uav: UavId,
    /// The spot it is approaching.
    pub spot: SpotRef,
    /// When the guidance was computed.
    pub time: CommonTime,
    /// Turn to apply to the current heading, rad, counter-clockwise seen from above (ENU):
    /// from the RSSI footprint's deviation from its calibrated reference; 0 when it matches.
    pub heading_correction_rad: f64,
    /// Ground speed to fly, m/s, ≥ 0: reaches the spot at the committed switch-on time where
    /// one exists, and never closes on the owner faster than it could stop at `d_safe`.
    pub approach_speed_m_s: f64,
    /// Distance to the owner the guidance was computed from, m.
    pub distance_m: f64,
    /// Stop the approach and hold: the separation is below the safe distance.
    pub abort: bool,
}

impl Message for Guidance {
    const KIND: &'static str = "guidance";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        validate::in_range(
            "heading_correction_rad",
            self.heading_correction_rad,
            -MAX_HEADING_CORRECTION_RAD,
            MAX_HEADING_CORRECTION_RAD,
            "rad",
        )?;
        validate::in_range(
            "approach_speed_m_s",
            self.approach_speed_m_s,
            0.0,
            MAX_APPROACH_SPEED_M_S,
            "m/s",
        )?;
        validate::in_range("distance_m", self.distance_m, 0.0, f64::MAX, "m")
    }
}

/// One Wi-Wi slave of a [`Devices`] message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlaveDevice {
    pub device: DeviceId,
    /// The UAV whose Wi-Wi master this slave is locked to.
    pub peer: UavId,
    /// Antenna offset from the body centre, m, body frame (forward, left, up).
    pub offset: BodyVector,
}

/// Most slaves a [`Devices`] message may list.
pub const MAX_SLAVE_DEVICES: usize = 32;

/// A UAV's Wi-Wi devices and where their antennas sit on its body, `swarm/<uav>/devices`, on
/// start and at 1 Hz.
///
/// A Wi-Wi range ends at two antennas, not at two body centres: a visitor ranging against this
/// UAV's master needs the master's mount to turn ranges into positions (0.1 m of it is 0.12 s
/// of entry time three seconds before a spot). Nothing about a peer's radios is assumed: an
/// estimator that needs a master waits for its UAV's message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Devices {
    pub uav: UavId,
    /// The Wi-Wi master's antenna, m, body frame; `None` when this UAV carries no master.
    pub master: Option<BodyVector>,
    pub slaves: Vec<SlaveDevice>,
}

fn body_mount(field: &str, v: &BodyVector) -> Validation {
    validate::mount(field, [("forward", v.forward), ("left", v.left), ("up", v.up)], MAX_MOUNT_OFFSET_M)
}

impl Message for Devices {
    const KIND: &'static str = "devices";
    const VERSION: u16 = 1;
    fn validate(&self) -> Validation {
        if let Some(master) = &self.master {
            body_mount("master", master)?;
        }
        validate::max_len("slaves", self.slaves.len(), MAX_SLAVE_DEVICES)?;
        for (i, slave) in self.slaves.iter().enumerate() {
            body_mount(&format!("slaves[{i}].offset"), &slave.offset)?;
        }
        Ok(())
    }
}
