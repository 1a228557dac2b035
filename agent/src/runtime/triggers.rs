//! The trigger task: sleeps until the next armed edge, fires it, and reports it.
//!
//! It owns the [`TriggerPlan`] and nothing else, so a busy agent loop cannot delay a trigger:
//! the loop only sends [`TriggerCommand`]s. At the instant of firing the edge goes to every
//! [`TriggerSink`] first (the STSU board's serial line is the one that switches the radio), and
//! then to the loop as a [`TriggerEvent`] to publish.

use std::io::Write;
use std::sync::Arc;

use tokio::sync::mpsc;
use tracing::{info, warn};
use ultraspot_protocol::serial::stsu_line;
use ultraspot_protocol::{ScheduleStep, TriggerEvent, UavId, Window};

use crate::clock::Clock;
use crate::trigger::{PreciseSleep, TriggerPlan};

/// What the agent loop tells the trigger task.
#[derive(Debug, Clone, PartialEq)]
pub enum TriggerCommand {
    Arm(Window),
    Cancel(ScheduleStep),
}

/// Something switched at the instant an edge fires.
pub trait TriggerSink: Send {
    fn fire(&mut self, event: &TriggerEvent) -> std::io::Result<()>;
}

/// The STSU board: one `$STSU,ON|OFF,<schedule>,<t_ns>*HH` line per edge, with the planned
/// instant (the board's own timer is on the common clock too).
pub struct StsuSink<W> {
    port: W,
}

impl<W: Write + Send> StsuSink<W> {
    pub fn new(port: W) -> Self {
        Self { port }
    }
}

impl<W: Write + Send> TriggerSink for StsuSink<W> {
    fn fire(&mut self, event: &TriggerEvent) -> std::io::Result<()> {
        self.port.write_all(stsu_line(event.edge, &event.schedule, event.planned_time).as_bytes())?;
        self.port.flush()
    }
}

/// Runs until `commands` closes. Every fired edge is sent on `fired`.
pub async fn run(
    uav: UavId,
    clock: Arc<dyn Clock>,
    mut commands: mpsc::UnboundedReceiver<TriggerCommand>,
    fired: mpsc::UnboundedSender<TriggerEvent>,
    mut sinks: Vec<Box<dyn TriggerSink>>,
    sleep: PreciseSleep,
) {
    let mut plan = TriggerPlan::new(uav);
    loop {
        let due = plan.next_due();
        tokio::select! {
            biased;
            command = commands.recv() => match command {
                Some(TriggerCommand::Arm(window)) => {
                    if let Err(e) = plan.arm(&window, clock.now()) {
                        warn!("not arming: {e}");
                    }
                }
                Some(TriggerCommand::Cancel(step)) => plan.cancel(&step, clock.now()),
                None => return,
            },
            actual = async {
                match &due {
                    Some(due) => sleep.until(clock.as_ref(), due.planned).await,
                    None => std::future::pending().await,
                }
            } => {
                let Some(due) = due else { continue };
                if let Some(event) = plan.fire(&due, actual) {
                    for sink in &mut sinks {
                        if let Err(e) = sink.fire(&event) {
                            warn!(schedule = %event.schedule, "trigger sink failed: {e}");
                        }
                    }
                    info!(
                        schedule = %event.schedule,
                        visitor = %event.visitor,
                        owner = %event.spot.owner,
                        spot = %event.spot.spot,
                        epoch = event.epoch,
                        edge = ?event.edge,
                        planned_ns = event.planned_time.as_nanos(),
                        actual_ns = event.actual_time.as_nanos(),
                        lateness_ns = event.lateness_ns(),
                        "trigger fired"
                    );
                    let _ = fired.send(event);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;
    use std::time::Duration;

    use ultraspot_protocol::time::NANOS_PER_MILLI;
    use ultraspot_protocol::{CommonTime, ScheduleId, SpotId, SpotRef, TriggerEdge};

    use super::*;
    use crate::clock::SystemClock;

    /// A sink that keeps what it was given, shared with the test.
    #[derive(Clone, Default)]
    struct Lines(Arc<Mutex<Vec<u8>>>);

    impl Write for Lines {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().map_err(|_| std::io::Error::other("poisoned"))?.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn window(schedule: &str, epoch: u32, on: CommonTime, length_ns: i64) -> Window {
        Window {
            schedule: ScheduleId::new(schedule).unwrap(),
            visitor: UavId::new("b").unwrap(),
            spot: SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() },
            epoch,
            on_time: on,
            off_time: on + length_ns,
            // Generous, so that a loaded test machine waking late still fires inside the span.
            guard_ns: 500 * NANOS_PER_MILLI,
            commit_deadline: on - 10 * NANOS_PER_MILLI,
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn fires_both_edges_in_the_window_to_the_sink_and_the_loop_but_not_a_cancelled_one() {
        let clock = Arc::new(SystemClock::new(0, 0));
        let (commands, commands_rx) = mpsc::unbounded_channel();
        let (fired_tx, mut fired) = mpsc::unbounded_channel();
        let lines = Lines::default();
        let sinks: Vec<Box<dyn TriggerSink>> = vec![Box::new(StsuSink::new(lines.clone()))];
        let task = tokio::spawn(run(
            UavId::new("a").unwrap(),
            clock.clone(),
            commands_rx,
            fired_tx,
            sinks,
            PreciseSleep::default(),
        ));
        let on = clock.now() + 100 * NANOS_PER_MILLI;
        let kept = window("k", 1, on, 100 * NANOS_PER_MILLI);
        let cancelled = window("x", 1, on + 5 * NANOS_PER_MILLI, 100 * NANOS_PER_MILLI);
        commands.send(TriggerCommand::Arm(kept.clone())).unwrap();
        commands.send(TriggerCommand::Arm(cancelled.clone())).unwrap();
        commands.send(TriggerCommand::Cancel(cancelled.step())).unwrap();

        let mut events = Vec::new();
        for _ in 0..2 {
            let event = tokio::time::timeout(Duration::from_secs(5), fired.recv()).await.unwrap().unwrap();
            events.push(event);
        }
        assert_eq!(events.iter().map(|e| e.edge).collect::<Vec<_>>(), [TriggerEdge::On, TriggerEdge::Off]);
        for e in &events {
            assert_eq!(e.schedule.as_str(), "k");
            assert!(e.actual_time >= e.planned_time, "never early: {e:?}");
            assert!(e.actual_time <= kept.off_time + kept.guard_ns, "never after the span: {e:?}");
        }
        let written = String::from_utf8(lines.0.lock().unwrap().clone()).unwrap();
        assert!(written.starts_with(&format!("$STSU,ON,k,{}*", kept.on_time.as_nanos())), "{written}");
        assert!(written.contains(&format!("$STSU,OFF,k,{}*", kept.off_time.as_nanos())), "{written}");
        drop(commands);
        tokio::time::timeout(Duration::from_secs(5), task).await.unwrap().unwrap();
        assert!(fired.try_recv().is_err(), "the cancelled schedule never fired");
    }
}
