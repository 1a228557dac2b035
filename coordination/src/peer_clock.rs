//! Does this UAV's clock agree with its peers'? A coarse check from the stamps of their plans.
//!
//! Every peer stamps its plan on the common clock as it publishes it (1 Hz); the agent reads
//! its own clock when one arrives. The difference is the transport delay (≥ 0) plus how far
//! this clock is ahead of the peer's. The smallest difference over the last few plans is the
//! best bound on the offset the network allows: queueing only ever adds. Once that bound is beyond the tolerance either way,
//! the two clocks cannot share a trigger instant and the coordinator refuses to commit with the
//! peer (SPEC §5: a trigger never fires outside its span). The check can only see offsets
//! larger than the network's delay: the Wi-Wi synchronisation, not this, is what keeps clocks
//! to nanoseconds.

use std::collections::{BTreeMap, VecDeque};

use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{CommonTime, UavId};

/// Tuning of [`PeerClocks`].
#[derive(Debug, Clone)]
pub struct PeerClockConfig {
    /// Largest offset to a peer's clock that is still trusted, ns (common time).
    pub tolerance_ns: i64,
    /// How many of a peer's latest stamps the bound is taken over; none is judged before.
    pub samples: usize,
}

impl Default for PeerClockConfig {
    fn default() -> Self {
        // 100 ms: far beyond what Wi-Wi-synchronised clocks disagree by, and above the few
        // tens of ms a loaded link adds to the best of eight stamps.
        Self { tolerance_ns: 100 * NANOS_PER_MILLI, samples: 8 }
    }
}

/// A change of verdict about one peer's clock.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The offset bound went beyond the tolerance: do not commit with this peer.
    Disagrees { offset_ns: i64 },
    /// Back within the tolerance.
    Agrees { offset_ns: i64 },
}

#[derive(Debug, Default)]
struct Peer {
    /// Own clock minus the peer's stamp at arrival, ns, latest last.
    lags: VecDeque<i64>,
    disagrees: bool,
}

/// The offset bound to every peer heard from.
#[derive(Debug, Default)]
pub struct PeerClocks {
    config: PeerClockConfig,
    peers: BTreeMap<UavId, Peer>,
}

impl PeerClocks {
    pub fn new(config: PeerClockConfig) -> Self {
        Self { config, peers: BTreeMap::new() }
    }

    /// A stamp of `peer`'s clock that arrived when this clock read `now`. Returns the new
    /// verdict when it changes.
    pub fn observe(&mut self, peer: &UavId, stamp: CommonTime, now: CommonTime) -> Option<Verdict> {
        let samples = self.config.samples.max(1);
        let entry = self.peers.entry(peer.clone()).or_default();
        entry.lags.push_back(now.nanos_since(stamp));
        if entry.lags.len() > samples {
            entry.lags.pop_front();
        }
        if entry.lags.len() < samples {
            return None;
        }
        let offset_ns = entry.lags.iter().copied().min().unwrap_or(0);
        let disagrees = offset_ns.unsigned_abs() > self.config.tolerance_ns.unsigned_abs();
        if disagrees == entry.disagrees {
            return None;
        }
        entry.disagrees = disagrees;
        Some(if disagrees { Verdict::Disagrees { offset_ns } } else { Verdict::Agrees { offset_ns } })
    }

    /// Whether `peer`'s clock is known to disagree beyond the tolerance.
    pub fn disagrees(&self, peer: &UavId) -> bool {
        self.peers.get(peer).is_some_and(|p| p.disagrees)
    }

    /// The peer is gone: its next life is judged afresh.
    pub fn forget(&mut self, peer: &UavId) {
        self.peers.remove(peer);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = NANOS_PER_MILLI;

    fn peer() -> UavId {
        UavId::new("a").unwrap()
    }

    fn checker() -> PeerClocks {
        PeerClocks::new(PeerClockConfig { tolerance_ns: 100 * MS, samples: 4 })
    }

    #[test]
    fn delay_alone_is_no_disagreement_however_bursty() {
        let mut clocks = checker();
        // Delays of 5 ms to 900 ms: one quick delivery in the window bounds the offset.
        for (i, delay_ms) in [900, 5, 400, 700, 650, 20, 800].into_iter().enumerate() {
            let stamp = CommonTime(1_000 * MS * i as i64);
            assert_eq!(clocks.observe(&peer(), stamp, stamp + delay_ms * MS), None);
        }
        assert!(!clocks.disagrees(&peer()));
    }

    #[test]
    fn a_clock_ahead_or_behind_beyond_the_tolerance_disagrees_after_a_full_window() {
        for skew_ms in [250, -250] {
            let mut clocks = checker();
            let arrive = |i: i64| (CommonTime(i * 100 * MS), CommonTime(i * 100 * MS + (skew_ms + 2) * MS));
            for i in 0..3 {
                let (stamp, now) = arrive(i);
                assert_eq!(clocks.observe(&peer(), stamp, now), None, "not judged before 4 samples");
            }
            let (stamp, now) = arrive(3);
            assert_eq!(
                clocks.observe(&peer(), stamp, now),
                Some(Verdict::Disagrees { offset_ns: (skew_ms + 2) * MS })
            );
            assert!(clocks.disagrees(&peer()));
            let (stamp, now) = arrive(4);
            assert_eq!(clocks.observe(&peer(), stamp, now), None, "only changes are reported");
        }
    }

    #[test]
    fn a_corrected_clock_agrees_again_and_a_lost_peer_is_forgotten() {
        let mut clocks = checker();
        for i in 0..4 {
            let _ = clocks.observe(&peer(), CommonTime(i * 10 * MS), CommonTime(i * 10 * MS + 500 * MS));
        }
        assert!(clocks.disagrees(&peer()));
        let mut verdicts = Vec::new();
        for i in 4..8 {
            verdicts.extend(clocks.observe(&peer(), CommonTime(i * 10 * MS), CommonTime(i * 10 * MS + MS)));
        }
        assert_eq!(verdicts, [Verdict::Agrees { offset_ns: MS }]);
        for i in 0..4 {
            let _ = clocks.observe(&peer(), CommonTime(i * 10 * MS), CommonTime(i * 10 * MS + 500 * MS));
        }
        clocks.forget(&peer());
        assert!(!clocks.disagrees(&peer()));
    }
}
