//! The region of a beam that counts as its spot, and where a straight line meets it.
//!
//! A spot is a finite cylinder around the beam axis: points within `half_width_m` of the axis
//! and within `half_depth_m` of the centre along it (see [`SpotAnnouncement`]). It is convex,
//! so a straight line meets it in one interval, solved here in closed form. The simulator's
//! ground truth, the route ranking and the pass estimators all take the spot from this one
//! type, so that "inside" means the same thing to each of them.
//!
//! Units: m, ENU.

use crate::geo::Enu;
use crate::messages::SpotAnnouncement;

/// A spot's region at one instant, m, ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub centre: Enu,
    /// Unit vector of the beam axis, from the transmitter through the centre.
    pub axis: Enu,
    /// Radius across the beam, m.
    pub half_width_m: f64,
    /// Half extent along the beam, m.
    pub half_depth_m: f64,
}

/// Directions this close to perpendicular to a boundary count as parallel to it: the interval
/// would be wider than any flight.
const PARALLEL_EPS: f64 = 1e-12;

impl Footprint {
    /// The footprint of a beam from `beam_origin` through `centre`.
    pub fn new(beam_origin: Enu, centre: Enu, half_width_m: f64, half_depth_m: f64) -> Footprint {
        let axis = centre.sub(&beam_origin);
        Footprint { centre, axis: axis.scale(1.0 / axis.norm()), half_width_m, half_depth_m }
    }

    /// The footprint as announced (where it was when the announcement was made).
    pub fn of(spot: &SpotAnnouncement) -> Footprint {
        Footprint::new(spot.beam_origin, spot.centre, spot.half_width_m, spot.half_depth_m)
    }

    /// The same footprint moved so that its centre is at `centre`.
    pub fn centred_at(self, centre: Enu) -> Footprint {
        Footprint { centre, ..self }
    }

    /// The same footprint grown by `margin_m` across and along the beam, m.
    pub fn widened(self, margin_m: f64) -> Footprint {
        Footprint {
            half_width_m: self.half_width_m + margin_m,
            half_depth_m: self.half_depth_m + margin_m,
            ..self
        }
    }

    /// Whether `point` is inside (the boundary counts as inside).
    pub fn contains(&self, point: &Enu) -> bool {
        let rel = point.sub(&self.centre);
        let along = rel.dot(&self.axis);
        rel.sub(&self.axis.scale(along)).norm() <= self.half_width_m && along.abs() <= self.half_depth_m
    }

    /// The parameters `s` between which the line `from + s·direction` is inside, in units of
    /// |`direction`| (so metres for a unit direction); `None` if the line misses the
    /// footprint. An end is infinite when the line runs parallel to that boundary inside it.
    ///
    /// With `rel(s) = from − centre + s·direction`: along the axis `α + β·s` must stay within
    /// the half-depth, across it `|p + q·s|` within the half-width.
    pub fn line_interval(&self, from: &Enu, direction: &Enu) -> Option<(f64, f64)> {
        let r0 = from.sub(&self.centre);
        let (alpha, beta) = (r0.dot(&self.axis), direction.dot(&self.axis));
        let (p, q) = (r0.sub(&self.axis.scale(alpha)), direction.sub(&self.axis.scale(beta)));
        let depth = within_linear(alpha, beta, self.half_depth_m)?;
        let width = within_quadratic(q.dot(&q), p.dot(&q), p.dot(&p) - self.half_width_m.powi(2))?;
        let (lo, hi) = (depth.0.max(width.0), depth.1.min(width.1));
        (lo <= hi).then_some((lo, hi))
    }
}

/// Where |α + β·s| ≤ limit.
fn within_linear(alpha: f64, beta: f64, limit: f64) -> Option<(f64, f64)> {
    if beta.abs() < PARALLEL_EPS {
        return (alpha.abs() <= limit).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let (a, b) = ((-limit - alpha) / beta, (limit - alpha) / beta);
    Some((a.min(b), a.max(b)))
}

/// Where a·s² + 2·b·s + c ≤ 0, with a ≥ 0.
fn within_quadratic(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    if a < PARALLEL_EPS {
        return (c <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let discriminant = b * b - a * c;
    if discriminant < 0.0 {
        return None;
    }
    let root = discriminant.sqrt();
    Some(((-b - root) / a, (-b + root) / a))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's spot: from the owner at the origin through (0, 5, 5) m, w = 0.9 m.
    fn paper() -> Footprint {
        Footprint::new(Enu::ZERO, Enu::new(0.0, 5.0, 5.0), 0.9, 1.0)
    }

    #[test]
    fn a_perpendicular_track_through_the_centre_is_inside_for_w_either_side() {
        let (lo, hi) = paper().line_interval(&Enu::new(-50.0, 5.0, 5.0), &Enu::new(1.0, 0.0, 0.0)).unwrap();
        assert!((lo - 49.1).abs() < 1e-12 && (hi - 50.9).abs() < 1e-12, "{lo} {hi}");
        // In units of the direction's length: at 2 m per unit, half as many units.
        let (lo, hi) = paper().line_interval(&Enu::new(-50.0, 5.0, 5.0), &Enu::new(2.0, 0.0, 0.0)).unwrap();
        assert!((lo - 24.55).abs() < 1e-12 && (hi - 25.45).abs() < 1e-12, "{lo} {hi}");
    }

    #[test]
    fn an_offset_track_sees_a_shorter_chord_and_a_far_one_none() {
        // 0.5 m off the axis across the track: the chord is 2·√(0.9² − 0.5²) = 1.4967 m.
        let f = paper();
        let axis_across = Enu::new(0.0, 1.0, -1.0).scale(0.5 / 2f64.sqrt());
        let from = Enu::new(-10.0, 5.0, 5.0).add(&axis_across);
        let (lo, hi) = f.line_interval(&from, &Enu::new(1.0, 0.0, 0.0)).unwrap();
        assert!((hi - lo - 2.0 * (0.81f64 - 0.25).sqrt()).abs() < 1e-9, "{lo} {hi}");
        let far = Enu::new(-10.0, 5.0, 5.0).add(&axis_across.scale(2.0));
        assert_eq!(f.line_interval(&far, &Enu::new(1.0, 0.0, 0.0)), None);
        assert!(f.contains(&Enu::new(0.9, 5.0, 5.0)) && !f.contains(&Enu::new(0.91, 5.0, 5.0)));
    }

    #[test]
    fn a_track_along_the_beam_is_bounded_by_the_depth() {
        let f = paper();
        let axis = Enu::new(0.0, 5.0, 5.0).scale(1.0 / 50f64.sqrt());
        let (lo, hi) = f.line_interval(&Enu::ZERO, &axis).unwrap();
        assert!((lo - (50f64.sqrt() - 1.0)).abs() < 1e-9 && (hi - (50f64.sqrt() + 1.0)).abs() < 1e-9);
        // Hovering inside: the whole line of a zero direction.
        assert_eq!(f.line_interval(&f.centre, &Enu::ZERO), Some((f64::NEG_INFINITY, f64::INFINITY)));
    }
}
