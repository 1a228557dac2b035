//! Which announced ultra-spots lie on this UAV's route, when it will be inside each, and in
//! which order to negotiate them.
//!
//! - [`SpotBook`]: the spots the swarm announces, one entry per (owner, spot) at its latest
//!   epoch; withdrawn and expired spots and the spots of a lost owner leave it.
//! - [`predict_pass`]: where the receiver, carried along the remaining route, crosses a spot's
//!   footprint ([`Footprint`]: within `half_width_m` of the beam axis and within `half_depth_m`
//!   of the centre along it) within the spot's validity. A carried spot is placed from its
//!   owner's latest pose ([`OwnerMotion`]) and, when the owner flies, moved on at its velocity.
//!   Where the owner's or this UAV's pose is plain GNSS, metres off, the spot is looked for in
//!   the footprint widened by [`PLACEMENT_SIGMAS`] of that error, so a pass does not come and
//!   go as the error wanders, and the pass carries the error as a σ of its instants
//!   ([`Pass::placement_sigma_ns`]).
//! - [`rank`] and [`plan`]: feasible passes by entry time (ties: the longer dwell first), at most
//!   [`MAX_PLAN_ENTRIES`], as the `swarm/<uav>/plan` message.
//!
//! Sans-I/O like the negotiation cores: `now` is always an argument, the book names its next
//! expiry in [`SpotBook::poll_timeout`]. For a spot that stays put the footprint test is
//! exact: a straight leg meets the footprint (a finite cylinder, which is convex) in one
//! interval, solved in closed form. A spot moving with its owner is met where the route and
//! the spot's straight-line motion come together, found by scanning the route every
//! [`MOVING_SCAN_STEP_NS`] and bisecting each edge.
//!
//! Units: m, ENU; instants are [`CommonTime`], spans `*_ns`.

use std::collections::BTreeMap;
use std::collections::btree_map::Entry;

use ultraspot_protocol::messages::MAX_PLAN_ENTRIES;
use ultraspot_protocol::{
    BodyVector, CommonTime, Enu, Footprint, Plan, PlanEntry, PlanStatus, Pose, Quaternion, SpotAnnouncement,
    SpotRef, UavId, Window,
};

use crate::route::{Leg, Piece, Route};
use ultraspot_estimation::{HOVER_SPEED_MPS, PLACEMENT_SIGMAS, TrackFrame};

/// How the route meets one spot: the first stay inside its footprint that ends after `now`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pass {
    pub spot: SpotRef,
    /// When the receiver enters the footprint (`now` if it is already inside).
    pub entry: CommonTime,
    pub exit: CommonTime,
    /// One σ of `entry` and `exit` from where the spot and this UAV are placed, ns: 0 while
    /// both fly on RTK (whose centimetres the route's own σ covers).
    pub placement_sigma_ns: i64,
}

impl Pass {
    /// Time inside the footprint, ns.
    pub fn dwell_ns(&self) -> i64 {
        self.exit.nanos_since(self.entry)
    }
}

/// Gap below which two stays inside one footprint are one stay, ns: the legs on either side of
/// a waypoint inside a spot meet at the same instant up to rounding.
const JOIN_NS: i64 = 1_000;

/// Where a spot's owner was at its latest pose and how it moved: a carried spot goes with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnerMotion {
    pub time: CommonTime,
    /// Body centre, m, ENU.
    pub position: Enu,
    /// m/s, ENU.
    pub velocity: Enu,
    /// One σ of `position` beyond an RTK fix's, per axis, m: 0 on RTK.
    pub placement_sigma_m: f64,
}

impl OwnerMotion {
    /// The motion of `pose`, whose position is `placement_sigma_m` off (1σ per axis, m,
    /// beyond an RTK fix's).
    pub fn of(pose: &Pose, placement_sigma_m: f64) -> OwnerMotion {
        OwnerMotion { time: pose.time, position: pose.position, velocity: pose.velocity, placement_sigma_m }
    }

    /// Where it is at `t`, m, ENU: a flying owner carried on at its velocity, a hovering one
    /// where its pose put it. A hover's velocity is the noise of its fix (a few cm/s); over the
    /// age of a pose that arrived seconds late (a loop that fell behind, a lossy link) it would
    /// carry the spot a metre off along the beam and out of the visitor's route.
    fn at(&self, t: CommonTime) -> Enu {
        if !self.flies() {
            return self.position;
        }
        self.position.add(&self.velocity.scale(t.secs_since(self.time)))
    }

    fn flies(&self) -> bool {
        self.velocity.east.hypot(self.velocity.north) >= HOVER_SPEED_MPS
    }
}

/// Scan step for a spot that moves with its owner, ns: well under the shortest stay (a 1.8 m
/// spot closed on at 10 m/s lasts 180 ms).
pub const MOVING_SCAN_STEP_NS: i64 = 20_000_000;
/// How far ahead a moving spot is looked for, ns: beyond a few negotiation horizons an
/// owner's straight-line motion says little.
pub const MOVING_SCAN_SPAN_NS: i64 = 120_000_000_000;
/// Edges of a moving spot's stay are bisected down to this, ns.
const MOVING_EDGE_NS: i64 = 1_000;

/// The pass of the route through `spot` from `now` on, clipped to the spot's validity; `None`
/// if the remaining route misses the footprint while the spot is valid, or it is withdrawn.
/// `receiver` is the mmWave receiver's mount (body frame, the body facing along each leg);
/// `owner` the owner's latest motion, for a carried spot; `own_sigma_m` how far this UAV may
/// fly off its route beyond RTK's centimetres (1σ per axis, m: 0 on RTK).
///
/// With an error σ in the placement (this UAV's and, for a carried spot, the owner's) the
/// route is tested against the footprint widened by `m = PLACEMENT_SIGMAS·σ`. Where it
/// crosses the footprint itself, that stay is the pass; where it crosses only the widened
/// one, the pass is the widened stay shrunk about its middle by `w / (w + m)`, which for a
/// crossing through the centre is the footprint's own dwell. σ in time is σ over the speed
/// the widened stay implies, `2(w + m) / dwell`: the true one through the centre, faster off
/// it (the chord is shorter than 2(w + m)), so there the σ in time is the smaller.
pub fn predict_pass(
    route: &Route,
    receiver: &BodyVector,
    spot: &SpotAnnouncement,
    owner: Option<&OwnerMotion>,
    own_sigma_m: f64,
    now: CommonTime,
) -> Option<Pass> {
    if spot.withdrawn {
        return None;
    }
    let (open, close) = (now.max(spot.valid_from), spot.valid_until);
    let carried = owner.filter(|_| spot.transmitter_offset.is_some());
    let sigma_m = own_sigma_m.hypot(carried.map_or(0.0, |o| o.placement_sigma_m));
    // Clipped to the validity: a route ending in a hover inside the spot stays there for ever.
    let stay = |margin_m: f64| {
        let (entry, exit) = match carried {
            Some(owner) if owner.flies() => moving_stay(route, receiver, spot, owner, margin_m, open, close),
            owner => {
                let placed = centre_at(spot, owner, now);
                static_stay(route, receiver, &Footprint::of(spot).centred_at(placed).widened(margin_m), open)
            }
        }?;
        let (entry, exit) = (entry.max(open), exit.min(close));
        (exit > entry).then_some((entry, exit))
    };
    let (entry, exit, placement_sigma_ns) = if sigma_m > 0.0 {
        let margin_m = PLACEMENT_SIGMAS * sigma_m;
        let (wide_entry, wide_exit) = stay(margin_m)?;
        let wide_dwell_ns = wide_exit.nanos_since(wide_entry) as f64;
        // The widened stay's duration per metre of its width, ns/m.
        let ns_per_m = wide_dwell_ns / (2.0 * (spot.half_width_m + margin_m));
        let sigma_ns = (sigma_m * ns_per_m).round() as i64;
        match stay(0.0).filter(|&(entry, exit)| entry >= wide_entry && exit <= wide_exit) {
            Some((entry, exit)) => (entry, exit, sigma_ns),
            None => {
                let half_ns = (spot.half_width_m * ns_per_m).round() as i64;
                let middle = wide_entry + wide_exit.nanos_since(wide_entry) / 2;
                (middle - half_ns, middle + half_ns, sigma_ns)
            }
        }
    } else {
        let (entry, exit) = stay(0.0)?;
        (entry, exit, 0)
    };
    (exit > entry).then(|| Pass { spot: spot.spot_ref(), entry, exit, placement_sigma_ns })
}

/// Where `spot` is centred at `t`, m, ENU: the announced centre for a fixed spot, carried with
/// its owner's motion (when known) otherwise.
pub fn centre_at(spot: &SpotAnnouncement, owner: Option<&OwnerMotion>, t: CommonTime) -> Enu {
    match owner.filter(|_| spot.transmitter_offset.is_some()) {
        Some(owner) => spot.centre_with_owner_at(&owner.at(t)),
        None => spot.centre,
    }
}

/// Where the receiver of a UAV flying `route` is at `t`, m, ENU (the body facing along the leg).
pub fn receiver_at(route: &Route, receiver: &BodyVector, t: CommonTime) -> Enu {
    let planned = route.state(t);
    planned.position.add(&receiver_offset(receiver, &planned.velocity))
}

/// The receiver's offset from the body centre, m, ENU, with the body facing along `velocity`
/// (or east when it has none).
fn receiver_offset(receiver: &BodyVector, velocity: &Enu) -> Enu {
    let yaw =
        if velocity.east.hypot(velocity.north) > 0.0 { velocity.north.atan2(velocity.east) } else { 0.0 };
    Quaternion::from_yaw(yaw).rotate(receiver)
}

/// The first stay inside a footprint that stays put, that ends after `open`.
fn static_stay(
    route: &Route,
    receiver: &BodyVector,
    footprint: &Footprint,
    open: CommonTime,
) -> Option<(CommonTime, CommonTime)> {
    let mut stay: Option<(CommonTime, CommonTime)> = None;
    for (entry, exit) in
        route.pieces().into_iter().filter_map(|piece| piece_stay(footprint, route, receiver, piece))
    {
        stay = match stay {
            Some((first, last)) if entry.nanos_since(last) <= JOIN_NS => Some((first, exit)),
            // A stay that closes before the window opens is over: look at the next one.
            Some((_, last)) if last > open => break,
            _ => Some((entry, exit)),
        };
    }
    stay
}

/// When the route is inside the footprint during `piece`, if ever.
fn piece_stay(
    footprint: &Footprint,
    route: &Route,
    receiver: &BodyVector,
    piece: Piece<'_>,
) -> Option<(CommonTime, CommonTime)> {
    match piece {
        Piece::Hover { at, from, until } => {
            footprint.contains(&at.add(&receiver_offset(receiver, &Enu::ZERO))).then_some((from, until))
        }
        Piece::Fly(leg) => {
            let (enter_m, leave_m) = leg_crossing(footprint, receiver, leg)?;
            Some((route.time_at(leg, enter_m), route.time_at(leg, leave_m)))
        }
    }
}

/// The distances along `leg` (m from its start) between which the receiver is inside.
fn leg_crossing(footprint: &Footprint, receiver: &BodyVector, leg: &Leg) -> Option<(f64, f64)> {
    let length = leg.length_m();
    if length == 0.0 {
        return None;
    }
    let d = leg.to().sub(&leg.from()).scale(1.0 / length);
    let from = leg.from().add(&receiver_offset(receiver, &d));
    let (lo, hi) = footprint.line_interval(&from, &d)?;
    let (lo, hi) = (lo.max(0.0), hi.min(length));
    (lo <= hi).then_some((lo, hi))
}

/// The first stay inside a spot carried by an owner that flies on at its latest velocity
/// along the visitor's track, from `open` to at most `close` (and [`MOVING_SCAN_SPAN_NS`] on).
fn moving_stay(
    route: &Route,
    receiver: &BodyVector,
    spot: &SpotAnnouncement,
    owner: &OwnerMotion,
    margin_m: f64,
    open: CommonTime,
    close: CommonTime,
) -> Option<(CommonTime, CommonTime)> {
    let footprint = Footprint::of(spot).widened(margin_m);
    let now_centre = spot.centre_with_owner_at(&owner.at(open));
    let inside = |t: CommonTime| {
        let planned = route.state(t);
        let point = planned.position.add(&receiver_offset(receiver, &planned.velocity));
        // The owner moves on along the visitor's track only: across it, a UAV holding its
        // line stays where it is, where 20 s of its wind-swung velocity would carry the spot a
        // metre aside, out of the visitor's way.
        let moved = owner.velocity.scale(t.secs_since(open));
        let moved = match TrackFrame::along(&planned.velocity) {
            Some(track) => track.forward.scale(moved.dot(&track.forward)),
            None => Enu::new(moved.east, moved.north, 0.0),
        };
        footprint.centred_at(now_centre.add(&moved)).contains(&point)
    };
    // The instant between `outside` and `inside_at` (one of each) where the state changes.
    let edge = |mut a: CommonTime, mut b: CommonTime| {
        let state_a = inside(a);
        while b.nanos_since(a) > MOVING_EDGE_NS {
            let mid = a + b.nanos_since(a) / 2;
            if inside(mid) == state_a { a = mid } else { b = mid }
        }
        b
    };
    let end = close.min(open.saturating_add_nanos(MOVING_SCAN_SPAN_NS));
    let mut t = open;
    let mut entry = inside(open).then_some(open);
    while t < end {
        let next = t.saturating_add_nanos(MOVING_SCAN_STEP_NS).min(end);
        match (entry, inside(next)) {
            (None, true) => entry = Some(edge(t, next)),
            (Some(entered), false) => return Some((entered, edge(t, next))),
            _ => {}
        }
        t = next;
    }
    entry.map(|entered| (entered, end))
}

/// The feasible passes of `spots` along `route` from `now`, in negotiation order: earliest entry
/// first, then the longer dwell, then the spot name (so equal inputs give equal plans). Spots
/// owned by `me` are skipped. At most [`MAX_PLAN_ENTRIES`]. `owners` tells where each owner
/// is and how it moves, when known; `own_sigma_m` is as in [`predict_pass`].
pub fn rank<'a>(
    route: &Route,
    receiver: &BodyVector,
    spots: impl IntoIterator<Item = &'a SpotAnnouncement>,
    me: &UavId,
    owners: impl Fn(&UavId) -> Option<OwnerMotion>,
    own_sigma_m: f64,
    now: CommonTime,
) -> Vec<Pass> {
    let mut passes: Vec<Pass> = spots
        .into_iter()
        .filter(|s| &s.owner != me)
        .filter_map(|s| predict_pass(route, receiver, s, owners(&s.owner).as_ref(), own_sigma_m, now))
        .collect();
    passes.sort_by(|a, b| {
        a.entry.cmp(&b.entry).then(b.dwell_ns().cmp(&a.dwell_ns())).then_with(|| a.spot.cmp(&b.spot))
    });
    passes.truncate(MAX_PLAN_ENTRIES);
    passes
}

/// The `swarm/<uav>/plan` message of ranked `passes`; `negotiation` tells where negotiation
/// stands for each spot and with which window (the ranking alone knows only
/// [`PlanStatus::Ranked`]).
pub fn plan(
    uav: UavId,
    now: CommonTime,
    passes: &[Pass],
    negotiation: impl Fn(&SpotRef) -> (PlanStatus, Option<Window>),
) -> Plan {
    let entries = passes
        .iter()
        .take(MAX_PLAN_ENTRIES)
        .map(|p| {
            let (status, window) = negotiation(&p.spot);
            PlanEntry { spot: p.spot.clone(), entry_time: p.entry, exit_time: p.exit, status, window }
        })
        .collect();
    Plan { uav, time: now, entries }
}

/// What an announcement did to the book.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpotUpdate {
    /// A spot not held before.
    Added,
    /// A higher epoch replaced the one held: re-rank, and revise any schedule for it.
    Changed,
    /// The epoch held, again (the 1 Hz re-announcement).
    Unchanged,
    /// An epoch lower than the one held or withdrawn: ignored.
    Stale,
    /// Its validity had already ended: ignored.
    Expired,
    /// The owner took the spot back: it left the book; abort any schedule for it.
    Withdrawn,
}

/// The spots announced by the swarm, latest epoch per (owner, spot).
#[derive(Debug, Clone, Default)]
pub struct SpotBook {
    spots: BTreeMap<SpotRef, SpotAnnouncement>,
    /// Epoch of every withdrawal, so a late copy of an older announcement cannot bring a
    /// withdrawn spot back. Forgotten with the owner.
    withdrawn: BTreeMap<SpotRef, u32>,
}

impl SpotBook {
    pub fn new() -> SpotBook {
        SpotBook::default()
    }

    /// Takes in an announcement received at `now`.
    pub fn handle_announcement(&mut self, spot: SpotAnnouncement, now: CommonTime) -> SpotUpdate {
        let key = spot.spot_ref();
        if self.withdrawn.get(&key).is_some_and(|&epoch| spot.epoch <= epoch) {
            return SpotUpdate::Stale;
        }
        if spot.withdrawn {
            return match self.spots.get(&key) {
                Some(held) if held.epoch > spot.epoch => SpotUpdate::Stale,
                _ => {
                    self.spots.remove(&key);
                    self.withdrawn.insert(key, spot.epoch);
                    SpotUpdate::Withdrawn
                }
            };
        }
        if spot.valid_until <= now {
            return SpotUpdate::Expired;
        }
        match self.spots.entry(key) {
            Entry::Vacant(slot) => {
                slot.insert(spot);
                SpotUpdate::Added
            }
            Entry::Occupied(mut held) if spot.epoch > held.get().epoch => {
                held.insert(spot);
                SpotUpdate::Changed
            }
            Entry::Occupied(mut held) if spot.epoch == held.get().epoch => {
                // The periodic re-announcement of an epoch carries its rolling validity forward.
                held.insert(spot);
                SpotUpdate::Unchanged
            }
            Entry::Occupied(_) => SpotUpdate::Stale,
        }
    }

    /// Drops every spot of `owner`, whose liveliness token went away; returns them.
    pub fn handle_owner_lost(&mut self, owner: &UavId) -> Vec<SpotRef> {
        self.withdrawn.retain(|spot, _| &spot.owner != owner);
        let lost: Vec<SpotRef> = self.spots.keys().filter(|s| &s.owner == owner).cloned().collect();
        for spot in &lost {
            self.spots.remove(spot);
        }
        lost
    }

    /// Drops the spots whose validity has ended by `now`; returns them.
    pub fn handle_timeout(&mut self, now: CommonTime) -> Vec<SpotRef> {
        let expired: Vec<SpotRef> =
            self.spots.values().filter(|s| s.valid_until <= now).map(SpotAnnouncement::spot_ref).collect();
        for spot in &expired {
            self.spots.remove(spot);
        }
        expired
    }

    /// When the next held spot expires: call [`SpotBook::handle_timeout`] then.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        self.spots.values().map(|s| s.valid_until).min()
    }

    pub fn get(&self, spot: &SpotRef) -> Option<&SpotAnnouncement> {
        self.spots.get(spot)
    }

    /// The held spots, ordered by (owner, spot).
    pub fn iter(&self) -> impl Iterator<Item = &SpotAnnouncement> {
        self.spots.values()
    }

    pub fn len(&self) -> usize {
        self.spots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.spots.is_empty()
    }

    /// [`rank`] over the held spots.
    pub fn rank(
        &self,
        route: &Route,
        receiver: &BodyVector,
        me: &UavId,
        owners: impl Fn(&UavId) -> Option<OwnerMotion>,
        own_sigma_m: f64,
        now: CommonTime,
    ) -> Vec<Pass> {
        rank(route, receiver, self.iter(), me, owners, own_sigma_m, now)
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::time::NANOS_PER_SEC;
    use ultraspot_protocol::{Message, SpotId};

    use super::*;
    use crate::route::RouteSpec;

    /// The route starts at this instant.
    const START: CommonTime = CommonTime(1_735_689_600 * NANOS_PER_SEC);

    fn at(seconds: f64) -> CommonTime {
        START + (seconds * 1e9).round() as i64
    }

    fn uav(id: &str) -> UavId {
        UavId::new(id).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The paper's fly-by: the visitor flies 100 m east at north = 5 m, up = 50 m, 1 m/s,
    /// without ramps, leaving east = −50 m at `START`.
    fn flyby() -> Route {
        let spec = RouteSpec {
            waypoints: vec![[-50.0, 5.0, 50.0], [50.0, 5.0, 50.0]],
            speed_m_s: 1.0,
            ..RouteSpec::default()
        };
        Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Spot `id` of owner `a`: the beam from (0, 0, 55) through (0, 5, 50), w = 0.9 m, 1 m deep,
    /// valid for the first 1000 s.
    const TEMPLATE: fn(&str) -> SpotAnnouncement = |id| SpotAnnouncement {
        owner: uav("a"),
        spot: SpotId::new(id).unwrap_or_else(|e| panic!("{e}")),
        epoch: 0,
        beam_origin: Enu::new(0.0, 0.0, 55.0),
        centre: Enu::new(0.0, 5.0, 50.0),
        half_width_m: 0.9,
        half_depth_m: 1.0,
        valid_from: START,
        valid_until: at(1000.0),
        withdrawn: false,
        transmitter_offset: None,
    };

    /// [`predict_pass`] of a receiver at the body centre and an owner whose motion is unknown.
    fn predict_pass(route: &Route, spot: &SpotAnnouncement, now: CommonTime) -> Option<Pass> {
        super::predict_pass(route, &BodyVector::default(), spot, None, 0.0, now)
    }

    fn rank<'a>(
        route: &Route,
        spots: impl IntoIterator<Item = &'a SpotAnnouncement>,
        me: &UavId,
        now: CommonTime,
    ) -> Vec<Pass> {
        super::rank(route, &BodyVector::default(), spots, me, |_| None, 0.0, now)
    }

    #[track_caller]
    fn assert_pass(pass: Option<Pass>, entry_s: f64, exit_s: f64) {
        let pass = pass.unwrap_or_else(|| panic!("no pass, expected {entry_s} s … {exit_s} s"));
        let (entry, exit) = (pass.entry.secs_since(START), pass.exit.secs_since(START));
        assert!((entry - entry_s).abs() < 1e-6, "entry at {entry} s, expected {entry_s} s");
        assert!((exit - exit_s).abs() < 1e-6, "exit at {exit} s, expected {exit_s} s");
    }

    #[test]
    fn the_paper_flyby_enters_at_minus_w_and_leaves_at_plus_w() {
        // The beam axis (0, 5, −5)/√50 is perpendicular to the track (east), and the track runs
        // through the centre, so the distance from the axis is |east|: inside for |east| ≤ 0.9 m.
        // East = −50 + 1 m/s · t, so entry at t = (−0.9 − (−50)) / 1 = 49.1 s and exit at
        // t = (0.9 + 50) / 1 = 50.9 s: a dwell of 2w / v = 1.8 s.
        let pass = predict_pass(&flyby(), &TEMPLATE("s1"), START);
        assert_eq!(pass.as_ref().map(Pass::dwell_ns), Some(1_800_000_000));
        assert_pass(pass, 49.1, 50.9);
    }

    #[test]
    fn a_pass_already_begun_enters_now_and_one_behind_is_gone() {
        assert_pass(predict_pass(&flyby(), &TEMPLATE("s1"), at(50.0)), 50.0, 50.9);
        assert_eq!(predict_pass(&flyby(), &TEMPLATE("s1"), at(51.0)), None);
    }

    #[test]
    fn the_pass_is_clipped_to_the_spot_validity() {
        let late = SpotAnnouncement { valid_from: at(50.0), ..TEMPLATE("s1") };
        assert_pass(predict_pass(&flyby(), &late, START), 50.0, 50.9);
        let short = SpotAnnouncement { valid_until: at(50.0), ..TEMPLATE("s1") };
        assert_pass(predict_pass(&flyby(), &short, START), 49.1, 50.0);
        let over = SpotAnnouncement { valid_until: at(49.0), ..TEMPLATE("s1") };
        assert_eq!(predict_pass(&flyby(), &over, START), None);
        let withdrawn = SpotAnnouncement { withdrawn: true, ..TEMPLATE("s1") };
        assert_eq!(predict_pass(&flyby(), &withdrawn, START), None);
    }

    #[test]
    fn a_track_beyond_the_half_depth_misses_the_spot() {
        // A vertical beam from (0, 5, 60) down to (0, 5, 50): the track at up = 50 m is at the
        // centre's depth, one 1.5 m higher is outside the 1 m half-depth.
        let vertical = SpotAnnouncement { beam_origin: Enu::new(0.0, 5.0, 60.0), ..TEMPLATE("s1") };
        assert_pass(predict_pass(&flyby(), &vertical, START), 49.1, 50.9);
        let below = SpotAnnouncement { centre: Enu::new(0.0, 5.0, 48.5), ..vertical };
        assert_eq!(predict_pass(&flyby(), &below, START), None);
    }

    #[test]
    fn flying_along_the_beam_the_depth_limits_the_stay() {
        // Down the axis of a vertical beam centred at up = 50 m at 1 m/s from up = 60 m: inside
        // from up = 51 m (9 s) to up = 49 m (11 s).
        let spec = RouteSpec {
            waypoints: vec![[0.0, 5.0, 60.0], [0.0, 5.0, 40.0]],
            speed_m_s: 1.0,
            ..RouteSpec::default()
        };
        let down = Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"));
        let vertical = SpotAnnouncement { beam_origin: Enu::new(0.0, 5.0, 65.0), ..TEMPLATE("s1") };
        assert_pass(predict_pass(&down, &vertical, START), 9.0, 11.0);
    }

    #[test]
    fn a_waypoint_inside_the_spot_joins_the_two_legs_into_one_stay() {
        // East to the spot centre (49.1 s in, 50 s at the centre), then north. On the second leg
        // rel = (0, n, 0) with n the distance flown north; against the axis (0, 1, −1)/√2 it lies
        // n/√2 deep and n/√2 off the axis, so the width (n ≤ 0.9·√2 = 1.27 m) ends the stay
        // before the depth (n ≤ √2 m) does: at 50 + 0.9·√2 s.
        let spec = RouteSpec {
            waypoints: vec![[-50.0, 5.0, 50.0], [0.0, 5.0, 50.0], [0.0, 15.0, 50.0]],
            speed_m_s: 1.0,
            ..RouteSpec::default()
        };
        let turn = Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"));
        assert_pass(predict_pass(&turn, &TEMPLATE("s1"), START), 49.1, 50.0 + 0.9 * 2f64.sqrt());
    }

    #[test]
    fn a_uav_hovering_inside_a_spot_stays_until_the_spot_expires() {
        let spec = RouteSpec { hover: Some([0.0, 5.0, 50.0]), ..RouteSpec::default() };
        let hover = Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"));
        assert_pass(predict_pass(&hover, &TEMPLATE("s1"), at(10.0)), 10.0, 1000.0);
        // On plain GNSS too: the stay for ever is clipped to the validity before it is timed.
        let gnss = super::predict_pass(&hover, &BodyVector::default(), &TEMPLATE("s1"), None, 2.0, at(10.0));
        assert_pass(gnss, 10.0, 1000.0);
    }

    #[test]
    fn a_receiver_ahead_of_the_body_centre_enters_and_leaves_earlier() {
        // 0.3 m forward: the receiver reaches east = −0.9 m when the centre is at −1.2 m.
        let forward = BodyVector::new(0.3, 0.0, 0.0);
        let pass = super::predict_pass(&flyby(), &forward, &TEMPLATE("s1"), None, 0.0, START);
        assert_pass(pass, 48.8, 50.6);
    }

    #[test]
    fn a_carried_spot_is_placed_from_its_owners_pose_and_moves_with_it() {
        let carried = SpotAnnouncement { transmitter_offset: Some(Enu::ZERO), ..TEMPLATE("s1") };
        // The owner hovers 10 m further east than when it announced: so does its spot.
        let hovering = OwnerMotion {
            time: START,
            position: Enu::new(10.0, 0.0, 55.0),
            velocity: Enu::new(0.1, 0.0, 0.0),
            placement_sigma_m: 0.0,
        };
        assert_pass(
            super::predict_pass(&flyby(), &BodyVector::default(), &carried, Some(&hovering), 0.0, START),
            59.1,
            60.9,
        );
        // Flying west at 1 m/s from east = 30 m: the gap of 80 m closes at 2 m/s, so the
        // centres meet at 40 s; the receiver is inside while the gap is within 0.9 m.
        let westward = OwnerMotion {
            time: START,
            position: Enu::new(30.0, 0.0, 55.0),
            velocity: Enu::new(-1.0, 0.0, 0.0),
            placement_sigma_m: 0.0,
        };
        let pass =
            super::predict_pass(&flyby(), &BodyVector::default(), &carried, Some(&westward), 0.0, START);
        let (entry, exit) = pass.map(|p| (p.entry.secs_since(START), p.exit.secs_since(START))).unwrap();
        assert!((entry - 39.55).abs() < 1e-5 && (exit - 40.45).abs() < 1e-5, "{entry} {exit}");
        // The same spot fixed in the frame stays where it was announced.
        assert_pass(
            super::predict_pass(
                &flyby(),
                &BodyVector::default(),
                &TEMPLATE("s1"),
                Some(&westward),
                0.0,
                START,
            ),
            49.1,
            50.9,
        );
    }

    #[test]
    fn a_spot_placed_from_plain_gnss_is_looked_for_around_its_footprint_and_carries_its_error() {
        let carried = SpotAnnouncement { transmitter_offset: Some(Enu::ZERO), ..TEMPLATE("s1") };
        // The owner's GNSS pose puts it 1.5 m north of where it hovers: the track at north = 5 m
        // then runs (e, −0.75, −0.75) m from the axis (0, 1, −1)/√2, 1.06 m > w = 0.9 m at best.
        let north = |placement_sigma_m| OwnerMotion {
            time: START,
            position: Enu::new(0.0, 1.5, 55.0),
            velocity: Enu::ZERO,
            placement_sigma_m,
        };
        let predict = |owner: &OwnerMotion, own_sigma_m| {
            super::predict_pass(&flyby(), &BodyVector::default(), &carried, Some(owner), own_sigma_m, START)
        };
        assert_eq!(predict(&north(0.0), 0.0), None, "on RTK the pose is believed: no pass");
        // 2 m (1σ) off: the footprint widened by m = 3σ = 6 m holds the track while e² + 1.125
        // ≤ 6.9², |e| ≤ 6.8180 m; shrunk by w / (w + m) = 0.9 / 6.9, the pass is 50 s ± 0.8893 s,
        // and σ is 2 m at the 13.8 m / 13.636 s the widened stay implies: 1.9762 s.
        let pass = predict(&north(2.0), 0.0).unwrap_or_else(|| panic!("no pass"));
        let (entry, exit) = (pass.entry.secs_since(START), pass.exit.secs_since(START));
        assert!((entry - 49.1107).abs() < 1e-4 && (exit - 50.8893).abs() < 1e-4, "{entry} {exit}");
        assert!((pass.placement_sigma_ns - 1_976_229_000).abs() < 100_000, "{}", pass.placement_sigma_ns);
        // Where the footprint itself is crossed, that is the pass: through the centre, σ is the
        // error over the speed, 2 m at 1 m/s. The same for this UAV's own GNSS error.
        let on_spot = OwnerMotion { position: Enu::new(0.0, 0.0, 55.0), ..north(2.0) };
        let pass = predict(&on_spot, 0.0);
        assert_eq!(pass.as_ref().map(|p| p.placement_sigma_ns), Some(2_000_000_000));
        assert_pass(pass, 49.1, 50.9);
        let pass = super::predict_pass(&flyby(), &BodyVector::default(), &TEMPLATE("s1"), None, 2.0, START);
        assert_eq!(pass.as_ref().map(|p| p.placement_sigma_ns), Some(2_000_000_000));
        assert_pass(pass, 49.1, 50.9);
        // Both errors add as variances: √(2² + 2²) m.
        let both = predict(&on_spot, 2.0).map(|p| p.placement_sigma_ns);
        assert_eq!(both, Some((8f64.sqrt() * 1e9).round() as i64));
    }

    #[test]
    fn a_hovering_owners_stale_pose_is_not_flown_on_by_its_velocity_noise() {
        // A swarm test on a loaded host had the visitor's latest pose of each ground owner 16 s
        // old. Its velocity, noise of the fix along the beam axis (0, 1, −1)/√2, over 16 s
        // moves the spot 1.36 m along the axis, beyond its 1 m half-depth: the pass left the
        // plan and its committed window was aborted. A hovering owner stays where it was.
        let carried = SpotAnnouncement { transmitter_offset: Some(Enu::ZERO), ..TEMPLATE("s1") };
        let stale = OwnerMotion {
            time: START,
            position: Enu::new(0.0, 0.0, 55.0),
            velocity: Enu::new(0.0, 0.06, -0.06),
            placement_sigma_m: 0.0,
        };
        let now = at(16.0);
        assert_pass(
            super::predict_pass(&flyby(), &BodyVector::default(), &carried, Some(&stale), 0.0, now),
            49.1,
            50.9,
        );
    }

    #[test]
    fn ranking_orders_by_entry_then_longer_dwell_and_skips_own_and_missed_spots() {
        // `early` is centred at east = −20 m: inside from 29.1 s to 30.9 s. `wide` (w = 1.9 m)
        // and `narrow` (w = 0.9 m) are centred at east = 0 and both become valid at 49.5 s, so
        // both are entered then; `wide` is left at 51.9 s, `narrow` at 50.9 s. `missed` is
        // centred 10 m north of the track, `own` belongs to the ranking UAV itself.
        let centre = |east| Enu::new(east, 5.0, 50.0);
        let origin = |east| Enu::new(east, 0.0, 55.0);
        let early =
            SpotAnnouncement { centre: centre(-20.0), beam_origin: origin(-20.0), ..TEMPLATE("early") };
        let wide = SpotAnnouncement { half_width_m: 1.9, valid_from: at(49.5), ..TEMPLATE("wide") };
        let narrow = SpotAnnouncement { valid_from: at(49.5), ..TEMPLATE("narrow") };
        let missed =
            SpotAnnouncement { centre: centre(0.0).add(&Enu::new(0.0, 10.0, 0.0)), ..TEMPLATE("missed") };
        let own = SpotAnnouncement { owner: uav("b"), ..TEMPLATE("own") };
        let spots = [narrow, missed, own, wide, early];
        let ranked = rank(&flyby(), &spots, &uav("b"), START);
        let names: Vec<&str> = ranked.iter().map(|p| p.spot.spot.as_str()).collect();
        assert_eq!(names, ["early", "wide", "narrow"]);
        assert_pass(ranked.first().cloned(), 29.1, 30.9);

        let plan = plan(uav("b"), START, &ranked, |_| (PlanStatus::Ranked, None));
        assert_eq!(plan.entries.len(), 3);
        assert_eq!(plan.validate(), Ok(()));
    }

    #[test]
    fn a_plan_holds_at_most_64_spots() {
        let spots: Vec<SpotAnnouncement> = (0..100).map(|i| TEMPLATE(&format!("s{i}"))).collect();
        let ranked = rank(&flyby(), &spots, &uav("b"), START);
        assert_eq!(ranked.len(), MAX_PLAN_ENTRIES);
        assert_eq!(plan(uav("b"), START, &ranked, |_| (PlanStatus::Ranked, None)).validate(), Ok(()));
    }

    #[test]
    fn the_book_keeps_the_latest_epoch_and_ignores_stale_copies() {
        let mut book = SpotBook::new();
        let epoch = |epoch| SpotAnnouncement { epoch, ..TEMPLATE("s1") };
        assert_eq!(book.handle_announcement(epoch(1), START), SpotUpdate::Added);
        assert_eq!(book.handle_announcement(epoch(1), START), SpotUpdate::Unchanged);
        assert_eq!(book.handle_announcement(epoch(3), START), SpotUpdate::Changed);
        assert_eq!(book.handle_announcement(epoch(2), START), SpotUpdate::Stale);
        assert_eq!(book.get(&TEMPLATE("s1").spot_ref()).map(|s| s.epoch), Some(3));
        assert_eq!(book.len(), 1);
    }

    #[test]
    fn a_withdrawn_spot_leaves_the_book_and_older_copies_cannot_bring_it_back() {
        let mut book = SpotBook::new();
        let epoch = |epoch| SpotAnnouncement { epoch, ..TEMPLATE("s1") };
        book.handle_announcement(epoch(1), START);
        let withdrawal = SpotAnnouncement { withdrawn: true, ..epoch(2) };
        assert_eq!(book.handle_announcement(withdrawal, START), SpotUpdate::Withdrawn);
        assert!(book.is_empty());
        assert_eq!(book.handle_announcement(epoch(1), START), SpotUpdate::Stale);
        assert_eq!(book.handle_announcement(epoch(2), START), SpotUpdate::Stale);
        assert_eq!(book.handle_announcement(epoch(3), START), SpotUpdate::Added);
    }

    #[test]
    fn expired_spots_leave_at_their_valid_until() {
        let mut book = SpotBook::new();
        let until = |id, s| SpotAnnouncement { valid_until: at(s), ..TEMPLATE(id) };
        assert_eq!(book.handle_announcement(until("gone", 5.0), at(6.0)), SpotUpdate::Expired);
        book.handle_announcement(until("soon", 10.0), START);
        book.handle_announcement(until("later", 20.0), START);
        assert_eq!(book.poll_timeout(), Some(at(10.0)));
        assert!(book.handle_timeout(at(9.0)).is_empty());
        let expired = book.handle_timeout(at(10.0));
        assert_eq!(expired.iter().map(|s| s.spot.as_str()).collect::<Vec<_>>(), ["soon"]);
        assert_eq!(book.poll_timeout(), Some(at(20.0)));
    }

    #[test]
    fn losing_an_owner_drops_all_its_spots_and_only_its() {
        let mut book = SpotBook::new();
        book.handle_announcement(TEMPLATE("s1"), START);
        book.handle_announcement(TEMPLATE("s2"), START);
        book.handle_announcement(SpotAnnouncement { owner: uav("c"), ..TEMPLATE("s1") }, START);
        book.handle_announcement(SpotAnnouncement { withdrawn: true, epoch: 5, ..TEMPLATE("s3") }, START);
        assert_eq!(book.handle_owner_lost(&uav("a")).len(), 2);
        assert_eq!(book.iter().map(|s| s.owner.as_str()).collect::<Vec<_>>(), ["c"]);
        // A restarted owner counts epochs from 0 again: its old withdrawal no longer applies.
        assert_eq!(book.handle_announcement(TEMPLATE("s3"), START), SpotUpdate::Added);
    }
}
