//! Spatial diversity: which of the visitor's devices to trust right now.
//!
//! Body shadowing makes loss bursty and device-specific (paper §IV-B: 20–80 % drops), so each
//! device gets a quality score from its recent drop rate (missing sequence numbers, including
//! the silence since its last report), its RSSI and its phase-jump count. The paper prefers
//! the better devices ([`best_device`]); the fusion weights them ([`weights`]).

use std::collections::VecDeque;

use ultraspot_protocol::CommonTime;

/// Parameters of the quality score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiversityConfig {
    /// How many recent sequence numbers the score looks at (40 = 2 s at 20 Hz).
    pub window_samples: u32,
    /// Nominal report period, ns (20 Hz).
    pub sample_period_ns: i64,
    /// RSSI at which a device counts as barely usable, dBm.
    pub rssi_floor_dbm: f64,
    /// RSSI above which RSSI no longer improves the score, dBm.
    pub rssi_good_dbm: f64,
}

impl Default for DiversityConfig {
    fn default() -> Self {
        Self { window_samples: 40, sample_period_ns: 50_000_000, rssi_floor_dbm: -90.0, rssi_good_dbm: -60.0 }
    }
}

#[derive(Debug, Clone, Copy)]
struct Report {
    seq: u32,
    rssi_dbm: f64,
    jumped: bool,
}

/// Recent link quality of one device.
#[derive(Debug, Clone)]
pub struct DeviceQuality {
    config: DiversityConfig,
    recent: VecDeque<Report>,
    first_seq: Option<u32>,
    last_time: CommonTime,
}

impl DeviceQuality {
    pub fn new(config: DiversityConfig) -> Self {
        Self { config, recent: VecDeque::new(), first_seq: None, last_time: CommonTime::EPOCH }
    }

    /// Records one received report; `jumped` says whether its phase was a jump (see
    /// [`super::phase::PhaseRange::Resolved`]).
    pub fn observe(&mut self, seq: u32, time: CommonTime, rssi_dbm: f64, jumped: bool) {
        self.first_seq.get_or_insert(seq);
        self.last_time = time;
        self.recent.push_back(Report { seq, rssi_dbm, jumped });
        while self.recent.front().is_some_and(|r| seq.wrapping_sub(r.seq) >= self.config.window_samples) {
            self.recent.pop_front();
        }
    }

    /// Fraction of the last window of sequence numbers that never arrived, counting the reports
    /// that should have arrived since the last one up to `now`.
    pub fn drop_rate(&self, now: CommonTime) -> f64 {
        let (Some(first), Some(last)) = (self.first_seq, self.recent.back()) else { return 1.0 };
        let silent = (now.nanos_since(self.last_time).max(0) / self.config.sample_period_ns.max(1)) as u32;
        let expected_latest = last.seq.wrapping_add(silent);
        let expected = expected_latest.wrapping_sub(first).saturating_add(1).min(self.config.window_samples);
        let received = self.in_window(expected_latest).count() as u32;
        1.0 - f64::from(received.min(expected)) / f64::from(expected.max(1))
    }

    /// Phase jumps among the reports of the current window.
    pub fn phase_jumps(&self) -> usize {
        self.recent.iter().filter(|r| r.jumped).count()
    }

    /// Mean RSSI of the current window, dBm.
    pub fn mean_rssi_dbm(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|r| r.rssi_dbm).sum::<f64>() / self.recent.len() as f64)
    }

    /// Quality in [0, 1]: delivery × RSSI factor ÷ (1 + phase jumps). 0 for a silent device.
    pub fn score(&self, now: CommonTime) -> f64 {
        let Some(rssi) = self.mean_rssi_dbm() else { return 0.0 };
        let c = &self.config;
        let rssi_factor = ((rssi - c.rssi_floor_dbm) / (c.rssi_good_dbm - c.rssi_floor_dbm)).clamp(0.05, 1.0);
        (1.0 - self.drop_rate(now)) * rssi_factor / (1.0 + self.phase_jumps() as f64)
    }

    fn in_window(&self, expected_latest: u32) -> impl Iterator<Item = &Report> {
        self.recent.iter().filter(move |r| expected_latest.wrapping_sub(r.seq) < self.config.window_samples)
    }
}

/// Index of the highest positive score.
pub fn best_device(scores: &[f64]) -> Option<usize> {
    scores.iter().enumerate().filter(|(_, s)| **s > 0.0).max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i)
}

/// Scores normalised to sum 1 (all zero when every device is silent).
pub fn weights(scores: &[f64]) -> Vec<f64> {
    let total: f64 = scores.iter().map(|s| s.max(0.0)).sum();
    scores.iter().map(|s| if total > 0.0 { s.max(0.0) / total } else { 0.0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(i: i64) -> CommonTime {
        CommonTime::from_nanos(i * 50_000_000)
    }

    #[test]
    fn drop_rate_counts_missing_sequence_numbers_and_silence() {
        let mut q = DeviceQuality::new(DiversityConfig::default());
        for i in (0..40).step_by(2) {
            q.observe(i as u32, at(i), -60.0, false);
        }
        // Every other report of 39 seqs (0..=38): 20 of 39 arrived.
        assert!((q.drop_rate(at(38)) - 19.0 / 39.0).abs() < 1e-9);
        // Then 2 s of silence: the whole window is missing.
        assert_eq!(q.drop_rate(at(38 + 40)), 1.0);
        assert_eq!(q.score(at(38 + 40)), 0.0);
    }

    #[test]
    fn a_shadowed_jumpy_device_loses_to_a_clean_one() {
        let config = DiversityConfig::default();
        let (mut clean, mut shadowed) = (DeviceQuality::new(config), DeviceQuality::new(config));
        for i in 0..40 {
            clean.observe(i as u32, at(i), -62.0, false);
            if i % 3 == 0 {
                shadowed.observe(i as u32, at(i), -80.0, i == 9);
            }
        }
        let scores = [shadowed.score(at(39)), clean.score(at(39))];
        assert_eq!(best_device(&scores), Some(1));
        let w = weights(&scores);
        assert!((w[0] + w[1] - 1.0).abs() < 1e-12 && w[1] > 0.9, "{w:?}");
        assert_eq!(best_device(&[0.0, 0.0]), None);
    }

    #[test]
    fn sequence_numbers_may_wrap() {
        let mut q = DeviceQuality::new(DiversityConfig::default());
        for i in 0..40u32 {
            q.observe((u32::MAX - 20).wrapping_add(i), at(i64::from(i)), -60.0, false);
        }
        assert_eq!(q.drop_rate(at(39)), 0.0);
    }
}
