//! The simulated source: this UAV's share of a simulated world, played in accelerated real time.
//!
//! The world is a pure function of (scenario file, seed) (see `ultraspot_sim`), so every agent
//! of a simulated swarm rebuilds it and generates only its own UAV's poses, GNSS/RTK fixes and
//! Wi-Wi reports ([`ultraspot_sim::measurements`]): the visitor's phases come from exactly the
//! trajectory the owner's agent plays, without the two sharing memory or messages, and no agent
//! pays for the others' sensors or the ground truth. A worker thread generates
//! the records ahead of time into a bounded channel; [`SimSource::next`] releases each once the
//! [`PlaybackClock`] reaches its time.

use ultraspot_protocol::{Geodetic, UavId};
use ultraspot_sim::{Scenario, World, measurements};

use super::{PlaybackClock, Source, SourceError, SourceEvent, wait_until};
use crate::config::SimConfig;

/// Events generated ahead of playback. Enough to ride over the simulator's pauses, small
/// enough that a long run is never held in memory.
const LOOKAHEAD_EVENTS: usize = 1024;

/// This UAV's measurements in a simulated world.
pub struct SimSource {
    events: tokio::sync::mpsc::Receiver<SourceEvent>,
    /// Taken from `events` and not yet due: kept here so that a `next` cancelled while it
    /// waits loses nothing.
    pending: Option<SourceEvent>,
    clock: PlaybackClock,
    /// The scenario's geodetic origin of the ENU frame.
    origin: Geodetic,
}

impl SimSource {
    /// Loads `config.scenario` and plays it for `uav` on the clock the configuration gives:
    /// scenario time 0 at `start_unix_s` (or now), `speed`× real time.
    pub fn start(config: &SimConfig, uav: &UavId) -> Result<SimSource, SourceError> {
        let scenario = Scenario::load(&config.scenario)?;
        let origin = scenario.timebase().time(0.0);
        let clock = match config.start_unix_s {
            Some(start) => PlaybackClock::new(origin, start, config.speed),
            None => PlaybackClock::starting_now(origin, config.speed),
        };
        SimSource::with_clock(scenario, config.seed, uav.clone(), clock)
    }

    /// Plays `scenario` with `seed` for `uav` on `clock`. A sweep in the scenario is ignored:
    /// pass one of its variants.
    pub fn with_clock(
        scenario: Scenario,
        seed: u64,
        uav: UavId,
        clock: PlaybackClock,
    ) -> Result<SimSource, SourceError> {
        if scenario.uav(&uav).is_none() {
            return Err(SourceError::UavNotInScenario { scenario: scenario.name, uav });
        }
        let origin = scenario.origin;
        let (sender, events) = tokio::sync::mpsc::channel(LOOKAHEAD_EVENTS);
        std::thread::Builder::new()
            .name(format!("sim-{uav}"))
            .spawn(move || {
                let world = World::new(&scenario, seed);
                for record in measurements(&scenario, &world, seed, &uav) {
                    if let Some(event) = SourceEvent::of_record(record, &uav)
                        && sender.blocking_send(event).is_err()
                    {
                        return; // The source was dropped.
                    }
                }
            })
            .map_err(SourceError::Worker)?;
        Ok(SimSource { events, pending: None, clock, origin })
    }

    /// The geodetic point the scenario's ENU positions are relative to.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// The common clock of the simulated world.
    pub fn clock(&self) -> &PlaybackClock {
        &self.clock
    }
}

impl Source for SimSource {
    async fn next(&mut self) -> Option<SourceEvent> {
        let due = match &self.pending {
            Some(event) => event.time(),
            None => self.pending.insert(self.events.recv().await?).time(),
        };
        wait_until(&self.clock, due).await;
        self.pending.take()
    }
}
