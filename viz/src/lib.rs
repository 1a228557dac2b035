//! # ultraspot-viz
//!
//! The Rerun side of ultraspot: a pure mapping from protocol messages to Rerun entities on the
//! common-clock timeline, and the `ultraspot-viz` operator bridge that subscribes to
//! `swarm/**` and streams to a viewer or writes a `.rrd`. The crate pins the rerun SDK (0.36,
//! feature `sdk` only); the mapping itself lands with the viewer work.
