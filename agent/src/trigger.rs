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
        let sleep_ns = deadline.nanos_since(clock.now()) - self.spin_margin_ns;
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
