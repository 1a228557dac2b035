//! The project's own estimator: one filter over all four devices and both UAVs' poses.
//!
//! Where the paper's method breaks (SPEC §3) and what this does instead:
//! - *Aliasing and slips after gaps*: each device has a [`RobustUnwrapper`] whose whole-
//!   wavelength choice is steered by the filter's prediction of that device's range, which the
//!   other devices and the pose keep sharp while this one is shadowed. A device whose window is
//!   still wider than λ stays [`PhaseRange::Ambiguous`] and contributes nothing.
//! - *Phase jumps after loss*: a device that lost reports may come back with a new phase
//!   offset (the paper: after drops "the phase values … become erroneous"), a range step of up
//!   to λ/2. A device whose reading moved away from the filter's prediction by more than
//!   [`STEP_THRESHOLD_M`] while it was silent, or that the gate refused
//!   [`REANCHOR_AFTER_REFUSED`] times in a row beyond [`REANCHOR_SIGMAS`], re-anchors at the
//!   prediction, as at its first report: the step becomes a new offset b_i instead of
//!   pulling the track or silencing the device for the rest of the pass.
//! - *Velocity that errs slowly*: without RTK, integrating a plain GNSS velocity (5 cm/s of
//!   slow error) carries ξ and the cross-track offsets a metre off over an approach. Three
//!   states hold that error (along, left, up), a Gauss–Markov process; the Wi-Wi ranges'
//!   rate, which the velocity should match, estimates them, and nothing else does: the pose
//!   velocity less that estimate measures the speed, so the speed state's lag behind an
//!   acceleration is not taken for a slow error (RTK lost while both UAVs still speed up:
//!   every entry 50–100 ms late at 2.5 m/s before). Leaving a hover is a manoeuvre the speed
//!   state's gust-sized process noise cannot follow: a pose velocity beyond
//!   [`MANOEUVRE_SIGMAS`] of the expected one opens the speed state to it.
//! - *Peers' poses lost on the way*: the master and the spot are the anchor's latest pose
//!   carried forward, their σ growing with its age; while its poses are lost (a fading link)
//!   its held velocity does not move ξ, which would integrate one velocity error over the
//!   whole gap ([`ANCHOR_POSE_STALE_S`]). Its poses come tens of ms late: a change of its
//!   velocity is put at the midpoint of its two poses, and ξ and the offsets catch up with it
//!   when the later one arrives (`catch_up_with_anchor`).
//! - *Speeding up between poses*: ξ moves at the latest pose's relative velocity until the
//!   next pose, 50 ms later; while the visitor leaves its hover that held velocity is behind
//!   the true one, and devices re-anchoring meanwhile keep the lag as their offsets. So each
//!   pose moves ξ and the offsets by half the velocity's change since the previous one times
//!   the interval: the mean of the two velocities (counter fly-by at 2.5 m/s, 60 % loss, RTK:
//!   every entry 10–16 ms late before, 7–9 ms after).
//! - *Where the track cuts the footprint*: the entry and exit are the ends of the chord the
//!   track cuts through the spot, placed by the cross-track offsets; without RTK those are
//!   known to decimetres, which moves the two ends apart or together, so each edge's σ carries
//!   the offsets' uncertainty through the chord's slope (`crossing_variance`).
//! - *Ill-conditioning near closest approach*: the state is the along-track position ξ and
//!   speed v of a constant-velocity pass, filtered over the whole approach, so the speed does
//!   not come from two ranges close to the spot where dd/dξ → 0.
//! - *Body offsets*: every device's range is modelled from its own antenna position,
//!   d_i = √((ξ + s + o_i)² + (c_l − l_i)² + (c_h − u_i)²), with (o_i, l_i, u_i) its offset in
//!   the track frame (along, left, up), rotated by the attitude when a pose is known,
//!   (c_l, c_h) the anchor's master across the track, and s the spot centre's along-track
//!   position ahead of the master (0 when the beam points straight across; from the poses).
//! - *The lock distance is only as good as RTK*: phase measures range *changes*; its absolute
//!   level comes from d0 (a few cm of RTK error, doubled in ξ near the spot where dξ/dd = d/ξ).
//!   So each device's range carries its own constant offset b_i, a filter state, and the RTK
//!   poses of both UAVs measure ξ directly all along the approach: Wi-Wi gives the motion to
//!   millimetres, RTK the absolute position, and b_i is what reconciles them. The same RTK
//!   poses give the cross-track offsets (c_l, c_h), which wind moves by centimetres; with
//!   dξ/dc = −c/ξ ≈ 2 three seconds before the spot they matter as much as d0.
//!
//! The filter is an extended Kalman filter on x = [ξ (m), v (m/s), c_l (m), c_h (m),
//! e_along, e_left, e_up (m/s), b_1 … b_n (m)] with white-acceleration process noise on ξ, v,
//! a random walk of the cross-track offsets and the velocity errors e; range updates are
//! gated so one bad sample cannot pull the track. The four antennas sit on one rigid body, so their ranges share ξ, c_l and c_h: left and right
//! antennas see the lateral offset differently, which the filter uses along with RTK.

use nalgebra::{SMatrix, SVector};
use ultraspot_protocol::{
    BodyVector, CommonTime, Enu, EstimateMethod, FixKind, Pose, Quaternion, WiWiSample,
};

use super::diversity::{DeviceQuality, DiversityConfig};
use super::phase::{PhaseRange, RangePrior, RobustUnwrapper, UnwrapConfig};
use super::spread::HorizonSpread;
use super::{AlongTrackState, InputError, PassEstimator, PassSetup, Prediction, SetupError, TrackFrame};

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
    /// One σ of the slow error of a plain GNSS pose's velocity, per axis, m/s: a filter state
    /// that the Wi-Wi ranges estimate, so that integrating the velocity does not carry the
    /// pass metres off.
    pub gnss_velocity_bias_mps: f64,
    /// The same on RTK, m/s: 0, as the autopilot holds its velocity to its centimetre
    /// positions and the RTK poses measure ξ here too (the white part is
    /// `rtk_speed_sigma_mps`).
    pub rtk_velocity_bias_mps: f64,
    /// Correlation time of that slow error, s.
    pub velocity_bias_time_s: f64,
    /// One σ of the slow part of the relative position of two RTK poses per axis, m: the two
    /// receivers' biases (1 cm each, horizontally) add.
    pub rtk_relative_bias_m: f64,
    /// One σ of the white part of the same, per pose, m: the two receivers' noise (1 cm each).
    pub rtk_relative_noise_m: f64,
    /// One σ of the slow part of the relative position of two plain GNSS poses per axis, m:
    /// 2 m each, the position estimator's (single-frequency receivers state 2–2.5 m CEP).
    pub gnss_relative_bias_m: f64,
    /// Correlation time of an RTK bias, s. Consecutive poses share their bias, so the filter
    /// takes one independent bias per this time: a pose Δt after the last one counts with
    /// variance bias²·(τ/Δt) + noise², the noise being a pose's own.
    pub rtk_correlation_s: f64,
    /// σ of the cross-track offsets from the pass geometry before any RTK pose, m.
    pub cross_track_sigma_m: f64,
    /// Random walk of the cross-track offsets (wind moves both UAVs), m/√s.
    pub cross_track_walk: f64,
    /// Range innovations beyond this many σ are rejected.
    pub gate_sigmas: f64,
    /// One σ of the error of the visitor's pose attitude about each horizontal axis (roll,
    /// pitch), rad, and about the vertical (heading), rad: the device mounts are turned into
    /// the world by that attitude, so its error moves each device by its lever times the
    /// angle, differently for each. Three filter states the ranges estimate.
    pub attitude_tilt_sigma_rad: f64,
    pub attitude_heading_sigma_rad: f64,
    /// Correlation time of the attitude errors, s.
    pub attitude_error_time_s: f64,
    /// One σ of a peer's velocity against the one its latest pose gave, m/s: the master and
    /// the spot are that pose carried forward, so while the peer's poses are lost (a link
    /// fading for a second) where they are grows uncertain by this times the pose's age.
    pub peer_velocity_sigma_mps: f64,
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
            rtk_speed_sigma_mps: 0.03,
            // Single-frequency receivers state 0.05 m/s of velocity accuracy (u-blox M8, M9),
            // all of it taken as slow; and a correlation shorter than multipath's tens of
            // seconds, which lets the filter expect the error to change faster than it does.
            gnss_velocity_bias_mps: 0.05,
            rtk_velocity_bias_mps: 0.0,
            velocity_bias_time_s: 20.0,
            rtk_relative_bias_m: std::f64::consts::SQRT_2 * 0.01,
            rtk_relative_noise_m: std::f64::consts::SQRT_2 * 0.01,
            gnss_relative_bias_m: std::f64::consts::SQRT_2 * 2.0,
            rtk_correlation_s: 10.0,
            cross_track_sigma_m: 0.1,
            cross_track_walk: 0.02,
            gate_sigmas: 4.0,
            // A MEMS autopilot in flight: tilt held to gravity to tenths of a degree, heading
            // from a magnetometer beside motors to a degree or two.
            attitude_tilt_sigma_rad: 0.5_f64.to_radians(),
            attitude_heading_sigma_rad: 2.0_f64.to_radians(),
            attitude_error_time_s: 20.0,
            // A hovering UAV swings with the gusts at a few cm/s; its pose's velocity errs by
            // 2 cm/s more.
            peer_velocity_sigma_mps: 0.05,
        }
    }
}

/// An antenna's offset in the track frame, m.
#[derive(Debug, Clone, Copy)]
struct TrackOffset {
    along_m: f64,
    left_m: f64,
    up_m: f64,
}

/// State indices: along-track position and speed, the master's offsets left of and above the
/// visitor's body centre, the slow error of the poses' relative velocity along, left and up
/// (m/s), the error of the visitor's attitude (rad), then one range offset per anchored
/// device.
const XI: usize = 0;
const SPEED: usize = 1;
const LEFT: usize = 2;
const UP: usize = 3;
const VELOCITY_BIAS: [usize; 3] = [4, 5, 6];
/// The visitor's attitude error as a small rotation about the track frame's forward, left and
/// up axes, rad.
const ATTITUDE: [usize; 3] = [7, 8, 9];
/// States before the range offsets.
const CORE: usize = 10;

/// Devices one filter fuses at most: a Wi-Wi board's four, or the anechoic test's six, with
/// room to spare. The state has a fixed size so that an update allocates nothing.
pub const MAX_DEVICES: usize = 8;
const STATES: usize = CORE + MAX_DEVICES;
type StateVector = SVector<f64, STATES>;
type Covariance = SMatrix<f64, STATES, STATES>;

/// A device whose reading, across lost reports, moved this much further from the filter's
/// prediction than it was before the gap has a new phase offset, m. The test is on that
/// change, not on the distance from the prediction itself: the prediction follows the pass
/// smoothly while the device is silent (the other devices and the velocity carry it), so the
/// difference changes little over a gap, where after an outage of RTK the prediction itself
/// may be decimetres off. A jump is uniform over ±λ/2 (±16 cm); 81 % of jumps are larger than
/// this. (A test against the pass's motion alone, or repairing b_i by the step instead of
/// re-anchoring, did worse in the simulator with jumps: scenarios/README.md.)
pub const STEP_THRESHOLD_M: f64 = 0.03;
/// An anchor pose older than this at a visitor's pose, s, means the anchor's poses are being
/// lost (they come at 20 Hz, tens of ms late at most): its velocity is then not used to move ξ
/// (see `on_pose`).
pub const ANCHOR_POSE_STALE_S: f64 = 0.2;
/// A pose velocity this many σ from the one the filter expects is a manoeuvre (leaving a hover,
/// a turn): the speed state is opened to it, so that the velocity's slow error does not take it
/// (see `use_velocity`).
pub const MANOEUVRE_SIGMAS: f64 = 3.0;
/// A run of this many ranges the gate refused, each beyond [`REANCHOR_SIGMAS`] of its
/// prediction, re-anchors a device without a gap in its reports.
pub const REANCHOR_AFTER_REFUSED: u32 = 3;
/// See [`REANCHOR_AFTER_REFUSED`].
pub const REANCHOR_SIGMAS: f64 = 3.0;

#[derive(Debug, Clone)]
struct Device {
    mount: BodyVector,
    offset: TrackOffset,
    unwrapper: Option<RobustUnwrapper>,
    /// Index of b_i in the state, once the device has anchored.
    bias: Option<usize>,
    quality: DeviceQuality,
    /// Sequence number of the latest report, to count the ones lost before the next.
    last_seq: Option<u32>,
    /// Ranges the gate refused since the last one it took.
    refused_in_a_row: u32,
    /// The latest range read, and what the filter predicted for it, m.
    last_range: Option<(f64, f64)>,
}

/// The extended Kalman filter: state, covariance and the instant they hold for.
///
/// Only the first `len` states are in use; the rest are zero in `x` and in `p`, so they take
/// no part in any update (their gradient and gain are zero).
#[derive(Debug, Clone)]
struct Filter {
    time: CommonTime,
    x: StateVector,
    p: Covariance,
    len: usize,
    /// What the measurement updates have moved ξ by since the lock, m: ξ less this is the
    /// pass as the motion alone carried it.
    xi_corrections_m: f64,
}

impl Filter {
    /// Moves the state on to `time`. The speed state is the pass's mean closing speed, a
    /// random walk of density `q` (m²/s³). With `motion.along` ξ moves at that measured
    /// relative speed (odometry from the poses, with a random walk of density
    /// `motion.odometry`, m²/s); without it, at the speed state (constant velocity). The
    /// cross-track offsets move at `motion.across` with a random walk of density `walk` (m²/s);
    /// range offsets stay.
    ///
    /// The velocity that moves ξ and the offsets is the poses' less its slow error, the
    /// velocity-bias states: a Gauss–Markov process of correlation time `bias.time_s` and
    /// stationary σ `bias.sigma_mps`.
    fn advance(
        &mut self,
        time: CommonTime,
        q: f64,
        walk: f64,
        motion: &Motion,
        bias: VelocityBiasModel,
        attitude: AttitudeErrorModel,
    ) -> Result<(), InputError> {
        let dt = time.secs_since(self.time);
        if dt < 0.0 {
            return Err(InputError::OutOfOrder);
        }
        let [along_bias, left_bias, up_bias] = VELOCITY_BIAS;
        if motion.along.is_some() {
            // c = (M − P) across moves at −(measured − error): + the error's states.
            self.x[LEFT] += (motion.across[0] + self.x[left_bias]) * dt;
            self.x[UP] += (motion.across[1] + self.x[up_bias]) * dt;
            self.shear(LEFT, left_bias, dt);
            self.shear(UP, up_bias, dt);
        }
        match motion.along {
            Some(rate) => {
                self.x[XI] += (rate - self.x[along_bias]) * dt;
                self.shear(XI, along_bias, -dt);
                self.p[(XI, XI)] += motion.odometry * dt;
            }
            None => {
                self.x[XI] += self.x[SPEED] * dt;
                self.shear(XI, SPEED, dt);
                self.p[(XI, XI)] += q * dt.powi(3) / 3.0;
                self.p[(XI, SPEED)] += q * dt * dt / 2.0;
                self.p[(SPEED, XI)] += q * dt * dt / 2.0;
            }
        }
        self.p[(SPEED, SPEED)] += q * dt;
        self.p[(LEFT, LEFT)] += walk * dt;
        self.p[(UP, UP)] += walk * dt;
        let decay = (-dt / bias.time_s).exp();
        for i in VELOCITY_BIAS {
            self.gauss_markov(i, decay, bias.sigma_mps);
        }
        let decay = (-dt / attitude.time_s).exp();
        for (i, sigma) in ATTITUDE.into_iter().zip(attitude.sigmas_rad) {
            self.gauss_markov(i, decay, sigma);
        }
        self.time = time;
        Ok(())
    }

    /// State `i` as a Gauss–Markov process one step on: its value and correlations decay by
    /// `decay`, and its variance returns towards the stationary σ².
    fn gauss_markov(&mut self, i: usize, decay: f64, sigma: f64) {
        self.x[i] *= decay;
        self.p.row_mut(i).scale_mut(decay);
        self.p.column_mut(i).scale_mut(decay);
        self.p[(i, i)] += sigma.powi(2) * (1.0 - decay * decay);
    }

    /// P ← F·P·Fᵀ for F = I + k·e_row·e_colᵀ (state `row` moves by k × state `col`): k × the
    /// `col` row added to the `row` row, then k × the `col` column to the `row` column, O(n)
    /// instead of two matrix products; `col` is not moved itself.
    fn shear(&mut self, row: usize, col: usize, k: f64) {
        for j in 0..self.len {
            self.p[(row, j)] += k * self.p[(col, j)];
        }
        for j in 0..self.len {
            self.p[(j, row)] += k * self.p[(j, col)];
        }
    }

    /// Variance h·P·hᵀ of a linear combination of the state.
    fn variance(&self, h: &StateVector) -> f64 {
        h.dot(&(self.p * h))
    }

    /// Gradient that picks state `i`.
    fn unit(i: usize) -> StateVector {
        let mut h = StateVector::zeros();
        h[i] = 1.0;
        h
    }

    /// Scalar update with gradient `h`, innovation `y` and variance `r`; false (no update)
    /// when the innovation is beyond `gate_sigmas`.
    fn update(&mut self, h: &StateVector, y: f64, r: f64, gate_sigmas: Option<f64>) -> bool {
        let ph = self.p * h;
        let s = h.dot(&ph) + r;
        if s.is_nan() || s <= 0.0 || gate_sigmas.is_some_and(|g| y * y > g * g * s) {
            return false;
        }
        self.x.axpy(y / s, &ph, 1.0);
        self.xi_corrections_m += y / s * ph[XI];
        // P −= (P·h)(P·h)ᵀ/s: the outer product of one vector with itself is exactly
        // symmetric, so P stays symmetric without a clean-up pass.
        self.p.ger(-1.0 / s, &ph, &ph, 1.0);
        true
    }

    /// Makes state `index` anew as [`Filter::augment`] would append it: its value 0, its error
    /// −h·(error of the other states) plus independent noise of variance `noise`, its old
    /// correlations gone. `h` must be 0 at `index`.
    fn reset(&mut self, index: usize, h: &StateVector, noise: f64) {
        self.p.row_mut(index).fill(0.0);
        self.p.column_mut(index).fill(0.0);
        let ph = self.p * h;
        self.p.set_column(index, &-ph);
        self.p.set_row(index, &-ph.transpose());
        self.p[(index, index)] = h.dot(&ph) + noise;
        self.x[index] = 0.0;
    }

    /// Appends a state whose estimation error is −h·(error of the state) plus independent noise
    /// of variance `noise`: a device offset fixed by anchoring the device at the filter's own
    /// prediction, whose gradient is `h`. Returns its index, or `None` when the state is full.
    fn augment(&mut self, h: &StateVector, noise: f64) -> Option<usize> {
        let n = self.len;
        if n == STATES {
            return None;
        }
        self.len += 1;
        self.reset(n, h, noise);
        Some(n)
    }

    fn along_track(&self) -> AlongTrackState {
        AlongTrackState {
            time: self.time,
            position_m: self.x[XI],
            speed_mps: self.x[SPEED],
            covariance: [
                [self.p[(XI, XI)], self.p[(XI, SPEED)]],
                [self.p[(SPEED, XI)], self.p[(SPEED, SPEED)]],
            ],
        }
    }
}

/// How the pass moves between measurements: the relative velocity of the latest poses, in the
/// track frame. Gusts swing a UAV by decimetres a second, along and across its track; near the
/// spot, where ranges barely see along-track motion, a constant-velocity model would take the
/// swing for progress or miss it, where the poses' velocity (good to centimetres a second)
/// carries it.
#[derive(Debug, Clone, Copy)]
struct Motion {
    /// dξ/dt, m/s; `None` before the first pose (ξ then moves at the speed state).
    along: Option<f64>,
    /// d(left, up)/dt of the master's cross-track offsets, m/s: c = (M − P) across, so minus
    /// the visitor's relative velocity.
    across: [f64; 2],
    /// Density of the random walk ξ takes from integrating a velocity that noisy, m²/s.
    odometry: f64,
}

/// How the poses' velocity errs slowly: see [`Filter::advance`].
#[derive(Debug, Clone, Copy)]
struct VelocityBiasModel {
    /// Stationary σ, m/s.
    sigma_mps: f64,
    /// Correlation time, s.
    time_s: f64,
}

/// How the visitor's attitude errs: see [`Filter::advance`].
#[derive(Debug, Clone, Copy)]
struct AttitudeErrorModel {
    /// Stationary σ about the forward, left and up axes, rad.
    sigmas_rad: [f64; 3],
    /// Correlation time, s.
    time_s: f64,
}

/// The latest pose of the anchor (whose master the ranges end at) or of the spot's owner.
#[derive(Debug, Clone, Copy)]
struct PeerPose {
    time: CommonTime,
    /// The body centre, m, ENU.
    position: Enu,
    /// The anchor's master antenna, m, ENU.
    master: Enu,
    velocity: Enu,
    fix: FixKind,
}

impl PeerPose {
    /// The pose carried forward (or back) to `time` at its velocity, as (body centre, master).
    fn at(&self, time: CommonTime) -> (Enu, Enu) {
        let moved = self.velocity.scale(time.secs_since(self.time));
        (self.position.add(&moved), self.master.add(&moved))
    }
}

/// The fusion estimator (method [`EstimateMethod::Fusion`]).
#[derive(Debug, Clone)]
pub struct FusionEstimator {
    setup: PassSetup,
    config: FusionConfig,
    filter: Filter,
    devices: Vec<Device>,
    attitude: Quaternion,
    /// The track frame's forward unit vector, ENU: the pass model's, fixed at the lock. A frame
    /// that followed the velocity would swing with every gust, and with it the meaning of ξ
    /// and of the cross-track offsets: with the master 5 m to the side, each degree moves the
    /// along-track distance to it by 9 cm.
    forward: Enu,
    anchor: Option<PeerPose>,
    /// The spot's owner, when it is not the anchor (the spot moves with it).
    owner: Option<PeerPose>,
    /// The visitor's receiver from its body centre, m, ENU, at the latest attitude.
    receiver: Enu,
    /// How the pass moves between measurements, from the latest poses' relative velocity.
    motion: Motion,
    /// When the visitor's latest pose was taken.
    last_pose: Option<CommonTime>,
    /// What the visitor's latest pose's fix was.
    visitor_fix: Option<FixKind>,
    last_rtk_position: Option<CommonTime>,
    rejected_ranges: u64,
    /// Devices re-anchored so far: after a step across a gap, or a run of refused ranges.
    reanchors: u64,
    /// How far two tracks stray from straight lines, the σ of the predictions: the filter's
    /// own (track 0) and the same less the measurements' corrections, as the motion alone
    /// carried it (track 1; [`FusionEstimator::straying_m`]).
    spread: HorizonSpread<2>,
}

impl FusionEstimator {
    pub fn new(setup: &PassSetup, config: FusionConfig) -> Result<Self, SetupError> {
        setup.validate()?;
        if setup.devices.is_empty() {
            return Err(SetupError::NoDevices);
        }
        if setup.devices.len() > MAX_DEVICES {
            return Err(SetupError::TooManyDevices { count: setup.devices.len(), max: MAX_DEVICES });
        }
        let d0 = setup.lock.distance_m;
        let along_m = super::paper::along_track_m(d0, setup.geometry.closest_approach_m()).max(1e-3);
        // The master is ahead at the lock, and the spot `spot_along_m` beyond it: ξ0 < 0.
        // σ(ξ0) = σ(d0)·d0/|ξ0| (dd/dξ = ξ/d). Without RTK at the lock d0 and the cross-track
        // offsets are the two poses' relative error off; the bend of the ranges towards the
        // spot is then what finds them.
        let (lock_sigma_m, cross_track_sigma_m) = match setup.lock.fix {
            FixKind::Rtk => (config.lock_sigma_m, config.cross_track_sigma_m),
            _ => (config.gnss_relative_bias_m, config.gnss_relative_bias_m),
        };
        let position_sigma = lock_sigma_m * d0 / along_m;
        let mut filter = Filter {
            time: setup.lock.time,
            x: StateVector::zeros(),
            p: Covariance::zeros(),
            len: CORE,
            xi_corrections_m: 0.0,
        };
        let [along_bias, left_bias, up_bias] = VELOCITY_BIAS;
        let initial = [
            (XI, -along_m - setup.geometry.spot_along_m, position_sigma),
            (SPEED, config.initial_speed_mps, config.initial_speed_sigma_mps),
            (LEFT, setup.geometry.lateral_offset_m, cross_track_sigma_m),
            (UP, setup.geometry.height_offset_m, cross_track_sigma_m),
            (along_bias, 0.0, config.rtk_velocity_bias_mps),
            (left_bias, 0.0, config.rtk_velocity_bias_mps),
            (up_bias, 0.0, config.rtk_velocity_bias_mps),
            (ATTITUDE[0], 0.0, config.attitude_tilt_sigma_rad),
            (ATTITUDE[1], 0.0, config.attitude_tilt_sigma_rad),
            (ATTITUDE[2], 0.0, config.attitude_heading_sigma_rad),
        ];
        for (i, value, sigma) in initial {
            filter.x[i] = value;
            filter.p[(i, i)] = sigma * sigma;
        }
        let mut estimator = Self {
            setup: setup.clone(),
            config,
            filter,
            devices: setup
                .devices
                .iter()
                .map(|m| Device {
                    mount: m.offset,
                    offset: TrackOffset { along_m: 0.0, left_m: 0.0, up_m: 0.0 },
                    unwrapper: None,
                    bias: None,
                    quality: DeviceQuality::new(config.diversity),
                    last_seq: None,
                    refused_in_a_row: 0,
                    last_range: None,
                })
                .collect(),
            attitude: Quaternion::IDENTITY,
            forward: setup.frame.forward,
            anchor: None,
            owner: None,
            receiver: Enu::new(setup.receiver.forward, setup.receiver.left, setup.receiver.up),
            motion: Motion { along: None, across: [0.0; 2], odometry: 0.0 },
            last_pose: None,
            visitor_fix: None,
            last_rtk_position: None,
            rejected_ranges: 0,
            reanchors: 0,
            spread: HorizonSpread::default(),
        };
        estimator.update_offsets();
        Ok(estimator)
    }

    /// Current along-track state (for plots and reports).
    pub fn state(&self) -> AlongTrackState {
        self.filter.along_track()
    }

    /// Range samples rejected by the innovation gate so far.
    pub fn rejected_ranges(&self) -> u64 {
        self.rejected_ranges
    }

    /// Times a device was re-anchored so far: after a step across a gap, or a run of refused
    /// ranges.
    pub fn reanchors(&self) -> u64 {
        self.reanchors
    }

    fn advance(&mut self, time: CommonTime) -> Result<(), InputError> {
        let (q, walk) = (self.config.accel_noise.powi(2), self.config.cross_track_walk.powi(2));
        let bias = VelocityBiasModel {
            sigma_mps: self.velocity_bias_sigma_mps(),
            time_s: self.config.velocity_bias_time_s,
        };
        let c = &self.config;
        let attitude = AttitudeErrorModel {
            sigmas_rad: [c.attitude_tilt_sigma_rad, c.attitude_tilt_sigma_rad, c.attitude_heading_sigma_rad],
            time_s: c.attitude_error_time_s,
        };
        self.filter.advance(time, q, walk, &self.motion, bias, attitude)
    }

    /// σ of the slow velocity error of the latest poses, m/s: RTK's only while the visitor's
    /// and the anchor's are both RTK.
    fn velocity_bias_sigma_mps(&self) -> f64 {
        let rtk = self.visitor_fix == Some(FixKind::Rtk) && self.anchor.is_none_or(|a| a.fix == FixKind::Rtk);
        if rtk { self.config.rtk_velocity_bias_mps } else { self.config.gnss_velocity_bias_mps }
    }

    fn left(&self) -> Enu {
        Enu::new(-self.forward.north, self.forward.east, 0.0)
    }

    /// Projects the antenna offsets on the track frame with the current attitude.
    fn update_offsets(&mut self) {
        let left = self.left();
        for device in &mut self.devices {
            let enu = self.attitude.rotate(&device.mount);
            device.offset =
                TrackOffset { along_m: enu.dot(&self.forward), left_m: enu.dot(&left), up_m: enu.up };
        }
    }

    /// Gradient of a device's range with respect to the state (0 for b_i until anchored),
    /// and the range predicted without b_i, m.
    fn device_range(&self, device: &Device, spot_along_m: f64) -> (StateVector, f64) {
        let x = &self.filter.x;
        // The attitude error ε (track frame: forward, left, up) turns the device's offset o,
        // as the measured attitude puts it, into o + ε × o.
        let [ea, el, eu] = ATTITUDE.map(|i| x[i]);
        let o = device.offset;
        let (oa, ol, ou) = (
            o.along_m + el * o.up_m - eu * o.left_m,
            o.left_m + eu * o.along_m - ea * o.up_m,
            o.up_m + ea * o.left_m - el * o.along_m,
        );
        let (along, left, up) = (x[XI] + spot_along_m + oa, x[LEFT] - ol, x[UP] - ou);
        let range = (along * along + left * left + up * up).sqrt().max(1e-9);
        let mut h = StateVector::zeros();
        h[XI] = along / range;
        h[LEFT] = left / range;
        h[UP] = up / range;
        // The range's gradient along o (along/r, −left/r, −up/r) dotted with ∂(ε × o)/∂ε.
        h[ATTITUDE[0]] = (left * ou - up * ol) / range;
        h[ATTITUDE[1]] = (along * ou + up * oa) / range;
        h[ATTITUDE[2]] = -(along * ol + left * oa) / range;
        if let Some(b) = device.bias {
            h[b] = 1.0;
        }
        (h, range)
    }

    fn frame(&self) -> TrackFrame {
        TrackFrame { forward: self.forward, left: self.left() }
    }

    /// The spot centre and the anchor's master at `time`, m, ENU, from the latest poses
    /// carried forward; `None` before the anchor's first pose.
    fn spot_and_master(&self, time: CommonTime) -> Option<(Enu, Enu)> {
        let (anchor_body, master) = self.anchor?.at(time);
        let owner_body = self.owner.map_or(anchor_body, |owner| owner.at(time).0);
        Some((self.setup.spot.centre(Some(&owner_body)), master))
    }

    /// The spot centre's along-track position ahead of the master at `time`, m.
    fn spot_along_m(&self, time: CommonTime) -> f64 {
        self.spot_and_master(time).map_or(self.setup.geometry.spot_along_m, |(centre, master)| {
            centre.sub(&master).dot(&self.forward)
        })
    }

    /// Variance of the spot's along-track place that no measurement here reduces, m²: 0 when
    /// the ranges end at the owner's own master (the spot and the master are on one body);
    /// when they end at another UAV's master, the slow part of the two UAVs' relative pose
    /// error, which ranges and RTK poses both take as part of the pass.
    fn placement_variance(&self) -> f64 {
        let Some(owner) = &self.owner else { return 0.0 };
        let rtk = owner.fix == FixKind::Rtk && self.anchor.is_some_and(|a| a.fix == FixKind::Rtk);
        let bias_m = if rtk { self.config.rtk_relative_bias_m } else { self.config.gnss_relative_bias_m };
        bias_m * bias_m
    }

    /// Variance of where the master and the spot are at `now`, m², from the oldest of the
    /// anchor's and the owner's latest poses carried forward: 0 while they are fresh.
    fn carried_variance(&self, now: CommonTime) -> f64 {
        let age_s = [self.anchor, self.owner]
            .iter()
            .flatten()
            .map(|peer| now.secs_since(peer.time).max(0.0))
            .fold(0.0, f64::max);
        (self.config.peer_velocity_sigma_mps * age_s).powi(2)
    }

    /// The pose's velocity relative to the anchor's: the motion that carries ξ and the
    /// cross-track offsets to the next measurement (odometry), and a measurement of the speed.
    // Out of line: inlined, it cost the Wi-Wi sample path (which never calls it) a quarter of
    // its throughput in the estimation bench, 1.6 → 1.25 M samples/s, through how the
    // compiler then laid out the filter's update.
    #[inline(never)]
    fn use_velocity(&mut self, pose: &Pose, pose_interval_s: f64) {
        // Without the anchor's velocity, scenario 2's equal-speed assumption gives the closing speed.
        let relative = match self.anchor {
            Some(anchor) => pose.velocity.sub(&anchor.velocity),
            None => pose.velocity.scale(self.setup.scenario.closing_factor()),
        };
        let sigma = match pose.fix {
            FixKind::Rtk => self.config.rtk_speed_sigma_mps,
            FixKind::Gnss | FixKind::None => 4.0 * self.config.rtk_speed_sigma_mps,
        };
        // The speed along the course: a gust's sideways and vertical velocity is not progress
        // towards the spot (the norm would count it, always as more speed); it moves the
        // master across the track instead.
        let h = Filter::unit(SPEED);
        let (along, across) = self.track_rates(&relative);
        self.motion = Motion { along: Some(along), across, odometry: sigma * sigma * pose_interval_s };
        // The velocity less its estimated slow error measures the speed, with that estimate's
        // uncertainty; the slow error itself is what the ranges' rate says (through ξ, which
        // moves at the velocity less it). Measured here too, as speed + error, it took the
        // speed state's lag behind any acceleration for a slow error ("Velocity that errs
        // slowly" above).
        let r = sigma * sigma + self.filter.p[(VELOCITY_BIAS[0], VELOCITY_BIAS[0])];
        let innovation = along - self.filter.x[VELOCITY_BIAS[0]] - self.filter.x[SPEED];
        // The speed state's process noise is the gusts', far below an autopilot leaving a
        // hover (0.5 m/s² and more): it falls behind by decimetres a second. A velocity too far
        // from the expected one for the model is a manoeuvre: without RTK the speed state gets
        // the variance that explains it. With RTK the positions correct the lag.
        let expected = self.filter.variance(&h) + r;
        let manoeuvre = innovation * innovation > MANOEUVRE_SIGMAS.powi(2) * expected;
        if manoeuvre && self.velocity_bias_sigma_mps() > 0.0 {
            self.filter.p[(SPEED, SPEED)] += innovation * innovation - expected;
        }
        let _ = self.filter.update(&h, innovation, r, None);
    }

    /// The anchor's velocity changed from `held`'s to `pose`'s, at their midpoint as far as
    /// anyone can tell; since then ξ and the offsets moved at the held one. Its poses come tens
    /// of ms late, so the visitor's own pose would take up the change only after that and, at
    /// 0.5 m/s² (an owner leaving its hover), leave ξ behind by millimetres for good: the
    /// motion is moved to the new velocity now, and what ξ and the offsets missed since the
    /// midpoint is added.
    fn catch_up_with_anchor(&mut self, held: &PeerPose, pose: &Pose) {
        let Some(along) = self.motion.along else { return };
        let gap_s = pose.time.secs_since(held.time);
        let since_s = self.filter.time.secs_since(held.time) - 0.5 * gap_s;
        if since_s <= 0.0 || gap_s > ANCHOR_POSE_STALE_S {
            return;
        }
        // The relative velocity is the visitor's less the anchor's: it changes by minus the
        // anchor's change.
        let (along_change, across_change) = self.track_rates(&held.velocity.sub(&pose.velocity));
        self.motion.along = Some(along + along_change);
        for (rate, change) in self.motion.across.iter_mut().zip(across_change) {
            *rate += change;
        }
        self.carry_track(along_change, across_change, since_s);
    }

    /// The rates (m/s) at which a relative velocity (the visitor's less the anchor's, ENU, m/s)
    /// moves ξ and the master's cross-track offsets: c = (M − P) across, so dc/dt = −v across.
    fn track_rates(&self, relative: &Enu) -> (f64, [f64; 2]) {
        (relative.dot(&self.forward), [-relative.dot(&self.left()), -relative.up])
    }

    /// Moves ξ and the cross-track offsets on at `along_mps` and `across_mps` for `seconds`.
    fn carry_track(&mut self, along_mps: f64, across_mps: [f64; 2], seconds: f64) {
        self.filter.x[XI] += along_mps * seconds;
        self.filter.x[LEFT] += across_mps[0] * seconds;
        self.filter.x[UP] += across_mps[1] * seconds;
    }

    /// RTK poses of both UAVs: ξ of the visitor's body centre from the spot centre (m, one
    /// update per [`FusionConfig::rtk_correlation_s`] worth of information) and the master's
    /// cross-track offsets.
    fn use_relative_position(&mut self, pose: &Pose) {
        let rtk = |p: &Option<PeerPose>| p.is_none_or(|p| p.fix == FixKind::Rtk);
        if pose.fix != FixKind::Rtk || !rtk(&self.anchor) || !rtk(&self.owner) {
            return;
        }
        let Some((centre, master)) = self.spot_and_master(pose.time) else { return };
        let to_master = master.sub(&pose.position);
        let elapsed_s =
            self.last_rtk_position.map_or(self.config.rtk_correlation_s, |t| pose.time.secs_since(t));
        if elapsed_s <= 0.0 {
            return;
        }
        self.last_rtk_position = Some(pose.time);
        let c = &self.config;
        // The peers' poses carried forward to this one's instant are only as good as their age.
        let r = c.rtk_relative_bias_m.powi(2) * (c.rtk_correlation_s / elapsed_s).max(1.0)
            + c.rtk_relative_noise_m.powi(2)
            + self.carried_variance(pose.time);
        let measured = [
            (XI, pose.position.sub(&centre).dot(&self.forward)),
            (LEFT, to_master.dot(&self.left())),
            (UP, to_master.up),
        ];
        for (i, value) in measured {
            let h = Filter::unit(i);
            let _ = self.filter.update(&h, value - self.filter.x[i], r, None);
        }
    }

    /// Anchors device `index` again at the range the filter expects without its offset
    /// (`range_m`, gradient `h`), as at its first report: its offset starts anew.
    fn reanchor(&mut self, index: usize, h: &StateVector, range_m: f64, sample: &WiWiSample) {
        let device = &mut self.devices[index];
        let (Some(unwrapper), Some(bias)) = (device.unwrapper.as_mut(), device.bias) else { return };
        unwrapper.relock(sample.time, range_m, sample.phase_rad);
        device.refused_in_a_row = 0;
        device.last_range = Some((range_m, range_m));
        let mut h = *h;
        h[bias] = 0.0;
        self.filter.reset(bias, &h, self.config.range_sigma_m.powi(2));
        self.reanchors += 1;
    }

    /// Where the receiver enters and leaves along the estimated track (ξ, m), as the pass
    /// model places the footprint, with the master's cross-track offsets moved by (`left_m`,
    /// `up_m`); `None` where the track then misses the footprint.
    fn crossing_moved(&self, time: CommonTime, left_m: f64, up_m: f64) -> Option<(f64, f64)> {
        let x = &self.filter.x;
        let (centre, master) = self.spot_and_master(time)?;
        let from_spot = master.sub(&centre);
        let left = from_spot.dot(&self.left()) - (x[LEFT] + left_m);
        let up = from_spot.up - (x[UP] + up_m);
        self.setup.spot.crossing(&self.frame(), left, up, &self.receiver)
    }

    /// How far the pass strays from a straight line over `horizon_s`, m, once seen long enough:
    /// at each measured horizon the smaller of what the estimated track and the track the motion
    /// alone carried show. Each is the pass's own straying plus a noise of its own: the
    /// estimate's corrections, decimetres while a lock on plain GNSS converges and the UAVs fly
    /// straight, or the pose velocity's noise, integrated. Taken from the estimated track alone,
    /// the corrections counted twice without RTK, once in the state's covariance and once as
    /// straying: at the start instant of the simulated fly-bys on plain GNSS the median
    /// |error|/σ was 0.32–0.35, where an honest σ gives 0.67.
    fn straying_m(&self, horizon_s: f64) -> Option<f64> {
        self.spread.smallest_sigma_m(horizon_s)
    }

    /// Variance that the uncertain cross-track offsets add to where each edge of the crossing
    /// is from the track's position, (entry, exit), m²: the track cuts the footprint's chord
    /// where the offsets put it, so an offset wrong by decimetres (no RTK) moves the two edges
    /// apart or together by as much, the entry one way and the exit the other, which the
    /// along-track σ alone does not carry. With ξ's correlation with the offsets:
    /// var(edge − ξ) − var(ξ) = gᵀ·P_cc·g − 2·gᵀ·P_cξ, g the edge's gradient in the offsets
    /// about `base`, the crossing at the offsets as estimated.
    fn crossing_variance(&self, time: CommonTime, base: (f64, f64)) -> (f64, f64) {
        const STEP_M: f64 = 0.01;
        // (entry, exit) slopes by central differences, one-sided where a step leaves the
        // footprint.
        let slope = |left: f64, up: f64| {
            let (hi, lo, step) =
                match (self.crossing_moved(time, left, up), self.crossing_moved(time, -left, -up)) {
                    (Some(a), Some(b)) => (a, b, 2.0 * STEP_M),
                    (Some(a), None) => (a, base, STEP_M),
                    (None, Some(b)) => (base, b, STEP_M),
                    (None, None) => return (0.0, 0.0),
                };
            ((hi.0 - lo.0) / step, (hi.1 - lo.1) / step)
        };
        let (entry_left, exit_left) = slope(STEP_M, 0.0);
        let (entry_up, exit_up) = slope(0.0, STEP_M);
        let p = &self.filter.p;
        let added = |g_left: f64, g_up: f64| {
            g_left * g_left * p[(LEFT, LEFT)]
                + 2.0 * g_left * g_up * p[(LEFT, UP)]
                + g_up * g_up * p[(UP, UP)]
                - 2.0 * (g_left * p[(LEFT, XI)] + g_up * p[(UP, XI)])
        };
        (added(entry_left, entry_up), added(exit_left, exit_up))
    }
}

impl PassEstimator for FusionEstimator {
    fn method(&self) -> EstimateMethod {
        EstimateMethod::Fusion
    }

    fn on_wiwi(&mut self, sample: &WiWiSample) -> Result<(), InputError> {
        let Some(index) = self.setup.admit(sample)? else {
            return Ok(());
        };
        self.advance(sample.time)?;
        let (h, range_m) = self.device_range(&self.devices[index], self.spot_along_m(sample.time));
        let bias_m = self.devices[index].bias.map_or(0.0, |b| self.filter.x[b]);
        let predicted_m = range_m + bias_m;
        let prior_sigma = self.filter.variance(&h).sqrt() + self.config.range_sigma_m;
        let device = &mut self.devices[index];
        let lost = device.last_seq.map_or(0, |seq| sample.seq.wrapping_sub(seq).saturating_sub(1));
        device.last_seq = Some(sample.seq);
        let Some(unwrapper) = device.unwrapper.as_mut() else {
            // The first report anchors the device's phase at the range the filter expects; the
            // anchor's error (the filter's, through dd/dξ) becomes the device's offset b_i.
            device.unwrapper = Some(RobustUnwrapper::new(
                self.config.unwrap,
                self.setup.lambda_m,
                sample.time,
                predicted_m,
                sample.phase_rad,
            ));
            device.quality.observe(sample.seq, sample.time, sample.rssi_dbm, false);
            let noise = self.config.range_sigma_m.powi(2);
            // `new` admits no more devices than the state has room for.
            device.bias = self.filter.augment(&h, noise);
            return Ok(());
        };
        let prior = RangePrior { range_m: predicted_m, sigma_m: prior_sigma };
        let reading = unwrapper.push(sample.time, sample.phase_rad, Some(prior));
        let jumped = matches!(reading, PhaseRange::Resolved { jumped: true, .. });
        device.quality.observe(sample.seq, sample.time, sample.rssi_dbm, jumped);
        if let PhaseRange::Resolved { range_m: measured_m, .. } = reading {
            let innovation_m = measured_m - predicted_m;
            // Across a gap: how much further the range moved than the filter expected.
            let step_m = device.last_range.map_or(0.0, |(last_measured_m, last_predicted_m)| {
                (measured_m - last_measured_m) - (predicted_m - last_predicted_m)
            });
            device.last_range = Some((measured_m, predicted_m));
            let stepped = lost > 0 && step_m.abs() > STEP_THRESHOLD_M;
            let weight = device.quality.score(sample.time).max(0.1);
            let r = self.config.range_sigma_m.powi(2) / weight;
            let taken = !stepped && self.filter.update(&h, innovation_m, r, Some(self.config.gate_sigmas));
            let device = &mut self.devices[index];
            if taken {
                device.refused_in_a_row = 0;
            } else {
                self.rejected_ranges += 1;
                device.refused_in_a_row += 1;
                let off = innovation_m.abs() > REANCHOR_SIGMAS * prior_sigma;
                if stepped || (off && device.refused_in_a_row >= REANCHOR_AFTER_REFUSED) {
                    self.reanchor(index, &h, range_m, sample);
                }
            }
        }
        let x = &self.filter.x;
        self.spread.observe(sample.time, [x[XI], x[XI] - self.filter.xi_corrections_m], x[SPEED]);
        Ok(())
    }

    fn on_pose(&mut self, pose: &Pose) -> Result<(), InputError> {
        if !pose.velocity.is_finite() || !pose.position.is_finite() {
            return Err(InputError::Invalid);
        }
        let peer = || PeerPose {
            time: pose.time,
            position: pose.position,
            master: pose.position.add(&pose.orientation.rotate(&self.setup.master)),
            velocity: pose.velocity,
            fix: pose.fix,
        };
        if pose.uav == self.setup.anchor {
            if self.anchor.is_some_and(|held| pose.time <= held.time) {
                return Ok(());
            }
            let new = peer();
            if let Some(held) = self.anchor {
                self.catch_up_with_anchor(&held, pose);
            }
            self.anchor = Some(new);
            return Ok(());
        }
        if pose.uav == self.setup.owner {
            self.owner = Some(peer());
            return Ok(());
        }
        if pose.uav != self.setup.visitor {
            return Err(InputError::NotInPass);
        }
        if pose.time < self.setup.lock.time {
            return Ok(());
        }
        self.advance(pose.time)?;
        let before = self.velocity_bias_sigma_mps();
        self.visitor_fix = Some(pose.fix);
        // A fix lost is a velocity error that has its full size at once, not after τ.
        let after = self.velocity_bias_sigma_mps();
        if after > before {
            for i in VELOCITY_BIAS {
                self.filter.p[(i, i)] += (after.powi(2) - self.filter.p[(i, i)]).max(0.0);
            }
        }
        self.attitude = pose.orientation;
        self.receiver = pose.orientation.rotate(&self.setup.receiver);
        self.update_offsets();
        let pose_interval_s = self.last_pose.map_or(0.05, |t| pose.time.secs_since(t).clamp(1e-3, 1.0));
        self.last_pose = Some(pose.time);
        // The anchor's velocity is its latest pose's. While a link fades and its poses are
        // lost, that one velocity, held, errs by the same amount in every visitor pose: no
        // white noise, which the odometry's random walk stands for, but a drift of ξ that
        // grows with the gap (10 cm/s held over a second is 10 cm, 100 ms at 1 m/s) and that
        // the filter, sure of its odometry, would keep after the poses are back. Until a
        // fresh one arrives ξ moves at the speed state, as before the first pose.
        let anchor_age_s = self.anchor.map_or(0.0, |anchor| pose.time.secs_since(anchor.time));
        if anchor_age_s > ANCHOR_POSE_STALE_S {
            self.motion = Motion { along: None, ..self.motion };
        } else {
            let before = self.motion;
            self.use_velocity(pose, pose_interval_s);
            // Since the previous pose ξ and the offsets moved at its velocity; the mean of the
            // two is what they moved at (see "Speeding up between poses" above).
            if let (Some(old), Some(new)) = (before.along, self.motion.along) {
                let across = [0, 1].map(|i| self.motion.across[i] - before.across[i]);
                self.carry_track(new - old, across, 0.5 * pose_interval_s);
            }
        }
        self.use_relative_position(pose);
        Ok(())
    }

    fn predict(&self, now: CommonTime) -> Option<Prediction> {
        // Nothing but the prior before the first range update.
        self.devices.iter().any(|d| d.unwrapper.is_some()).then_some(())?;
        let state = self.filter.along_track();
        let x = &self.filter.x;
        let along_m = x[XI] + x[SPEED] * now.secs_since(state.time) + self.spot_along_m(now);
        let distance_m = (along_m.powi(2) + x[LEFT].powi(2) + x[UP].powi(2)).sqrt();
        let cut = self.crossing_moved(state.time, 0.0, 0.0);
        // The lock's crossing while the estimate misses the footprint.
        let crossing = cut.unwrap_or((self.setup.geometry.entry_along_m, self.setup.geometry.exit_along_m));
        let mut prediction = state.prediction(now, crossing, distance_m, EstimateMethod::Fusion)?;
        // Once the track has shown how far it strays from a straight line over each horizon,
        // that is the σ of the prediction, with the position's own uncertainty (the speed's is
        // in the measured spread).
        // Until then, the state's covariance with the filter's own process noise over the
        // horizon: the motion to come is the larger part of the error, and without it a filter
        // minutes from the spot would claim milliseconds.
        let p = &state.covariance;
        let q = self.config.accel_noise.powi(2);
        let placement = self.placement_variance() + self.carried_variance(now);
        let (entry_geometry, exit_geometry) =
            cut.map_or((0.0, 0.0), |base| self.crossing_variance(state.time, base));
        let sigma_ns = |target_m: f64, geometry: f64| {
            let horizon_s = ((target_m - state.position_m) / state.speed_mps).max(0.0);
            let variance = placement
                + geometry
                + match self.straying_m(horizon_s) {
                    Some(spread_m) => p[0][0] + spread_m * spread_m,
                    None => {
                        p[0][0]
                            + 2.0 * horizon_s * p[0][1]
                            + horizon_s.powi(2) * p[1][1]
                            + q * horizon_s.powi(3) / 3.0
                    }
                };
            super::secs_to_nanos(variance.max(0.0).sqrt() / state.speed_mps)
        };
        prediction.entry_sigma_ns = sigma_ns(crossing.0, entry_geometry);
        prediction.exit_sigma_ns = sigma_ns(crossing.1, exit_geometry);
        Some(prediction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RangeLock, Scenario};
    use std::f64::consts::{PI, TAU};
    use ultraspot_protocol::log::DeviceMount;
    use ultraspot_protocol::{DeviceId, UavId};

    /// The paper's pass, noise-free: the visitor flies east at 1 m/s along (ξ, 0, 0); the owner
    /// hovers with its master at (0, 5, 5), left of and above the track. d0 = 50.5 m at the lock.
    struct Flyby {
        setup: PassSetup,
        xi0_m: f64,
        /// Amplitude of a sideways gust in the visitor's reported velocity, at 0.5 Hz, m/s.
        gust_mps: f64,
        /// The poses' fix: on plain GNSS their positions measure nothing here.
        fix: FixKind,
        /// A constant error of the visitor's reported velocity along the track, m/s.
        velocity_bias_mps: f64,
        /// A constant error of the visitor's reported heading, rad (its true attitude is level,
        /// facing east).
        heading_error_rad: f64,
        /// Device 0 is silent over (from, until) s after the lock and comes back with its
        /// range this much longer, m: a new phase offset.
        jump: Option<(f64, f64, f64)>,
        /// The owner's poses are lost over (from, until) s after the lock, and the last one
        /// before reads this velocity along the track, m/s, while the owner stays where it is.
        owner_gap: Option<(f64, f64, f64)>,
        /// The visitor leaves a hover at the lock and reaches its 1 m/s this long after, s, at
        /// a constant acceleration (0: it passes the lock at 1 m/s).
        departure_s: f64,
    }

    const LOCK_S: f64 = 100.0;
    /// The owner's master, where it hovers, m, ENU.
    const OWNER: Enu = Enu::new(0.0, 5.0, 5.0);

    impl Flyby {
        fn new(d0_error_m: f64) -> Flyby {
            let lock = RangeLock {
                time: CommonTime::from_secs_f64(LOCK_S),
                distance_m: 50.5 + d0_error_m,
                rate_mps: 0.0,
                fix: FixKind::Rtk,
            };
            let (a, b) = (UavId::new("a").unwrap(), UavId::new("b").unwrap());
            let setup = PassSetup::paper(a, b, Scenario::OwnerHovering, lock).unwrap();
            Flyby {
                setup,
                xi0_m: -(50.5f64.powi(2) - 50.0).sqrt(),
                gust_mps: 0.0,
                fix: FixKind::Rtk,
                velocity_bias_mps: 0.0,
                heading_error_rad: 0.0,
                jump: None,
                owner_gap: None,
                departure_s: 0.0,
            }
        }

        fn visitor_at(&self, t_s: f64) -> Enu {
            let ramp_s = self.departure_s;
            let along_m = if t_s < ramp_s { 0.5 * t_s * t_s / ramp_s } else { t_s - 0.5 * ramp_s };
            Enu::new(self.xi0_m + along_m, 0.0, 0.0)
        }

        /// The visitor's true speed, m/s.
        fn speed_at(&self, t_s: f64) -> f64 {
            if t_s < self.departure_s { t_s / self.departure_s } else { 1.0 }
        }

        fn true_entry(&self) -> CommonTime {
            CommonTime::from_secs_f64(LOCK_S + (-0.9 - self.xi0_m) + 0.5 * self.departure_s)
        }

        /// The poses of both UAVs at `t_s` after the lock, the owner's first (none while its
        /// poses are lost).
        fn poses_at(&self, t_s: f64) -> Vec<Pose> {
            let time = CommonTime::from_secs_f64(LOCK_S + t_s);
            let pose = |uav: &UavId, position, velocity| Pose {
                uav: uav.clone(),
                time,
                position,
                orientation: if uav == &self.setup.visitor {
                    Quaternion::from_yaw(self.heading_error_rad)
                } else {
                    Quaternion::IDENTITY
                },
                velocity,
                fix: self.fix,
            };
            // A plain GNSS position is metres off; the fusion takes none but RTK's.
            let off = if self.fix == FixKind::Rtk { Enu::ZERO } else { Enu::new(1.5, -1.5, 3.0) };
            let owner_velocity = match self.owner_gap {
                Some((from_s, until_s, _)) if t_s > from_s && t_s < until_s => None,
                Some((from_s, _, along_mps)) if t_s > from_s - 0.05 && t_s <= from_s => {
                    Some(Enu::new(along_mps, 0.0, 0.0))
                }
                _ => Some(Enu::ZERO),
            };
            let owner = owner_velocity.map(|velocity| pose(&self.setup.owner, OWNER.add(&off), velocity));
            let gust = self.gust_mps * (TAU * 0.5 * t_s).sin();
            let velocity = Enu::new(self.speed_at(t_s) + self.velocity_bias_mps, gust, 0.0);
            let visitor = pose(&self.setup.visitor, self.visitor_at(t_s).add(&off), velocity);
            owner.into_iter().chain([visitor]).collect()
        }

        /// Feeds every device at 20 Hz and, if `poses`, RTK poses of both UAVs, up to `until_s`
        /// after the lock.
        fn feed(&self, fusion: &mut FusionEstimator, until_s: f64, poses: bool) {
            for k in 0..=(until_s * 20.0) as u32 {
                let t_s = f64::from(k) * 0.05;
                let time = CommonTime::from_secs_f64(LOCK_S + t_s);
                let body = self.visitor_at(t_s);
                if poses {
                    for pose in self.poses_at(t_s) {
                        fusion.on_pose(&pose).unwrap();
                    }
                }
                for (i, mount) in self.setup.devices.iter().enumerate() {
                    let o = mount.offset;
                    let mut range_m = OWNER.sub(&body.add(&Enu::new(o.forward, o.left, o.up))).norm();
                    if let (0, Some((from_s, until_s, step_m))) = (i, self.jump) {
                        if t_s > from_s && t_s < until_s {
                            continue;
                        }
                        range_m += if t_s >= until_s { step_m } else { 0.0 };
                    }
                    let phase_rad = PI - (PI + TAU * range_m / self.setup.lambda_m).rem_euclid(TAU);
                    let sample = WiWiSample {
                        uav: self.setup.visitor.clone(),
                        device: mount.device.clone(),
                        peer: self.setup.owner.clone(),
                        seq: k,
                        time,
                        phase_rad,
                        rssi_dbm: -60.0,
                    };
                    fusion.on_wiwi(&sample).unwrap();
                }
            }
        }

        /// Entry error of the prediction 3 s before the true entry, ms.
        fn entry_error_ms(&self, poses: bool) -> f64 {
            self.flown(poses, FusionConfig::default()).0
        }

        /// [`Flyby::entry_error_ms`] with `config`, and the fusion after it.
        fn flown(&self, poses: bool, config: FusionConfig) -> (f64, FusionEstimator) {
            let mut fusion = FusionEstimator::new(&self.setup, config).unwrap();
            let until_s = self.true_entry().secs_since(self.setup.lock.time) - 3.0;
            self.feed(&mut fusion, until_s, poses);
            let now = CommonTime::from_secs_f64(LOCK_S + until_s);
            let error_ms =
                fusion.predict(now).unwrap().entry_time.nanos_since(self.true_entry()) as f64 / 1e6;
            (error_ms, fusion)
        }
    }

    #[test]
    fn a_visitor_with_more_devices_than_the_state_holds_is_refused_at_setup() {
        let mut setup = Flyby::new(0.0).setup;
        let first = setup.devices[0].clone();
        setup.devices = (0..=MAX_DEVICES)
            .map(|i| DeviceMount { device: DeviceId::new(format!("d{i}")).unwrap(), ..first.clone() })
            .collect();
        let error = FusionEstimator::new(&setup, FusionConfig::default()).unwrap_err();
        assert_eq!(error, SetupError::TooManyDevices { count: MAX_DEVICES + 1, max: MAX_DEVICES });
        setup.devices.truncate(MAX_DEVICES);
        assert!(FusionEstimator::new(&setup, FusionConfig::default()).is_ok());
    }

    #[test]
    fn exact_ranges_and_an_exact_lock_predict_the_entry_within_a_few_ms() {
        let flyby = Flyby::new(0.0);
        let error_ms = flyby.entry_error_ms(false);
        assert!(error_ms.abs() < 5.0, "{error_ms} ms");
    }

    #[test]
    fn a_velocity_swung_sideways_by_gusts_moves_neither_the_track_nor_the_entry() {
        // ±0.2 m/s across the track swings a single pose's velocity by up to 11°: taken as the
        // track's direction, it would turn the owner's 5 m of lateral offset into ±1 m of ξ in
        // each RTK position, and its norm would read up to 2 % too fast. The frame stays the
        // pass model's; the sideways velocity moves the cross-track offsets instead.
        let calm = Flyby::new(0.0).entry_error_ms(true);
        let gusty = Flyby { gust_mps: 0.2, ..Flyby::new(0.0) }.entry_error_ms(true);
        assert!(calm.abs() < 5.0, "{calm} ms");
        assert!(gusty.abs() < 25.0, "{gusty} ms with gusts, {calm} ms without");
    }

    #[test]
    fn a_device_back_from_a_gap_with_a_new_phase_offset_is_re_anchored_not_followed() {
        // Device 0 is silent from 20 s to 21 s after the lock and comes back 10 cm (a third of
        // λ) longer: a new phase offset. Plain GNSS poses measure nothing but the velocity.
        let gnss = Flyby { fix: FixKind::Gnss, ..Flyby::new(0.0) };
        let (clean_ms, _) = gnss.flown(true, FusionConfig::default());
        let jumped = Flyby { jump: Some((20.0, 21.0, 0.10)), ..gnss };
        let (jumped_ms, fusion) = jumped.flown(true, FusionConfig::default());
        assert_eq!(fusion.reanchors(), 1);
        assert!(clean_ms.abs() < 5.0 && (jumped_ms - clean_ms).abs() < 5.0, "{clean_ms} ms, {jumped_ms} ms");
        // A step of 2 cm is under the threshold (a shadowed reading is that noisy): taken as a
        // measurement, it pulls the track.
        let small = Flyby { jump: Some((20.0, 21.0, 0.02)), ..jumped };
        let (_, fusion) = small.flown(true, FusionConfig::default());
        assert_eq!(fusion.reanchors(), 0);
    }

    /// The defaults, told the attitude the poses give is exact (no attitude states).
    fn exact_attitude() -> FusionConfig {
        FusionConfig {
            attitude_tilt_sigma_rad: 0.0,
            attitude_heading_sigma_rad: 0.0,
            ..FusionConfig::default()
        }
    }

    #[test]
    fn a_gnss_velocity_5_cm_s_fast_is_corrected_by_the_ranges_rate() {
        // Taken as it is, 5 cm/s too fast over the 46 s from the lock would carry ξ 2.3 m
        // ahead. The velocity-error state takes the difference from the ranges' rate: −19 ms
        // with the attitude known exactly, where without the state (σ 0) the prediction was
        // 180 ms early. With the default attitude states (2° of heading may be wrong) the
        // ranges explain part of the difference as a turned array: −58 ms, the price of not
        // trusting the attitude here, where it is exact.
        let biased = Flyby { fix: FixKind::Gnss, velocity_bias_mps: 0.05, ..Flyby::new(0.0) };
        let (modelled_ms, _) = biased.flown(true, exact_attitude());
        assert!(modelled_ms.abs() < 25.0, "{modelled_ms} ms");
        let (default_ms, _) = biased.flown(true, FusionConfig::default());
        assert!(default_ms.abs() < 70.0, "{default_ms} ms");
        let unmodelled = FusionConfig { gnss_velocity_bias_mps: 0.0, ..exact_attitude() };
        let (unmodelled_ms, _) = biased.flown(true, unmodelled);
        assert!(
            unmodelled_ms.abs() > 3.0 * modelled_ms.abs().max(5.0),
            "{unmodelled_ms} ms vs {modelled_ms} ms"
        );
    }

    #[test]
    fn a_heading_reported_2_degrees_off_is_taken_from_the_device_ranges() {
        // The pose says the visitor faces 2° left of where it does: the mounts, turned by it,
        // put each device 1.5 cm from where it is. The attitude states take the turn from the
        // four ranges; told the attitude is exact, the filter bends the track instead.
        let turned = Flyby { heading_error_rad: 2.0_f64.to_radians(), ..Flyby::new(0.0) };
        let (modelled_ms, fusion) = turned.flown(true, FusionConfig::default());
        let heading_rad = fusion.filter.x[ATTITUDE[2]];
        let (unmodelled_ms, _) = turned.flown(true, exact_attitude());
        // Measured: −1.0 ms with the state at −1.67° (it turns the mounts back), −24 ms without.
        assert!(modelled_ms.abs() < 5.0, "{modelled_ms} ms");
        assert!((-2.5..-1.0).contains(&heading_rad.to_degrees()), "{:.2}°", heading_rad.to_degrees());
        assert!(unmodelled_ms.abs() > 15.0, "{unmodelled_ms} ms");
    }

    #[test]
    fn a_visitor_leaving_its_hover_is_followed_as_it_speeds_up() {
        // The visitor leaves its hover at the lock and reaches its 1 m/s 5 s later (0.2 m/s²);
        // plain GNSS poses without slow velocity errors and no Wi-Wi: ξ is the velocities
        // integrated, nothing else, and must have moved 3.5 m after 6 s. Each velocity held
        // until the next pose fell 2.5 cm behind over the ramp.
        let departing = Flyby { fix: FixKind::Gnss, departure_s: 5.0, ..Flyby::new(0.0) };
        let config = FusionConfig { gnss_velocity_bias_mps: 0.0, ..exact_attitude() };
        let mut fusion = FusionEstimator::new(&departing.setup, config).unwrap();
        let start_m = fusion.state().position_m;
        for k in 0..=120 {
            for pose in departing.poses_at(f64::from(k) * 0.05) {
                fusion.on_pose(&pose).unwrap();
            }
        }
        let moved_m = fusion.state().position_m - start_m;
        let true_m = departing.visitor_at(6.0).east - departing.visitor_at(0.0).east;
        assert!(
            (true_m - 3.5).abs() < 1e-9 && (moved_m - true_m).abs() < 0.01,
            "ξ moved {moved_m:.3} m of 3.5"
        );
    }

    #[test]
    fn leaving_a_hover_on_plain_gnss_is_taken_for_speed_not_for_the_velocity_s_slow_error() {
        // From rest to 1 m/s in 1 s after the lock, on plain GNSS poses: the speed state, whose
        // process noise is the gusts', fell behind the poses' velocity by decimetres a second,
        // and the velocity's slow error (a state of 5 cm/s σ without RTK) took a part of that
        // lag, which every later prediction then ran slow by (in the simulated counter-flyby
        // at 2.5 m/s with RTK lost mid-departure it read 11 cm/s and the entry came 100–230 ms
        // late). Half a second after the departure, without the rule: 0.83 m/s.
        let departing = Flyby { fix: FixKind::Gnss, departure_s: 1.0, ..Flyby::new(0.0) };
        let mut fusion = FusionEstimator::new(&departing.setup, FusionConfig::default()).unwrap();
        departing.feed(&mut fusion, 1.5, true);
        let (speed_mps, slow_error_mps) = (fusion.filter.x[SPEED], fusion.filter.x[VELOCITY_BIAS[0]]);
        assert!((speed_mps - 1.0).abs() < 0.05, "speed {speed_mps} m/s");
        assert!(slow_error_mps.abs() < 0.015, "{slow_error_mps} m/s taken for the velocity's error");
    }

    #[test]
    fn a_slow_departure_on_plain_gnss_is_not_taken_for_the_velocity_s_slow_error() {
        // From rest to 1 m/s in 4 s, within the manoeuvre rule's 3σ: the speed state lags the
        // poses' velocity by centimetres a second all the way. The slow error is what the
        // ranges' rate says the velocity is off by, here nothing; taken from the speed's lag, as
        // the pose velocity's innovation once was, it read 2.7 cm/s at the end of the ramp.
        let departing = Flyby { fix: FixKind::Gnss, departure_s: 4.0, ..Flyby::new(0.0) };
        let mut fusion = FusionEstimator::new(&departing.setup, FusionConfig::default()).unwrap();
        departing.feed(&mut fusion, 4.0, true);
        let slow_error_mps = fusion.filter.x[VELOCITY_BIAS[0]];
        assert!(slow_error_mps.abs() < 0.005, "{slow_error_mps} m/s taken for the velocity's error");
    }

    #[test]
    fn a_velocity_held_over_lost_anchor_poses_does_not_carry_the_track_away() {
        // The owner's last pose before 1.5 s of lost poses (a fading link) read 10 cm/s along
        // the track; it hovers on where it was. Integrated as if measured at every visitor
        // pose, that velocity carried ξ 15 cm short and the filter, sure of its odometry, kept
        // the estimate late: 131 ms with σ 48 ms. While the anchor's pose is stale ξ moves at
        // the speed state instead: 49 ms, σ 32 ms (the one pose that read 10 cm/s still pulls
        // the speed).
        let gap = Flyby { owner_gap: Some((44.0, 45.5, 0.1)), ..Flyby::new(0.0) };
        let (error_ms, fusion) = gap.flown(true, FusionConfig::default());
        let until_s = gap.true_entry().secs_since(gap.setup.lock.time) - 3.0;
        let now = CommonTime::from_secs_f64(LOCK_S + until_s);
        let sigma_ms = fusion.predict(now).unwrap().entry_sigma_ns as f64 / 1e6;
        assert!(error_ms.abs() < 2.0 * sigma_ms && error_ms.abs() < 70.0, "{error_ms} ms, σ {sigma_ms} ms");
    }

    #[test]
    fn a_cross_track_offset_known_to_decimetres_widens_both_edges_of_an_off_centre_crossing() {
        // The track put 0.5 m beside the spot's centre line cuts a shorter chord; an offset
        // uncertain by 20 cm (plain GNSS, no RTK) then moves the entry one way and the exit the
        // other by as much as the along-track error, and σ must say so. It did not: the same σ
        // with the offset known to the millimetre. Now the entry σ goes from 20 to 64 ms, where
        // the 20 cm step moves each edge by 76 ms.
        let flyby = Flyby::new(0.0);
        let (_, mut fusion) = flyby.flown(true, FusionConfig::default());
        let now = fusion.filter.time;
        fusion.filter.x[LEFT] += 0.5;
        let sure = fusion.predict(now).unwrap();
        fusion.filter.p[(LEFT, LEFT)] += 0.2_f64.powi(2);
        let unsure = fusion.predict(now).unwrap();
        fusion.filter.x[LEFT] += 0.2;
        let moved = fusion.predict(now).unwrap();
        let ms = |ns: i64| ns as f64 / 1e6;
        let entry_shift_ms = ms(moved.entry_time.nanos_since(unsure.entry_time));
        let exit_shift_ms = ms(moved.exit_time.nanos_since(unsure.exit_time));
        assert!(
            entry_shift_ms * exit_shift_ms < 0.0,
            "{entry_shift_ms} ms, {exit_shift_ms} ms: apart or together"
        );
        let grown_ms = |a: i64, b: i64| (ms(a).powi(2) - ms(b).powi(2)).max(0.0).sqrt();
        let entry_grown_ms = grown_ms(unsure.entry_sigma_ns, sure.entry_sigma_ns);
        let exit_grown_ms = grown_ms(unsure.exit_sigma_ns, sure.exit_sigma_ns);
        // The linearised σ against the 20 cm step: the chord bends, so within a third.
        assert!(
            (entry_grown_ms / entry_shift_ms.abs() - 1.0).abs() < 0.35,
            "{entry_grown_ms} vs {entry_shift_ms} ms"
        );
        assert!(
            (exit_grown_ms / exit_shift_ms.abs() - 1.0).abs() < 0.35,
            "{exit_grown_ms} vs {exit_shift_ms} ms"
        );
    }

    #[test]
    fn rtk_poses_along_the_approach_correct_a_lock_distance_10_cm_off() {
        // 10 cm of range is ≈ 20 cm of ξ three seconds before the spot (dξ/dd = d/ξ ≈ 2). Phase
        // alone recovers much of it from the bend of the range curve over the approach, which
        // a constant range offset b_i cannot make, but not all.
        let flyby = Flyby::new(0.10);
        let phase_only_ms = flyby.entry_error_ms(false);
        assert!(phase_only_ms.abs() > 20.0, "{phase_only_ms} ms");
        // Exact RTK poses of both UAVs over the 46 s of approach measure ξ itself.
        let with_poses_ms = flyby.entry_error_ms(true);
        assert!(with_poses_ms.abs() < 10.0, "{with_poses_ms} ms");
    }

    #[test]
    fn a_lock_on_plain_gnss_converging_is_not_taken_for_a_straying_pass() {
        // Locked on plain GNSS a metre off, the filter's track bends towards the truth as the
        // range curve tells it, 16 cm off a straight line over 3 s here, while the visitor flies
        // straight at 1 m/s: the straying is the motion's, a few millimetres.
        let mut flyby = Flyby { fix: FixKind::Gnss, ..Flyby::new(1.0) };
        flyby.setup.lock.fix = FixKind::Gnss;
        let (_, fusion) = flyby.flown(false, FusionConfig::default());
        let bent_m = fusion.spread.sigma_m(0, 3.0).unwrap();
        let straying_m = fusion.straying_m(3.0).unwrap();
        assert!(bent_m > 0.1, "{bent_m} m: the estimate converges");
        assert!(straying_m < 0.01, "{straying_m} m");
    }

    #[test]
    fn a_late_anchor_pose_moves_the_track_by_what_its_velocity_change_missed() {
        // The owner hovers until its pose at 10.0 s; its next, stamped 10.05 s with 0.2 m/s
        // along the track, arrives after the visitor's pose of 10.05 s has moved ξ at the
        // hovering owner's velocity. The change counts from the midpoint, 10.025 s: ξ is short
        // by 0.2 m/s × 0.025 s = 5 mm (the visitor closes at 0.8 m/s now), and the offsets
        // do not move (the owner moves along the track only).
        let flyby = Flyby::new(0.0);
        let mut fusion = FusionEstimator::new(&flyby.setup, FusionConfig::default()).unwrap();
        flyby.feed(&mut fusion, 10.0, true);
        let [owner_pose, visitor_pose] = <[Pose; 2]>::try_from(flyby.poses_at(10.05)).unwrap();
        fusion.on_pose(&visitor_pose).unwrap();
        let before = fusion.filter.x;
        let moving = Pose { velocity: Enu::new(0.2, 0.0, 0.0), ..owner_pose };
        fusion.on_pose(&moving).unwrap();
        let moved_m = fusion.filter.x[XI] - before[XI];
        assert!((moved_m + 0.005).abs() < 1e-9, "{moved_m} m");
        assert!((fusion.motion.along.unwrap() - 0.8).abs() < 1e-9, "{:?}", fusion.motion);
        assert_eq!((fusion.filter.x[LEFT], fusion.filter.x[UP]), (before[LEFT], before[UP]));
        // A pose older than the one held (reordered on the link) changes nothing.
        let stale = Pose { time: CommonTime::from_secs_f64(LOCK_S + 10.0), velocity: Enu::ZERO, ..moving };
        let held = fusion.filter.x;
        fusion.on_pose(&stale).unwrap();
        assert_eq!(fusion.filter.x, held);
        assert!((fusion.motion.along.unwrap() - 0.8).abs() < 1e-9);
    }
}
