//! From protocol messages and log records to Rerun entities.
//!
//! [`SwarmView`] is fed one message or record at a time, in any source's order (simulation,
//! replay, live Zenoh), and logs what changed. It keeps only what a drawing needs from earlier
//! messages: each UAV's last pose and decimated trail, device offsets, each spot's latest
//! announcement and shown state, each visitor's latest plan, and each schedule's state.
//!
//! Every entity is logged at the common-clock instant the message is about (the
//! [`paths::COMMON_TIME`] timeline). Messages without a time of their own (schedule requests
//! and replies, spot announcements) are logged at the latest instant seen so far.
//!
//! Throughput: per message a handful of small rows; trails are re-logged only after the UAV
//! moved [`TRAIL_STEP_M`] and at most every [`TRAIL_PERIOD_NS`], so a UAV at 50 Hz poses
//! costs a few rows per second, not a growing line per pose.

use std::collections::btree_map::Entry;
use std::collections::{BTreeMap, BTreeSet, HashSet};

use rerun::{EntityPath, RecordingStream, TextLogLevel};
use ultraspot_protocol::lifecycle::PeerChange;
use ultraspot_protocol::log::{GnssFix, LogMeta, LogRecord, Truth};
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Enu, Estimate, FixKind, Geodetic, Plan, PlanEntry, Pose, ScheduleId,
    ScheduleReply, ScheduleRequest, ScheduleStep, SpotAnnouncement, SpotRef, TriggerEdge, TriggerEvent,
    UavId, WiWiSample, Window,
};

use crate::paths::{self, Edge};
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
                PeerChange::Alive => self.log_liveliness(rec, &peer.peer, true, peer.time),
                PeerChange::Lost => self.log_liveliness(rec, &peer.peer, false, peer.time),
                PeerChange::ClocksDisagree { .. } | PeerChange::ClocksAgree { .. } => Ok(()),
            },
            LogRecord::Devices(_)
            | LogRecord::Schedule(_)
            | LogRecord::Request(_)
            | LogRecord::Armed(_)
            | LogRecord::Summary(_) => Ok(()),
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
            WireMessage::ScheduleRequest(request) => self.schedule_request(rec, request),
            WireMessage::ScheduleReply(reply) => self.schedule_reply(rec, reply),
            WireMessage::Trigger(trigger) => self.trigger(rec, trigger),
        }
    }

    /// Marks a UAV online or offline (its liveliness token appeared or went away) at `time`.
    pub fn log_liveliness(
        &mut self,
        rec: &RecordingStream,
        uav: &UavId,
        online: bool,
        time: CommonTime,
    ) -> Result<()> {
        self.ensure_uav(rec, uav)?;
        // The bridge's clock, not a message's: it must not expire spots or reorder trails.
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

        for spot in self.spots.values_mut() {
            if spot.announcement.owner != pose.uav {
                if shapes::inside_spot(&spot.announcement, &pose.position) {
                    spot.inside.insert(pose.uav.clone());
                } else {
                    spot.inside.remove(&pose.uav);
                }
            }
        }
        self.refresh_spots(rec)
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
            self.style_series(rec, &path, &[("from poses", style::truth(), style::SERIES_WIDTH)])?;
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
        if self.styled.insert(phase.clone()) {
            rec.log_static(
                phase.clone(),
                &rerun::SeriesPoints::new()
                    .with_names([name])
                    .with_colors([color])
                    .with_marker_sizes([style::PHASE_MARKER_SIZE]),
            )?;
        }
        rec.log(phase, &rerun::Scalars::single(sample.phase_rad))?;

        // The master's own offset is not in the logs; its body centre is within centimetres.
        if let (Some(antenna), Some(master)) = (antenna, self.position(&sample.peer)) {
            rec.log(
                paths::link(&sample.uav, &sample.device),
                &rerun::LineStrips3D::new([[to_f32(&antenna), to_f32(&master)]])
                    .with_colors([style::rssi(sample.rssi_dbm)])
                    .with_radii([style::LINK_RADIUS_M]),
            )?;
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
        // Ground truth arrives after the pass; its lines start where the visitor's track did.
        let start = self.uavs.get(&truth.uav).and_then(|t| t.first_seen).unwrap_or(truth.entry_time);
        for (edge, end) in [(Edge::Entry, truth.entry_time), (Edge::Exit, truth.exit_time)] {
            let path = paths::true_timing(&truth.uav, &truth.spot, edge);
            let (name, color) = match edge {
                Edge::Entry => ("true entry", style::truth()),
                Edge::Exit => ("true exit", style::truth_exit()),
            };
            self.style_series(rec, &path, &[(name, color, style::SERIES_WIDTH)])?;
            for t in [start.min(end), end] {
                set_time(rec, t);
                rec.log(path.clone(), &rerun::Scalars::single(seconds(end.nanos_since(t))))?;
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
        let color = style::uav(self.ensure_uav(rec, &est.uav)?.index);
        self.advance(rec, est.time)?;
        let method = paths::method_name(est.method);
        let distance = paths::estimated_distance(&est.uav, &est.spot.owner, est.method);
        self.style_series(rec, &distance, &[(&format!("estimated ({method})"), color, style::SERIES_WIDTH)])?;
        rec.log(distance, &rerun::Scalars::single(est.distance_m))?;

        for (edge, at, sigma) in [
            (Edge::Entry, est.entry_time, est.entry_sigma_ns),
            (Edge::Exit, est.exit_time, est.exit_sigma_ns),
        ] {
            let path = paths::predicted_timing(&est.uav, &est.spot, est.method, edge);
            let label = match edge {
                Edge::Entry => format!("entry ({method})"),
                Edge::Exit => format!("exit ({method})"),
            };
            let band = style::with_alpha(color, 110);
            self.style_series(
                rec,
                &path,
                &[
                    (&format!("{label} −σ"), band, style::SIGMA_WIDTH),
                    (&label, color, style::SERIES_WIDTH),
                    (&format!("{label} +σ"), band, style::SIGMA_WIDTH),
                ],
            )?;
            let until = at.nanos_since(est.time);
            rec.log(
                path,
                &rerun::Scalars::new([seconds(until - sigma), seconds(until), seconds(until + sigma)]),
            )?;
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
        self.refresh_spots(rec)
    }

    fn schedule_request(&mut self, rec: &RecordingStream, request: &ScheduleRequest) -> Result<()> {
        match request {
            ScheduleRequest::Propose(w) => self.window(rec, w, ScheduleState::Proposed, "proposes"),
            ScheduleRequest::Revise(w) => self.window(rec, w, ScheduleState::Proposed, "revises"),
            ScheduleRequest::Commit(step) => {
                self.step(rec, step, ScheduleState::Committing, TextLogLevel::INFO, "commit sent".into())
            }
            ScheduleRequest::Abort { step, reason } => self.step(
                rec,
                step,
                ScheduleState::Aborted,
                TextLogLevel::WARN,
                format!("aborted: {reason:?}"),
            ),
            other => event(rec, TextLogLevel::DEBUG, format!("schedule request {other:?}")),
        }
    }

    fn schedule_reply(&mut self, rec: &RecordingStream, reply: &ScheduleReply) -> Result<()> {
        match reply {
            ScheduleReply::Accepted(step) => {
                let committing = self
                    .schedules
                    .get(&(step.visitor.clone(), step.schedule.clone()))
                    .is_some_and(|s| s.state == ScheduleState::Committing);
                let (state, what) = if committing {
                    (ScheduleState::Committed, "commit confirmed")
                } else {
                    (ScheduleState::Accepted, "accepted")
                };
                self.step(rec, step, state, TextLogLevel::INFO, what.into())
            }
            ScheduleReply::Rejected { step, reason } => self.step(
                rec,
                step,
                ScheduleState::Rejected,
                TextLogLevel::WARN,
                format!("rejected: {reason:?}"),
            ),
            ScheduleReply::Counter(w) => {
                self.window(rec, w, ScheduleState::Countered, "gets a counter-proposal")
            }
            other => event(rec, TextLogLevel::DEBUG, format!("schedule reply {other:?}")),
        }
    }

    fn trigger(&mut self, rec: &RecordingStream, trigger: &TriggerEvent) -> Result<()> {
        self.ensure_uav(rec, &trigger.uav)?;
        self.advance(rec, trigger.actual_time)?;
        let (state, edge) = match trigger.edge {
            TriggerEdge::On => (ScheduleState::On, "on"),
            TriggerEdge::Off => (ScheduleState::Done, "off"),
        };
        let key = (trigger.visitor.clone(), trigger.schedule.clone());
        let track = self.schedules.entry(key).or_insert(ScheduleTrack { spot: None, state });
        track.spot = Some(trigger.spot.clone());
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

    fn window(&mut self, rec: &RecordingStream, w: &Window, state: ScheduleState, verb: &str) -> Result<()> {
        let key = (w.visitor.clone(), w.schedule.clone());
        self.schedules.entry(key).or_insert(ScheduleTrack { spot: None, state }).spot = Some(w.spot.clone());
        let Some(now) = self.now else { return Ok(()) };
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
        self.schedules.entry(key).or_insert(ScheduleTrack { spot: None, state });
        if self.now.is_none() {
            return Ok(());
        }
        self.set_schedule_state(rec, &step.visitor, &step.schedule, state)?;
        event(rec, level, format!("{} {} (epoch {}): {what}", step.visitor, step.schedule, step.epoch))?;
        self.refresh_spots(rec)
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
        self.now = Some(self.now.map_or(time, |now| now.max(time)));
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

fn spot_name(spot: &SpotRef) -> String {
    format!("{}/{}", spot.owner, spot.spot)
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}
