//! Trigger planning: when to switch the transceiver, and whether a switch is still allowed.
//!
//! [`TriggerPlan`] is one UAV's arming table, sans I/O like the negotiation: arm committed
//! windows, sleep until [`TriggerPlan::poll_timeout`] with [`PreciseSleep`], then ask
//! [`TriggerPlan::fire`]. `fire` is the last line of defence of SPEC §5: at the instant of
//! firing it re-checks that the schedule is still armed at that epoch and that the instant lies
//! in the window's [`Span`], [on − guard, off + guard] — whatever happened during the sleep.

use std::collections::BTreeMap;
use std::time::Duration;

use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{CommonTime, ScheduleId, ScheduleStep, TriggerEdge, TriggerEvent, UavId, Window};

use crate::clock::Clock;
use crate::negotiation::{Span, is_well_formed};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    #[error("schedule {schedule} already reached epoch {held}; epoch {offered} is not newer")]
    NotNewer { schedule: ScheduleId, held: u32, offered: u32 },
    #[error("window of schedule {0} is malformed")]
    Malformed(ScheduleId),
}

/// An edge to fire, as planned when the driver went to sleep. Hand it back to
/// [`TriggerPlan::fire`], which checks it is still valid.
#[derive(Debug, Clone, PartialEq)]
pub struct DueTrigger {
    pub step: ScheduleStep,
    pub edge: TriggerEdge,
    pub planned: CommonTime,
}

/// The latest epoch seen of one schedule. Once cancelled or done it stays as a tombstone
/// (a few bytes) so that a late arm of that epoch cannot bring it back.
#[derive(Debug)]
struct Record {
    epoch: u32,
    armed: Option<Armed>,
}

#[derive(Debug)]
struct Armed {
    window: Window,
    on_pending: bool,
    off_pending: bool,
}

impl Armed {
    fn pending(&self) -> impl Iterator<Item = (TriggerEdge, CommonTime)> {
        let on = self.on_pending.then_some((TriggerEdge::On, self.window.on_time));
        let off = self.off_pending.then_some((TriggerEdge::Off, self.window.off_time));
        on.into_iter().chain(off)
    }

    fn pending_mut(&mut self, edge: TriggerEdge) -> &mut bool {
        match edge {
            TriggerEdge::On => &mut self.on_pending,
            TriggerEdge::Off => &mut self.off_pending,
        }
    }
}

/// The arming table of one UAV's transceiver.
#[derive(Debug)]
pub struct TriggerPlan {
    /// The UAV whose transceiver switches, named in every [`TriggerEvent`].
    uav: UavId,
    schedules: BTreeMap<(UavId, ScheduleId), Record>,
}

impl TriggerPlan {
    pub fn new(uav: UavId) -> Self {
        Self { uav, schedules: BTreeMap::new() }
    }

    /// Arms both edges of a committed window. Arming the same window again is a no-op; a newer
    /// epoch supersedes the armed one.
    pub fn arm(&mut self, window: &Window) -> Result<(), ArmError> {
        if !is_well_formed(window) {
            return Err(ArmError::Malformed(window.schedule.clone()));
        }
        let key = (window.visitor.clone(), window.schedule.clone());
        if let Some(record) = self.schedules.get(&key) {
            let same = record.armed.as_ref().is_some_and(|a| a.window == *window);
            if same {
                return Ok(());
            }
            if window.epoch <= record.epoch {
                let (schedule, held, offered) = (window.schedule.clone(), record.epoch, window.epoch);
                return Err(ArmError::NotNewer { schedule, held, offered });
            }
        }
        let armed = Armed { window: window.clone(), on_pending: true, off_pending: true };
        self.schedules.insert(key, Record { epoch: window.epoch, armed: Some(armed) });
        Ok(())
    }

    /// Voids `step` and every older epoch of its schedule, armed or not yet armed.
    pub fn cancel(&mut self, step: &ScheduleStep) {
        let key = (step.visitor.clone(), step.schedule.clone());
        let record = self.schedules.entry(key).or_insert(Record { epoch: step.epoch, armed: None });
        if record.epoch <= step.epoch {
            *record = Record { epoch: step.epoch, armed: None };
        }
    }

    /// The earliest edge still to fire.
    #[must_use]
    pub fn next_due(&self) -> Option<DueTrigger> {
        self.schedules
            .values()
            .filter_map(|r| r.armed.as_ref())
            .flat_map(|a| a.pending().map(move |(edge, planned)| (a, edge, planned)))
            .min_by_key(|(_, _, planned)| *planned)
            .map(|(a, edge, planned)| DueTrigger { step: a.window.step(), edge, planned })
    }

    /// When the next edge is due; sleep until then and call [`TriggerPlan::fire`].
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        self.next_due().map(|due| due.planned)
    }

    /// Fires `due` at the measured instant `actual`, or refuses: `None` when its epoch is no
    /// longer armed (aborted or superseded), the edge already fired, or `actual` is outside the
    /// span. An edge whose span has passed is dropped, so it stops being due.
    #[must_use]
    pub fn fire(&mut self, due: &DueTrigger, actual: CommonTime) -> Option<TriggerEvent> {
        let key = (due.step.visitor.clone(), due.step.schedule.clone());
        let record = self.schedules.get_mut(&key)?;
        let armed = record.armed.as_mut().filter(|a| a.window.epoch == due.step.epoch)?;
        let span = Span::of(&armed.window);
        let fires = span.contains(actual) && *armed.pending_mut(due.edge);
        if fires || actual > span.end {
            *armed.pending_mut(due.edge) = false;
        }
        let window = &armed.window;
        let event = fires.then(|| TriggerEvent {
            uav: self.uav.clone(),
            schedule: window.schedule.clone(),
            visitor: window.visitor.clone(),
            spot: window.spot.clone(),
            epoch: window.epoch,
            edge: due.edge,
            planned_time: match due.edge {
                TriggerEdge::On => window.on_time,
                TriggerEdge::Off => window.off_time,
            },
            actual_time: actual,
        });
        if !armed.on_pending && !armed.off_pending {
            record.armed = None;
        }
        event
    }
}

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
    use proptest::prelude::*;
    use ultraspot_protocol::time::NANOS_PER_MILLI;

    use super::*;
    use crate::clock::SystemClock;
    use crate::negotiation::harness::{at_ms, ms, schedule, spot_ref, uav};

    /// Schedule `s` of visitor `v` at `epoch`, on over [on_ms, off_ms) with a 10 ms guard.
    fn window(s: &str, epoch: u32, on_ms: i64, off_ms: i64) -> Window {
        Window {
            schedule: schedule(s),
            visitor: uav("v"),
            spot: spot_ref(),
            epoch,
            on_time: at_ms(on_ms),
            off_time: at_ms(off_ms),
            guard_ns: ms(10),
            commit_deadline: at_ms(on_ms),
        }
    }

    fn plan() -> TriggerPlan {
        TriggerPlan::new(uav("v"))
    }

    #[track_caller]
    fn due(plan: &TriggerPlan) -> DueTrigger {
        plan.next_due().expect("an edge is due")
    }

    #[test]
    fn fires_on_then_off_and_records_lateness() {
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000)).expect("arms");
        assert_eq!(p.poll_timeout(), Some(at_ms(1_000)));
        let on = due(&p);
        assert_eq!(p.fire(&on, at_ms(989)), None, "before on − guard");
        let fired = p.fire(&on, at_ms(1_003)).expect("fires");
        assert_eq!((fired.edge, fired.lateness_ns()), (TriggerEdge::On, 3 * NANOS_PER_MILLI));
        assert_eq!(p.fire(&on, at_ms(1_004)), None, "each edge fires once");
        let off = due(&p);
        assert_eq!(off.edge, TriggerEdge::Off);
        assert!(p.fire(&off, at_ms(2_000)).is_some());
        assert_eq!(p.next_due(), None);
        assert!(p.arm(&window("s", 1, 1_000, 2_000)).is_err(), "a finished epoch cannot be re-armed");
    }

    #[test]
    fn an_edge_past_its_span_is_dropped_unfired() {
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000)).expect("arms");
        let on = due(&p);
        assert_eq!(p.fire(&on, at_ms(2_011)), None);
        assert_eq!(due(&p).edge, TriggerEdge::Off);
    }

    #[test]
    fn superseded_and_cancelled_epochs_never_fire() {
        let mut p = plan();
        let first = window("s", 1, 1_000, 2_000);
        p.arm(&first).expect("arms");
        let stale = due(&p);
        p.arm(&window("s", 2, 1_100, 1_900)).expect("a newer epoch supersedes");
        assert_eq!(p.fire(&stale, at_ms(1_000)), None);
        assert_eq!(p.arm(&first), Err(ArmError::NotNewer { schedule: schedule("s"), held: 2, offered: 1 }));
        let current = due(&p);
        p.cancel(&current.step);
        assert_eq!(p.fire(&current, at_ms(1_100)), None);
        assert_eq!(p.next_due(), None);
    }

    #[derive(Debug, Clone)]
    enum Op {
        Arm {
            schedule: u8,
            epoch: u32,
            on_ms: i64,
            len_ms: i64,
        },
        Cancel {
            schedule: u8,
            epoch: u32,
        },
        /// Fires the edge due next, as planned at any earlier moment, at `at_ms`.
        Fire {
            at_ms: i64,
        },
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            (0..3u8, 1..5u32, 0..1_000i64, 1..500i64).prop_map(|(schedule, epoch, on_ms, len_ms)| Op::Arm {
                schedule,
                epoch,
                on_ms,
                len_ms
            }),
            (0..3u8, 1..5u32).prop_map(|(schedule, epoch)| Op::Cancel { schedule, epoch }),
            (0..2_000i64).prop_map(|at_ms| Op::Fire { at_ms }),
        ]
    }

    proptest! {
        /// Whatever the order of arms, cancels and wake-ups, a trigger only fires for the newest
        /// armed, uncancelled epoch of its schedule, and inside that window's span.
        #[test]
        fn never_fires_for_a_void_epoch_or_outside_the_span(ops in prop::collection::vec(op(), 1..60)) {
            let mut p = plan();
            let mut live: std::collections::HashMap<String, Window> = Default::default();
            let mut remembered: Vec<DueTrigger> = Vec::new();
            for op in ops {
                match op {
                    Op::Arm { schedule, epoch, on_ms, len_ms } => {
                        let w = window(&format!("s{schedule}"), epoch, on_ms, on_ms + len_ms);
                        if p.arm(&w).is_ok() {
                            live.insert(w.schedule.to_string(), w);
                        }
                    }
                    Op::Cancel { schedule, epoch } => {
                        let step = ScheduleStep { schedule: self::schedule(&format!("s{schedule}")), visitor: uav("v"), epoch };
                        p.cancel(&step);
                        live.retain(|_, w| w.schedule != step.schedule || w.epoch > epoch);
                    }
                    Op::Fire { at_ms: t } => {
                        remembered.extend(p.next_due());
                        let Some(due) = remembered.get(t as usize % remembered.len().max(1)).cloned() else { continue };
                        if let Some(event) = p.fire(&due, at_ms(t)) {
                            let w = live.get(event.schedule.as_str());
                            prop_assert!(w.is_some_and(|w| w.epoch == event.epoch), "fired a void epoch: {event:?}");
                            prop_assert!(w.is_some_and(|w| Span::of(w).contains(event.actual_time)), "outside: {event:?}");
                        }
                    }
                }
            }
        }
    }

    #[tokio::test]
    async fn precise_sleep_never_wakes_early_and_fires_only_inside_the_span() {
        let clock = SystemClock::new(0, 0);
        let sleep = PreciseSleep::default();
        let mut lateness_ns = Vec::new();
        for i in 0..20 {
            let on = clock.now() + 5 * NANOS_PER_MILLI;
            let w = Window { schedule: schedule(&format!("s{i}")), ..window("x", 1, 0, 1) };
            let w = Window { on_time: on, off_time: on + NANOS_PER_MILLI, commit_deadline: on, ..w };
            let mut p = plan();
            p.arm(&w).expect("arms");
            while let Some(due) = p.next_due() {
                let woke = sleep.until(&clock, due.planned).await;
                assert!(woke >= due.planned, "woke {} ns early", due.planned.nanos_since(woke));
                match p.fire(&due, woke) {
                    Some(event) => {
                        assert!(Span::of(&w).contains(event.actual_time));
                        lateness_ns.push(event.lateness_ns());
                    }
                    None => assert!(woke > Span::of(&w).end, "refused inside the span"),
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
