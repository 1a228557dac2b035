//! The agents of a simulated swarm, configured as a user configures one: the node settings of
//! each UAV of a scenario ([`node_settings`]), and the `agent.toml` that says the same
//! ([`agent_toml`]) for an `ultraspot agent` process playing the scenario.
//!
//! The runner's in-process swarm builds its nodes from [`node_settings`]; the multi-process
//! tests start agents from [`agent_toml`], which is those settings written out. A test reads
//! each written file back through the agent's own parser and compares, so the two cannot
//! drift apart.

use std::fmt::Write as _;
use std::path::Path;

use ultraspot_coordination::route::RouteSpec;
use ultraspot_coordination::settings::{DeviceConfig, NodeSettings};
use ultraspot_coordination::spot::SpotConfig;
use ultraspot_protocol::UavId;

use crate::scenario::Scenario;

/// The settings of `uav`'s agent in `scenario`: its route, its Wi-Wi master, receiver and
/// slaves, the spots it carries, the scenario's `[agent.estimation]`, and every other table at
/// the agent's default. `None` when the scenario has no such UAV.
pub fn node_settings(scenario: &Scenario, uav: &UavId) -> Option<NodeSettings> {
    let spec = scenario.uav(uav)?;
    let route = &spec.route;
    let route = match route.waypoints.as_slice() {
        [point] => RouteSpec { hover: Some(*point), ..RouteSpec::default() },
        waypoints => RouteSpec {
            waypoints: waypoints.to_vec(),
            speed_m_s: route.speed_m_s,
            accel_m_s2: Some(route.accel_m_s2),
            start_unix_s: Some(scenario.epoch_unix_s as f64 + route.start_s),
            hover: None,
        },
    };
    let mut settings = NodeSettings::new(uav.clone(), route);
    settings.master = spec.master;
    settings.receiver = spec.receiver;
    settings.devices = spec
        .devices
        .iter()
        .map(|d| DeviceConfig { id: d.id.clone(), peer: d.peer.clone(), offset: d.offset })
        .collect();
    settings.estimation = scenario.agent.estimation.clone();
    // The simulated beams ride on their owners, gimbal-stabilised.
    settings.spots = scenario
        .spots
        .iter()
        .filter(|s| &s.owner == uav)
        .map(|spot| SpotConfig {
            id: spot.id.clone(),
            transmitter: Some(spot.transmitter),
            beam_origin: None,
            centre: None,
            axis: Some(spot.centre),
            range_m: Some(spot.centre.norm()),
            half_width_m: spot.half_width_m,
            half_depth_m: spot.half_depth_m,
            valid_from_unix_s: None,
            valid_until_unix_s: None,
        })
        .collect();
    Some(settings)
}

/// The `agent.toml` of `uav` in `scenario` (loaded from `scenario_path`): its
/// [`node_settings`], and `[source.sim]` with `seed` at `speed`×. Append `[zenoh]` and anything
/// else a deployment needs.
pub fn agent_toml(
    scenario: &Scenario,
    scenario_path: &Path,
    uav: &UavId,
    seed: u64,
    speed: f64,
) -> Option<String> {
    settings_toml(&node_settings(scenario, uav)?, scenario_path, seed, speed)
}

/// `settings` as an `agent.toml` playing the scenario at `scenario_path` with `seed` at
/// `speed`×; `None` if a number in it cannot be written (not finite).
pub fn settings_toml(settings: &NodeSettings, scenario_path: &Path, seed: u64, speed: f64) -> Option<String> {
    let mut toml = toml::to_string(settings).ok()?;
    let _ =
        writeln!(toml, "\n[source.sim]\nscenario = {:?}\nseed = {seed}\nspeed = {speed:?}", scenario_path);
    Some(toml)
}
