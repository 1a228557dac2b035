//! # ultraspot-agent
//!
//! The agent every UAV of the swarm runs. Its cores are sans-I/O state machines in the style of
//! quinn-proto: they take inputs as `handle_*(.., now)`, hand out outputs from `poll_*()`, and name
//! their next deadline in `poll_timeout()`. Only the thin Zenoh driver reads clocks and sockets.
//!
//! - [`clock`]: the common clock as drivers read it ([`clock::SystemClock`], [`clock::ManualClock`]).
//! - [`negotiation`]: owner and visitor sides of the trigger-schedule negotiation (SPEC §5).
//! - [`trigger`]: the arming table that decides whether a trigger may fire, and the precise sleep.

pub mod clock;
pub mod negotiation;
pub mod trigger;
