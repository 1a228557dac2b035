//! The true world: where every UAV is, how fast it moves and how it is tilted, at any instant.
//!
//! A UAV's motion is its route (straight legs flown rest to rest under a speed and an
//! acceleration limit) plus a wind-gust offset of a few decimetres. Its attitude is the
//! heading (along the leg, fixed, or spinning) tilted the way a multirotor must tilt to make
//! its acceleration. Each [`UavModel`] depends only on its own spec, its wind config and the
//! run seed, and [`UavModel::state`] is a pure function of time: separate agent processes
//! rebuild the same world, and a state costs one evaluation, whatever was asked before.

use nalgebra::UnitQuaternion;
use serde::Deserialize;
use ultraspot_protocol::{Enu, Quaternion, UavId};

use crate::noise::{SpectralProcess, stream};
use crate::scenario::{RouteSpec, Scenario, UavSpec};

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.806_65;

/// Wind gusts as a random offset of the UAV from its route (the position hold of a real
/// autopilot never quite cancels them). Horizontal axes are independent.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Standard deviation of the east and of the north offset, m.
    pub horizontal_rms_m: f64,
    /// Standard deviation of the vertical offset, m.
    pub vertical_rms_m: f64,
    /// Correlation time of the offset, s.
    pub correlation_time_s: f64,
    /// No gust component is faster than this, Hz (keeps the implied tilt small).
    pub max_frequency_hz: f64,
    /// Cosines summed per axis; more is closer to Gaussian.
    pub components: usize,
}

impl Default for WindConfig {
    fn default() -> Self {
        WindConfig {
            horizontal_rms_m: 0.15,
            vertical_rms_m: 0.05,
            correlation_time_s: 3.0,
            max_frequency_hz: 0.5,
            components: 16,
        }
    }
}

impl WindConfig {
    /// A calm: no offset at all (ground stations, the anechoic chamber).
    pub fn calm() -> Self {
        WindConfig { horizontal_rms_m: 0.0, vertical_rms_m: 0.0, ..WindConfig::default() }
    }

    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((f.to_owned(), p.to_owned()));
        if !(self.horizontal_rms_m >= 0.0 && self.horizontal_rms_m.is_finite()) {
            return bad("horizontal_rms_m", "must be ≥ 0 m");
        }
        if !(self.vertical_rms_m >= 0.0 && self.vertical_rms_m.is_finite()) {
            return bad("vertical_rms_m", "must be ≥ 0 m");
        }
        if !(self.correlation_time_s > 0.0 && self.correlation_time_s.is_finite()) {
            return bad("correlation_time_s", "must be > 0 s");
        }
        if !(self.max_frequency_hz > 0.0 && self.max_frequency_hz.is_finite()) {
            return bad("max_frequency_hz", "must be > 0 Hz");
        }
        Ok(())
    }
}

/// The true kinematic state of one UAV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UavState {
    /// Body centre, m, ENU.
    pub position: Enu,
    /// m/s, ENU.
    pub velocity: Enu,
    /// m/s², ENU.
    pub acceleration: Enu,
    /// Body (Forward-Left-Up) to ENU.
    pub attitude: Quaternion,
}

impl UavState {
    /// Where a point fixed to the body is, m, ENU.
    pub fn body_point(&self, offset: &ultraspot_protocol::BodyVector) -> Enu {
        self.position.add(&self.attitude.rotate(offset))
    }
}

/// One straight leg flown from rest to rest with a trapezoidal (or, if short, triangular)
/// speed profile.
#[derive(Debug, Clone)]
struct Leg {
    /// m, ENU.
    from: Enu,
    /// Unit vector along the leg.
    direction: Enu,
    /// m.
    length: f64,
    /// Scenario time at which the leg starts, s.
    start_s: f64,
    /// s.
    duration_s: f64,
    /// Highest speed reached, m/s.
    peak_speed: f64,
    /// m/s².
    accel: f64,
}

impl Leg {
    fn new(from: Enu, to: Enu, start_s: f64, speed: f64, accel: f64) -> Leg {
        let delta = to.sub(&from);
        let length = delta.norm();
        let direction = if length > 0.0 { delta.scale(1.0 / length) } else { Enu::new(1.0, 0.0, 0.0) };
        // A leg too short to reach cruise speed accelerates for half its length, then brakes.
        let peak_speed = speed.min((accel * length).sqrt());
        let duration_s = if length > 0.0 { length / peak_speed + peak_speed / accel } else { 0.0 };
        Leg { from, direction, length, start_s, duration_s, peak_speed, accel }
    }

    /// Distance flown along the leg (m), speed (m/s) and acceleration (m/s²) at `tau` s into it.
    fn profile(&self, tau: f64) -> (f64, f64, f64) {
        let ramp = self.peak_speed / self.accel;
        let tau = tau.clamp(0.0, self.duration_s);
        if tau < ramp {
            (0.5 * self.accel * tau * tau, self.accel * tau, self.accel)
        } else if tau <= self.duration_s - ramp {
            (0.5 * self.peak_speed * ramp + self.peak_speed * (tau - ramp), self.peak_speed, 0.0)
        } else {
            let left = self.duration_s - tau;
            (self.length - 0.5 * self.accel * left * left, self.accel * left, -self.accel)
        }
    }
}

/// A route: hover at the first waypoint until the start, fly the legs, hover at the last.
#[derive(Debug, Clone)]
pub struct Route {
    legs: Vec<Leg>,
    /// Used when there are no legs, m, ENU.
    hover: Enu,
}

impl Route {
    pub fn new(spec: &RouteSpec) -> Route {
        let points: Vec<Enu> = spec.waypoints.iter().map(|&[e, n, u]| Enu::new(e, n, u)).collect();
        let mut start_s = spec.start_s;
        let legs = points
            .windows(2)
            .map(|pair| {
                let leg = Leg::new(pair[0], pair[1], start_s, spec.speed_m_s, spec.accel_m_s2);
                start_s += leg.duration_s;
                leg
            })
            .collect();
        Route { legs, hover: points.first().copied().unwrap_or(Enu::ZERO) }
    }

    /// When the UAV arrives at its last waypoint, s.
    pub fn end_s(&self) -> f64 {
        self.legs.last().map_or(0.0, |l| l.start_s + l.duration_s)
    }

    /// Position (m), velocity (m/s), acceleration (m/s²), all ENU, and the leg direction.
    fn sample(&self, t_s: f64) -> (Enu, Enu, Enu, Option<Enu>) {
        // The last leg that has started, or the first one before the start.
        let index = self.legs.partition_point(|l| l.start_s <= t_s).saturating_sub(1);
        let Some(leg) = self.legs.get(index) else {
            return (self.hover, Enu::ZERO, Enu::ZERO, None);
        };
        let (s, v, a) = leg.profile(t_s - leg.start_s);
        let d = leg.direction;
        (leg.from.add(&d.scale(s)), d.scale(v), d.scale(a), Some(d))
    }
}

/// One UAV of the world.
#[derive(Debug, Clone)]
pub struct UavModel {
    pub id: UavId,
    pub route: Route,
    /// Gust offset per ENU axis.
    gust: [SpectralProcess; 3],
    /// Fixed heading, rad; `None`: along the leg.
    yaw_rad: Option<f64>,
    /// rad/s.
    yaw_rate_rad_s: f64,
}

impl UavModel {
    /// Built from its own spec, wind and the run seed only.
    pub fn new(spec: &UavSpec, wind: &WindConfig, seed: u64) -> UavModel {
        let mut rng = stream(seed, spec.id.as_str(), "wind");
        let mut axis = |rms| {
            SpectralProcess::new(
                &mut rng,
                rms,
                wind.correlation_time_s,
                wind.max_frequency_hz,
                wind.components,
            )
        };
        let gust = [axis(wind.horizontal_rms_m), axis(wind.horizontal_rms_m), axis(wind.vertical_rms_m)];
        UavModel {
            id: spec.id.clone(),
            route: Route::new(&spec.route),
            gust,
            yaw_rad: spec.yaw_deg.map(f64::to_radians),
            yaw_rate_rad_s: spec.yaw_rate_deg_s.to_radians(),
        }
    }

    /// The true state at scenario time `t_s` (s).
    pub fn state(&self, t_s: f64) -> UavState {
        let (route_p, route_v, route_a, leg) = self.route.sample(t_s);
        let [ge, gn, gu] = [0, 1, 2].map(|i| self.gust[i].eval(t_s));
        let position = route_p.add(&Enu::new(ge[0], gn[0], gu[0]));
        let velocity = route_v.add(&Enu::new(ge[1], gn[1], gu[1]));
        let acceleration = route_a.add(&Enu::new(ge[2], gn[2], gu[2]));
        let base_yaw = self.yaw_rad.or(leg.map(|d| d.north.atan2(d.east))).unwrap_or(0.0);
        let yaw = base_yaw + self.yaw_rate_rad_s * t_s;
        // A multirotor accelerates by tilting its thrust: nose down (positive pitch about the
        // left axis) to speed up forward, left side down (negative roll) to go left.
        let (sin_yaw, cos_yaw) = yaw.sin_cos();
        let forward = acceleration.east * cos_yaw + acceleration.north * sin_yaw;
        let left = -acceleration.east * sin_yaw + acceleration.north * cos_yaw;
        let q = UnitQuaternion::from_euler_angles(
            -(left / GRAVITY_M_S2).atan(),
            (forward / GRAVITY_M_S2).atan(),
            yaw,
        );
        let attitude = Quaternion { w: q.w, x: q.i, y: q.j, z: q.k };
        UavState { position, velocity, acceleration, attitude }
    }
}

/// Every UAV of a scenario.
#[derive(Debug, Clone)]
pub struct World {
    pub uavs: Vec<UavModel>,
}

impl World {
    pub fn new(scenario: &Scenario, seed: u64) -> World {
        let uavs = scenario
            .uavs
            .iter()
            .map(|u| UavModel::new(u, u.wind.as_ref().unwrap_or(&scenario.wind), seed))
            .collect();
        World { uavs }
    }

    /// Index of a UAV in [`World::uavs`] (the order of the scenario file).
    pub fn index(&self, id: &UavId) -> Option<usize> {
        self.uavs.iter().position(|u| &u.id == id)
    }

    /// The true state of UAV `uav` (an index) at scenario time `t_s` (s).
    pub fn state(&self, uav: usize, t_s: f64) -> UavState {
        self.uavs[uav].state(t_s)
    }

    /// When the last route ends, s.
    pub fn routes_end_s(&self) -> f64 {
        self.uavs.iter().map(|u| u.route.end_s()).fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(speed: f64) -> RouteSpec {
        RouteSpec {
            waypoints: vec![[-50.0, 5.0, 5.0], [50.0, 5.0, 5.0]],
            start_s: 0.0,
            speed_m_s: speed,
            accel_m_s2: 0.5,
        }
    }

    #[test]
    fn a_leg_ramps_up_cruises_and_stops_within_its_limits() {
        // 100 m at 1 m/s with 0.5 m/s²: 2 s and 1 m of ramp at each end, 98 s of cruise: 102 s.
        let route = Route::new(&straight(1.0));
        assert!((route.end_s() - 102.0).abs() < 1e-9);
        let (p, v, a, _) = route.sample(1.0);
        assert!(
            (p.east - (-50.0 + 0.25)).abs() < 1e-9
                && (v.east - 0.5).abs() < 1e-9
                && (a.east - 0.5).abs() < 1e-9
        );
        let (p, v, _, _) = route.sample(51.0);
        assert!((p.east - 0.0).abs() < 1e-9 && (v.east - 1.0).abs() < 1e-9);
        let (p, v, _, _) = route.sample(200.0);
        assert!((p.east - 50.0).abs() < 1e-9 && v.norm() == 0.0);
    }

    #[test]
    fn a_short_leg_never_reaches_cruise_speed() {
        // 2 m with 0.5 m/s²: peak √(0.5·2) = 1 m/s although 5 m/s is allowed; 4 s in all.
        let spec = RouteSpec {
            waypoints: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            start_s: 0.0,
            speed_m_s: 5.0,
            accel_m_s2: 0.5,
        };
        let route = Route::new(&spec);
        assert!((route.end_s() - 4.0).abs() < 1e-9);
        assert!((route.sample(2.0).1.east - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_uav_faces_along_its_leg_and_tilts_to_accelerate() {
        let spec = UavSpec {
            id: UavId::new("b").unwrap(),
            route: straight(1.0),
            yaw_deg: None,
            yaw_rate_deg_s: 0.0,
            wind: None,
            master: None,
            receiver: Default::default(),
            devices: vec![],
        };
        let uav = UavModel::new(&spec, &WindConfig::calm(), 1);
        let speeding_up = uav.state(1.0);
        assert!(speeding_up.attitude.yaw().abs() < 1e-12);
        // Thrust (body up) leans forward (east) by atan(0.5 / g).
        let thrust = speeding_up.attitude.rotate(&ultraspot_protocol::BodyVector::new(0.0, 0.0, 1.0));
        assert!((thrust.east.atan2(thrust.up) - (0.5 / GRAVITY_M_S2).atan()).abs() < 1e-12, "{thrust:?}");
    }
}
