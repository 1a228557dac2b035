//! # ultraspot-sim
//!
//! The simulator core that estimators are scored on and that simulated agents play: a seeded
//! world of UAVs, their Wi-Wi radios and position sensors, and the exact ground truth of every
//! ultra-spot pass. No estimators live here, so both `ultraspot-agent` (its simulated input
//! source) and `ultraspot-scenarios` (runner and reports) can depend on it.
//!
//! - [`scenario`]: the TOML scenario files (one per experiment of the paper) and sweeps.
//! - [`config`]: the model tables of a scenario file: `[wind]`, `[channel]`, `[sensors]`.
//! - [`world`]: UAV kinematics along routes, wind gusts, attitude; a pure function of time.
//! - [`source`]: the [`Source`](source::Source) trait of everything that emits records.
//! - [`channel`]: the Wi-Wi link: phase, RSSI, body shadowing, bursty loss, timestamps.
//! - [`multipath`]: the ground's reflection on a link (two-ray), a ripple on phase and RSSI.
//! - [`sensors`]: GNSS and RTK-GNSS fixes and the navigation pose.
//! - [`network`]: the radio links between agents: delay, jitter, lost poses.
//! - [`truth`]: spot footprints, ground-truth entry/exit, spot announcements.
//! - [`simulation`]: the time-ordered record stream of one (scenario, seed), or of one UAV's
//!   own measurements in it.
//! - [`agents`]: each UAV's agent settings (and its `agent.toml`), as a user would configure
//!   the agent that plays it.
//! - [`noise`]: keyed random streams (seed, UAV or device, purpose) and smooth processes.
//!
//! The modules form layers without cycles; each imports only from the ones before it here:
//! `noise` and `config` (plain data); `scenario` (the file schema); `world`; `source`; the
//! models `multipath`, `channel`, `sensors` and `truth`; and on top `simulation`, the driver. Each model is
//! built from its own part of a scenario (UAV specs, its config table, the timebase, the
//! seed); [`World::new`] and [`WiWiDevice::all`](channel::WiWiDevice::all) pick those parts.
//!
//! A run is a pure function of (scenario, seed): two processes that load the same file with
//! the same seed see the same world, record for record.
//!
//! ```no_run
//! # use ultraspot_sim::{Scenario, Simulation};
//! let file = Scenario::load("scenarios/files/hover-flyby.toml".as_ref())?;
//! for variant in file.variants() {
//!     let sim = Simulation::new(&variant.scenario, 1);
//!     for record in sim.records() {
//!         // feed the estimators, then score against `sim.truth()`
//!     }
//! }
//! # Ok::<(), ultraspot_sim::ScenarioError>(())
//! ```
//!
//! Units: metres, seconds (f64 scenario time from [`scenario::Timebase`], integer ns on the
//! common clock in records), radians, dBm.

pub mod agents;
pub mod channel;
pub mod config;
pub mod multipath;
pub mod network;
pub mod noise;
pub mod scenario;
pub mod sensors;
pub mod simulation;
pub mod source;
pub mod truth;
pub mod world;

pub use config::{ChannelConfig, SensorsConfig, WindConfig};
pub use scenario::{Scenario, ScenarioError, Variant};
pub use simulation::{Records, Simulation, measurements};
pub use world::{UavState, World};
