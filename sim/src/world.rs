//! The true world: where every UAV is, how fast it moves and how it is tilted, at any instant.
//!
//! A UAV's motion is its route (the agent's own [`Flight`]: straight legs flown rest to rest
//! under a speed and an acceleration limit) plus a wind-gust offset of a few decimetres. Its attitude is the
//! heading (along the leg, fixed, or spinning) tilted the way a multirotor must tilt to make
//! its acceleration. Each [`UavModel`] depends only on its own spec, its wind config and the
//! run seed, and [`UavModel::state`] is a pure function of time: separate agent processes
//! rebuild the same world, and a state costs one evaluation, whatever was asked before.

use nalgebra::UnitQuaternion;
use ultraspot_coordination::route::Flight;
use ultraspot_protocol::{Enu, Quaternion, UavId};

pub use crate::config::WindConfig;
use crate::noise::{SpectralProcess, stream};
use crate::scenario::{RouteSpec, Scenario, UavSpec};

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.806_65;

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
    /// Gust offset per ENU axis, at the wind's reference altitude.
    gust: [SpectralProcess; 3],
    /// Its wind, for the growth of the gusts with height ([`WindConfig::shear_factor`]).
    wind: WindConfig,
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
            wind: wind.clone(),
            yaw_rad: spec.yaw_deg.map(f64::to_radians),
            yaw_rate_rad_s: spec.yaw_rate_deg_s.to_radians(),
        }
    }

    /// The true state at scenario time `t_s` (s).
    pub fn state(&self, t_s: f64) -> UavState {
        let planned = self.route.state(t_s);
        // The offset scales with the height of the route: a UAV climbing slowly, the change of
        // scale adds no velocity worth modelling.
        let shear = self.wind.shear_factor(planned.position.up);
        let [ge, gn, gu] = [0, 1, 2].map(|i| self.gust[i].eval(t_s).map(|v| v * shear));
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
    /// The world of a scenario: [`World::of_uavs`] with its UAVs and its `[wind]`.
    pub fn new(scenario: &Scenario, seed: u64) -> World {
        World::of_uavs(&scenario.uavs, &scenario.wind, seed)
    }

    /// The UAVs `uavs`, in that order; `wind` blows on every one without its own `wind`.
    pub fn of_uavs(uavs: &[UavSpec], wind: &WindConfig, seed: u64) -> World {
        let uavs = uavs.iter().map(|u| UavModel::new(u, u.wind.as_ref().unwrap_or(wind), seed)).collect();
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

    /// A UAV flying `waypoints` from `start_s` at `speed` m/s (0.5 m/s² ramps), heading along
    /// its leg, under the world's default wind.
    fn uav(id: &str, waypoints: &[[f64; 3]], start_s: f64, speed: f64) -> UavSpec {
        UavSpec {
            id: UavId::new(id).unwrap(),
            route: RouteSpec { waypoints: waypoints.to_vec(), start_s, speed_m_s: speed, accel_m_s2: 0.5 },
            yaw_deg: None,
            yaw_rate_deg_s: 0.0,
            wind: None,
            master: None,
            receiver: Default::default(),
            devices: vec![],
        }
    }

    /// The angle between the thrust (body up) and the vertical, rad.
    fn tilt_rad(state: &UavState) -> f64 {
        let thrust = state.attitude.rotate(&ultraspot_protocol::BodyVector::new(0.0, 0.0, 1.0));
        thrust.east.hypot(thrust.north).atan2(thrust.up)
    }

    fn assert_near(actual: Enu, expected: Enu, tolerance: f64) {
        assert!(actual.distance(&expected) < tolerance, "{actual:?} is not {expected:?}");
    }

    #[test]
    fn on_a_straight_leg_a_uav_is_where_its_speed_has_taken_it() {
        // 100 m east at 2 m/s from t = 10 s: 4 s of ramp cover 4 m, so at t = 34 s it has
        // cruised 20 s more, 40 m, and is at east = −50 + 4 + 40 = −6 m. The leg takes
        // 4 + 92/2 + 4 = 54 s and ends at 64 s; a hover ends when it starts, at 0 s.
        let world = World::of_uavs(
            &[uav("a", &[[-50.0, 5.0, 5.0], [50.0, 5.0, 5.0]], 10.0, 2.0), uav("b", &[[0.0; 3]], 0.0, 1.0)],
            &WindConfig::calm(),
            1,
        );
        let waiting = world.state(0, 5.0);
        assert_near(waiting.position, Enu::new(-50.0, 5.0, 5.0), 1e-12);
        assert_eq!(waiting.velocity.norm(), 0.0);
        let cruising = world.state(0, 34.0);
        assert_near(cruising.position, Enu::new(-6.0, 5.0, 5.0), 1e-9);
        assert_near(cruising.velocity, Enu::new(2.0, 0.0, 0.0), 1e-12);
        assert_near(world.state(0, 64.0).position, Enu::new(50.0, 5.0, 5.0), 1e-9);
        assert_near(world.state(0, 300.0).position, Enu::new(50.0, 5.0, 5.0), 1e-9);
        assert!((world.routes_end_s() - 64.0).abs() < 1e-9, "{}", world.routes_end_s());
        assert_eq!(world.index(&UavId::new("b").unwrap()), Some(1));
        assert_eq!(world.index(&UavId::new("c").unwrap()), None);
    }

    #[test]
    fn a_hovering_uav_stays_put_and_level_in_a_calm() {
        let world = World::of_uavs(&[uav("g", &[[3.0, -4.0, 20.0]], 0.0, 1.0)], &WindConfig::calm(), 1);
        for t in [0.0, 12.5, 1000.0] {
            let s = world.state(0, t);
            assert_eq!(s.position, Enu::new(3.0, -4.0, 20.0), "at {t} s");
            assert_eq!((s.velocity.norm(), s.acceleration.norm()), (0.0, 0.0), "at {t} s");
            assert_eq!(tilt_rad(&s), 0.0, "at {t} s");
            assert_eq!(s.attitude.yaw(), 0.0, "a hover without a heading faces east");
        }
    }

    #[test]
    fn the_wind_pushes_harder_higher_up() {
        // The same gusts (same UAV, same seed) at the reference 50 m, at 100 m and at the
        // ground: offsets scale by (z / 50)^(2/7), 1.219 at 100 m; no shear, no change.
        let wind = WindConfig::default();
        assert!((wind.shear_factor(100.0) - 2f64.powf(2.0 / 7.0)).abs() < 1e-12);
        assert!((wind.shear_factor(100.0) - 1.219).abs() < 1e-3 && wind.shear_factor(50.0) == 1.0);
        let at = |up: f64, wind: &WindConfig| {
            let spec = uav("g", &[[3.0, -4.0, up]], 0.0, 1.0);
            let model = UavModel::new(&spec, wind, 9);
            (0..200).map(|k| model.state(f64::from(k) * 0.5).position.east - 3.0).collect::<Vec<f64>>()
        };
        let (low, high) = (at(50.0, &wind), at(100.0, &wind));
        for (l, h) in low.iter().zip(&high) {
            assert!((h - l * wind.shear_factor(100.0)).abs() < 1e-9, "{h} m at 100 m, {l} m at 50 m");
        }
        assert!(low.iter().any(|l| l.abs() > 0.05), "the gusts blow: {low:?}");
        let flat = WindConfig { shear_exponent: 0.0, ..wind };
        assert_eq!(at(100.0, &flat), low, "without shear the offset is the same at every height");
    }

    #[test]
    fn without_wind_a_cruising_uav_is_level_and_wind_tilts_it() {
        // At cruise the route does not accelerate, so only gusts can tilt the thrust.
        let spec = uav("b", &[[-50.0, 5.0, 5.0], [50.0, 5.0, 5.0]], 0.0, 1.0);
        let calm = UavModel::new(&spec, &WindConfig::calm(), 4);
        let windy = UavModel::new(&spec, &WindConfig::default(), 4);
        let times: Vec<f64> = (0..200).map(|k| 10.0 + 0.4 * k as f64).collect();
        for &t in &times {
            assert!(tilt_rad(&calm.state(t)) < 1e-15, "calm tilt {} rad at {t} s", tilt_rad(&calm.state(t)));
            assert_eq!(calm.state(t).position.north, 5.0, "a calm keeps the UAV on its route");
        }
        let max_tilt = times.iter().map(|&t| tilt_rad(&windy.state(t))).fold(0.0, f64::max);
        // Gusts of 0.15 m rms below 0.5 Hz accelerate by a few tenths of a m/s² at most: a
        // tilt of a few degrees, non-zero yet well under 10°.
        assert!(max_tilt > 1e-3 && max_tilt < 10f64.to_radians(), "max tilt {max_tilt} rad");
    }

    #[test]
    fn a_fixed_heading_and_a_turn_rate_set_the_yaw() {
        // The turntable: 90° at t = 0, turning at 10 °/s, faces 120° at t = 3 s.
        let spec = UavSpec { yaw_deg: Some(90.0), yaw_rate_deg_s: 10.0, ..uav("t", &[[0.0; 3]], 0.0, 1.0) };
        let turntable = UavModel::new(&spec, &WindConfig::calm(), 1);
        assert!((turntable.state(0.0).attitude.yaw() - 90f64.to_radians()).abs() < 1e-12);
        assert!((turntable.state(3.0).attitude.yaw() - 120f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn the_same_seed_gives_the_same_world_and_another_seed_another() {
        let uavs = [
            uav("a", &[[0.0, 0.0, 50.0]], 0.0, 1.0),
            uav("b", &[[-50.0, 5.0, 55.0], [50.0, 5.0, 55.0]], 0.0, 1.0),
        ];
        let wind = WindConfig::default();
        let (first, again, other) = (
            World::of_uavs(&uavs, &wind, 7),
            World::of_uavs(&uavs, &wind, 7),
            World::of_uavs(&uavs, &wind, 8),
        );
        for (i, t) in [(0, 0.0), (0, 3.3), (1, 3.3), (1, 40.0)] {
            assert_eq!(first.state(i, t), again.state(i, t), "UAV {i} at {t} s");
            assert_ne!(first.state(i, t).position, other.state(i, t).position, "UAV {i} at {t} s");
        }
    }

    #[test]
    fn a_uav_with_its_own_wind_ignores_the_default_one() {
        // A ground station (`wind` calm) under a windy sky holds its point exactly; a UAV
        // without its own table drifts in the default gusts.
        let station = UavSpec { wind: Some(WindConfig::calm()), ..uav("g", &[[0.0, 0.0, 1.0]], 0.0, 1.0) };
        let world =
            World::of_uavs(&[station, uav("h", &[[0.0, 0.0, 1.0]], 0.0, 1.0)], &WindConfig::default(), 2);
        assert_eq!(world.state(0, 17.0).position, Enu::new(0.0, 0.0, 1.0));
        assert!(world.state(1, 17.0).position.distance(&Enu::new(0.0, 0.0, 1.0)) > 1e-4);
    }
}
