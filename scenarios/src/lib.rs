//! # ultraspot-scenarios
//!
//! Scenario runs of the simulator: per-UAV flight logs and run totals. The simulator core
//! itself (scenario files, world, channel, sensors, truth, simulation) lives in
//! `ultraspot-sim` and is re-exported here under its old paths, so
//! `ultraspot_scenarios::world::World` and `ultraspot_scenarios::Simulation` keep working.
//!
//! - [`scenario`], [`world`], [`channel`], [`sensors`], [`truth`], [`simulation`], [`noise`]:
//!   re-exported from `ultraspot-sim`.
//! - [`logs`], [`summary`]: per-UAV JSON Lines logs and run totals.
//! - [`contention`]: the data fired windows delivered under contention, and the offline
//!   optimum of the same passes.
//! - [`evaluation`]: every estimator on every pass of a record stream, set up as the agent
//!   sets up its own; [`live`]: the agents' own cores flown in process on the same records,
//!   and the windows their triggers fired; [`runner`] and [`report`] put both in one table.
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

pub mod contention;
pub mod evaluation;
pub mod live;
pub mod logs;
pub mod plots;
pub mod report;
pub mod runner;
pub mod score;
pub mod scored_logs;
pub mod summary;

pub use summary::Summary;
pub use ultraspot_sim::network::NetworkConfig;
pub use ultraspot_sim::{
    ChannelConfig, Records, Scenario, ScenarioError, SensorsConfig, Simulation, UavState, Variant,
    WindConfig, World, channel, measurements, multipath, network, noise, scenario, sensors, simulation,
    truth, world,
};
