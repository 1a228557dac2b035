//! The settings of one agent's node, as `agent.toml` gives them: its UAV, route, Wi-Wi
//! devices and spots, and the `[window]`, `[estimation]`, `[coordinator]`, `[guidance]` and
//! `[clock]` tables that shape its decisions.
//!
//! The agent's configuration reads these tables (with the rest of `agent.toml`: sources,
//! Zenoh, security); the scenario runner builds them from a scenario file for its in-process
//! agents. Both turn them into a [`NodeConfig`] with [`NodeSettings::node_config`], so the
//! nodes the runner scores are the nodes the binary flies. They serialise to the same TOML
//! tables they are read from.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use ultraspot_estimation::{EstimatorParams, FusionConfig, LockRule, PaperConfig, PositionConfig};
use ultraspot_protocol::log::DeviceMount;
use ultraspot_protocol::messages::{MAX_APPROACH_SPEED_M_S, MAX_HEADING_CORRECTION_RAD, MAX_MOUNT_OFFSET_M};
use ultraspot_protocol::time::{NANOS_PER_MILLI, NANOS_PER_SEC};
use ultraspot_protocol::{BodyVector, DeviceId, EstimateMethod, SlaveDevice, UavId};

use crate::allocation::{AllocationConfig, Fairness, LinkModel, Policy};
use crate::coordinator::CoordinatorConfig;
use crate::guidance::{GuidanceConfig, GuidanceLimits};
use crate::negotiation::VisitorConfig;
use crate::node::NodeConfig;
use crate::peer_clock::PeerClockConfig;
use crate::route::{Route, RouteSpec};
use crate::spot::{ROLLING_VALIDITY_NS, SpotConfig};

/// A field path and what is wrong with its value.
pub type Problem = (String, String);

/// Everything that decides how one agent's node behaves (the node-level tables of
/// `agent.toml`, field for field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeSettings {
    /// This UAV.
    pub uav: UavId,
    /// This UAV's Wi-Wi master antenna from its body centre, m, body frame; absent when it
    /// carries none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub master: Option<BodyVector>,
    /// This UAV's 60 GHz receiver from its body centre, m, body frame.
    #[serde(default)]
    pub receiver: BodyVector,
    /// Where this UAV will fly.
    pub route: RouteSpec,
    #[serde(rename = "device", default)]
    pub devices: Vec<DeviceConfig>,
    #[serde(rename = "spot", default)]
    pub spots: Vec<SpotConfig>,
    #[serde(default)]
    pub window: WindowConfig,
    #[serde(default)]
    pub estimation: EstimationSettings,
    #[serde(default)]
    pub coordinator: CoordinatorSettings,
    #[serde(default)]
    pub guidance: GuidanceSettings,
    #[serde(default)]
    pub clock: PeerClockSettings,
    #[serde(default)]
    pub allocation: AllocationSettings,
}

/// Who gets a contended beam or radio (`[allocation]`; see [`crate::allocation`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AllocationSettings {
    /// `"value"`: the most expected data; `"first-come"`: the first request holds the beam.
    pub policy: Policy,
    /// `"total"` or `"proportional-fair"`.
    pub fairness: Fairness,
    /// An owner decides a proposal this long before its switch-on, s; on a common clock
    /// running k× (a simulation played fast) k times as long, at most 90 % of the negotiation
    /// horizon.
    pub decision_lead_s: f64,
    /// A visitor weighs the passes entering its horizon against those this far beyond it, s.
    pub lookahead_s: f64,
    /// How long what a visitor was served counts for proportional fairness, s.
    pub fairness_memory_s: f64,
    /// Weight of each peer's passes (an owner's visitors, a visitor's owners); absent: 1.
    pub priorities: BTreeMap<UavId, f64>,
    /// The 60 GHz link budget that turns a stay into data.
    pub link: LinkModel,
}

impl Default for AllocationSettings {
    fn default() -> Self {
        let a = AllocationConfig::default();
        let secs = |ns: i64| ns as f64 / NANOS_PER_SEC as f64;
        AllocationSettings {
            policy: a.policy,
            fairness: a.fairness,
            decision_lead_s: secs(a.decision_lead_ns),
            lookahead_s: secs(a.lookahead_ns),
            fairness_memory_s: secs(a.fairness_memory_ns),
            priorities: a.priorities,
            link: a.link,
        }
    }
}

impl AllocationSettings {
    pub fn config(&self) -> AllocationConfig {
        let ns = |s: f64| (s * NANOS_PER_SEC as f64).round() as i64;
        AllocationConfig {
            policy: self.policy,
            fairness: self.fairness,
            decision_lead_ns: ns(self.decision_lead_s),
            lookahead_ns: ns(self.lookahead_s),
            fairness_memory_ns: ns(self.fairness_memory_s),
            priorities: self.priorities.clone(),
            link: self.link.clone(),
        }
    }

    pub fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: &str| Err((format!("allocation.{field}"), problem.to_owned()));
        let span = |v: f64| v.is_finite() && (0.0..=3600.0).contains(&v);
        if !span(self.decision_lead_s) {
            return fail("decision_lead_s", "must be within 0…3600 s");
        }
        if !span(self.lookahead_s) {
            return fail("lookahead_s", "must be within 0…3600 s");
        }
        if !(span(self.fairness_memory_s) && self.fairness_memory_s > 0.0) {
            return fail("fairness_memory_s", "must be > 0 and ≤ 3600 s");
        }
        if let Some((uav, _)) =
            self.priorities.iter().find(|(_, w)| !(w.is_finite() && **w >= 0.0 && **w <= 1.0e6))
        {
            return fail(&format!("priorities.{uav}"), "must be within 0…1 000 000");
        }
        self.link.check()
    }
}

/// The part of `[clock]` that the node acts on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PeerClockSettings {
    /// A peer whose plan stamps put its clock further than this from this one, ns of wall-clock
    /// time, gets no schedule with this UAV (see crate::peer_clock). A simulation or replay at
    /// k× allows k× as much common time: the network's delay is stretched as much.
    pub peer_tolerance_ns: i64,
}

impl Default for PeerClockSettings {
    fn default() -> Self {
        PeerClockSettings { peer_tolerance_ns: PeerClockConfig::default().tolerance_ns }
    }
}

impl NodeSettings {
    /// The settings of `uav` flying `route`, every table at its default.
    pub fn new(uav: UavId, route: RouteSpec) -> NodeSettings {
        NodeSettings {
            uav,
            master: None,
            receiver: BodyVector::default(),
            route,
            devices: Vec::new(),
            spots: Vec::new(),
            window: WindowConfig::default(),
            estimation: EstimationSettings::default(),
            coordinator: CoordinatorSettings::default(),
            guidance: GuidanceSettings::default(),
            clock: PeerClockSettings::default(),
            allocation: AllocationSettings::default(),
        }
    }

    /// The peer-clock check these settings ask for, on a common clock that runs `rate` times as
    /// fast as the host's.
    pub fn peer_clock(&self, rate: f64) -> PeerClockConfig {
        let tolerance_ns = (self.clock.peer_tolerance_ns as f64 * rate.max(1.0)).round() as i64;
        PeerClockConfig { tolerance_ns, ..PeerClockConfig::default() }
    }

    /// The node of these settings, flying `route`, on a common clock running `rate` times as
    /// fast as the host's: the coordinator's defaults under the `[estimation]`,
    /// `[coordinator]`, `[window]` and `[clock]` settings, the last two stretched by the rate
    /// (a round trip takes host time).
    pub fn node_config(&self, route: Route, rate: f64) -> NodeConfig {
        let (estimation, c) = (&self.estimation, &self.coordinator);
        let base = CoordinatorConfig {
            peer_clock: self.peer_clock(rate),
            negotiation_horizon_ns: (c.negotiation_horizon_s * NANOS_PER_SEC as f64).round() as i64,
            route_sigma_ns: (c.route_sigma_ms * NANOS_PER_MILLI as f64).round() as i64,
            route_gate_sigmas: c.route_gate_sigmas,
            area_margin_m: c.area_margin_m,
            lock: estimation.lock_rule(),
            method: estimation.method.method(),
            estimators: estimation.estimators(),
            ..CoordinatorConfig::default()
        };
        let mut coordinator = self.window.apply(base, rate);
        coordinator.owner.allocation = self.allocation.config();
        // After its decision a schedule still needs its commit and its revisions to get
        // through, round trips that take host time: the lead is stretched with the clock like
        // the `[window]` settings, within the horizon (beyond it, every proposal is decided
        // as it comes).
        let lead = &mut coordinator.owner.allocation.decision_lead_ns;
        *lead =
            ((*lead as f64 * rate.max(1.0)).round() as i64).min(coordinator.negotiation_horizon_ns * 9 / 10);
        NodeConfig {
            uav: self.uav.clone(),
            route,
            master: self.master,
            receiver: self.receiver,
            devices: self.devices.iter().map(DeviceConfig::slave).collect(),
            spots: self.spots.clone(),
            coordinator,
            guidance: self.guidance.core_config(&self.devices),
        }
    }

    /// Checks what serde cannot; the error is (field path, problem).
    pub fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: &str| Err((field.to_owned(), problem.to_owned()));
        self.route.check().map_err(|e| (format!("route.{}", e.field), e.problem.to_owned()))?;
        for (i, device) in self.devices.iter().enumerate() {
            if self.devices[..i].iter().any(|d| d.id == device.id) {
                return fail(&format!("device[{i}].id"), "repeats the id of an earlier device");
            }
            if device.peer == self.uav {
                return fail(&format!("device[{i}].peer"), "is this UAV itself");
            }
        }
        let mount_ok =
            |v: &BodyVector| [v.forward, v.left, v.up].iter().all(|c| c.abs() <= MAX_MOUNT_OFFSET_M);
        if self.master.is_some_and(|m| !mount_ok(&m)) {
            return fail("master", "must be within 10 m of the body centre (m, body frame)");
        }
        if !mount_ok(&self.receiver) {
            return fail("receiver", "must be within 10 m of the body centre (m, body frame)");
        }
        self.window.check()?;
        self.estimation.check()?;
        self.coordinator.check()?;
        for (i, spot) in self.spots.iter().enumerate() {
            if self.spots[..i].iter().any(|s| s.id == spot.id) {
                return fail(&format!("spot[{i}].id"), "repeats the id of an earlier spot");
            }
            spot.check().map_err(|(field, problem)| (format!("spot[{i}].{field}"), problem))?;
        }
        if self.clock.peer_tolerance_ns <= 0 {
            return fail("clock.peer_tolerance_ns", "must be > 0 ns");
        }
        self.allocation.check()?;
        self.guidance.check(&self.devices)
    }
}

/// One Wi-Wi slave device of this UAV (`[[device]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    pub id: DeviceId,
    /// The UAV whose Wi-Wi master this device is locked to.
    pub peer: UavId,
    /// Antenna position, m, body frame (forward, left, up).
    pub offset: BodyVector,
}

impl DeviceConfig {
    /// The mount as the estimators take it.
    pub fn mount(&self, uav: &UavId) -> DeviceMount {
        DeviceMount { uav: uav.clone(), device: self.id.clone(), offset: self.offset }
    }

    /// The slave as [`ultraspot_protocol::Devices`] lists it.
    pub fn slave(&self) -> SlaveDevice {
        SlaveDevice { device: self.id.clone(), peer: self.peer.clone(), offset: self.offset }
    }
}

/// How a visitor sizes its trigger windows (`[window]`): [entry − k·σ − guard, exit + k·σ +
/// guard] around the predicted pass, tightened by revisions while σ shrinks, until the commit
/// lock; after it the committed window is reshaped, each edge until it is near. On a k×
/// simulated or replayed clock the times below are stretched k× ([`WindowConfig::apply`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowConfig {
    /// k: standard deviations of the predicted entry (exit) the on (off) edge is moved out by.
    pub sigmas: f64,
    /// Fixed widening of each edge, ms: the transceivers' switching time and the trigger's
    /// jitter (on a k× simulated clock the host's jitter counts k times).
    pub guard_ms: f64,
    /// How late past an edge the host may fire the trigger, ms, beyond the guard: it does not
    /// widen the switched window, but other windows of the spot keep clear of it. Raise it on
    /// a companion computer that runs much beside the agent.
    pub trigger_tolerance_ms: f64,
    /// No revision is sent later than this before switch-on, ms; after it the window is
    /// committed as it stands. Must leave time for a round trip before the commit deadline.
    pub commit_lock_ms: f64,
    /// The commit deadline is this long before switch-on, ms: a visitor that has no answer to
    /// its commit by then aborts, so both sides agree the window is not armed. Two round
    /// trips of the link (propose or revise, then commit) must fit between the lock and it.
    pub commit_lead_ms: f64,
}

impl Default for WindowConfig {
    fn default() -> Self {
        let visitor = VisitorConfig::default();
        let coordinator = CoordinatorConfig::default();
        WindowConfig {
            sigmas: visitor.window_sigmas,
            guard_ms: visitor.guard_ns as f64 / NANOS_PER_MILLI as f64,
            trigger_tolerance_ms: visitor.trigger_tolerance_ns as f64 / NANOS_PER_MILLI as f64,
            commit_lock_ms: coordinator.revise_cutoff_ns as f64 / NANOS_PER_MILLI as f64,
            commit_lead_ms: visitor.commit_lead_ns as f64 / NANOS_PER_MILLI as f64,
        }
    }
}

impl WindowConfig {
    /// The settings as the coordinator and the visitor core take them, on top of `base`, for
    /// a common clock running `rate` times as fast as the host's. Round trips and the
    /// trigger's jitter take host time, so on a k× simulated or replayed clock the guard, the
    /// commit lock and lead, the retransmission interval and the trigger's tolerance are
    /// stretched k× (as the peer-clock
    /// tolerance is, see [`NodeSettings::peer_clock`]); at 1× they are as written.
    pub fn apply(&self, base: CoordinatorConfig, rate: f64) -> CoordinatorConfig {
        let stretch = rate.max(1.0);
        let ms = |v: f64| (v * stretch * NANOS_PER_MILLI as f64).round() as i64;
        let stretched = |ns: i64| (ns as f64 * stretch).round() as i64;
        CoordinatorConfig {
            revise_cutoff_ns: ms(self.commit_lock_ms),
            visitor: VisitorConfig {
                window_sigmas: self.sigmas,
                guard_ns: ms(self.guard_ms),
                commit_lead_ns: ms(self.commit_lead_ms),
                retransmit_interval_ns: stretched(base.visitor.retransmit_interval_ns),
                trigger_tolerance_ns: ms(self.trigger_tolerance_ms),
                ..base.visitor.clone()
            },
            ..base
        }
    }

    pub fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: String| Err((format!("window.{field}"), problem));
        if !(self.sigmas.is_finite() && (0.0..=10.0).contains(&self.sigmas)) {
            return fail("sigmas", "must be within 0…10".into());
        }
        if !(self.guard_ms.is_finite() && (0.0..=1_000.0).contains(&self.guard_ms)) {
            return fail("guard_ms", "must be within 0…1000 ms".into());
        }
        if !(self.trigger_tolerance_ms.is_finite() && (0.0..=1_000.0).contains(&self.trigger_tolerance_ms)) {
            return fail("trigger_tolerance_ms", "must be within 0…1000 ms".into());
        }
        if !(self.commit_lead_ms.is_finite() && (1.0..=60_000.0).contains(&self.commit_lead_ms)) {
            return fail("commit_lead_ms", "must be within 1…60 000 ms".into());
        }
        if !(self.commit_lock_ms.is_finite()
            && self.commit_lock_ms > self.commit_lead_ms
            && self.commit_lock_ms <= 60_000.0)
        {
            return fail(
                "commit_lock_ms",
                format!(
                    "must be more than commit_lead_ms ({} ms) and at most 60 000 ms",
                    self.commit_lead_ms
                ),
            );
        }
        Ok(())
    }
}

/// Which estimator a visitor's schedules follow, and when it starts (`[estimation]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimationSettings {
    /// `fusion` (the project's), `paper` (the paper's equations, scenario 1 or 2 as the pass
    /// is), `rtk` or `gnss` (position-fix extrapolation).
    pub method: MethodSetting,
    /// A pass estimator starts once the anchor (whose Wi-Wi master the devices are locked to)
    /// is this close, m.
    pub lock_range_m: f64,
    /// … and this UAV moves at least this fast, horizontally and relative to the anchor, m/s.
    pub lock_min_speed_m_s: f64,
    /// `[estimation.fusion]`: the fusion's noise model.
    pub fusion: FusionSettings,
    /// `[estimation.paper]`: the paper's equations.
    pub paper: PaperSettings,
    /// `[estimation.position]`: the RTK and GNSS extrapolations.
    pub position: PositionSettings,
}

/// The fusion's noise model (`[estimation.fusion]`): what a field engineer measures of the
/// devices and the flight, the defaults being the paper's hardware in light wind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionSettings {
    /// One σ of a device's range, model error included, m.
    pub range_sigma_m: f64,
    /// Spectral density of the along-track acceleration (wind gusts, control), m/s²/√Hz.
    pub accel_noise: f64,
    /// One σ of the lock distance d0 from RTK, m.
    pub lock_sigma_m: f64,
    /// Range innovations beyond this many σ are rejected.
    pub gate_sigmas: f64,
    /// One σ of the error of this UAV's attitude (its autopilot's) about each horizontal axis,
    /// °: the device mounts are turned into the world by it.
    pub attitude_tilt_deg: f64,
    /// One σ of the error of its heading, °.
    pub attitude_heading_deg: f64,
}

impl Default for FusionSettings {
    fn default() -> Self {
        let f = FusionConfig::default();
        FusionSettings {
            range_sigma_m: f.range_sigma_m,
            accel_noise: f.accel_noise,
            lock_sigma_m: f.lock_sigma_m,
            gate_sigmas: f.gate_sigmas,
            attitude_tilt_deg: f.attitude_tilt_sigma_rad.to_degrees(),
            attitude_heading_deg: f.attitude_heading_sigma_rad.to_degrees(),
        }
    }
}

/// The paper's equations (`[estimation.paper]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PaperSettings {
    /// One σ of a phase range, m: only for the σ the predictions carry (the paper gives none).
    pub range_noise_m: f64,
}

impl Default for PaperSettings {
    fn default() -> Self {
        PaperSettings { range_noise_m: PaperConfig::default().range_noise_m }
    }
}

/// The RTK and GNSS extrapolations (`[estimation.position]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PositionSettings {
    /// Fixes older than this before the newest are left out of the fit, ms.
    pub window_ms: f64,
    /// One σ of an RTK position per axis, m.
    pub rtk_sigma_m: f64,
    /// One σ of a plain GNSS position per axis, m.
    pub gnss_sigma_m: f64,
}

impl Default for PositionSettings {
    fn default() -> Self {
        let p = PositionConfig::default();
        PositionSettings {
            window_ms: p.window_ns as f64 / NANOS_PER_MILLI as f64,
            rtk_sigma_m: p.rtk_sigma_m,
            gnss_sigma_m: p.gnss_sigma_m,
        }
    }
}

/// The estimators `[estimation] method` may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MethodSetting {
    Fusion,
    Paper,
    Rtk,
    Gnss,
}

impl MethodSetting {
    pub fn method(self) -> EstimateMethod {
        match self {
            MethodSetting::Fusion => EstimateMethod::Fusion,
            // The pass setup picks the paper's scenario; either variant builds its estimator.
            MethodSetting::Paper => EstimateMethod::PaperHovering,
            MethodSetting::Rtk => EstimateMethod::Rtk,
            MethodSetting::Gnss => EstimateMethod::Gnss,
        }
    }
}

impl Default for EstimationSettings {
    fn default() -> Self {
        let lock = LockRule::default();
        EstimationSettings {
            method: MethodSetting::Fusion,
            lock_range_m: lock.range_m,
            lock_min_speed_m_s: lock.min_speed_mps,
            fusion: FusionSettings::default(),
            paper: PaperSettings::default(),
            position: PositionSettings::default(),
        }
    }
}

impl EstimationSettings {
    pub fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: &str| Err((format!("estimation.{field}"), problem.to_owned()));
        if !(self.lock_range_m.is_finite() && self.lock_range_m > 0.0 && self.lock_range_m <= 10_000.0) {
            return fail("lock_range_m", "must be > 0 and ≤ 10 000 m");
        }
        if !(self.lock_min_speed_m_s.is_finite()
            && (0.0..=MAX_APPROACH_SPEED_M_S).contains(&self.lock_min_speed_m_s))
        {
            return fail(
                "lock_min_speed_m_s",
                "must be within 0 m/s and the protocol's approach-speed bound",
            );
        }
        let within = |value: f64, max: f64| value.is_finite() && value > 0.0 && value <= max;
        for (field, value, max, unit) in [
            ("fusion.range_sigma_m", self.fusion.range_sigma_m, 10.0, " m"),
            ("fusion.accel_noise", self.fusion.accel_noise, 100.0, " m/s²/√Hz"),
            ("fusion.lock_sigma_m", self.fusion.lock_sigma_m, 100.0, " m"),
            ("fusion.gate_sigmas", self.fusion.gate_sigmas, 100.0, ""),
            ("fusion.attitude_tilt_deg", self.fusion.attitude_tilt_deg, 30.0, "°"),
            ("fusion.attitude_heading_deg", self.fusion.attitude_heading_deg, 30.0, "°"),
            ("paper.range_noise_m", self.paper.range_noise_m, 10.0, " m"),
            ("position.window_ms", self.position.window_ms, 60_000.0, " ms"),
            ("position.rtk_sigma_m", self.position.rtk_sigma_m, 100.0, " m"),
            ("position.gnss_sigma_m", self.position.gnss_sigma_m, 1_000.0, " m"),
        ] {
            if !within(value, max) {
                return fail(field, &format!("must be > 0 and ≤ {max}{unit}"));
            }
        }
        Ok(())
    }

    /// When a pass estimator starts.
    pub fn lock_rule(&self) -> LockRule {
        LockRule { range_m: self.lock_range_m, min_speed_mps: self.lock_min_speed_m_s }
    }

    /// The estimators' parameters: each one's defaults with these settings on top.
    pub fn estimators(&self) -> EstimatorParams {
        let (f, p, x) = (&self.fusion, &self.paper, &self.position);
        EstimatorParams {
            fusion: FusionConfig {
                range_sigma_m: f.range_sigma_m,
                accel_noise: f.accel_noise,
                lock_sigma_m: f.lock_sigma_m,
                gate_sigmas: f.gate_sigmas,
                attitude_tilt_sigma_rad: f.attitude_tilt_deg.to_radians(),
                attitude_heading_sigma_rad: f.attitude_heading_deg.to_radians(),
                ..FusionConfig::default()
            },
            paper: PaperConfig { range_noise_m: p.range_noise_m, ..PaperConfig::default() },
            position: PositionConfig {
                window_ns: (x.window_ms * NANOS_PER_MILLI as f64).round() as i64,
                rtk_sigma_m: x.rtk_sigma_m,
                gnss_sigma_m: x.gnss_sigma_m,
            },
        }
    }
}

/// How far ahead a visitor negotiates and how much it trusts its route (`[coordinator]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoordinatorSettings {
    /// A spot is negotiated once its predicted entry is this close, s.
    pub negotiation_horizon_s: f64,
    /// One σ of a prediction from the route alone, ms.
    pub route_sigma_ms: f64,
    /// A Wi-Wi estimate further from the route than this many combined σ is not acted on.
    pub route_gate_sigmas: f64,
    /// Spots are heard from the ground cells within this of the route still ahead, m.
    pub area_margin_m: f64,
}

impl Default for CoordinatorSettings {
    fn default() -> Self {
        let c = CoordinatorConfig::default();
        CoordinatorSettings {
            negotiation_horizon_s: c.negotiation_horizon_ns as f64 / NANOS_PER_SEC as f64,
            route_sigma_ms: c.route_sigma_ns as f64 / NANOS_PER_MILLI as f64,
            route_gate_sigmas: c.route_gate_sigmas,
            area_margin_m: c.area_margin_m,
        }
    }
}

impl CoordinatorSettings {
    pub fn check(&self) -> Result<(), Problem> {
        let fail = |field: &str, problem: String| Err((format!("coordinator.{field}"), problem));
        let horizon_s = ROLLING_VALIDITY_NS as f64 / NANOS_PER_SEC as f64;
        if !(self.negotiation_horizon_s.is_finite()
            && self.negotiation_horizon_s > 0.0
            && self.negotiation_horizon_s < horizon_s)
        {
            // Owners announce their spots valid for a rolling minute: a window further ahead
            // would be refused.
            return fail(
                "negotiation_horizon_s",
                format!("must be > 0 and < {horizon_s} s (a spot's rolling validity)"),
            );
        }
        if !(self.route_sigma_ms.is_finite() && self.route_sigma_ms > 0.0 && self.route_sigma_ms <= 60_000.0)
        {
            return fail("route_sigma_ms", "must be > 0 and ≤ 60 000 ms".into());
        }
        if !(self.route_gate_sigmas.is_finite()
            && self.route_gate_sigmas > 0.0
            && self.route_gate_sigmas <= 100.0)
        {
            return fail("route_gate_sigmas", "must be > 0 and ≤ 100".into());
        }
        if !(self.area_margin_m.is_finite() && self.area_margin_m >= 0.0 && self.area_margin_m <= 10_000.0) {
            return fail("area_margin_m", "must be within 0…10 000 m".into());
        }
        Ok(())
    }
}

/// One device's RSSI in the calibrated reference pose (`[[guidance.footprint]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FootprintEntry {
    /// A `[[device]]`.
    pub device: DeviceId,
    /// dBm.
    pub rssi_dbm: f64,
}

/// Guidance for the autopilot (`[guidance]`): published on `<prefix>/<uav>/guidance` while a
/// fresh estimate exists, and sent to the autopilot only with `send_to_autopilot = true`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuidanceSettings {
    /// Send SET_POSITION_TARGET_LOCAL_NED setpoints (offboard or guided mode). Needs
    /// `[mavlink]`.
    pub send_to_autopilot: bool,
    /// Guidance messages (and setpoints) per second, at most.
    pub rate_hz: f64,
    /// Guidance stops when the newest estimate is older than this, ms.
    pub stale_after_ms: u64,
    /// Closest approach to the owner, m.
    pub d_safe_m: f64,
    /// Braking the approach may count on, m/s².
    pub max_decel_m_s2: f64,
    /// Fastest approach speed, m/s.
    pub max_speed_m_s: f64,
    /// Largest heading correction, rad.
    pub max_heading_correction_rad: f64,
    /// The calibrated RSSI footprint; empty: no heading correction.
    pub footprint: Vec<FootprintEntry>,
}

impl Default for GuidanceSettings {
    fn default() -> Self {
        let limits = GuidanceLimits::default();
        GuidanceSettings {
            send_to_autopilot: false,
            rate_hz: 10.0,
            stale_after_ms: 500,
            d_safe_m: limits.d_safe_m,
            max_decel_m_s2: limits.max_decel_m_s2,
            max_speed_m_s: limits.max_speed_m_s,
            max_heading_correction_rad: limits.max_heading_correction_rad,
            footprint: Vec::new(),
        }
    }
}

/// Fastest guidance rate accepted, Hz; PX4 wants setpoints above 2 Hz, faster than 50 Hz only
/// loads the link.
const MAX_GUIDANCE_RATE_HZ: f64 = 50.0;

impl GuidanceSettings {
    /// The guidance core's configuration, with the footprint devices' mounts from `devices`.
    pub fn core_config(&self, devices: &[DeviceConfig]) -> GuidanceConfig {
        GuidanceConfig {
            limits: GuidanceLimits {
                d_safe_m: self.d_safe_m,
                max_decel_m_s2: self.max_decel_m_s2,
                max_speed_m_s: self.max_speed_m_s,
                max_heading_correction_rad: self.max_heading_correction_rad,
            },
            period_ns: (NANOS_PER_SEC as f64 / self.rate_hz).round() as i64,
            stale_after_ns: i64::try_from(self.stale_after_ms)
                .unwrap_or(i64::MAX)
                .saturating_mul(NANOS_PER_MILLI),
            footprint: self
                .footprint
                .iter()
                .filter_map(|f| {
                    let device = devices.iter().find(|d| d.id == f.device)?;
                    Some((f.device.clone(), device.offset, f.rssi_dbm))
                })
                .collect(),
        }
    }

    /// Checks the table against this UAV's `devices` (the footprint names them).
    pub fn check(&self, devices: &[DeviceConfig]) -> Result<(), Problem> {
        let fail = |field: &str, problem: String| Err((format!("guidance.{field}"), problem));
        if !(self.rate_hz > 0.0 && self.rate_hz <= MAX_GUIDANCE_RATE_HZ) {
            return fail("rate_hz", format!("must be > 0 and ≤ {MAX_GUIDANCE_RATE_HZ} Hz"));
        }
        if self.stale_after_ms == 0 {
            return fail("stale_after_ms", "must be > 0 ms".into());
        }
        for (field, v) in [
            ("d_safe_m", self.d_safe_m),
            ("max_decel_m_s2", self.max_decel_m_s2),
            ("max_speed_m_s", self.max_speed_m_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(field, "must be a finite number > 0".into());
            }
        }
        if self.max_speed_m_s > MAX_APPROACH_SPEED_M_S {
            return fail("max_speed_m_s", format!("must be ≤ {MAX_APPROACH_SPEED_M_S} m/s"));
        }
        if !(self.max_heading_correction_rad >= 0.0
            && self.max_heading_correction_rad <= MAX_HEADING_CORRECTION_RAD)
        {
            return fail(
                "max_heading_correction_rad",
                format!("must be within 0…{MAX_HEADING_CORRECTION_RAD} rad"),
            );
        }
        for (i, entry) in self.footprint.iter().enumerate() {
            if !devices.iter().any(|d| d.id == entry.device) {
                return fail(&format!("footprint[{i}].device"), "names no [[device]]".into());
            }
            if self.footprint[..i].iter().any(|e| e.device == entry.device) {
                return fail(&format!("footprint[{i}].device"), "is listed already".into());
            }
            if !(-130.0..=0.0).contains(&entry.rssi_dbm) {
                return fail(&format!("footprint[{i}].rssi_dbm"), "must be within −130…0 dBm".into());
            }
        }
        Ok(())
    }
}
