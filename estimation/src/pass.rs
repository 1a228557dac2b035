//! The one pass model: what an estimator is told about a spot pass, and the one constructor
//! that builds it from what a visitor knows.
//!
//! The agent's coordinator and the offline evaluator both call [`PassSetup::for_pass`] when
//! [`LockRule::holds`], with the same inputs: the visitor's own pose, devices and receiver,
//! and from the wire the spot announcement, the poses of the spot's owner and of the UAV whose
//! Wi-Wi master the devices are locked to (the *anchor*, usually the owner), and that master's
//! mount from the anchor's [`Devices`](ultraspot_protocol::Devices) message. Nothing else goes
//! in, so what is scored offline is what flies.
//!
//! ## Frames
//! The *track frame* is horizontal: `forward` along the visitor's velocity relative to the
//! anchor, `left` across it, and up. The along-track position ξ of the visitor's body centre
//! is measured from the spot centre: ξ = (P − C)·forward, negative while approaching. The
//! receiver is inside while ξ lies in the crossing interval the [`Footprint`] gives for the
//! track line; in the paper's geometry (track through the centre, beam across it) that is
//! |ξ| ≤ w. The anchor's master M sits at `spot_along_m` = (M − C)·forward along the track
//! (0 when the beam points straight across, as in the paper; 3 m for the second of the
//! ground-station spots, which are ranged against the first station's master).

use ultraspot_protocol::log::DeviceMount;
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Enu, EstimateMethod, FixKind, Footprint, IdError, Pose,
    SpotAnnouncement, UavId, WIWI_WAVELENGTH_M, WiWiSample,
};

use super::{
    FusionConfig, FusionEstimator, InputError, PaperConfig, PaperEstimator, PassEstimator, PositionConfig,
    PositionEstimator, SetupError,
};

/// An owner slower than this (horizontally) hovers: the paper's scenario 1, m/s.
pub const HOVER_SPEED_MPS: f64 = 0.3;

/// A spot placed σ metres off (a pose of plain GNSS) is looked for this many σ around its
/// footprint, by the ranking and by [`PassSetup::for_pass`] alike: a track that misses the
/// widened footprint misses the spot with 99.7 % odds or more along each axis. At 2σ a plain
/// GNSS error (whose vertical σ is often 1.5× the horizontal one the agent is given) still
/// moved the spot out of the widened footprint in 2 of 20 simulated fly-bys.
pub const PLACEMENT_SIGMAS: f64 = 3.0;

/// How far off `pose`'s position may be beyond the centimetres of RTK, 1σ per axis, m: none on
/// RTK, `gnss_sigma_m` on plain GNSS or without a fix.
pub fn placement_sigma_m(pose: &Pose, gnss_sigma_m: f64) -> f64 {
    if pose.fix == FixKind::Rtk { 0.0 } else { gnss_sigma_m }
}

/// Which of the paper's two flight scenarios a pass is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// Scenario 1: the owner hovers, the visitor flies past.
    OwnerHovering,
    /// Scenario 2: both fly at equal speed in opposite directions.
    CounterDirectional,
}

impl Scenario {
    /// How many times faster than the visitor the along-track gap closes: 1 when the owner
    /// hovers, 2 when both fly at equal speed towards each other.
    pub fn closing_factor(self) -> f64 {
        match self {
            Scenario::OwnerHovering => 1.0,
            Scenario::CounterDirectional => 2.0,
        }
    }

    /// The scenario of a pass whose owner moves at `velocity` (m/s).
    pub fn of_owner(velocity: &Enu) -> Scenario {
        if velocity.east.hypot(velocity.north) < HOVER_SPEED_MPS {
            Scenario::OwnerHovering
        } else {
            Scenario::CounterDirectional
        }
    }
}

/// The unit vectors of the track frame, ENU: both horizontal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackFrame {
    pub forward: Enu,
    pub left: Enu,
}

impl TrackFrame {
    /// The frame along the horizontal part of `course` (any length); `None` when it has none.
    pub fn along(course: &Enu) -> Option<TrackFrame> {
        let horizontal = Enu::new(course.east, course.north, 0.0);
        let speed = horizontal.norm();
        (speed > 1e-9).then(|| {
            let forward = horizontal.scale(1.0 / speed);
            TrackFrame { forward, left: Enu::new(-forward.north, forward.east, 0.0) }
        })
    }

    /// `v` as (along, left, up) components.
    pub fn components(&self, v: &Enu) -> (f64, f64, f64) {
        (v.dot(&self.forward), v.dot(&self.left), v.up)
    }
}

/// Geometry of the pass at the lock, in the track frame, with the track running through the
/// spot centre (see [`PassSetup::for_pass`]). Distances in m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassGeometry {
    /// Horizontal distance of the anchor's master from the visitor's track, m; positive when
    /// the master is on the visitor's left (paper: r = 5 m).
    pub lateral_offset_m: f64,
    /// The master's altitude minus the visitor's, m (paper: h = 5 m).
    pub height_offset_m: f64,
    /// Spot half-width w across the beam, m (paper: 0.9 m): the paper's method takes it as the
    /// along-track half-width.
    pub half_width_m: f64,
    /// Along-track position of the spot centre ahead of the master's, (C − M)·forward, m: 0
    /// when the beam points straight across the track.
    pub spot_along_m: f64,
    /// ξ of the visitor's body centre at which its receiver enters the footprint, m.
    pub entry_along_m: f64,
    /// ξ at which it leaves, m.
    pub exit_along_m: f64,
}

impl PassGeometry {
    /// The paper's geometry: h = 5 m, r = 5 m, w = 0.9 m, the spot straight across the track.
    pub const PAPER: PassGeometry = PassGeometry {
        lateral_offset_m: 5.0,
        height_offset_m: 5.0,
        half_width_m: 0.9,
        spot_along_m: 0.0,
        entry_along_m: -0.9,
        exit_along_m: 0.9,
    };

    /// Closest-approach ("safety") distance a = √(h² + r²), m.
    pub fn closest_approach_m(&self) -> f64 {
        self.lateral_offset_m.hypot(self.height_offset_m)
    }
}

/// The inter-UAV distance at the space-time lock, the paper's d0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeLock {
    /// When Wi-Wi phase tracking was locked.
    pub time: CommonTime,
    /// Body-centre distance from the visitor to the anchor at `time`, m.
    pub distance_m: f64,
    /// How fast that distance changes at `time`, m/s (negative: closing in), from the poses:
    /// phase tracking starts with the first report after the lock, up to a report period
    /// later, when the distance is already a few centimetres shorter.
    pub rate_mps: f64,
    /// The worse fix of the two positions `distance_m` comes from: centimetres on RTK,
    /// metres on plain GNSS.
    pub fix: FixKind,
}

impl RangeLock {
    /// d0 from satellite fixes of both UAVs as the paper computes it: haversine plus
    /// altitude. The lock instant is the later of the two fixes.
    pub fn from_fixes(
        anchor: &ultraspot_protocol::log::GnssFix,
        visitor: &ultraspot_protocol::log::GnssFix,
    ) -> Self {
        RangeLock {
            time: anchor.time.max(visitor.time),
            distance_m: anchor.geodetic().distance_m(&visitor.geodetic()),
            rate_mps: 0.0,
            fix: worse_fix(anchor.fix, visitor.fix),
        }
    }

    /// The distance at `time`, m, carried from the lock at its rate.
    pub fn distance_at(&self, time: CommonTime) -> f64 {
        self.distance_m + self.rate_mps * time.secs_since(self.time)
    }
}

/// The worse of two fixes: RTK only when both are.
pub fn worse_fix(a: FixKind, b: FixKind) -> FixKind {
    match (a, b) {
        (FixKind::Rtk, FixKind::Rtk) => FixKind::Rtk,
        (FixKind::None, _) | (_, FixKind::None) => FixKind::None,
        _ => FixKind::Gnss,
    }
}

/// How the paper's reference instant s (the start of the speed measurement) is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceInstant {
    /// s is the latest sample at least `lag_ns` before the prediction time t.
    Lag { lag_ns: i64 },
    /// s is the first sample at or after this instant.
    At(CommonTime),
}

/// The spot as the estimators place it: its footprint at the lock and how it moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotModel {
    /// Where the footprint was at the lock, m, ENU.
    pub footprint: Footprint,
    /// The centre relative to the owner's body centre at the lock, m, ENU.
    pub from_owner: Enu,
    /// Whether the owner carries the beam, so that the spot moves with it; a fixed spot stays
    /// at [`SpotModel::footprint`].
    pub carried: bool,
}

impl SpotModel {
    /// The footprint of `spot` with its owner's body centre at `owner`, m, ENU.
    pub fn of(spot: &SpotAnnouncement, owner: &Enu) -> SpotModel {
        let centre = spot.centre_with_owner_at(owner);
        SpotModel {
            footprint: Footprint::of(spot).centred_at(centre),
            from_owner: centre.sub(owner),
            carried: spot.transmitter_offset.is_some(),
        }
    }

    /// The spot centre while the owner's body centre is at `owner` (m, ENU); the centre at the
    /// lock when the spot is fixed or the owner's position unknown.
    pub fn centre(&self, owner: Option<&Enu>) -> Enu {
        match owner {
            Some(owner) if self.carried => owner.add(&self.from_owner),
            _ => self.footprint.centre,
        }
    }

    /// The ξ interval (of the visitor's body centre, m) in which the receiver is inside, for a
    /// track along `frame` whose body centre passes the spot centre at `across_left` m to its
    /// left and `across_up` m above it, with the receiver `receiver` (m, ENU) from the body
    /// centre. `None` when the track misses the footprint.
    pub fn crossing(
        &self,
        frame: &TrackFrame,
        across_left: f64,
        across_up: f64,
        receiver: &Enu,
    ) -> Option<(f64, f64)> {
        let at_origin = self.footprint.centred_at(Enu::ZERO);
        let from = frame.left.scale(across_left).add(&Enu::new(0.0, 0.0, across_up)).add(receiver);
        at_origin.line_interval(&from, &frame.forward).filter(|(lo, hi)| lo.is_finite() && hi.is_finite())
    }
}

/// When a Wi-Wi pass estimator starts (the paper's space-time lock). The agent's coordinator
/// and the offline evaluator apply this one rule, to every spot on the route alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockRule {
    /// The anchor is this close, m: the paper locks at d0 = 50.5 m, a few tens of seconds
    /// before the spot, long enough for the filter to learn the approach.
    pub range_m: f64,
    /// The visitor moves at least this fast, horizontally, over the ground and relative to the
    /// anchor, m/s: a hovering UAV's velocity is the wind's, in any direction, and says
    /// nothing of the track.
    pub min_speed_mps: f64,
}

impl Default for LockRule {
    fn default() -> Self {
        LockRule { range_m: 60.0, min_speed_mps: 0.5 }
    }
}

impl LockRule {
    /// Whether an estimator may lock now, from the latest poses of the visitor and the anchor.
    pub fn holds(&self, visitor: &Pose, anchor: &Pose) -> bool {
        let horizontal = |v: &Enu| v.east.hypot(v.north);
        visitor.position.distance(&anchor.position) <= self.range_m
            && horizontal(&visitor.velocity) >= self.min_speed_mps
            && horizontal(&visitor.velocity.sub(&anchor.velocity)) >= self.min_speed_mps
    }
}

/// What a visitor knows about a pass when the [`LockRule`] holds: its own configuration and
/// pose, and what the wire told it. The input of [`PassSetup::for_pass`].
#[derive(Debug, Clone, Copy)]
pub struct PassInputs<'a> {
    /// The visitor's latest pose.
    pub visitor: &'a Pose,
    /// The visitor's Wi-Wi devices locked to the anchor's master.
    pub devices: &'a [DeviceMount],
    /// The visitor's 60 GHz receiver from its body centre, m, body frame.
    pub receiver: BodyVector,
    /// Wi-Wi carrier wavelength, m.
    pub lambda_m: f64,
    /// The owner's latest announcement of the spot.
    pub spot: &'a SpotAnnouncement,
    /// The owner's latest pose.
    pub owner: &'a Pose,
    /// The latest pose of the UAV whose master the devices are locked to (often the owner).
    pub anchor: &'a Pose,
    /// That master's antenna from the anchor's body centre, m, body frame (its `Devices`).
    pub master: BodyVector,
    /// How far off a plain GNSS pose's position may be, 1σ per axis, m: the pass is one if
    /// the course comes within [`PLACEMENT_SIGMAS`] of the footprint (both errors combined)
    /// when a pose is not RTK, as the ranking looks for it.
    pub gnss_sigma_m: f64,
}

/// Everything an estimator must know about one pass, built from plain values.
///
/// The agent and the evaluator build it with [`PassSetup::for_pass`]; tests of one estimator
/// may start from [`PassSetup::paper`]. It holds no sensor data.
#[derive(Debug, Clone, PartialEq)]
pub struct PassSetup {
    /// The UAV whose spot is passed (the paper's UAV-A).
    pub owner: UavId,
    /// The UAV whose Wi-Wi master the visitor's devices are locked to: their ranges end there.
    pub anchor: UavId,
    /// The UAV making the prediction (UAV-B, the device mounts below).
    pub visitor: UavId,
    /// Wi-Wi carrier wavelength λ, m.
    pub lambda_m: f64,
    pub spot: SpotModel,
    /// The track frame of the pass, fixed at the lock: along the line from the visitor to the
    /// spot centre.
    pub frame: TrackFrame,
    pub geometry: PassGeometry,
    pub scenario: Scenario,
    pub lock: RangeLock,
    /// The visitor's Wi-Wi devices and their antenna offsets from the body centre.
    pub devices: Vec<DeviceMount>,
    /// The anchor's Wi-Wi master antenna from its body centre, body frame, m: ranges end
    /// there, poses at the body centre.
    pub master: BodyVector,
    /// The visitor's 60 GHz receiver from its body centre, body frame, m: entry and exit are
    /// when it crosses the footprint.
    pub receiver: BodyVector,
    /// Reference instant s of the paper's speed estimate.
    pub reference: ReferenceInstant,
}

/// Half the side of the paper's square of device mounts, m (a 0.6 m rectangle).
pub const PAPER_MOUNT_HALF_SIDE_M: f64 = 0.3;

/// The paper's v_s is taken over the ranges 1 s apart.
const PAPER_REFERENCE_LAG_NS: i64 = 1_000_000_000;

impl PassSetup {
    /// The paper's pass: its geometry (the visitor flies along east, the owner 5 m to its right
    /// and 5 m above, its master at its centre), λ of Wi-Wi, a 1 s reference lag, and four
    /// devices `wiwi-01`…`wiwi-04` at (±0.3 m, ±0.3 m) in the body frame.
    pub fn paper(
        owner: UavId,
        visitor: UavId,
        scenario: Scenario,
        lock: RangeLock,
    ) -> Result<PassSetup, SetupError> {
        let h = PAPER_MOUNT_HALF_SIDE_M;
        let corners = [(h, h), (h, -h), (-h, -h), (-h, h)];
        let devices = corners
            .iter()
            .enumerate()
            .map(|(i, &(forward, left))| {
                Ok(DeviceMount {
                    uav: visitor.clone(),
                    device: DeviceId::new(format!("wiwi-{:02}", i + 1))?,
                    offset: BodyVector::new(forward, left, 0.0),
                })
            })
            .collect::<Result<Vec<_>, IdError>>()?;
        // The visitor flies along east through the origin, the owner (and its master) hovers
        // at (0, r, h) and points its beam at the origin: the spot is straight across.
        let geometry = PassGeometry::PAPER;
        let owner_at = Enu::new(0.0, geometry.lateral_offset_m, geometry.height_offset_m);
        let spot = SpotModel {
            footprint: Footprint::new(owner_at, Enu::ZERO, geometry.half_width_m, 1.0),
            from_owner: owner_at.scale(-1.0),
            carried: true,
        };
        Ok(PassSetup {
            anchor: owner.clone(),
            owner,
            visitor,
            lambda_m: WIWI_WAVELENGTH_M,
            spot,
            frame: TrackFrame { forward: Enu::new(1.0, 0.0, 0.0), left: Enu::new(0.0, 1.0, 0.0) },
            geometry,
            scenario,
            lock,
            devices,
            master: BodyVector::default(),
            receiver: BodyVector::default(),
            reference: ReferenceInstant::Lag { lag_ns: PAPER_REFERENCE_LAG_NS },
        })
    }

    /// The one constructor of a pass from what a visitor knows (see the module docs): the
    /// track frame from the visitor's velocity relative to the anchor, the spot placed from
    /// the owner's pose, the master from the anchor's pose and mount, d0 the body-centre
    /// distance of the two poses, the crossing of the receiver along the track.
    pub fn for_pass(inputs: &PassInputs<'_>) -> Result<PassSetup, SetupError> {
        let PassInputs { visitor, owner, anchor, spot, .. } = *inputs;
        let course =
            TrackFrame::along(&visitor.velocity.sub(&anchor.velocity)).ok_or(SetupError::NoRelativeMotion)?;
        // The anchor's and the owner's poses arrive over the network, a little behind the
        // visitor's own: carry them to its instant.
        let at_visitor =
            |pose: &Pose| pose.position.add(&pose.velocity.scale(visitor.time.secs_since(pose.time)));
        let (owner_position, anchor_position) = (at_visitor(owner), at_visitor(anchor));
        let model = SpotModel::of(spot, &owner_position);
        let centre = model.footprint.centre;
        let master = anchor_position.add(&anchor.orientation.rotate(&inputs.master));
        let receiver = visitor.orientation.rotate(&inputs.receiver);
        // The pass is one if the visitor's course takes its receiver into the footprint, or
        // near enough to it for the poses' errors.
        let (_, body_left, body_up) = course.components(&visitor.position.sub(&centre));
        let owner_sigma_m = if spot.transmitter_offset.is_some() {
            placement_sigma_m(owner, inputs.gnss_sigma_m)
        } else {
            0.0
        };
        let sigma_m = placement_sigma_m(visitor, inputs.gnss_sigma_m).hypot(owner_sigma_m);
        let margin_m = PLACEMENT_SIGMAS * sigma_m;
        let widened = SpotModel { footprint: model.footprint.widened(margin_m), ..model };
        widened.crossing(&course, body_left, body_up, &receiver).ok_or(SetupError::MissesSpot)?;
        // The track is then taken to run through the spot centre, as a route to a spot is
        // planned: 50 m out, a course 1° off (a gust, the first second of flight) would put it
        // 0.9 m to the side and move h, r and the crossing by as much, and a wind-blown
        // altitude would move h by centimetres, which the paper's √(d² − a²) turns into tens
        // of milliseconds near the spot; the line to the centre holds them to the spot's own
        // geometry, as the paper's h and r are.
        let frame = TrackFrame::along(&centre.sub(&visitor.position)).unwrap_or(course);
        let (body_along, _, _) = frame.components(&visitor.position.sub(&centre));
        let (_, lateral_offset_m, height_offset_m) = frame.components(&master.sub(&centre));
        let (entry_along_m, exit_along_m) =
            model.crossing(&frame, 0.0, 0.0, &receiver).ok_or(SetupError::MissesSpot)?;
        if exit_along_m <= body_along || frame.forward.dot(&course.forward) <= 0.0 {
            return Err(SetupError::PassBehind);
        }
        let setup = PassSetup {
            owner: spot.owner.clone(),
            anchor: anchor.uav.clone(),
            visitor: visitor.uav.clone(),
            lambda_m: inputs.lambda_m,
            spot: model,
            frame,
            geometry: PassGeometry {
                lateral_offset_m,
                height_offset_m,
                half_width_m: spot.half_width_m,
                spot_along_m: centre.sub(&master).dot(&frame.forward),
                entry_along_m,
                exit_along_m,
            },
            scenario: Scenario::of_owner(&owner.velocity),
            lock: {
                let line = visitor.position.sub(&anchor_position);
                let distance_m = line.norm();
                let rate_mps = line.dot(&visitor.velocity.sub(&anchor.velocity)) / distance_m.max(1e-9);
                RangeLock {
                    time: visitor.time,
                    distance_m,
                    rate_mps,
                    fix: worse_fix(visitor.fix, anchor.fix),
                }
            },
            devices: inputs.devices.to_vec(),
            master: inputs.master,
            receiver: inputs.receiver,
            reference: ReferenceInstant::Lag { lag_ns: PAPER_REFERENCE_LAG_NS },
        };
        setup.validate()?;
        Ok(setup)
    }

    /// Index of `device` in [`PassSetup::devices`], if the sample belongs to this pass.
    pub fn device_index(&self, sample: &WiWiSample) -> Option<usize> {
        if sample.uav != self.visitor || sample.peer != self.anchor {
            return None;
        }
        self.devices.iter().position(|m| m.device == sample.device)
    }

    /// Whether a Wi-Wi estimator takes `sample`: the index of its device when it does, `None`
    /// for samples from before the lock (phase tracking had not started), an error for samples
    /// of another pass or with non-finite values.
    pub fn admit(&self, sample: &WiWiSample) -> Result<Option<usize>, InputError> {
        let index = self.device_index(sample).ok_or(InputError::NotInPass)?;
        if !sample.phase_rad.is_finite() || !sample.rssi_dbm.is_finite() {
            return Err(InputError::Invalid);
        }
        Ok((sample.time >= self.lock.time).then_some(index))
    }

    /// Checks the plain values; every estimator constructor calls it.
    pub fn validate(&self) -> Result<(), SetupError> {
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SetupError::NotPositive { field, value })
            }
        };
        positive("lambda_m", self.lambda_m)?;
        positive("half_width_m", self.geometry.half_width_m)?;
        positive("closest_approach_m", self.geometry.closest_approach_m())?;
        positive("lock.distance_m", self.lock.distance_m)?;
        positive("crossing length", self.geometry.exit_along_m - self.geometry.entry_along_m)?;
        if self.lock.distance_m < self.geometry.closest_approach_m() {
            return Err(SetupError::LockInsideClosestApproach {
                lock_m: self.lock.distance_m,
                closest_m: self.geometry.closest_approach_m(),
            });
        }
        if let ReferenceInstant::Lag { lag_ns } = self.reference {
            positive("reference lag_ns", lag_ns as f64)?;
        }
        Ok(())
    }

    /// Builds the estimator for `method` with its part of `params`.
    pub fn build(
        &self,
        method: EstimateMethod,
        params: &EstimatorParams,
    ) -> Result<Box<dyn PassEstimator + Send>, SetupError> {
        Ok(match method {
            EstimateMethod::PaperHovering | EstimateMethod::PaperCounterDirectional => {
                Box::new(PaperEstimator::new(self, params.paper)?)
            }
            EstimateMethod::Fusion => Box::new(FusionEstimator::new(self, params.fusion)?),
            EstimateMethod::Rtk => Box::new(PositionEstimator::new(self, FixKind::Rtk, params.position)?),
            EstimateMethod::Gnss => Box::new(PositionEstimator::new(self, FixKind::Gnss, params.position)?),
            other => return Err(SetupError::UnsupportedMethod(other)),
        })
    }
}

/// The parameters of every estimator a pass may be given: the agent's `[estimation]` settings,
/// and the same for the offline scoring, so that what is scored is what flies.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EstimatorParams {
    pub paper: PaperConfig,
    pub fusion: FusionConfig,
    pub position: PositionConfig,
}

#[cfg(test)]
mod tests {
    use super::*;
    use ultraspot_protocol::{Quaternion, SpotId};

    fn uav(id: &str) -> UavId {
        UavId::new(id).unwrap()
    }

    fn pose(id: &str, position: Enu, velocity: Enu) -> Pose {
        Pose {
            uav: uav(id),
            time: CommonTime::from_nanos(7_000_000_000),
            position,
            orientation: Quaternion::IDENTITY,
            velocity,
            fix: FixKind::Rtk,
        }
    }

    /// The hover fly-by: a hovers at (0, 0, 50) with its beam through (0, 5, 55), carried, its
    /// master 0.1 m below its centre; b flies east at north 5, up 55.
    fn announcement(owner: &str, east: f64) -> SpotAnnouncement {
        SpotAnnouncement {
            owner: uav(owner),
            spot: SpotId::new("s1").unwrap(),
            epoch: 1,
            beam_origin: Enu::new(east, 0.0, 50.0),
            centre: Enu::new(east, 5.0, 55.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: CommonTime::EPOCH,
            valid_until: CommonTime::from_nanos(i64::MAX / 2),
            withdrawn: false,
            transmitter_offset: Some(Enu::ZERO),
        }
    }

    fn inputs<'a>(
        visitor: &'a Pose,
        owner: &'a Pose,
        anchor: &'a Pose,
        spot: &'a SpotAnnouncement,
    ) -> PassInputs<'a> {
        PassInputs {
            visitor,
            devices: &[],
            receiver: BodyVector::default(),
            lambda_m: WIWI_WAVELENGTH_M,
            spot,
            owner,
            anchor,
            master: BodyVector::new(0.0, 0.0, -0.1),
            gnss_sigma_m: 2.0,
        }
    }

    #[test]
    fn the_hover_flyby_has_the_papers_h_r_and_d0_measured_to_the_master() {
        let visitor = pose("b", Enu::new(-49.5, 5.0, 55.0), Enu::new(1.0, 0.0, 0.0));
        let owner = pose("a", Enu::new(0.0, 0.0, 50.0), Enu::ZERO);
        let spot = announcement("a", 0.0);
        let setup = PassSetup::for_pass(&inputs(&visitor, &owner, &owner, &spot)).unwrap();
        let g = setup.geometry;
        // The master is 5 m to the right (negative left) and 5.1 m below the track.
        assert!((g.lateral_offset_m + 5.0).abs() < 1e-12 && (g.height_offset_m + 5.1).abs() < 1e-12, "{g:?}");
        assert!(g.spot_along_m.abs() < 1e-12);
        assert!((g.entry_along_m + 0.9).abs() < 1e-12 && (g.exit_along_m - 0.9).abs() < 1e-12, "{g:?}");
        // d0 between body centres: √(49.5² + 5² + 5²).
        assert!((setup.lock.distance_m - (49.5f64.powi(2) + 50.0).sqrt()).abs() < 1e-12);
        assert_eq!((setup.scenario, &setup.anchor), (Scenario::OwnerHovering, &uav("a")));
        // A course 1° off (a gust, the first second of flight) barely moves h and r: they are
        // taken across the track at the spot, not 50 m out where 1° is 0.9 m.
        let swung = Pose { velocity: Enu::new(1.0, 1f64.to_radians().tan(), 0.0), ..visitor };
        let g = PassSetup::for_pass(&inputs(&swung, &owner, &owner, &spot)).unwrap().geometry;
        assert!((g.lateral_offset_m + 5.0).abs() < 1e-3, "{g:?}");
        assert!((g.entry_along_m + 0.9).abs() < 1e-3, "{g:?}");
    }

    #[test]
    fn a_ground_spot_ranged_against_another_stations_master_lies_ahead_of_it() {
        // c's spot 3 m east of a, whose master the visitor's devices lock to.
        let visitor = pose("b", Enu::new(-40.0, 5.0, 5.0), Enu::new(1.0, 0.0, 0.0));
        let (a, c) = (pose("a", Enu::ZERO, Enu::ZERO), pose("c", Enu::new(3.0, 0.0, 0.0), Enu::ZERO));
        let spot = announcement("c", 3.0);
        let setup = PassSetup::for_pass(&inputs(&visitor, &c, &a, &spot)).unwrap();
        assert_eq!((&setup.owner, &setup.anchor), (&uav("c"), &uav("a")));
        assert!((setup.geometry.spot_along_m - 3.0).abs() < 1e-12, "{:?}", setup.geometry);
        // Past the spot (its exit behind the visitor), no pass.
        let past = pose("b", Enu::new(4.0, 5.0, 5.0), Enu::new(1.0, 0.0, 0.0));
        assert_eq!(PassSetup::for_pass(&inputs(&past, &c, &a, &spot)), Err(SetupError::PassBehind));
        // 2 m above the beam, the track misses it.
        let above = pose("b", Enu::new(-40.0, 5.0, 7.0), Enu::new(1.0, 0.0, 0.0));
        assert_eq!(PassSetup::for_pass(&inputs(&above, &c, &a, &spot)), Err(SetupError::MissesSpot));
        // On plain GNSS that pose may be metres off: within 3σ = 6 m of the footprint (c is
        // on RTK, so the visitor's σ alone) it is a pass, locked with d0 as uncertain as a GNSS
        // fix. 12 m above the centre the track is 8.5 m along the beam from it, beyond the
        // widened half-depth of 7 m: no pass.
        let gnss = Pose { fix: FixKind::Gnss, ..above };
        let setup = PassSetup::for_pass(&inputs(&gnss, &c, &a, &spot)).unwrap();
        assert_eq!(setup.lock.fix, FixKind::Gnss);
        let far = pose("b", Enu::new(-40.0, 5.0, 17.0), Enu::new(1.0, 0.0, 0.0));
        let far = Pose { fix: FixKind::Gnss, ..far };
        assert_eq!(PassSetup::for_pass(&inputs(&far, &c, &a, &spot)), Err(SetupError::MissesSpot));
    }

    #[test]
    fn a_receiver_forward_of_the_centre_enters_earlier_by_its_offset() {
        let visitor = pose("b", Enu::new(-40.0, 5.0, 55.0), Enu::new(1.0, 0.0, 0.0));
        let owner = pose("a", Enu::new(0.0, 0.0, 50.0), Enu::ZERO);
        let spot = announcement("a", 0.0);
        let setup = PassSetup::for_pass(&PassInputs {
            receiver: BodyVector::new(0.2, 0.0, 0.0),
            ..inputs(&visitor, &owner, &owner, &spot)
        })
        .unwrap();
        assert!((setup.geometry.entry_along_m + 1.1).abs() < 1e-12, "{:?}", setup.geometry);
    }

    #[test]
    fn the_lock_waits_for_motion_and_range() {
        let rule = LockRule::default();
        let owner = pose("a", Enu::new(0.0, 0.0, 50.0), Enu::ZERO);
        let hovering = pose("b", Enu::new(-50.0, 5.0, 55.0), Enu::new(0.1, 0.05, 0.0));
        let moving = Pose { velocity: Enu::new(0.6, 0.0, 0.0), ..hovering.clone() };
        let far = Pose { position: Enu::new(-70.0, 5.0, 55.0), ..moving.clone() };
        assert!(!rule.holds(&hovering, &owner) && rule.holds(&moving, &owner) && !rule.holds(&far, &owner));
        // Flying alongside the owner at the same velocity is no pass either.
        let alongside = Pose { velocity: moving.velocity, ..owner.clone() };
        assert!(!rule.holds(&moving, &alongside));
    }
}
