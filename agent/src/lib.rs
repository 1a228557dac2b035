//! # ultraspot-agent
//!
//! The agent every UAV of the swarm runs. This crate grows from its sans-I/O cores outwards:
//!
//! - [`estimation`]: when will the visitor enter and leave an owner's ultra-spot? The paper's
//!   Wi-Wi estimator, the project's multi-device fusion and the position-fix baselines, all
//!   behind one [`estimation::PassEstimator`] trait built from one [`estimation::PassSetup`].
//!
//! Cores never read a clock or touch a socket: time is an argument, inputs are protocol
//! messages, outputs are plain values. Units: m, m/s, rad, dBm, [`ultraspot_protocol::CommonTime`] ns.

pub mod estimation;
