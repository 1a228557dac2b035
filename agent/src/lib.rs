//! # ultraspot-agent
//!
//! What runs on every UAV: estimation, route ranking, schedule negotiation and triggers as
//! sans-I/O cores, the Zenoh runtime that drives them, and the `ultraspot` binary.
