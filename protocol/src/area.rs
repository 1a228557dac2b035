//! Areas: the ENU ground plane cut into square [`Cell`]s, so that an agent hears the spots
//! near its route instead of every spot of the swarm.
//!
//! Besides its SPEC §4 key `<prefix>/<owner>/spot/<spot>`, every spot announcement is put on
//! `<prefix>/@area/<cell>/<owner>/<spot>` ([`crate::Keys::area_spot`]), the cell being the one
//! that holds the spot's centre. A visitor subscribes to the cells within a margin of the route
//! still ahead of it ([`Cell::near_path`]), so what it hears grows with the spots along its
//! way, not with the size of the swarm. Cell names are `e<east>n<north>`, the integer parts of
//! the centre's east and north coordinates divided by [`CELL_M`] (rounded down): a tool in
//! any language can compute them.
//!
//! The chunk `@area` is verbatim in Zenoh's key expression language: `*` and `**` never match
//! it, so `<prefix>/**` subscribers (recorders, the viewer) do not see each announcement twice,
//! and no UAV id (which cannot hold `@`) can collide with it.

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use crate::geo::Enu;

/// Side of a cell, m.
pub const CELL_M: f64 = 20.0;

/// One square of the ground plane: east in `[east, east + 1) · CELL_M` m, north likewise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Cell {
    pub east: i32,
    pub north: i32,
}

/// A cell name that is not `e<int>n<int>`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a cell name (e<east>n<north>, e.g. e3n-2)")]
pub struct BadCell(pub String);

impl Cell {
    /// The cell holding `position`'s ground point (altitude plays no part). Coordinates beyond
    /// ±4·10¹⁰ m saturate into the outermost cells.
    pub fn of(position: &Enu) -> Cell {
        // `as` saturates (and maps NaN to 0), so no position makes an invalid cell.
        Cell {
            east: (position.east / CELL_M).floor() as i32,
            north: (position.north / CELL_M).floor() as i32,
        }
    }

    /// Every cell that comes within `margin_m` (horizontally) of the path through `points`:
    /// a single point is a hover. Empty for no points.
    pub fn near_path(points: &[Enu], margin_m: f64) -> BTreeSet<Cell> {
        let margin_m = margin_m.max(0.0);
        let segments: Vec<(Enu, Enu)> = match points {
            [] => Vec::new(),
            [only] => vec![(*only, *only)],
            _ => points.windows(2).map(|pair| (pair[0], pair[1])).collect(),
        };
        let mut cells = BTreeSet::new();
        for (from, to) in segments {
            let low = Cell::of(&Enu::new(
                from.east.min(to.east) - margin_m,
                from.north.min(to.north) - margin_m,
                0.0,
            ));
            let high = Cell::of(&Enu::new(
                from.east.max(to.east) + margin_m,
                from.north.max(to.north) + margin_m,
                0.0,
            ));
            for east in low.east..=high.east {
                for north in low.north..=high.north {
                    let cell = Cell { east, north };
                    if cell.distance_to_segment(&from, &to) <= margin_m {
                        cells.insert(cell);
                    }
                }
            }
        }
        cells
    }

    /// (west, south, east, north) edges, m.
    fn bounds(&self) -> [f64; 4] {
        let (west, south) = (f64::from(self.east) * CELL_M, f64::from(self.north) * CELL_M);
        [west, south, west + CELL_M, south + CELL_M]
    }

    /// Horizontal distance from this cell (as a closed square) to the segment `from`–`to`, m.
    fn distance_to_segment(&self, from: &Enu, to: &Enu) -> f64 {
        let [west, south, east, north] = self.bounds();
        if self.clips(from, to) {
            return 0.0;
        }
        // Apart, the closest pair has a segment end or a corner of the square in it.
        let to_square = |p: &Enu| {
            let dx = (west - p.east).max(p.east - east).max(0.0);
            let dy = (south - p.north).max(p.north - north).max(0.0);
            dx.hypot(dy)
        };
        let corners = [(west, south), (west, north), (east, south), (east, north)];
        let to_corners = corners.iter().map(|&(x, y)| point_to_segment(x, y, from, to));
        to_corners.fold(to_square(from).min(to_square(to)), f64::min)
    }

    /// Whether some point of the segment `from`–`to` lies in the square (Liang–Barsky).
    fn clips(&self, from: &Enu, to: &Enu) -> bool {
        let [west, south, east, north] = self.bounds();
        let (dx, dy) = (to.east - from.east, to.north - from.north);
        let (mut enter, mut leave) = (0.0_f64, 1.0_f64);
        for (step, room) in [
            (-dx, from.east - west),
            (dx, east - from.east),
            (-dy, from.north - south),
            (dy, north - from.north),
        ] {
            if step == 0.0 {
                if room < 0.0 {
                    return false;
                }
                continue;
            }
            let at = room / step;
            if step < 0.0 {
                enter = enter.max(at);
            } else {
                leave = leave.min(at);
            }
        }
        enter <= leave
    }
}

/// Horizontal distance from (x, y) to the segment `from`–`to`, m.
fn point_to_segment(x: f64, y: f64, from: &Enu, to: &Enu) -> f64 {
    let (dx, dy) = (to.east - from.east, to.north - from.north);
    let length2 = dx * dx + dy * dy;
    let along = if length2 > 0.0 {
        (((x - from.east) * dx + (y - from.north) * dy) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - (from.east + along * dx)).hypot(y - (from.north + along * dy))
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "e{}n{}", self.east, self.north)
    }
}

impl FromStr for Cell {
    type Err = BadCell;

    fn from_str(s: &str) -> Result<Cell, BadCell> {
        let bad = || BadCell(s.to_owned());
        let (east, north) = s.strip_prefix('e').and_then(|rest| rest.split_once('n')).ok_or_else(bad)?;
        // `i32::from_str` takes a leading `+`; a name has one spelling only.
        if east.starts_with('+') || north.starts_with('+') {
            return Err(bad());
        }
        Ok(Cell { east: east.parse().map_err(|_| bad())?, north: north.parse().map_err(|_| bad())? })
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn cells(list: &[(i32, i32)]) -> BTreeSet<Cell> {
        list.iter().map(|&(east, north)| Cell { east, north }).collect()
    }

    #[test]
    fn a_cell_holds_the_ground_point_rounded_down() {
        assert_eq!(Cell::of(&Enu::new(0.0, 0.0, 55.0)), Cell { east: 0, north: 0 });
        assert_eq!(Cell::of(&Enu::new(19.99, 20.0, 0.0)), Cell { east: 0, north: 1 });
        assert_eq!(Cell::of(&Enu::new(-0.01, -20.0, 0.0)), Cell { east: -1, north: -1 });
        assert_eq!(Cell::of(&Enu::new(1e300, f64::NAN, 0.0)), Cell { east: i32::MAX, north: 0 });
    }

    #[test]
    fn names_are_e_east_n_north() {
        let cell = Cell { east: 3, north: -2 };
        assert_eq!(cell.to_string(), "e3n-2");
        assert_eq!("e3n-2".parse(), Ok(cell));
        for bad in ["", "e3", "n3", "e3n", "x3n2", "e+3n2", "e3n2.5", "e3n2 ", "e99999999999n0"] {
            assert!(bad.parse::<Cell>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_cells_near_a_fleet_lane_leave_out_the_lanes_40_m_away() {
        // The scale benchmark's lane 1: route from (−10, 45) to (50, 45); its owners' spots sit
        // at north 40, the neighbour lanes' at 0 and 80. Within 20 m: north 25…65, so the cell
        // rows 1 (20…40), 2 and 3 (60…80); east −30…70, so the columns −2…3.
        let route = [Enu::new(-10.0, 45.0, 55.0), Enu::new(50.0, 45.0, 55.0)];
        let near = Cell::near_path(&route, 20.0);
        let expected: Vec<(i32, i32)> = (-2..=3).flat_map(|e| (1..=3).map(move |n| (e, n))).collect();
        assert_eq!(near, cells(&expected));
        for lane_spot in [Enu::new(20.0, 0.0, 55.0), Enu::new(20.0, 80.0, 55.0)] {
            assert!(!near.contains(&Cell::of(&lane_spot)), "{lane_spot:?}");
        }
        assert!(near.contains(&Cell::of(&Enu::new(20.0, 40.0, 55.0))));
    }

    #[test]
    fn a_diagonal_path_skips_the_corners_beyond_the_margin() {
        // From the centre of cell (0, 0) to that of (2, 2): the path touches the corners of
        // (0, 1), (1, 0), (1, 2) and (2, 1); cell (0, 2)'s nearest corner, (20, 40), is
        // 20 / √2 = 14.14 m off the diagonal.
        let path = [Enu::new(10.0, 10.0, 0.0), Enu::new(50.0, 50.0, 0.0)];
        let near = Cell::near_path(&path, 5.0);
        assert_eq!(near, cells(&[(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (2, 1), (2, 2)]));
        assert!(Cell::near_path(&path, 14.2).contains(&Cell { east: 0, north: 2 }));
        assert!(!Cell::near_path(&path, 14.1).contains(&Cell { east: 0, north: 2 }));
    }

    #[test]
    fn a_hover_hears_the_cells_around_its_point() {
        let near = Cell::near_path(&[Enu::new(1.0, 1.0, 50.0)], 2.0);
        assert_eq!(near, cells(&[(-1, -1), (-1, 0), (0, -1), (0, 0)]));
        assert!(Cell::near_path(&[], 20.0).is_empty());
    }

    proptest! {
        #[test]
        fn names_round_trip(east in any::<i32>(), north in any::<i32>()) {
            let cell = Cell { east, north };
            prop_assert_eq!(cell.to_string().parse::<Cell>(), Ok(cell));
        }

        /// Every point of the path, and every point within the margin of it, is in a cell
        /// that `near_path` names.
        #[test]
        fn near_path_covers_the_corridor(
            a in (-200.0..200.0, -200.0..200.0),
            b in (-200.0..200.0, -200.0..200.0),
            along in 0.0..1.0,
            offset in (-1.0..1.0, -1.0..1.0),
            margin in 0.0..40.0,
        ) {
            let (from, to) = (Enu::new(a.0, a.1, 0.0), Enu::new(b.0, b.1, 0.0));
            let on = from.add(&to.sub(&from).scale(along));
            let mut off = Enu::new(offset.0, offset.1, 0.0);
            if off.norm() > 1.0 {
                off = off.scale(1.0 / off.norm());
            }
            let point = on.add(&off.scale(margin * 0.999));
            prop_assert!(Cell::near_path(&[from, to], margin).contains(&Cell::of(&point)));
        }
    }
}
