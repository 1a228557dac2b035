//! Wi-Wi phase to range.
//!
//! Convention (SPEC §3): the reported phase φ ∈ (−π, π] gives d = −(λ/2)(φ/π + K) with K the
//! integer ambiguity; K changes by 2 each time φ wraps, so one 2π turn of φ is one wavelength
//! of range: d = d_lock − (λ/2π)(φ_unwrapped − φ_lock).
//!
//! Two unwrappers:
//! - [`ContinuityUnwrapper`]: the paper's, K steps whenever consecutive *received* phases
//!   cross the ±π boundary. Correct only while the range moves less than λ/2 between two
//!   received samples (3.26 m/s at 20 Hz, half that after one drop).
//! - [`RobustUnwrapper`]: picks the whole-wavelength candidate nearest a motion-model
//!   prediction, and reports [`PhaseRange::Ambiguous`] instead of guessing when the motion
//!   bounds over the gap admit more than one candidate.

use std::f64::consts::{PI, TAU};

use ultraspot_protocol::CommonTime;

/// The paper's phase-to-range equation d = −(λ/2)(φ/π + K), m.
///
/// `phase_rad` is φ in rad, `cycles` is K (it may carry a fractional lock offset), `lambda_m` λ in m.
pub fn phase_to_range_m(phase_rad: f64, cycles: f64, lambda_m: f64) -> f64 {
    -(lambda_m / 2.0) * (phase_rad / PI + cycles)
}

/// The paper's range change Δd = −(λ/2)(Δφ/π + ΔK), m, for phase change Δφ (rad) and
/// ambiguity change ΔK.
pub fn range_change_m(phase_change_rad: f64, cycles_change: i64, lambda_m: f64) -> f64 {
    phase_to_range_m(phase_change_rad, cycles_change as f64, lambda_m)
}

/// The paper's unwrapper: d_t = d0 + Δd with K kept by phase continuity.
#[derive(Debug, Clone)]
pub struct ContinuityUnwrapper {
    lambda_m: f64,
    lock_range_m: f64,
    lock_phase_rad: f64,
    /// K − K_lock: even, steps by 2 per wrap.
    cycles_since_lock: i64,
    last_phase_rad: f64,
}

impl ContinuityUnwrapper {
    /// Locks at range `lock_range_m` (d0, m) where the phase read `lock_phase_rad`.
    pub fn new(lambda_m: f64, lock_range_m: f64, lock_phase_rad: f64) -> Self {
        Self { lambda_m, lock_range_m, lock_phase_rad, cycles_since_lock: 0, last_phase_rad: lock_phase_rad }
    }

    /// The range d_t (m) at the next received phase (rad).
    pub fn push(&mut self, phase_rad: f64) -> f64 {
        let step = phase_rad - self.last_phase_rad;
        // A jump of more than π between consecutive samples is read as a wrap: φ went through
        // ±π, and K moves by 2 the other way so that d stays continuous.
        if step > PI {
            self.cycles_since_lock -= 2;
        } else if step < -PI {
            self.cycles_since_lock += 2;
        }
        self.last_phase_rad = phase_rad;
        self.lock_range_m
            + range_change_m(phase_rad - self.lock_phase_rad, self.cycles_since_lock, self.lambda_m)
    }

    /// K − K_lock.
    pub fn cycles_since_lock(&self) -> i64 {
        self.cycles_since_lock
    }
}

/// Motion bounds of the robust unwrapper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnwrapConfig {
    /// Bound on |range rate| while no rate has been measured yet, m/s. The paper's flights
    /// stay below 2.5 m/s; at 20 Hz anything above λ/2 per 50 ms (3.26 m/s) cannot be tracked
    /// from phase alone.
    pub max_speed_mps: f64,
    /// Bound on the range acceleration over a gap, m/s². A 2.5 m/s pass at a = 7 m has
    /// v²/a ≈ 0.9 m/s² at closest approach.
    pub max_accel_mps2: f64,
    /// One σ of the range from phase noise, m.
    pub range_noise_m: f64,
    /// A resolved range this far from its prediction counts as a phase jump, m.
    pub jump_threshold_m: f64,
}

impl Default for UnwrapConfig {
    fn default() -> Self {
        Self { max_speed_mps: 3.0, max_accel_mps2: 1.0, range_noise_m: 0.003, jump_threshold_m: 0.08 }
    }
}

/// An external prediction of the range, e.g. from the other devices and the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangePrior {
    /// Predicted range, m.
    pub range_m: f64,
    /// One σ of the prediction, m.
    pub sigma_m: f64,
}

/// What one phase sample says about the range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhaseRange {
    /// One whole-wavelength candidate fits: the range, m, and how far it was from the
    /// prediction, m (a large `innovation_m` is a phase jump).
    Resolved { range_m: f64, innovation_m: f64, jumped: bool },
    /// The motion bounds over the gap admit more than one candidate; no range until a
    /// [`RangePrior`] narrows it. `window_half_width_m` is the half-width of the admitted
    /// interval, m (≥ λ/2).
    Ambiguous { window_half_width_m: f64 },
}

#[derive(Debug, Clone, Copy)]
struct Resolved {
    time: CommonTime,
    range_m: f64,
}

#[derive(Debug, Clone, Copy)]
struct Rate {
    mps: f64,
    /// Bound-like uncertainty of `mps`, m/s.
    sigma_mps: f64,
}

/// Phase unwrapping that survives bursty loss: K comes from a motion model, not continuity.
#[derive(Debug, Clone)]
pub struct RobustUnwrapper {
    config: UnwrapConfig,
    lambda_m: f64,
    lock_range_m: f64,
    lock_phase_rad: f64,
    last: Resolved,
    rate: Option<Rate>,
}

impl RobustUnwrapper {
    /// Locks at `time` where the phase read `lock_phase_rad` (rad) at range `lock_range_m` (m).
    pub fn new(
        config: UnwrapConfig,
        lambda_m: f64,
        time: CommonTime,
        lock_range_m: f64,
        lock_phase_rad: f64,
    ) -> Self {
        Self {
            config,
            lambda_m,
            lock_range_m,
            lock_phase_rad,
            last: Resolved { time, range_m: lock_range_m },
            rate: None,
        }
    }

    /// Resolves the phase (rad) received at `time`, optionally helped by an external prior.
    pub fn push(&mut self, time: CommonTime, phase_rad: f64, prior: Option<RangePrior>) -> PhaseRange {
        let gap_s = time.secs_since(self.last.time).max(0.0);
        let (own_centre_m, own_half_width_m) = self.own_window(gap_s);
        let (centre_m, half_width_m) = match prior {
            Some(p) if 3.0 * p.sigma_m < own_half_width_m => (p.range_m, 3.0 * p.sigma_m),
            _ => (own_centre_m, own_half_width_m),
        };
        if half_width_m >= self.lambda_m / 2.0 {
            return PhaseRange::Ambiguous { window_half_width_m: half_width_m };
        }
        let range_m = self.candidate_nearest(phase_rad, centre_m);
        let previous = self.last;
        let elapsed_s = time.secs_since(previous.time);
        if elapsed_s > 0.0 {
            // The rate measured over an interval is its mid-interval value: at the end it may
            // be off by up to a_max·Δt/2, on top of the noise of two ranges.
            self.rate = Some(Rate {
                mps: (range_m - previous.range_m) / elapsed_s,
                sigma_mps: std::f64::consts::SQRT_2 * self.config.range_noise_m / elapsed_s
                    + self.config.max_accel_mps2 * elapsed_s / 2.0,
            });
        }
        self.last = Resolved { time, range_m };
        let innovation_m = range_m - centre_m;
        PhaseRange::Resolved {
            range_m,
            innovation_m,
            jumped: innovation_m.abs() > self.config.jump_threshold_m,
        }
    }

    /// Moves the lock to a range known from elsewhere (m) at `time`, e.g. after an ambiguity.
    pub fn relock(&mut self, time: CommonTime, range_m: f64, phase_rad: f64) {
        *self = Self::new(self.config, self.lambda_m, time, range_m, phase_rad);
    }

    /// The last resolved range, m, and when.
    pub fn last_range(&self) -> (CommonTime, f64) {
        (self.last.time, self.last.range_m)
    }

    /// Prediction centre and half-width of the admitted interval after `gap_s` seconds, m.
    fn own_window(&self, gap_s: f64) -> (f64, f64) {
        let noise_m = 3.0 * self.config.range_noise_m;
        match self.rate {
            Some(rate) => (
                self.last.range_m + rate.mps * gap_s,
                rate.sigma_mps * gap_s + 0.5 * self.config.max_accel_mps2 * gap_s * gap_s + noise_m,
            ),
            None => (self.last.range_m, self.config.max_speed_mps * gap_s + noise_m),
        }
    }

    /// The range d_lock − (λ/2π)(φ + 2πn − φ_lock) with the integer n that brings it nearest `centre_m`.
    fn candidate_nearest(&self, phase_rad: f64, centre_m: f64) -> f64 {
        let base_m = self.lock_range_m - self.lambda_m / TAU * (phase_rad - self.lock_phase_rad);
        let turns = ((base_m - centre_m) / self.lambda_m).round();
        base_m - turns * self.lambda_m
    }
}

/// Wraps an angle into (−π, π], rad.
pub fn wrap_phase(phase_rad: f64) -> f64 {
    let wrapped = phase_rad.rem_euclid(TAU);
    if wrapped > PI { wrapped - TAU } else { wrapped }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use ultraspot_protocol::WIWI_WAVELENGTH_M;

    const LAMBDA: f64 = 0.3;

    /// The simulator's convention: φ = wrap(φ0 − 2π·d/λ), λ = 0.3 m for round numbers.
    fn phase_at(range_m: f64) -> f64 {
        phase_with(LAMBDA, range_m)
    }

    fn phase_with(lambda_m: f64, range_m: f64) -> f64 {
        wrap_phase(0.7 - TAU * range_m / lambda_m)
    }

    #[test]
    fn paper_phase_equation() {
        // φ = −π/2, K = −100, λ = 0.3 m: d = −0.15·(−0.5 − 100) = 0.15·100.5 = 15.075 m.
        assert!((phase_to_range_m(-PI / 2.0, -100.0, LAMBDA) - 15.075).abs() < 1e-12);
        // Δφ = π/3, ΔK = 2: Δd = −0.15·(1/3 + 2) = −0.35 m.
        assert!((range_change_m(PI / 3.0, 2, LAMBDA) + 0.35).abs() < 1e-12);
    }

    #[test]
    fn continuity_unwrapper_steps_k_by_two_at_each_wrap() {
        // Receding 1 m at 1 mm per sample. Range up means φ down, so each wrap is a +2π jump
        // and K drops by 2; in all ΔK = −2·Δd/λ − Δφ/π = −6.67 − Δφ/π, an even integer.
        let (start, end) = (50.5, 51.5);
        let mut unwrapper = ContinuityUnwrapper::new(LAMBDA, start, phase_at(start));
        let mut range = 0.0;
        for i in 1..=1000 {
            range = unwrapper.push(phase_at(start + i as f64 * 0.001));
        }
        assert!((range - end).abs() < 1e-9, "{range}");
        let expected =
            (-2.0 * (end - start) / LAMBDA - (phase_at(end) - phase_at(start)) / PI).round() as i64;
        assert_eq!(unwrapper.cycles_since_lock(), expected);
        assert!(expected == -6 || expected == -8, "{expected}");
    }

    #[test]
    fn continuity_unwrapper_aliases_above_half_a_wavelength_per_sample() {
        // 0.2 m per sample (> λ/2 = 0.15 m): the paper's unwrapper reads it as −0.1 m.
        let mut unwrapper = ContinuityUnwrapper::new(LAMBDA, 50.0, phase_at(50.0));
        assert!((unwrapper.push(phase_at(50.2)) - 49.9).abs() < 1e-9);
    }

    #[test]
    fn robust_unwrapper_tracks_a_rate_the_paper_aliases() {
        // 4 m/s at 20 Hz is 0.2 m per sample. A prior resolves the first step, then the measured
        // rate carries on.
        let config = UnwrapConfig::default();
        let t = |i: i64| CommonTime::from_nanos(i * 50_000_000);
        let mut unwrapper = RobustUnwrapper::new(config, LAMBDA, t(0), 50.0, phase_at(50.0));
        let prior = RangePrior { range_m: 50.2, sigma_m: 0.02 };
        assert!(matches!(unwrapper.push(t(1), phase_at(50.2), Some(prior)), PhaseRange::Resolved { .. }));
        for i in 2..40 {
            let truth = 50.0 + 0.2 * i as f64;
            match unwrapper.push(t(i), phase_at(truth), None) {
                PhaseRange::Resolved { range_m, .. } => assert!((range_m - truth).abs() < 1e-6),
                other => panic!("sample {i}: {other:?}"),
            }
        }
    }

    /// The real Wi-Wi wavelength: the default speed bound (3 m/s) is set against its λ/2 per 50 ms.
    fn phase(range_m: f64) -> f64 {
        phase_with(WIWI_WAVELENGTH_M, range_m)
    }

    /// A fly-by: d(t) = √(a² + (x0 − v·t)²), sampled at 20 Hz.
    fn flyby_range(speed_mps: f64, t_s: f64) -> f64 {
        50.0_f64.sqrt().hypot(30.0 - speed_mps * t_s)
    }

    /// Indices of the samples kept after the lock (index 0): never more than `max_run` drops in
    /// a row, and sample 1 always arrives, so that a first range rate is measured before any
    /// gap (without a rate only the speed bound applies, and it bridges no gap at all).
    fn kept(drops: &[bool], max_run: usize) -> Vec<usize> {
        let mut run = 0;
        (1..drops.len())
            .filter(|&i| {
                run = if i > 1 && drops[i] && run < max_run { run + 1 } else { 0 };
                run == 0
            })
            .collect()
    }

    proptest! {
        #[test]
        fn recovers_range_within_1_cm_under_heavy_loss_with_bounded_gaps(
            speed in 0.3f64..2.5,
            drop_rate in 0.0f64..0.8,
            coins in proptest::collection::vec(0.0f64..1.0, 600),
        ) {
            // Up to 5 dropped in a row (0.3 s gap): within what a 1 m/s² bound allows.
            let drops: Vec<bool> = coins.iter().map(|&c| c < drop_rate).collect();
            let range_at = |i: usize| flyby_range(speed, i as f64 * 0.05);
            let mut unwrapper = RobustUnwrapper::new(
                UnwrapConfig::default(), WIWI_WAVELENGTH_M, CommonTime::EPOCH, range_at(0), phase(range_at(0)));
            for i in kept(&drops, 5) {
                let time = CommonTime::from_nanos(i as i64 * 50_000_000);
                match unwrapper.push(time, phase(range_at(i)), None) {
                    PhaseRange::Resolved { range_m, .. } =>
                        prop_assert!((range_m - range_at(i)).abs() < 0.01, "sample {i}: {range_m} vs {}", range_at(i)),
                    PhaseRange::Ambiguous { .. } => prop_assert!(false, "ambiguous at sample {i}"),
                }
            }
        }

        #[test]
        fn flags_ambiguity_after_a_gap_the_bounds_cannot_bridge(
            speed in 0.3f64..2.5,
            gap_s in 1.2f64..5.0,
        ) {
            // Over ≥ 1.2 s a 1 m/s² bound admits ±0.72 m, several wavelengths: no silent guess,
            // and still none at the next sample without a prior.
            let t0 = 0.5;
            let mut unwrapper = RobustUnwrapper::new(
                UnwrapConfig::default(), WIWI_WAVELENGTH_M, CommonTime::EPOCH, flyby_range(speed, 0.0), phase(flyby_range(speed, 0.0)));
            for i in 1..=10 {
                let t = i as f64 * 0.05;
                let _ = unwrapper.push(CommonTime::from_secs_f64(t), phase(flyby_range(speed, t)), None);
            }
            for t in [t0 + gap_s, t0 + gap_s + 0.05] {
                let reading = unwrapper.push(CommonTime::from_secs_f64(t), phase(flyby_range(speed, t)), None);
                prop_assert!(matches!(reading, PhaseRange::Ambiguous { .. }), "{reading:?}");
            }
            // A prior from the other devices resolves it again.
            let t = t0 + gap_s + 0.1;
            let truth = flyby_range(speed, t);
            let prior = RangePrior { range_m: truth + 0.02, sigma_m: 0.03 };
            match unwrapper.push(CommonTime::from_secs_f64(t), phase(truth), Some(prior)) {
                PhaseRange::Resolved { range_m, .. } => prop_assert!((range_m - truth).abs() < 0.01),
                other => prop_assert!(false, "{other:?}"),
            }
        }
    }
}
