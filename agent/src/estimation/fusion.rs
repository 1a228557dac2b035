//! The project's own estimator: one filter over all four devices and the pose.
//!
//! Where the paper's method breaks (SPEC §3) and what this does instead:
//! - *Aliasing and slips after gaps*: each device has a [`RobustUnwrapper`] whose whole-
//!   wavelength choice is steered by the filter's prediction of that device's range, which the
//!   other devices and the pose keep sharp while this one is shadowed. A device whose window is
//!   still wider than λ stays [`PhaseRange::Ambiguous`] and contributes nothing.
//! - *Ill-conditioning near closest approach*: the state is the along-track position ξ and
//!   speed v of a constant-velocity pass, filtered over the whole approach, so the speed does
//!   not come from two ranges close to the spot where dd/dξ → 0.
//! - *Body offsets*: every device's range is modelled from its own antenna position,
//!   d_i = √((ξ + o_i)² + (r − l_i)² + (h − u_i)²), with (o_i, l_i, u_i) its offset in the
//!   track frame (along, left, up), rotated by the attitude when a pose is known.
//!
//! The filter is an extended Kalman filter on x = [ξ (m), v (m/s)] with white-acceleration
//! process noise; range updates are gated so one bad sample cannot pull the track.

use ultraspot_protocol::{
    BodyVector, CommonTime, Enu, EstimateMethod, FixKind, Pose, Quaternion, WiWiSample,
};

use super::diversity::{DeviceQuality, DiversityConfig};
use super::phase::{PhaseRange, RangePrior, RobustUnwrapper, UnwrapConfig};
use super::{AlongTrackState, InputError, PassEstimator, PassSetup, Prediction, SetupError};

/// Tuning of the fusion filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionConfig {
    pub unwrap: UnwrapConfig,
    pub diversity: DiversityConfig,
    /// One σ of a device range, including model error, m.
    pub range_sigma_m: f64,
    /// Spectral density of the along-track acceleration (wind, control), m/s²/√Hz.
    pub accel_noise: f64,
    /// One σ of the lock distance d0 (RTK), m.
    pub lock_sigma_m: f64,
    /// Speed assumed at the lock before any measurement, m/s, and its σ.
    pub initial_speed_mps: f64,
    pub initial_speed_sigma_mps: f64,
    /// One σ of a speed taken from an RTK pose, m/s; plain GNSS and dead reckoning get 4×.
    pub rtk_speed_sigma_mps: f64,
    /// Range innovations beyond this many σ are rejected.
    pub gate_sigmas: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            unwrap: UnwrapConfig::default(),
            diversity: DiversityConfig::default(),
            range_sigma_m: 0.01,
            accel_noise: 0.05,
            lock_sigma_m: 0.03,
            initial_speed_mps: 1.0,
            initial_speed_sigma_mps: 3.0,
            rtk_speed_sigma_mps: 0.05,
            gate_sigmas: 4.0,
        }
    }
}

/// An antenna's offset in the track frame, m.
#[derive(Debug, Clone, Copy)]
struct TrackOffset {
    along_m: f64,
    /// Squared distance of the antenna from the owner across the track, m².
    cross_sq_m2: f64,
}

#[derive(Debug, Clone)]
struct Device {
    mount: BodyVector,
    offset: TrackOffset,
    unwrapper: Option<RobustUnwrapper>,
    quality: DeviceQuality,
}

/// The fusion estimator (method [`EstimateMethod::Fusion`]).
#[derive(Debug, Clone)]
pub struct FusionEstimator {
    setup: PassSetup,
    config: FusionConfig,
    state: AlongTrackState,
    devices: Vec<Device>,
    attitude: Quaternion,
    owner_velocity: Option<Enu>,
    rejected_ranges: u64,
}

impl FusionEstimator {
    pub fn new(setup: &PassSetup, config: FusionConfig) -> Result<Self, SetupError> {
        setup.validate()?;
        if setup.devices.is_empty() {
            return Err(SetupError::NoDevices);
        }
        let d0 = setup.lock.distance_m;
        let along_m = super::paper::along_track_m(d0, setup.geometry.closest_approach_m()).max(1e-3);
        // The pass is ahead at the lock: ξ0 < 0. σ(ξ0) = σ(d0)·d0/|ξ0| (dd/dξ = ξ/d).
        let position_sigma = config.lock_sigma_m * d0 / along_m;
        let state = AlongTrackState {
            time: setup.lock.time,
            position_m: -along_m,
            speed_mps: config.initial_speed_mps,
            covariance: [[position_sigma.powi(2), 0.0], [0.0, config.initial_speed_sigma_mps.powi(2)]],
        };
        let mut estimator = Self {
            setup: setup.clone(),
            config,
            state,
            devices: setup
                .devices
                .iter()
                .map(|m| Device {
                    mount: m.offset,
                    offset: TrackOffset { along_m: 0.0, cross_sq_m2: 0.0 },
                    unwrapper: None,
                    quality: DeviceQuality::new(config.diversity),
                })
                .collect(),
            attitude: Quaternion::IDENTITY,
            owner_velocity: None,
            rejected_ranges: 0,
        };
        // Until a pose says otherwise the body flies forward along the track, level.
        estimator.update_offsets(Enu::new(1.0, 0.0, 0.0));
        Ok(estimator)
    }

    /// Current filter state (for plots and reports).
    pub fn state(&self) -> &AlongTrackState {
        &self.state
    }

    /// Range samples rejected by the innovation gate so far.
    pub fn rejected_ranges(&self) -> u64 {
        self.rejected_ranges
    }

    /// Projects the antenna offsets on the track frame whose forward axis is `track_forward`
    /// (ENU, horizontal) with the current attitude.
    fn update_offsets(&mut self, track_forward: Enu) {
        let left = Enu::new(-track_forward.north, track_forward.east, 0.0);
        let (r, h) = (self.setup.geometry.lateral_offset_m, self.setup.geometry.height_offset_m);
        for device in &mut self.devices {
            let enu = self.attitude.rotate(&device.mount);
            let (l, u) = (enu.dot(&left), enu.up);
            device.offset = TrackOffset {
                along_m: enu.dot(&track_forward),
                cross_sq_m2: (r - l).powi(2) + (h - u).powi(2),
            };
        }
    }

    /// Moves the state to `time` (constant velocity, white-acceleration noise).
    fn advance(&mut self, time: CommonTime) -> Result<(), InputError> {
        let dt = time.secs_since(self.state.time);
        if dt < 0.0 {
            return Err(InputError::OutOfOrder);
        }
        let s = &mut self.state;
        let p = s.covariance;
        let q = self.config.accel_noise.powi(2);
        s.position_m += s.speed_mps * dt;
        s.covariance = [
            [
                p[0][0] + 2.0 * dt * p[0][1] + dt * dt * p[1][1] + q * dt.powi(3) / 3.0,
                p[0][1] + dt * p[1][1] + q * dt * dt / 2.0,
            ],
            [0.0, p[1][1] + q * dt],
        ];
        s.covariance[1][0] = s.covariance[0][1];
        s.time = time;
        Ok(())
    }

    /// Predicted range of a device (m) and its gradient dd/dξ.
    fn device_range(&self, offset: TrackOffset) -> (f64, f64) {
        let along = self.state.position_m + offset.along_m;
        let range = (along * along + offset.cross_sq_m2).sqrt();
        (range, along / range.max(1e-9))
    }

    /// Scalar Kalman update with measurement gradient `h` = [h0, h1], innovation `y` and
    /// variance `r`; returns false (no update) when gated out.
    fn update(&mut self, h: [f64; 2], y: f64, r: f64, gate: bool) -> bool {
        let p = self.state.covariance;
        let ph = [p[0][0] * h[0] + p[0][1] * h[1], p[1][0] * h[0] + p[1][1] * h[1]];
        let s = h[0] * ph[0] + h[1] * ph[1] + r;
        if s.is_nan() || s <= 0.0 || (gate && y * y > self.config.gate_sigmas.powi(2) * s) {
            return false;
        }
        let k = [ph[0] / s, ph[1] / s];
        self.state.position_m += k[0] * y;
        self.state.speed_mps += k[1] * y;
        for (i, row) in self.state.covariance.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell -= k[i] * ph[j];
            }
        }
        true
    }
}

impl PassEstimator for FusionEstimator {
    fn method(&self) -> EstimateMethod {
        EstimateMethod::Fusion
    }

    fn on_wiwi(&mut self, sample: &WiWiSample) -> Result<(), InputError> {
        let index = self.setup.device_index(sample).ok_or(InputError::NotInPass)?;
        if !sample.phase_rad.is_finite() || !sample.rssi_dbm.is_finite() {
            return Err(InputError::Invalid);
        }
        if sample.time < self.setup.lock.time {
            return Ok(());
        }
        self.advance(sample.time)?;
        let (predicted_m, gradient) = self.device_range(self.devices[index].offset);
        let prior_sigma =
            (gradient * gradient * self.state.covariance[0][0]).sqrt() + self.config.range_sigma_m;
        let device = &mut self.devices[index];
        let Some(unwrapper) = device.unwrapper.as_mut() else {
            // The first report anchors the device's phase at the range the filter expects.
            device.unwrapper = Some(RobustUnwrapper::new(
                self.config.unwrap,
                self.setup.lambda_m,
                sample.time,
                predicted_m,
                sample.phase_rad,
            ));
            device.quality.observe(sample.seq, sample.time, sample.rssi_dbm, false);
            return Ok(());
        };
        let prior = RangePrior { range_m: predicted_m, sigma_m: prior_sigma };
        let reading = unwrapper.push(sample.time, sample.phase_rad, Some(prior));
        let jumped = matches!(reading, PhaseRange::Resolved { jumped: true, .. });
        device.quality.observe(sample.seq, sample.time, sample.rssi_dbm, jumped);
        if let PhaseRange::Resolved { range_m, .. } = reading {
            let weight = device.quality.score(sample.time).max(0.1);
            let r = self.config.range_sigma_m.powi(2) / weight;
            if !self.update([gradient, 0.0], range_m - predicted_m, r, true) {
                self.rejected_ranges += 1;
            }
        }
        Ok(())
    }

    fn on_pose(&mut self, pose: &Pose) -> Result<(), InputError> {
        if !pose.velocity.is_finite() || !pose.position.is_finite() {
            return Err(InputError::Invalid);
        }
        if pose.uav == self.setup.owner {
            self.owner_velocity = Some(pose.velocity);
            return Ok(());
        }
        if pose.uav != self.setup.visitor {
            return Err(InputError::NotInPass);
        }
        if pose.time < self.setup.lock.time {
            return Ok(());
        }
        self.advance(pose.time)?;
        self.attitude = pose.orientation;
        // Without the owner's velocity, scenario 2's equal-speed assumption gives the closing speed.
        let relative = match self.owner_velocity {
            Some(owner) => pose.velocity.sub(&owner),
            None => pose.velocity.scale(self.setup.scenario.closing_factor()),
        };
        let horizontal = Enu::new(relative.east, relative.north, 0.0);
        let speed = relative.norm();
        if horizontal.norm() > 0.2 {
            self.update_offsets(horizontal.scale(1.0 / horizontal.norm()));
        }
        let sigma = match pose.fix {
            FixKind::Rtk => self.config.rtk_speed_sigma_mps,
            FixKind::Gnss | FixKind::None => 4.0 * self.config.rtk_speed_sigma_mps,
        };
        let _ = self.update([0.0, 1.0], speed - self.state.speed_mps, sigma * sigma, false);
        Ok(())
    }

    fn predict(&self, now: CommonTime) -> Option<Prediction> {
        // Nothing but the prior before the first range update.
        self.devices.iter().any(|d| d.unwrapper.is_some()).then_some(())?;
        self.state.prediction(
            now,
            self.setup.relative_half_width_m(),
            self.setup.geometry.closest_approach_m(),
            EstimateMethod::Fusion,
        )
    }
}
