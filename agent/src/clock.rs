//! The common clock, as drivers read it.
//!
//! The sans-I/O cores never read a clock: their `now` is an argument. Drivers and the trigger
//! timer read one through [`Clock`], so tests can swap the host clock for a [`ManualClock`].

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use ultraspot_protocol::CommonTime;

/// A source of common-clock time.
pub trait Clock: Send + Sync {
    /// The current instant on the common clock.
    fn now(&self) -> CommonTime;
    /// Bound on how far [`Clock::now`] may be from the true common time, ns (≥ 0).
    fn uncertainty_ns(&self) -> i64;
    /// Common-clock nanoseconds that pass per host nanosecond: 1 for the real common clock, the
    /// acceleration factor of a simulation or replay. Timers divide by it to sleep host time.
    fn rate(&self) -> f64 {
        1.0
    }

    /// Host nanoseconds until the clock reads `deadline` (≤ 0 once it has), rounded up so a
    /// sleep of that long never wakes before it.
    fn host_nanos_until(&self, deadline: CommonTime) -> i64 {
        (deadline.nanos_since(self.now()) as f64 / self.rate()).ceil() as i64
    }
}

/// The host clock shifted onto the common clock by the offset the Wi-Wi synchronisation measures.
///
/// Readings advance with the monotonic clock from one wall-clock anchor taken at construction:
/// an NTP step of the host would otherwise move every armed trigger, or make one fire twice.
/// Offset and uncertainty are atomics so one shared clock can be corrected while timers read it.
#[derive(Debug)]
pub struct SystemClock {
    anchor: Instant,
    /// Wall time at `anchor`, ns since the Unix epoch.
    anchor_ns: i64,
    /// Common time minus host time, ns.
    offset_ns: AtomicI64,
    uncertainty_ns: AtomicI64,
}

impl SystemClock {
    /// `offset_ns`: common time minus host time; `uncertainty_ns`: bound on the offset's error.
    pub fn new(offset_ns: i64, uncertainty_ns: i64) -> Self {
        let wall = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        Self {
            anchor: Instant::now(),
            anchor_ns: i64::try_from(wall).unwrap_or(i64::MAX),
            offset_ns: AtomicI64::new(offset_ns),
            uncertainty_ns: AtomicI64::new(uncertainty_ns),
        }
    }

    /// Applies a new offset measurement, ns (common time minus host time).
    pub fn set_offset(&self, offset_ns: i64, uncertainty_ns: i64) {
        self.offset_ns.store(offset_ns, Ordering::Relaxed);
        self.uncertainty_ns.store(uncertainty_ns, Ordering::Relaxed);
    }
}

impl Clock for SystemClock {
    fn now(&self) -> CommonTime {
        let elapsed_ns = i64::try_from(self.anchor.elapsed().as_nanos()).unwrap_or(i64::MAX);
        CommonTime(
            self.anchor_ns.saturating_add(elapsed_ns).saturating_add(self.offset_ns.load(Ordering::Relaxed)),
        )
    }

    fn uncertainty_ns(&self) -> i64 {
        self.uncertainty_ns.load(Ordering::Relaxed)
    }
}

/// A clock that only moves when told to. Clones share one time, so a test can hold one handle
/// and give another to the code under test.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicI64>,
    uncertainty_ns: Arc<AtomicI64>,
}

impl ManualClock {
    pub fn new(start: CommonTime) -> Self {
        let clock = Self::default();
        clock.set(start);
        clock
    }

    pub fn set(&self, now: CommonTime) {
        self.now_ns.store(now.as_nanos(), Ordering::Relaxed);
    }

    /// Moves the clock by `ns` nanoseconds (negative to step it back).
    pub fn advance(&self, ns: i64) {
        self.now_ns.fetch_add(ns, Ordering::Relaxed);
    }

    pub fn set_uncertainty(&self, ns: i64) {
        self.uncertainty_ns.store(ns, Ordering::Relaxed);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> CommonTime {
        CommonTime(self.now_ns.load(Ordering::Relaxed))
    }

    fn uncertainty_ns(&self) -> i64 {
        self.uncertainty_ns.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::time::NANOS_PER_SEC;

    use super::*;

    #[test]
    fn system_clock_applies_its_offset_and_never_goes_back() {
        let host = SystemClock::new(0, 0);
        let shifted = SystemClock::new(3_600 * NANOS_PER_SEC, 40);
        let (a, b) = (host.now(), shifted.now());
        assert!(b.nanos_since(a) > 3_599 * NANOS_PER_SEC, "offset not applied: {a} vs {b}");
        assert_eq!(shifted.uncertainty_ns(), 40);
        let later = host.now();
        assert!(later >= a);
    }

    #[test]
    fn manual_clock_clones_share_one_time() {
        let clock = ManualClock::new(CommonTime(1_000));
        let handle = clock.clone();
        handle.advance(500);
        handle.set_uncertainty(7);
        assert_eq!(clock.now(), CommonTime(1_500));
        assert_eq!(clock.uncertainty_ns(), 7);
    }
}
