//! # ultraspot-protocol
//!
//! The language every ultraspot agent, the viewer bridge and foreign tools share. No I/O: only
//! types, key expressions, codecs and parsers, so everything here is tested with plain values.
//!
//! - [`messages`]: the wire messages of SPEC §4 ([`Pose`], [`WiWiSample`],
//!   [`SpotAnnouncement`], [`Estimate`], [`Plan`], [`ScheduleRequest`], [`ScheduleReply`],
//!   [`TriggerEvent`], [`Guidance`], and [`Devices`], an addition: where each UAV's Wi-Wi
//!   antennas sit), each a versioned serde type with range checks.
//! - [`footprint`]: the region of a beam that is its spot, and where a line crosses it.
//! - [`keys`]: every Zenoh key expression (`swarm/<uav>/pose`, …) under a configurable prefix.
//! - [`area`]: the ground cells spot announcements are also keyed by.
//! - [`codec`]: postcard (default) and JSON, with the Zenoh encoding string of each.
//! - [`serial`]: the `$WIWI,…*HH` serial line format and a framer for raw port bytes.
//! - [`log`]: the JSON Lines flight log of SPEC §6.
//! - [`signed`]: ed25519-signed envelopes with replay protection, and their verifier.
//! - [`tls`]: the TLS files of a member and the Zenoh configuration keys they go to.
//! - [`ids`], [`time`], [`geo`]: identifiers, common-clock time, ENU positions and attitude.
//!
//! Units: metres, seconds as integer nanoseconds on the common clock, radians, dBm.

pub mod area;
pub mod codec;
pub mod footprint;
pub mod geo;
pub mod ids;
pub mod keys;
pub mod lifecycle;
pub mod log;
pub mod messages;
pub mod serial;
pub mod signed;
pub mod text;
pub mod time;
pub mod tls;
pub mod validate;

pub use codec::{DecodeError, EncodeError, WireFormat, decode, encode};
pub use footprint::Footprint;
pub use geo::{BodyVector, Enu, Geodetic, Quaternion};
pub use ids::{DeviceId, IdError, ScheduleId, SpotId, UavId};
pub use keys::{Keys, Topic};
pub use messages::{
    AbortReason, Devices, Estimate, EstimateMethod, FixKind, Guidance, MAX_PASS_BITS, Message, PassValue,
    Plan, PlanEntry, PlanStatus, Pose, RejectReason, ReleaseCause, ScheduleReply, ScheduleRequest,
    ScheduleStep, SlaveDevice, SpotAnnouncement, SpotRef, TriggerEdge, TriggerEvent, WiWiSample, Window,
};
pub use time::CommonTime;

/// Wi-Wi carrier wavelength at 920 MHz, m: c / 920 MHz = 299 792 458 / 920 000 000.
pub const WIWI_WAVELENGTH_M: f64 = 299_792_458.0 / 920.0e6;
