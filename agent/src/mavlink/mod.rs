//! The autopilot over MAVLink 2: poses in, guidance out.
//!
//! ```text
//!  PX4 / ArduPilot ──UDP or serial──► io::MavlinkLink ──bytes──► Autopilot (sans I/O) ──► Pose
//!                  ◄─────────────────                 ◄─frames──  heartbeat, TIMESYNC,
//!                                                                 setpoints from Guidance
//! ```
//!
//! - [`frame`]: MAVLink 2 framing and signing with every rejected frame counted.
//! - [`boot_clock`]: the autopilot's boot-time stamps on the common clock (TIMESYNC, or
//!   SYSTEM_TIME until the autopilot answers one).
//! - [`convert`]: NED/FRD to ENU/FLU, geodetic to the swarm's frame, guidance to a
//!   SET_POSITION_TARGET_LOCAL_NED.
//! - [`autopilot`]: the link's state machine, fed bytes and guidance, polled for poses and
//!   frames.
//! - [`io`]: the UDP socket or serial port around it, as a [`crate::source::Source`] of poses.
//!
//! Only the common message set is compiled in: the messages used here are common to PX4 and
//! ArduPilot, and autopilot-specific ones are skipped (and counted) unread.

pub mod autopilot;
pub mod boot_clock;
pub mod convert;
pub mod frame;
pub mod io;

pub use autopilot::{Autopilot, AutopilotConfig, AutopilotCounters, PositionSource};
pub use frame::{FrameCounters, Signing};
pub use io::{Endpoint, MavlinkLink};
