//! Geometry of what is drawn: the beam cone, the spot's orientation, the spot's inside.
//!
//! All in the swarm's ENU frame, metres. Rerun takes `f32`; positions near the origin of a
//! flight field lose nothing visible at that precision.

use ultraspot_protocol::{Enu, SpotAnnouncement};

pub fn to_f32(p: &Enu) -> [f32; 3] {
    [p.east as f32, p.north as f32, p.up as f32]
}

/// Rotation (x, y, z, w) that turns the local +Z axis onto the unit vector `axis`: spots are
/// drawn as ellipsoids whose third half-size lies along the beam.
pub fn z_to_axis(axis: &Enu) -> [f32; 4] {
    let w = 1.0 + axis.up;
    if w < 1e-9 {
        // The beam points straight down: half a turn about X.
        return [1.0, 0.0, 0.0, 0.0];
    }
    // Half-way quaternion: (z × axis, 1 + z·axis), normalised.
    let (x, y) = (-axis.north, axis.east);
    let n = (x * x + y * y + w * w).sqrt();
    [(x / n) as f32, (y / n) as f32, 0.0, (w / n) as f32]
}

/// Whether `p` is inside the spot: within `half_width_m` of the beam axis and within
/// `half_depth_m` of the centre along it (the definition of [`SpotAnnouncement`]).
pub fn inside_spot(spot: &SpotAnnouncement, p: &Enu) -> bool {
    let axis = spot.beam_axis();
    let v = p.sub(&spot.centre);
    let along = v.dot(&axis);
    let across = v.sub(&axis.scale(along)).norm();
    along.abs() <= spot.half_depth_m && across <= spot.half_width_m
}

/// A triangle mesh of the beam: apex at the transmitter, opening so that it is exactly
/// `half_width_m` wide at the spot centre, ending at the far side of the spot.
pub struct Cone {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl Cone {
    pub fn beam(spot: &SpotAnnouncement, segments: usize) -> Cone {
        let axis = spot.beam_axis();
        let range = spot.range_m();
        let length = range + spot.half_depth_m;
        let radius = spot.half_width_m * length / range;
        let (u, v) = perpendiculars(&axis);
        let apex = spot.beam_origin;
        let base = apex.add(&axis.scale(length));
        // The side's outward normal tilts back towards the apex by the half-angle.
        let slant = (radius * radius + length * length).sqrt();
        let (cos_a, sin_a) = (length / slant, radius / slant);

        let mut positions = Vec::with_capacity(2 * segments);
        let mut normals = Vec::with_capacity(2 * segments);
        for i in 0..segments {
            let theta = std::f64::consts::TAU * i as f64 / segments as f64;
            let radial = u.scale(theta.cos()).add(&v.scale(theta.sin()));
            let normal = radial.scale(cos_a).sub(&axis.scale(sin_a));
            // Each ring point has its own apex copy so the shading follows its side.
            positions.push(to_f32(&apex));
            positions.push(to_f32(&base.add(&radial.scale(radius))));
            normals.push(to_f32(&normal));
            normals.push(to_f32(&normal));
        }
        let n = segments as u32;
        let triangles = (0..n).map(|i| [2 * i, 2 * i + 1, 2 * ((i + 1) % n) + 1]).collect();
        Cone { positions, normals, triangles }
    }
}

/// Two unit vectors that complete `axis` (a unit vector) to an orthonormal basis.
fn perpendiculars(axis: &Enu) -> (Enu, Enu) {
    let helper = if axis.up.abs() < 0.9 { Enu::new(0.0, 0.0, 1.0) } else { Enu::new(1.0, 0.0, 0.0) };
    let u = cross(axis, &helper);
    let u = u.scale(1.0 / u.norm());
    (u, cross(axis, &u))
}

fn cross(a: &Enu, b: &Enu) -> Enu {
    Enu::new(
        a.north * b.up - a.up * b.north,
        a.up * b.east - a.east * b.up,
        a.east * b.north - a.north * b.east,
    )
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::{CommonTime, SpotId, UavId};

    use super::*;

    /// The hover fly-by's spot: 7.07 m from the transmitter, up and to the north.
    fn spot() -> SpotAnnouncement {
        SpotAnnouncement {
            owner: UavId::new("a").unwrap(),
            spot: SpotId::new("s1").unwrap(),
            epoch: 1,
            beam_origin: Enu::new(0.0, 0.0, 50.0),
            centre: Enu::new(0.0, 5.0, 55.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: CommonTime(0),
            valid_until: CommonTime(1),
            withdrawn: false,
            transmitter_offset: None,
        }
    }

    fn rotate_z(q: [f32; 4]) -> [f32; 3] {
        // Third column of the rotation matrix of (x, y, z, w).
        let [x, y, z, w] = q;
        [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)]
    }

    #[test]
    fn the_ellipsoid_axis_follows_the_beam() {
        for axis in
            [spot().beam_axis(), Enu::new(0.0, 0.0, 1.0), Enu::new(1.0, 0.0, 0.0), Enu::new(0.0, 0.0, -1.0)]
        {
            let z = rotate_z(z_to_axis(&axis));
            let want = to_f32(&axis);
            for k in 0..3 {
                assert!((z[k] - want[k]).abs() < 1e-6, "{axis:?}: {z:?}");
            }
        }
    }

    #[test]
    fn inside_means_within_the_width_across_and_the_depth_along() {
        let s = spot();
        assert!(inside_spot(&s, &s.centre));
        assert!(inside_spot(&s, &Enu::new(0.89, 5.0, 55.0)), "0.89 m across");
        assert!(!inside_spot(&s, &Enu::new(0.91, 5.0, 55.0)), "0.91 m across");
        let along = s.beam_axis().scale(1.1);
        assert!(!inside_spot(&s, &s.centre.add(&along)), "1.1 m along the beam");
    }

    #[test]
    fn the_cone_is_the_spot_wide_at_the_spot() {
        let s = spot();
        let cone = Cone::beam(&s, 24);
        assert_eq!(cone.triangles.len(), 24);
        assert!(cone.triangles.iter().flatten().all(|&i| (i as usize) < cone.positions.len()));
        // Ring points lie at range + depth along the axis, at the width scaled to that range.
        let far = s.range_m() + s.half_depth_m;
        let ring = cone.positions[1];
        let p = Enu::new(ring[0] as f64, ring[1] as f64, ring[2] as f64).sub(&s.beam_origin);
        let along = p.dot(&s.beam_axis());
        let across = p.sub(&s.beam_axis().scale(along)).norm();
        assert!((along - far).abs() < 1e-4, "{along}");
        assert!((across - 0.9 * far / s.range_m()).abs() < 1e-4, "{across}");
    }
}
