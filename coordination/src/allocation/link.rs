//! A 60 GHz link budget: how fast the owner's beam carries data to a receiver inside it.

use serde::{Deserialize, Serialize};

/// Speed of light, m/s.
const C_M_S: f64 = 299_792_458.0;
/// Thermal noise density at 290 K, dBm/Hz.
const NOISE_DBM_HZ: f64 = -174.0;
/// Antenna gain of a beam one square degree wide, dBi, before its aperture efficiency:
/// 10·log10(41 253), the square degrees of a sphere.
const SPHERE_SQ_DEG_DB: f64 = 46.155;
/// Deepest pointing loss the Gaussian beam model is used to, dB: past it, side lobes dominate
/// and the link is gone anyway.
const MAX_POINTING_LOSS_DB: f64 = 30.0;

/// The link budget of an IEEE 802.11ad (60 GHz) link from the owner's transmitter to the
/// visitor's receiver (`[allocation.link]`). The transmit gain follows from the spot: the
/// spot's half-width at its range is taken as the beam's half-power radius, so a narrow
/// spot far away is a high-gain beam. Off the beam axis the gain falls as a Gaussian beam's,
/// 12 (θ/θ₃dB)² dB (the 3GPP TR 38.901 element pattern): 3 dB at the spot's rim. The rate is
/// Shannon's with an implementation gap, between the modem's slowest and fastest rates.
///
/// Defaults: 10 dBm into the antenna and a 15 dBi receive array (802.11ad modules), a 10 dB
/// noise figure, one 2.16 GHz channel, a 6 dB gap to capacity, oxygen's 15 dB/km, 70 %
/// aperture efficiency, and the single-carrier rates of MCS 1 (385 Mbit/s) to MCS 12
/// (4.62 Gbit/s). Inside a spot a few metres from its transmitter the rate is the fastest;
/// it falls at tens of metres, or at the rim of a wide spot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkModel {
    /// Carrier frequency, Hz.
    pub carrier_hz: f64,
    /// Transmit power into the antenna, dBm.
    pub tx_power_dbm: f64,
    /// Receive antenna gain, dBi.
    pub rx_gain_dbi: f64,
    /// Share of an ideal aperture's gain the transmit antenna reaches, 0–1.
    pub aperture_efficiency: f64,
    /// Receiver noise figure, dB.
    pub noise_figure_db: f64,
    /// Channel bandwidth, Hz.
    pub bandwidth_hz: f64,
    /// How far below capacity the modem runs, dB.
    pub implementation_gap_db: f64,
    /// Atmospheric (oxygen) absorption, dB/km.
    pub absorption_db_km: f64,
    /// Slowest rate the modem holds, bit/s; below it nothing is delivered.
    pub min_rate_bps: f64,
    /// Fastest rate, bit/s.
    pub max_rate_bps: f64,
}

impl Default for LinkModel {
    fn default() -> Self {
        LinkModel {
            carrier_hz: 60.48e9,
            tx_power_dbm: 10.0,
            rx_gain_dbi: 15.0,
            aperture_efficiency: 0.7,
            noise_figure_db: 10.0,
            bandwidth_hz: 2.16e9,
            implementation_gap_db: 6.0,
            absorption_db_km: 15.0,
            min_rate_bps: 385.0e6,
            max_rate_bps: 4.62e9,
        }
    }
}

impl LinkModel {
    /// Gain of a beam whose half-power radius is `half_width_m` at `range_m`, dBi.
    pub fn tx_gain_dbi(&self, half_width_m: f64, range_m: f64) -> f64 {
        let beamwidth_deg = 2.0 * half_width_m.atan2(range_m).to_degrees();
        SPHERE_SQ_DEG_DB + 10.0 * self.aperture_efficiency.log10() - 20.0 * beamwidth_deg.log10()
    }

    /// Received signal to noise, dB, with the receiver `range_m` from the transmitter and
    /// `off_axis_m` from the beam axis, for a spot of half-width `half_width_m` centred
    /// `spot_range_m` from the transmitter.
    pub fn snr_db(&self, range_m: f64, off_axis_m: f64, half_width_m: f64, spot_range_m: f64) -> f64 {
        let range_m = range_m.max(0.1);
        let half_power_rad = half_width_m.atan2(spot_range_m);
        let off_rad = off_axis_m.atan2(range_m);
        let pointing_db = (3.0 * (off_rad / half_power_rad).powi(2)).min(MAX_POINTING_LOSS_DB);
        let path_db = 20.0 * (4.0 * std::f64::consts::PI * range_m * self.carrier_hz / C_M_S).log10()
            + self.absorption_db_km * range_m / 1000.0;
        let noise_dbm = NOISE_DBM_HZ + 10.0 * self.bandwidth_hz.log10() + self.noise_figure_db;
        self.tx_power_dbm + self.tx_gain_dbi(half_width_m, spot_range_m) - pointing_db + self.rx_gain_dbi
            - path_db
            - noise_dbm
    }

    /// The rate the link carries at that signal to noise, bit/s: 0 below the slowest rate.
    pub fn rate_bps(&self, snr_db: f64) -> f64 {
        let effective = 10f64.powf((snr_db - self.implementation_gap_db) / 10.0);
        let shannon = self.bandwidth_hz * (1.0 + effective).log2();
        if shannon < self.min_rate_bps { 0.0 } else { shannon.min(self.max_rate_bps) }
    }

    /// The fastest a spot of half-width `half_width_m` centred `spot_range_m` from its
    /// transmitter can deliver: on the axis, at the spot's centre, bit/s.
    pub fn peak_rate_bps(&self, half_width_m: f64, spot_range_m: f64) -> f64 {
        self.rate_bps(self.snr_db(spot_range_m, 0.0, half_width_m, spot_range_m))
    }

    /// What serde cannot check; the error is (field, problem).
    pub fn check(&self) -> Result<(), (String, String)> {
        let fail = |field: &str, problem: &str| Err((format!("allocation.link.{field}"), problem.to_owned()));
        let finite = [
            ("carrier_hz", self.carrier_hz),
            ("tx_power_dbm", self.tx_power_dbm),
            ("rx_gain_dbi", self.rx_gain_dbi),
            ("noise_figure_db", self.noise_figure_db),
            ("implementation_gap_db", self.implementation_gap_db),
        ];
        if let Some((field, _)) = finite.iter().find(|(_, v)| !v.is_finite()) {
            return fail(field, "must be a finite number");
        }
        if !(self.carrier_hz > 0.0 && self.bandwidth_hz > 0.0) {
            return fail("bandwidth_hz", "carrier and bandwidth must be > 0 Hz");
        }
        if !(self.aperture_efficiency > 0.0 && self.aperture_efficiency <= 1.0) {
            return fail("aperture_efficiency", "must be within (0, 1]");
        }
        if !(self.absorption_db_km.is_finite() && self.absorption_db_km >= 0.0) {
            return fail("absorption_db_km", "must be ≥ 0 dB/km");
        }
        if !(self.min_rate_bps >= 0.0 && self.min_rate_bps < self.max_rate_bps && self.max_rate_bps <= 1.0e11)
        {
            return fail("max_rate_bps", "needs 0 ≤ min_rate_bps < max_rate_bps ≤ 100 Gbit/s");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_spot_is_a_21_dbi_beam_that_runs_at_the_fastest_rate_inside() {
        let link = LinkModel::default();
        // w = 0.9 m at 7.07 m: a 14.5° beam, 41 253 · 0.7 / 14.5² = 137 → 21.4 dBi.
        let gain = link.tx_gain_dbi(0.9, 7.07);
        assert!((gain - 21.4).abs() < 0.1, "{gain}");
        // 10 + 21.4 + 15 − 85.1 (free space at 7.07 m) + 70.7 (noise) = 32 dB.
        let snr = link.snr_db(7.07, 0.0, 0.9, 7.07);
        assert!((snr - 32.0).abs() < 0.2, "{snr}");
        assert_eq!(link.rate_bps(snr), 4.62e9);
        // At the rim the beam is 3 dB down: still the fastest rate so close.
        assert!((link.snr_db(7.07, 0.9, 0.9, 7.07) - (snr - 3.0)).abs() < 0.1);
    }

    #[test]
    fn far_away_the_rate_follows_shannon_and_then_stops() {
        let link = LinkModel::default();
        // The same 14.5° beam 200 m out: 32 − 29 dB of extra path − 3 dB of oxygen.
        let snr = link.snr_db(200.0, 0.0, 0.9 * 200.0 / 7.07, 200.0);
        let rate = link.rate_bps(snr);
        assert!(rate > link.min_rate_bps && rate < link.max_rate_bps, "{snr} dB → {rate}");
        assert_eq!(link.rate_bps(-20.0), 0.0);
    }
}
