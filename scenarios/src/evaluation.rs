//! Evaluating every estimator on every spot pass of one record stream.
//!
//! The input is a time-ordered slice of log records — a simulation's or a log's, it makes no
//! difference, which is why a log written and read back scores exactly like the run that wrote
//! it. Every estimator is set up from what a visitor's agent would know (the `meta` device
//! mounts, the spot announcement, RTK fixes at the lock, the poses) and is fed the same records.
//! Only the `truth` records say which passes there are and when each estimator is asked; they
//! are never fed to an estimator.
//!
//! When the estimators are asked, following the paper:
//! - **lock**: the instant the visitor leaves its hover (its first pose faster than
//!   [`EvalConfig::departure_speed_mps`]); d0 comes from the latest RTK fixes of both UAVs
//!   then, which in the paper's geometry is its d0 = 50.5 m.
//! - **start**: the estimator start instant, a lead drawn uniformly in
//!   [`EvalConfig::lead_s`] before the true entry. The draw is a pure function of the pass
//!   (its truth), so it is the same for every method, reproducible per seed, and the same for
//!   a simulation and its log.
//! - **track**: every [`EvalConfig::track_step_ns`] from the lock to the true exit, to show
//!   each prediction converging.

use rand::Rng;
use serde::Serialize;
use ultraspot_agent::estimation::{
    PassEstimator, PassGeometry, PassSetup, Prediction, RangeLock, ReferenceInstant, Scenario as PassKind,
    SetupError,
};
use ultraspot_protocol::log::{DeviceMount, GnssFix, LogMeta, LogRecord, Truth};
use ultraspot_protocol::{
    BodyVector, CommonTime, Enu, EstimateMethod, FixKind, Pose, SpotAnnouncement, UavId,
};

use crate::noise::stream;
use crate::score::{Score, score, true_width_m};
use crate::simulation::MASTER_DEVICE;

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
    /// A visitor pose faster than this ends the hover and locks the phase, m/s.
    pub departure_speed_mps: f64,
    /// An owner faster than this at the start makes the pass scenario 2, m/s.
    pub moving_owner_mps: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            lead_s: [2.2, 3.7],
            track_step_ns: 100_000_000,
            departure_speed_mps: 0.3,
            moving_owner_mps: 0.3,
        }
    }
}

/// Why the records cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("no `meta` record: the device mounts and λ are unknown")]
    NoMeta,
    #[error("no `truth` record: nothing to score (only a visitor's log has its passes)")]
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

/// Evaluates every pass that has a `truth` record in `records` (time-ordered).
pub fn evaluate(records: &[LogRecord], config: &EvalConfig) -> Result<Vec<PassEvaluation>, EvalError> {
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
    truths.into_iter().map(|truth| evaluate_pass(records, meta, truth, config)).collect()
}

/// The lead of a pass, s: uniform in `range`, keyed by the pass itself.
pub fn lead_s(truth: &Truth, range: [f64; 2]) -> f64 {
    let key = format!("{}/{}/{}", truth.uav.as_str(), truth.spot.owner.as_str(), truth.spot.spot.as_str());
    let u: f64 = stream(truth.entry_time.as_nanos() as u64, &key, "lead").random();
    range[0] + (range[1] - range[0]) * u
}

fn evaluate_pass(
    records: &[LogRecord],
    meta: &LogMeta,
    truth: &Truth,
    config: &EvalConfig,
) -> Result<PassEvaluation, EvalError> {
    let (visitor, owner) = (&truth.uav, &truth.spot.owner);
    let missing = |what: &str| EvalError::Missing {
        visitor: visitor.clone(),
        spot: format!("{}/{}", owner.as_str(), truth.spot.spot.as_str()),
        missing: what.to_owned(),
    };
    let lead_s = lead_s(truth, config.lead_s);
    let start = truth.entry_time - (lead_s * 1e9).round() as i64;

    let pose_at = |uav: &UavId, time: CommonTime| poses(records, uav).take_while(|p| p.time <= time).last();
    let departure = poses(records, visitor)
        .take_while(|p| p.time <= start)
        .find(|p| p.velocity.norm() > config.departure_speed_mps)
        .ok_or_else(|| missing("no visitor pose in motion before the start instant"))?
        .time;
    let rtk_at = |uav: &UavId| {
        let rtk = || fixes(records, uav, FixKind::Rtk);
        rtk().take_while(|g| g.time <= departure).last().or_else(|| rtk().next())
    };
    let lock = match (rtk_at(owner), rtk_at(visitor)) {
        (Some(o), Some(v)) => RangeLock::from_fixes(o, v),
        _ => return Err(missing("no RTK fixes of both UAVs for d0")),
    };
    let (Some(visitor_pose), Some(owner_pose)) = (pose_at(visitor, start), pose_at(owner, start)) else {
        return Err(missing("no poses of both UAVs before the start instant"));
    };
    // Announcements carry no emission time: the ones heard before the start are those before
    // the first measurement after it.
    let heard =
        records.iter().position(|r| record_time(r).is_some_and(|t| t > start)).unwrap_or(records.len());
    let spot = records[..heard]
        .iter()
        .rev()
        .find_map(|r| match r {
            LogRecord::Spot(s) if &s.owner == owner && s.spot == truth.spot.spot && !s.withdrawn => Some(s),
            _ => None,
        })
        .ok_or_else(|| missing("no announcement of the spot before the start instant"))?;
    let kind = if owner_pose.velocity.norm() > config.moving_owner_mps {
        PassKind::CounterDirectional
    } else {
        PassKind::OwnerHovering
    };
    let master = meta.devices.iter().find(|d| &d.uav == owner && d.device.as_str() == MASTER_DEVICE);
    let master_offset = master.map_or(Enu::ZERO, |m| owner_pose.orientation.rotate(&m.offset));
    let geometry = pass_geometry(spot, master_offset, visitor_pose, owner_pose)
        .ok_or_else(|| missing("no relative motion"))?;
    let devices: Vec<DeviceMount> = meta
        .devices
        .iter()
        .filter(|d| &d.uav == visitor && d.device.as_str() != MASTER_DEVICE)
        .cloned()
        .collect();
    let setup = PassSetup {
        owner: owner.clone(),
        visitor: visitor.clone(),
        lambda_m: meta.lambda_m,
        geometry,
        scenario: kind,
        lock,
        devices,
        master: master.map_or_else(BodyVector::default, |m| m.offset),
        // The paper's v_s from the ranges 1 s apart.
        reference: ReferenceInstant::Lag { lag_ns: 1_000_000_000 },
    };
    let speed_mps = match (pose_at(visitor, truth.entry_time), pose_at(owner, truth.entry_time)) {
        (Some(v), Some(o)) => v.velocity.sub(&o.velocity).norm(),
        _ => return Err(missing("no poses at the true entry")),
    };
    let methods = Method::ALL
        .iter()
        .map(|&method| {
            let estimator = setup.build(method.estimate_method(kind)).map_err(|source| EvalError::Setup {
                visitor: visitor.clone(),
                spot: format!("{}/{}", owner.as_str(), truth.spot.spot.as_str()),
                source,
            })?;
            Ok(run_method(method, estimator, records, lock.time, start, truth, speed_mps, config))
        })
        .collect::<Result<_, EvalError>>()?;
    Ok(PassEvaluation {
        truth: truth.clone(),
        kind,
        lock,
        start,
        lead_s,
        speed_mps,
        true_width_m: true_width_m(truth, speed_mps),
        methods,
    })
}

/// The pass geometry an agent knows at the start: the owner's Wi-Wi master (`master_offset`
/// from the transmitter, m, ENU) relative to the visitor's body centre when that is at the spot
/// centre, in the track frame of the relative velocity. Ranges are measured to the master, so
/// its mount belongs in a, as the slaves' mounts belong in the fusion's model (0.1 m of height
/// is 0.12 s of entry time 3 s before the spot). `None` without relative motion.
fn pass_geometry(
    spot: &SpotAnnouncement,
    master_offset: Enu,
    visitor: &Pose,
    owner: &Pose,
) -> Option<PassGeometry> {
    let relative = visitor.velocity.sub(&owner.velocity);
    let horizontal = Enu::new(relative.east, relative.north, 0.0);
    let speed = horizontal.norm();
    if speed <= 0.0 {
        return None;
    }
    let forward = horizontal.scale(1.0 / speed);
    let left = Enu::new(-forward.north, forward.east, 0.0);
    // The visitor crosses the spot centre: there the owner (at the transmitter) is −(centre −
    // transmitter) from it.
    let owner_from_visitor = spot.beam_origin.add(&master_offset).sub(&spot.centre);
    Some(PassGeometry {
        lateral_offset_m: owner_from_visitor.dot(&left),
        height_offset_m: owner_from_visitor.up,
        half_width_m: spot.half_width_m,
    })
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
            LogRecord::Meta(_) | LogRecord::Spot(_) | LogRecord::Truth(_) => Ok(()),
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
        LogRecord::Meta(_) | LogRecord::Spot(_) | LogRecord::Truth(_) => None,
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
