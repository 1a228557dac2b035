//! Scenario files: the TOML schema, loading with precise errors, and sweep expansion.
//!
//! A scenario describes one experiment: the UAVs with their routes and Wi-Wi devices, the
//! ultra-spots, the models of wind, channel and sensors, and the seeds that make it
//! reproducible. Every table is optional except `origin` and at least one `[[uav]]`; omitted
//! fields take the documented defaults of the config structs.
//!
//! ```toml
//! name = "hover-flyby"
//! origin = { lat_deg = 35.0, lon_deg = 139.0, alt_m = 0.0 }
//! seeds = [1, 2, 3]
//!
//! [estimation]
//! lead_s = [2.2, 3.7]         # the runner starts estimators this long before the true entry
//!
//! [channel]                   # any field of ChannelConfig
//! phase_noise_rad = 0.05
//!
//! [agent.estimation.fusion]   # what every agent's agent.toml says in [estimation]
//! attitude_heading_deg = 0.5
//!
//! [[uav]]
//! id = "a"
//! master = { forward = 0.0, left = 0.0, up = 0.1 }
//! route = { waypoints = [[0, 0, 50]] }
//!
//! [[uav]]
//! id = "b"
//! route = { waypoints = [[-50, 5, 55], [50, 5, 55]], speed_m_s = 1.0 }
//! [[uav.device]]
//! id = "w1"
//! peer = "a"
//! offset = { forward = 0.3, left = 0.3, up = -0.1 }
//!
//! [[spot]]
//! id = "s1"
//! owner = "a"
//! centre = { east = 0, north = 5, up = 5 }    # from the transmitter, m, ENU
//! ```
//!
//! Errors name the file, the field path (`uav[1].route.speed_m_s`) and, for errors found
//! while parsing, the line and column.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use ultraspot_coordination::settings::EstimationSettings;
use ultraspot_protocol::{BodyVector, CommonTime, DeviceId, Enu, Geodetic, SpotId, UavId};

use crate::config::{ChannelConfig, SensorsConfig, ShadowSector, WindConfig};
use crate::network::NetworkConfig;

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{origin}:{line}:{column}: field `{field}`: {message}")]
    Parse { origin: String, line: usize, column: usize, field: String, message: String },
    #[error("{origin}: field `{field}` {problem}")]
    Invalid { origin: String, field: String, problem: String },
}

/// One experiment, as written in a scenario file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Length of the run, s. Default: the end of the last route plus `tail_s`.
    pub duration_s: Option<f64>,
    /// Time simulated after the last route ends, s, when `duration_s` is not given.
    #[serde(default = "default_tail_s")]
    pub tail_s: f64,
    /// Seeds a runner uses when it is given none.
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    /// Unix time of scenario time 0, s (default 2025-01-01T00:00:00Z).
    #[serde(default = "default_epoch_unix_s")]
    pub epoch_unix_s: i64,
    /// Geodetic point at the ENU origin; GNSS fixes and log `meta` records use it.
    pub origin: Geodetic,
    #[serde(default)]
    pub estimation: EstimationConfig,
    /// Wind of every UAV without its own `wind` table.
    #[serde(default)]
    pub wind: WindConfig,
    #[serde(default)]
    pub channel: ChannelConfig,
    #[serde(default)]
    pub sensors: SensorsConfig,
    /// How the agents' messages travel between UAVs (the in-process swarm, and the peers'
    /// poses the offline estimators see).
    #[serde(default)]
    pub network: NetworkConfig,
    /// What every agent's `agent.toml` says beyond its own UAV's tables.
    #[serde(default)]
    pub agent: AgentTables,
    #[serde(rename = "uav")]
    pub uavs: Vec<UavSpec>,
    #[serde(rename = "spot", default)]
    pub spots: Vec<SpotSpec>,
    /// Turns the file into a grid of variants; see [`Scenario::variants`].
    pub sweep: Option<Sweep>,
}

fn default_tail_s() -> f64 {
    2.0
}
fn default_seeds() -> Vec<u64> {
    vec![1]
}
fn default_epoch_unix_s() -> i64 {
    1_735_689_600
}

/// The tables every agent of a scenario shares (`[agent]`), as its `agent.toml` would hold
/// them: a world whose autopilots or receivers are better or worse than the agent's defaults
/// assume is flown by agents configured for it, as a user would configure them, and the
/// offline estimators are set up with the same settings.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentTables {
    /// `[agent.estimation]`: every agent's `[estimation]` (absent: the agent's defaults).
    pub estimation: EstimationSettings,
}

/// What the runner needs to start estimators the way the paper did.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimationConfig {
    /// Range of the lead, s: each estimator starts a lead drawn uniformly from it before the
    /// true spot entry (the paper: 2.2–3.7 s).
    pub lead_s: [f64; 2],
}

impl Default for EstimationConfig {
    fn default() -> Self {
        EstimationConfig { lead_s: [2.2, 3.7] }
    }
}

/// One UAV (or a ground station: a UAV whose route is a single point).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UavSpec {
    pub id: UavId,
    pub route: RouteSpec,
    /// Fixed heading, degrees counter-clockwise from east. Absent: face along the current leg.
    pub yaw_deg: Option<f64>,
    /// Constant turn rate added to the heading, °/s (the anechoic turntable).
    #[serde(default)]
    pub yaw_rate_deg_s: f64,
    /// Replaces the scenario's `[wind]` for this UAV (fields left out take the built-in
    /// defaults); `wind = { horizontal_rms_m = 0, vertical_rms_m = 0 }` for a ground station.
    pub wind: Option<WindConfig>,
    /// Wi-Wi master antenna, m, body frame. Absent: the UAV carries no master.
    pub master: Option<BodyVector>,
    /// mmWave receiver whose position decides spot entry and exit, m, body frame.
    #[serde(default)]
    pub receiver: BodyVector,
    /// The Wi-Wi slave devices.
    #[serde(rename = "device", default)]
    pub devices: Vec<DeviceSpec>,
}

/// A route of straight legs. The UAV waits at the first waypoint until `start_s`, then flies
/// each leg from rest to rest within the speed and acceleration limits.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteSpec {
    /// Waypoints, m, ENU `[east, north, up]`. One waypoint: hover there.
    pub waypoints: Vec<[f64; 3]>,
    /// When the UAV leaves the first waypoint, s.
    #[serde(default)]
    pub start_s: f64,
    /// Cruise speed, m/s.
    #[serde(default = "default_speed")]
    pub speed_m_s: f64,
    /// Acceleration limit, m/s².
    #[serde(default = "default_accel")]
    pub accel_m_s2: f64,
}

fn default_speed() -> f64 {
    1.0
}
fn default_accel() -> f64 {
    0.5
}

/// One Wi-Wi slave device on a UAV.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceSpec {
    pub id: DeviceId,
    /// The UAV whose master this device locks to.
    pub peer: UavId,
    /// Antenna position, m, body frame.
    pub offset: BodyVector,
    /// Extra body-frame directions in which arms or propellers shadow this antenna.
    #[serde(default)]
    pub sectors: Vec<ShadowSector>,
}

/// An ultra-spot of one owner. The beam is gimbal-stabilised: its direction stays fixed in
/// ENU while the owner moves and tilts, so the spot moves with the owner's position only.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpotSpec {
    pub id: SpotId,
    pub owner: UavId,
    /// 60 GHz transmitter relative to the owner's body centre, m, ENU.
    #[serde(default)]
    pub transmitter: Enu,
    /// Spot centre relative to the transmitter, m, ENU; the beam axis points along it.
    pub centre: Enu,
    /// Radius across the beam, m (the paper's w).
    #[serde(default = "default_half_width")]
    pub half_width_m: f64,
    /// Half extent along the beam, m.
    #[serde(default = "default_half_depth")]
    pub half_depth_m: f64,
}

fn default_half_width() -> f64 {
    0.9
}
fn default_half_depth() -> f64 {
    1.0
}

/// A grid of variants: every combination of the listed values.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Cruise speeds given to every UAV with a route of two or more waypoints, m/s.
    #[serde(default)]
    pub speeds_m_s: Vec<f64>,
    /// Altitudes added to the `up` of every waypoint of every UAV, m.
    #[serde(default)]
    pub altitudes_m: Vec<f64>,
}

/// One concrete run configuration of a scenario file.
#[derive(Debug, Clone)]
pub struct Variant {
    /// Names the variant in paths and reports: the scenario name, or e.g. `1m_s-alt50m`.
    pub label: String,
    /// The scenario with the sweep applied (and removed).
    pub scenario: Scenario,
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { path: path.to_owned(), source })?;
        Scenario::parse(&text, &path.display().to_string())
    }

    /// Parses and checks scenario text; `origin` names it in errors (a file name).
    pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let parse_error = |field: String, err: toml::de::Error| {
            let (line, column) = err.span().map_or((0, 0), |span| line_column(text, span.start));
            ScenarioError::Parse {
                origin: origin.to_owned(),
                line,
                column,
                field,
                message: err.message().to_owned(),
            }
        };
        let de = toml::Deserializer::parse(text).map_err(|e| parse_error("(document)".into(), e))?;
        let scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            parse_error(if field == "." { "(document)".into() } else { field }, e.into_inner())
        })?;
        scenario.check().map_err(|(field, problem)| ScenarioError::Invalid {
            origin: origin.to_owned(),
            field,
            problem,
        })?;
        Ok(scenario)
    }

    /// The runs this file stands for: itself, or one per point of its sweep grid.
    pub fn variants(&self) -> Vec<Variant> {
        let Some(sweep) = &self.sweep else {
            return vec![Variant { label: self.name.clone(), scenario: self.clone() }];
        };
        let speeds: Vec<Option<f64>> = if sweep.speeds_m_s.is_empty() {
            vec![None]
        } else {
            sweep.speeds_m_s.iter().copied().map(Some).collect()
        };
        let altitudes: Vec<Option<f64>> = if sweep.altitudes_m.is_empty() {
            vec![None]
        } else {
            sweep.altitudes_m.iter().copied().map(Some).collect()
        };
        let mut variants = Vec::new();
        for &altitude in &altitudes {
            for &speed in &speeds {
                let mut scenario = Scenario { sweep: None, ..self.clone() };
                let mut label = Vec::new();
                if let Some(v) = speed {
                    label.push(format!("{v}m_s"));
                    for uav in scenario.uavs.iter_mut().filter(|u| u.route.waypoints.len() > 1) {
                        uav.route.speed_m_s = v;
                    }
                }
                if let Some(h) = altitude {
                    label.push(format!("alt{h}m"));
                    for waypoint in scenario.uavs.iter_mut().flat_map(|u| u.route.waypoints.iter_mut()) {
                        waypoint[2] += h;
                    }
                }
                variants.push(Variant { label: label.join("-"), scenario });
            }
        }
        variants
    }

    /// This scenario flown at each of `speeds_m_s` (m/s), one variant each, instead of its
    /// `[sweep]` speeds (its altitudes stay); checked as a file's sweep is, `origin` naming
    /// where the speeds came from in the error.
    pub fn with_sweep_speeds(
        mut self,
        speeds_m_s: Vec<f64>,
        origin: &str,
    ) -> Result<Scenario, ScenarioError> {
        let altitudes_m = self.sweep.take().map(|s| s.altitudes_m).unwrap_or_default();
        self.sweep = Some(Sweep { speeds_m_s, altitudes_m });
        self.check().map_err(|(field, problem)| ScenarioError::Invalid {
            origin: origin.to_owned(),
            field,
            problem,
        })?;
        Ok(self)
    }

    /// Maps scenario seconds to the common clock.
    pub fn timebase(&self) -> Timebase {
        Timebase::new(self.epoch_unix_s)
    }

    pub fn uav(&self, id: &UavId) -> Option<&UavSpec> {
        self.uavs.iter().find(|u| &u.id == id)
    }

    /// Checks what serde cannot: references between tables, signs and ranges. The error is
    /// (field path, problem).
    fn check(&self) -> Result<(), (String, String)> {
        let fail = |field: String, problem: &str| Err((field, problem.to_owned()));
        if let Some(d) = self.duration_s
            && !(d > 0.0 && d.is_finite())
        {
            return fail("duration_s".into(), "must be a positive number of seconds");
        }
        if self.seeds.is_empty() {
            return fail("seeds".into(), "must list at least one seed");
        }
        let [lo, hi] = self.estimation.lead_s;
        if !(0.0 <= lo && lo <= hi) {
            return fail("estimation.lead_s".into(), "must be [min, max] with 0 ≤ min ≤ max, s");
        }
        self.wind.check().map_err(|(f, p)| (format!("wind.{f}"), p))?;
        self.channel.check().map_err(|(f, p)| (format!("channel.{f}"), p))?;
        self.sensors.check().map_err(|(f, p)| (format!("sensors.{f}"), p))?;
        self.network.check().map_err(|(f, p)| (format!("network.{f}"), p))?;
        self.agent.estimation.check().map_err(|(f, p)| (format!("agent.{f}"), p))?;
        if self.uavs.is_empty() {
            return fail("uav".into(), "must list at least one UAV");
        }
        let mut ids = HashSet::new();
        for (i, uav) in self.uavs.iter().enumerate() {
            let at = |f: &str| format!("uav[{i}].{f}");
            if !ids.insert(&uav.id) {
                return fail(at("id"), "repeats the id of an earlier UAV");
            }
            let route = &uav.route;
            if route.waypoints.is_empty() {
                return fail(at("route.waypoints"), "must list at least one waypoint");
            }
            if route.waypoints.iter().flatten().any(|c| !c.is_finite()) {
                return fail(at("route.waypoints"), "must be finite coordinates, m");
            }
            if !(route.speed_m_s > 0.0 && route.speed_m_s.is_finite()) {
                return fail(at("route.speed_m_s"), "must be a positive speed, m/s");
            }
            if !(route.accel_m_s2 > 0.0 && route.accel_m_s2.is_finite()) {
                return fail(at("route.accel_m_s2"), "must be a positive acceleration, m/s²");
            }
            if let Some(wind) = &uav.wind {
                wind.check().map_err(|(f, p)| (at(&format!("wind.{f}")), p))?;
            }
            let mut devices = HashSet::new();
            for (j, device) in uav.devices.iter().enumerate() {
                let at = |f: &str| format!("uav[{i}].device[{j}].{f}");
                if !devices.insert(&device.id) {
                    return fail(at("id"), "repeats the id of an earlier device of this UAV");
                }
                match self.uav(&device.peer) {
                    None => return fail(at("peer"), "names no UAV of this scenario"),
                    Some(peer) if peer.master.is_none() => {
                        return fail(at("peer"), "names a UAV without a `master` antenna");
                    }
                    Some(_) => {}
                }
                if device.peer == uav.id {
                    return fail(at("peer"), "is the device's own UAV");
                }
            }
        }
        for (i, spot) in self.spots.iter().enumerate() {
            let at = |f: &str| format!("spot[{i}].{f}");
            if self.uav(&spot.owner).is_none() {
                return fail(at("owner"), "names no UAV of this scenario");
            }
            if self.spots[..i].iter().any(|s| s.owner == spot.owner && s.id == spot.id) {
                return fail(at("id"), "repeats a spot id of the same owner");
            }
            if spot.centre.norm() < ultraspot_protocol::messages::MIN_SPOT_RANGE_M {
                return fail(at("centre"), "is too close to the transmitter to define a beam axis");
            }
            for (name, v) in [("half_width_m", spot.half_width_m), ("half_depth_m", spot.half_depth_m)] {
                if !(v > 0.0 && v <= ultraspot_protocol::messages::MAX_SPOT_HALF_SIZE_M) {
                    return fail(at(name), "must be a positive size, m, at most 50 m");
                }
            }
        }
        if let Some(sweep) = &self.sweep {
            if sweep.speeds_m_s.iter().any(|v| !(*v > 0.0 && v.is_finite())) {
                return fail("sweep.speeds_m_s".into(), "must list positive speeds, m/s");
            }
            if sweep.altitudes_m.iter().any(|h| !h.is_finite()) {
                return fail("sweep.altitudes_m".into(), "must list finite altitudes, m");
            }
        }
        Ok(())
    }
}

/// The common-clock instant of scenario time 0; scenario times are f64 seconds from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timebase {
    /// ns since the Unix epoch.
    epoch_ns: i64,
}

impl Timebase {
    /// Scenario time 0 at `epoch_unix_s` s since the Unix epoch (a file's `epoch_unix_s`).
    pub fn new(epoch_unix_s: i64) -> Timebase {
        Timebase { epoch_ns: epoch_unix_s.saturating_mul(1_000_000_000) }
    }

    /// Common-clock time of scenario time `t_s` (s), rounded to the nanosecond.
    pub fn time(&self, t_s: f64) -> CommonTime {
        CommonTime::from_nanos(self.epoch_ns) + (t_s * 1e9).round() as i64
    }

    /// Scenario time, s, of a common-clock instant.
    pub fn seconds(&self, time: CommonTime) -> f64 {
        time.nanos_since(CommonTime::from_nanos(self.epoch_ns)) as f64 * 1e-9
    }
}

pub use ultraspot_protocol::text::line_column;
