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
//!
//! ## The pass model shared by all estimators
//! Seen from the owner, the visitor's body centre moves on a straight line that passes the
//! owner at the closest-approach distance `a` ([`PassGeometry::closest_approach_m`]). The
//! *along-track position* ξ is the signed distance along that line from the closest-approach
//! point: negative while approaching. The spot is the interval |ξ| ≤ w_rel around it, where
//! w_rel is [`PassSetup::relative_half_width_m`] (w: the footprint moves with its owner).
//! Entry is the instant ξ = −w_rel, exit ξ = +w_rel.
//!
//! Units: metres, m/s, radians, dBm; instants are [`CommonTime`], spans are `*_ns` integers.

pub mod diversity;
pub mod fusion;
pub mod likelihood;
pub mod paper;
pub mod phase;
pub mod position;
pub mod rssi;

use ultraspot_protocol::log::{DeviceMount, GnssFix};
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Estimate, EstimateMethod, FixKind, IdError, Pose, SpotRef, UavId,
    WIWI_WAVELENGTH_M, WiWiSample,
};

pub use fusion::{FusionConfig, FusionEstimator};
pub use paper::{PaperConfig, PaperEstimator};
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

/// Which of the paper's two flight scenarios a pass is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// Scenario 1: the owner hovers, the visitor flies past.
    OwnerHovering,
    /// Scenario 2: both fly at equal speed in opposite directions.
    CounterDirectional,
}

impl Scenario {
    /// How many times faster than the visitor the along-track gap closes: 1 when the owner
    /// hovers, 2 when both fly at equal speed towards each other.
    pub fn closing_factor(self) -> f64 {
        match self {
            Scenario::OwnerHovering => 1.0,
            Scenario::CounterDirectional => 2.0,
        }
    }
}

/// Geometry of the pass, in the track frame of the visitor (forward along the relative track).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassGeometry {
    /// Horizontal distance of the owner from the visitor's track at closest approach, m; positive
    /// when the owner is on the visitor's left (paper: r = 5 m).
    pub lateral_offset_m: f64,
    /// Owner altitude minus visitor altitude, m (paper: h = 5 m).
    pub height_offset_m: f64,
    /// Spot half-width w along the track, m (paper: 0.9 m).
    pub half_width_m: f64,
}

impl PassGeometry {
    /// The paper's geometry: h = 5 m, r = 5 m, w = 0.9 m.
    pub const PAPER: PassGeometry =
        PassGeometry { lateral_offset_m: 5.0, height_offset_m: 5.0, half_width_m: 0.9 };

    /// Closest-approach ("safety") distance a = √(h² + r²), m.
    pub fn closest_approach_m(&self) -> f64 {
        self.lateral_offset_m.hypot(self.height_offset_m)
    }
}

/// The inter-UAV distance at the space-time lock, the paper's d0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeLock {
    /// When Wi-Wi phase tracking was locked.
    pub time: CommonTime,
    /// Body-centre distance at `time`, m.
    pub distance_m: f64,
}

impl RangeLock {
    /// d0 from RTK fixes of both UAVs as the paper computes it: haversine plus altitude.
    /// The lock instant is the later of the two fixes.
    pub fn from_fixes(owner: &GnssFix, visitor: &GnssFix) -> RangeLock {
        RangeLock {
            time: owner.time.max(visitor.time),
            distance_m: owner.geodetic().distance_m(&visitor.geodetic()),
        }
    }
}

/// How the paper's reference instant s (the start of the speed measurement) is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceInstant {
    /// s is the latest sample at least `lag_ns` before the prediction time t.
    Lag { lag_ns: i64 },
    /// s is the first sample at or after this instant.
    At(CommonTime),
}

/// Everything an estimator must know about one pass, built from plain values.
///
/// A simulator, a log replay and the agent runtime all construct estimators through this
/// struct (see [`PassSetup::build`]); it holds no sensor data.
#[derive(Debug, Clone, PartialEq)]
pub struct PassSetup {
    /// The UAV whose spot is passed (the paper's UAV-A, one Wi-Wi master).
    pub owner: UavId,
    /// The UAV making the prediction (UAV-B, the device mounts below).
    pub visitor: UavId,
    /// Wi-Wi carrier wavelength λ, m.
    pub lambda_m: f64,
    pub geometry: PassGeometry,
    pub scenario: Scenario,
    pub lock: RangeLock,
    /// The visitor's Wi-Wi devices and their antenna offsets from the body centre.
    pub devices: Vec<DeviceMount>,
    /// The owner's Wi-Wi master antenna from its body centre, body frame, m: ranges end there,
    /// poses and fixes at the body centre.
    pub master: BodyVector,
    /// Reference instant s of the paper's speed estimate.
    pub reference: ReferenceInstant,
}

/// Half the side of the paper's square of device mounts, m (a 0.6 m rectangle).
pub const PAPER_MOUNT_HALF_SIDE_M: f64 = 0.3;

impl PassSetup {
    /// The paper's pass: its geometry, λ of Wi-Wi, a 1 s reference lag, and four devices
    /// `wiwi-01`…`wiwi-04` at (±0.3 m, ±0.3 m) in the body frame.
    pub fn paper(
        owner: UavId,
        visitor: UavId,
        scenario: Scenario,
        lock: RangeLock,
    ) -> Result<PassSetup, SetupError> {
        let h = PAPER_MOUNT_HALF_SIDE_M;
        let corners = [(h, h), (h, -h), (-h, -h), (-h, h)];
        let devices = corners
            .iter()
            .enumerate()
            .map(|(i, &(forward, left))| {
                Ok(DeviceMount {
                    uav: visitor.clone(),
                    device: DeviceId::new(format!("wiwi-{:02}", i + 1))?,
                    offset: BodyVector::new(forward, left, 0.0),
                })
            })
            .collect::<Result<Vec<_>, IdError>>()?;
        Ok(PassSetup {
            owner,
            visitor,
            lambda_m: WIWI_WAVELENGTH_M,
            geometry: PassGeometry::PAPER,
            scenario,
            lock,
            devices,
            master: BodyVector::default(),
            reference: ReferenceInstant::Lag { lag_ns: 1_000_000_000 },
        })
    }

    /// Half-width of the spot in the relative frame, m: w in both scenarios. The beam is
    /// carried (gimbal-stabilised) by the owner, so the footprint moves with it and the
    /// visitor is inside while the along-track *gap* is within w, whatever the owner's speed.
    ///
    /// The paper's scenario-2 equations, t = (p_sc ± w)/v_s with p_sc = gap/2, instead put
    /// entry at a gap of 2w (a meeting zone in which each UAV is within w of the meeting
    /// point). [`PaperEstimator`] keeps them as printed; at 2 m/s of closing speed that reading
    /// alone predicts entry 0.45 s early and exit 0.45 s late (the rest of the baseline's
    /// scenario-2 error is its antenna-averaging bias, see `scenarios/README.md`).
    pub fn relative_half_width_m(&self) -> f64 {
        self.geometry.half_width_m
    }

    /// Index of `device` in [`PassSetup::devices`], if the sample belongs to this pass.
    pub fn device_index(&self, sample: &WiWiSample) -> Option<usize> {
        if sample.uav != self.visitor || sample.peer != self.owner {
            return None;
        }
        self.devices.iter().position(|m| m.device == sample.device)
    }

    /// Whether a Wi-Wi estimator takes `sample`: the index of its device when it does, `None`
    /// for samples from before the lock (phase tracking had not started), an error for samples
    /// of another pass or with non-finite values.
    pub fn admit(&self, sample: &WiWiSample) -> Result<Option<usize>, InputError> {
        let index = self.device_index(sample).ok_or(InputError::NotInPass)?;
        if !sample.phase_rad.is_finite() || !sample.rssi_dbm.is_finite() {
            return Err(InputError::Invalid);
        }
        Ok((sample.time >= self.lock.time).then_some(index))
    }

    /// Checks the plain values; every estimator constructor calls it.
    pub fn validate(&self) -> Result<(), SetupError> {
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SetupError::NotPositive { field, value })
            }
        };
        positive("lambda_m", self.lambda_m)?;
        positive("half_width_m", self.geometry.half_width_m)?;
        positive("closest_approach_m", self.geometry.closest_approach_m())?;
        positive("lock.distance_m", self.lock.distance_m)?;
        if self.lock.distance_m < self.geometry.closest_approach_m() {
            return Err(SetupError::LockInsideClosestApproach {
                lock_m: self.lock.distance_m,
                closest_m: self.geometry.closest_approach_m(),
            });
        }
        if let ReferenceInstant::Lag { lag_ns } = self.reference {
            positive("reference lag_ns", lag_ns as f64)?;
        }
        Ok(())
    }

    /// Builds the estimator for `method` with its default configuration.
    pub fn build(&self, method: EstimateMethod) -> Result<Box<dyn PassEstimator + Send>, SetupError> {
        Ok(match method {
            EstimateMethod::PaperHovering | EstimateMethod::PaperCounterDirectional => {
                Box::new(PaperEstimator::new(self, PaperConfig::default())?)
            }
            EstimateMethod::Fusion => Box::new(FusionEstimator::new(self, FusionConfig::default())?),
            EstimateMethod::Rtk => {
                Box::new(PositionEstimator::new(self, FixKind::Rtk, PositionConfig::default())?)
            }
            EstimateMethod::Gnss => {
                Box::new(PositionEstimator::new(self, FixKind::Gnss, PositionConfig::default())?)
            }
            other => return Err(SetupError::UnsupportedMethod(other)),
        })
    }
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
    /// Entry and exit where ξ = ∓`half_width_m`, with σ by first-order propagation of the
    /// covariance, stamped `now` (the state is extrapolated there for `distance_m`). `None`
    /// when not closing in.
    pub fn prediction(
        &self,
        now: CommonTime,
        half_width_m: f64,
        closest_approach_m: f64,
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
        let (entry_time, entry_sigma_ns) = crossing(-half_width_m);
        let (exit_time, exit_sigma_ns) = crossing(half_width_m);
        Some(Prediction {
            time: now,
            entry_time,
            exit_time,
            entry_sigma_ns,
            exit_sigma_ns,
            distance_m: (x + v * now.secs_since(self.time)).hypot(closest_approach_m),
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
    use ultraspot_protocol::{Enu, Geodetic, SpotId};

    fn setup() -> PassSetup {
        let lock = RangeLock { time: CommonTime::from_nanos(5), distance_m: 50.5 };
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
        let counter = PassSetup { scenario: Scenario::CounterDirectional, ..setup.clone() };
        assert_eq!(counter.relative_half_width_m(), 0.9, "the footprint moves with its owner");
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
        let p = state.prediction(CommonTime::from_nanos(0), 0.9, 7.0, EstimateMethod::Fusion).unwrap();
        assert_eq!(p.entry_time, CommonTime::from_nanos(10_000_000_000));
        assert_eq!(p.exit_time, CommonTime::from_nanos(11_800_000_000));
        assert!((p.entry_sigma_ns as f64 / 1e9 - 0.02f64.sqrt()).abs() < 1e-6);
        let spot = SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() };
        let estimate = p.to_estimate(UavId::new("b").unwrap(), spot);
        assert_eq!((estimate.entry_time, estimate.method), (p.entry_time, EstimateMethod::Fusion));
        let receding = AlongTrackState { speed_mps: -1.0, ..state };
        assert_eq!(receding.prediction(CommonTime::EPOCH, 0.9, 7.0, EstimateMethod::Fusion), None);
    }
}
