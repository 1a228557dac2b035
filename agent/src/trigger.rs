//! Firing triggers on time: [`PreciseSleep`], the hybrid timer the agent's trigger task sleeps
//! with until the next edge of its [`TriggerPlan`] (re-exported from the coordination crate,
//! where the arming table lives, sans I/O).

use std::time::Duration;

pub use ultraspot_coordination::trigger::*;
use ultraspot_protocol::CommonTime;
use ultraspot_protocol::time::NANOS_PER_MILLI;

use crate::clock::Clock;

/// The hybrid timer of SPEC §5: sleep on the runtime's timer until shortly before the deadline,
/// then spin on the clock. OS timers wake late by tens of µs to a few ms; spinning the last
/// stretch trades that much CPU for precision.
#[derive(Debug, Clone, Copy)]
pub struct PreciseSleep {
    /// How long before the deadline sleeping stops and spinning starts, ns.
    pub spin_margin_ns: i64,
}

impl Default for PreciseSleep {
    fn default() -> Self {
        Self { spin_margin_ns: 2 * NANOS_PER_MILLI }
    }
}

impl PreciseSleep {
    /// Waits until `clock` reads at least `deadline` and returns that first reading, so the
    /// caller never fires early. The spin blocks the calling thread for up to
    /// `spin_margin_ns`; run it on a worker that may block. The clock is re-read after the sleep,
    /// so offset corrections made meanwhile are honoured.
    pub async fn until<C: Clock + ?Sized>(&self, clock: &C, deadline: CommonTime) -> CommonTime {
        let sleep_ns = clock.host_nanos_until(deadline) - self.spin_margin_ns;
        if let Ok(sleep_ns) = u64::try_from(sleep_ns) {
            tokio::time::sleep(Duration::from_nanos(sleep_ns)).await;
        }
        loop {
            let now = clock.now();
            if now >= deadline {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::{ScheduleId, SpotId, SpotRef, TriggerEdge, UavId, Window};

    use super::*;
    use crate::clock::SystemClock;
    use crate::negotiation::Span;

    fn window(schedule: &str, on: CommonTime) -> Window {
        let id = |s: &str| UavId::try_from(s.to_owned()).expect("valid id");
        Window {
            schedule: ScheduleId::try_from(schedule.to_owned()).expect("valid id"),
            visitor: id("v"),
            spot: SpotRef { owner: id("o"), spot: SpotId::try_from("s".to_owned()).expect("valid id") },
            epoch: 1,
            on_time: on,
            off_time: on + NANOS_PER_MILLI,
            guard_ns: 10 * NANOS_PER_MILLI,
            commit_deadline: on,
        }
    }

    #[tokio::test]
    async fn precise_sleep_never_wakes_early_and_switches_on_only_inside_the_window() {
        let clock = SystemClock::new(0, 0);
        let sleep = PreciseSleep::default();
        let mut lateness_ns = Vec::new();
        for i in 0..20 {
            let on = clock.now() + 5 * NANOS_PER_MILLI;
            let w = window(&format!("s{i}"), on);
            let mut p = TriggerPlan::new(w.visitor.clone());
            p.arm(&w, clock.now()).expect("arms");
            while let Some(due) = p.next_due() {
                let woke = sleep.until(&clock, due.planned).await;
                assert!(woke >= due.planned, "woke {} ns early", due.planned.nanos_since(woke));
                match p.fire(&due, woke) {
                    Some(event) => {
                        if event.edge == TriggerEdge::On {
                            assert!(
                                Span::of(&w).contains(event.actual_time) && event.actual_time < w.off_time
                            );
                        }
                        lateness_ns.push(event.lateness_ns());
                    }
                    None => assert!(
                        due.edge == TriggerEdge::On && woke >= w.off_time,
                        "only a switch-on after the window may be refused"
                    ),
                }
            }
        }
        // A measurement, not an assertion: it depends on the machine's load.
        lateness_ns.sort_unstable();
        if let (Some(median), Some(max)) = (lateness_ns.get(lateness_ns.len() / 2), lateness_ns.last()) {
            println!(
                "precise sleep lateness over {} edges: median {median} ns, max {max} ns",
                lateness_ns.len()
            );
        }
    }
}
