//! The true world: where every UAV is, how fast it moves and how it is tilted, at any instant.
//!
//! A UAV's motion is its route (the agent's own [`Flight`]: straight legs flown rest to rest
//! under a speed and an acceleration limit) plus a wind-gust offset of a few decimetres. Its attitude is the
//! heading (along the leg, fixed, or spinning) tilted the way a multirotor must tilt to make
//! its acceleration. Each [`UavModel`] depends only on its own spec, its wind config and the
//! run seed, and [`UavModel::state`] is a pure function of time: separate agent processes
//! rebuild the same world, and a state costs one evaluation, whatever was asked before.

use nalgebra::UnitQuaternion;
use serde::Deserialize;
use ultraspot_coordination::route::Flight;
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

/// One UAV of the world.
#[derive(Debug, Clone)]
pub struct UavModel {
    pub id: UavId,
    /// Its route, the agent's own kinematics ([`Flight`]) on scenario seconds.
    pub route: Flight,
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
            route: flight(&spec.route),
            gust,
            yaw_rad: spec.yaw_deg.map(f64::to_radians),
            yaw_rate_rad_s: spec.yaw_rate_deg_s.to_radians(),
        }
    }

    /// The true state at scenario time `t_s` (s).
    pub fn state(&self, t_s: f64) -> UavState {
        let planned = self.route.state(t_s);
        let [ge, gn, gu] = [0, 1, 2].map(|i| self.gust[i].eval(t_s));
        let position = planned.position.add(&Enu::new(ge[0], gn[0], gu[0]));
        let velocity = planned.velocity.add(&Enu::new(ge[1], gn[1], gu[1]));
        let acceleration = planned.acceleration.add(&Enu::new(ge[2], gn[2], gu[2]));
        let base_yaw = self.yaw_rad.or(planned.heading.map(|d| d.north.atan2(d.east))).unwrap_or(0.0);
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
        self.uavs.iter().filter_map(|u| u.route.end_s()).fold(0.0, f64::max)
    }
}

/// The flight of a scenario route: its waypoints from `start_s`, rest to rest.
pub fn flight(spec: &RouteSpec) -> Flight {
    let points: Vec<Enu> = spec.waypoints.iter().map(|&[e, n, u]| Enu::new(e, n, u)).collect();
    Flight::new(&points, spec.start_s, spec.speed_m_s, Some(spec.accel_m_s2))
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
        let route = flight(&straight(1.0));
        assert!((route.end_s().unwrap() - 102.0).abs() < 1e-9);
        let s = route.state(1.0);
        assert!(
            (s.position.east - (-50.0 + 0.25)).abs() < 1e-9
                && (s.velocity.east - 0.5).abs() < 1e-9
                && (s.acceleration.east - 0.5).abs() < 1e-9
        );
        let s = route.state(51.0);
        assert!((s.position.east - 0.0).abs() < 1e-9 && (s.velocity.east - 1.0).abs() < 1e-9);
        // Braking on the last ramp, then at rest: no thrust tilt while hovering at the end.
        assert!((route.state(101.0).acceleration.east + 0.5).abs() < 1e-9);
        let s = route.state(200.0);
        assert!((s.position.east - 50.0).abs() < 1e-9 && s.velocity.norm() == 0.0);
        assert_eq!(s.acceleration.norm(), 0.0);
        assert_eq!(route.state(-5.0).acceleration.norm(), 0.0, "at rest before the start too");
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
        let route = flight(&spec);
        assert!((route.end_s().unwrap() - 4.0).abs() < 1e-9);
        assert!((route.state(2.0).velocity.east - 1.0).abs() < 1e-9);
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
