//! The autopilot's boot-time stamps on the common clock.
//!
//! Autopilots stamp their messages with `time_boot_ms`, milliseconds since they powered up.
//! Two messages place that clock on the agent's:
//!
//! - TIMESYNC: the agent sends `{tc1: 0, ts1: now}`; the autopilot answers with its boot time
//!   in `tc1` and the agent's stamp echoed in `ts1`. With `t` the answer's arrival,
//!   `common − boot = (ts1 + t)/2 − tc1`, wrong by at most half the round trip. The answer
//!   with the shortest round trip among the last few wins (as NTP filters), so one delayed
//!   reply cannot move the mapping.
//! - SYSTEM_TIME: the autopilot's Unix time (from its GNSS) and boot time at one instant.
//!   That is the common clock only as far as the autopilot's UTC agrees with it, so it is used
//!   only until the autopilot answers a TIMESYNC, or when it never does.
//!
//! A boot time that runs backwards means the autopilot rebooted: the mapping starts again.

use std::collections::VecDeque;

use ultraspot_protocol::CommonTime;
use ultraspot_protocol::time::NANOS_PER_MILLI;

/// Round trips kept for the shortest-round-trip filter; at 1 Hz, the last 8 s, over which a
/// 50 ppm autopilot crystal drifts 0.4 ms.
const SAMPLES: usize = 8;
/// Requests whose answers are still accepted; older stamps are someone else's exchange.
const PENDING: usize = 8;
/// An answer later than this after its request is not trusted, ns.
const MAX_ROUND_TRIP_NS: i64 = 1_000 * NANOS_PER_MILLI;
/// A boot time this far behind the last one is a reboot, not reordering, ms.
const REBOOT_STEP_MS: u32 = 10_000;

/// Where the current mapping came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeSource {
    Timesync,
    SystemTime,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// Common time minus autopilot boot time, ns.
    offset_ns: i64,
    round_trip_ns: i64,
}

/// Maps the autopilot's boot time to the common clock.
#[derive(Debug, Clone, Default)]
pub struct BootClock {
    samples: VecDeque<Sample>,
    pending: VecDeque<i64>,
    /// Common minus boot time from SYSTEM_TIME, ns.
    system_time_offset_ns: Option<i64>,
    last_boot_ms: Option<u32>,
    reboots: u64,
}

impl BootClock {
    /// The `ts1` of a TIMESYNC request sent at `now`; remembered to match its answer.
    pub fn request(&mut self, now: CommonTime) -> i64 {
        if self.pending.len() == PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(now.0);
        now.0
    }

    /// An answer to one of this agent's requests: `tc1` the autopilot's boot time, ns, `ts1`
    /// the request's stamp, received at `now`. Answers to stamps this agent did not send (a
    /// ground station's exchange on a shared link) are ignored; returns whether it was used.
    pub fn handle_timesync_answer(&mut self, tc1_ns: i64, ts1: i64, now: CommonTime) -> bool {
        let Some(at) = self.pending.iter().position(|&t| t == ts1) else { return false };
        self.pending.remove(at);
        let round_trip_ns = now.0 - ts1;
        if !(0..=MAX_ROUND_TRIP_NS).contains(&round_trip_ns) {
            return false;
        }
        if self.samples.len() == SAMPLES {
            self.samples.pop_front();
        }
        self.samples.push_back(Sample { offset_ns: ts1 + round_trip_ns / 2 - tc1_ns, round_trip_ns });
        true
    }

    /// A SYSTEM_TIME message: Unix time, µs, and boot time, ms, of one instant. A Unix time of
    /// 0 (no GNSS time yet) says nothing.
    pub fn handle_system_time(&mut self, unix_us: u64, boot_ms: u32) {
        self.observe_boot(boot_ms);
        let Ok(unix_ns) = i64::try_from(unix_us.saturating_mul(1_000)) else { return };
        if unix_ns > 0 {
            self.system_time_offset_ns = Some(unix_ns - i64::from(boot_ms) * NANOS_PER_MILLI);
        }
    }

    /// Notes a boot time seen in any message; a large step back forgets the mapping.
    pub fn observe_boot(&mut self, boot_ms: u32) {
        if self.last_boot_ms.is_some_and(|last| boot_ms.saturating_add(REBOOT_STEP_MS) < last) {
            self.samples.clear();
            self.system_time_offset_ns = None;
            self.reboots += 1;
        }
        self.last_boot_ms = Some(boot_ms);
    }

    /// Common time minus boot time, ns, its bound on the error, ns, and its source.
    pub fn offset(&self) -> Option<(i64, i64, TimeSource)> {
        let best = self.samples.iter().min_by_key(|s| s.round_trip_ns);
        match (best, self.system_time_offset_ns) {
            (Some(s), _) => Some((s.offset_ns, s.round_trip_ns / 2, TimeSource::Timesync)),
            // time_boot_ms has a resolution of 1 ms.
            (None, Some(offset)) => Some((offset, NANOS_PER_MILLI, TimeSource::SystemTime)),
            (None, None) => None,
        }
    }

    /// The common time of a boot-time stamp, ms; `None` until a mapping exists.
    pub fn to_common(&self, boot_ms: u32) -> Option<CommonTime> {
        self.offset().map(|(offset, _, _)| CommonTime(i64::from(boot_ms) * NANOS_PER_MILLI + offset))
    }

    /// The boot-time stamp, ms, of a common time; `None` without a mapping or before boot.
    pub fn to_boot_ms(&self, time: CommonTime) -> Option<u32> {
        let (offset, _, _) = self.offset()?;
        u32::try_from((time.0 - offset) / NANOS_PER_MILLI).ok()
    }

    /// Reboots seen.
    pub fn reboots(&self) -> u64 {
        self.reboots
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = NANOS_PER_MILLI;
    /// The autopilot booted at this common time.
    const BOOT: i64 = 1_767_225_600_000_000_000;

    #[test]
    fn timesync_splits_the_round_trip_and_keeps_the_shortest() {
        let mut clock = BootClock::default();
        // Sent at boot + 10 s; answered at boot + 10 s + 1 ms with a 4 ms round trip.
        let ts1 = clock.request(CommonTime(BOOT + 10_000 * MS));
        assert!(clock.handle_timesync_answer(10_001 * MS, ts1, CommonTime(BOOT + 10_004 * MS)));
        // offset = ts1 + 2 ms − tc1 = BOOT + 1 ms: the reply took 1 ms out and 3 ms back.
        assert_eq!(clock.offset(), Some((BOOT + MS, 2 * MS, TimeSource::Timesync)));
        // A 0.2 ms round trip answered mid-way replaces it.
        let ts1 = clock.request(CommonTime(BOOT + 11_000 * MS));
        assert!(clock.handle_timesync_answer(
            11_000 * MS + 100_000,
            ts1,
            CommonTime(BOOT + 11_000 * MS + 200_000)
        ));
        assert_eq!(clock.offset(), Some((BOOT, 100_000, TimeSource::Timesync)));
        // Then a slow one does not.
        let ts1 = clock.request(CommonTime(BOOT + 12_000 * MS));
        assert!(clock.handle_timesync_answer(12_010 * MS, ts1, CommonTime(BOOT + 12_030 * MS)));
        assert_eq!(clock.to_common(20_000), Some(CommonTime(BOOT + 20_000 * MS)));
        assert_eq!(clock.to_boot_ms(CommonTime(BOOT + 20_000 * MS)), Some(20_000));
    }

    #[test]
    fn answers_to_stamps_never_sent_or_too_late_are_ignored() {
        let mut clock = BootClock::default();
        assert!(!clock.handle_timesync_answer(5 * MS, 123, CommonTime(BOOT)));
        let ts1 = clock.request(CommonTime(BOOT + 10_000 * MS));
        assert!(!clock.handle_timesync_answer(10_000 * MS, ts1, CommonTime(BOOT + 11_001 * MS)));
        assert_eq!(clock.offset(), None);
    }

    #[test]
    fn system_time_serves_until_timesync_answers() {
        let mut clock = BootClock::default();
        let boot_unix_us = (BOOT / 1_000) as u64;
        clock.handle_system_time(0, 500);
        assert_eq!(clock.offset(), None, "no GNSS time yet");
        clock.handle_system_time(boot_unix_us + 2_000_000, 2_000);
        assert_eq!(clock.offset(), Some((BOOT, MS, TimeSource::SystemTime)));
        let ts1 = clock.request(CommonTime(BOOT + 3_000 * MS + 7));
        assert!(clock.handle_timesync_answer(3_000 * MS, ts1, CommonTime(BOOT + 3_000 * MS + 7)));
        assert_eq!(clock.offset(), Some((BOOT + 7, 0, TimeSource::Timesync)));
    }

    #[test]
    fn a_boot_time_that_jumps_back_is_a_reboot() {
        let mut clock = BootClock::default();
        clock.handle_system_time((BOOT / 1_000) as u64 + 60_000_000, 60_000);
        clock.observe_boot(59_000);
        assert!(clock.offset().is_some(), "1 s back is reordering");
        clock.observe_boot(1_000);
        assert_eq!((clock.offset(), clock.reboots()), (None, 1));
    }
}
