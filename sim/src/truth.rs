//! Spots and the ground truth of passing through them.
//!
//! A spot is a piece of its owner's beam (see [`SpotAnnouncement`]); the visitor is inside
//! while its mmWave receiver is within the footprint. Entry and exit are found by scanning
//! the true trajectory at a fine step and then bisecting each change of state down to
//! [`TRUTH_RESOLUTION_S`], so the instants are exact to far better than any estimator.

use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{BodyVector, CommonTime, Enu, Footprint, SpotAnnouncement, SpotId, SpotRef, UavId};

use crate::scenario::{SpotSpec, Timebase, UavSpec};
use crate::source::Source;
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
    /// The spots of `spots` whose owner is in `world`, in their order.
    pub fn all(spots: &[SpotSpec], world: &World) -> Vec<SpotModel> {
        spots.iter().filter_map(|s| SpotModel::new(s, world)).collect()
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

/// Ground truth of every visitor's passes through every spot, in order of exit time. `uavs`
/// are the UAVs of `world` in its order (the visitors and their receivers).
pub fn ground_truth(
    uavs: &[UavSpec],
    timebase: Timebase,
    world: &World,
    spots: &[SpotModel],
    end_s: f64,
) -> Vec<Truth> {
    let mut truth = Vec::new();
    for spot in spots {
        for (visitor, uav) in uavs.iter().enumerate().filter(|(_, u)| u.id != spot.spot.owner) {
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
    /// Announces `model` from scenario time 0 until `end_s` s.
    pub fn new(model: SpotModel, timebase: Timebase, end_s: f64) -> SpotAnnouncer {
        SpotAnnouncer {
            owner: model.spot.owner.clone(),
            model,
            timebase,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WindConfig;
    use crate::scenario::RouteSpec;

    fn timebase() -> Timebase {
        Timebase::new(1_735_689_600)
    }

    fn uav(id: &str, waypoints: &[[f64; 3]]) -> UavSpec {
        UavSpec {
            id: UavId::new(id).unwrap(),
            route: RouteSpec { waypoints: waypoints.to_vec(), start_s: 0.0, speed_m_s: 1.0, accel_m_s2: 0.5 },
            yaw_deg: None,
            yaw_rate_deg_s: 0.0,
            wind: None,
            master: None,
            receiver: BodyVector::default(),
            devices: vec![],
        }
    }

    /// Spot `s1` of `a`, transmitted from a's centre: centre (0, 5, 5) m from it, so the beam
    /// axis is (0, 1, 1)/√2; 0.9 m radius, 1 m half depth.
    fn spot() -> SpotSpec {
        SpotSpec {
            id: SpotId::new("s1").unwrap(),
            owner: UavId::new("a").unwrap(),
            transmitter: Enu::default(),
            centre: Enu::new(0.0, 5.0, 5.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
        }
    }

    /// The truth of visitor `b` flying `b_route` past a hovering `a`'s spot, the run `end_s` long.
    fn truth_of(b_route: &[[f64; 3]], end_s: f64) -> Vec<(f64, f64)> {
        let uavs = [uav("a", &[[0.0; 3]]), uav("b", b_route)];
        let world = World::of_uavs(&uavs, &WindConfig::calm(), 1);
        let spots = SpotModel::all(&[spot()], &world);
        ground_truth(&uavs, timebase(), &world, &spots, end_s)
            .into_iter()
            .map(|t| {
                assert_eq!((t.uav.as_str(), t.spot.owner.as_str(), t.spot.spot.as_str()), ("b", "a", "s1"));
                (timebase().seconds(t.entry_time), timebase().seconds(t.exit_time))
            })
            .collect()
    }

    fn assert_pass(passes: &[(f64, f64)], entry_s: f64, exit_s: f64) {
        // The bisection ends at 1e-7 s and the record times are whole nanoseconds: 1 µs, 5000
        // times finer than the 5 ms scan step.
        assert!(
            passes.len() == 1 && (passes[0].0 - entry_s).abs() < 1e-6 && (passes[0].1 - exit_s).abs() < 1e-6,
            "{passes:?}, expected [({entry_s}, {exit_s})]"
        );
    }

    #[test]
    fn a_pass_through_the_spot_centre_enters_and_exits_a_radius_either_side() {
        // b flies east at 1 m/s along y = 5, z = 5, across the beam axis: after the 2 s, 1 m
        // ramp it is at east = t − 51 m, so it enters at east = −0.9 m, t = 50.1 s, and
        // leaves at east = +0.9 m, t = 51.9 s.
        assert_pass(&truth_of(&[[-50.0, 5.0, 5.0], [50.0, 5.0, 5.0]], 110.0), 50.1, 51.9);
    }

    #[test]
    fn a_pass_off_the_axis_crosses_a_shorter_chord() {
        // Shifted 0.54 m from the axis along (0, −1, 1)/√2 (across the beam and the flight):
        // the chord is 2·√(0.9² − 0.54²) = 1.44 m, so entry at t = 51 − 0.72 s, exit 51 + 0.72 s.
        let d = 0.54 / 2f64.sqrt();
        assert_pass(&truth_of(&[[-50.0, 5.0 - d, 5.0 + d], [50.0, 5.0 - d, 5.0 + d]], 110.0), 50.28, 51.72);
        // 0.95 m off the axis is outside the 0.9 m radius: no pass at all.
        let d = 0.95 / 2f64.sqrt();
        assert_eq!(truth_of(&[[-50.0, 5.0 - d, 5.0 + d], [50.0, 5.0 - d, 5.0 + d]], 110.0), []);
    }

    #[test]
    fn a_pass_still_open_at_either_end_of_the_run_is_no_truth() {
        let through = [[-50.0, 5.0, 5.0], [50.0, 5.0, 5.0]];
        assert_eq!(truth_of(&through, 51.0), [], "the run ends inside, before the 51.9 s exit");
        assert_pass(&truth_of(&through, 52.0), 50.1, 51.9);
        assert_eq!(truth_of(&[[0.0, 5.0, 5.0]], 110.0), [], "hovering inside from start to end");
    }

    #[test]
    fn announcements_come_once_a_second_and_a_moving_spot_raises_its_epoch() {
        // Over 10 s: announcements at 0, 1, …, 9 s. A hovering owner's spot keeps epoch 0;
        // one flying east (0.25 m in its first second, more later) moves more than 1 cm per
        // second, so every announcement after the first raises the epoch.
        for (route, epochs) in [
            (vec![[0.0; 3]], vec![0; 10]),
            (vec![[0.0; 3], [100.0, 0.0, 0.0]], (0..10).collect::<Vec<u32>>()),
        ] {
            let world = World::of_uavs(&[uav("a", &route)], &WindConfig::calm(), 1);
            let model = SpotModel::all(&[spot()], &world).remove(0);
            let mut announcer = SpotAnnouncer::new(model, timebase(), 10.0);
            let mut seen = Vec::new();
            while let Some((time, record)) = announcer.next_record(&world) {
                let LogRecord::Spot(s) = record else { panic!("an announcer emits spot records only") };
                let t = timebase().seconds(time);
                assert_eq!(t, seen.len() as f64);
                let owner = world.state(0, t).position;
                assert!(s.centre.distance(&owner.add(&Enu::new(0.0, 5.0, 5.0))) < 1e-12, "centre at {t} s");
                assert_eq!((s.valid_from, s.valid_until), (timebase().time(0.0), timebase().time(10.0)));
                seen.push(s.epoch);
            }
            assert_eq!(seen, epochs, "route {route:?}");
        }
    }
}
