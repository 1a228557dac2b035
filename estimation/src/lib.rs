//! # ultraspot-estimation
//!
//! Spot-pass estimation: when will the visitor enter and leave the owner's ultra-spot?
//!
//! Everything here is sans-I/O: plain structs fed with samples, time always an argument, no
//! clock reads, no async. Every estimator is built from one [`PassSetup`] and implements
//! [`PassEstimator`], so a report runner can feed the same samples to all of them and compare
//! their [`Prediction`]s side by side.
//!
//! ```text
//!  WiWiSample ─┐                     ┌─ PaperEstimator     (paper §III, as printed)
//!  Pose ───────┼─► PassEstimator ────┼─ FusionEstimator    (this project: 4 devices + pose)
//!  GnssFix ────┘   predict(now)      └─ PositionEstimator  (prior work: RTK / GNSS fixes)
//! ```
//!
//! Building blocks, usable on their own:
//! - [`phase`]: phase → range, the paper's continuity unwrapper and a robust one for lossy links.
//! - [`paper`]: the paper's scenario 1 and 2 equations and the baseline built on them.
//! - [`rssi`]: RSSI proximity, footprint matching and exit detection.
//! - [`diversity`]: per-device link quality and device selection / weighting.
//! - [`likelihood`]: likelihood-ratio spot detection (the paper's four cases).
//! - [`fusion`]: the project's own estimator.
//! - [`position`]: position-fix extrapolation, the prior-work baseline.
//! - [`spread`]: how far a track strays from straight lines per horizon: the fusion's σ.
//!
//! ## The pass model shared by all estimators
//! Seen from the anchor (the UAV whose Wi-Wi master the visitor's devices are locked to,
//! usually the spot's owner), the visitor's body centre moves on a straight line. The
//! *along-track position* ξ is the signed distance along that line from the spot centre:
//! negative while approaching. Entry and exit are the instants ξ reaches
//! [`PassGeometry::entry_along_m`] and [`PassGeometry::exit_along_m`], where the visitor's
//! receiver crosses the footprint (−w and +w in the paper's geometry). [`pass`] holds the model
//! and the one constructor, [`PassSetup::for_pass`], that the agent and the evaluator share.
//!
//! Units: metres, m/s, radians, dBm; instants are [`CommonTime`], spans are `*_ns` integers.

pub mod diversity;
pub mod fusion;
pub mod likelihood;
pub mod paper;
pub mod pass;
pub mod phase;
pub mod position;
pub mod rssi;
pub mod spread;

use ultraspot_protocol::log::GnssFix;
use ultraspot_protocol::{CommonTime, Estimate, EstimateMethod, IdError, Pose, SpotRef, UavId, WiWiSample};

pub use fusion::{FusionConfig, FusionEstimator};
pub use paper::{PaperConfig, PaperEstimator};
pub use pass::{
    EstimatorParams, HOVER_SPEED_MPS, LockRule, PAPER_MOUNT_HALF_SIDE_M, PLACEMENT_SIGMAS, PassGeometry,
    PassInputs, PassSetup, RangeLock, ReferenceInstant, Scenario, SpotModel, TrackFrame, placement_sigma_m,
};
pub use position::{PositionConfig, PositionEstimator};

/// Errors of estimator construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("{field} must be finite and positive, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("the lock distance {lock_m} m is shorter than the closest-approach distance {closest_m} m")]
    LockInsideClosestApproach { lock_m: f64, closest_m: f64 },
    #[error("a Wi-Wi estimator needs at least one device mount on the visitor")]
    NoDevices,
    #[error("{count} device mounts, but a fusion filter fuses at most {max}")]
    TooManyDevices { count: usize, max: usize },
    #[error("a position baseline needs RTK or GNSS fixes, not FixKind::None")]
    NotAFixSource,
    #[error("the setup cannot build an estimator of method {0:?}")]
    UnsupportedMethod(EstimateMethod),
    #[error("the visitor does not move relative to the anchor: no track to predict along")]
    NoRelativeMotion,
    #[error("the visitor's track misses the spot's footprint")]
    MissesSpot,
    #[error("the visitor has already left the spot")]
    PassBehind,
    #[error(transparent)]
    Id(#[from] IdError),
}

/// Why an input sample was not used. Estimators stay consistent after any of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("sample from a device or UAV this estimator was not set up for")]
    NotInPass,
    #[error("sample is older than one already used")]
    OutOfOrder,
    #[error("sample has a non-finite or out-of-range value")]
    Invalid,
}

/// A prediction of one spot pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// When the prediction was made.
    pub time: CommonTime,
    pub entry_time: CommonTime,
    pub exit_time: CommonTime,
    /// One standard deviation of `entry_time`, ns.
    pub entry_sigma_ns: i64,
    /// One standard deviation of `exit_time`, ns.
    pub exit_sigma_ns: i64,
    /// Estimated body-centre distance from the visitor to the owner at `time`, m.
    pub distance_m: f64,
    pub method: EstimateMethod,
}

impl Prediction {
    /// The wire message published on `swarm/<uav>/estimate/<spot>`.
    pub fn to_estimate(&self, uav: UavId, spot: SpotRef) -> Estimate {
        Estimate {
            uav,
            spot,
            method: self.method,
            time: self.time,
            entry_time: self.entry_time,
            exit_time: self.exit_time,
            entry_sigma_ns: self.entry_sigma_ns,
            exit_sigma_ns: self.exit_sigma_ns,
            distance_m: self.distance_m,
        }
    }
}

/// The one interface of every pass estimator.
///
/// Feed samples in time order as they arrive (any interleaving of the three kinds); ask for a
/// prediction whenever one is needed. Inputs an estimator does not use are accepted and
/// ignored, so a runner can feed everything to everyone.
pub trait PassEstimator {
    /// Which method this is (also stamped on every [`Prediction`]).
    fn method(&self) -> EstimateMethod;

    /// One Wi-Wi report of one of the visitor's devices.
    fn on_wiwi(&mut self, _sample: &WiWiSample) -> Result<(), InputError> {
        Ok(())
    }

    /// A pose of the visitor or the owner.
    fn on_pose(&mut self, _pose: &Pose) -> Result<(), InputError> {
        Ok(())
    }

    /// A satellite fix of the visitor or the owner.
    fn on_fix(&mut self, _fix: &GnssFix) -> Result<(), InputError> {
        Ok(())
    }

    /// The prediction at `now` from the samples so far; `None` until there is enough data, or
    /// when the data says the visitor is not approaching.
    #[must_use]
    fn predict(&self, now: CommonTime) -> Option<Prediction>;
}

/// The state of a constant-velocity pass at some instant, with its 2×2 covariance: the common
/// output of the filters, from which entry and exit times follow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlongTrackState {
    pub time: CommonTime,
    /// Along-track position ξ of the body centre, m (negative before closest approach).
    pub position_m: f64,
    /// Along-track closing speed dξ/dt, m/s.
    pub speed_mps: f64,
    /// Covariance of (position, speed): [[m², m²/s], [m²/s, m²/s²]].
    pub covariance: [[f64; 2]; 2],
}

impl AlongTrackState {
    /// Entry and exit where ξ reaches `entry_m` and `exit_m`, with σ by first-order
    /// propagation of the covariance, stamped `now`; `distance_m` is the estimated distance to
    /// the anchor's master then, m. `None` when not closing in.
    pub fn prediction(
        &self,
        now: CommonTime,
        (entry_m, exit_m): (f64, f64),
        distance_m: f64,
        method: EstimateMethod,
    ) -> Option<Prediction> {
        let (x, v) = (self.position_m, self.speed_mps);
        if v.is_nan() || v <= 0.0 || !x.is_finite() {
            return None;
        }
        let crossing = |target: f64| {
            let duration_s = (target - x) / v;
            // ∂τ/∂ξ = −1/v, ∂τ/∂v = −τ/v.
            let j = [-1.0 / v, -duration_s / v];
            let p = &self.covariance;
            let var = j[0] * j[0] * p[0][0] + 2.0 * j[0] * j[1] * p[0][1] + j[1] * j[1] * p[1][1];
            (self.time + secs_to_nanos(duration_s), secs_to_nanos(var.max(0.0).sqrt()))
        };
        let (entry_time, entry_sigma_ns) = crossing(entry_m);
        let (exit_time, exit_sigma_ns) = crossing(exit_m);
        Some(Prediction {
            time: now,
            entry_time,
            exit_time,
            entry_sigma_ns,
            exit_sigma_ns,
            distance_m,
            method,
        })
    }
}

/// Seconds to nanoseconds, saturating (a speed near zero gives durations beyond i64).
pub(crate) fn secs_to_nanos(secs: f64) -> i64 {
    (secs * 1e9).round().clamp(i64::MIN as f64, i64::MAX as f64) as i64
}

#[cfg(test)]
mod tests {
    use super::*;
    use ultraspot_protocol::log::GnssFix;
    use ultraspot_protocol::{Enu, FixKind, Geodetic, SpotId};

    fn setup() -> PassSetup {
        let lock = RangeLock {
            time: CommonTime::from_nanos(5),
            distance_m: 50.5,
            rate_mps: 0.0,
            fix: ultraspot_protocol::FixKind::Rtk,
        };
        PassSetup::paper(UavId::new("a").unwrap(), UavId::new("b").unwrap(), Scenario::OwnerHovering, lock)
            .unwrap()
    }

    #[test]
    fn d0_from_two_rtk_fixes_is_haversine_plus_altitude() {
        // 50 m east and 5 m up: d0 = √(50² + 5²) = 50.249 m, locked at the later fix.
        let origin = Geodetic::new(35.0, 139.0, 10.0);
        let other = Geodetic::from_enu(&Enu::new(50.0, 0.0, 5.0), &origin);
        let fix = |g: Geodetic, t: i64| GnssFix {
            uav: UavId::new("a").unwrap(),
            time: CommonTime::from_nanos(t),
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_m: g.alt_m,
            fix: FixKind::Rtk,
        };
        let lock = RangeLock::from_fixes(&fix(origin, 10), &fix(other, 20));
        assert!((lock.distance_m - 50.249).abs() < 1e-3, "{lock:?}");
        assert_eq!(lock.time, CommonTime::from_nanos(20));
    }

    #[test]
    fn paper_setup_has_its_geometry_and_a_0_6_m_square_of_mounts() {
        let setup = setup();
        assert!((setup.geometry.closest_approach_m() - 50f64.sqrt()).abs() < 1e-12);
        assert_eq!(setup.devices.len(), 4);
        assert!(setup.devices.iter().all(|m| m.offset.forward.abs() == 0.3 && m.offset.left.abs() == 0.3));
        assert_eq!((setup.geometry.entry_along_m, setup.geometry.exit_along_m), (-0.9, 0.9));
        let inside = PassSetup { lock: RangeLock { distance_m: 5.0, ..setup.lock }, ..setup };
        assert!(matches!(inside.validate(), Err(SetupError::LockInsideClosestApproach { .. })));
    }

    #[test]
    fn crossing_times_and_sigma_from_the_along_track_state() {
        // ξ = −10.9 m at 1 m/s: entry at +10 s, exit at +11.8 s. σ(ξ) = 0.1 m, σ(v) = 0.01 m/s
        // independent: σ(entry)² = 0.1² + (10·0.01)² → 0.1414 s.
        let state = AlongTrackState {
            time: CommonTime::from_nanos(0),
            position_m: -10.9,
            speed_mps: 1.0,
            covariance: [[0.01, 0.0], [0.0, 1e-4]],
        };
        let p =
            state.prediction(CommonTime::from_nanos(0), (-0.9, 0.9), 7.0, EstimateMethod::Fusion).unwrap();
        assert_eq!(p.entry_time, CommonTime::from_nanos(10_000_000_000));
        assert_eq!(p.exit_time, CommonTime::from_nanos(11_800_000_000));
        assert!((p.entry_sigma_ns as f64 / 1e9 - 0.02f64.sqrt()).abs() < 1e-6);
        let spot = SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() };
        let estimate = p.to_estimate(UavId::new("b").unwrap(), spot);
        assert_eq!((estimate.entry_time, estimate.method), (p.entry_time, EstimateMethod::Fusion));
        let receding = AlongTrackState { speed_mps: -1.0, ..state };
        assert_eq!(receding.prediction(CommonTime::EPOCH, (-0.9, 0.9), 7.0, EstimateMethod::Fusion), None);
    }
}
