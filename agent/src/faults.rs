//! Fault injection (`[faults]`), for rehearsing a swarm under loss, delay and a wrong clock.
//!
//! ```toml
//! [faults]
//! drop_negotiation = 0.3        # fraction of outgoing schedule requests and replies dropped
//! delay_negotiation_ms = 50     # host ms each outgoing one waits before it is sent
//! clock_skew_ns = 2_000_000_000 # added to every reading of the agent's common clock
//! seed = 7                      # of the drop draws, so a run can be repeated
//! ```
//!
//! Everything defaults to "no fault". Drops and delays act where a real network would lose or
//! hold a message, at the edge of the agent: the visitor's requests as they leave (the core
//! retransmits on its own timer) and the owner's replies (the querier times out). The skew
//! moves the clock the coordinator and the trigger task read, not the source's: a host whose
//! offset to the common clock is wrong while its Wi-Wi devices and sensors stamp correctly.

use std::sync::Arc;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use ultraspot_protocol::CommonTime;

use crate::clock::Clock;

/// The `[faults]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Probability in [0, 1] that an outgoing negotiation message (request or reply) is dropped.
    pub drop_negotiation: f64,
    /// Host milliseconds every outgoing negotiation message is held before it is sent.
    pub delay_negotiation_ms: u64,
    /// Added to every reading of the agent's common clock, ns (negative: behind).
    pub clock_skew_ns: i64,
    /// Seed of the drop draws.
    pub seed: u64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self { drop_negotiation: 0.0, delay_negotiation_ms: 0, clock_skew_ns: 0, seed: 1 }
    }
}

impl FaultConfig {
    /// Checks the values serde cannot; the error is (field, problem).
    pub fn check(&self) -> Result<(), (&'static str, &'static str)> {
        if !(0.0..=1.0).contains(&self.drop_negotiation) {
            return Err(("drop_negotiation", "must be a fraction in [0, 1]"));
        }
        Ok(())
    }

    pub fn is_none(&self) -> bool {
        self.drop_negotiation == 0.0 && self.delay_negotiation_ms == 0 && self.clock_skew_ns == 0
    }
}

/// What happens to one outgoing negotiation message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    Drop,
    /// Send it after this long (host time; zero: at once).
    Send(Duration),
}

/// Draws the fate of each outgoing negotiation message.
#[derive(Debug)]
pub struct FaultInjector {
    drop: f64,
    delay: Duration,
    rng: ChaCha8Rng,
}

impl FaultInjector {
    pub fn new(config: &FaultConfig) -> Self {
        Self {
            drop: config.drop_negotiation,
            delay: Duration::from_millis(config.delay_negotiation_ms),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
        }
    }

    pub fn next_fate(&mut self) -> Fate {
        // No draw without loss, so that a run without faults consumes nothing.
        if self.drop > 0.0 && self.rng.random_bool(self.drop) { Fate::Drop } else { Fate::Send(self.delay) }
    }
}

/// A clock that reads `skew_ns` off the one it wraps.
pub struct SkewedClock {
    inner: Arc<dyn Clock>,
    skew_ns: i64,
}

impl SkewedClock {
    /// `inner` itself when there is no skew.
    pub fn wrap(inner: Arc<dyn Clock>, skew_ns: i64) -> Arc<dyn Clock> {
        if skew_ns == 0 { inner } else { Arc::new(SkewedClock { inner, skew_ns }) }
    }
}

impl Clock for SkewedClock {
    fn now(&self) -> CommonTime {
        self.inner.now().saturating_add_nanos(self.skew_ns)
    }

    /// The skew is a fault the agent does not know about: it still claims its clock's bound.
    fn uncertainty_ns(&self) -> i64 {
        self.inner.uncertainty_ns()
    }

    fn rate(&self) -> f64 {
        self.inner.rate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;

    #[test]
    fn drops_about_the_configured_share_and_delays_the_rest() {
        let config =
            FaultConfig { drop_negotiation: 0.3, delay_negotiation_ms: 40, ..FaultConfig::default() };
        let mut faults = FaultInjector::new(&config);
        let fates: Vec<Fate> = (0..10_000).map(|_| faults.next_fate()).collect();
        let dropped = fates.iter().filter(|f| **f == Fate::Drop).count();
        assert!((2_800..3_200).contains(&dropped), "{dropped} of 10 000 dropped at 30 %");
        let held = Fate::Send(Duration::from_millis(40));
        assert!(fates.iter().all(|f| *f == Fate::Drop || *f == held));
        let again: Vec<Fate> = {
            let mut faults = FaultInjector::new(&config);
            (0..10_000).map(|_| faults.next_fate()).collect()
        };
        assert_eq!(fates, again, "one seed, one sequence of drops");
    }

    #[test]
    fn without_faults_everything_goes_at_once() {
        let mut faults = FaultInjector::new(&FaultConfig::default());
        assert!((0..100).all(|_| faults.next_fate() == Fate::Send(Duration::ZERO)));
        assert!(FaultConfig::default().is_none());
        assert!(FaultConfig { drop_negotiation: 1.5, ..FaultConfig::default() }.check().is_err());
    }

    #[test]
    fn a_skewed_clock_reads_ahead_by_its_skew() {
        let clock = ManualClock::new(CommonTime(1_000_000));
        let skewed = SkewedClock::wrap(Arc::new(clock.clone()), -250);
        assert_eq!(skewed.now(), CommonTime(999_750));
        clock.advance(1_000);
        assert_eq!(skewed.now(), CommonTime(1_000_750));
    }
}
