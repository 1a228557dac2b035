//! # ultraspot-scenarios
//!
//! The simulator that estimators are scored on: a seeded world of UAVs, their Wi-Wi radios
//! and position sensors, and the exact ground truth of every ultra-spot pass.
//!
//! - [`scenario`]: the TOML scenario files (one per experiment of the paper) and sweeps.
//! - [`world`]: UAV kinematics along routes, wind gusts, attitude; a pure function of time.
//! - [`channel`]: the Wi-Wi link: phase, RSSI, body shadowing, bursty loss, timestamps.
//! - [`sensors`]: GNSS and RTK-GNSS fixes and the navigation pose.
//! - [`truth`]: spot footprints, ground-truth entry/exit, spot announcements.
//! - [`simulation`]: the time-ordered record stream of one (scenario, seed).
//! - [`logs`], [`summary`]: per-UAV JSON Lines logs and run totals.
//! - [`noise`]: keyed random streams (seed, UAV or device, purpose) and smooth processes.
//!
//! A runner iterates variants × seeds:
//!
//! ```no_run
//! # use ultraspot_scenarios::{Scenario, Simulation};
//! let file = Scenario::load("scenarios/files/hover-flyby.toml".as_ref())?;
//! for variant in file.variants() {
//!     for &seed in &variant.scenario.seeds {
//!         let sim = Simulation::new(&variant.scenario, seed);
//!         let truth = sim.truth().to_vec();
//!         for record in sim.records() {
//!             // feed the estimators, then score against `truth`
//!         }
//!     }
//! }
//! # Ok::<(), ultraspot_scenarios::ScenarioError>(())
//! ```
//!
//! Units: metres, seconds (f64 scenario time from [`scenario::Timebase`], integer ns on the
//! common clock in records), radians, dBm.

pub mod channel;
pub mod evaluation;
pub mod logs;
pub mod noise;
pub mod plots;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod score;
pub mod sensors;
pub mod simulation;
pub mod summary;
pub mod truth;
pub mod world;

pub use channel::ChannelConfig;
pub use scenario::{Scenario, ScenarioError, Variant};
pub use sensors::SensorsConfig;
pub use simulation::{Records, Simulation};
pub use summary::Summary;
pub use world::{UavState, WindConfig, World};
