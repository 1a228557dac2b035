//! From protocol messages and log records to Rerun entities.
//!
//! [`SwarmView`] is fed one message or record at a time, in any source's order (simulation,
//! replay, live Zenoh), and logs what changed. It keeps only what a drawing needs from earlier
//! messages: each UAV's last pose and decimated trail, device offsets, each spot's latest
//! announcement and shown state, each visitor's latest plan, and each schedule's state.
//!
//! Every entity is logged at the common-clock instant the message is about (the
//! [`paths::COMMON_TIME`] timeline). Messages without a time of their own (schedule requests
//! and replies, spot announcements, a bridge's liveliness changes) are logged at the latest
//! instant seen so far; liveliness seen before any message waits for the first one, so that
//! nothing is stamped on another clock than the swarm's.
//!
//! The timing plots show instants as seconds since the first instant of the recording: each
//! method's predicted entry and exit with ±σ, the proposed and committed windows' edges, the
//! edges fired and the true entry and exit are horizontal lines on one scale. A prediction
//! whose σ is beyond [`MAX_PLOTTED_SIGMA_NS`] is not plotted: it says nothing yet.
//!
//! Throughput: per message a handful of small rows; trails are re-logged only after the UAV
//! moved [`TRAIL_STEP_M`] and at most every [`TRAIL_PERIOD_NS`], so a UAV at 50 Hz poses
//! costs a few rows per second, not a growing line per pose.

use std::collections::btree_map::Entry;
use std::collections::{BTreeMap, BTreeSet, HashSet};

use rerun::{EntityPath, RecordingStream, TextLogLevel};
use ultraspot_estimation::phase::ContinuityUnwrapper;
use ultraspot_protocol::lifecycle::{PeerChange, Role, ScheduleChange, ScheduleRecord};
use ultraspot_protocol::log::{GnssFix, LogMeta, LogRecord, Truth};
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Enu, Estimate, FixKind, Geodetic, Plan, PlanEntry, PlanStatus, Pose,
    ScheduleId, ScheduleStep, SpotAnnouncement, SpotRef, TriggerEdge, TriggerEvent, UavId, WIWI_WAVELENGTH_M,
    WiWiSample, Window,
};

use crate::paths::{self, Edge, RangeSeries, WindowSeries};
use crate::shapes::{self, Cone, to_f32};
use crate::state::{ScheduleState, SpotState};
use crate::style;
use crate::wire::WireMessage;

/// A trail gets a new point once the UAV is this far from the last one, m.
pub const TRAIL_STEP_M: f64 = 0.25;
/// Shortest interval between two re-logs of a trail, ns.
pub const TRAIL_PERIOD_NS: i64 = 500_000_000;
/// Longest trail kept, points: 500 m at [`TRAIL_STEP_M`]; older points are dropped.
pub const MAX_TRAIL_POINTS: usize = 2000;
/// Span of the recent trail, ns: long enough to show where a visitor comes from, short
/// enough that a view of the recent trails frames the pass rather than the whole flight.
pub const RECENT_TRAIL_NS: i64 = 10_000_000_000;
/// Widest σ of a predicted entry or exit that is plotted, ns: an estimate before the lock or
/// minutes away carries seconds of σ, and plotted it would squash every other line.
pub const MAX_PLOTTED_SIGMA_NS: i64 = 2_000_000_000;
/// A Wi-Wi device silent for longer than this is tracked afresh from the poses, ns: over such a
/// gap the phase may have wrapped any number of times.
pub const RANGE_GAP_NS: i64 = 1_000_000_000;

/// The state needed to draw a swarm incrementally. See the [module docs](self).
#[derive(Debug, Default)]
pub struct SwarmView {
    uavs: BTreeMap<UavId, UavTrack>,
    spots: BTreeMap<SpotRef, SpotTrack>,
    plans: BTreeMap<UavId, Vec<PlanEntry>>,
    schedules: BTreeMap<(UavId, ScheduleId), ScheduleTrack>,
    /// ENU origin from the log's `meta` record, for GNSS fixes.
    origin: Option<Geodetic>,
    /// Entities whose static style was logged already.
    styled: HashSet<EntityPath>,
    /// Latest common-clock instant of any message.
    now: Option<CommonTime>,
    /// First instant of the recording: the zero of the timing plots.
    start: Option<CommonTime>,
    /// Liveliness changes heard before any message had a time, in order.
    pending_liveliness: Vec<(UavId, bool)>,
    /// Whether each visitor is inside each spot it has been inside of, as last shown.
    inside_shown: BTreeMap<(UavId, SpotRef), bool>,
    world_logged: bool,
}

#[derive(Debug)]
struct UavTrack {
    /// Order of first appearance: picks the colour.
    index: usize,
    first_seen: Option<CommonTime>,
    pose: Option<Pose>,
    /// Trail points and the instants they were reached.
    trail: Vec<(CommonTime, [f32; 3])>,
    last_trail_point: Option<Enu>,
    trail_logged_at: Option<CommonTime>,
    /// Wi-Wi devices in order of appearance; the offset is known from a `meta` record.
    devices: Vec<(DeviceId, Option<BodyVector>)>,
    /// Range tracking of each device from its phase.
    ranges: BTreeMap<DeviceId, RangeTrack>,
    /// UAVs whose masters this UAV's devices are locked to.
    peers: BTreeSet<UavId>,
}

#[derive(Debug)]
struct SpotTrack {
    announcement: SpotAnnouncement,
    /// Visitors inside the spot at their latest pose.
    inside: BTreeSet<UavId>,
    shown: Option<SpotState>,
    /// The announcement moved or resized since the spot was last drawn.
    redraw: bool,
}

#[derive(Debug)]
struct ScheduleTrack {
    spot: Option<SpotRef>,
    state: ScheduleState,
    /// The latest window proposed, countered or committed.
    window: Option<Window>,
    /// Both sides committed: later windows are reshapes of the committed one.
    committed: bool,
}

impl ScheduleTrack {
    fn new(state: ScheduleState) -> ScheduleTrack {
        ScheduleTrack { spot: None, state, window: None, committed: false }
    }
}

/// One device's range to its master from the phase, kept continuous by the paper's rule (a
/// jump of more than π between two samples is a wrap), anchored to the poses' range at the
/// first sample and again after a gap or once it strayed half a wavelength (a slip).
#[derive(Debug)]
struct RangeTrack {
    unwrapper: ContinuityUnwrapper,
    last: CommonTime,
}

/// What [`SwarmView`] can fail on: only the Rerun sink.
pub type Result<T> = std::result::Result<T, rerun::RecordingStreamError>;

impl SwarmView {
    pub fn new() -> SwarmView {
        SwarmView::default()
    }

    /// Logs one flight-log record: the wire messages it carries, plus what only logs have
    /// (device offsets, GNSS fixes, ground truth, an agent's peers coming and going).
    pub fn log_record(&mut self, rec: &RecordingStream, record: &LogRecord) -> Result<()> {
        match record {
            LogRecord::Meta(meta) => self.meta(rec, meta),
            LogRecord::Pose(pose) => self.pose(rec, pose),
            LogRecord::Gnss(fix) => self.gnss(rec, fix),
            LogRecord::Wiwi(sample) => self.wiwi(rec, sample),
            LogRecord::Spot(spot) => self.spot(rec, spot),
            LogRecord::Truth(truth) => self.truth(rec, truth),
            // An agent's own log: what it published, and its peers coming and going.
            LogRecord::Estimate(estimate) => self.estimate(rec, estimate),
            LogRecord::Fired(trigger) => self.trigger(rec, trigger),
            LogRecord::Peer(peer) => match peer.change {
                PeerChange::Alive => self.log_liveliness(rec, &peer.peer, true, Some(peer.time)),
                PeerChange::Lost => self.log_liveliness(rec, &peer.peer, false, Some(peer.time)),
                PeerChange::ClocksDisagree { .. } | PeerChange::ClocksAgree { .. } => Ok(()),
            },
            LogRecord::Schedule(record) => self.schedule_record(rec, record),
            LogRecord::Armed(armed) => {
                self.advance(rec, armed.time)?;
                self.plot_window(rec, &armed.window, WindowSeries::Committed, armed.time)
            }
            LogRecord::Devices(_) | LogRecord::Request(_) | LogRecord::Summary(_) => Ok(()),
        }
    }

    /// Logs one message received from the swarm.
    pub fn log_message(&mut self, rec: &RecordingStream, message: &WireMessage) -> Result<()> {
        match message {
            WireMessage::Pose(pose) => self.pose(rec, pose),
            WireMessage::WiWi(sample) => self.wiwi(rec, sample),
            WireMessage::Spot(spot) => self.spot(rec, spot),
            WireMessage::Estimate(estimate) => self.estimate(rec, estimate),
            WireMessage::Plan(plan) => self.plan(rec, plan),
            WireMessage::Trigger(trigger) => self.trigger(rec, trigger),
        }
    }

    /// Marks a UAV online or offline (its liveliness token appeared or went away) at `time`,
    /// or, without one (a live bridge), at the latest instant of the swarm's clock seen: the
    /// first message's if none came yet.
    pub fn log_liveliness(
        &mut self,
        rec: &RecordingStream,
        uav: &UavId,
        online: bool,
        time: Option<CommonTime>,
    ) -> Result<()> {
        let Some(time) = time.or(self.now) else {
            self.pending_liveliness.push((uav.clone(), online));
            return Ok(());
        };
        self.ensure_uav(rec, uav)?;
        // Not through `advance`: a change of liveliness must not expire spots or move the clock.
        set_time(rec, time);
        let path = paths::uav_state(uav);
        if self.styled.insert(path.clone()) {
            rec.log_static(
                path.clone(),
                &rerun::StateConfiguration::new()
                    .with_values(["online", "offline"])
                    .with_colors([style::liveliness(true), style::liveliness(false)]),
            )?;
        }
        let state = if online { "online" } else { "offline" };
        rec.log(path, &rerun::StateChange::single(state))?;
        let level = if online { TextLogLevel::INFO } else { TextLogLevel::WARN };
        event(rec, level, format!("{uav} is {state}"))
    }

    fn meta(&mut self, rec: &RecordingStream, meta: &LogMeta) -> Result<()> {
        self.origin = Some(meta.origin);
        for uav in &meta.uavs {
            self.ensure_uav(rec, uav)?;
        }
        for mount in &meta.devices {
            let track = self.ensure_uav(rec, &mount.uav)?;
            match track.devices.iter_mut().find(|(id, _)| *id == mount.device) {
                Some((_, offset)) => *offset = Some(mount.offset),
                None => track.devices.push((mount.device.clone(), Some(mount.offset))),
            }
        }
        for uav in meta.devices.iter().map(|m| &m.uav).collect::<BTreeSet<_>>() {
            self.log_antennas(rec, uav)?;
        }
        Ok(())
    }

    fn pose(&mut self, rec: &RecordingStream, pose: &Pose) -> Result<()> {
        let track = self.ensure_uav(rec, &pose.uav)?;
        track.first_seen.get_or_insert(pose.time);
        track.pose = Some(pose.clone());
        self.advance(rec, pose.time)?;
        let q = &pose.orientation;
        rec.log(
            paths::uav(&pose.uav),
            &rerun::Transform3D::from_translation_rotation(
                to_f32(&pose.position),
                rerun::Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32]),
            ),
        )?;
        self.extend_trail(rec, pose)?;
        self.log_pose_distances(rec, &pose.uav)?;

        // (spot, inside now, changed): the spots this UAV is in or just left.
        let mut changes = Vec::new();
        for (key, spot) in &mut self.spots {
            if spot.announcement.owner != pose.uav {
                let inside = shapes::inside_spot(&spot.announcement, &pose.position);
                let changed =
                    if inside { spot.inside.insert(pose.uav.clone()) } else { spot.inside.remove(&pose.uav) };
                if inside || changed {
                    changes.push((key.clone(), inside, changed));
                }
            }
        }
        for (spot, inside, changed) in changes {
            if changed {
                self.log_inside(rec, &pose.uav, &spot, inside, pose.time)?;
            }
            if !inside {
                continue;
            }
            let path = paths::inside_timing(&pose.uav, &spot);
            let name = format!("{} inside {}", pose.uav, spot_name(&spot));
            self.style_series(rec, &path, &[(&name, style::spot(SpotState::Active), style::INSIDE_WIDTH)])?;
            rec.log(path, &rerun::Scalars::single(self.since_start(pose.time)))?;
        }
        self.refresh_spots(rec)
    }

    /// The visitor's lane of a spot: it starts `outside` where its track did, the first time it
    /// goes in, so that only the spots it flies through get a lane.
    fn log_inside(
        &mut self,
        rec: &RecordingStream,
        visitor: &UavId,
        spot: &SpotRef,
        inside: bool,
        time: CommonTime,
    ) -> Result<()> {
        let path = paths::inside_state(visitor, spot);
        if self.inside_shown.insert((visitor.clone(), spot.clone()), inside).is_none() {
            if !inside {
                return Ok(());
            }
            rec.log_static(
                path.clone(),
                &rerun::StateConfiguration::new()
                    .with_values(["inside", "outside"])
                    .with_colors([style::spot(SpotState::Active), style::outside()]),
            )?;
            if let Some(first) = self.uavs.get(visitor).and_then(|t| t.first_seen).filter(|t| *t < time) {
                set_time(rec, first);
                rec.log(path.clone(), &rerun::StateChange::single("outside"))?;
                set_time(rec, time);
            }
        }
        rec.log(path, &rerun::StateChange::single(if inside { "inside" } else { "outside" }))
    }

    fn extend_trail(&mut self, rec: &RecordingStream, pose: &Pose) -> Result<()> {
        let track = self.ensure_uav(rec, &pose.uav)?;
        if track.last_trail_point.is_some_and(|p| p.distance(&pose.position) < TRAIL_STEP_M) {
            return Ok(());
        }
        track.last_trail_point = Some(pose.position);
        track.trail.push((pose.time, to_f32(&pose.position)));
        if track.trail.len() > MAX_TRAIL_POINTS {
            track.trail.drain(..track.trail.len() - MAX_TRAIL_POINTS);
        }
        if track.trail_logged_at.is_some_and(|t| pose.time.nanos_since(t) < TRAIL_PERIOD_NS) {
            return Ok(());
        }
        track.trail_logged_at = Some(pose.time);
        let color = style::uav(track.index);
        let recent_from = track.trail.partition_point(|(t, _)| pose.time.nanos_since(*t) > RECENT_TRAIL_NS);
        let points = |from: usize| track.trail[from..].iter().map(|(_, p)| *p).collect::<Vec<_>>();
        rec.log(
            paths::trail(&pose.uav),
            &rerun::LineStrips3D::new([points(0)]).with_colors([color]).with_radii([style::TRAIL_RADIUS_M]),
        )?;
        rec.log(
            paths::recent_trail(&pose.uav),
            &rerun::LineStrips3D::new([points(recent_from)])
                .with_colors([color])
                .with_radii([style::RECENT_TRAIL_RADIUS_M]),
        )
    }

    /// Body-centre distance from `uav` to each UAV its devices listen to: the geometric
    /// reference that estimated distances are plotted against, at the visitor's pose rate.
    fn log_pose_distances(&mut self, rec: &RecordingStream, uav: &UavId) -> Result<()> {
        let Some(peers) = self.uavs.get(uav).map(|t| t.peers.clone()) else { return Ok(()) };
        for peer in peers {
            let (Some(a), Some(b)) = (self.position(uav), self.position(&peer)) else { continue };
            let path = paths::pose_distance(uav, &peer);
            let name = format!("poses: {uav} to {peer}, body centres");
            self.style_series(rec, &path, &[(&name, style::truth(), style::SERIES_WIDTH)])?;
            rec.log(path, &rerun::Scalars::single(a.distance(&b)))?;
        }
        Ok(())
    }

    fn gnss(&mut self, rec: &RecordingStream, fix: &GnssFix) -> Result<()> {
        let Some(origin) = self.origin else { return Ok(()) };
        let color = style::uav(self.ensure_uav(rec, &fix.uav)?.index);
        self.advance(rec, fix.time)?;
        let alpha = if fix.fix == FixKind::Rtk { 255 } else { 120 };
        rec.log(
            paths::gnss(&fix.uav),
            &rerun::Points3D::new([to_f32(&fix.geodetic().to_enu(&origin))])
                .with_colors([style::with_alpha(color, alpha)])
                .with_radii([style::GNSS_RADIUS_M]),
        )
    }

    fn wiwi(&mut self, rec: &RecordingStream, sample: &WiWiSample) -> Result<()> {
        let track = self.ensure_uav(rec, &sample.uav)?;
        track.peers.insert(sample.peer.clone());
        let index = match track.devices.iter().position(|(id, _)| *id == sample.device) {
            Some(i) => i,
            None => {
                track.devices.push((sample.device.clone(), None));
                track.devices.len() - 1
            }
        };
        let offset = track.devices[index].1.unwrap_or(BodyVector::new(0.0, 0.0, 0.0));
        let antenna = track.pose.as_ref().map(|p| p.position.add(&p.orientation.rotate(&offset)));
        self.advance(rec, sample.time)?;
        let color = style::device(index);
        let name = sample.device.as_str();

        let rssi = paths::rssi(&sample.uav, &sample.device);
        self.style_series(rec, &rssi, &[(name, color, style::SERIES_WIDTH)])?;
        rec.log(rssi, &rerun::Scalars::single(sample.rssi_dbm))?;
        // Phase wraps every λ of range: dots, because a line would draw every wrap as a jump.
        let phase = paths::phase(&sample.uav, &sample.device);
        self.style_points(rec, &phase, name, color, style::PHASE_MARKER_SIZE)?;
        rec.log(phase, &rerun::Scalars::single(sample.phase_rad))?;
        // The master's own offset is not in the logs; its body centre is within centimetres.
        if let (Some(antenna), Some(master)) = (antenna, self.position(&sample.peer)) {
            self.track_range(rec, sample, index, antenna.distance(&master))?;
            rec.log(
                paths::link(&sample.uav, &sample.device),
                &rerun::LineStrips3D::new([[to_f32(&antenna), to_f32(&master)]])
                    .with_colors([style::rssi(sample.rssi_dbm)])
                    .with_radii([style::LINK_RADIUS_M]),
            )?;
        }
        Ok(())
    }

    /// The device's range from its phase against the one from the poses (`geometric_m`, m):
    /// where they part by whole wavelengths, the phase slipped.
    fn track_range(
        &mut self,
        rec: &RecordingStream,
        sample: &WiWiSample,
        index: usize,
        geometric_m: f64,
    ) -> Result<()> {
        let Some(track) = self.uavs.get_mut(&sample.uav) else { return Ok(()) };
        let (uav, device) = (&sample.uav, &sample.device);
        // Tracking goes on unless the device was silent too long or its phase slipped.
        let tracked = track
            .ranges
            .get_mut(device)
            .filter(|range| sample.time.nanos_since(range.last) <= RANGE_GAP_NS)
            .map(|range| {
                range.last = sample.time;
                range.unwrapper.push(sample.phase_rad)
            })
            .filter(|tracked_m| (tracked_m - geometric_m).abs() <= WIWI_WAVELENGTH_M / 2.0);
        let anchored = tracked.is_none();
        let tracked_m = tracked.unwrap_or(geometric_m);
        if anchored {
            let unwrapper = ContinuityUnwrapper::new(WIWI_WAVELENGTH_M, geometric_m, sample.phase_rad);
            track.ranges.insert(device.clone(), RangeTrack { unwrapper, last: sample.time });
        }
        let color = style::device(index);
        let name = device.as_str();
        let tracked = paths::range(uav, device, RangeSeries::Tracked);
        self.style_series(rec, &tracked, &[(&format!("{name} from phase"), color, style::SERIES_WIDTH)])?;
        rec.log(tracked, &rerun::Scalars::single(tracked_m))?;
        let geometric = paths::range(uav, device, RangeSeries::Geometric);
        self.style_series(
            rec,
            &geometric,
            &[(&format!("{name} from poses"), style::with_alpha(color, 110), style::SIGMA_WIDTH)],
        )?;
        rec.log(geometric, &rerun::Scalars::single(geometric_m))?;
        if anchored {
            let anchor = paths::range(uav, device, RangeSeries::Anchor);
            self.style_points(
                rec,
                &anchor,
                &format!("{name} (re)anchored"),
                color,
                style::EVENT_MARKER_SIZE,
            )?;
            rec.log(anchor, &rerun::Scalars::single(geometric_m))?;
        }
        Ok(())
    }

    fn spot(&mut self, rec: &RecordingStream, spot: &SpotAnnouncement) -> Result<()> {
        self.ensure_uav(rec, &spot.owner)?;
        let key = spot.spot_ref();
        // Owners re-announce at 1 Hz and raise the epoch as a hovering owner drifts: redraw
        // on any change, but tell the operator only about new, resized or withdrawn spots.
        let (changed, news) = match self.spots.get(&key) {
            Some(track) if spot.epoch < track.announcement.epoch => return Ok(()),
            Some(track) => {
                let old = &track.announcement;
                let news = old.withdrawn != spot.withdrawn
                    || old.half_width_m != spot.half_width_m
                    || old.half_depth_m != spot.half_depth_m;
                (old != spot, news)
            }
            None => (true, true),
        };
        if !changed {
            return Ok(());
        }
        // Announcements carry no send time; before any other message their validity start is
        // the best instant to put them at.
        let Some(time) = self.now.or(Some(spot.valid_from)) else { return Ok(()) };
        self.advance(rec, time)?;
        let entry = self.spots.entry(key).or_insert_with(|| SpotTrack {
            announcement: spot.clone(),
            inside: BTreeSet::new(),
            shown: None,
            redraw: true,
        });
        entry.announcement = spot.clone();
        entry.redraw = true;
        if !news {
            return self.refresh_spots(rec);
        }
        event(
            rec,
            if spot.withdrawn { TextLogLevel::WARN } else { TextLogLevel::INFO },
            format!(
                "spot {}/{} epoch {}{}: {:.2} m wide, {:.1} m from the transmitter",
                spot.owner,
                spot.spot,
                spot.epoch,
                if spot.withdrawn { " withdrawn" } else { "" },
                2.0 * spot.half_width_m,
                spot.range_m()
            ),
        )?;
        self.refresh_spots(rec)
    }

    fn truth(&mut self, rec: &RecordingStream, truth: &Truth) -> Result<()> {
        // Ground truth arrives after the pass; its lines span the visitor's whole track up to
        // the exit, so that every prediction made on the way is read against them.
        let first = self.uavs.get(&truth.uav).and_then(|t| t.first_seen).unwrap_or(truth.entry_time);
        self.start.get_or_insert(first);
        for (edge, instant) in [(Edge::Entry, truth.entry_time), (Edge::Exit, truth.exit_time)] {
            let path = paths::true_timing(&truth.uav, &truth.spot, edge);
            let color = match edge {
                Edge::Entry => style::truth(),
                Edge::Exit => style::truth_exit(),
            };
            self.style_series(rec, &path, &[("true entry / exit", color, style::SERIES_WIDTH)])?;
            let value = self.since_start(instant);
            for t in [first.min(truth.exit_time), truth.exit_time] {
                set_time(rec, t);
                rec.log(path.clone(), &rerun::Scalars::single(value))?;
            }
        }
        set_time(rec, truth.entry_time);
        event(rec, TextLogLevel::DEBUG, format!("truth: {} enters {}", truth.uav, spot_name(&truth.spot)))?;
        set_time(rec, truth.exit_time);
        event(
            rec,
            TextLogLevel::DEBUG,
            format!(
                "truth: {} leaves {} after {:.3} s inside",
                truth.uav,
                spot_name(&truth.spot),
                seconds(truth.exit_time.nanos_since(truth.entry_time))
            ),
        )?;
        // Put the stream's time back for whatever the caller logs next.
        if let Some(now) = self.now {
            set_time(rec, now);
        }
        Ok(())
    }

    fn estimate(&mut self, rec: &RecordingStream, est: &Estimate) -> Result<()> {
        self.ensure_uav(rec, &est.uav)?;
        self.advance(rec, est.time)?;
        if est.entry_sigma_ns.max(est.exit_sigma_ns) > MAX_PLOTTED_SIGMA_NS {
            return Ok(());
        }
        let method = paths::method_name(est.method);
        let color = style::method(est.method);
        let distance = paths::estimated_distance(&est.uav, &est.spot.owner, est.method);
        self.style_series(
            rec,
            &distance,
            &[(&format!("{method}: to {}'s Wi-Wi master", est.spot.owner), color, style::SERIES_WIDTH)],
        )?;
        rec.log(distance, &rerun::Scalars::single(est.distance_m))?;

        // One legend entry per method for the entry and the exit lines, one for their σ lines
        // (series of one name share an entry).
        let band = style::with_alpha(color, 110);
        let sigma_name = format!("{method} ±σ");
        for (edge, at, sigma) in [
            (Edge::Entry, est.entry_time, est.entry_sigma_ns),
            (Edge::Exit, est.exit_time, est.exit_sigma_ns),
        ] {
            // An edge the prediction puts behind its own instant is no prediction any more.
            if at < est.time {
                continue;
            }
            let path = paths::predicted_timing(&est.uav, &est.spot, est.method, edge);
            self.style_series(
                rec,
                &path,
                &[
                    (&sigma_name, band, style::SIGMA_WIDTH),
                    (method, color, style::SERIES_WIDTH),
                    (&sigma_name, band, style::SIGMA_WIDTH),
                ],
            )?;
            let at = self.since_start(at);
            let sigma = seconds(sigma);
            rec.log(path, &rerun::Scalars::new([at - sigma, at, at + sigma]))?;
        }
        Ok(())
    }

    fn plan(&mut self, rec: &RecordingStream, plan: &Plan) -> Result<()> {
        let color = style::uav(self.ensure_uav(rec, &plan.uav)?.index);
        self.advance(rec, plan.time)?;
        let previous = self.plans.insert(plan.uav.clone(), plan.entries.clone());
        // The route as far as the viewer knows it: from here through the planned spots.
        let route: Vec<[f32; 3]> = self
            .position(&plan.uav)
            .into_iter()
            .chain(plan.entries.iter().filter_map(|e| self.spots.get(&e.spot)).map(|s| s.announcement.centre))
            .map(|p| to_f32(&p))
            .collect();
        rec.log(
            paths::route(&plan.uav),
            &rerun::LineStrips3D::new([route]).with_colors([color]).with_radii([style::ROUTE_RADIUS_M]),
        )?;
        let summary = |entries: &[PlanEntry]| -> Vec<(SpotRef, SpotState)> {
            entries.iter().map(|e| (e.spot.clone(), SpotState::from(e.status))).collect()
        };
        if previous.as_deref().map(summary) != Some(summary(&plan.entries)) {
            let text: Vec<String> = plan
                .entries
                .iter()
                .map(|e| {
                    format!(
                        "{} {} in {:.1} s",
                        spot_name(&e.spot),
                        SpotState::from(e.status).name(),
                        seconds(e.entry_time.nanos_since(plan.time))
                    )
                })
                .collect();
            event(rec, TextLogLevel::DEBUG, format!("plan of {}: {}", plan.uav, text.join(", ")))?;
        }
        self.plan_windows(rec, plan, previous.as_deref().unwrap_or_default())?;
        self.refresh_spots(rec)
    }

    /// The windows a visitor's plan carries, which is how a subscriber sees the negotiation
    /// (its requests and replies are queries to the owner): each new proposal, revision,
    /// commit or reshape is drawn and told once, and a schedule that left the plan before it
    /// fired is over. A window already known from the flight log's records is not told again.
    fn plan_windows(&mut self, rec: &RecordingStream, plan: &Plan, previous: &[PlanEntry]) -> Result<()> {
        for entry in &plan.entries {
            let Some(w) = &entry.window else { continue };
            let committed = entry.status == PlanStatus::Committed;
            let known = self.schedules.get(&(w.visitor.clone(), w.schedule.clone()));
            if known.is_some_and(|t| t.window.as_ref() == Some(w) && t.committed == committed) {
                continue;
            }
            let verb = match (known.map(|t| t.committed), committed) {
                (None, false) => "proposes",
                (Some(false), false) => "revises",
                (Some(true), _) => "reshapes",
                (_, true) => "commits",
            };
            let state = if committed { ScheduleState::Committed } else { ScheduleState::Proposed };
            self.window(rec, w, state, verb)?;
        }
        let in_plan =
            |w: &Window| plan.entries.iter().flat_map(|e| &e.window).any(|n| n.schedule == w.schedule);
        for gone in previous.iter().flat_map(|e| &e.window).filter(|w| !in_plan(w)) {
            let state = self.schedules.get(&(gone.visitor.clone(), gone.schedule.clone())).map(|t| t.state);
            if state.is_some_and(ScheduleState::is_over_or_firing) {
                continue;
            }
            let what = "left the plan before it fired".to_owned();
            self.step(rec, &gone.step(), ScheduleState::Aborted, TextLogLevel::WARN, what)?;
        }
        Ok(())
    }

    fn trigger(&mut self, rec: &RecordingStream, trigger: &TriggerEvent) -> Result<()> {
        self.ensure_uav(rec, &trigger.uav)?;
        self.advance(rec, trigger.actual_time)?;
        let (state, edge) = match trigger.edge {
            TriggerEdge::On => (ScheduleState::On, "on"),
            TriggerEdge::Off => (ScheduleState::Done, "off"),
        };
        let key = (trigger.visitor.clone(), trigger.schedule.clone());
        let track = self.schedules.entry(key).or_insert(ScheduleTrack::new(state));
        track.spot = Some(trigger.spot.clone());
        let window = track.window.clone().filter(|w| w.epoch == trigger.epoch);
        // The visitor's edges: the owner fires the same window (a check of its own).
        if trigger.uav == trigger.visitor {
            let path = paths::window_timing(&trigger.visitor, &trigger.spot, WindowSeries::Fired);
            let name = format!("edges fired by {}", trigger.visitor);
            let color = style::schedule(ScheduleState::On);
            self.style_points(rec, &path, &name, color, style::EVENT_MARKER_SIZE)?;
            rec.log(path, &rerun::Scalars::single(self.since_start(trigger.actual_time)))?;
            // The committed window's line runs on to the edges it was fired at.
            if let Some(window) = window {
                self.plot_window(rec, &window, WindowSeries::Committed, trigger.actual_time)?;
            }
        }
        let text = format!(
            "{} switched {edge} for {} ({} → {}), {:+.1} µs from plan",
            trigger.uav,
            trigger.schedule,
            trigger.visitor,
            spot_name(&trigger.spot),
            trigger.lateness_ns() as f64 / 1e3
        );
        self.set_schedule_state(rec, &trigger.visitor, &trigger.schedule, state)?;
        event(rec, TextLogLevel::INFO, text)?;
        self.refresh_spots(rec)
    }

    fn is_committed(&self, w: &Window) -> bool {
        self.schedules.get(&(w.visitor.clone(), w.schedule.clone())).is_some_and(|s| s.committed)
    }

    fn window(&mut self, rec: &RecordingStream, w: &Window, state: ScheduleState, verb: &str) -> Result<()> {
        let key = (w.visitor.clone(), w.schedule.clone());
        self.schedules.entry(key).or_insert(ScheduleTrack::new(state)).spot = Some(w.spot.clone());
        let Some(now) = self.now else { return Ok(()) };
        self.plot_window(rec, w, series_of(state), now)?;
        let text = format!(
            "{} {verb} {} for {} (epoch {}): on in {:.3} s for {:.3} s, guard {:.0} ms",
            w.visitor,
            w.schedule,
            spot_name(&w.spot),
            w.epoch,
            seconds(w.on_time.nanos_since(now)),
            seconds(w.off_time.nanos_since(w.on_time)),
            w.guard_ns as f64 / 1e6
        );
        self.set_schedule_state(rec, &w.visitor, &w.schedule, state)?;
        event(rec, TextLogLevel::INFO, text)?;
        self.refresh_spots(rec)
    }

    fn step(
        &mut self,
        rec: &RecordingStream,
        step: &ScheduleStep,
        state: ScheduleState,
        level: &str,
        what: String,
    ) -> Result<()> {
        let key = (step.visitor.clone(), step.schedule.clone());
        self.schedules.entry(key).or_insert(ScheduleTrack::new(state));
        if self.now.is_none() {
            return Ok(());
        }
        self.set_schedule_state(rec, &step.visitor, &step.schedule, state)?;
        event(rec, level, format!("{} {} (epoch {}): {what}", step.visitor, step.schedule, step.epoch))?;
        self.refresh_spots(rec)
    }

    /// A schedule record of an agent's flight log: the same story as the wire's requests and
    /// replies, told by the side that decided.
    fn schedule_record(&mut self, rec: &RecordingStream, record: &ScheduleRecord) -> Result<()> {
        self.advance(rec, record.time)?;
        let event = record.change.event();
        let (state, window) = match &record.change {
            // Still a proposal to the viewer: the owner weighs it at `decide_at`.
            ScheduleChange::Proposed { window } | ScheduleChange::Pending { window, .. } => {
                (ScheduleState::Proposed, Some(window))
            }
            ScheduleChange::Accepted { window } => (ScheduleState::Accepted, Some(window)),
            ScheduleChange::Countered { window } => (ScheduleState::Countered, Some(window)),
            ScheduleChange::Committed { window } => (ScheduleState::Committed, Some(window)),
            ScheduleChange::Revised { window, .. } if self.is_committed(window) => {
                (ScheduleState::Committed, Some(window))
            }
            ScheduleChange::Revised { window, .. } => (ScheduleState::Proposed, Some(window)),
            ScheduleChange::Rejected { .. } => (ScheduleState::Rejected, None),
            ScheduleChange::Aborted { .. } | ScheduleChange::Released { .. } => {
                (ScheduleState::Aborted, None)
            }
        };
        // Both sides log most steps; the story is told once, by the visitor, and by the owner
        // where it decided alone.
        let owner_alone = matches!(
            record.change,
            ScheduleChange::Accepted { .. }
                | ScheduleChange::Rejected { .. }
                | ScheduleChange::Released { .. }
        );
        if record.role == Role::Owner && !owner_alone {
            return match window {
                Some(w) => self.plot_window(rec, w, series_of(state), record.time),
                None => Ok(()),
            };
        }
        let verb = format!("{event} (as {})", role_name(record.role));
        match window {
            Some(w) => self.window(rec, w, state, &verb),
            None => {
                let level =
                    if state == ScheduleState::Rejected { TextLogLevel::WARN } else { TextLogLevel::INFO };
                self.step(rec, &record.change.step(), state, level, format!("{} {verb}", record.uav))
            }
        }
    }

    /// Draws one edge pair of a window on its visitor's timing plot at `time`.
    fn plot_window(
        &mut self,
        rec: &RecordingStream,
        w: &Window,
        series: WindowSeries,
        time: CommonTime,
    ) -> Result<()> {
        let key = (w.visitor.clone(), w.schedule.clone());
        let track = self.schedules.entry(key).or_insert(ScheduleTrack::new(ScheduleState::Proposed));
        track.spot = Some(w.spot.clone());
        track.window = Some(w.clone());
        if series == WindowSeries::Committed {
            track.committed = true;
        } else if track.committed {
            // A stale proposal heard after the commit.
            return Ok(());
        }
        let path = paths::window_timing(&w.visitor, &w.spot, series);
        let (name, color) = match series {
            WindowSeries::Proposed => ("proposed", style::schedule(ScheduleState::Proposed)),
            _ => ("committed", style::schedule(ScheduleState::Committed)),
        };
        let name = format!("{name} window");
        self.style_series(
            rec,
            &path,
            &[(&name, color, style::SERIES_WIDTH), (&name, color, style::SERIES_WIDTH)],
        )?;
        set_time(rec, time);
        rec.log(path, &rerun::Scalars::new([self.since_start(w.on_time), self.since_start(w.off_time)]))?;
        if let Some(now) = self.now {
            set_time(rec, now);
        }
        Ok(())
    }

    /// Seconds from the recording's first instant to `time`.
    fn since_start(&self, time: CommonTime) -> f64 {
        self.start.map_or(0.0, |start| seconds(time.nanos_since(start)))
    }

    fn set_schedule_state(
        &mut self,
        rec: &RecordingStream,
        visitor: &UavId,
        schedule: &ScheduleId,
        state: ScheduleState,
    ) -> Result<()> {
        if let Some(track) = self.schedules.get_mut(&(visitor.clone(), schedule.clone())) {
            track.state = state;
        }
        let path = paths::schedule_state(visitor, schedule);
        if self.styled.insert(path.clone()) {
            rec.log_static(
                path.clone(),
                &rerun::StateConfiguration::new()
                    .with_values(ScheduleState::ALL.map(ScheduleState::name))
                    .with_colors(ScheduleState::ALL.map(style::schedule)),
            )?;
        }
        rec.log(path, &rerun::StateChange::single(state.name()))
    }

    /// Redraws the beam and the spot of every spot whose state or announcement changed.
    fn refresh_spots(&mut self, rec: &RecordingStream) -> Result<()> {
        let keys: Vec<SpotRef> = self.spots.keys().cloned().collect();
        for key in keys {
            let state = self.spot_state(&key);
            let Some(track) = self.spots.get_mut(&key) else { continue };
            let previous = track.shown.replace(state);
            if previous == Some(state) && !track.redraw {
                continue;
            }
            track.redraw = false;
            let a = &track.announcement;
            let cone = Cone::beam(a, style::CONE_SEGMENTS);
            rec.log(
                paths::beam(&key),
                &rerun::Mesh3D::new(cone.positions)
                    .with_vertex_normals(cone.normals)
                    .with_triangle_indices(cone.triangles)
                    .with_albedo_factor(style::beam(state).0),
            )?;
            let [w, d] = [a.half_width_m as f32, a.half_depth_m as f32];
            rec.log(
                paths::spot(&key),
                &rerun::Ellipsoids3D::from_centers_and_half_sizes([to_f32(&a.centre)], [[w, w, d]])
                    .with_quaternions([rerun::Quaternion::from_xyzw(shapes::z_to_axis(&a.beam_axis()))])
                    .with_colors([style::spot(state)])
                    // See-through, so the visitor stays visible inside.
                    .with_fill_mode(rerun::FillMode::TransparentFillMajorWireframe)
                    .with_labels([format!("{} · {}", spot_name(&key), state.name())]),
            )?;
            let path = paths::spot_state(&key);
            if self.styled.insert(path.clone()) {
                rec.log_static(
                    path.clone(),
                    &rerun::StateConfiguration::new()
                        .with_values(SpotState::ALL.map(SpotState::name))
                        .with_colors(SpotState::ALL.map(style::spot)),
                )?;
            }
            if previous == Some(state) {
                continue;
            }
            rec.log(path, &rerun::StateChange::single(state.name()))?;
            if let Some(previous) = previous {
                event(
                    rec,
                    TextLogLevel::INFO,
                    format!("spot {}: {} → {}", spot_name(&key), previous.name(), state.name()),
                )?;
            }
        }
        Ok(())
    }

    /// The state a spot is shown in: the highest-precedence one that applies.
    fn spot_state(&self, key: &SpotRef) -> SpotState {
        let Some(track) = self.spots.get(key) else { return SpotState::Announced };
        let a = &track.announcement;
        if a.withdrawn {
            return SpotState::Withdrawn;
        }
        if self.now.is_some_and(|now| now > a.valid_until) {
            return SpotState::Expired;
        }
        if !track.inside.is_empty() {
            return SpotState::Active;
        }
        let planned =
            self.plans.values().flatten().filter(|e| e.spot == *key).map(|e| SpotState::from(e.status));
        let scheduled = self
            .schedules
            .values()
            .filter(|s| s.spot.as_ref() == Some(key))
            .filter_map(|s| s.state.spot_state());
        planned.chain(scheduled).max().unwrap_or(SpotState::Announced)
    }

    /// Moves the stream's clock to `time`, logging the static world once.
    fn advance(&mut self, rec: &RecordingStream, time: CommonTime) -> Result<()> {
        if !self.world_logged {
            self.world_logged = true;
            rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        }
        self.start.get_or_insert(time);
        self.now = Some(self.now.map_or(time, |now| now.max(time)));
        for (uav, online) in std::mem::take(&mut self.pending_liveliness) {
            self.log_liveliness(rec, &uav, online, Some(time))?;
        }
        set_time(rec, time);
        Ok(())
    }

    /// The track of `uav`, registered on first sight with its static body logged.
    fn ensure_uav(&mut self, rec: &RecordingStream, uav: &UavId) -> Result<&mut UavTrack> {
        let index = self.uavs.len();
        match self.uavs.entry(uav.clone()) {
            Entry::Occupied(track) => Ok(track.into_mut()),
            Entry::Vacant(slot) => {
                log_airframe(rec, uav, style::uav(index))?;
                let color = style::uav(index);
                rec.log_static(
                    paths::heading(uav),
                    &rerun::Arrows3D::from_vectors([[style::HEADING_LENGTH_M, 0.0, 0.0]])
                        .with_colors([color])
                        .with_radii([style::ROUTE_RADIUS_M]),
                )?;
                Ok(slot.insert(UavTrack {
                    index,
                    first_seen: None,
                    pose: None,
                    trail: Vec::new(),
                    last_trail_point: None,
                    trail_logged_at: None,
                    devices: Vec::new(),
                    ranges: BTreeMap::new(),
                    peers: BTreeSet::new(),
                }))
            }
        }
    }

    fn log_antennas(&self, rec: &RecordingStream, uav: &UavId) -> Result<()> {
        let Some(track) = self.uavs.get(uav) else { return Ok(()) };
        let (ids, offsets): (Vec<&str>, Vec<[f32; 3]>) = track
            .devices
            .iter()
            .filter_map(|(id, o)| o.map(|o| (id.as_str(), [o.forward as f32, o.left as f32, o.up as f32])))
            .unzip();
        rec.log_static(
            paths::antennas(uav),
            &rerun::Points3D::new(offsets)
                .with_colors((0..ids.len()).map(style::device))
                .with_radii([style::ANTENNA_RADIUS_M])
                .with_labels(ids)
                .with_show_labels(false),
        )
    }

    /// Logs the static name, colour and width of each series of a scalar entity, once.
    fn style_series(
        &mut self,
        rec: &RecordingStream,
        path: &EntityPath,
        series: &[(&str, rerun::Color, f32)],
    ) -> Result<()> {
        if !self.styled.insert(path.clone()) {
            return Ok(());
        }
        rec.log_static(
            path.clone(),
            &rerun::SeriesLines::new()
                .with_names(series.iter().map(|s| s.0))
                .with_colors(series.iter().map(|s| s.1))
                .with_widths(series.iter().map(|s| s.2)),
        )
    }

    /// Logs the static name, colour and marker size of a series drawn as points, once.
    fn style_points(
        &mut self,
        rec: &RecordingStream,
        path: &EntityPath,
        name: &str,
        color: rerun::Color,
        marker_size: f32,
    ) -> Result<()> {
        if !self.styled.insert(path.clone()) {
            return Ok(());
        }
        rec.log_static(
            path.clone(),
            &rerun::SeriesPoints::new()
                .with_names([name])
                .with_colors([color])
                .with_marker_sizes([marker_size]),
        )
    }

    fn position(&self, uav: &UavId) -> Option<Enu> {
        self.uavs.get(uav)?.pose.as_ref().map(|p| p.position)
    }
}

/// The static hexacopter of a UAV in its body frame (X forward, Y left, Z up): the labelled
/// hub, six arms and their rotors, the arms at ±30°, ±90°, ±150° so that forward lies between
/// the two front rotors, as on the airframe.
fn log_airframe(rec: &RecordingStream, uav: &UavId, color: rerun::Color) -> Result<()> {
    rec.log_static(
        paths::body(uav),
        &rerun::Boxes3D::from_half_sizes([style::HUB_HALF_SIZE_M])
            .with_colors([color])
            .with_fill_mode(rerun::FillMode::Solid)
            .with_labels([uav.as_str()])
            .with_show_labels(true),
    )?;
    let rotor_centres: [[f32; 3]; 6] = std::array::from_fn(|k| {
        let angle = (30.0 + 60.0 * k as f32).to_radians();
        [style::ARM_LENGTH_M * angle.cos(), style::ARM_LENGTH_M * angle.sin(), 0.0]
    });
    rec.log_static(
        paths::arms(uav),
        &rerun::LineStrips3D::new(rotor_centres.iter().map(|&tip| [[0.0, 0.0, 0.0], tip]))
            .with_colors([color])
            .with_radii([style::ARM_RADIUS_M]),
    )?;
    rec.log_static(
        paths::rotors(uav),
        &rerun::Cylinders3D::from_lengths_and_radii(
            [style::ROTOR_THICKNESS_M; 6],
            [style::ROTOR_RADIUS_M; 6],
        )
        .with_centers(rotor_centres)
        .with_colors([style::with_alpha(color, 160)])
        .with_fill_mode(rerun::FillMode::Solid),
    )
}

fn set_time(rec: &RecordingStream, time: CommonTime) {
    rec.set_time(paths::COMMON_TIME, rerun::TimeCell::from_timestamp_nanos_since_epoch(time.as_nanos()));
}

fn event(rec: &RecordingStream, level: &str, text: String) -> Result<()> {
    rec.log(paths::EVENTS, &rerun::TextLog::new(text).with_level(level))
}

/// The timing series a window of a schedule in `state` is drawn on.
fn series_of(state: ScheduleState) -> WindowSeries {
    if state == ScheduleState::Committed { WindowSeries::Committed } else { WindowSeries::Proposed }
}

fn role_name(role: Role) -> &'static str {
    match role {
        Role::Visitor => "visitor",
        Role::Owner => "owner",
    }
}

fn spot_name(spot: &SpotRef) -> String {
    format!("{}/{}", spot.owner, spot.spot)
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}
