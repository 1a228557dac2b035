//! Colours and sizes: how the swarm looks, in one place.
//!
//! Sizes are metres in the 3D view unless named otherwise. Colours are chosen to stay apart on
//! the viewer's dark background: UAVs and devices take categorical palettes, spot states a
//! traffic-light scale an operator reads at a glance, RSSI a red → green ramp.

use rerun::Color;

use ultraspot_protocol::EstimateMethod;

use crate::state::{ScheduleState, SpotState};

/// A UAV is drawn at its real size: a hexacopter 1.2 m across the rotor tips, a hub with six
/// arms ([`ARM_LENGTH_M`] from the body centre to each rotor centre) and six rotor discs.
/// Half extents of the hub, m (forward, left, up).
pub const HUB_HALF_SIZE_M: [f32; 3] = [0.15, 0.15, 0.05];
pub const ARM_LENGTH_M: f32 = 0.45;
pub const ARM_RADIUS_M: f32 = 0.02;
pub const ROTOR_RADIUS_M: f32 = 0.15;
pub const ROTOR_THICKNESS_M: f32 = 0.02;
/// Length of the forward arrow on each body, m: it reaches past the rotors to stand out.
pub const HEADING_LENGTH_M: f32 = 0.9;
/// Radii of lines, m. Links are thick enough to see at the scale of a pass (a few metres).
pub const TRAIL_RADIUS_M: f32 = 0.05;
pub const RECENT_TRAIL_RADIUS_M: f32 = 0.06;
pub const ROUTE_RADIUS_M: f32 = 0.03;
pub const LINK_RADIUS_M: f32 = 0.03;
/// Radii of points, m.
pub const ANTENNA_RADIUS_M: f32 = 0.06;
pub const GNSS_RADIUS_M: f32 = 0.08;
/// Segments around the beam cone.
pub const CONE_SEGMENTS: usize = 24;

/// Line widths of plotted series, UI points.
pub const SERIES_WIDTH: f32 = 2.0;
pub const SIGMA_WIDTH: f32 = 1.0;
/// The visitor's stay inside a spot on the timing plot: thick, it is what the window must cover.
pub const INSIDE_WIDTH: f32 = 6.0;
/// Size of the phase dots, UI points.
pub const PHASE_MARKER_SIZE: f32 = 1.5;
/// Markers of single instants on a plot: edges fired, a range tracking anchored again.
pub const EVENT_MARKER_SIZE: f32 = 5.0;

/// RGBA, 0xRRGGBBAA.
const UAV_PALETTE: [u32; 6] = [
    0x4e9cffff, // blue
    0xff8c1aff, // orange
    0xc06cffff, // violet
    0x2ed0c0ff, // teal
    0xff5ca8ff, // pink
    0xd8d84aff, // olive
];

const DEVICE_PALETTE: [u32; 4] = [0x66c2a5ff, 0xfc8d62ff, 0x8da0cbff, 0xe78ac3ff];

const TRUTH: u32 = 0xa0a0a0ff;
const TRUTH_EXIT: u32 = 0x606060ff;
/// Opacity of the 60 GHz beam cone, 0…255: see-through so the spot inside stays visible.
const BEAM_ALPHA: u8 = 0x50;
const ONLINE: u32 = 0x20e050ff;
const OFFLINE: u32 = 0xa02020ff;

/// Colour of the `index`-th UAV seen.
pub fn uav(index: usize) -> Color {
    Color::from_u32(UAV_PALETTE[index % UAV_PALETTE.len()])
}

/// Colour of an estimator's predictions: the fusion (what flies by default) stands out, the
/// others are quieter.
pub fn method(method: EstimateMethod) -> Color {
    Color::from_u32(match method {
        EstimateMethod::Fusion => 0x1f77ffff,
        EstimateMethod::PaperHovering | EstimateMethod::PaperCounterDirectional => 0xe6550dff,
        EstimateMethod::Rtk => 0x31a354ff,
        EstimateMethod::Gnss => 0x9e9ac8ff,
        EstimateMethod::Route => 0xbcbd22ff,
        _ => 0x888888ff,
    })
}

/// Colour of the `index`-th device of a UAV.
pub fn device(index: usize) -> Color {
    Color::from_u32(DEVICE_PALETTE[index % DEVICE_PALETTE.len()])
}

/// Ground truth in plots: neutral, so that estimates stand out against it.
pub fn truth() -> Color {
    Color::from_u32(TRUTH)
}

pub fn truth_exit() -> Color {
    Color::from_u32(TRUTH_EXIT)
}

/// A visitor outside the spot: the neutral of the truth, the spot's active green inside.
pub fn outside() -> Color {
    Color::from_u32(TRUTH_EXIT)
}

/// The beam takes its spot's state colour, so the state reads from afar where the spot
/// itself is a few pixels.
pub fn beam(state: SpotState) -> Color {
    with_alpha(spot(state), BEAM_ALPHA)
}

pub fn liveliness(online: bool) -> Color {
    Color::from_u32(if online { ONLINE } else { OFFLINE })
}

/// `color` with its alpha replaced, 0…255.
pub fn with_alpha(color: Color, alpha: u8) -> Color {
    let [r, g, b, _] = color.to_array();
    Color::from_unmultiplied_rgba(r, g, b, alpha)
}

/// A Wi-Wi link at `rssi_dbm`: red at −90 dBm and below, yellow at −70, green at −50 and above.
pub fn rssi(rssi_dbm: f64) -> Color {
    let t = ((rssi_dbm + 90.0) / 40.0).clamp(0.0, 1.0) as f32;
    let (r, g) = if t < 0.5 { (1.0, 2.0 * t) } else { (2.0 - 2.0 * t, 1.0) };
    Color::from_rgb((r * 255.0) as u8, (g * 230.0) as u8, 40)
}

pub fn spot(state: SpotState) -> Color {
    Color::from_u32(match state {
        SpotState::Announced => 0x9aa4b0ff, // grey
        SpotState::Ranked => 0x3da5ffff,    // blue
        SpotState::Scheduled => 0xffc107ff, // amber
        SpotState::Committed => 0xff6f00ff, // orange
        SpotState::Active => 0x20e050ff,    // green
        SpotState::Expired => 0x555555ff,   // dark grey
        SpotState::Withdrawn => 0xa02020ff, // dark red
    })
}

/// Schedule lanes reuse the spot colours of the state they put the spot in.
pub fn schedule(state: ScheduleState) -> Color {
    match state {
        ScheduleState::Proposed | ScheduleState::Countered => spot(SpotState::Scheduled),
        ScheduleState::Accepted => Color::from_u32(0xff9933ff),
        ScheduleState::Committed => spot(SpotState::Committed),
        ScheduleState::On => spot(SpotState::Active),
        ScheduleState::Done => spot(SpotState::Expired),
        ScheduleState::Rejected | ScheduleState::Aborted => spot(SpotState::Withdrawn),
    }
}
