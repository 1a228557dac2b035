//! `agent.toml`: everything one agent needs to know about its UAV, its inputs and the swarm.
//!
//! ```toml
//! uav = "b"                     # this UAV's id (required; --uav replaces it)
//! prefix = "swarm"              # key prefix of every topic
//! format = "postcard"           # or "json"
//!
//! [route]                       # required: see route::RouteSpec
//! waypoints = [[-50, 5, 55], [50, 5, 55]]
//! speed_m_s = 1.0
//!
//! master = { forward = 0, left = 0, up = -0.1 }   # this UAV's Wi-Wi master, if it carries one
//! receiver = { forward = 0, left = 0, up = 0 }    # its 60 GHz receiver (default: body centre)
//!
//! [[device]]                    # the Wi-Wi slaves this UAV carries
//! id = "w1"
//! peer = "a"                    # whose master it is locked to
//! offset = { forward = 0.3, left = 0.3, up = -0.1 }
//!
//! [[spot]]                      # the ultra-spots this UAV offers (owners only)
//! id = "s1"
//! transmitter = { east = 0, north = 0, up = 0 }   # carried: moves with the UAV (from its centre, ENU)
//! axis = { east = 0, north = 5, up = 5 }          # beam direction
//! range_m = 7.071                                 # transmitter to spot centre
//! # or fixed in the frame: beam_origin = {…} and centre = {…} (or axis and range_m)
//!
//! [window]                      # how a visitor sizes its trigger windows (the defaults)
//! sigmas = 2.0                  # each edge k·σ of its predicted instant out …
//! guard_ms = 2.0                # … and this much more
//! commit_lock_ms = 400.0        # no revision later than this before switch-on …
//! commit_lead_ms = 300.0        # … which commits by this long before it
//!
//! [estimation]                    # which estimator the schedules follow, and when it starts (defaults)
//! method = "fusion"               # or "paper" (the paper's equations), "rtk", "gnss"
//! lock_range_m = 60.0             # a pass estimator starts once the anchor is this close …
//! lock_min_speed_m_s = 0.5        # … and this UAV moves this fast (also relative to the anchor)
//! [estimation.fusion]             # the fusion's noise model (defaults)
//! range_sigma_m = 0.01            # one σ of a device range, m
//! accel_noise = 0.05              # along-track acceleration noise, m/s²/√Hz
//! lock_sigma_m = 0.03             # one σ of d0 from RTK, m
//! gate_sigmas = 4.0               # range innovations beyond this many σ are rejected
//! # [estimation.paper] range_noise_m; [estimation.position] window_ms, rtk_sigma_m, gnss_sigma_m
//!
//! [coordinator]                   # how far ahead a visitor negotiates (defaults)
//! negotiation_horizon_s = 20.0    # a spot is negotiated once its predicted entry is this close (< 60)
//! route_sigma_ms = 300.0          # σ of a prediction from the route alone
//! route_gate_sigmas = 3.0         # a Wi-Wi estimate further from the route than this is not acted on
//! area_margin_m = 20.0            # spots are heard from the cells within this of the route ahead
//!
//! [source.sim]                  # required: exactly one of [source.sim], [source.serial], [source.replay]
//! scenario = "../scenarios/files/hover-flyby.toml"
//! seed = 1
//! speed = 10.0
//!
//! [zenoh]
//! mode = "peer"
//! connect = ["tcp/192.168.1.10:7447"]
//!
//! [trigger]
//! stsu_port = "/dev/ttyUSB9"
//!
//! [log]                         # the agent's own JSON Lines flight log (--log FILE replaces it)
//! file = "flight-b.jsonl"       # what it measured, heard, decided and fired; see protocol::log
//! measurements = true           # false: decisions only (--log-decisions-only)
//!
//! [clock]
//! offset_ns = 0
//!
//! [mavlink]                     # the autopilot (with [source.serial] for the Wi-Wi devices)
//! endpoint = "udpin:0.0.0.0:14540"
//!
//! [guidance]
//! send_to_autopilot = false     # setpoints to the autopilot only when true
//! [faults]                      # rehearsals only: see crate::faults
//! drop_negotiation = 0.3
//!
//! [tls]                         # mutual TLS on every Zenoh link (tls/ endpoints only; needs [signing])
//! ca = "keys/ca.pem"
//! certificate = "keys/b/cert.pem"
//! private_key = "keys/b/key.pem"
//!
//! [signing]                     # sign every payload, act only on verified ones
//! key = "keys/b/signing.pem"
//! roster = "keys/roster.toml"
//! ```
//!
//! Every table but `route` and `source` is optional; omitted fields take the `Default` of
//! their struct. Relative paths are relative to the file. Errors name the file, the line and
//! the field: `agent.toml:12: route.speed_m_s: must be > 0 m/s`. [`Overrides`] carries the
//! command-line flags (`--uav`, `--connect`, `--listen`, `--sim-start`, `--sim-seed`) that win
//! over the file.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use ultraspot_protocol::keys::Keys;
use ultraspot_protocol::text::line_column;
use ultraspot_protocol::tls::{TlsFiles, is_tls_endpoint};
use ultraspot_protocol::{BodyVector, DeviceId, Enu, Geodetic, UavId, WireFormat};

use crate::faults::FaultConfig;
use crate::mavlink::Endpoint;
use crate::node::NodeConfig;
use crate::peer_clock::PeerClockConfig;
use crate::route::{Route, RouteSpec};
use crate::security::SigningSettings;
pub use crate::spot::{ROLLING_VALIDITY_NS, SpotConfig};

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The OS error is in the message and not a `source`: a report that prints the chain
    /// would say it twice.
    #[error("cannot read {path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// A value is missing, malformed or out of range. `line` and `column` are 1-based; 0 when
    /// the field does not appear in the file (it came from a default or an override).
    #[error("{origin}{}: {field}: {problem}", at_line(*line))]
    Invalid { origin: String, line: usize, column: usize, field: String, problem: String },
    /// Zenoh refused its configuration (from `zenoh.config_file` or a key set on top of it).
    #[error("{origin}: zenoh {key}: {message}")]
    Zenoh { origin: String, key: String, message: String },
}

fn at_line(line: usize) -> String {
    if line == 0 { String::new() } else { format!(":{line}") }
}

/// The merged Zenoh configuration of a `[tls]` agent, as Zenoh will run it (a `config_file`
/// included): every listen and connect endpoint TLS, and a certificate that serves every
/// address it listens at. (Mutual TLS and multicast scouting need no reading back:
/// [`AgentConfig::zenoh_config`] sets both over whatever the file said.) The error is (Zenoh
/// key, why).
fn check_merged_tls(config: &zenoh::Config, tls: &TlsFiles) -> Result<(), (&'static str, String)> {
    let json = |key: &'static str| {
        let text = config.get_json(key).map_err(|e| (key, format!("cannot read it back: {e}")))?;
        serde_json::from_str::<serde_json::Value>(&text)
            .map_err(|e| (key, format!("cannot read it back: {e}")))
    };
    // Endpoints may be one list or a list per mode (`{ peer: [...], router: [...] }`).
    fn strings(value: &serde_json::Value, out: &mut Vec<String>) {
        match value {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(items) => items.iter().for_each(|v| strings(v, out)),
            serde_json::Value::Object(map) => map.values().for_each(|v| strings(v, out)),
            _ => {}
        }
    }
    let mut listen = Vec::new();
    for key in ["listen/endpoints", "connect/endpoints"] {
        let mut endpoints = Vec::new();
        strings(&json(key)?, &mut endpoints);
        if let Some(plain) = endpoints.iter().find(|e| !is_tls_endpoint(e)) {
            return Err((
                key,
                format!("{plain} is not encrypted: with [tls] every endpoint is tls/HOST:PORT"),
            ));
        }
        if key == "listen/endpoints" {
            listen = endpoints;
        }
    }
    check_certificate_serves(tls, &listen).map_err(|problem| ("listen/endpoints", problem))
}

/// A member's certificate is a client's unless `ultraspot keys` issued it for the addresses
/// the member accepts links at (certificates by role, `security/keys.rs`): listening with one
/// that does not serve the address, every peer would refuse the link, so the agent refuses to
/// start instead.
fn check_certificate_serves(tls: &TlsFiles, listen: &[String]) -> Result<(), String> {
    if listen.is_empty() {
        return Ok(());
    }
    let served = crate::security::keys::served_names(&tls.certificate).map_err(|e| e.to_string())?;
    let certificate = tls.certificate.display();
    let reissue = "`ultraspot keys --reissue ID --listen-host ID=HOST` issues one that serves HOST";
    for endpoint in listen {
        // tls/HOST:PORT, tls/[IPv6]:PORT, each maybe followed by ?config or #metadata.
        let address = endpoint.trim_start_matches("tls/").split(['?', '#']).next().unwrap_or_default();
        let host = address.rsplit_once(':').map_or(address, |(host, _)| host);
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if !served.server {
            return Err(format!(
                "{endpoint}: {certificate} is a client's certificate: peers would refuse every link to it; {reissue}"
            ));
        }
        let anywhere = matches!(host, "0.0.0.0" | "::");
        if !anywhere && !served.names.iter().any(|name| name == host) {
            return Err(format!(
                "{endpoint}: {certificate} serves {}, not {host}: peers would refuse every link to it; {reissue}",
                served.names.join(", ")
            ));
        }
    }
    Ok(())
}

pub use crate::settings::{
    AllocationSettings, CoordinatorSettings, DeviceConfig, EstimationSettings, FootprintEntry,
    GuidanceSettings, MethodSetting, NodeSettings, PeerClockSettings, Problem, WindowConfig,
};

/// The whole `agent.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// This UAV.
    pub uav: UavId,
    /// Key prefix of every topic (`<prefix>/<uav>/pose`, …).
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Encoding of what this agent publishes; it decodes both.
    #[serde(default)]
    pub format: WireFormat,
    /// Where this UAV will fly.
    pub route: RouteSpec,
    /// This UAV's Wi-Wi master antenna from its body centre, m, body frame; absent when it
    /// carries none. Published on `<prefix>/<uav>/devices` for the visitors ranging against it.
    pub master: Option<BodyVector>,
    /// This UAV's 60 GHz receiver from its body centre, m, body frame: its pass through a spot
    /// begins and ends when the receiver crosses the footprint.
    #[serde(default)]
    pub receiver: BodyVector,
    #[serde(rename = "device", default)]
    pub devices: Vec<DeviceConfig>,
    #[serde(rename = "spot", default)]
    pub spots: Vec<SpotConfig>,
    pub source: SourceConfig,
    #[serde(default)]
    pub zenoh: ZenohSettings,
    #[serde(default)]
    pub trigger: TriggerConfig,
    #[serde(default)]
    pub log: LogSettings,
    #[serde(default)]
    pub window: WindowConfig,
    #[serde(default)]
    pub estimation: EstimationSettings,
    #[serde(default)]
    pub coordinator: CoordinatorSettings,
    #[serde(default)]
    pub clock: ClockConfig,
    /// The autopilot link: poses from it, guidance to it. Absent: no autopilot.
    pub mavlink: Option<MavlinkConfig>,
    #[serde(default)]
    pub guidance: GuidanceSettings,
    #[serde(default)]
    pub faults: FaultConfig,
    /// Who gets a contended beam or radio: the most expected data, or the first to ask.
    #[serde(default)]
    pub allocation: AllocationSettings,
    /// Mutual TLS on every Zenoh link. Absent: plain TCP/UDP as configured in `[zenoh]`.
    pub tls: Option<TlsFiles>,
    /// End-to-end signatures on every payload. Absent: payloads are sent and taken unsigned.
    pub signing: Option<SigningSettings>,
}

fn default_prefix() -> String {
    "swarm".to_owned()
}

/// `[log]`: the agent's own flight log.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogSettings {
    /// Where to write it, relative to this file; created or truncated at start. Absent: no log.
    pub file: Option<PathBuf>,
    /// Also what this UAV measured and heard of its peers' poses (its own `pose`, `gnss` and
    /// `wiwi`, peers' `pose`): what `score` needs. `false` keeps the decisions only (estimates,
    /// schedules, requests, triggers, peers, devices, spots and the summary), a few hundred
    /// records per pass instead of tens per second.
    pub measurements: bool,
}

impl Default for LogSettings {
    fn default() -> Self {
        LogSettings { file: None, measurements: true }
    }
}

impl AgentConfig {
    /// The node-level tables of this file: what [`NodeSettings::node_config`] makes a node of.
    pub fn node_settings(&self) -> NodeSettings {
        NodeSettings {
            uav: self.uav.clone(),
            master: self.master,
            receiver: self.receiver,
            route: self.route.clone(),
            devices: self.devices.clone(),
            spots: self.spots.clone(),
            window: self.window.clone(),
            estimation: self.estimation.clone(),
            coordinator: self.coordinator.clone(),
            guidance: self.guidance.clone(),
            clock: PeerClockSettings { peer_tolerance_ns: self.clock.peer_tolerance_ns },
            allocation: self.allocation.clone(),
        }
    }

    /// The node of this `agent.toml`, flying `route`, on a common clock running `rate` times as
    /// fast as the host's (see [`NodeSettings::node_config`]).
    pub fn node_config(&self, route: Route, rate: f64) -> NodeConfig {
        self.node_settings().node_config(route, rate)
    }
}

/// Where the agent's measurements come from (`[source.sim]`, `[source.serial]` or
/// `[source.replay]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    Sim(SimConfig),
    Serial(SerialConfig),
    Replay(ReplayConfig),
}

/// A simulated world shared by every agent that loads the same scenario and seed.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Scenario file (TOML), relative to this file.
    pub scenario: PathBuf,
    pub seed: u64,
    /// Acceleration factor: common-clock seconds per wall-clock second.
    pub speed: f64,
    /// Wall-clock Unix time, s, at which scenario time 0 plays. Give every agent of one
    /// simulated swarm the same value (or the same `--sim-start`). Absent: when the agent starts,
    /// which only suits a single agent.
    pub start_unix_s: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { scenario: PathBuf::new(), seed: 1, speed: 1.0, start_unix_s: None }
    }
}

/// Wi-Wi devices on serial ports, one port per device.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SerialConfig {
    pub ports: Vec<PortConfig>,
    /// Baud rate of every port.
    pub baud: u32,
}

impl Default for SerialConfig {
    fn default() -> Self {
        SerialConfig { ports: Vec::new(), baud: 115_200 }
    }
}

/// One serial port and the device on it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortConfig {
    /// e.g. `/dev/ttyUSB0`.
    pub path: PathBuf,
    /// The `[[device]]` that reports on this port.
    pub device: DeviceId,
}

/// A recorded JSON Lines flight log played again.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// The log, relative to this file.
    pub log: PathBuf,
    /// Common-clock seconds per wall-clock second; 0 plays as fast as possible.
    pub speed: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig { log: PathBuf::new(), speed: 1.0 }
    }
}

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    Peer,
    Client,
}

/// The Zenoh session (`[zenoh]`), the same knobs as the zenoh examples' flags. Each value set
/// here replaces the one of `config_file`; values left out keep the file's (or Zenoh's default).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohSettings {
    /// A Zenoh JSON5 configuration to start from (TLS, ACL, …), relative to this file.
    pub config_file: Option<PathBuf>,
    pub mode: Option<ZenohMode>,
    /// Endpoints to connect to, e.g. `tcp/192.168.1.10:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Find peers by UDP multicast.
    pub multicast_scouting: Option<bool>,
}

/// The trigger sink (`[trigger]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TriggerConfig {
    /// Serial port of the STSU board that switches the 60 GHz transceiver. Absent: triggers are
    /// only published on Zenoh.
    pub stsu_port: Option<PathBuf>,
    /// Baud rate of `stsu_port`.
    pub stsu_baud: u32,
}

impl Default for TriggerConfig {
    fn default() -> Self {
        TriggerConfig { stsu_port: None, stsu_baud: 115_200 }
    }
}

/// The host clock's place on the common clock (`[clock]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClockConfig {
    /// Common time minus host time, ns.
    pub offset_ns: i64,
    /// Bound on the error of `offset_ns`, ns.
    pub uncertainty_ns: i64,
    /// A peer whose plan stamps put its clock further than this from this one, ns of wall-clock
    /// time, gets no schedule with this UAV (see crate::peer_clock). A simulation or replay at
    /// k× allows k× as much common time: the network's delay is stretched as much.
    pub peer_tolerance_ns: i64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        ClockConfig {
            offset_ns: 0,
            uncertainty_ns: 0,
            peer_tolerance_ns: PeerClockConfig::default().tolerance_ns,
        }
    }
}

/// The autopilot's MAVLink 2 stream (`[mavlink]`): where the pose comes from when the agent
/// flies on a real or SITL autopilot, next to Wi-Wi devices on serial ports.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MavlinkConfig {
    /// `udpin:HOST:PORT` (listen), `udpout:HOST:PORT` (send first) or `serial:PATH:BAUD`.
    pub endpoint: String,
    /// The vehicle's MAVLink system id.
    pub system_id: u8,
    /// The autopilot's component id (1: MAV_COMP_ID_AUTOPILOT1).
    pub autopilot_component: u8,
    /// This agent's component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// `global`: GLOBAL_POSITION_INT placed from `origin`; `local`: LOCAL_POSITION_NED
    /// shifted by `local_origin`.
    pub position: PositionMode,
    /// The swarm's geodetic ENU origin (`{ lat_deg, lon_deg, alt_m }`, altitude above mean
    /// sea level as GLOBAL_POSITION_INT gives it). Absent: the autopilot's first fix.
    pub origin: Option<Geodetic>,
    /// Where the autopilot's local NED origin sits in the swarm's ENU frame, m.
    pub local_origin: Enu,
    /// A file holding the 32-byte MAVLink 2 signing key as 64 hex digits, relative to this
    /// file, readable by its owner only (`chmod 600`). With it, unsigned and badly signed
    /// frames are rejected and every frame sent is signed. `guidance.send_to_autopilot` needs
    /// it unless `allow_unsigned_setpoints` is set.
    pub signing_key_file: Option<PathBuf>,
    /// Link id stamped on signed frames.
    pub signing_link_id: u8,
    /// Between TIMESYNC requests, ms.
    pub timesync_interval_ms: u64,
    /// Send setpoints (`guidance.send_to_autopilot`) without `signing_key_file`: anyone who
    /// can reach the link can then forge poses to the agent and setpoints to the autopilot.
    /// For bench setups (SITL, a vehicle without propellers) only; default false.
    pub allow_unsigned_setpoints: bool,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig {
            endpoint: String::new(),
            system_id: 1,
            autopilot_component: 1,
            component_id: 191,
            position: PositionMode::Global,
            origin: None,
            local_origin: Enu::ZERO,
            signing_key_file: None,
            signing_link_id: 0,
            timesync_interval_ms: 1_000,
            allow_unsigned_setpoints: false,
        }
    }
}

/// Which MAVLink position message makes the pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionMode {
    Global,
    Local,
}

impl MavlinkConfig {
    /// `send_setpoints`: `guidance.send_to_autopilot`, which needs a signed link unless
    /// `allow_unsigned_setpoints` says otherwise.
    fn check(&self, source: &SourceConfig, send_setpoints: bool) -> Result<(), Problem> {
        let fail = |field: &str, problem: String| Err((format!("mavlink.{field}"), problem));
        if let Err(problem) = Endpoint::parse(&self.endpoint) {
            return fail("endpoint", problem);
        }
        if !matches!(source, SourceConfig::Serial(_)) {
            return fail(
                "endpoint",
                "needs [source.serial]: a simulated or replayed world brings its own poses".into(),
            );
        }
        if self
            .origin
            .is_some_and(|o| !(o.lat_deg.abs() <= 90.0 && o.lon_deg.abs() <= 180.0 && o.alt_m.is_finite()))
        {
            return fail(
                "origin",
                "must be a latitude within ±90°, a longitude within ±180° and a finite altitude".into(),
            );
        }
        if !self.local_origin.is_finite() {
            return fail("local_origin", "must be finite, m".into());
        }
        if self.timesync_interval_ms == 0 {
            return fail("timesync_interval_ms", "must be > 0 ms".into());
        }
        if send_setpoints && self.signing_key_file.is_none() && !self.allow_unsigned_setpoints {
            return Err((
                "guidance.send_to_autopilot".into(),
                "setpoints need a signed MAVLink link: set mavlink.signing_key_file (the autopilot's \
                 signing key, 64 hex digits), or mavlink.allow_unsigned_setpoints = true on a bench \
                 setup only"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Command-line values that win over the file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--uav`.
    pub uav: Option<UavId>,
    /// `--connect`, repeatable: replaces `zenoh.connect`.
    pub connect: Vec<String>,
    /// `--listen`, repeatable: replaces `zenoh.listen`.
    pub listen: Vec<String>,
    /// `--sim-start`: replaces `source.sim.start_unix_s`.
    pub sim_start_unix_s: Option<f64>,
    /// `--sim-seed`: replaces `source.sim.seed`.
    pub sim_seed: Option<u64>,
}

impl Overrides {
    /// Applies the flags that were given to `config`.
    pub fn apply(&self, config: &mut AgentConfig) {
        if let Some(uav) = &self.uav {
            config.uav = uav.clone();
        }
        if !self.connect.is_empty() {
            config.zenoh.connect = self.connect.clone();
        }
        if !self.listen.is_empty() {
            config.zenoh.listen = self.listen.clone();
        }
        if let SourceConfig::Sim(sim) = &mut config.source {
            if let Some(start) = self.sim_start_unix_s {
                sim.start_unix_s = Some(start);
            }
            if let Some(seed) = self.sim_seed {
                sim.seed = seed;
            }
        }
    }
}

impl AgentConfig {
    /// Reads `path`, applies `overrides`, checks the result, and makes relative paths relative
    /// to the file's directory.
    pub fn load(path: &Path, overrides: &Overrides) -> Result<AgentConfig, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|error| ConfigError::Io { path: path.to_owned(), error })?;
        let origin = path.display().to_string();
        let mut config = AgentConfig::parse(&text, &origin, overrides)?;
        config.resolve_paths(path.parent().unwrap_or(Path::new("")));
        config.check_key_files().map_err(|(field, problem)| {
            let (line, column) = span_of(&text, &field).map_or((0, 0), |s| line_column(&text, s.start));
            ConfigError::Invalid { origin, line, column, field, problem }
        })?;
        Ok(config)
    }

    /// Parses and checks configuration text; `origin` names it in errors (a file name).
    pub fn parse(text: &str, origin: &str, overrides: &Overrides) -> Result<AgentConfig, ConfigError> {
        let invalid = |field: String, problem: String, span: Option<Range<usize>>| {
            let (line, column) = span.map_or((0, 0), |s| line_column(text, s.start));
            ConfigError::Invalid { origin: origin.to_owned(), line, column, field, problem }
        };
        let toml_error = |field: String, e: toml::de::Error| invalid(field, e.message().to_owned(), e.span());
        let de = toml::Deserializer::parse(text).map_err(|e| toml_error("(document)".into(), e))?;
        let mut config: AgentConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            toml_error(if field == "." { "(document)".into() } else { field }, e.into_inner())
        })?;
        overrides.apply(&mut config);
        config.check().map_err(|(field, problem)| {
            let span = span_of(text, &field);
            invalid(field, problem, span)
        })?;
        Ok(config)
    }

    /// The `[[device]]` with this id.
    pub fn device(&self, id: &DeviceId) -> Option<&DeviceConfig> {
        self.devices.iter().find(|d| &d.id == id)
    }

    /// The Zenoh configuration: `zenoh.config_file` (or Zenoh's default) with every value set
    /// in `[zenoh]` or by an override on top.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, ConfigError> {
        let z = &self.zenoh;
        let origin = z.config_file.as_ref().map_or_else(|| "[zenoh]".to_owned(), |p| p.display().to_string());
        let zenoh_error = |key: &str, e: zenoh::Error| ConfigError::Zenoh {
            origin: origin.clone(),
            key: key.to_owned(),
            message: e.to_string(),
        };
        let mut config = match &z.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| zenoh_error("config_file", e))?,
            None => zenoh::Config::default(),
        };
        let json_list = |items: &[String]| {
            let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
            format!("[{}]", quoted.join(","))
        };
        let mut settings: Vec<(&str, String)> = Vec::new();
        if let Some(mode) = z.mode {
            let mode = match mode {
                ZenohMode::Peer => "peer",
                ZenohMode::Client => "client",
            };
            settings.push(("mode", format!("{mode:?}")));
        }
        if !z.connect.is_empty() {
            settings.push(("connect/endpoints", json_list(&z.connect)));
        }
        if !z.listen.is_empty() {
            settings.push(("listen/endpoints", json_list(&z.listen)));
        }
        if let Some(enabled) = z.multicast_scouting {
            settings.push(("scouting/multicast/enabled", enabled.to_string()));
        }
        if let Some(tls) = &self.tls {
            settings.extend(tls.zenoh_settings());
            // Fail closed: Zenoh's defaults (a peer listens on plain `tcp/[::]:0`, multicast
            // scouting on) would sit beside the TLS endpoints. Only what this file names.
            if z.listen.is_empty() {
                settings.push(("listen/endpoints", "[]".into()));
            }
            if z.multicast_scouting.is_none() {
                settings.push(("scouting/multicast/enabled", "false".into()));
            }
        }
        for (key, value) in settings {
            config.insert_json5(key, &value).map_err(|e| zenoh_error(key, e))?;
        }
        if let Some(tls) = &self.tls {
            check_merged_tls(&config, tls).map_err(|(key, message)| ConfigError::Zenoh {
                origin,
                key: key.to_owned(),
                message,
            })?;
        }
        Ok(config)
    }

    /// Checks what serde cannot; the error is (field path, problem).
    fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: &str| Err((field.to_owned(), problem.to_owned()));
        if let Err(e) = Keys::new(&self.prefix) {
            return Err(("prefix".into(), e.to_string()));
        }
        self.node_settings().check()?;
        let speed_ok =
            |speed: f64, zero_ok: bool| speed.is_finite() && (speed > 0.0 || (zero_ok && speed == 0.0));
        match &self.source {
            SourceConfig::Sim(sim) => {
                if sim.scenario.as_os_str().is_empty() {
                    return fail("source.sim.scenario", "must name a scenario file");
                }
                if !speed_ok(sim.speed, false) {
                    return fail("source.sim.speed", "must be > 0 (1 is real time)");
                }
                if sim.start_unix_s.is_some_and(|t| !(t >= 0.0 && t.is_finite())) {
                    return fail("source.sim.start_unix_s", "must be a Unix time ≥ 0 s");
                }
            }
            SourceConfig::Serial(serial) => {
                if serial.ports.is_empty() && self.mavlink.is_none() {
                    return fail("source.serial.ports", "must list at least one port (or give [mavlink])");
                }
                if serial.baud == 0 {
                    return fail("source.serial.baud", "must be > 0");
                }
                for (i, port) in serial.ports.iter().enumerate() {
                    if self.device(&port.device).is_none() {
                        return fail(&format!("source.serial.ports[{i}].device"), "names no [[device]]");
                    }
                    if serial.ports[..i].iter().any(|p| p.device == port.device) {
                        return fail(&format!("source.serial.ports[{i}].device"), "has a port already");
                    }
                }
            }
            SourceConfig::Replay(replay) => {
                if replay.log.as_os_str().is_empty() {
                    return fail("source.replay.log", "must name a log file");
                }
                if !speed_ok(replay.speed, true) {
                    return fail("source.replay.speed", "must be ≥ 0 (0 is as fast as possible)");
                }
            }
        }
        if self.trigger.stsu_baud == 0 {
            return fail("trigger.stsu_baud", "must be > 0");
        }
        if self.clock.uncertainty_ns < 0 {
            return fail("clock.uncertainty_ns", "must be ≥ 0 ns");
        }
        self.faults.check().map_err(|(field, problem)| (format!("faults.{field}"), problem.to_owned()))?;
        if let Some(mavlink) = &self.mavlink {
            mavlink.check(&self.source, self.guidance.send_to_autopilot)?;
        }
        self.check_security()?;
        if self.guidance.send_to_autopilot && self.mavlink.is_none() {
            return fail("guidance.send_to_autopilot", "needs a [mavlink] autopilot link");
        }
        Ok(())
    }

    /// With `[tls]`, every endpoint must be a TLS one: a plain `tcp/` listener next to it
    /// would let anyone in without a certificate. Mutual TLS stays on (a member that accepts
    /// links from anyone lets anyone declare tokens and queryables in the swarm), and payloads
    /// are signed (`[signing]`): TLS says who is on a link, not who wrote what crosses it.
    /// [`AgentConfig::zenoh_config`] checks the merged Zenoh configuration again.
    fn check_security(&self) -> Result<(), Problem> {
        if let Some(signing) = &self.signing
            && !(1..=crate::security::MAX_SKEW_MS).contains(&signing.max_skew_ms)
        {
            return Err((
                "signing.max_skew_ms".into(),
                format!(
                    "must be 1–{} ms: a wider window lets a captured message be replayed that long",
                    crate::security::MAX_SKEW_MS
                ),
            ));
        }
        if let Some(tls) = &self.tls {
            if !tls.mtls {
                return Err((
                    "tls.mtls".into(),
                    "must be true for an agent: without it any client that trusts the CA links up".into(),
                ));
            }
            if self.signing.is_none() {
                return Err((
                    "signing".into(),
                    "[tls] needs [signing] too (`ultraspot keys` writes both): without signatures any member \
                     can put messages in another UAV's name"
                        .into(),
                ));
            }
            let endpoints = [("zenoh.connect", &self.zenoh.connect), ("zenoh.listen", &self.zenoh.listen)];
            for (field, list) in endpoints {
                if let Some((i, e)) = list.iter().enumerate().find(|(_, e)| !is_tls_endpoint(e)) {
                    return Err((
                        format!("{field}[{i}]"),
                        format!("{e} is not encrypted: with [tls] every endpoint is tls/HOST:PORT"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The certificate, key and roster files named in `[tls]`, `[signing]` and `[mavlink]`
    /// exist, and on Unix the private keys among them are their owner's only: a key that
    /// other users can read is no secret (checked once relative paths are resolved against
    /// the configuration's directory).
    fn check_key_files(&self) -> Result<(), Problem> {
        // (field, path, private)
        let mut files: Vec<(String, &Path, bool)> = Vec::new();
        if let Some(tls) = &self.tls {
            files.extend(
                tls.files().into_iter().map(|(key, path)| (format!("tls.{key}"), path, key == "private_key")),
            );
        }
        if let Some(signing) = &self.signing {
            files.extend([
                ("signing.key".to_owned(), signing.key.as_path(), true),
                ("signing.roster".into(), &signing.roster, false),
            ]);
        }
        if let Some(path) = self.mavlink.as_ref().and_then(|m| m.signing_key_file.as_deref()) {
            files.push(("mavlink.signing_key_file".into(), path, true));
        }
        if let Some((field, path, _)) = files.iter().find(|(_, path, _)| !path.is_file()) {
            return Err((field.clone(), format!("{} is not a file", path.display())));
        }
        for (field, path, _) in files.into_iter().filter(|(_, _, private)| *private) {
            if let Some(mode) = shared_mode(path) {
                let shown = path.display().to_string();
                return Err((
                    field,
                    format!(
                        "{shown} is a private key open to its group or others (mode {mode:03o}): \
                         chmod 600 {}",
                        shell_word(&shown)
                    ),
                ));
            }
        }
        return Ok(());

        /// The permission bits of `path` when they give its group or others any access;
        /// `None` when only its owner has some (or it cannot be looked at: reading it will say
        /// why), and always off Unix.
        fn shared_mode(path: &Path) -> Option<u32> {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let mode = std::fs::metadata(path).ok()?.permissions().mode() & 0o777;
                (mode & 0o077 != 0).then_some(mode)
            }
            #[cfg(not(unix))]
            {
                let _ = path;
                None
            }
        }

        /// `text` as one word of a POSIX shell command: as it is, or in single quotes.
        fn shell_word(text: &str) -> String {
            let plain = |c: char| c.is_ascii_alphanumeric() || "/._-+,:@%=".contains(c);
            if !text.is_empty() && text.chars().all(plain) {
                text.to_owned()
            } else {
                format!("'{}'", text.replace('\'', "'\\''"))
            }
        }
    }

    fn resolve_paths(&mut self, dir: &Path) {
        let rebase = |path: &mut PathBuf| {
            if path.is_relative() {
                *path = dir.join(&*path);
            }
        };
        match &mut self.source {
            SourceConfig::Sim(sim) => rebase(&mut sim.scenario),
            SourceConfig::Replay(replay) => rebase(&mut replay.log),
            SourceConfig::Serial(_) => {}
        }
        if let Some(path) = &mut self.zenoh.config_file {
            rebase(path);
        }
        if let Some(path) = &mut self.log.file {
            rebase(path);
        }
        if let Some(path) = self.mavlink.as_mut().and_then(|m| m.signing_key_file.as_mut()) {
            rebase(path);
        }
        if let Some(tls) = &mut self.tls {
            for path in [&mut tls.ca, &mut tls.certificate, &mut tls.private_key] {
                rebase(path);
            }
        }
        if let Some(signing) = &mut self.signing {
            rebase(&mut signing.key);
            rebase(&mut signing.roster);
        }
    }
}

/// Byte span of the value at `field` (`spot[1].half_width_m`) in `text`, or of its deepest
/// ancestor that the file spells out (a field left at its default has no span of its own).
fn span_of(text: &str, field: &str) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut segments = field.split('.').flat_map(|part| {
        let (key, indices) = part.split_once('[').map_or((part, ""), |(k, rest)| (k, rest));
        let indices = indices.split('[').filter_map(|i| i.trim_end_matches(']').parse::<usize>().ok());
        std::iter::once(Segment::Key(key)).chain(indices.map(Segment::Index))
    });
    let Some(Segment::Key(first)) = segments.next() else { return None };
    let (_, mut value) = root.get_ref().iter().find(|(k, _)| k.get_ref() == first)?;
    for segment in segments {
        let next = match segment {
            Segment::Key(key) => value.get_ref().get(key),
            Segment::Index(i) => value.get_ref().get(i),
        };
        match next {
            Some(v) => value = v,
            None => break,
        }
    }
    Some(value.span())
}

enum Segment<'a> {
    Key(&'a str),
    Index(usize),
}
