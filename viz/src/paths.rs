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
//! plots/phase/<uav>/<device>              Scalars, rad
//! plots/distance/<uav>/<peer>/poses       Scalars, m: body centre to body centre, from poses
//! plots/distance/<uav>/<peer>/<method>    Scalars, m: estimated
//! plots/timing/<uav>/<owner>/<spot>/<method>/{entry,exit}  Scalars, s until entry/exit ± σ
//! plots/timing/<uav>/<owner>/<spot>/truth/{entry,exit}     Scalars, s until true entry/exit
//! events                                  TextLog: spots, schedules, triggers, liveliness
//! states/spots/<owner>/<spot>             StateChange: spot state
//! states/schedules/<visitor>/<schedule>   StateChange: schedule life
//! states/uavs/<uav>                       StateChange: online / offline
//! ```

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
pub const DISTANCE: &str = "plots/distance";
pub const TIMING: &str = "plots/timing";
pub const EVENTS: &str = "events";
pub const STATES: &str = "states";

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
        "{TIMING}/{uav}/{}/{}/{}/{}",
        spot.owner,
        spot.spot,
        method_name(method),
        edge.name()
    ))
}

/// Ground-truth time until entry or exit (simulations only).
pub fn true_timing(uav: &UavId, spot: &SpotRef, edge: Edge) -> EntityPath {
    EntityPath::from(format!("{TIMING}/{uav}/{}/{}/truth/{}", spot.owner, spot.spot, edge.name()))
}

pub fn spot_state(spot: &SpotRef) -> EntityPath {
    EntityPath::from(format!("{STATES}/spots/{}/{}", spot.owner, spot.spot))
}

pub fn schedule_state(visitor: &UavId, schedule: &ScheduleId) -> EntityPath {
    EntityPath::from(format!("{STATES}/schedules/{visitor}/{schedule}"))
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
