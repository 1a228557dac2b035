//! The radio network between the agents, as their messages meet it (`[network]`).
//!
//! Zenoh between UAVs runs over a radio link (Wi-Fi or a sub-GHz telemetry mesh), not over
//! loopback: every message takes a least delay plus a jitter, and poses, sent best effort at
//! 20 Hz, are lost in bursts while a link fades. One [`PeerLink`] per ordered pair of UAVs:
//! messages of one sender keep their order (one Zenoh session), a lost pose is gone, and the
//! draws are keyed by (seed, sender, receiver), so a run is reproducible.
//!
//! The in-process swarm (`ultraspot_scenarios::live`) carries every message over these
//! links; the offline estimators see the peers' poses as the visitor's agent heard them
//! ([`heard_by`]).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{CommonTime, UavId};

use crate::noise::stream;

/// How messages between two agents travel (`[network]` in a scenario file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkConfig {
    /// Least one-way delay of a message, ms.
    pub latency_ms: f64,
    /// Mean delay on top of it, ms, exponentially distributed (a retry on the radio, a
    /// queue): most messages are quick, a few are late.
    pub jitter_ms: f64,
    /// Long-run share of peer poses lost, 0–1. Spots, plans, device lists and the
    /// negotiation are sent reliably and only delayed (the negotiation's own losses:
    /// `negotiation_loss` of the live run).
    pub pose_loss: f64,
    /// Mean length of a burst of lost poses, s: a link fades for a while, it does not drop
    /// one pose in ten at random.
    pub loss_burst_s: f64,
}

impl Default for NetworkConfig {
    /// A fading air-to-air link: 20 ms, 10 ms of mean jitter, a tenth of the poses lost in
    /// bursts of half a second. An assumption, not a measurement of a real swarm's radio: a
    /// link between moving UAVs tens of metres apart, harsh rather than kind, as the other
    /// impairments are (scenarios/README.md, "Impairments", has what it costs against
    /// [`NetworkConfig::good`]).
    fn default() -> Self {
        NetworkConfig { latency_ms: 20.0, jitter_ms: 10.0, pose_loss: 0.1, loss_burst_s: 0.5 }
    }
}

impl NetworkConfig {
    /// A perfect network: no delay, no loss.
    pub fn ideal() -> NetworkConfig {
        NetworkConfig { latency_ms: 0.0, jitter_ms: 0.0, pose_loss: 0.0, loss_burst_s: 0.5 }
    }

    /// A good link: every message 5 ms late, none lost (the default before 2026-12-22).
    pub fn good() -> NetworkConfig {
        NetworkConfig { latency_ms: 5.0, ..NetworkConfig::ideal() }
    }

    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        for (name, v) in [("latency_ms", self.latency_ms), ("jitter_ms", self.jitter_ms)] {
            if !(0.0..=10_000.0).contains(&v) {
                return Err((name.into(), "must be within 0…10000 ms".into()));
            }
        }
        if !(0.0..1.0).contains(&self.pose_loss) {
            return Err(("pose_loss".into(), "must be a share in 0…1 (1 would lose every pose)".into()));
        }
        if !(self.loss_burst_s > 0.0 && self.loss_burst_s.is_finite()) {
            return Err(("loss_burst_s".into(), "must be > 0 s".into()));
        }
        Ok(())
    }
}

impl std::fmt::Display for NetworkConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ms least delay, {} ms mean jitter", self.latency_ms, self.jitter_ms)?;
        if self.pose_loss > 0.0 {
            write!(f, ", {} % of peer poses lost in {} s bursts", self.pose_loss * 100.0, self.loss_burst_s)?;
        }
        Ok(())
    }
}

/// The link from one agent to another.
#[derive(Debug, Clone)]
pub struct PeerLink {
    config: NetworkConfig,
    rng: ChaCha8Rng,
    /// Whether the link is in a fade (losing every pose).
    fading: bool,
    /// When the fade state was last drawn.
    drawn_at: Option<CommonTime>,
    /// When the last message delivered arrives: the next one not before.
    last_arrival: CommonTime,
}

impl PeerLink {
    pub fn new(config: &NetworkConfig, seed: u64, from: &UavId, to: &UavId) -> PeerLink {
        PeerLink {
            config: config.clone(),
            rng: stream(seed, &format!("{}>{}", from.as_str(), to.as_str()), "network"),
            fading: false,
            drawn_at: None,
            last_arrival: CommonTime::EPOCH,
        }
    }

    /// When a message sent at `sent` arrives, or `None` when it is lost (only a `pose` can
    /// be). Calls must come in the order of sending.
    pub fn carry(&mut self, sent: CommonTime, pose: bool) -> Option<CommonTime> {
        let c = &self.config;
        // The fade is a two-state Markov process in time: it ends at rate 1/burst and starts
        // at the rate that makes `pose_loss` the long-run share of time in it.
        let dt_s = self.drawn_at.map_or(f64::INFINITY, |t| sent.secs_since(t).max(0.0));
        self.drawn_at = Some(sent);
        if c.pose_loss > 0.0 {
            let share = c.pose_loss;
            let p = if self.fading {
                1.0 - (-dt_s / c.loss_burst_s).exp()
            } else {
                1.0 - (-dt_s * share / ((1.0 - share) * c.loss_burst_s)).exp()
            };
            let u = self.rng.random::<f64>();
            // The first message finds the link in its stationary state.
            self.fading = if dt_s.is_infinite() { u < share } else { self.fading ^ (u < p) };
        }
        let extra_ms = -c.jitter_ms * (1.0 - self.rng.random::<f64>()).ln();
        if pose && self.fading {
            return None;
        }
        let delay_ns = ((c.latency_ms + extra_ms) * 1e6).round() as i64;
        let arrival = (sent + delay_ns).max(self.last_arrival);
        self.last_arrival = arrival;
        Some(arrival)
    }
}

/// The measurement records of a simulated run (time-ordered) as `listener`'s agent had them:
/// its own as they were, each peer's poses delayed or lost on that peer's [`PeerLink`] to
/// it, in the order they arrived. A pose keeps the instant it was taken (its `time`); only its
/// place in the sequence moves.
pub fn heard_by(
    records: &[LogRecord],
    listener: &UavId,
    network: &NetworkConfig,
    seed: u64,
) -> Vec<LogRecord> {
    let mut links: Vec<(UavId, PeerLink)> = Vec::new();
    let mut heard: Vec<(CommonTime, usize, &LogRecord)> = Vec::with_capacity(records.len());
    // Records without an instant of their own (meta, spots, truth) keep their place: the
    // instant of the record before them.
    let mut latest = CommonTime::EPOCH;
    for (order, record) in records.iter().enumerate() {
        latest = record.time().unwrap_or(latest).max(latest);
        let at = match record {
            LogRecord::Pose(p) if &p.uav != listener => {
                let link = match links.iter().position(|(uav, _)| uav == &p.uav) {
                    Some(i) => &mut links[i].1,
                    None => {
                        links.push((p.uav.clone(), PeerLink::new(network, seed, &p.uav, listener)));
                        &mut links.last_mut().expect("just pushed").1
                    }
                };
                match link.carry(p.time, true) {
                    Some(at) => at,
                    None => continue,
                }
            }
            other => other.time().unwrap_or(latest),
        };
        heard.push((at, order, record));
    }
    heard.sort_by_key(|(at, order, _)| (*at, *order));
    heard.into_iter().map(|(_, _, record)| record.clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(config: NetworkConfig) -> PeerLink {
        PeerLink::new(&config, 7, &UavId::new("a").unwrap(), &UavId::new("b").unwrap())
    }

    /// Poses at 20 Hz for `seconds`: (sent, arrival) of those that arrive.
    fn carried(link: &mut PeerLink, seconds: i64) -> Vec<(CommonTime, CommonTime)> {
        (0..seconds * 20)
            .map(|k| CommonTime(1_000_000_000 + k * 50_000_000))
            .filter_map(|sent| link.carry(sent, true).map(|at| (sent, at)))
            .collect()
    }

    #[test]
    fn a_network_reads_as_what_it_does() {
        assert_eq!(
            NetworkConfig::default().to_string(),
            "20 ms least delay, 10 ms mean jitter, 10 % of peer poses lost in 0.5 s bursts"
        );
        assert_eq!(NetworkConfig::good().to_string(), "5 ms least delay, 0 ms mean jitter");
    }

    #[test]
    fn an_ideal_network_delivers_every_pose_at_once() {
        let mut l = link(NetworkConfig::ideal());
        let got = carried(&mut l, 10);
        assert_eq!(got.len(), 200);
        assert!(got.iter().all(|(sent, at)| sent == at));
    }

    #[test]
    fn poses_are_late_by_the_latency_plus_the_mean_jitter_and_keep_their_order() {
        let config = NetworkConfig { pose_loss: 0.0, ..NetworkConfig::default() };
        let got = carried(&mut link(config), 1000);
        assert_eq!(got.len(), 20_000);
        let delays_ms: Vec<f64> = got.iter().map(|(s, a)| a.nanos_since(*s) as f64 / 1e6).collect();
        let mean = delays_ms.iter().sum::<f64>() / delays_ms.len() as f64;
        // 20 ms + 10 ms mean jitter; ordering only ever adds.
        assert!((29.5..31.5).contains(&mean), "mean delay {mean:.2} ms");
        assert!(delays_ms.iter().all(|d| *d >= 20.0), "none before the least delay");
        assert!(got.windows(2).all(|w| w[0].1 <= w[1].1), "in the order sent");
    }

    #[test]
    fn a_tenth_of_the_poses_is_lost_in_bursts_of_half_a_second() {
        let mut l = link(NetworkConfig::default());
        let sent = 20 * 2000;
        let got = carried(&mut l, 2000);
        let lost = 1.0 - got.len() as f64 / sent as f64;
        assert!((0.085..0.115).contains(&lost), "lost {:.3}", lost);
        // Gaps: a lost burst of 0.5 s is 10 poses at 20 Hz on average.
        let gaps: Vec<i64> = got
            .windows(2)
            .map(|w| w[1].0.nanos_since(w[0].0) / 50_000_000 - 1)
            .filter(|missing| *missing > 0)
            .collect();
        let mean_gap = gaps.iter().sum::<i64>() as f64 / gaps.len() as f64;
        assert!((7.0..13.0).contains(&mean_gap), "mean burst {mean_gap:.1} poses");
    }

    #[test]
    fn the_listener_hears_its_own_records_as_they_were_and_a_peers_poses_late() {
        use ultraspot_protocol::{Enu, FixKind, Pose, Quaternion};
        let pose = |uav: &str, ms: i64| {
            LogRecord::Pose(Pose {
                uav: UavId::new(uav).unwrap(),
                time: CommonTime(ms * 1_000_000),
                position: Enu::ZERO,
                orientation: Quaternion::IDENTITY,
                velocity: Enu::ZERO,
                fix: FixKind::Rtk,
            })
        };
        let records = vec![pose("a", 0), pose("b", 10), pose("b", 40), pose("a", 50), pose("b", 90)];
        let b = UavId::new("b").unwrap();
        let late = NetworkConfig { latency_ms: 35.0, ..NetworkConfig::ideal() };
        let heard = heard_by(&records, &b, &late, 1);
        // a's poses of 0 and 50 ms arrive at 35 and 85 ms.
        let order: Vec<(String, i64)> = heard
            .iter()
            .map(|r| match r {
                LogRecord::Pose(p) => (p.uav.as_str().to_owned(), p.time.as_nanos() / 1_000_000),
                other => panic!("{other:?}"),
            })
            .collect();
        let want = [("b", 10), ("a", 0), ("b", 40), ("a", 50), ("b", 90)].map(|(u, t)| (u.to_owned(), t));
        assert_eq!(order, want);
        assert_eq!(heard_by(&records, &b, &NetworkConfig::ideal(), 1), records);
    }
}
