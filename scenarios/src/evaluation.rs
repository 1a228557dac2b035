//! Evaluating every estimator on every spot pass of one record stream.
//!
//! The input is a time-ordered slice of log records — a simulation's or a log's, it makes no
//! difference, which is why a log written and read back scores exactly like the run that wrote
//! it. Every estimator is set up as the agent sets up its own: by [`PassSetup::for_pass`] from
//! what a visitor knows (its device mounts and receiver from `meta`, the spot announcement,
//! the poses of the visitor, of the owner and of the anchor whose master the visitor's devices
//! are locked to, and that master's mount from `meta`, which the agent learns from the
//! anchor's `devices` message), at the first instant the agent's [`LockRule`] holds. Every
//! estimator is then fed the same records. Only the `truth` records say which passes there
//! are and when each estimator is asked; they are never fed to an estimator.
//!
//! When the estimators are asked, following the paper:
//! - **lock**: the first visitor pose at which the [`LockRule`] holds (the anchor within 60 m,
//!   the visitor moving at 0.5 m/s or more relative to it) and the pass can be placed; d0 is
//!   the body-centre distance of the two poses then, 50.5 m in the paper's geometry.
//! - **start**: the estimator start instant, a lead drawn uniformly in
//!   [`EvalConfig::lead_s`] before the true entry. The draw is a pure function of the pass
//!   (its truth), so it is the same for every method, reproducible per seed, and the same for
//!   a simulation and its log.
//! - **track**: every [`EvalConfig::track_step_ns`] from the lock to the true exit, to show
//!   each prediction converging.

use rand::Rng;
use serde::Serialize;
use std::collections::BTreeMap;

use ultraspot_estimation::{
    EstimatorParams, LockRule, PassEstimator, PassInputs, PassSetup, Prediction, RangeLock,
    Scenario as PassKind, SetupError,
};
use ultraspot_protocol::log::{DeviceMount, GnssFix, LogMeta, LogRecord, Truth};
use ultraspot_protocol::{CommonTime, DeviceId, EstimateMethod, FixKind, Pose, SpotAnnouncement, UavId};

use ultraspot_sim::Scenario;

use crate::network::{self, NetworkConfig};
use crate::noise::stream;
use crate::score::{Score, score, true_width_m};
use crate::simulation::{MASTER_DEVICE, RECEIVER_DEVICE};

/// The estimators every pass is scored with, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's Wi-Wi estimator for the pass's scenario (1 or 2).
    Paper,
    /// The project's own multi-device fusion.
    Fusion,
    /// The prior work's RTK-GNSS extrapolation.
    Rtk,
    /// The same from plain GNSS.
    Gnss,
}

impl Method {
    pub const ALL: [Method; 4] = [Method::Paper, Method::Fusion, Method::Rtk, Method::Gnss];

    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Fusion => "fusion",
            Method::Rtk => "rtk",
            Method::Gnss => "gnss",
        }
    }

    /// The estimator that stands for this method in a pass of `kind`.
    pub fn estimate_method(self, kind: PassKind) -> EstimateMethod {
        match (self, kind) {
            (Method::Paper, PassKind::OwnerHovering) => EstimateMethod::PaperHovering,
            (Method::Paper, PassKind::CounterDirectional) => EstimateMethod::PaperCounterDirectional,
            (Method::Fusion, _) => EstimateMethod::Fusion,
            (Method::Rtk, _) => EstimateMethod::Rtk,
            (Method::Gnss, _) => EstimateMethod::Gnss,
        }
    }
}

/// When and how estimators are asked.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Range of the lead of the start instant before the true entry, s (the paper: 2.2–3.7 s).
    pub lead_s: [f64; 2],
    /// Spacing of the convergence track, ns.
    pub track_step_ns: i64,
    /// When a pass estimator locks: the agent's rule.
    pub lock: LockRule,
    /// The estimators' parameters: the agent's (its defaults, or a scenario's
    /// `[agent.estimation]` through [`EvalConfig::of`]).
    pub estimators: EstimatorParams,
    /// A simulated run's peer poses reach the visitor over this network; `None`: as the
    /// records hold them (a flight log holds what its agent heard).
    pub heard: Option<Heard>,
}

/// The network a simulated run's peer poses cross on their way to each visitor.
#[derive(Debug, Clone, PartialEq)]
pub struct Heard {
    pub network: NetworkConfig,
    /// Seeds the network's draws: the run's seed.
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            lead_s: [2.2, 3.7],
            track_step_ns: 100_000_000,
            lock: LockRule::default(),
            estimators: EstimatorParams::default(),
            heard: None,
        }
    }
}

impl EvalConfig {
    /// As `scenario`'s agents estimate: its start-instant leads, and the lock rule and the
    /// estimators' parameters of its `[agent.estimation]`.
    pub fn of(scenario: &Scenario) -> EvalConfig {
        let estimation = &scenario.agent.estimation;
        EvalConfig {
            lead_s: scenario.estimation.lead_s,
            lock: estimation.lock_rule(),
            estimators: estimation.estimators(),
            ..EvalConfig::default()
        }
    }
}

/// Why the records cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("no `meta` record: the device mounts and λ are unknown")]
    NoMeta,
    #[error(
        "no `truth` record: nothing to score (a visitor's log from `simulate` has its passes; \
         for an agent's own log give them with --truth)"
    )]
    NoTruth,
    #[error("pass of {visitor} through {spot}: {missing}")]
    Missing { visitor: UavId, spot: String, missing: String },
    #[error("pass of {visitor} through {spot}: {source}")]
    Setup { visitor: UavId, spot: String, source: SetupError },
}

/// One method on one pass.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodRun {
    pub method: Method,
    /// The prediction at the start instant; `None` if the method had none then.
    pub at_start: Option<Prediction>,
    /// `at_start` scored against the truth.
    pub score: Option<Score>,
    /// Predictions from the lock to the true exit (instants without one are left out).
    pub track: Vec<Prediction>,
}

/// Every method on one pass.
#[derive(Debug, Clone, PartialEq)]
pub struct PassEvaluation {
    pub truth: Truth,
    pub kind: PassKind,
    pub lock: RangeLock,
    pub start: CommonTime,
    /// s.
    pub lead_s: f64,
    /// Speed of the visitor through the footprint at the true entry, from the RTK poses, m/s.
    pub speed_mps: f64,
    /// m.
    pub true_width_m: f64,
    /// In [`Method::ALL`] order.
    pub methods: Vec<MethodRun>,
}

impl PassEvaluation {
    pub fn method(&self, method: Method) -> Option<&MethodRun> {
        self.methods.iter().find(|m| m.method == method)
    }
}

/// What [`evaluate`] made of a log's passes: those it scored, and those it could not, each
/// with why. One pass that cannot be scored (no lock before the start instant, say, on poses
/// metres off) stops neither the others nor the run, and none is dropped in silence.
#[derive(Debug, Default)]
pub struct Evaluated {
    pub passes: Vec<PassEvaluation>,
    pub unscored: Vec<EvalError>,
}

/// Evaluates every pass that has a `truth` record in `records` (time-ordered). Fails only when
/// the log as a whole cannot be scored (no `meta`, no `truth`).
pub fn evaluate(records: &[LogRecord], config: &EvalConfig) -> Result<Evaluated, EvalError> {
    let meta = records
        .iter()
        .find_map(|r| match r {
            LogRecord::Meta(m) => Some(m),
            _ => None,
        })
        .ok_or(EvalError::NoMeta)?;
    let truths: Vec<&Truth> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Truth(t) => Some(t),
            _ => None,
        })
        .collect();
    if truths.is_empty() {
        return Err(EvalError::NoTruth);
    }
    let mut evaluated = Evaluated::default();
    // Each visitor's view of the records, made once for all of its passes.
    let mut heard: BTreeMap<&UavId, Vec<LogRecord>> = BTreeMap::new();
    for truth in truths {
        let records = match &config.heard {
            Some(h) => heard
                .entry(&truth.uav)
                .or_insert_with(|| network::heard_by(records, &truth.uav, &h.network, h.seed))
                .as_slice(),
            None => records,
        };
        match evaluate_pass(records, meta, truth, config) {
            Ok(pass) => evaluated.passes.push(pass),
            Err(why) => evaluated.unscored.push(why),
        }
    }
    Ok(evaluated)
}

/// The lead of a pass, s: uniform in `range`, keyed by the pass itself.
pub fn lead_s(truth: &Truth, range: [f64; 2]) -> f64 {
    let key = format!("{}/{}/{}", truth.uav.as_str(), truth.spot.owner.as_str(), truth.spot.spot.as_str());
    let u: f64 = stream(truth.entry_time.as_nanos() as u64, &key, "lead").random();
    range[0] + (range[1] - range[0]) * u
}

/// One pass, from `records` as its visitor had them (see [`EvalConfig::heard`]).
fn evaluate_pass(
    records: &[LogRecord],
    meta: &LogMeta,
    truth: &Truth,
    config: &EvalConfig,
) -> Result<PassEvaluation, EvalError> {
    let (visitor, owner) = (&truth.uav, &truth.spot.owner);
    let spot_name = || format!("{}/{}", owner.as_str(), truth.spot.spot.as_str());
    let missing = |what: &str| EvalError::Missing {
        visitor: visitor.clone(),
        spot: spot_name(),
        missing: what.to_owned(),
    };
    let lead_s = lead_s(truth, config.lead_s);
    let start = truth.entry_time - (lead_s * 1e9).round() as i64;
    let pose_at = |uav: &UavId, time: CommonTime| poses(records, uav).take_while(|p| p.time <= time).last();

    let anchor =
        anchor_of(records, visitor, owner).ok_or_else(|| missing("no Wi-Wi reports of the visitor"))?;
    let mounts = mounts(records, meta);
    let mount = |uav: &UavId, device: &str| {
        mounts.iter().find(|d| &d.uav == uav && d.device.as_str() == device).map(|d| d.offset)
    };
    let master = mount(&anchor, MASTER_DEVICE).ok_or_else(|| {
        missing(&format!(
            "no Wi-Wi master of {anchor} in `meta` or its `devices`: where its ranges end is unknown"
        ))
    })?;
    let devices: Vec<DeviceMount> = mounts
        .iter()
        .filter(|d| &d.uav == visitor && ![MASTER_DEVICE, RECEIVER_DEVICE].contains(&d.device.as_str()))
        .cloned()
        .collect();
    let receiver = mount(visitor, RECEIVER_DEVICE).unwrap_or_default();
    let setup =
        lock(records, config, truth, &anchor, start, |visitor_pose, spot, owner_pose, anchor_pose| {
            PassSetup::for_pass(&PassInputs {
                visitor: visitor_pose,
                devices: &devices,
                receiver,
                lambda_m: meta.lambda_m,
                spot,
                owner: owner_pose,
                anchor: anchor_pose,
                master,
                gnss_sigma_m: config.estimators.position.gnss_sigma_m,
            })
        })
        .map_err(|why| match why {
            LockFailure::Never => missing("the lock rule never held before the start instant"),
            LockFailure::Setup(source) => {
                EvalError::Setup { visitor: visitor.clone(), spot: spot_name(), source }
            }
        })?;
    let kind = setup.scenario;
    let speed_mps = match (pose_at(visitor, truth.entry_time), pose_at(owner, truth.entry_time)) {
        (Some(v), Some(o)) => v.velocity.sub(&o.velocity).norm(),
        _ => return Err(missing("no poses at the true entry")),
    };
    let methods = Method::ALL
        .iter()
        .map(|&method| {
            let estimator = setup
                .build(method.estimate_method(kind), &config.estimators)
                .map_err(|source| EvalError::Setup { visitor: visitor.clone(), spot: spot_name(), source })?;
            Ok(run_method(method, estimator, records, setup.lock.time, start, truth, speed_mps, config))
        })
        .collect::<Result<_, EvalError>>()?;
    Ok(PassEvaluation {
        truth: truth.clone(),
        kind,
        lock: setup.lock,
        start,
        lead_s,
        speed_mps,
        true_width_m: true_width_m(truth, speed_mps),
        methods,
    })
}

/// Every antenna mount a log tells: its `meta` record's, then those of the UAVs whose `devices`
/// records (an agent's log holds its peers' as it heard them) `meta` does not list; the first
/// `devices` record of a UAV counts.
pub fn mounts(records: &[LogRecord], meta: &LogMeta) -> Vec<DeviceMount> {
    let mut mounts = meta.devices.clone();
    for record in records {
        let LogRecord::Devices(d) = record else { continue };
        if mounts.iter().any(|m| m.uav == d.uav) {
            continue;
        }
        let mount = |device: DeviceId, offset| DeviceMount { uav: d.uav.clone(), device, offset };
        if let (Some(offset), Ok(id)) = (d.master, DeviceId::new(MASTER_DEVICE)) {
            mounts.push(mount(id, offset));
        }
        mounts.extend(d.slaves.iter().map(|s| mount(s.device.clone(), s.offset)));
    }
    mounts
}

/// The UAV whose master `visitor`'s Wi-Wi reports are locked to, picked as the agent's
/// coordinator picks it from its devices: `owner` when any device is locked to it, else the
/// peer most devices are locked to (each device's peer read from its first report).
pub fn anchor_of(records: &[LogRecord], visitor: &UavId, owner: &UavId) -> Option<UavId> {
    let mut peers: BTreeMap<&DeviceId, &UavId> = BTreeMap::new();
    for record in records {
        if let LogRecord::Wiwi(w) = record
            && &w.uav == visitor
        {
            peers.entry(&w.device).or_insert(&w.peer);
        }
    }
    if peers.values().any(|p| *p == owner) {
        return Some(owner.clone());
    }
    let mut counts: BTreeMap<&UavId, usize> = BTreeMap::new();
    for peer in peers.values() {
        *counts.entry(peer).or_default() += 1;
    }
    counts.into_iter().max_by_key(|(_, n)| *n).map(|(peer, _)| peer.clone())
}

/// Why no pass was locked.
enum LockFailure {
    /// The rule never held (or the pass model could not place the pass yet) before the start.
    Never,
    /// The pass model refused it for a reason waiting does not change.
    Setup(SetupError),
}

/// Walks `records` up to `start` as the agent's coordinator hears them and returns the setup
/// at the first visitor pose at which the lock rule holds and `setup` places the pass, from the
/// latest announcement of the truth's spot and the latest poses of its owner and of `anchor`.
fn lock(
    records: &[LogRecord],
    config: &EvalConfig,
    truth: &Truth,
    anchor: &UavId,
    start: CommonTime,
    setup: impl Fn(&Pose, &SpotAnnouncement, &Pose, &Pose) -> Result<PassSetup, SetupError>,
) -> Result<PassSetup, LockFailure> {
    let (visitor, owner) = (&truth.uav, &truth.spot.owner);
    let mut spot: Option<&SpotAnnouncement> = None;
    let (mut owner_pose, mut anchor_pose): (Option<&Pose>, Option<&Pose>) = (None, None);
    for record in records {
        match record {
            LogRecord::Spot(s) if &s.owner == owner && s.spot == truth.spot.spot => {
                spot = (!s.withdrawn).then_some(s);
            }
            LogRecord::Pose(p) if p.time > start => break,
            LogRecord::Pose(p) if &p.uav == visitor => {
                let (Some(s), Some(o), Some(a)) = (spot, owner_pose, anchor_pose) else { continue };
                if !config.lock.holds(p, a) {
                    continue;
                }
                match setup(p, s, o, a) {
                    Ok(setup) => return Ok(setup),
                    Err(SetupError::MissesSpot | SetupError::PassBehind | SetupError::NoRelativeMotion) => {}
                    Err(e) => return Err(LockFailure::Setup(e)),
                }
            }
            LogRecord::Pose(p) => {
                if &p.uav == owner {
                    owner_pose = Some(p);
                }
                if &p.uav == anchor {
                    anchor_pose = Some(p);
                }
            }
            _ => {}
        }
    }
    Err(LockFailure::Never)
}

/// Feeds `records` up to the true exit to one estimator and asks it at the start instant and
/// along the track.
#[allow(clippy::too_many_arguments)]
fn run_method(
    method: Method,
    mut estimator: Box<dyn PassEstimator + Send>,
    records: &[LogRecord],
    lock: CommonTime,
    start: CommonTime,
    truth: &Truth,
    speed_mps: f64,
    config: &EvalConfig,
) -> MethodRun {
    let end = truth.exit_time;
    let steps = (end.nanos_since(lock) / config.track_step_ns.max(1)).max(0);
    let mut queries: Vec<CommonTime> =
        (0..=steps).map(|k| lock + k * config.track_step_ns).chain([start]).collect();
    queries.sort();
    let mut queries = queries.into_iter().peekable();
    let mut at_start = None;
    let mut track = Vec::new();
    let mut ask = |estimator: &dyn PassEstimator, now: CommonTime| {
        let prediction = estimator.predict(now);
        if now == start {
            at_start = prediction;
        } else if let Some(p) = prediction {
            track.push(p);
        }
    };
    for record in records {
        let Some(time) = record_time(record) else { continue };
        if time > end {
            break;
        }
        while let Some(now) = queries.next_if(|q| *q < time) {
            ask(estimator.as_ref(), now);
        }
        // A sample an estimator does not use (another UAV's, out of order) leaves it as it was.
        let _ = match record {
            LogRecord::Wiwi(w) => estimator.on_wiwi(w),
            LogRecord::Pose(p) => estimator.on_pose(p),
            LogRecord::Gnss(g) => estimator.on_fix(g),
            _ => Ok(()),
        };
    }
    for now in queries {
        ask(estimator.as_ref(), now);
    }
    let score = at_start.map(|p| score(p.entry_time, p.exit_time, truth, speed_mps));
    MethodRun { method, at_start, score, track }
}

/// The instant of a measurement record; `None` for records that are not measurements.
pub fn record_time(record: &LogRecord) -> Option<CommonTime> {
    match record {
        LogRecord::Pose(p) => Some(p.time),
        LogRecord::Gnss(g) => Some(g.time),
        LogRecord::Wiwi(w) => Some(w.time),
        _ => None,
    }
}

/// The poses of `uav`, in time order.
pub fn poses<'a>(records: &'a [LogRecord], uav: &UavId) -> impl Iterator<Item = &'a Pose> {
    let uav = uav.clone();
    records.iter().filter_map(move |r| match r {
        LogRecord::Pose(p) if p.uav == uav => Some(p),
        _ => None,
    })
}

/// The fixes of `uav` of `kind`, in time order.
pub fn fixes<'a>(records: &'a [LogRecord], uav: &UavId, kind: FixKind) -> impl Iterator<Item = &'a GnssFix> {
    let uav = uav.clone();
    records.iter().filter_map(move |r| match r {
        LogRecord::Gnss(g) if g.uav == uav && g.fix == kind => Some(g),
        _ => None,
    })
}
