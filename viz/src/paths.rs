//! Every Rerun entity path and timeline name of the recording.
//!
//! The mapping logs to these paths and the blueprint queries them, so a view can never look for
//! something that is logged elsewhere. Layout:
//!
//! ```text
//! world                                   ENU, metres, Z up (static view coordinates)
//! world/uavs/<uav>                        Transform3D: the pose (body FLU → ENU)
//! world/uavs/<uav>/body                   Boxes3D, static, body frame: the hub, labelled
//! world/uavs/<uav>/arms                   LineStrips3D, static, body frame: six arms
//! world/uavs/<uav>/rotors                 Cylinders3D, static, body frame: six rotor discs
//! world/uavs/<uav>/heading                Arrows3D, static, body frame: forward
//! world/uavs/<uav>/antennas               Points3D, static, body frame: Wi-Wi devices
//! world/trails/<uav>                      LineStrips3D: where the UAV has been
//! world/recent_trails/<uav>               LineStrips3D: the last 10 s of the trail
//! world/routes/<uav>                      LineStrips3D: through the spots of its latest plan
//! world/gnss/<uav>                        Points3D: GNSS / RTK fixes
//! world/beams/<owner>/<spot>              Mesh3D: the 60 GHz beam cone
//! world/spots/<owner>/<spot>              Ellipsoids3D coloured by spot state
//! world/links/<uav>/<device>              LineStrips3D: slave antenna → master, by RSSI
//! plots/rssi/<uav>/<device>               Scalars, dBm
//! plots/phase/<uav>/<device>              Scalars, rad (wrapped)
//! plots/range/<uav>/<device>/tracked      Scalars, m: range to the master from unwrapped phase
//! plots/range/<uav>/<device>/geometric    Scalars, m: the same range from the two poses
//! plots/range/<uav>/<device>/anchor       Scalars (points), m: where tracking (re)started
//! plots/distance/<uav>/<peer>/poses       Scalars, m: body centre to body centre, from poses
//! plots/distance/<uav>/<peer>/<method>    Scalars, m: estimated, visitor to the pass's spot
//! plots/timing/<method>/<uav>/<owner>/<spot>/{entry,exit}  Scalars, s: predicted instant ± σ
//! plots/timing/truth/<uav>/<owner>/<spot>/{entry,exit}     Scalars, s: the true instant
//! plots/timing/window/<uav>/<owner>/<spot>/{proposed,committed}  Scalars, s: on and off
//! plots/timing/window/<uav>/<owner>/<spot>/fired           Scalars (points), s: edges fired
//! plots/timing/inside/<uav>/<owner>/<spot>                 Scalars, s: now, while inside
//! events                                  TextLog: spots, schedules, triggers, liveliness
//! states/spots/<owner>/<spot>             StateChange: spot state
//! states/schedules/<visitor>/<schedule>   StateChange: schedule life
//! states/inside/<visitor>/<owner>/<spot>  StateChange: the visitor inside the spot or not
//! states/uavs/<uav>                       StateChange: online / offline
//! ```
//!
//! Every instant plotted on a `plots/timing` series is in seconds since the recording's first
//! instant ([`SwarmView`](crate::SwarmView) says which), so the predictions, the windows and the
//! truth of one pass are horizontal lines that can be read against each other, and the visitor's
//! stay inside is the piece of the diagonal (now = now) between the true entry and exit. The
//! method comes first in the path so that a view can pick one.

use rerun::EntityPath;
use ultraspot_protocol::{DeviceId, EstimateMethod, ScheduleId, SpotRef, UavId};

/// The timeline every entity is logged on: the swarm's common clock, as a timestamp.
pub const COMMON_TIME: &str = "common_time";

pub const WORLD: &str = "world";
pub const UAVS: &str = "world/uavs";
pub const TRAILS: &str = "world/trails";
pub const RECENT_TRAILS: &str = "world/recent_trails";
pub const ROUTES: &str = "world/routes";
pub const GNSS: &str = "world/gnss";
pub const SPOTS: &str = "world/spots";
pub const BEAMS: &str = "world/beams";
pub const LINKS: &str = "world/links";
pub const PLOTS: &str = "plots";
pub const RSSI: &str = "plots/rssi";
pub const PHASE: &str = "plots/phase";
pub const RANGE: &str = "plots/range";
pub const DISTANCE: &str = "plots/distance";
pub const TIMING: &str = "plots/timing";
pub const TIMING_TRUTH: &str = "plots/timing/truth";
pub const TIMING_WINDOW: &str = "plots/timing/window";
pub const TIMING_INSIDE: &str = "plots/timing/inside";
/// The timing series of the fusion, the default estimator.
pub const TIMING_FUSION: &str = "plots/timing/fusion";
pub const EVENTS: &str = "events";
pub const STATES: &str = "states";
pub const INSIDE: &str = "states/inside";
pub const SCHEDULES: &str = "states/schedules";

pub fn uav(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}"))
}

pub fn body(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}/body"))
}

pub fn arms(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}/arms"))
}

pub fn rotors(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}/rotors"))
}

pub fn heading(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}/heading"))
}

pub fn antennas(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{UAVS}/{uav}/antennas"))
}

pub fn trail(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{TRAILS}/{uav}"))
}

pub fn recent_trail(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{RECENT_TRAILS}/{uav}"))
}

pub fn route(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{ROUTES}/{uav}"))
}

pub fn gnss(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{GNSS}/{uav}"))
}

pub fn beam(spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{BEAMS}/{}/{}", spot.owner, spot.spot))
}

pub fn spot(spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{SPOTS}/{}/{}", spot.owner, spot.spot))
}

pub fn link(uav: &UavId, device: &DeviceId) -> EntityPath {
    EntityPath::from(format!("{LINKS}/{uav}/{device}"))
}

pub fn rssi(uav: &UavId, device: &DeviceId) -> EntityPath {
    EntityPath::from(format!("{RSSI}/{uav}/{device}"))
}

pub fn phase(uav: &UavId, device: &DeviceId) -> EntityPath {
    EntityPath::from(format!("{PHASE}/{uav}/{device}"))
}

/// What a Wi-Wi device's range plot holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeSeries {
    /// From the unwrapped phase, anchored to the poses where tracking (re)started.
    Tracked,
    /// Antenna to master from the poses.
    Geometric,
    /// The instants tracking started again: first sample, after a gap, after a slip.
    Anchor,
}

pub fn range(uav: &UavId, device: &DeviceId, series: RangeSeries) -> EntityPath {
    let name = match series {
        RangeSeries::Tracked => "tracked",
        RangeSeries::Geometric => "geometric",
        RangeSeries::Anchor => "anchor",
    };
    EntityPath::from(format!("{RANGE}/{uav}/{device}/{name}"))
}

/// Distance between two UAVs computed from their poses.
pub fn pose_distance(uav: &UavId, peer: &UavId) -> EntityPath {
    EntityPath::from(format!("{DISTANCE}/{uav}/{peer}/poses"))
}

pub fn estimated_distance(uav: &UavId, peer: &UavId, method: EstimateMethod) -> EntityPath {
    EntityPath::from(format!("{DISTANCE}/{uav}/{peer}/{}", method_name(method)))
}

/// Which edge of a spot pass a timing series is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Edge {
    Entry,
    Exit,
}

impl Edge {
    fn name(self) -> &'static str {
        match self {
            Edge::Entry => "entry",
            Edge::Exit => "exit",
        }
    }
}

/// Predicted time until entry or exit, with its σ band.
pub fn predicted_timing(uav: &UavId, spot: &SpotRef, method: EstimateMethod, edge: Edge) -> EntityPath {
    EntityPath::from(format!(
        "{TIMING}/{}/{uav}/{}/{}/{}",
        method_name(method),
        spot.owner,
        spot.spot,
        edge.name()
    ))
}

/// Ground-truth time until entry or exit (simulations only).
pub fn true_timing(uav: &UavId, spot: &SpotRef, edge: Edge) -> EntityPath {
    EntityPath::from(format!("{TIMING_TRUTH}/{uav}/{}/{}/{}", spot.owner, spot.spot, edge.name()))
}

/// Which window of a schedule a timing series draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowSeries {
    /// The latest window asked for or countered, until the commit.
    Proposed,
    /// The window both sides committed to, reshaped as it was.
    Committed,
    /// The edges the visitor's trigger fired, at their actual instants.
    Fired,
}

pub fn window_timing(visitor: &UavId, spot: &SpotRef, series: WindowSeries) -> EntityPath {
    let name = match series {
        WindowSeries::Proposed => "proposed",
        WindowSeries::Committed => "committed",
        WindowSeries::Fired => "fired",
    };
    EntityPath::from(format!("{TIMING_WINDOW}/{visitor}/{}/{}/{name}", spot.owner, spot.spot))
}

/// The visitor's stay inside the spot on the timing plot: the instant itself, while inside.
pub fn inside_timing(visitor: &UavId, spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{TIMING_INSIDE}/{visitor}/{}/{}", spot.owner, spot.spot))
}

/// Whether `visitor` is inside the spot, from its poses.
pub fn inside_state(visitor: &UavId, spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{INSIDE}/{visitor}/{}/{}", spot.owner, spot.spot))
}

pub fn spot_state(spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{STATES}/spots/{}/{}", spot.owner, spot.spot))
}

pub fn schedule_state(visitor: &UavId, schedule: &ScheduleId) -> EntityPath {
    EntityPath::from(format!("{SCHEDULES}/{visitor}/{schedule}"))
}

pub fn uav_state(uav: &UavId) -> EntityPath {
    EntityPath::from(format!("{STATES}/uavs/{uav}"))
}

/// The path chunk and legend name of an estimator.
pub fn method_name(method: EstimateMethod) -> &'static str {
    match method {
        EstimateMethod::PaperHovering => "paper_hovering",
        EstimateMethod::PaperCounterDirectional => "paper_counter",
        EstimateMethod::Fusion => "fusion",
        EstimateMethod::Rtk => "rtk",
        EstimateMethod::Gnss => "gnss",
        EstimateMethod::Route => "route",
        _ => "other",
    }
}

/// `+ root/**`: a blueprint query for everything under a path.
pub fn subtree(root: &str) -> String {
    format!("+ {root}/**")
}

/// `- root/**`: a blueprint query that leaves out everything under a path.
pub fn without_subtree(root: &str) -> String {
    format!("- {root}/**")
}
