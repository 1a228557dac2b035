//! How far a pass strays from a straight line, learned from the estimator's own track.
//!
//! A constant-velocity filter predicts the entry by extrapolating its position and speed. What
//! makes that prediction wrong is mostly the motion to come — wind and the autopilot's position
//! hold — which no state covariance knows: the filter's process noise is a tuning, and the
//! same value is far too large in calm air and too small in gusts. So the spread of the
//! extrapolation over each horizon is measured instead: every [`STEP_NS`] the filter's
//! along-track position and speed are kept, and each new position is compared with the
//! straight line drawn from the one kept `h` earlier, for h = 0.25 s … 8 s. The mean square
//! of the misses of the last [`WINDOW`] steps is the variance of a prediction over `h`: a σ
//! honest for the air the UAV is flying in now. A manoeuvre (the speed changing by more than
//! [`MANOEUVRE_SPEED_CHANGE_MPS`] within 2 s: leaving a hover, a new cruise speed) starts every
//! horizon anew: the departure's acceleration misses a straight line by half a metre a second,
//! and kept for its window it made σ hundreds of ms at 2–2.5 m/s for errors of ten
//! (scenarios/README.md, "Forgetting a manoeuvre").
//!
//! Fixed arrays only: observing allocates nothing.

use ultraspot_protocol::CommonTime;

/// Spacing of the positions kept, ns.
pub const STEP_NS: i64 = 250_000_000;
/// The horizons measured, in steps: 0.25, 0.5, 1, 2, 4 and 8 s.
const HORIZON_STEPS: [usize; 6] = [1, 2, 4, 8, 16, 32];
/// Positions kept: the longest horizon and the newest.
const RING: usize = 33;
/// The misses of each horizon kept: the last 10 s of them.
pub const WINDOW: usize = 40;
/// A horizon is trusted after this many observations.
pub const MIN_OBSERVATIONS: usize = 8;
/// A speed that changed by more than this (m/s) within 2 s is a manoeuvre (leaving a hover, a
/// change of cruise speed): every horizon starts anew after it.
pub const MANOEUVRE_SPEED_CHANGE_MPS: f64 = 0.5;
/// The 2 s of [`MANOEUVRE_SPEED_CHANGE_MPS`], in steps.
const MANOEUVRE_STEPS: usize = 8;

/// The spread of straight-line extrapolation per horizon, of `TRACKS` position tracks observed
/// at the same instants with one speed (the estimator's track, and the same less what the
/// measurements corrected it by).
#[derive(Debug, Clone)]
pub struct HorizonSpread<const TRACKS: usize> {
    /// (time, the tracks' positions m, speed m/s), oldest first from `head`.
    kept: [(CommonTime, [f64; TRACKS], f64); RING],
    len: usize,
    head: usize,
    /// Each track's and horizon's squared misses, m², the newest at `observations % WINDOW`.
    misses: [[[f64; WINDOW]; HORIZON_STEPS.len()]; TRACKS],
    /// Their sums, kept as misses come and go: a prediction asks for σ at every sample.
    sums: [[f64; HORIZON_STEPS.len()]; TRACKS],
    observations: [usize; HORIZON_STEPS.len()],
    /// The speeds of the last [`MANOEUVRE_STEPS`] steps kept, m/s, the next to replace at
    /// `speeds_seen % MANOEUVRE_STEPS`.
    speeds: [f64; MANOEUVRE_STEPS],
    speeds_seen: usize,
}

impl<const TRACKS: usize> Default for HorizonSpread<TRACKS> {
    fn default() -> Self {
        HorizonSpread {
            kept: [(CommonTime::EPOCH, [0.0; TRACKS], 0.0); RING],
            len: 0,
            head: 0,
            misses: [[[0.0; WINDOW]; HORIZON_STEPS.len()]; TRACKS],
            sums: [[0.0; HORIZON_STEPS.len()]; TRACKS],
            observations: [0; HORIZON_STEPS.len()],
            speeds: [0.0; MANOEUVRE_STEPS],
            speeds_seen: 0,
        }
    }
}

impl<const TRACKS: usize> HorizonSpread<TRACKS> {
    /// The tracks' positions (m) and the speed (m/s) at `time`; kept once a step has passed
    /// since the last ones kept, and compared with the lines drawn from the older ones.
    pub fn observe(&mut self, time: CommonTime, positions_m: [f64; TRACKS], speed_mps: f64) {
        if self.len > 0 && time.nanos_since(self.newest().0) < STEP_NS {
            return;
        }
        // The speeds of the last 2 s outlive a reset: the horizons start anew until the
        // manoeuvre is 2 s over.
        let slot = self.speeds_seen % MANOEUVRE_STEPS;
        let then_mps = (self.speeds_seen >= MANOEUVRE_STEPS).then_some(self.speeds[slot]);
        self.speeds[slot] = speed_mps;
        self.speeds_seen += 1;
        if then_mps.is_some_and(|then| (speed_mps - then).abs() > MANOEUVRE_SPEED_CHANGE_MPS) {
            *self = HorizonSpread {
                speeds: self.speeds,
                speeds_seen: self.speeds_seen,
                ..HorizonSpread::default()
            };
        }
        for (bin, &steps) in HORIZON_STEPS.iter().enumerate() {
            let Some(&(then, from_m, at_mps)) = self.back(steps - 1) else { continue };
            let slot = self.observations[bin] % WINDOW;
            let elapsed_s = time.secs_since(then);
            for track in 0..TRACKS {
                let miss_m = positions_m[track] - (from_m[track] + at_mps * elapsed_s);
                let kept = &mut self.misses[track][bin][slot];
                self.sums[track][bin] += miss_m * miss_m - *kept;
                *kept = miss_m * miss_m;
            }
            self.observations[bin] += 1;
        }
        let slot = (self.head + self.len) % RING;
        self.kept[slot] = (time, positions_m, speed_mps);
        if self.len < RING {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % RING;
        }
    }

    /// One σ of a straight-line prediction of `track` `horizon_s` seconds ahead, m; `None`
    /// until the horizons it needs have been observed often enough. Between measured horizons
    /// the variance is interpolated on a log-log scale; beyond the longest it grows as τ³
    /// (white acceleration), which overstates a bounded wander rather than understate it.
    pub fn sigma_m(&self, track: usize, horizon_s: f64) -> Option<f64> {
        interpolate((0..HORIZON_STEPS.len()).filter_map(|bin| self.mean_square(track, bin)), horizon_s)
    }

    /// [`HorizonSpread::sigma_m`] of the smallest spread of the tracks at each measured
    /// horizon, m.
    pub fn smallest_sigma_m(&self, horizon_s: f64) -> Option<f64> {
        let smallest = (0..HORIZON_STEPS.len()).filter_map(|bin| {
            (0..TRACKS).filter_map(|track| self.mean_square(track, bin)).reduce(|a, b| (a.0, a.1.min(b.1)))
        });
        interpolate(smallest, horizon_s)
    }

    /// Horizon `bin`'s length (s) and `track`'s mean square miss over it (m²), once observed
    /// often enough.
    fn mean_square(&self, track: usize, bin: usize) -> Option<(f64, f64)> {
        let n = self.observations[bin];
        (n >= MIN_OBSERVATIONS).then(|| {
            let horizon_s = HORIZON_STEPS[bin] as f64 * STEP_NS as f64 / 1e9;
            (horizon_s, (self.sums[track][bin] / n.min(WINDOW) as f64).max(1e-12))
        })
    }

    fn newest(&self) -> (CommonTime, [f64; TRACKS], f64) {
        self.kept[(self.head + self.len - 1) % RING]
    }

    /// The positions kept `back` steps before the newest (0: the newest).
    fn back(&self, back: usize) -> Option<&(CommonTime, [f64; TRACKS], f64)> {
        (back < self.len).then(|| &self.kept[(self.head + self.len - 1 - back) % RING])
    }
}

/// The σ over `horizon_s` (m) from the mean squares (m²) measured at increasing horizons (s):
/// see [`HorizonSpread::sigma_m`].
fn interpolate(mut trusted: impl Iterator<Item = (f64, f64)>, horizon_s: f64) -> Option<f64> {
    let horizon_s = horizon_s.max(1e-3);
    let (mut h0, mut v0) = trusted.next()?;
    if horizon_s <= h0 {
        return Some((v0 * (horizon_s / h0).powi(3)).sqrt());
    }
    for (h1, v1) in trusted {
        if horizon_s <= h1 {
            let slope = (v1 / v0).ln() / (h1 / h0).ln();
            return Some((v0 * (horizon_s / h0).powf(slope)).sqrt());
        }
        (h0, v0) = (h1, v1);
    }
    Some((v0 * (horizon_s / h0).powi(3)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(step: i64) -> CommonTime {
        CommonTime::from_nanos(step * STEP_NS)
    }

    /// `steps` steps of ξ = t + A·sin(ωt) (m, s) at 1 m/s plus the wander, its speed exact.
    fn wandering(amplitude: f64, omega: f64, steps: i64) -> HorizonSpread<1> {
        let mut spread = HorizonSpread::<1>::default();
        for k in 0..steps {
            let t = 0.25 * k as f64;
            spread.observe(
                at(k),
                [t + amplitude * (omega * t).sin()],
                1.0 + amplitude * omega * (omega * t).cos(),
            );
        }
        spread
    }

    #[test]
    fn a_straight_line_has_no_spread_once_observed() {
        let mut spread = HorizonSpread::<1>::default();
        assert_eq!(spread.sigma_m(0, 1.0), None, "nothing observed yet");
        for k in 0..100 {
            spread.observe(at(k), [-50.0 + 0.25 * k as f64], 1.0);
        }
        assert!(spread.sigma_m(0, 3.0).is_some_and(|s| s < 1e-5));
    }

    #[test]
    fn a_sinusoidal_wander_gives_the_spread_of_its_own_extrapolation() {
        // ξ = t + A·sin(ωt), speed known exactly: the miss over h is
        // A·[sin(ω(t + h)) − sin(ωt) − ωh·cos(ωt)], whose mean square over a period is
        // A²·[(1 − cos ωh)² + (sin ωh − ωh)²]/2.
        let (amplitude, omega) = (0.1, 2.0 * std::f64::consts::PI / 10.0);
        let spread = wandering(amplitude, omega, 4000);
        for h in [0.5, 2.0, 4.0] {
            let expected = amplitude
                * ((((1.0 - (omega * h).cos()).powi(2) + ((omega * h).sin() - omega * h).powi(2)) / 2.0)
                    .sqrt());
            let got = spread.sigma_m(0, h).unwrap();
            assert!((got / expected - 1.0).abs() < 0.25, "h = {h} s: {got} m, expected {expected} m");
        }
        // Beyond 8 s it grows at least as fast as the 8 s spread.
        assert!(spread.sigma_m(0, 12.0).unwrap() > spread.sigma_m(0, 8.0).unwrap());
    }

    #[test]
    fn a_manoeuvre_starts_every_horizon_anew() {
        // Cruise at 1 m/s for 10 s, 2 s at 0.5 m/s² to 2 m/s, cruise again. Kept for its 10 s
        // window, the ramp would miss the 1 s line by up to 25 cm in the spread until 22 s.
        let position = |t: f64| match t {
            t if t < 10.0 => t,
            t if t < 12.0 => t + 0.25 * (t - 10.0).powi(2),
            t => 13.0 + 2.0 * (t - 12.0),
        };
        let speed = |t: f64| 1.0 + (0.5 * (t - 10.0)).clamp(0.0, 1.0);
        let mut spread = HorizonSpread::<1>::default();
        let observe_until = |spread: &mut HorizonSpread<1>, from: i64, until_s: f64| {
            for k in from..=(until_s * 4.0) as i64 {
                let t = 0.25 * k as f64;
                spread.observe(at(k), [position(t)], speed(t));
            }
        };
        observe_until(&mut spread, 0, 10.0);
        assert!(spread.sigma_m(0, 1.0).is_some_and(|s| s < 1e-5), "the cruise is a straight line");
        observe_until(&mut spread, 41, 12.0);
        assert_eq!(spread.sigma_m(0, 1.0), None, "the ramp starts the horizons anew");
        // 2 s after the ramp the speed no longer differs by 0.5 m/s from 2 s before; the 1 s
        // horizon is trusted again after eight more steps.
        observe_until(&mut spread, 49, 17.0);
        assert!(spread.sigma_m(0, 1.0).is_some_and(|s| s < 1e-5), "{:?}", spread.sigma_m(0, 1.0));
    }

    #[test]
    fn a_speed_that_wanders_less_than_a_manoeuvre_keeps_its_horizons() {
        // ±0.2 m/s at 0.1 Hz: a gust, not a manoeuvre; the spread measures it.
        let (amplitude, omega) = (0.2 / (0.2 * std::f64::consts::PI), 0.2 * std::f64::consts::PI);
        let spread = wandering(amplitude, omega, 200);
        assert!(spread.sigma_m(0, 2.0).is_some_and(|s| s > 0.01), "{:?}", spread.sigma_m(0, 2.0));
    }

    #[test]
    fn of_two_tracks_the_one_closer_to_a_line_gives_the_spread() {
        // The same instants, one track wandering by 10 cm, one straight: at every horizon the
        // straight one's spread, whichever track it is.
        let (mut straight_second, mut straight_first) =
            (HorizonSpread::<2>::default(), HorizonSpread::<2>::default());
        for k in 0..200 {
            let t = 0.25 * k as f64;
            let wandering = t + 0.1 * (0.6 * t).sin();
            straight_second.observe(at(k), [wandering, t], 1.0);
            straight_first.observe(at(k), [t, wandering], 1.0);
        }
        for h in [0.5, 3.0, 12.0] {
            for (spread, wandering) in [(&straight_second, 0), (&straight_first, 1)] {
                let smallest = spread.smallest_sigma_m(h).unwrap();
                assert!(smallest < 1e-5, "h = {h} s: {smallest} m");
                assert!(spread.sigma_m(wandering, h).unwrap() > 0.01, "h = {h} s");
            }
        }
    }

    #[test]
    fn positions_closer_than_a_step_are_not_kept() {
        let mut spread = HorizonSpread::<1>::default();
        for ms in (0..1_000).step_by(50) {
            spread.observe(CommonTime::from_nanos(ms * 1_000_000), [0.0], 0.0);
        }
        assert_eq!(spread.len, 4, "0, 250, 500 and 750 ms");
    }
}
