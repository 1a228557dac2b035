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
/// A speed that changed by more than this (m/s) over [`MANOEUVRE_STEPS`] steps is a manoeuvre
/// (leaving a hover, a change of cruise speed): every horizon starts anew after it.
pub const MANOEUVRE_SPEED_CHANGE_MPS: f64 = 0.5;
/// 2 s.
const MANOEUVRE_STEPS: usize = 8;

/// The spread of straight-line extrapolation per horizon.
#[derive(Debug, Clone)]
pub struct HorizonSpread {
    /// (time, position m, speed m/s), oldest first from `head`.
    kept: [(CommonTime, f64, f64); RING],
    len: usize,
    head: usize,
    /// Each horizon's squared misses, m², the newest at `observations % WINDOW`.
    misses: [[f64; WINDOW]; HORIZON_STEPS.len()],
    /// Their sums, kept as misses come and go: a prediction asks for σ at every sample.
    sums: [f64; HORIZON_STEPS.len()],
    observations: [usize; HORIZON_STEPS.len()],
    /// The speeds of the last [`MANOEUVRE_STEPS`] steps kept, m/s, the next to replace at
    /// `speeds_seen % MANOEUVRE_STEPS`.
    speeds: [f64; MANOEUVRE_STEPS],
    speeds_seen: usize,
}

impl Default for HorizonSpread {
    fn default() -> Self {
        HorizonSpread {
            kept: [(CommonTime::EPOCH, 0.0, 0.0); RING],
            len: 0,
            head: 0,
            misses: [[0.0; WINDOW]; HORIZON_STEPS.len()],
            sums: [0.0; HORIZON_STEPS.len()],
            observations: [0; HORIZON_STEPS.len()],
            speeds: [0.0; MANOEUVRE_STEPS],
            speeds_seen: 0,
        }
    }
}

impl HorizonSpread {
    /// The track's position (m) and speed (m/s) at `time`; kept once a step has passed since
    /// the last position kept, and compared with the lines drawn from the older ones.
    pub fn observe(&mut self, time: CommonTime, position_m: f64, speed_mps: f64) {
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
            let miss_m = position_m - (from_m + at_mps * time.secs_since(then));
            let slot = &mut self.misses[bin][self.observations[bin] % WINDOW];
            self.sums[bin] += miss_m * miss_m - *slot;
            *slot = miss_m * miss_m;
            self.observations[bin] += 1;
        }
        let slot = (self.head + self.len) % RING;
        self.kept[slot] = (time, position_m, speed_mps);
        if self.len < RING {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % RING;
        }
    }

    /// One σ of a straight-line prediction `horizon_s` seconds ahead, m; `None` until the
    /// horizons it needs have been observed often enough. Between measured horizons the
    /// variance is interpolated on a log-log scale; beyond the longest it grows as τ³ (white
    /// acceleration), which overstates a bounded wander rather than understate it.
    pub fn sigma_m(&self, horizon_s: f64) -> Option<f64> {
        interpolate((0..HORIZON_STEPS.len()).filter_map(|bin| self.mean_square(bin)), horizon_s)
    }

    /// [`HorizonSpread::sigma_m`] of the smaller spread of `self` and `other` at each measured
    /// horizon, m (both observed at the same instants; `other` where `self` has not seen a
    /// horizon long enough is not used).
    pub fn smaller_sigma_m(&self, other: &HorizonSpread, horizon_s: f64) -> Option<f64> {
        let smaller = (0..HORIZON_STEPS.len()).filter_map(|bin| {
            let (h, mine) = self.mean_square(bin)?;
            Some((h, other.mean_square(bin).map_or(mine, |(_, theirs)| mine.min(theirs))))
        });
        interpolate(smaller, horizon_s)
    }

    /// Horizon `bin`'s length (s) and mean square miss (m²), once observed often enough.
    fn mean_square(&self, bin: usize) -> Option<(f64, f64)> {
        let n = self.observations[bin];
        (n >= MIN_OBSERVATIONS).then(|| {
            let horizon_s = HORIZON_STEPS[bin] as f64 * STEP_NS as f64 / 1e9;
            (horizon_s, (self.sums[bin] / n.min(WINDOW) as f64).max(1e-12))
        })
    }

    fn newest(&self) -> (CommonTime, f64, f64) {
        self.kept[(self.head + self.len - 1) % RING]
    }

    /// The position kept `back` steps before the newest (0: the newest).
    fn back(&self, back: usize) -> Option<&(CommonTime, f64, f64)> {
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

    #[test]
    fn a_straight_line_has_no_spread_once_observed() {
        let mut spread = HorizonSpread::default();
        assert_eq!(spread.sigma_m(1.0), None, "nothing observed yet");
        for k in 0..100 {
            spread.observe(at(k), -50.0 + 0.25 * k as f64, 1.0);
        }
        assert!(spread.sigma_m(3.0).is_some_and(|s| s < 1e-5));
    }

    #[test]
    fn a_sinusoidal_wander_gives_the_spread_of_its_own_extrapolation() {
        // ξ = t + A·sin(ωt), speed known exactly: the miss over h is
        // A·[sin(ω(t + h)) − sin(ωt) − ωh·cos(ωt)], whose mean square over a period is
        // A²·[(1 − cos ωh)² + (sin ωh − ωh)²]/2.
        let (amplitude, omega) = (0.1, 2.0 * std::f64::consts::PI / 10.0);
        let mut spread = HorizonSpread::default();
        for k in 0..4000 {
            let t = 0.25 * k as f64;
            spread.observe(
                at(k),
                t + amplitude * (omega * t).sin(),
                1.0 + amplitude * omega * (omega * t).cos(),
            );
        }
        for h in [0.5, 2.0, 4.0] {
            let expected = amplitude
                * ((((1.0 - (omega * h).cos()).powi(2) + ((omega * h).sin() - omega * h).powi(2)) / 2.0)
                    .sqrt());
            let got = spread.sigma_m(h).unwrap();
            assert!((got / expected - 1.0).abs() < 0.25, "h = {h} s: {got} m, expected {expected} m");
        }
        // Beyond 8 s it grows at least as fast as the 8 s spread.
        assert!(spread.sigma_m(12.0).unwrap() > spread.sigma_m(8.0).unwrap());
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
        let mut spread = HorizonSpread::default();
        let observe_until = |spread: &mut HorizonSpread, from: i64, until_s: f64| {
            for k in from..=(until_s * 4.0) as i64 {
                let t = 0.25 * k as f64;
                spread.observe(at(k), position(t), speed(t));
            }
        };
        observe_until(&mut spread, 0, 10.0);
        assert!(spread.sigma_m(1.0).is_some_and(|s| s < 1e-5), "the cruise is a straight line");
        observe_until(&mut spread, 41, 12.0);
        assert_eq!(spread.sigma_m(1.0), None, "the ramp starts the horizons anew");
        // 2 s after the ramp the speed no longer differs by 0.5 m/s from 2 s before; the 1 s
        // horizon is trusted again after eight more steps.
        observe_until(&mut spread, 49, 17.0);
        assert!(spread.sigma_m(1.0).is_some_and(|s| s < 1e-5), "{:?}", spread.sigma_m(1.0));
    }

    #[test]
    fn a_speed_that_wanders_less_than_a_manoeuvre_keeps_its_horizons() {
        // ±0.2 m/s at 0.1 Hz: a gust, not a manoeuvre; the spread measures it.
        let (amplitude, omega) = (0.2 / (0.2 * std::f64::consts::PI), 0.2 * std::f64::consts::PI);
        let mut spread = HorizonSpread::default();
        for k in 0..200 {
            let t = 0.25 * k as f64;
            spread.observe(
                at(k),
                t + amplitude * (omega * t).sin(),
                1.0 + amplitude * omega * (omega * t).cos(),
            );
        }
        assert!(spread.sigma_m(2.0).is_some_and(|s| s > 0.01), "{:?}", spread.sigma_m(2.0));
    }

    #[test]
    fn of_two_tracks_the_one_closer_to_a_line_gives_the_spread() {
        // The same instants, one track straight, one wandering by 10 cm: at every horizon the
        // straight one's spread; and a track not yet seen long enough changes nothing.
        let (mut wandering, mut straight, unseen) =
            (HorizonSpread::default(), HorizonSpread::default(), HorizonSpread::default());
        for k in 0..200 {
            let t = 0.25 * k as f64;
            wandering.observe(at(k), t + 0.1 * (0.6 * t).sin(), 1.0);
            straight.observe(at(k), t, 1.0);
        }
        for h in [0.5, 3.0, 12.0] {
            let smaller = wandering.smaller_sigma_m(&straight, h).unwrap();
            assert!(smaller < 1e-5 && wandering.sigma_m(h).unwrap() > 0.01, "h = {h} s: {smaller} m");
            assert_eq!(wandering.smaller_sigma_m(&unseen, h), wandering.sigma_m(h));
        }
    }

    #[test]
    fn positions_closer_than_a_step_are_not_kept() {
        let mut spread = HorizonSpread::default();
        for ms in (0..1_000).step_by(50) {
            spread.observe(CommonTime::from_nanos(ms * 1_000_000), 0.0, 0.0);
        }
        assert_eq!(spread.len, 4, "0, 250, 500 and 750 ms");
    }
}
