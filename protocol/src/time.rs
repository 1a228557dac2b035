//! Time on the swarm's common clock.
//!
//! Wi-Wi keeps the UAVs' clocks within nanoseconds of each other, so every message carries
//! plain integer nanoseconds on that shared clock. Like smoltcp's `Instant`, the type is built
//! from numbers: nothing in this crate reads a clock.

use std::fmt;
use std::ops::{Add, Sub};

use serde::{Deserialize, Serialize};

/// An instant on the common clock, in nanoseconds since the Unix epoch (1970-01-01T00:00:00Z).
///
/// Decoders reject negative values ("before the epoch"): they are always a bug upstream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct CommonTime(pub i64);

impl CommonTime {
    pub const EPOCH: CommonTime = CommonTime(0);

    pub const fn from_nanos(ns: i64) -> Self {
        Self(ns)
    }

    pub const fn as_nanos(self) -> i64 {
        self.0
    }

    /// Seconds since the epoch, for arithmetic in the estimators.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// The instant `secs` seconds after the epoch, rounded to the nearest nanosecond.
    pub fn from_secs_f64(secs: f64) -> Self {
        Self((secs * 1e9).round() as i64)
    }

    /// Signed nanoseconds from `earlier` to `self`.
    pub const fn nanos_since(self, earlier: CommonTime) -> i64 {
        self.0 - earlier.0
    }

    /// Signed seconds from `earlier` to `self`.
    pub fn secs_since(self, earlier: CommonTime) -> f64 {
        self.nanos_since(earlier) as f64 * 1e-9
    }

    /// Adds a signed span of nanoseconds, saturating instead of overflowing.
    pub const fn saturating_add_nanos(self, ns: i64) -> Self {
        Self(self.0.saturating_add(ns))
    }
}

impl Add<i64> for CommonTime {
    type Output = CommonTime;
    /// Adds nanoseconds.
    fn add(self, ns: i64) -> CommonTime {
        self.saturating_add_nanos(ns)
    }
}

impl Sub<i64> for CommonTime {
    type Output = CommonTime;
    /// Subtracts nanoseconds.
    fn sub(self, ns: i64) -> CommonTime {
        self.saturating_add_nanos(ns.saturating_neg())
    }
}

impl fmt::Display for CommonTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:09} s", self.0.div_euclid(1_000_000_000), self.0.rem_euclid(1_000_000_000))
    }
}

/// One second in nanoseconds.
pub const NANOS_PER_SEC: i64 = 1_000_000_000;
/// One millisecond in nanoseconds.
pub const NANOS_PER_MILLI: i64 = 1_000_000;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_in_nanoseconds() {
        let t = CommonTime::from_nanos(1_500_000_000);
        assert_eq!(t + 500_000_000, CommonTime(2_000_000_000));
        assert_eq!(t - 2_000_000_000, CommonTime(-500_000_000));
        assert_eq!((t + 250).nanos_since(t), 250);
        assert_eq!(CommonTime(i64::MAX) + 1, CommonTime(i64::MAX));
        assert!((CommonTime::from_secs_f64(1.25).as_secs_f64() - 1.25).abs() < 1e-12);
        assert_eq!(t.to_string(), "1.500000000 s");
    }
}
