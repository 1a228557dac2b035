//! The paper's estimator (§III-C), implemented exactly as written, as the baseline.
//!
//! Reading of the printed equations (binding, SPEC §3), with a = √(h² + r²):
//! - Scenario 1 (owner hovers). √(d0² − a²) − √(d_t² − a²) is the along-track distance
//!   *flown* since the lock; √(d_t² − a²) is what *remains* to the spot centre. The printed
//!   v_s = (√(d0²−a²) − p_sc − p_s)/(t − s) is read as (flown(t) − flown(s))/(t − s).
//! - Scenario 2 (both fly at equal speed towards each other): each covers half the gap, so
//!   p_sc = √(d_t² − a²)/2 remains and v_s = (p_sc(s) − p_sc(t))/(t − s).
//! - Both: t_ent, t_exit = (remaining ∓ w)/v_s, durations from the instant t of d_t.
//!
//! Which devices give d_t (paper §III-B and Fig. 15, 17): every device keeps its own
//! continuity unwrapping and d_t,i = d0 + Δd_i, and the distance used is *the average of the
//! estimated distances of the four Wi-Wi devices* (Fig. 15). d0 is the body-centre distance
//! from RTK, and only the average of a symmetric set of antennas has the body centre's range
//! change (to first order: the antenna offsets, ±0.3 m along the line of sight at the lock,
//! cancel in the mean). Devices with abnormal data are left out ("data from other Wi-Wi
//! devices exhibiting more reliable metrics will be prioritized"): a device that ever jumped
//! (a step more than λ/4 off the step its last range rate predicts: a slip is off by λ, a
//! dropped sample at flight speed is not) carries that wrong K to the end of the flight, so it never counts again. If every
//! device jumped, the best by [`diversity`](super::diversity) score stands alone.

use std::collections::VecDeque;

use ultraspot_protocol::{CommonTime, EstimateMethod, WiWiSample};

use super::diversity::{DeviceQuality, DiversityConfig, best_device};
use super::phase::ContinuityUnwrapper;
use super::{
    InputError, PassEstimator, PassSetup, Prediction, ReferenceInstant, Scenario, SetupError, secs_to_nanos,
};

/// A range measured at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeAt {
    pub time: CommonTime,
    /// m.
    pub range_m: f64,
}

/// Whether `next` is a phase jump after `history`: its step from the last range is more than
/// λ/4 (m) away from the step the last range rate predicts over the same interval. A gap of a
/// few samples at 1 m/s is a step of 0.1–0.2 m but no jump; a continuity slip is off by λ.
pub fn is_jump(history: &VecDeque<RangeAt>, next: RangeAt, lambda_m: f64) -> bool {
    let mut recent = history.iter().rev();
    let Some(last) = recent.next() else { return false };
    let rate_mps = recent
        .next()
        .map_or(0.0, |before| (last.range_m - before.range_m) / last.time.secs_since(before.time));
    let expected_m = rate_mps * next.time.secs_since(last.time);
    (next.range_m - last.range_m - expected_m).abs() > lambda_m / 4.0
}

/// The mean range and the mean instant of `ranges` (not empty).
fn mean_range(ranges: impl Iterator<Item = RangeAt>) -> RangeAt {
    let (mut n, mut nanos, mut range_m) = (0i64, 0i128, 0.0);
    for r in ranges {
        n += 1;
        nanos += i128::from(r.time.as_nanos());
        range_m += r.range_m;
    }
    RangeAt { time: CommonTime::from_nanos((nanos / i128::from(n)) as i64), range_m: range_m / n as f64 }
}

/// Along-track distance from the closest-approach point, √(d² − a²), m; 0 inside a.
pub fn along_track_m(range_m: f64, closest_approach_m: f64) -> f64 {
    (range_m * range_m - closest_approach_m * closest_approach_m).max(0.0).sqrt()
}

/// Scenario 1: along-track distance flown since the lock, √(d0² − a²) − √(d_t² − a²), m.
pub fn hovering_flown_m(lock_range_m: f64, range_m: f64, closest_approach_m: f64) -> f64 {
    along_track_m(lock_range_m, closest_approach_m) - along_track_m(range_m, closest_approach_m)
}

/// Scenario 1: v_s = (flown(t) − flown(s))/(t − s), m/s.
pub fn hovering_speed_mps(
    lock_range_m: f64,
    closest_approach_m: f64,
    reference: RangeAt,
    current: RangeAt,
) -> f64 {
    let flown = |r: RangeAt| hovering_flown_m(lock_range_m, r.range_m, closest_approach_m);
    (flown(current) - flown(reference)) / current.time.secs_since(reference.time)
}

/// Scenario 2: distance still to fly to the meeting point, p_sc = √(d_t² − a²)/2, m.
pub fn counter_remaining_m(range_m: f64, closest_approach_m: f64) -> f64 {
    along_track_m(range_m, closest_approach_m) / 2.0
}

/// Scenario 2: v_s = (p_sc(s) − p_sc(t))/(t − s), m/s.
pub fn counter_speed_mps(closest_approach_m: f64, reference: RangeAt, current: RangeAt) -> f64 {
    let remaining = |r: RangeAt| counter_remaining_m(r.range_m, closest_approach_m);
    (remaining(reference) - remaining(current)) / current.time.secs_since(reference.time)
}

/// t_ent, t_exit = (remaining ∓ w)/v_s, s from now; `None` unless approaching (v_s > 0).
pub fn entry_exit_durations_s(remaining_m: f64, half_width_m: f64, speed_mps: f64) -> Option<(f64, f64)> {
    (speed_mps > 0.0 && speed_mps.is_finite())
        .then(|| ((remaining_m - half_width_m) / speed_mps, (remaining_m + half_width_m) / speed_mps))
}

/// Parameters of the paper baseline that the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperConfig {
    /// One σ of a phase range, m; only used for the first-order σ of the predictions (the
    /// paper reports none).
    pub range_noise_m: f64,
    pub diversity: DiversityConfig,
}

impl Default for PaperConfig {
    fn default() -> Self {
        Self { range_noise_m: 0.003, diversity: DiversityConfig::default() }
    }
}

#[derive(Debug, Clone)]
struct DeviceTrack {
    unwrapper: ContinuityUnwrapper,
    /// Ranges back to the reference instant (and one before it).
    history: VecDeque<RangeAt>,
    quality: DeviceQuality,
    /// A phase jump since the lock: d_t,i is off by whole wavelengths from then on.
    slipped: bool,
}

/// The paper's Wi-Wi estimator for scenario 1 or 2, whichever the setup says.
#[derive(Debug, Clone)]
pub struct PaperEstimator {
    setup: PassSetup,
    config: PaperConfig,
    devices: Vec<Option<DeviceTrack>>,
}

impl PaperEstimator {
    pub fn new(setup: &PassSetup, config: PaperConfig) -> Result<Self, SetupError> {
        setup.validate()?;
        if setup.devices.is_empty() {
            return Err(SetupError::NoDevices);
        }
        Ok(Self { setup: setup.clone(), config, devices: vec![None; setup.devices.len()] })
    }

    /// The paper's d_t now and at the reference instant s: the mean over the reliable devices
    /// (see the module doc) of their latest range and of their range at s, with the mean of
    /// their instants.
    fn averaged_ranges(&self, now: CommonTime) -> Option<(RangeAt, RangeAt)> {
        let pairs: Vec<(RangeAt, RangeAt)> = self
            .devices
            .iter()
            .flatten()
            .filter(|t| !t.slipped && t.quality.score(now) > 0.0)
            .filter_map(|t| self.current_and_reference(t))
            .collect();
        if !pairs.is_empty() {
            let mean = |pick: fn(&(RangeAt, RangeAt)) -> RangeAt| mean_range(pairs.iter().map(pick));
            return Some((mean(|p| p.0), mean(|p| p.1)));
        }
        let scores: Vec<f64> =
            self.devices.iter().map(|d| d.as_ref().map_or(0.0, |t| t.quality.score(now))).collect();
        self.current_and_reference(self.devices[best_device(&scores)?].as_ref()?)
    }

    fn current_and_reference(&self, track: &DeviceTrack) -> Option<(RangeAt, RangeAt)> {
        let current = *track.history.back()?;
        Some((current, self.reference_for(&track.history, current)?))
    }

    fn reference_for(&self, history: &VecDeque<RangeAt>, current: RangeAt) -> Option<RangeAt> {
        match self.setup.reference {
            ReferenceInstant::Lag { lag_ns } => {
                history.iter().rev().find(|r| current.time.nanos_since(r.time) >= lag_ns).copied()
            }
            ReferenceInstant::At(_) => history.front().copied().filter(|r| r.time < current.time),
        }
    }
}

impl PassEstimator for PaperEstimator {
    fn method(&self) -> EstimateMethod {
        match self.setup.scenario {
            Scenario::OwnerHovering => EstimateMethod::PaperHovering,
            Scenario::CounterDirectional => EstimateMethod::PaperCounterDirectional,
        }
    }

    fn on_wiwi(&mut self, sample: &WiWiSample) -> Result<(), InputError> {
        let Some(index) = self.setup.admit(sample)? else {
            return Ok(());
        };
        let (lambda_m, lock, reference) = (self.setup.lambda_m, self.setup.lock, self.setup.reference);
        let diversity = self.config.diversity;
        let track = self.devices[index].get_or_insert_with(|| DeviceTrack {
            // d0 as the fixes give it at the lock, carried to this first report.
            unwrapper: ContinuityUnwrapper::new(lambda_m, lock.distance_at(sample.time), sample.phase_rad),
            history: VecDeque::new(),
            quality: DeviceQuality::new(diversity),
            slipped: false,
        });
        if track.history.back().is_some_and(|last| sample.time <= last.time) {
            return Err(InputError::OutOfOrder);
        }
        let range_m = track.unwrapper.push(sample.phase_rad);
        let jumped = is_jump(&track.history, RangeAt { time: sample.time, range_m }, lambda_m);
        track.quality.observe(sample.seq, sample.time, sample.rssi_dbm, jumped);
        track.slipped |= jumped;
        track.history.push_back(RangeAt { time: sample.time, range_m });
        match reference {
            // Keep the newest sample that is at least the lag old, and everything after it.
            ReferenceInstant::Lag { lag_ns } => {
                while track.history.get(1).is_some_and(|r| sample.time.nanos_since(r.time) >= lag_ns) {
                    track.history.pop_front();
                }
            }
            // Keep the first sample at or after s, and the latest.
            ReferenceInstant::At(s) => {
                while track.history.front().is_some_and(|r| r.time < s) {
                    track.history.pop_front();
                }
                while track.history.len() > 2 {
                    let _ = track.history.remove(1);
                }
            }
        }
        Ok(())
    }

    fn predict(&self, now: CommonTime) -> Option<Prediction> {
        let (current, reference) = self.averaged_ranges(now)?;
        let a = self.setup.geometry.closest_approach_m();
        // A spot that is not straight across from the master (the ground stations ranged
        // against the first one's master) lies `spot_along_m` beyond the point the paper's
        // √(d² − a²) measures to.
        let beyond_m = self.setup.geometry.spot_along_m;
        let (remaining_m, speed_mps) = match self.setup.scenario {
            Scenario::OwnerHovering => (
                along_track_m(current.range_m, a) + beyond_m,
                hovering_speed_mps(self.setup.lock.distance_m, a, reference, current),
            ),
            Scenario::CounterDirectional => (
                counter_remaining_m(current.range_m, a) + beyond_m / 2.0,
                counter_speed_mps(a, reference, current),
            ),
        };
        let (entry_s, exit_s) =
            entry_exit_durations_s(remaining_m, self.setup.geometry.half_width_m, speed_mps)?;
        // First order: two ranges σ apart over t − s, mapped to along-track by dp/dd = d/p,
        // give σ(v_s); σ(t) = t·σ(v_s)/v_s.
        let baseline_s = current.time.secs_since(reference.time);
        let gain = current.range_m / (remaining_m * self.setup.scenario.closing_factor()).max(1e-3);
        let speed_sigma = std::f64::consts::SQRT_2 * self.config.range_noise_m * gain / baseline_s;
        let sigma_ns = |duration_s: f64| secs_to_nanos((duration_s * speed_sigma / speed_mps).abs());
        Some(Prediction {
            time: now,
            entry_time: current.time + secs_to_nanos(entry_s),
            exit_time: current.time + secs_to_nanos(exit_s),
            entry_sigma_ns: sigma_ns(entry_s),
            exit_sigma_ns: sigma_ns(exit_s),
            distance_m: current.range_m,
            method: self.method(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's geometry: a = √(5² + 5²) = √50, d0 = 50.5 m, w = 0.9 m.
    const A: f64 = 7.0710678118654755;
    const D0: f64 = 50.5;
    const W: f64 = 0.9;

    /// Ranges chosen so that √(d² − a²) is round: d² = 50 + p².
    fn range_with_along_track(p: f64) -> f64 {
        (50.0 + p * p).sqrt()
    }

    fn at(secs: f64, range_m: f64) -> RangeAt {
        RangeAt { time: CommonTime::from_secs_f64(100.0 + secs), range_m }
    }

    #[test]
    fn along_track_is_the_leg_of_the_range_triangle() {
        // √(50.5² − 50) = √2500.25 = 50.0025 m.
        assert!((along_track_m(D0, A) - 50.002_499_937_5).abs() < 1e-9);
        assert_eq!(along_track_m(7.0, A), 0.0, "inside a: clamped, not NaN");
    }

    #[test]
    fn scenario_1_flown_distance() {
        // d_t with √(d_t² − a²) = 4 m: flown = 50.0025 − 4 = 46.0025 m.
        let flown = hovering_flown_m(D0, range_with_along_track(4.0), A);
        assert!((flown - 46.002_499_937_5).abs() < 1e-9, "{flown}");
    }

    #[test]
    fn scenario_1_speed_and_times() {
        // s: 5 m to go, t = s + 2 s: 4 m to go. flown(t) − flown(s) = 46.0025 − 45.0025 = 1 m;
        // v_s = 1/2 = 0.5 m/s. t_ent = (4 − 0.9)/0.5 = 6.2 s, t_exit = (4 + 0.9)/0.5 = 9.8 s.
        let (s, t) = (at(0.0, range_with_along_track(5.0)), at(2.0, range_with_along_track(4.0)));
        let v = hovering_speed_mps(D0, A, s, t);
        assert!((v - 0.5).abs() < 1e-9, "{v}");
        let (entry, exit) = entry_exit_durations_s(along_track_m(t.range_m, A), W, v).unwrap();
        assert!((entry - 6.2).abs() < 1e-9 && (exit - 9.8).abs() < 1e-9, "{entry} {exit}");
    }

    #[test]
    fn scenario_2_remaining_speed_and_times() {
        // p_sc(s) = 5/2 = 2.5 m, p_sc(t) = 4/2 = 2 m, t − s = 1 s: v_s = 0.5 m/s.
        // t_ent = (2 − 0.9)/0.5 = 2.2 s, t_exit = (2 + 0.9)/0.5 = 5.8 s.
        let (s, t) = (at(0.0, range_with_along_track(5.0)), at(1.0, range_with_along_track(4.0)));
        assert!((counter_remaining_m(t.range_m, A) - 2.0).abs() < 1e-9);
        let v = counter_speed_mps(A, s, t);
        assert!((v - 0.5).abs() < 1e-9, "{v}");
        let (entry, exit) = entry_exit_durations_s(counter_remaining_m(t.range_m, A), W, v).unwrap();
        assert!((entry - 2.2).abs() < 1e-9 && (exit - 5.8).abs() < 1e-9, "{entry} {exit}");
    }

    #[test]
    fn a_dropped_sample_is_no_jump_but_a_whole_wavelength_slip_is() {
        // Closing at 1 m/s, 20 Hz: two samples dropped make a 0.15 m step, as the rate predicts.
        let lambda = 0.3259;
        let history: VecDeque<RangeAt> = [at(0.0, 20.0), at(0.05, 19.95)].into();
        assert!(!is_jump(&history, at(0.2, 19.8), lambda));
        assert!(is_jump(&history, at(0.2, 19.8 + lambda), lambda), "a continuity slip of λ");
        assert!(!is_jump(&VecDeque::new(), at(0.0, 20.0), lambda), "nothing to compare with");
    }

    /// One report of device `wiwi-0<device>` of the paper's setup at range `range_m`.
    fn report(setup: &PassSetup, device: usize, seq: u32, range_m: f64) -> WiWiSample {
        let phase = std::f64::consts::PI
            - (std::f64::consts::PI + std::f64::consts::TAU * range_m / setup.lambda_m)
                .rem_euclid(std::f64::consts::TAU);
        WiWiSample {
            uav: setup.visitor.clone(),
            device: setup.devices[device].device.clone(),
            peer: setup.owner.clone(),
            seq,
            time: setup.lock.time + i64::from(seq) * 50_000_000,
            phase_rad: phase,
            rssi_dbm: -60.0,
        }
    }

    #[test]
    fn the_distance_is_the_mean_of_the_devices_that_never_jumped() {
        use crate::RangeLock;
        use ultraspot_protocol::UavId;
        let lock = RangeLock {
            time: CommonTime::from_secs_f64(100.0),
            distance_m: D0,
            rate_mps: 0.0,
            fix: ultraspot_protocol::FixKind::Rtk,
        };
        let (a, b) = (UavId::new("a").unwrap(), UavId::new("b").unwrap());
        let setup = PassSetup::paper(a, b, Scenario::OwnerHovering, lock).unwrap();
        let mut paper = PaperEstimator::new(&setup, PaperConfig::default()).unwrap();
        // Both devices close at 1 m/s; each has d_t = d0 + Δd from its own phase.
        let range = |seq: u32| D0 - 0.05 * f64::from(seq);
        for seq in 0..=40 {
            paper.on_wiwi(&report(&setup, 0, seq, range(seq))).unwrap();
            paper.on_wiwi(&report(&setup, 1, seq, range(seq) + if seq > 0 { 0.02 } else { 0.0 })).unwrap();
        }
        let now = setup.lock.time + 40 * 50_000_000;
        let p = paper.predict(now).unwrap();
        assert!((p.distance_m - (range(40) + 0.01)).abs() < 1e-6, "the mean of both: {}", p.distance_m);
        // Device 2 misses 8 reports: continuity reads the 0.45 m step as 0.124 m, a slip of λ.
        for seq in 41..=60 {
            paper.on_wiwi(&report(&setup, 0, seq, range(seq))).unwrap();
            if seq > 48 {
                paper.on_wiwi(&report(&setup, 1, seq, range(seq) + 0.02)).unwrap();
            }
        }
        let p = paper.predict(setup.lock.time + 60 * 50_000_000).unwrap();
        assert!((p.distance_m - range(60)).abs() < 1e-6, "device 1 alone: {}", p.distance_m);
    }

    #[test]
    fn no_times_unless_approaching() {
        assert_eq!(entry_exit_durations_s(4.0, W, 0.0), None);
        assert_eq!(entry_exit_durations_s(4.0, W, -1.0), None);
    }
}
