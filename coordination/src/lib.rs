//! # ultraspot-coordination
//!
//! What one agent decides, minus its sockets, clocks and threads: sans-I/O state machines in
//! the style of quinn-proto. They take inputs as `handle_*(.., now)`, hand out outputs from
//! `poll_*()`, and name their next deadline in `poll_timeout()`; the agent's Zenoh runtime and
//! the scenario runner's in-process swarm drive the same code.
//!
//! - [`node`]: one agent: the coordinator, guidance and the agent's own announcements on one
//!   period.
//! - [`coordinator`]: which passes to estimate, which windows to negotiate and arm.
//! - [`allocation`]: what a pass is worth, and which contending passes a beam or a radio
//!   serves.
//! - [`negotiation`]: owner and visitor sides of the trigger-schedule negotiation (SPEC §5).
//! - [`trigger`]: the arming table that decides whether a trigger may fire.
//! - [`ranking`]: the book of announced spots, pass prediction along the route, the plan.
//! - [`route`]: the planned route on the common clock.
//! - [`peer_clock`]: whether a peer's clock agrees with this one, from its pose stamps.
//! - [`guidance`]: heading correction and approach speed (the paper's J1 and J2).
//! - [`spot`]: the spots a UAV offers (`[[spot]]`) and their announcements.
//! - [`measurement`]: what a UAV measures itself, as its node takes it.
//! - [`settings`]: a node's settings as `agent.toml` gives them, and the node they make.
//!
//! Units: m, m/s, rad, dBm, [`ultraspot_protocol::CommonTime`] ns.

pub mod allocation;
pub mod coordinator;
pub mod guidance;
pub mod measurement;
pub mod negotiation;
pub mod node;
pub mod peer_clock;
pub mod ranking;
pub mod route;
pub mod settings;
pub mod spot;
pub mod trigger;
