//! From the autopilot's frames to the swarm's and back.
//!
//! MAVLink positions are North-East-Down (local) or WGS-84 degrees × 10⁷ with millimetre
//! altitudes (global); attitudes rotate Forward-Right-Down body vectors into NED. The swarm
//! speaks East-North-Up positions in metres from a geodetic origin and Forward-Left-Up bodies
//! (see `ultraspot_protocol::geo`). Everything here is a pure function of numbers.

use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, GLOBAL_POSITION_INT_DATA, GpsFixType, LOCAL_POSITION_NED_DATA, MavFrame,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use ultraspot_protocol::{Enu, FixKind, Geodetic, Guidance, Pose, Quaternion};

/// A NED vector (north, east, down) as ENU.
pub fn ned_to_enu(north: f64, east: f64, down: f64) -> Enu {
    Enu::new(east, north, -down)
}

/// Hamilton product a ⊗ b: the rotation b, then a.
fn compose(a: &Quaternion, b: &Quaternion) -> Quaternion {
    Quaternion {
        w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
    }
}

/// An FRD-body-to-NED attitude (MAVLink's `q1..q4` = w, x, y, z) as FLU-body-to-ENU.
///
/// q_ENU←FLU = q_ENU←NED ⊗ q_NED←FRD ⊗ q_FRD←FLU, where NED → ENU swaps the horizontal axes
/// and flips up (half a turn about (1, 1, 0)/√2) and FLU → FRD is half a turn about forward.
/// The result is normalised (autopilots send `f32`) with w ≥ 0.
pub fn attitude_to_enu(ned: &Quaternion) -> Quaternion {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let enu_from_ned = Quaternion { w: 0.0, x: h, y: h, z: 0.0 };
    let frd_from_flu = Quaternion { w: 0.0, x: 1.0, y: 0.0, z: 0.0 };
    let q = compose(&compose(&enu_from_ned, ned), &frd_from_flu);
    let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
    let n = q.norm() * sign;
    Quaternion { w: q.w / n, x: q.x / n, y: q.y / n, z: q.z / n }
}

/// A heading, rad counter-clockwise from east (ENU yaw), as a MAVLink yaw, rad clockwise
/// from north, in (−π, π].
pub fn yaw_enu_to_ned(yaw_enu_rad: f64) -> f64 {
    let yaw = std::f64::consts::FRAC_PI_2 - yaw_enu_rad;
    let wrapped = yaw.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI { wrapped - std::f64::consts::TAU } else { wrapped }
}

/// What the swarm calls a fix of this kind. Only an RTK *fixed* solution is centimetre-level;
/// an RTK float one is decimetres to a metre off, no better than the estimators' GNSS case.
pub fn fix_kind(fix: GpsFixType) -> FixKind {
    match fix {
        GpsFixType::GPS_FIX_TYPE_RTK_FIXED => FixKind::Rtk,
        GpsFixType::GPS_FIX_TYPE_2D_FIX
        | GpsFixType::GPS_FIX_TYPE_3D_FIX
        | GpsFixType::GPS_FIX_TYPE_DGPS
        | GpsFixType::GPS_FIX_TYPE_RTK_FLOAT
        | GpsFixType::GPS_FIX_TYPE_STATIC
        | GpsFixType::GPS_FIX_TYPE_PPP => FixKind::Gnss,
        GpsFixType::GPS_FIX_TYPE_NO_GPS | GpsFixType::GPS_FIX_TYPE_NO_FIX => FixKind::None,
    }
}

/// The geodetic point of a GLOBAL_POSITION_INT (altitude above mean sea level).
pub fn global_geodetic(m: &GLOBAL_POSITION_INT_DATA) -> Geodetic {
    Geodetic::new(f64::from(m.lat) * 1e-7, f64::from(m.lon) * 1e-7, f64::from(m.alt) * 1e-3)
}

/// Position, m, ENU from `origin`, and velocity, m/s, ENU, of a GLOBAL_POSITION_INT
/// (velocities in cm/s NED).
pub fn global_position(m: &GLOBAL_POSITION_INT_DATA, origin: &Geodetic) -> (Enu, Enu) {
    let cm = |v: i16| f64::from(v) * 0.01;
    (global_geodetic(m).to_enu(origin), ned_to_enu(cm(m.vx), cm(m.vy), cm(m.vz)))
}

/// Position, m, and velocity, m/s, ENU, of a LOCAL_POSITION_NED whose origin sits at
/// `local_origin` in the swarm's frame.
pub fn local_position(m: &LOCAL_POSITION_NED_DATA, local_origin: &Enu) -> (Enu, Enu) {
    let f = f64::from;
    (local_origin.add(&ned_to_enu(f(m.x), f(m.y), f(m.z))), ned_to_enu(f(m.vx), f(m.vy), f(m.vz)))
}

/// The attitude of an ATTITUDE_QUATERNION, FLU to ENU; `None` for a quaternion that is not one.
pub fn attitude(m: &ATTITUDE_QUATERNION_DATA) -> Option<Quaternion> {
    let q = Quaternion { w: f64::from(m.q1), x: f64::from(m.q2), y: f64::from(m.q3), z: f64::from(m.q4) };
    let n = q.norm();
    (n.is_finite() && (n - 1.0).abs() < 0.01).then(|| attitude_to_enu(&q))
}

/// Ground speed below which the track has no direction, m/s; the body heading stands in.
const TRACK_SPEED_MIN_M_S: f64 = 0.2;

/// The velocity-and-yaw setpoint that carries out `guidance` from `pose`, in the autopilot's
/// local NED frame: fly the current track (or heading, when hovering) at the approach speed,
/// level, and turn the body by the heading correction. An abort is a zero-velocity hold at the
/// current heading. `time_boot_ms` stamps it on the autopilot's clock.
pub fn setpoint(
    guidance: &Guidance,
    pose: &Pose,
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
    let yaw = pose.orientation.yaw();
    let horizontal = Enu::new(pose.velocity.east, pose.velocity.north, 0.0);
    let track = if horizontal.norm() >= TRACK_SPEED_MIN_M_S {
        horizontal.scale(1.0 / horizontal.norm())
    } else {
        Enu::new(yaw.cos(), yaw.sin(), 0.0)
    };
    let (velocity, yaw_target) = if guidance.abort {
        (Enu::ZERO, yaw)
    } else {
        (track.scale(guidance.approach_speed_m_s), yaw + guidance.heading_correction_rad)
    };
    let ignore = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: 0.0,
        y: 0.0,
        z: 0.0,
        vx: velocity.north as f32,
        vy: velocity.east as f32,
        vz: -velocity.up as f32,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: yaw_enu_to_ned(yaw_target) as f32,
        yaw_rate: 0.0,
        type_mask: ignore,
        target_system,
        target_component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    use ultraspot_protocol::{BodyVector, CommonTime, SpotId, SpotRef, UavId};

    use super::*;

    #[track_caller]
    fn assert_close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    #[track_caller]
    fn assert_enu(a: Enu, b: Enu) {
        assert!(a.distance(&b) < 1e-9, "{a:?} vs {b:?}");
    }

    fn ned_yaw(yaw_rad: f64) -> Quaternion {
        Quaternion { w: (yaw_rad / 2.0).cos(), x: 0.0, y: 0.0, z: (yaw_rad / 2.0).sin() }
    }

    #[test]
    fn ned_vectors_swap_their_horizontal_axes_and_flip_down() {
        assert_enu(ned_to_enu(1.0, 2.0, 3.0), Enu::new(2.0, 1.0, -3.0));
    }

    #[test]
    fn a_level_body_facing_north_in_ned_faces_north_in_enu() {
        // NED yaw 0 is north; ENU yaw of north is +90°.
        let q = attitude_to_enu(&Quaternion::IDENTITY);
        assert_close(q.yaw(), FRAC_PI_2, 1e-12);
        assert_enu(q.rotate(&BodyVector::new(1.0, 0.0, 0.0)), Enu::new(0.0, 1.0, 0.0));
        assert_enu(q.rotate(&BodyVector::new(0.0, 1.0, 0.0)), Enu::new(-1.0, 0.0, 0.0));
        assert_enu(q.rotate(&BodyVector::new(0.0, 0.0, 1.0)), Enu::new(0.0, 0.0, 1.0));
    }

    #[test]
    fn a_clockwise_ned_yaw_is_a_counter_clockwise_complement_in_enu() {
        // NED yaw 90° faces east: ENU yaw 0, the identity.
        let q = attitude_to_enu(&ned_yaw(FRAC_PI_2));
        assert_close(q.w, 1.0, 1e-12);
        // NED yaw 135° (south-east) is ENU yaw −45°.
        assert_close(attitude_to_enu(&ned_yaw(3.0 * FRAC_PI_4)).yaw(), -FRAC_PI_4, 1e-12);
    }

    #[test]
    fn a_nose_up_pitch_keeps_its_sense() {
        // NED pitch +10° about the body's right axis raises the nose; the forward axis of the
        // ENU body, facing north, must point up by 10°.
        let p = 10f64.to_radians();
        let q = Quaternion { w: (p / 2.0).cos(), x: 0.0, y: (p / 2.0).sin(), z: 0.0 };
        let forward = attitude_to_enu(&q).rotate(&BodyVector::new(1.0, 0.0, 0.0));
        assert_enu(forward, Enu::new(0.0, p.cos(), p.sin()));
    }

    #[test]
    fn yaw_goes_back_to_ned_in_its_interval() {
        assert_close(yaw_enu_to_ned(0.0), FRAC_PI_2, 1e-12);
        assert_close(yaw_enu_to_ned(FRAC_PI_2), 0.0, 1e-12);
        assert_close(yaw_enu_to_ned(-FRAC_PI_2), PI, 1e-12);
        assert_close(yaw_enu_to_ned(PI), -FRAC_PI_2, 1e-12);
    }

    #[test]
    fn global_positions_are_metres_east_north_up_of_the_origin() {
        let origin = Geodetic::new(35.0, 139.0, 100.0);
        // 1e-5° of latitude is R·π/180·1e-5 = 1.111951 m; of longitude at 35°, × cos 35°.
        let m = GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 0,
            lat: 350_000_100,
            lon: 1_390_000_100,
            alt: 105_250,
            relative_alt: 0,
            vx: 150,
            vy: -20,
            vz: 10,
            hdg: 0,
        };
        let (p, v) = global_position(&m, &origin);
        assert_close(p.north, 1.111951, 1e-6);
        assert_close(p.east, 1.111951 * 35f64.to_radians().cos(), 1e-6);
        assert_close(p.up, 5.25, 1e-9);
        assert_enu(v, Enu::new(-0.2, 1.5, -0.1));
    }

    #[test]
    fn local_positions_are_offset_by_the_local_origin() {
        let m =
            LOCAL_POSITION_NED_DATA { time_boot_ms: 0, x: 3.0, y: 4.0, z: -10.0, vx: 1.0, vy: 0.0, vz: 0.5 };
        let (p, v) = local_position(&m, &Enu::new(100.0, 0.0, 2.0));
        assert_enu(p, Enu::new(104.0, 3.0, 12.0));
        assert_enu(v, Enu::new(0.0, 1.0, -0.5));
    }

    #[test]
    fn only_rtk_fixed_counts_as_rtk() {
        assert_eq!(fix_kind(GpsFixType::GPS_FIX_TYPE_RTK_FIXED), FixKind::Rtk);
        assert_eq!(fix_kind(GpsFixType::GPS_FIX_TYPE_RTK_FLOAT), FixKind::Gnss);
        assert_eq!(fix_kind(GpsFixType::GPS_FIX_TYPE_3D_FIX), FixKind::Gnss);
        assert_eq!(fix_kind(GpsFixType::GPS_FIX_TYPE_NO_FIX), FixKind::None);
    }

    fn guidance(speed: f64, correction: f64, abort: bool) -> Guidance {
        Guidance {
            uav: UavId::new("b").unwrap(),
            spot: SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() },
            time: CommonTime(0),
            heading_correction_rad: correction,
            approach_speed_m_s: speed,
            distance_m: 10.0,
            abort,
        }
    }

    fn pose(velocity: Enu, yaw: f64) -> Pose {
        Pose {
            uav: UavId::new("b").unwrap(),
            time: CommonTime(0),
            position: Enu::ZERO,
            orientation: Quaternion::from_yaw(yaw),
            velocity,
            fix: FixKind::Rtk,
        }
    }

    #[test]
    fn a_setpoint_flies_the_track_at_the_approach_speed_and_turns_the_body() {
        // Flying east at 2 m/s, facing east; guidance: 1.5 m/s and 0.1 rad to the left.
        let sp = setpoint(&guidance(1.5, 0.1, false), &pose(Enu::new(2.0, 0.0, 0.3), 0.0), 1234, 1, 1);
        assert_eq!((sp.vx, sp.vy, sp.vz), (0.0, 1.5, 0.0));
        // ENU yaw 0.1 rad is NED yaw π/2 − 0.1.
        assert_close(f64::from(sp.yaw), FRAC_PI_2 - 0.1, 1e-6);
        assert_eq!(sp.type_mask.bits(), 2503, "velocity and yaw only");
        assert_eq!(
            (sp.time_boot_ms, sp.target_system, sp.coordinate_frame),
            (1234, 1, MavFrame::MAV_FRAME_LOCAL_NED)
        );
    }

    #[test]
    fn a_hovering_body_is_sent_along_its_heading_and_an_abort_holds() {
        // Hovering, facing north (ENU yaw 90°): the approach goes north.
        let sp = setpoint(&guidance(1.0, 0.0, false), &pose(Enu::ZERO, FRAC_PI_2), 0, 1, 1);
        assert_close(f64::from(sp.vx), 1.0, 1e-6);
        assert_close(f64::from(sp.vy), 0.0, 1e-6);
        let hold = setpoint(&guidance(1.0, 0.3, true), &pose(Enu::new(2.0, 0.0, 0.0), 0.0), 0, 1, 1);
        assert_eq!((hold.vx, hold.vy, hold.vz), (0.0, 0.0, 0.0));
        assert_close(f64::from(hold.yaw), FRAC_PI_2, 1e-6);
    }
}
