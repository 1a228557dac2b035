//! The planned route of this UAV on the common clock: where it will be, and when.
//!
//! A route is what the autopilot was told to fly: hover at the first waypoint until the start
//! time, fly each straight leg from rest to rest at the cruise speed (within the acceleration
//! limit, if one is given), then hover at the last waypoint for ever. Ranking
//! ([`crate::ranking`]) intersects the legs still ahead with the spots it knows, so the legs are
//! public with the exact inverse of their motion profile ([`Leg::time_at`]).
//!
//! Pure: no clock reads, `now` is an argument. Units: m, m/s, m/s², ENU; instants are
//! [`CommonTime`], spans inside the model are f64 seconds from the route start.

use serde::{Deserialize, Serialize};
use ultraspot_protocol::{CommonTime, Enu};

/// A route as written in `agent.toml` (`[route]`). Give either `waypoints` or `hover`.
///
/// ```toml
/// [route]
/// waypoints = [[-50, 5, 55], [50, 5, 55]]
/// speed_m_s = 1.0
/// accel_m_s2 = 0.5
/// start_unix_s = 1735689605.0
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RouteSpec {
    /// Waypoints flown in order, m, ENU `[east, north, up]`.
    pub waypoints: Vec<[f64; 3]>,
    /// Hover at this point for ever instead, m, ENU `[east, north, up]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hover: Option<[f64; 3]>,
    /// Cruise speed, m/s.
    pub speed_m_s: f64,
    /// Acceleration limit, m/s². Absent: the cruise speed is reached at once (the plan of a
    /// mission planner that ignores ramps).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accel_m_s2: Option<f64>,
    /// When the UAV leaves the first waypoint, Unix time in s on the common clock. Absent: when
    /// the agent starts (see [`Route::new`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_unix_s: Option<f64>,
}

impl Default for RouteSpec {
    fn default() -> Self {
        RouteSpec { waypoints: Vec::new(), hover: None, speed_m_s: 1.0, accel_m_s2: None, start_unix_s: None }
    }
}

/// A route that cannot be flown: (field, problem), the field relative to the route table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct InvalidRoute {
    pub field: &'static str,
    pub problem: &'static str,
}

impl RouteSpec {
    /// Checks what serde cannot: one of `waypoints` or `hover`, finite numbers, positive limits.
    pub fn check(&self) -> Result<(), InvalidRoute> {
        let fail = |field, problem| Err(InvalidRoute { field, problem });
        match (&self.hover, self.waypoints.is_empty()) {
            (None, true) => return fail("waypoints", "give `waypoints` or `hover`"),
            (Some(_), false) => return fail("hover", "give `waypoints` or `hover`, not both"),
            _ => {}
        }
        if self.waypoints.iter().chain(&self.hover).flatten().any(|c| !c.is_finite()) {
            let field = if self.hover.is_some() { "hover" } else { "waypoints" };
            return fail(field, "must be finite coordinates, m");
        }
        if !(self.speed_m_s > 0.0 && self.speed_m_s.is_finite()) {
            return fail("speed_m_s", "must be > 0 m/s");
        }
        if let Some(a) = self.accel_m_s2
            && !(a > 0.0 && a.is_finite())
        {
            return fail("accel_m_s2", "must be > 0 m/s²");
        }
        if let Some(t) = self.start_unix_s
            && !(t >= 0.0 && t.is_finite())
        {
            return fail("start_unix_s", "must be a Unix time ≥ 0 s");
        }
        Ok(())
    }

    fn points(&self) -> Vec<Enu> {
        self.hover.iter().chain(&self.waypoints).map(|&[e, n, u]| Enu::new(e, n, u)).collect()
    }
}

/// Where the route puts the UAV at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteState {
    /// m, ENU.
    pub position: Enu,
    /// m/s, ENU.
    pub velocity: Enu,
}

/// One straight leg, flown from rest to rest.
#[derive(Debug, Clone, PartialEq)]
pub struct Leg {
    from: Enu,
    to: Enu,
    /// Unit vector from `from` to `to` (east for a leg of zero length).
    direction: Enu,
    /// m.
    length_m: f64,
    /// When the leg starts, s after the route start.
    start_s: f64,
    /// s.
    duration_s: f64,
    /// Highest speed reached, m/s: the cruise speed, or less on a leg too short to reach it.
    peak_m_s: f64,
    /// m/s²; `None`: the speed jumps to `peak_m_s` at once.
    accel_m_s2: Option<f64>,
}

impl Leg {
    fn new(from: Enu, to: Enu, start_s: f64, speed_m_s: f64, accel_m_s2: Option<f64>) -> Leg {
        let delta = to.sub(&from);
        let length_m = delta.norm();
        let direction = if length_m > 0.0 { delta.scale(1.0 / length_m) } else { Enu::new(1.0, 0.0, 0.0) };
        // A leg too short to reach cruise speed accelerates for half its length, then brakes.
        let peak_m_s = accel_m_s2.map_or(speed_m_s, |a| speed_m_s.min((a * length_m).sqrt()));
        let ramp_s = accel_m_s2.map_or(0.0, |a| peak_m_s / a);
        let duration_s = if length_m > 0.0 { length_m / peak_m_s + ramp_s } else { 0.0 };
        Leg { from, to, direction, length_m, start_s, duration_s, peak_m_s, accel_m_s2 }
    }

    pub fn from(&self) -> Enu {
        self.from
    }

    pub fn to(&self) -> Enu {
        self.to
    }

    /// m.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Duration and length of the speed ramp at each end, s and m (0 without an acceleration limit).
    fn ramp(&self) -> (f64, f64) {
        match self.accel_m_s2 {
            Some(a) => (self.peak_m_s / a, self.peak_m_s * self.peak_m_s / (2.0 * a)),
            None => (0.0, 0.0),
        }
    }

    /// Distance flown (m), speed (m/s) and acceleration along the leg (m/s²) `tau` s into it.
    fn profile(&self, tau: f64) -> (f64, f64, f64) {
        let (ramp_t, ramp_m) = self.ramp();
        let a = self.accel_m_s2.unwrap_or(0.0);
        // At rest at both ends, also without an acceleration limit.
        if tau <= 0.0 {
            (0.0, 0.0, 0.0)
        } else if tau >= self.duration_s {
            (self.length_m, 0.0, 0.0)
        } else if tau < ramp_t {
            (0.5 * a * tau * tau, a * tau, a)
        } else if tau <= self.duration_s - ramp_t {
            (ramp_m + self.peak_m_s * (tau - ramp_t), self.peak_m_s, 0.0)
        } else {
            let left = self.duration_s - tau;
            (self.length_m - 0.5 * a * left * left, a * left, -a)
        }
    }

    /// Seconds after the leg start at which `distance_m` along it is reached: the inverse of
    /// the motion profile, exact on the ramps as on the cruise.
    fn tau_at(&self, distance_m: f64) -> f64 {
        let s = distance_m.clamp(0.0, self.length_m);
        let (ramp_t, ramp_m) = self.ramp();
        let a = self.accel_m_s2.unwrap_or(f64::INFINITY);
        if s < ramp_m {
            (2.0 * s / a).sqrt()
        } else if s <= self.length_m - ramp_m {
            ramp_t + (s - ramp_m) / self.peak_m_s
        } else {
            self.duration_s - (2.0 * (self.length_m - s) / a).sqrt()
        }
    }
}

/// Where the route is over one span of time: hovering at a point, or flying a leg.
#[derive(Debug, Clone, Copy)]
pub enum Piece<'a> {
    /// At `at` (m, ENU) from `from` to `until`; the first and last hovers reach back to the
    /// earliest and on to the latest representable instant.
    Hover {
        at: Enu,
        from: CommonTime,
        until: CommonTime,
    },
    Fly(&'a Leg),
}

/// Where a [`Flight`] is at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightState {
    /// m, ENU.
    pub position: Enu,
    /// m/s, ENU.
    pub velocity: Enu,
    /// m/s², ENU.
    pub acceleration: Enu,
    /// Unit vector along the leg being flown (the first one before the start, the last one
    /// after the end); `None` without legs.
    pub heading: Option<Enu>,
}

/// Straight legs through waypoints, flown one after the other from rest to rest: the one route
/// kinematics that the agent's plan ([`Route`]) and the simulated world share. Time is in
/// seconds on the flight's own axis; before the first leg it hovers at the first waypoint,
/// after the last at the last.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    first: Enu,
    legs: Vec<Leg>,
}

impl Flight {
    /// Through `points` (m, ENU; one point is a hover), the first leg starting at `start_s`, at
    /// the cruise `speed_m_s` within `accel_m_s2` (m/s²; `None`: the speed is reached at once).
    pub fn new(points: &[Enu], start_s: f64, speed_m_s: f64, accel_m_s2: Option<f64>) -> Flight {
        let mut leg_start_s = start_s;
        let legs = points
            .windows(2)
            .map(|pair| {
                let leg = Leg::new(pair[0], pair[1], leg_start_s, speed_m_s, accel_m_s2);
                leg_start_s += leg.duration_s;
                leg
            })
            .collect();
        Flight { first: points.first().copied().unwrap_or(Enu::ZERO), legs }
    }

    /// The legs in the order flown.
    pub fn legs(&self) -> &[Leg] {
        &self.legs
    }

    /// When the last leg ends, s (the start of the flight for a hover).
    pub fn end_s(&self) -> Option<f64> {
        self.legs.last().map(|l| l.start_s + l.duration_s)
    }

    /// Position, velocity, acceleration and heading at `t_s`.
    pub fn state(&self, t_s: f64) -> FlightState {
        // The last leg that has started, or the first one before the start.
        let index = self.legs.partition_point(|l| l.start_s <= t_s).saturating_sub(1);
        let Some(leg) = self.legs.get(index) else {
            let position = self.first;
            return FlightState { position, velocity: Enu::ZERO, acceleration: Enu::ZERO, heading: None };
        };
        let (distance_m, speed_m_s, accel_m_s2) = leg.profile(t_s - leg.start_s);
        let d = leg.direction;
        FlightState {
            position: leg.from.add(&d.scale(distance_m)),
            velocity: d.scale(speed_m_s),
            acceleration: d.scale(accel_m_s2),
            heading: Some(d),
        }
    }
}

/// A planned route, tied to the common clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// When the UAV leaves the first waypoint.
    start: CommonTime,
    /// The legs, in seconds from `start`.
    flight: Flight,
}

impl Route {
    /// The route of `spec`, starting at `spec.start_unix_s` or else at `default_start` (the
    /// instant the agent starts, for a route written without a start time).
    pub fn new(spec: &RouteSpec, default_start: CommonTime) -> Result<Route, InvalidRoute> {
        spec.check()?;
        let start = spec.start_unix_s.map_or(default_start, CommonTime::from_secs_f64);
        Ok(Route { start, flight: Flight::new(&spec.points(), 0.0, spec.speed_m_s, spec.accel_m_s2) })
    }

    /// When the UAV leaves the first waypoint.
    pub fn start(&self) -> CommonTime {
        self.start
    }

    /// When the UAV arrives at the last waypoint (the start, for a hover).
    pub fn end(&self) -> CommonTime {
        self.time(self.flight.end_s().unwrap_or(0.0))
    }

    /// Position and velocity the route plans for `t`.
    pub fn state(&self, t: CommonTime) -> RouteState {
        let state = self.flight.state(t.secs_since(self.start));
        RouteState { position: state.position, velocity: state.velocity }
    }

    /// The route still ahead at `now`: the planned position now, then every waypoint not yet
    /// reached, m, ENU.
    pub fn remaining(&self, now: CommonTime) -> Vec<Enu> {
        let t_s = now.secs_since(self.start);
        let ahead = self.flight.legs.iter().filter(|l| l.start_s + l.duration_s > t_s).map(|l| l.to);
        std::iter::once(self.state(now).position).chain(ahead).collect()
    }

    /// The common-clock instant `distance_m` metres into `leg` (a leg of this route).
    pub fn time_at(&self, leg: &Leg, distance_m: f64) -> CommonTime {
        self.time(leg.start_s + leg.tau_at(distance_m))
    }

    /// The whole route in time order: the hover before the start, each leg, the final hover.
    pub fn pieces(&self) -> Vec<Piece<'_>> {
        let (before, after) = (CommonTime(i64::MIN), CommonTime(i64::MAX));
        let first = self.flight.first;
        let Some(last) = self.flight.legs.last() else {
            return vec![Piece::Hover { at: first, from: before, until: after }];
        };
        let mut pieces = vec![Piece::Hover { at: first, from: before, until: self.start }];
        pieces.extend(self.flight.legs.iter().map(Piece::Fly));
        pieces.push(Piece::Hover { at: last.to, from: self.end(), until: after });
        pieces
    }

    fn time(&self, t_s: f64) -> CommonTime {
        self.start + (t_s * 1e9).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::time::NANOS_PER_SEC;

    use super::*;

    const START: CommonTime = CommonTime(1_000 * NANOS_PER_SEC);

    fn route(waypoints: &[[f64; 3]], speed_m_s: f64, accel_m_s2: Option<f64>) -> Route {
        let spec = RouteSpec { waypoints: waypoints.to_vec(), speed_m_s, accel_m_s2, ..RouteSpec::default() };
        Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"))
    }

    fn at(seconds: f64) -> CommonTime {
        START + (seconds * 1e9) as i64
    }

    #[track_caller]
    fn assert_near(actual: Enu, expected: Enu) {
        assert!(actual.distance(&expected) < 1e-9, "{actual:?}, expected {expected:?}");
    }

    #[test]
    fn constant_speed_legs_are_flown_one_after_the_other() {
        // 10 m east then 5 m north at 2 m/s: 5 s, then 2.5 s.
        let r = route(&[[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 5.0, 10.0]], 2.0, None);
        assert_near(r.state(at(-3.0)).position, Enu::new(0.0, 0.0, 10.0));
        assert_near(r.state(at(-3.0)).velocity, Enu::ZERO);
        assert_near(r.state(at(2.5)).position, Enu::new(5.0, 0.0, 10.0));
        assert_near(r.state(at(2.5)).velocity, Enu::new(2.0, 0.0, 0.0));
        assert_near(r.state(at(6.0)).position, Enu::new(10.0, 2.0, 10.0));
        assert_near(r.state(at(60.0)).position, Enu::new(10.0, 5.0, 10.0));
        assert_near(r.state(at(60.0)).velocity, Enu::ZERO);
        assert_eq!(r.end(), at(7.5));
    }

    #[test]
    fn an_acceleration_limit_ramps_each_leg_from_rest_to_rest() {
        // 100 m at 1 m/s with 0.5 m/s²: 2 s and 1 m of ramp at each end, 98 m of cruise, so
        // 102 s in all; at 1 s the UAV has flown ½·0.5·1² = 0.25 m at 0.5 m/s.
        let r = route(&[[-50.0, 5.0, 55.0], [50.0, 5.0, 55.0]], 1.0, Some(0.5));
        assert_eq!(r.end(), at(102.0));
        assert_near(r.state(at(1.0)).position, Enu::new(-49.75, 5.0, 55.0));
        assert_near(r.state(at(1.0)).velocity, Enu::new(0.5, 0.0, 0.0));
        assert_near(r.state(at(51.0)).position, Enu::new(0.0, 5.0, 55.0));
        assert_near(r.state(at(101.0)).position, Enu::new(49.75, 5.0, 55.0));
        let Piece::Fly(leg) = r.pieces()[1] else { panic!("the second piece is the leg") };
        for distance_m in [0.0, 0.25, 1.0, 49.1, 99.0, 99.75, 100.0] {
            let t = r.time_at(leg, distance_m);
            let flown = r.state(t).position.east + 50.0;
            assert!((flown - distance_m).abs() < 1e-6, "time_at({distance_m}) is {t}, flown {flown} m");
        }
    }

    #[test]
    fn a_short_leg_never_reaches_cruise_speed() {
        // 4 m with 1 m/s² and 10 m/s cruise: peak √(1·4) = 2 m/s after 2 s at the midpoint.
        let r = route(&[[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]], 10.0, Some(1.0));
        assert_eq!(r.end(), at(4.0));
        assert_near(r.state(at(2.0)).position, Enu::new(2.0, 0.0, 0.0));
        assert_near(r.state(at(2.0)).velocity, Enu::new(2.0, 0.0, 0.0));
    }

    #[test]
    fn remaining_route_starts_where_the_uav_is_now() {
        let r = route(&[[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 5.0, 10.0]], 2.0, None);
        assert_eq!(r.remaining(at(-1.0)).len(), 3);
        let ahead = r.remaining(at(6.0));
        assert_eq!(ahead.len(), 2);
        assert_near(ahead[0], Enu::new(10.0, 2.0, 10.0));
        assert_near(ahead[1], Enu::new(10.0, 5.0, 10.0));
        assert_eq!(r.remaining(at(100.0)).len(), 1);
    }

    #[test]
    fn a_hover_route_stays_put_for_ever() {
        let spec = RouteSpec { hover: Some([0.0, 0.0, 50.0]), ..RouteSpec::default() };
        let r = Route::new(&spec, START).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.end(), START);
        assert_near(r.state(at(1e6)).position, Enu::new(0.0, 0.0, 50.0));
        assert!(matches!(r.pieces()[..], [Piece::Hover { .. }]));
    }

    #[test]
    fn a_route_without_a_start_starts_at_the_default_and_one_with_a_start_keeps_it() {
        let mut spec = RouteSpec { waypoints: vec![[0.0; 3], [1.0, 0.0, 0.0]], ..RouteSpec::default() };
        assert_eq!(Route::new(&spec, START).map(|r| r.start()), Ok(START));
        spec.start_unix_s = Some(1_735_689_605.5);
        assert_eq!(Route::new(&spec, START).map(|r| r.start()), Ok(CommonTime(1_735_689_605_500_000_000)));
    }

    #[test]
    fn unflyable_routes_name_their_field() {
        let cases = [
            (RouteSpec::default(), "waypoints"),
            (RouteSpec { hover: Some([0.0; 3]), waypoints: vec![[0.0; 3]], ..RouteSpec::default() }, "hover"),
            (RouteSpec { waypoints: vec![[f64::NAN, 0.0, 0.0]], ..RouteSpec::default() }, "waypoints"),
            (RouteSpec { hover: Some([0.0; 3]), speed_m_s: 0.0, ..RouteSpec::default() }, "speed_m_s"),
            (
                RouteSpec { hover: Some([0.0; 3]), accel_m_s2: Some(-1.0), ..RouteSpec::default() },
                "accel_m_s2",
            ),
        ];
        for (spec, field) in cases {
            assert_eq!(spec.check().map_err(|e| e.field), Err(field), "{spec:?}");
        }
    }
}
