//! # ultraspot-agent
//!
//! The agent every UAV of the swarm runs: the I/O edges around the sans-I/O cores of
//! [`ultraspot_coordination`] and [`ultraspot_estimation`] (re-exported below under the paths
//! the agent has always used). Only the thin Zenoh driver reads clocks and sockets.
//!
//! - [`config`]: `agent.toml` ([`config::AgentConfig`]), command-line overrides, the Zenoh config.
//! - [`clock`]: the common clock as drivers read it ([`clock::SystemClock`], [`clock::ManualClock`]).
//! - [`faults`]: injected loss, delay and clock skew, for rehearsing a swarm (`[faults]`).
//! - [`link`]: the Zenoh edge: typed publications, schedule queries, one inbound stream.
//! - [`runtime`]: the async driver: the agent loop around a [`node::Node`] and the trigger task.
//! - [`security`]: signed payloads and their verification, the swarm roster, the router's
//!   access control, and the key set of `ultraspot keys`.
//! - [`trigger`]: the precise sleep the trigger task fires [`trigger::TriggerPlan`]'s edges with.
//! - [`source`]: the agent's inputs behind one [`source::Source`] trait: simulated world, serial
//!   Wi-Wi devices, flight-log replay; and the accelerated [`source::PlaybackClock`].
//! - [`mavlink`]: the autopilot over MAVLink 2: poses in (frame conversion, boot clock onto
//!   the common clock, signing), setpoints out.
//!
//! Units: m, m/s, rad, dBm, [`ultraspot_protocol::CommonTime`] ns.

pub mod clock;
pub mod config;
pub mod faults;
pub mod flight_log;
pub mod link;
pub mod mavlink;
pub mod runtime;
pub mod security;
pub mod source;
pub mod trigger;

// The sans-I/O cores live in their own crates, so that nothing there can grow I/O; they are
// re-exported here under the paths the agent has always used.
pub use ultraspot_coordination::{
    coordinator, guidance, negotiation, node, peer_clock, ranking, route, settings, spot,
};
pub use ultraspot_estimation as estimation;
