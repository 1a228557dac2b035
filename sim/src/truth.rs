//! Spots and the ground truth of passing through them.
//!
//! A spot is a piece of its owner's beam (see [`SpotAnnouncement`]); the visitor is inside
//! while its mmWave receiver is within the footprint. Entry and exit are found by scanning
//! the true trajectory at a fine step and then bisecting each change of state down to
//! [`TRUTH_RESOLUTION_S`], so the instants are exact to far better than any estimator.

use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{BodyVector, CommonTime, Enu, Footprint, SpotAnnouncement, SpotId, SpotRef, UavId};

use crate::scenario::{Scenario, SpotSpec, Timebase};
use crate::simulation::Source;
use crate::world::World;

/// Scan step of the truth search, s. Shorter than any pass: a 1.8 m spot crossed at a
/// closing speed of 10 m/s lasts 180 ms.
pub const TRUTH_SCAN_STEP_S: f64 = 0.005;
/// Bisection stops when the bracket is this short, s.
pub const TRUTH_RESOLUTION_S: f64 = 1e-7;
/// Spot announcements per second, Hz (SPEC §4: on change and at 1 Hz).
pub const ANNOUNCE_RATE_HZ: f64 = 1.0;

/// A spot of the scenario tied to its owner in the world.
#[derive(Debug, Clone)]
pub struct SpotModel {
    pub spot: SpotRef,
    owner_index: usize,
    /// Transmitter from the owner's body centre, m, ENU.
    transmitter: Enu,
    /// Centre from the transmitter, m, ENU.
    centre: Enu,
    half_width_m: f64,
    half_depth_m: f64,
}

impl SpotModel {
    pub fn all(scenario: &Scenario, world: &World) -> Vec<SpotModel> {
        scenario.spots.iter().filter_map(|s| SpotModel::new(s, world)).collect()
    }

    fn new(spec: &SpotSpec, world: &World) -> Option<SpotModel> {
        Some(SpotModel {
            spot: SpotRef { owner: spec.owner.clone(), spot: spec.id.clone() },
            owner_index: world.index(&spec.owner)?,
            transmitter: spec.transmitter,
            centre: spec.centre,
            half_width_m: spec.half_width_m,
            half_depth_m: spec.half_depth_m,
        })
    }

    pub fn id(&self) -> &SpotId {
        &self.spot.spot
    }

    /// The footprint at scenario time `t_s` (s): it follows the owner's true position.
    pub fn footprint(&self, world: &World, t_s: f64) -> Footprint {
        let beam_origin = self.beam_origin(world, t_s);
        Footprint::new(beam_origin, beam_origin.add(&self.centre), self.half_width_m, self.half_depth_m)
    }

    /// Where the transmitter is at scenario time `t_s` (s), m, ENU.
    fn beam_origin(&self, world: &World, t_s: f64) -> Enu {
        world.state(self.owner_index, t_s).position.add(&self.transmitter)
    }

    /// Whether the receiver of UAV `visitor` (an index) is inside at `t_s` (s).
    pub fn holds(&self, world: &World, visitor: usize, receiver: &BodyVector, t_s: f64) -> bool {
        self.footprint(world, t_s).contains(&world.state(visitor, t_s).body_point(receiver))
    }

    /// Every complete pass of `visitor` through this spot in [0, `end_s`] s, as
    /// (entry, exit) scenario times, s. A pass still open at either end is left out.
    pub fn passes(
        &self,
        world: &World,
        visitor: usize,
        receiver: &BodyVector,
        end_s: f64,
    ) -> Vec<(f64, f64)> {
        let inside = |t| self.holds(world, visitor, receiver, t);
        let crossing = |mut before: f64, mut after: f64| {
            let state_before = inside(before);
            while after - before > TRUTH_RESOLUTION_S {
                let mid = 0.5 * (before + after);
                if inside(mid) == state_before { before = mid } else { after = mid }
            }
            0.5 * (before + after)
        };
        let steps = (end_s / TRUTH_SCAN_STEP_S).ceil() as u64;
        let mut passes = Vec::new();
        let mut was_inside = inside(0.0);
        let mut entry = None;
        let mut t_prev = 0.0;
        for k in 1..=steps {
            let t = (k as f64 * TRUTH_SCAN_STEP_S).min(end_s);
            let now_inside = inside(t);
            if now_inside != was_inside {
                let at = crossing(t_prev, t);
                match (now_inside, entry.take()) {
                    (true, _) => entry = Some(at),
                    (false, Some(entered)) => passes.push((entered, at)),
                    (false, None) => {}
                }
                was_inside = now_inside;
            }
            t_prev = t;
        }
        passes
    }
}

/// Ground truth of every visitor's passes through every spot, in order of exit time.
pub fn ground_truth(scenario: &Scenario, world: &World, spots: &[SpotModel], end_s: f64) -> Vec<Truth> {
    let timebase = scenario.timebase();
    let mut truth = Vec::new();
    for spot in spots {
        for (visitor, uav) in scenario.uavs.iter().enumerate().filter(|(_, u)| u.id != spot.spot.owner) {
            for (entry, exit) in spot.passes(world, visitor, &uav.receiver, end_s) {
                truth.push(Truth {
                    uav: uav.id.clone(),
                    spot: spot.spot.clone(),
                    entry_time: timebase.time(entry),
                    exit_time: timebase.time(exit),
                });
            }
        }
    }
    truth.sort_by_key(|t| t.exit_time);
    truth
}

/// The `spot` records of one spot: one per second, the epoch raised whenever the footprint
/// moved by more than [`EPOCH_MOVE_M`] since the last raise.
pub struct SpotAnnouncer {
    model: SpotModel,
    owner: UavId,
    timebase: Timebase,
    end_s: f64,
    next: u64,
    epoch: u32,
    /// Centre when the epoch was last raised, m, ENU.
    epoch_centre: Option<Enu>,
}

/// Movement of a spot centre that makes a new epoch, m.
pub const EPOCH_MOVE_M: f64 = 0.01;

impl SpotAnnouncer {
    pub fn new(model: SpotModel, scenario: &Scenario, end_s: f64) -> SpotAnnouncer {
        SpotAnnouncer {
            owner: model.spot.owner.clone(),
            model,
            timebase: scenario.timebase(),
            end_s,
            next: 0,
            epoch: 0,
            epoch_centre: None,
        }
    }
}

impl Source for SpotAnnouncer {
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)> {
        let t_s = self.next as f64 / ANNOUNCE_RATE_HZ;
        if t_s >= self.end_s {
            return None;
        }
        self.next += 1;
        let footprint = self.model.footprint(world, t_s);
        let beam_origin = self.model.beam_origin(world, t_s);
        match self.epoch_centre {
            Some(c) if c.distance(&footprint.centre) <= EPOCH_MOVE_M => {}
            Some(_) => {
                self.epoch += 1;
                self.epoch_centre = Some(footprint.centre);
            }
            None => self.epoch_centre = Some(footprint.centre),
        }
        let record = LogRecord::Spot(SpotAnnouncement {
            owner: self.owner.clone(),
            spot: self.model.id().clone(),
            epoch: self.epoch,
            beam_origin,
            centre: footprint.centre,
            half_width_m: footprint.half_width_m,
            half_depth_m: footprint.half_depth_m,
            valid_from: self.timebase.time(0.0),
            valid_until: self.timebase.time(self.end_s),
            withdrawn: false,
            // The simulated beam rides on its owner.
            transmitter_offset: Some(self.model.transmitter),
        });
        Some((self.timebase.time(t_s), record))
    }
}
