//! The driver: one scenario and one seed in, a time-ordered stream of log records out.
//!
//! Every kind of record comes from a [`Source`] that yields its own records in time order
//! (poses, fixes, each Wi-Wi device, each spot's announcements, the truth); [`Records`] merges
//! them lazily with a heap, so a long run never holds more than one pending record per source.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use ultraspot_protocol::log::{DeviceMount, LOG_VERSION, LogMeta, LogRecord, Truth};
use ultraspot_protocol::{BodyVector, CommonTime, DeviceId, UavId};

use crate::channel::WiWiDevice;
use crate::scenario::Scenario;
use crate::sensors::{FixSource, PoseSource};
/// The record source every model implements, re-exported where it used to be defined.
pub use crate::source::Source;
use crate::truth::{SpotAnnouncer, SpotModel, ground_truth};
use crate::world::World;

pub use ultraspot_protocol::log::{MASTER_DEVICE, RECEIVER_DEVICE};

/// [`MASTER_DEVICE`] as an id.
pub fn master_device() -> DeviceId {
    // A short lowercase word: always a valid id.
    DeviceId::new(MASTER_DEVICE).expect("`master` is a valid device id")
}

/// One run: a scenario (a single variant, see [`Scenario::variants`]) and a seed.
pub struct Simulation {
    scenario: Scenario,
    seed: u64,
    world: World,
    spots: Vec<SpotModel>,
    truth: Vec<Truth>,
    /// s.
    duration_s: f64,
}

impl Simulation {
    /// Builds the world and solves the ground truth. Any sweep of `scenario` is ignored:
    /// expand it with [`Scenario::variants`] first.
    pub fn new(scenario: &Scenario, seed: u64) -> Simulation {
        let world = World::of_uavs(&scenario.uavs, &scenario.wind, seed);
        let duration_s = run_duration_s(scenario, &world);
        let spots = SpotModel::all(&scenario.spots, &world);
        let truth = ground_truth(&scenario.uavs, scenario.timebase(), &world, &spots, duration_s);
        Simulation { scenario: scenario.clone(), seed, world, spots, truth, duration_s }
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The true world, for scoring and viewing.
    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn spots(&self) -> &[SpotModel] {
        &self.spots
    }

    /// Every complete spot pass, in order of exit time.
    pub fn truth(&self) -> &[Truth] {
        &self.truth
    }

    /// Length of the run, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Common-clock instants of the start and the end of the run.
    pub fn span(&self) -> (CommonTime, CommonTime) {
        let timebase = self.scenario.timebase();
        (timebase.time(0.0), timebase.time(self.duration_s))
    }

    /// The `meta` record every log starts with. Besides the slave devices it lists each
    /// owner's Wi-Wi master as device [`MASTER_DEVICE`]: the ranges are between antennas, so
    /// an estimator needs both ends' mounts (an agent learns a peer's from its `devices`
    /// message). A receiver off the body centre is listed as device [`RECEIVER_DEVICE`].
    pub fn meta(&self) -> LogMeta {
        LogMeta {
            version: LOG_VERSION,
            lambda_m: self.scenario.channel.wavelength_m,
            origin: self.scenario.origin,
            uavs: self.scenario.uavs.iter().map(|u| u.id.clone()).collect(),
            devices: self
                .scenario
                .uavs
                .iter()
                .flat_map(|u| {
                    let master = u.master.map(|offset| DeviceMount {
                        uav: u.id.clone(),
                        device: master_device(),
                        offset,
                    });
                    let receiver = (u.receiver != BodyVector::default()).then(|| DeviceMount {
                        uav: u.id.clone(),
                        // A short lowercase word: always a valid id.
                        device: DeviceId::new(RECEIVER_DEVICE).expect("`receiver` is a valid device id"),
                        offset: u.receiver,
                    });
                    u.devices
                        .iter()
                        .map(|d| DeviceMount { uav: u.id.clone(), device: d.id.clone(), offset: d.offset })
                        .chain(master)
                        .chain(receiver)
                })
                .collect(),
        }
    }

    /// Every record of the run in time order: `meta` first, then `spot`, `pose`, `gnss`,
    /// `wiwi` merged by time, each `truth` at its exit instant. Ties keep a fixed source order.
    pub fn records(&self) -> Records<'_> {
        let end = self.duration_s;
        let timebase = self.scenario.timebase();
        let mut sources: Vec<Box<dyn Source + '_>> =
            vec![Box::new(Once(Some((CommonTime::EPOCH, LogRecord::Meta(self.meta())))))];
        sources.extend(
            self.spots
                .iter()
                .map(|m| Box::new(SpotAnnouncer::new(m.clone(), timebase, end)) as Box<dyn Source>),
        );
        sources.extend(sensor_sources(&self.scenario, &self.world, self.seed, end, |_| true));
        sources.push(Box::new(TruthSource(self.truth.iter().cloned().collect())));
        Records::new(&self.world, sources)
    }

    /// The first `until_s` seconds of [`records`](Self::records): the same run (same noise,
    /// same truth), cut where records are emitted later than `until_s` after the start.
    ///
    /// A pass under way at the cut would lose its truth, which is only emitted at the exit
    /// instant; it is appended after the cut instead, so a recording that ends mid-pass
    /// still plots the time to entry and exit of the pass it shows (its timeline then reaches
    /// that exit instant).
    pub fn records_until(&self, until_s: f64) -> impl Iterator<Item = LogRecord> + '_ {
        let cut = self.scenario.timebase().time(until_s);
        let under_way = self.truth.iter().filter(move |t| t.entry_time <= cut && cut < t.exit_time);
        Records { end: Some(cut), ..self.records() }.chain(under_way.cloned().map(LogRecord::Truth))
    }
}

/// Length of a run of `scenario` in `world`, s: as the file sets it, or until the last route
/// ends plus the tail.
fn run_duration_s(scenario: &Scenario, world: &World) -> f64 {
    scenario.duration_s.unwrap_or_else(|| world.routes_end_s() + scenario.tail_s)
}

/// What `uav` measures itself in the world of `scenario` and `seed` (build `world` with
/// [`World::new`] from the same two): its poses, GNSS and RTK fixes and its Wi-Wi devices'
/// reports, in time order. These are exactly the records of [`Simulation::records`] about
/// `uav` of those three kinds, computed without the ground truth and without anyone else's
/// sensors, so that each agent of a simulated swarm pays for its own UAV and its links only.
pub fn measurements<'a>(scenario: &Scenario, world: &'a World, seed: u64, uav: &UavId) -> Records<'a> {
    let end = run_duration_s(scenario, world);
    Records::new(world, sensor_sources(scenario, world, seed, end, |id| id == uav))
}

/// The pose, GNSS/RTK and Wi-Wi sources of the UAVs `keep` selects, in that order (poses of
/// every such UAV, then their fixes, then their devices), each built from its own part of
/// `scenario`.
fn sensor_sources<'a>(
    scenario: &Scenario,
    world: &'a World,
    seed: u64,
    end_s: f64,
    keep: impl Fn(&UavId) -> bool,
) -> Vec<Box<dyn Source + 'a>> {
    let timebase = scenario.timebase();
    let mut sources: Vec<Box<dyn Source + 'a>> = Vec::new();
    sources.extend(
        PoseSource::all(&scenario.sensors, timebase, world, seed, end_s)
            .into_iter()
            .filter(|p| keep(&p.uav))
            .map(|p| Box::new(p) as Box<dyn Source>),
    );
    sources.extend(
        FixSource::all(&scenario.sensors, scenario.origin, timebase, world, seed, end_s)
            .into_iter()
            .filter(|f| keep(&f.uav))
            .map(|f| Box::new(f) as Box<dyn Source>),
    );
    sources.extend(
        WiWiDevice::of_uavs(&scenario.uavs, &scenario.channel, timebase, world, seed, end_s)
            .into_iter()
            .filter(|d| keep(&d.uav))
            .map(|d| Box::new(d) as Box<dyn Source>),
    );
    sources
}

/// The UAV a record is about: the measuring UAV, the owner of a spot, the visitor of a truth.
pub fn record_uav(record: &LogRecord) -> Option<&UavId> {
    record.uav()
}

/// The merged, time-ordered record stream of a [`Simulation`].
pub struct Records<'a> {
    world: &'a World,
    sources: Vec<Box<dyn Source + 'a>>,
    pending: Vec<Option<LogRecord>>,
    /// (time, source index) of each pending record; the index breaks ties deterministically.
    heap: BinaryHeap<Reverse<(CommonTime, usize)>>,
    /// No record emitted after this instant is yielded.
    end: Option<CommonTime>,
}

impl<'a> Records<'a> {
    fn new(world: &'a World, sources: Vec<Box<dyn Source + 'a>>) -> Records<'a> {
        let count = sources.len();
        let mut records =
            Records { world, sources, pending: vec![None; count], heap: BinaryHeap::new(), end: None };
        for i in 0..count {
            records.refill(i);
        }
        records
    }

    fn refill(&mut self, i: usize) {
        if let Some((time, record)) = self.sources[i].next_record(self.world) {
            self.heap.push(Reverse((time, i)));
            self.pending[i] = Some(record);
        }
    }
}

impl Iterator for Records<'_> {
    type Item = LogRecord;

    fn next(&mut self) -> Option<LogRecord> {
        let Reverse((time, i)) = self.heap.pop()?;
        if self.end.is_some_and(|end| time > end) {
            self.heap.clear();
            return None;
        }
        let record = self.pending[i].take();
        self.refill(i);
        record
    }
}

/// A source of a single record.
struct Once(Option<(CommonTime, LogRecord)>);

impl Source for Once {
    fn next_record(&mut self, _: &World) -> Option<(CommonTime, LogRecord)> {
        self.0.take()
    }
}

/// The precomputed truth, released at each exit instant.
struct TruthSource(VecDeque<Truth>);

impl Source for TruthSource {
    fn next_record(&mut self, _: &World) -> Option<(CommonTime, LogRecord)> {
        self.0.pop_front().map(|t| (t.exit_time, LogRecord::Truth(t)))
    }
}
