//! What a pass is worth: the data it is expected to deliver.

use ultraspot_protocol::{CommonTime, Enu, PassValue, SpotAnnouncement};

use super::link::LinkModel;
use crate::negotiation::Prediction;

/// Instants at which the link rate is sampled across a stay: the rate changes smoothly along a
/// chord (distance and pointing), so the midpoints of 16 equal parts integrate it to well
/// under a percent.
const RATE_SAMPLES: usize = 16;

/// The data a stay inside `spot` delivers, bits: the link rate integrated from `entry` to
/// `exit` while the receiver is at `receiver_at(t)` (m, ENU) and the spot is centred at
/// `centre` (m, ENU; a carried spot where its owner puts it), with its transmitter where the
/// announcement puts it relative to the centre.
pub fn stay_bits(
    link: &LinkModel,
    spot: &SpotAnnouncement,
    centre: Enu,
    entry: CommonTime,
    exit: CommonTime,
    receiver_at: impl Fn(CommonTime) -> Enu,
) -> f64 {
    let dwell_ns = exit.nanos_since(entry);
    if dwell_ns <= 0 {
        return 0.0;
    }
    let axis = spot.beam_axis();
    let origin = centre.sub(&spot.centre.sub(&spot.beam_origin));
    let step_ns = dwell_ns as f64 / RATE_SAMPLES as f64;
    let rate_sum: f64 = (0..RATE_SAMPLES)
        .map(|i| {
            let t = entry + (step_ns * (i as f64 + 0.5)).round() as i64;
            let from_tx = receiver_at(t).sub(&origin);
            let along = from_tx.dot(&axis);
            let off_axis = from_tx.sub(&axis.scale(along)).norm();
            link.rate_bps(link.snr_db(from_tx.norm(), off_axis, spot.half_width_m, spot.range_m()))
        })
        .sum();
    rate_sum / RATE_SAMPLES as f64 * dwell_ns as f64 * 1e-9
}

/// The probability that a window switched on at `on_time` and off at `off_time` covers the
/// stay `prediction` forecasts: both edges outside it, each a Gaussian of its σ.
pub fn coverage_probability(prediction: &Prediction, on_time: CommonTime, off_time: CommonTime) -> f64 {
    let edge = |margin_ns: i64, sigma_ns: i64| {
        if sigma_ns <= 0 {
            if margin_ns >= 0 { 1.0 } else { 0.0 }
        } else {
            normal_cdf(margin_ns as f64 / sigma_ns as f64)
        }
    };
    edge(prediction.entry_time.nanos_since(on_time), prediction.entry_sigma_ns)
        * edge(off_time.nanos_since(prediction.exit_time), prediction.exit_sigma_ns)
}

/// What a pass is worth: the stay's data times the chance that the window catches all of it.
/// (A window that misses an edge still delivers most of the stay; counting it as nothing
/// keeps a pass whose σ is as wide as its stay from outbidding a sure one.)
pub fn pass_value(stay_bits: f64, coverage: f64) -> PassValue {
    PassValue { expected_bits: (stay_bits * coverage.clamp(0.0, 1.0)).max(0.0) }
}

/// Φ(x), the standard normal distribution function, to 1.5·10⁻⁷ (Abramowitz and Stegun
/// 7.1.26 for erf).
pub fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 { 0.5 * (1.0 + erf) } else { 0.5 * (1.0 - erf) }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::{SpotId, UavId};

    use super::*;

    const S: i64 = 1_000_000_000;

    fn spot() -> SpotAnnouncement {
        SpotAnnouncement {
            owner: UavId::new("a").unwrap_or_else(|e| panic!("{e}")),
            spot: SpotId::new("s1").unwrap_or_else(|e| panic!("{e}")),
            epoch: 1,
            beam_origin: Enu::new(0.0, 0.0, 50.0),
            centre: Enu::new(0.0, 5.0, 55.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: CommonTime::EPOCH,
            valid_until: CommonTime(1000 * S),
            withdrawn: false,
            transmitter_offset: None,
        }
    }

    #[test]
    fn normal_cdf_matches_the_table() {
        for (x, phi) in [(0.0, 0.5), (1.0, 0.841_344_7), (2.0, 0.977_249_9), (-1.96, 0.024_997_9)] {
            assert!((normal_cdf(x) - phi).abs() < 2e-7, "Φ({x}) = {}", normal_cdf(x));
        }
    }

    #[test]
    fn a_stay_through_the_centre_of_a_near_spot_delivers_its_dwell_at_the_fastest_rate() {
        let link = LinkModel::default();
        // 1.8 s across the 0.9 m spot at 1 m/s, through its centre.
        let at = |t: CommonTime| Enu::new(t.secs_since(CommonTime(S)) - 0.9, 5.0, 55.0);
        let bits = stay_bits(&link, &spot(), spot().centre, CommonTime(S), CommonTime(S + 1_800_000_000), at);
        assert!((bits - 1.8 * 4.62e9).abs() < 1.0, "{bits}");
    }

    #[test]
    fn a_window_two_sigmas_out_covers_the_stay_in_95_percent_of_passes() {
        let prediction = Prediction {
            entry_time: CommonTime(10 * S),
            exit_time: CommonTime(12 * S),
            entry_sigma_ns: S / 10,
            exit_sigma_ns: S / 10,
            clock_uncertainty_ns: 0,
        };
        let p = coverage_probability(&prediction, CommonTime(10 * S - S / 5), CommonTime(12 * S + S / 5));
        assert!((p - 0.977_25f64.powi(2)).abs() < 1e-5, "{p}");
        // A window switched on at the predicted entry catches it half the time.
        let half = coverage_probability(&prediction, CommonTime(10 * S), CommonTime(12 * S + S));
        assert!((half - 0.5).abs() < 1e-6, "{half}");
        assert_eq!(pass_value(100.0, 0.5).expected_bits, 50.0);
    }
}
