//! (c) Trigger skew: how late the agent's trigger task fires each edge after its planned
//! instant, on the host clock. The task is the agent's own (`runtime::triggers::run` with its
//! `TriggerPlan` and `PreciseSleep`), fed armed windows the way the agent loop feeds it.

use std::sync::Arc;
use std::time::Duration;

use ultraspot_agent::clock::{Clock, SystemClock};
use ultraspot_agent::runtime::triggers::{self, TriggerCommand};
use ultraspot_agent::trigger::PreciseSleep;
use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{ScheduleId, SpotId, SpotRef, UavId, Window};
use ultraspot_tests::swarm::percentiles;

use crate::report::{Section, met, us};

#[derive(clap::Args)]
pub struct SkewArgs {
    /// Edges to fire per variant (two per window).
    #[arg(long, default_value_t = 1200)]
    triggers: usize,
    /// Time between consecutive edges, host ms.
    #[arg(long, default_value_t = 5)]
    spacing_ms: i64,
}

/// SPEC §5 target for the hybrid sleep.
const TARGET_P99_NS: i64 = 200_000;
/// Guard of every window: an edge later than this past its window is not fired, and counted.
const GUARD_NS: i64 = 10 * NANOS_PER_MILLI;

/// Fires `args.triggers` edges with `sleep`; returns each edge's lateness and how many of the
/// planned edges never fired.
async fn measure(args: &SkewArgs, sleep: PreciseSleep) -> anyhow::Result<(Vec<i64>, usize)> {
    let clock = Arc::new(SystemClock::new(0, 0));
    let (commands, commands_rx) = tokio::sync::mpsc::unbounded_channel();
    let (fired_tx, mut fired) = tokio::sync::mpsc::unbounded_channel();
    let uav = UavId::new("a")?;
    let task =
        tokio::spawn(triggers::run(uav.clone(), clock.clone(), commands_rx, fired_tx, Vec::new(), sleep));
    let spacing = args.spacing_ms * NANOS_PER_MILLI;
    let windows = args.triggers.div_ceil(2);
    // Armed ahead, as committed windows are, with room to arm them all first.
    let first = clock.now() + 200 * NANOS_PER_MILLI;
    for i in 0..windows {
        let on = first + 2 * spacing * i as i64;
        let window = Window {
            schedule: ScheduleId::new(format!("bench-{i}"))?,
            visitor: UavId::new("b")?,
            spot: SpotRef { owner: uav.clone(), spot: SpotId::new("s1")? },
            epoch: 1,
            on_time: on,
            off_time: on + spacing,
            guard_ns: GUARD_NS,
            commit_deadline: on - spacing,
        };
        commands.send(TriggerCommand::Arm(window))?;
    }
    let last = first + 2 * spacing * windows as i64 + GUARD_NS;
    let wait = Duration::from_nanos(u64::try_from(clock.host_nanos_until(last)).unwrap_or(0));
    let deadline = tokio::time::Instant::now() + wait + Duration::from_millis(500);
    let mut lateness = Vec::with_capacity(2 * windows);
    while lateness.len() < 2 * windows {
        match tokio::time::timeout_at(deadline, fired.recv()).await {
            Ok(Some(event)) => lateness.push(event.lateness_ns()),
            _ => break,
        }
    }
    drop(commands);
    task.await?;
    let missed = 2 * windows - lateness.len();
    Ok((lateness, missed))
}

pub async fn run(args: &SkewArgs) -> anyhow::Result<Section> {
    let mut section = Section::new(
        "skew",
        "(c) Trigger skew: lateness of each fired edge after its planned instant",
        &["sleep", "edges fired / planned", "p50 µs", "p99 µs", "max µs"],
    );
    let hybrid = PreciseSleep::default();
    let variants = [
        (
            format!("agent default: sleep, spin the last {} ms", hybrid.spin_margin_ns / NANOS_PER_MILLI),
            hybrid,
        ),
        ("timer only (no spin), for comparison".to_owned(), PreciseSleep { spin_margin_ns: 0 }),
    ];
    let mut default_p99 = None;
    for (name, sleep) in variants {
        let (mut lateness, missed) = measure(args, sleep).await?;
        let fired = lateness.len();
        let (p50, p99, max) = percentiles(&mut lateness);
        default_p99.get_or_insert((p99, fired, missed));
        section.rows.push(vec![name, format!("{fired} / {}", fired + missed), us(p50), us(p99), us(max)]);
    }
    if let Some((p99, fired, missed)) = default_p99 {
        section.verdicts.push(format!(
            "trigger skew p99 < {} µs over ≥ 1000 triggers: {} ({} µs over {fired}, {missed} missed)",
            TARGET_P99_NS / 1_000,
            met(p99 < TARGET_P99_NS && fired >= 1000 && missed == 0),
            us(p99)
        ));
    }
    section.notes.push(format!(
        "The agent's trigger task in this process on the system clock, {} edges {} ms apart \
         (windows of {} ms), all armed before the first is due, on a 2-worker tokio runtime as \
         in the agent. Lateness is the first clock reading at or after the planned instant \
         minus that instant, as the agent publishes it in `TriggerEvent`; it cannot be \
         negative (the task never fires early). An edge later than its window's guard \
         ({} ms) would not fire and is counted as missed.",
        args.triggers,
        args.spacing_ms,
        args.spacing_ms,
        GUARD_NS / NANOS_PER_MILLI
    ));
    Ok(section)
}
