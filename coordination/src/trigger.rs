//! Trigger planning: when to switch the transceiver, and whether a switch is still allowed.
//!
//! [`TriggerPlan`] is one UAV's arming table, sans I/O like the negotiation: arm committed
//! windows, sleep until [`TriggerPlan::poll_timeout`] (the agent sleeps with a precise timer), then ask
//! [`TriggerPlan::fire`]. `fire` is the last line of defence of SPEC §5: at the instant of
//! firing it re-checks that the schedule is still armed at that epoch and that the instant lies
//! in the window's [`Span`], [on − guard, off + guard] — whatever happened during the sleep.
//!
//! Switching off is never refused once the transceiver was switched on: a window cancelled or
//! superseded after its on edge fired gets an off edge due at once (stamped with the instant of
//! the cancel), and an off edge that wakes past the span still fires, late. Otherwise an abort
//! that arrives after switch-on (the two-generals case of a lost commit confirmation) would
//! leave the transmitter on.

use std::collections::BTreeMap;

use ultraspot_protocol::{CommonTime, ScheduleId, ScheduleStep, TriggerEdge, TriggerEvent, UavId, Window};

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
    /// Windows switched on and then cancelled or superseded: their off edge is due at `off_at`.
    closing: Vec<Closing>,
}

impl Record {
    fn void(epoch: u32) -> Record {
        Record { epoch, armed: None, closing: Vec::new() }
    }

    /// Ends the armed window at `now`: nothing more fires for it, but if it is switched on, it
    /// is switched off.
    fn void_armed(&mut self, now: CommonTime) {
        if let Some(armed) = self.armed.take().filter(|a| a.switched_on && a.off_pending) {
            let off_at = now.min(armed.window.off_time);
            self.closing.push(Closing { window: armed.window, off_at });
        }
    }
}

#[derive(Debug)]
struct Armed {
    window: Window,
    on_pending: bool,
    off_pending: bool,
    /// The on edge fired.
    switched_on: bool,
}

impl Armed {
    fn pending(&self) -> impl Iterator<Item = (TriggerEdge, CommonTime)> {
        let on = self.on_pending.then_some((TriggerEdge::On, self.window.on_time));
        let off = self.off_pending.then_some((TriggerEdge::Off, self.window.off_time));
        on.into_iter().chain(off)
    }
}

#[derive(Debug)]
struct Closing {
    window: Window,
    off_at: CommonTime,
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
    /// epoch supersedes the armed one (switched off at `now` if it is on and the new one opens
    /// later than its guard from now); a newer epoch of a window still on (armed, or cancelled
    /// with its switch-off not yet fired) that opens within its guard of now keeps it on and
    /// only moves its switch-off.
    pub fn arm(&mut self, window: &Window, now: CommonTime) -> Result<(), ArmError> {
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
        let record = self.schedules.entry(key).or_insert_with(|| Record::void(window.epoch));
        // A window already on whose newer epoch is due on by now, or within its guard (the
        // visitor's `reshape`, whose answer came just after the switch-on; or a new commit
        // after an abort whose switch-off has not fired yet): it stays on, which is inside the
        // new window's [on − guard, off), and only its switch-off is due, at the new instant.
        // Switching it off for the old epoch and on for the new one would leave the
        // transmitter off (the new switch-on, planned earlier, would fire first) or toggle it
        // for a few milliseconds.
        let continues = |on: &Window| {
            on.spot == window.spot
                && window.on_time <= now.max(on.on_time).saturating_add_nanos(window.guard_ns)
        };
        let continued = if record
            .armed
            .as_ref()
            .is_some_and(|a| a.switched_on && a.off_pending && continues(&a.window))
        {
            true
        } else {
            record.void_armed(now);
            let closing = record.closing.iter().position(|c| continues(&c.window));
            closing.map(|i| record.closing.swap_remove(i)).is_some()
        };
        let armed = Armed {
            window: window.clone(),
            on_pending: !continued,
            off_pending: true,
            switched_on: continued,
        };
        record.epoch = window.epoch;
        record.armed = Some(armed);
        Ok(())
    }

    /// Voids `step` and every older epoch of its schedule, armed or not yet armed; a window
    /// already switched on is switched off at `now`.
    pub fn cancel(&mut self, step: &ScheduleStep, now: CommonTime) {
        let key = (step.visitor.clone(), step.schedule.clone());
        let record = self.schedules.entry(key).or_insert_with(|| Record::void(step.epoch));
        if record.epoch <= step.epoch {
            record.void_armed(now);
            record.epoch = step.epoch;
        }
    }

    /// The earliest edge still to fire.
    #[must_use]
    pub fn next_due(&self) -> Option<DueTrigger> {
        let armed = self.schedules.values().filter_map(|r| r.armed.as_ref()).flat_map(|a| {
            a.pending().map(move |(edge, planned)| DueTrigger { step: a.window.step(), edge, planned })
        });
        let closing = self.schedules.values().flat_map(|r| &r.closing).map(|c| DueTrigger {
            step: c.window.step(),
            edge: TriggerEdge::Off,
            planned: c.off_at,
        });
        armed.chain(closing).min_by_key(|due| due.planned)
    }

    /// When the next edge is due; sleep until then and call [`TriggerPlan::fire`].
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        self.next_due().map(|due| due.planned)
    }

    /// Fires `due` at the measured instant `actual`, or refuses: `None` when its epoch is no
    /// longer armed (aborted or superseded) and was never switched on, the edge already fired,
    /// or a switch-on is outside [on − guard, off). A switch-on that wakes at or after the
    /// planned switch-off is dropped, so it stops being due; a switch-off of a window that is on
    /// always fires, late if need be.
    #[must_use]
    pub fn fire(&mut self, due: &DueTrigger, actual: CommonTime) -> Option<TriggerEvent> {
        let key = (due.step.visitor.clone(), due.step.schedule.clone());
        let record = self.schedules.get_mut(&key)?;
        if due.edge == TriggerEdge::Off
            && let Some(i) = record.closing.iter().position(|c| c.window.epoch == due.step.epoch)
        {
            let closing = record.closing.swap_remove(i);
            return Some(self.event(&closing.window, TriggerEdge::Off, closing.off_at, actual));
        }
        let armed = record.armed.as_mut().filter(|a| a.window.epoch == due.step.epoch)?;
        let span = Span::of(&armed.window);
        // A switch-on after the planned switch-off would open a window that has already shut.
        let opens = span.contains(actual) && actual < armed.window.off_time;
        let fires = match due.edge {
            TriggerEdge::On => armed.on_pending && opens,
            TriggerEdge::Off => armed.off_pending && armed.switched_on && actual >= span.start,
        };
        match due.edge {
            TriggerEdge::On if armed.on_pending && (fires || actual >= armed.window.off_time) => {
                armed.on_pending = false;
                armed.switched_on = fires;
                // Never switched on: there is nothing to switch off.
                armed.off_pending &= fires;
            }
            TriggerEdge::Off if fires => armed.off_pending = false,
            _ => {}
        }
        let planned = match due.edge {
            TriggerEdge::On => armed.window.on_time,
            TriggerEdge::Off => armed.window.off_time,
        };
        let window = armed.window.clone();
        if !armed.on_pending && !armed.off_pending {
            record.armed = None;
        }
        fires.then(|| self.event(&window, due.edge, planned, actual))
    }

    fn event(
        &self,
        window: &Window,
        edge: TriggerEdge,
        planned: CommonTime,
        actual: CommonTime,
    ) -> TriggerEvent {
        TriggerEvent {
            uav: self.uav.clone(),
            schedule: window.schedule.clone(),
            visitor: window.visitor.clone(),
            spot: window.spot.clone(),
            epoch: window.epoch,
            edge,
            planned_time: planned,
            actual_time: actual,
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ultraspot_protocol::time::NANOS_PER_MILLI;

    use super::*;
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
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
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
        assert!(
            p.arm(&window("s", 1, 1_000, 2_000), at_ms(2_001)).is_err(),
            "a finished epoch cannot be re-armed"
        );
    }

    #[test]
    fn a_switch_on_that_wakes_after_the_planned_switch_off_is_dropped_and_nothing_is_left_to_switch_off() {
        // Inside off + guard, but the window has shut: opening it now would be all guard.
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        assert_eq!(p.fire(&due(&p), at_ms(2_000)), None);
        assert_eq!(p.next_due(), None);
    }

    #[test]
    fn a_switch_off_that_wakes_past_the_span_still_fires_late() {
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        p.fire(&due(&p), at_ms(1_000)).expect("on");
        let off = p.fire(&due(&p), at_ms(2_500)).expect("the transmitter is on: switch it off");
        assert_eq!((off.edge, off.lateness_ns()), (TriggerEdge::Off, 500 * NANOS_PER_MILLI));
        assert_eq!(p.next_due(), None);
    }

    #[test]
    fn superseded_and_cancelled_epochs_never_fire() {
        let mut p = plan();
        let first = window("s", 1, 1_000, 2_000);
        p.arm(&first, at_ms(0)).expect("arms");
        let stale = due(&p);
        p.arm(&window("s", 2, 1_100, 1_900), at_ms(10)).expect("a newer epoch supersedes");
        assert_eq!(p.fire(&stale, at_ms(1_000)), None);
        let not_newer = Err(ArmError::NotNewer { schedule: schedule("s"), held: 2, offered: 1 });
        assert_eq!(p.arm(&first, at_ms(20)), not_newer);
        let current = due(&p);
        p.cancel(&current.step, at_ms(30));
        assert_eq!(p.fire(&current, at_ms(1_100)), None);
        assert_eq!(p.next_due(), None);
    }

    #[test]
    fn a_window_cancelled_after_switch_on_is_switched_off_at_once() {
        // The owner switched on at 1 000 ms; the visitor's abort (its commit confirmation was
        // lost) arrives at 1 060 ms. The off edge is due then, not at 2 000 ms, and only once.
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        p.fire(&due(&p), at_ms(1_000)).expect("on");
        let step = due(&p).step;
        p.cancel(&step, at_ms(1_060));
        let off = due(&p);
        assert_eq!((off.edge, off.planned), (TriggerEdge::Off, at_ms(1_060)));
        let event = p.fire(&off, at_ms(1_061)).expect("switched off");
        assert_eq!((event.planned_time, event.lateness_ns()), (at_ms(1_060), NANOS_PER_MILLI));
        assert_eq!(p.next_due(), None);
        assert_eq!(p.fire(&off, at_ms(1_062)), None, "once");
    }

    #[test]
    fn a_revision_after_switch_on_switches_the_old_epoch_off_before_the_new_one_on() {
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        p.fire(&due(&p), at_ms(1_000)).expect("on");
        p.arm(&window("s", 2, 1_500, 2_500), at_ms(1_200)).expect("a newer epoch supersedes");
        let off = due(&p);
        assert_eq!((off.edge, off.step.epoch, off.planned), (TriggerEdge::Off, 1, at_ms(1_200)));
        assert!(p.fire(&off, at_ms(1_200)).is_some());
        let on = due(&p);
        assert_eq!((on.edge, on.step.epoch, on.planned), (TriggerEdge::On, 2, at_ms(1_500)));
    }

    #[test]
    fn an_open_window_whose_end_moves_stays_on_and_switches_off_at_the_new_end() {
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        let on = p.fire(&due(&p), at_ms(1_000)).expect("on");
        // Epoch 2 keeps the switch-on at 1 000 ms and ends at 1 800 ms instead.
        p.arm(&window("s", 2, 1_000, 1_800), at_ms(1_300)).expect("a newer epoch continues");
        let off = due(&p);
        assert_eq!((off.edge, off.step.epoch, off.planned), (TriggerEdge::Off, 2, at_ms(1_800)));
        let fired = p.fire(&off, at_ms(1_800)).expect("off at the new end");
        assert_eq!((on.epoch, fired.epoch), (1, 2));
        assert_eq!(p.next_due(), None, "nothing else: no switch-off of epoch 1, no second switch-on");
    }

    #[test]
    fn a_window_on_whose_newer_epoch_opens_within_its_guard_stays_on() {
        // On at 1 000 ms; epoch 2, its switch-on moved to 1 005 ms, is armed at 1 002 ms: 3 ms
        // ahead, within its 10 ms guard.
        let mut p = plan();
        p.arm(&window("s", 1, 1_000, 2_000), at_ms(0)).expect("arms");
        p.fire(&due(&p), at_ms(1_000)).expect("on");
        p.arm(&window("s", 2, 1_005, 1_900), at_ms(1_002)).expect("a newer epoch continues");
        let off = due(&p);
        assert_eq!((off.edge, off.step.epoch, off.planned), (TriggerEdge::Off, 2, at_ms(1_900)));
        assert!(p.fire(&off, at_ms(1_900)).is_some());
        assert_eq!(p.next_due(), None, "no switch-off at 1 002 ms, no second switch-on");
    }

    #[test]
    fn a_new_commit_after_an_abort_keeps_on_a_window_whose_switch_off_has_not_fired() {
        // On at 523 ms, aborted at 523 ms, and committed again at once as epoch 2 over
        // [349, 692) ms: its switch-on is overdue, and firing it before the abort's switch-off
        // (planned at 523 ms, later) would leave the radio off for the new window.
        let mut p = plan();
        p.arm(&window("s", 1, 501, 592), at_ms(0)).expect("arms");
        p.fire(&due(&p), at_ms(523)).expect("on");
        let step = ScheduleStep { schedule: schedule("s"), visitor: uav("v"), epoch: 1 };
        p.cancel(&step, at_ms(523));
        p.arm(&window("s", 2, 349, 692), at_ms(523)).expect("a newer epoch continues");
        let off = due(&p);
        assert_eq!((off.edge, off.step.epoch, off.planned), (TriggerEdge::Off, 2, at_ms(692)));
        assert!(p.fire(&off, at_ms(692)).is_some());
        assert_eq!(p.next_due(), None, "no switch-off at 523 ms, no second switch-on");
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
        /// Whatever the order of arms, cancels and wake-ups (at any instant: the driver's clock
        /// only moves forward, `now` is the latest instant seen), a switch-on only fires for the
        /// newest armed, uncancelled epoch of its schedule and inside that window's span, and
        /// every switch-on gets exactly one switch-off, whatever came after it.
        #[test]
        fn switches_on_only_for_a_live_epoch_in_its_span_and_always_switches_off(
            ops in prop::collection::vec(op(), 1..60),
        ) {
            let mut p = plan();
            let mut live: std::collections::HashMap<String, Window> = Default::default();
            // Windows on, per schedule (a window whose end moved switches off under its newer
            // epoch), and every epoch that switched on, which it does once at most.
            let mut on: std::collections::HashMap<String, usize> = Default::default();
            let mut switched_on: std::collections::HashSet<(String, u32)> = Default::default();
            let mut remembered: Vec<DueTrigger> = Vec::new();
            let mut now = at_ms(0);
            let mut check = |event: TriggerEvent, live: &std::collections::HashMap<String, Window>| {
                let key = event.schedule.to_string();
                match event.edge {
                    TriggerEdge::On => {
                        let w = live.get(event.schedule.as_str());
                        prop_assert!(w.is_some_and(|w| w.epoch == event.epoch), "on for a void epoch: {event:?}");
                        let inside = |w: &Window| Span::of(w).contains(event.actual_time) && event.actual_time < w.off_time;
                        prop_assert!(w.is_some_and(inside), "outside [on − guard, off): {event:?}");
                        prop_assert!(switched_on.insert((key.clone(), event.epoch)), "switched on twice: {event:?}");
                        *on.entry(key).or_default() += 1;
                    }
                    TriggerEdge::Off => {
                        let count = on.entry(key).or_default();
                        prop_assert!(*count > 0, "off without on: {event:?}");
                        *count -= 1;
                    }
                }
                Ok(())
            };
            for op in ops {
                match op {
                    Op::Arm { schedule, epoch, on_ms, len_ms } => {
                        let w = window(&format!("s{schedule}"), epoch, on_ms, on_ms + len_ms);
                        if p.arm(&w, now).is_ok() {
                            live.insert(w.schedule.to_string(), w);
                        }
                    }
                    Op::Cancel { schedule, epoch } => {
                        let step = ScheduleStep { schedule: self::schedule(&format!("s{schedule}")), visitor: uav("v"), epoch };
                        p.cancel(&step, now);
                        live.retain(|_, w| w.schedule != step.schedule || w.epoch > epoch);
                    }
                    Op::Fire { at_ms: t } => {
                        now = now.max(at_ms(t));
                        remembered.extend(p.next_due());
                        let Some(due) = remembered.get(t as usize % remembered.len().max(1)).cloned() else { continue };
                        if let Some(event) = p.fire(&due, now) {
                            check(event, &live)?;
                        }
                    }
                }
            }
            // Run the timer to the end: everything switched on gets switched off.
            while let Some(due) = p.next_due() {
                now = now.max(due.planned);
                if let Some(event) = p.fire(&due, now) {
                    check(event, &live)?;
                }
            }
            prop_assert!(on.values().all(|&n| n == 0), "left on: {on:?}");
        }
    }
}
