//! # ultraspot-agent
//!
//! The agent every UAV of the swarm runs. Its cores are sans-I/O state machines in the style of
//! quinn-proto: they take inputs as `handle_*(.., now)`, hand out outputs from `poll_*()`, and name
//! their next deadline in `poll_timeout()`. Only the thin Zenoh driver reads clocks and sockets.
//!
//! - [`coordinator`]: the agent's brain: which passes to estimate, which windows to negotiate
//!   and arm, tying the cores below together.
//! - [`estimation`]: when will the visitor enter and leave an owner's ultra-spot? The paper's
//!   Wi-Wi estimator, the project's multi-device fusion and the position-fix baselines, all
//!   behind one [`estimation::PassEstimator`] trait built from one [`estimation::PassSetup`].
//! - [`config`]: `agent.toml` ([`config::AgentConfig`]), command-line overrides, the Zenoh config.
//! - [`clock`]: the common clock as drivers read it ([`clock::SystemClock`], [`clock::ManualClock`]).
//! - [`peer_clock`]: whether a peer's clock agrees with this one, from its pose stamps.
//! - [`faults`]: injected loss, delay and clock skew, for rehearsing a swarm (`[faults]`).
//! - [`negotiation`]: owner and visitor sides of the trigger-schedule negotiation (SPEC §5).
//! - [`link`]: the Zenoh edge: typed publications, schedule queries, one inbound stream.
//! - [`node`]: one agent minus its sockets: the coordinator, guidance and the agent's own
//!   announcements on one period. The runtime and the scenario runner's in-process swarm both
//!   drive it.
//! - [`runtime`]: the async driver: the agent loop and the trigger task.
//! - [`security`]: signed payloads and their verification, the swarm roster, the router's
//!   access control, and the key set of `ultraspot keys`.
//! - [`trigger`]: the arming table that decides whether a trigger may fire, and the precise sleep.
//! - [`source`]: the agent's inputs behind one [`source::Source`] trait: simulated world, serial
//!   Wi-Wi devices, flight-log replay; and the accelerated [`source::PlaybackClock`].
//! - [`route`]: the planned route on the common clock: position and velocity at any instant.
//! - [`mavlink`]: the autopilot over MAVLink 2: poses in (frame conversion, boot clock onto
//!   the common clock, signing), setpoints out.
//! - [`guidance`]: heading correction from the RSSI footprint and the approach speed that
//!   keeps the schedule and d_safe (the paper's J1 and J2), as [`ultraspot_protocol::Guidance`].
//! - [`ranking`]: the [`ranking::SpotBook`] of announced spots, pass prediction along the route,
//!   and the ranked [`ultraspot_protocol::Plan`].
//!
//! Units: m, m/s, rad, dBm, [`ultraspot_protocol::CommonTime`] ns.

pub mod clock;
pub mod config;
pub mod coordinator;
pub mod estimation;
pub mod faults;
pub mod guidance;
pub mod link;
pub mod mavlink;
pub mod negotiation;
pub mod node;
pub mod peer_clock;
pub mod ranking;
pub mod route;
pub mod runtime;
pub mod security;
pub mod source;
pub mod trigger;
