//! RSSI footprints (paper §III-B): proximity, pose check against a calibrated ranking, exit.
//!
//! RSSI fluctuates too much for timing; the paper uses it only far out (beyond ≈ 25 m) to
//! tell "close to the owner", "adjust the approach" and "left the vicinity". Slices hold one
//! RSSI per device, in the order of [`PassSetup::devices`](super::PassSetup::devices).

use ultraspot_protocol::BodyVector;

/// Thresholds of the RSSI rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RssiConfig {
    /// Mean RSSI above which the visitor is close to the owner (≈ 25 m), dBm.
    pub proximity_threshold_dbm: f64,
    /// Minimum RSSI below which the visitor has left the vicinity, dBm.
    pub exit_threshold_dbm: f64,
}

impl Default for RssiConfig {
    fn default() -> Self {
        Self { proximity_threshold_dbm: -55.0, exit_threshold_dbm: -75.0 }
    }
}

/// mean(r) > RSSI_threshold ⇒ "close to UAV-A". False for no devices.
pub fn is_close(config: &RssiConfig, rssi_dbm: &[f64]) -> bool {
    !rssi_dbm.is_empty()
        && rssi_dbm.iter().sum::<f64>() / rssi_dbm.len() as f64 > config.proximity_threshold_dbm
}

/// min(r) < RSSI_exit ⇒ "outside proximity". False for no devices.
pub fn has_exited(config: &RssiConfig, rssi_dbm: &[f64]) -> bool {
    rssi_dbm.iter().copied().reduce(f64::min).is_some_and(|min| min < config.exit_threshold_dbm)
}

/// Rank of each device, 0 = strongest; ties keep device order.
fn ranks(rssi_dbm: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..rssi_dbm.len()).collect();
    order.sort_by(|&a, &b| rssi_dbm[b].total_cmp(&rssi_dbm[a]));
    let mut rank = vec![0; rssi_dbm.len()];
    for (position, device) in order.into_iter().enumerate() {
        rank[device] = position;
    }
    rank
}

/// What the footprint says about the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FootprintAdvice {
    /// The ranking matches the reference: keep the pose.
    Hold,
    /// The ranking differs. `toward` is the body-frame mount of the device that is most
    /// *stronger* than the reference expects: the owner lies more on that side than planned.
    Adjust { device: usize, toward: BodyVector },
}

/// The ranking of the four RSSIs recorded in the calibrated pose (paper: at 4.24 m).
#[derive(Debug, Clone, PartialEq)]
pub struct FootprintReference {
    ranks: Vec<usize>,
    mounts: Vec<BodyVector>,
}

impl FootprintReference {
    /// From the calibration RSSIs (dBm) and the body-frame mounts of the same devices.
    pub fn calibrate(rssi_dbm: &[f64], mounts: &[BodyVector]) -> Self {
        Self { ranks: ranks(rssi_dbm), mounts: mounts.to_vec() }
    }

    /// The turn, rad counter-clockwise, that brings the footprint back to the reference:
    /// the bearing of the owner in the body frame as the current ranking shows it, minus the
    /// bearing the reference ranking shows. Each ranking's bearing is the direction of its
    /// devices' mounts weighted by rank (n − 1 for the strongest, 0 for the weakest). Turning
    /// the body counter-clockwise moves the owner clockwise in the body frame, so a positive
    /// difference asks for a positive turn. 0 when the rankings agree; `None` when the slice
    /// does not match the calibration or a ranking has no direction (devices on one point).
    ///
    /// The paper (§III-B) says only "adjust the heading to the direction where the footprint
    /// best matches the reference"; the rank-weighted bearing is this project's reading of it.
    pub fn heading_correction_rad(&self, rssi_dbm: &[f64]) -> Option<f64> {
        if rssi_dbm.len() != self.ranks.len() || self.mounts.len() != self.ranks.len() {
            return None;
        }
        let now = ranks(rssi_dbm);
        let delta = bearing(&now, &self.mounts)? - bearing(&self.ranks, &self.mounts)?;
        Some((delta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI)
    }

    /// order(r(t)) ≠ order(r_ref) ⇒ adjust toward the strongest deviation, else hold.
    /// A slice of another length than the calibration cannot be compared and holds.
    pub fn advise(&self, rssi_dbm: &[f64]) -> FootprintAdvice {
        if rssi_dbm.len() != self.ranks.len() {
            return FootprintAdvice::Hold;
        }
        let now = ranks(rssi_dbm);
        // Positive when a device ranks higher (stronger) than in the reference.
        let gain = |i: usize| self.ranks[i] as i64 - now[i] as i64;
        match (0..now.len()).filter(|&i| gain(i) > 0).max_by_key(|&i| gain(i)) {
            Some(device) => FootprintAdvice::Adjust {
                device,
                toward: self.mounts.get(device).copied().unwrap_or_default(),
            },
            None => FootprintAdvice::Hold,
        }
    }
}

/// Rank-weighted direction of the mounts, rad counter-clockwise from forward.
fn bearing(ranks: &[usize], mounts: &[BodyVector]) -> Option<f64> {
    let n = ranks.len();
    let (forward, left) = ranks.iter().zip(mounts).fold((0.0, 0.0), |(f, l), (&rank, m)| {
        let weight = (n - 1 - rank) as f64;
        let length = m.forward.hypot(m.left);
        if length == 0.0 { (f, l) } else { (f + weight * m.forward / length, l + weight * m.left / length) }
    });
    (forward != 0.0 || left != 0.0).then(|| left.atan2(forward))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MOUNTS: [BodyVector; 4] = [
        BodyVector::new(0.3, 0.3, 0.0),
        BodyVector::new(0.3, -0.3, 0.0),
        BodyVector::new(-0.3, -0.3, 0.0),
        BodyVector::new(-0.3, 0.3, 0.0),
    ];

    #[test]
    fn proximity_is_the_mean_above_the_paper_threshold() {
        let config = RssiConfig::default();
        // mean(−50, −52, −58, −56) = −54 > −55.
        assert!(is_close(&config, &[-50.0, -52.0, -58.0, -56.0]));
        // mean(−50, −52, −60, −60) = −55.5.
        assert!(!is_close(&config, &[-50.0, -52.0, -60.0, -60.0]));
        assert!(!is_close(&config, &[]));
    }

    #[test]
    fn exit_is_the_minimum_below_the_exit_threshold() {
        let config = RssiConfig::default();
        assert!(has_exited(&config, &[-60.0, -76.0, -61.0, -62.0]));
        assert!(!has_exited(&config, &[-60.0, -74.0, -61.0, -62.0]));
    }

    #[test]
    fn a_footprint_turned_clockwise_asks_for_a_counter_clockwise_turn() {
        // MOUNTS: front-left, front-right, rear-right, rear-left at ±45°, ±135°.
        // Reference with the owner on the left: FL 0, RL 1, FR 2, RR 3; weights 3, 1, 0, 2:
        // 3·(45°) + 1·(−45°) + 2·(135°) = (0.707·(3 + 1 − 2), 0.707·(3 − 1 + 2)) → 63.43°.
        let reference = FootprintReference::calibrate(&[-50.0, -60.0, -65.0, -55.0], &MOUNTS);
        assert_eq!(reference.heading_correction_rad(&[-51.0, -61.0, -66.0, -56.0]), Some(0.0));
        // The body turned clockwise: the owner drifts to the rear left. RL 0, FL 1, RR 2, FR 3;
        // weights 2, 0, 1, 3: (0.707·(2 − 1 − 3), 0.707·(2 − 1 + 3)) → 116.57°: turn +53.13°.
        let turned = reference.heading_correction_rad(&[-55.0, -65.0, -60.0, -50.0]);
        assert!(turned.is_some_and(|c| (c.to_degrees() - 53.13).abs() < 0.01), "{turned:?}");
        // Turned counter-clockwise: the owner comes to the front. FL 0, FR 1, RL 2, RR 3;
        // weights 3, 2, 0, 1: (0.707·(3 + 2 − 1), 0.707·(3 − 2 + 1)) → 26.57°: turn −36.87°.
        let back = reference.heading_correction_rad(&[-50.0, -55.0, -65.0, -60.0]);
        assert!(back.is_some_and(|c| (c.to_degrees() + 36.87).abs() < 0.01), "{back:?}");
        assert_eq!(reference.heading_correction_rad(&[-50.0]), None);
    }

    #[test]
    fn footprint_holds_on_the_reference_order_and_points_at_the_strongest_deviation() {
        // Reference (as in the paper): device 2 strongest, then 0, 1, 3.
        let reference = FootprintReference::calibrate(&[-50.0, -55.0, -45.0, -60.0], &MOUNTS);
        assert_eq!(reference.advise(&[-52.0, -57.0, -48.0, -63.0]), FootprintAdvice::Hold);
        // Device 3 (rear left) jumped from last to first: the owner is more to the rear left.
        assert_eq!(
            reference.advise(&[-52.0, -57.0, -48.0, -40.0]),
            FootprintAdvice::Adjust { device: 3, toward: MOUNTS[3] }
        );
    }
}
