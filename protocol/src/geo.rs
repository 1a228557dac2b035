//! Positions, directions and attitude.
//!
//! The swarm shares one local East-North-Up frame whose origin is a geodetic point agreed in
//! the swarm configuration (and recorded in every flight log's `meta` record). Positions are
//! metres in that frame; bodies use Forward-Left-Up axes, so a UAV with the identity attitude
//! faces east.

use serde::{Deserialize, Serialize};

/// Mean Earth radius used by the haversine formula, in metres (IUGG).
pub const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// A vector in the local ENU frame: east, north and up components.
///
/// Positions are in metres, velocities in m/s, directions are unit vectors; each field that
/// uses this type says which.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Enu {
    pub east: f64,
    pub north: f64,
    pub up: f64,
}

impl Enu {
    pub const ZERO: Enu = Enu { east: 0.0, north: 0.0, up: 0.0 };

    pub const fn new(east: f64, north: f64, up: f64) -> Self {
        Self { east, north, up }
    }

    pub fn is_finite(&self) -> bool {
        self.east.is_finite() && self.north.is_finite() && self.up.is_finite()
    }

    pub fn norm(&self) -> f64 {
        self.dot(self).sqrt()
    }

    pub fn dot(&self, other: &Enu) -> f64 {
        self.east * other.east + self.north * other.north + self.up * other.up
    }

    pub fn scale(&self, k: f64) -> Enu {
        Enu::new(self.east * k, self.north * k, self.up * k)
    }

    pub fn add(&self, other: &Enu) -> Enu {
        Enu::new(self.east + other.east, self.north + other.north, self.up + other.up)
    }

    pub fn sub(&self, other: &Enu) -> Enu {
        Enu::new(self.east - other.east, self.north - other.north, self.up - other.up)
    }

    pub fn distance(&self, other: &Enu) -> f64 {
        self.sub(other).norm()
    }
}

/// A vector in a UAV's body frame: forward, left and up components, in metres (used for the
/// mounting offsets of the Wi-Wi devices).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyVector {
    pub forward: f64,
    pub left: f64,
    pub up: f64,
}

impl BodyVector {
    pub const fn new(forward: f64, left: f64, up: f64) -> Self {
        Self { forward, left, up }
    }
}

/// An attitude as a unit quaternion rotating body (Forward-Left-Up) vectors into ENU.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// How far a decoded quaternion's norm may be from 1. Generous enough for a `f32` autopilot
/// quaternion printed with six decimals, tight enough to catch a quaternion that is not one.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion { w: 1.0, x: 0.0, y: 0.0, z: 0.0 };

    /// A rotation of `yaw_rad` about the up axis (counter-clockwise seen from above, 0 = east).
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let (s, c) = (yaw_rad / 2.0).sin_cos();
        Quaternion { w: c, x: 0.0, y: 0.0, z: s }
    }

    pub fn norm(&self) -> f64 {
        (self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }

    /// Rotates a body-frame vector into the ENU frame.
    pub fn rotate(&self, body: &BodyVector) -> Enu {
        let Quaternion { w, x, y, z } = *self;
        let v = &Enu::new(body.forward, body.left, body.up);
        // v' = v + 2w(q × v) + 2 q × (q × v), with q the vector part.
        let q = Enu::new(x, y, z);
        let cross = |a: &Enu, b: &Enu| {
            Enu::new(
                a.north * b.up - a.up * b.north,
                a.up * b.east - a.east * b.up,
                a.east * b.north - a.north * b.east,
            )
        };
        let t = cross(&q, v).scale(2.0);
        v.add(&t.scale(w)).add(&cross(&q, &t))
    }

    /// Heading of the body's forward axis, in radians counter-clockwise from east.
    pub fn yaw(&self) -> f64 {
        let Quaternion { w, x, y, z } = *self;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// A point on the WGS-84 ellipsoid: latitude and longitude in degrees, altitude in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl Geodetic {
    pub const fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self { lat_deg, lon_deg, alt_m }
    }

    /// Great-circle distance on a sphere of radius [`EARTH_RADIUS_M`], in metres, ignoring altitude.
    pub fn haversine_m(&self, other: &Geodetic) -> f64 {
        let (lat1, lat2) = (self.lat_deg.to_radians(), other.lat_deg.to_radians());
        let dlat = lat2 - lat1;
        let dlon = (other.lon_deg - self.lon_deg).to_radians();
        let h = (dlat / 2.0).sin().powi(2) + lat1.cos() * lat2.cos() * (dlon / 2.0).sin().powi(2);
        2.0 * EARTH_RADIUS_M * h.sqrt().min(1.0).asin()
    }

    /// Straight-line distance as the paper computes d0 from two RTK fixes: haversine for the
    /// horizontal part, plus the altitude difference, in metres.
    pub fn distance_m(&self, other: &Geodetic) -> f64 {
        self.haversine_m(other).hypot(other.alt_m - self.alt_m)
    }

    /// This point in the ENU frame whose origin is `origin`, in metres.
    ///
    /// A local tangent-plane approximation (equirectangular, mean radius): within 1 km of the
    /// origin its horizontal error is below 1 cm, far under GNSS and RTK noise.
    pub fn to_enu(&self, origin: &Geodetic) -> Enu {
        let lat0 = origin.lat_deg.to_radians();
        Enu::new(
            (self.lon_deg - origin.lon_deg).to_radians() * EARTH_RADIUS_M * lat0.cos(),
            (self.lat_deg - origin.lat_deg).to_radians() * EARTH_RADIUS_M,
            self.alt_m - origin.alt_m,
        )
    }

    /// The inverse of [`Geodetic::to_enu`].
    pub fn from_enu(enu: &Enu, origin: &Geodetic) -> Geodetic {
        let lat0 = origin.lat_deg.to_radians();
        Geodetic::new(
            origin.lat_deg + (enu.north / EARTH_RADIUS_M).to_degrees(),
            origin.lon_deg + (enu.east / (EARTH_RADIUS_M * lat0.cos())).to_degrees(),
            origin.alt_m + enu.up,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn haversine_of_one_degree_of_latitude() {
        // 1° of arc on the mean sphere is R·π/180 = 111 195.08 m.
        let a = Geodetic::new(35.0, 139.0, 0.0);
        let b = Geodetic::new(36.0, 139.0, 0.0);
        assert!(close(a.haversine_m(&b), 111_195.08, 0.01), "{}", a.haversine_m(&b));
    }

    #[test]
    fn distance_adds_altitude_as_the_paper_does() {
        // 50 m east and 5 m up: √(50² + 5²) = 50.2494 m.
        let origin = Geodetic::new(35.0, 139.0, 10.0);
        let b = Geodetic::from_enu(&Enu::new(50.0, 0.0, 5.0), &origin);
        assert!(close(origin.distance_m(&b), 50.2494, 1e-3), "{}", origin.distance_m(&b));
    }

    #[test]
    fn enu_round_trip() {
        let origin = Geodetic::new(35.7, 139.5, 40.0);
        let p = Enu::new(123.4, -56.7, 8.9);
        let back = Geodetic::from_enu(&p, &origin).to_enu(&origin);
        assert!(back.distance(&p) < 1e-6, "{back:?}");
    }

    #[test]
    fn yaw_rotation_turns_forward_into_north() {
        let q = Quaternion::from_yaw(std::f64::consts::FRAC_PI_2);
        let v = q.rotate(&BodyVector::new(1.0, 0.0, 0.0));
        assert!(v.distance(&Enu::new(0.0, 1.0, 0.0)) < 1e-12, "{v:?}");
        assert!(close(q.yaw(), std::f64::consts::FRAC_PI_2, 1e-12));
        assert!(close(q.norm(), 1.0, 1e-12));
    }
}
