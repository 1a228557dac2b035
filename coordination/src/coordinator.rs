//! The agent's brain, sans I/O: what to estimate, what to negotiate, what to arm.
//!
//! One [`Coordinator`] per UAV ties the cores together. As a visitor it opens a pass estimator
//! for every owner it approaches, proposes a trigger window for every ranked spot within the
//! negotiation horizon (first from the route, then revised from the Wi-Wi estimate once it is
//! surer than the route and consistent with it), and aborts schedules whose spot is withdrawn
//! or whose owner is lost. As an owner it answers schedule requests for its own spots. Either
//! way it tells the driver, through [`Output`], what to send, what to publish and which windows
//! to arm or cancel.
//!
//! The driver feeds it with `handle_*(.., now)`, drains [`Coordinator::poll_output`] after each
//! input and calls [`Coordinator::handle_timeout`] at [`Coordinator::poll_timeout`].

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use tracing::{debug, info, warn};
use ultraspot_protocol::area::Cell;
use ultraspot_protocol::lifecycle::{PeerChange, Role, ScheduleChange};
use ultraspot_protocol::log::{DeviceMount, GnssFix};
use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{
    AbortReason, BodyVector, CommonTime, Devices, Estimate, EstimateMethod, PassValue, Plan, PlanStatus,
    Pose, RejectReason, ScheduleId, ScheduleReply, ScheduleRequest, ScheduleStep, SlaveDevice,
    SpotAnnouncement, SpotRef, UavId, WIWI_WAVELENGTH_M, WiWiSample, Window,
};

use crate::allocation::{self, Policy, value};
use crate::negotiation::{
    Edges, Owner, OwnerConfig, OwnerEvent, Phase, Prediction, Span, Transmit, Visitor, VisitorConfig,
    VisitorEvent, WindowEdges,
};
use crate::peer_clock::{PeerClockConfig, PeerClocks, Verdict};
use crate::ranking::{self, OwnerMotion, SpotBook, SpotUpdate};
use crate::route::Route;
use ultraspot_estimation::{EstimatorParams, LockRule, PassEstimator, PassInputs, PassSetup, SetupError};

/// Tuning of the coordinator; every span in ns, distances in m, speeds in m/s.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// A ranked spot is negotiated once its predicted entry is this close, ns. Far enough ahead
    /// for a few round trips and revisions, near enough that the route prediction means something.
    pub negotiation_horizon_ns: i64,
    /// One standard deviation of a route-only prediction, ns: the route says where the UAV
    /// should be, wind and speed control decide where it is.
    pub route_sigma_ns: i64,
    /// A Wi-Wi estimate further from the route's prediction than this many combined standard
    /// deviations (of both) is not acted on: wind and speed control cannot explain it, a
    /// broken phase track (slipped cycles, a bad lock) can.
    pub route_gate_sigmas: f64,
    /// Spots are heard from the ground cells within this of the route still ahead, m
    /// ([`Interest::areas`]). Wider than any spot (its centre is where the route must pass)
    /// by what a moving owner's spot travels while the visitor closes in, and by how far the
    /// UAV may stray from its route.
    pub area_margin_m: f64,
    /// When a Wi-Wi pass estimator starts: the same rule as the offline evaluator's.
    pub lock: LockRule,
    /// The commit lock: no revision is sent later than this before the window's switch-on,
    /// ns. A revision needs a round trip and a new commit before the commit deadline, and one
    /// that cannot commit in time aborts the schedule; until then the window tightens as the
    /// estimate's σ shrinks.
    pub revise_cutoff_ns: i64,
    /// Which estimator the agent trusts for its schedules.
    pub method: EstimateMethod,
    /// The estimators' parameters (`[estimation.fusion]`, …).
    pub estimators: EstimatorParams,
    /// Wi-Wi carrier wavelength, m.
    pub lambda_m: f64,
    pub visitor: VisitorConfig,
    pub owner: OwnerConfig,
    /// When a peer's clock is too far off to share a trigger instant with.
    pub peer_clock: PeerClockConfig,
}

impl Default for CoordinatorConfig {
    fn default() -> Self {
        Self {
            negotiation_horizon_ns: 20_000 * NANOS_PER_MILLI,
            route_sigma_ns: 300 * NANOS_PER_MILLI,
            route_gate_sigmas: 3.0,
            area_margin_m: 20.0,
            lock: LockRule::default(),
            revise_cutoff_ns: 400 * NANOS_PER_MILLI,
            method: EstimateMethod::Fusion,
            estimators: EstimatorParams::default(),
            lambda_m: WIWI_WAVELENGTH_M,
            visitor: VisitorConfig::default(),
            owner: OwnerConfig::default(),
            peer_clock: PeerClockConfig::default(),
        }
    }
}

/// The peers whose poses and plans, and the cells whose spots, a UAV needs, from
/// [`Coordinator::poll_interest`]. Nobody else's poses and plans are used, and hearing only
/// these keeps what an agent receives proportional to the owners ahead of it and the visitors
/// it serves, not to the swarm.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Interest {
    /// The owners of the spots its remaining route crosses and of the passes it estimates.
    pub poses: BTreeSet<UavId>,
    /// Those owners and the visitors with a schedule at this UAV's spots: their plans' stamps
    /// tell whether their clocks can share a trigger instant with this one.
    pub plans: BTreeSet<UavId>,
    /// The UAVs whose Wi-Wi masters this UAV's devices are locked to: where each master sits
    /// ([`Devices`]) turns ranges into positions.
    pub devices: BTreeSet<UavId>,
    /// The ground cells within [`CoordinatorConfig::area_margin_m`] of the route still ahead
    /// (see [`ultraspot_protocol::area`]): every spot this UAV can fly through is announced
    /// under one of them.
    pub areas: BTreeSet<Cell>,
}

/// What the driver must do, drained by [`Coordinator::poll_output`].
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this request to the owner's schedule queryable and hand the reply to
    /// [`Coordinator::handle_reply`] (with the request).
    Transmit(Transmit),
    /// Publish this estimate.
    Estimate(Estimate),
    /// Arm the transceiver trigger for this committed window.
    Arm(Window),
    /// Void any trigger armed for this epoch (and older ones) of the schedule.
    Cancel(ScheduleStep),
    /// A step in the life of a schedule, for the agent's flight log.
    Schedule(Role, ScheduleChange),
    /// What this UAV learnt about a peer, for the agent's flight log.
    Peer(UavId, PeerChange),
}

/// A pass estimator and the UAV whose master its ranges end at.
struct PassTrack {
    anchor: UavId,
    estimator: Box<dyn PassEstimator + Send>,
}

/// One UAV's coordination state.
pub struct Coordinator {
    me: UavId,
    config: CoordinatorConfig,
    /// This UAV's Wi-Wi slaves.
    devices: Vec<SlaveDevice>,
    /// This UAV's 60 GHz receiver from its body centre, m, body frame.
    receiver: BodyVector,
    owner: Owner,
    route: Route,
    own_pose: Option<Pose>,
    /// The latest pose of each followed peer (see [`Coordinator::poll_interest`]).
    peer_poses: BTreeMap<UavId, Pose>,
    /// The latest [`Devices`] of each followed anchor.
    peer_devices: BTreeMap<UavId, Devices>,
    /// The peers last asked for.
    followed: Interest,
    /// Something that can change [`Coordinator::poll_interest`] happened since it ran.
    interest_stale: bool,
    /// Other UAVs' spots, latest epoch.
    book: SpotBook,
    /// One Wi-Wi pass estimator per spot being approached.
    estimators: BTreeMap<SpotRef, PassTrack>,
    /// Spots whose pass could not be set up, and why (logged once per spot and reason).
    unset: BTreeMap<SpotRef, String>,
    /// At most one schedule per spot pass; ended ones stay so the spot is not proposed again
    /// (unless its owner is lost and comes back).
    schedules: BTreeMap<SpotRef, Visitor>,
    /// Peers whose clocks disagree with this one: no schedule is committed with them.
    clocks: PeerClocks,
    /// Each ranked spot's pass as the route predicts it, as of the last plan.
    route_passes: BTreeMap<SpotRef, ranking::Pass>,
    /// Spots whose Wi-Wi estimate was refused for disagreeing with the route (logged once).
    refused_estimates: BTreeSet<SpotRef>,
    schedules_started: u32,
    clock_uncertainty_ns: i64,
    outputs: VecDeque<Output>,
}

impl Coordinator {
    /// `devices`: this UAV's Wi-Wi slaves; `receiver`: its 60 GHz receiver's mount (body
    /// frame, m); `route`: where it flies; `own_spots`: the spots this UAV offers as an owner.
    pub fn new(
        me: UavId,
        devices: Vec<SlaveDevice>,
        receiver: BodyVector,
        route: Route,
        own_spots: &[SpotAnnouncement],
        config: CoordinatorConfig,
        now: CommonTime,
    ) -> Self {
        let mut owner = Owner::new(config.owner.clone());
        let clocks = PeerClocks::new(config.peer_clock.clone());
        for spot in own_spots {
            owner.announce_spot(spot.clone(), now);
        }
        Self {
            me,
            config,
            devices,
            receiver,
            owner,
            route,
            own_pose: None,
            peer_poses: BTreeMap::new(),
            peer_devices: BTreeMap::new(),
            followed: Interest::default(),
            interest_stale: true,
            book: SpotBook::new(),
            estimators: BTreeMap::new(),
            unset: BTreeMap::new(),
            schedules: BTreeMap::new(),
            clocks,
            route_passes: BTreeMap::new(),
            refused_estimates: BTreeSet::new(),
            schedules_started: 0,
            clock_uncertainty_ns: 0,
            outputs: VecDeque::new(),
        }
    }

    /// A change of one of this UAV's own spots (moved beam, withdrawn).
    pub fn handle_own_spot(&mut self, spot: SpotAnnouncement, now: CommonTime) {
        self.owner.announce_spot(spot, now);
        self.drain_owner();
    }

    /// A new bound on this UAV's common-clock error, ns.
    pub fn set_clock_uncertainty(&mut self, uncertainty_ns: i64, now: CommonTime) {
        self.clock_uncertainty_ns = uncertainty_ns;
        self.owner.set_clock_uncertainty(uncertainty_ns);
        for visitor in self.schedules.values_mut() {
            visitor.handle_clock_uncertainty(uncertainty_ns, now);
        }
        self.drain_visitors();
    }

    /// This UAV's own pose: feeds the pass estimators and opens passes once the lock rule
    /// holds.
    pub fn handle_own_pose(&mut self, pose: &Pose) {
        self.own_pose = Some(pose.clone());
        for track in self.estimators.values_mut() {
            let _ = track.estimator.on_pose(pose);
        }
        let in_reach: Vec<SpotRef> = self
            .book
            .iter()
            .map(SpotAnnouncement::spot_ref)
            .filter(|s| !self.estimators.contains_key(s))
            .collect();
        for spot in in_reach {
            self.open_pass(&spot);
        }
    }

    /// A peer's pose; ignored unless the peer is followed (a subscription may still deliver
    /// a pose or two after it was dropped, and a viewer may hear everyone's).
    pub fn handle_peer_pose(&mut self, pose: &Pose) {
        if !self.followed.poses.contains(&pose.uav) {
            return;
        }
        for (spot, track) in &mut self.estimators {
            if spot.owner == pose.uav || track.anchor == pose.uav {
                let _ = track.estimator.on_pose(pose);
            }
        }
        self.peer_poses.insert(pose.uav.clone(), pose.clone());
    }

    /// A peer's [`Devices`]: where its Wi-Wi master sits, which the passes ranged against it
    /// need. Ignored unless the peer is followed.
    pub fn handle_peer_devices(&mut self, devices: Devices) {
        if self.followed.devices.contains(&devices.uav) {
            self.peer_devices.insert(devices.uav.clone(), devices);
        }
    }

    /// A stamp of `peer`'s clock (the time of its plan) that arrived when this clock read
    /// `now`. A peer found to disagree beyond the tolerance loses every schedule with this UAV,
    /// either way round, and gets no new one until the clocks agree again.
    pub fn handle_peer_stamp(&mut self, peer: &UavId, stamp: CommonTime, now: CommonTime) {
        match self.clocks.observe(peer, stamp, now) {
            Some(Verdict::Disagrees { offset_ns }) => {
                self.outputs.push_back(Output::Peer(peer.clone(), PeerChange::ClocksDisagree { offset_ns }));
                self.owner.handle_peer_clock_disagrees(peer, now);
                self.drain_owner();
                for (spot, visitor) in &mut self.schedules {
                    if &spot.owner == peer {
                        visitor.abort(AbortReason::ClockUncertain, now);
                    }
                }
                self.drain_visitors();
            }
            Some(Verdict::Agrees { offset_ns }) => {
                self.outputs.push_back(Output::Peer(peer.clone(), PeerChange::ClocksAgree { offset_ns }))
            }
            None => {}
        }
    }

    /// A satellite fix of this UAV or a peer, for the position baselines.
    pub fn handle_fix(&mut self, fix: &GnssFix) {
        for track in self.estimators.values_mut() {
            let _ = track.estimator.on_fix(fix);
        }
    }

    /// One of this UAV's Wi-Wi samples: updates the pass with the sample's peer, publishes the
    /// new estimate and revises that spot's schedule with it.
    pub fn handle_wiwi(&mut self, sample: &WiWiSample, now: CommonTime) {
        let mut estimates = Vec::new();
        for (spot, track) in &mut self.estimators {
            if track.anchor != sample.peer || track.estimator.on_wiwi(sample).is_err() {
                continue;
            }
            if let Some(prediction) = track.estimator.predict(sample.time) {
                estimates.push(prediction.to_estimate(self.me.clone(), spot.clone()));
            }
        }
        for estimate in estimates {
            let cutoff = self.config.revise_cutoff_ns;
            let route = self.route_passes.get(&estimate.spot);
            let edges = route.map_or(Edges::NEITHER, |pass| self.trusted_edges(&estimate, pass));
            let surer = Self::sure_edges(
                &estimate,
                route.map_or(self.config.route_sigma_ns, |p| self.route_sigma_ns(p)),
            );
            if let Some(route_entry) = route.map(|pass| pass.entry)
                && surer.on
                && surer.off
                && !edges.on
                && !edges.off
                && self.refused_estimates.insert(estimate.spot.clone())
            {
                warn!(
                    spot = %estimate.spot.spot,
                    owner = %estimate.spot.owner,
                    wiwi_entry_s = estimate.entry_time.as_secs_f64(),
                    route_entry_s = route_entry.as_secs_f64(),
                    "the Wi-Wi estimate disagrees with the route beyond their uncertainty: keeping the \
                     route's window (logged once per spot)"
                );
            }
            if let Some(visitor) = self.schedules.get_mut(&estimate.spot).filter(|_| edges.on || edges.off) {
                let prediction = Prediction::from_estimate(&estimate, self.clock_uncertainty_ns);
                let window = visitor.window();
                // Until the commit lock before switch-on the whole window follows the
                // estimate (a new epoch, committed again), once both its edges are trusted
                // and while a revision still commits in time on this link; after that, a
                // committed window is reshaped: each edge follows the estimate once that
                // edge is trusted, as it comes close.
                let revised = if now.saturating_add_nanos(cutoff) < window.on_time && visitor.can_revise(now)
                {
                    if edges.on && edges.off { visitor.revise(&prediction, now) } else { Ok(false) }
                } else {
                    visitor.reshape(&prediction, edges, now)
                };
                if let Err(e) = revised {
                    debug!(spot = ?estimate.spot, "no revision: {e}");
                }
            }
            self.outputs.push_back(Output::Estimate(estimate));
        }
        self.drain_visitors();
    }

    /// A spot announcement of another UAV. Withdrawn or expired spots end their schedule.
    pub fn handle_spot(&mut self, spot: SpotAnnouncement, now: CommonTime) {
        let key = spot.spot_ref();
        match self.book.handle_announcement(spot, now) {
            SpotUpdate::Added | SpotUpdate::Changed => {
                self.interest_stale = true;
                self.open_pass(&key);
            }
            SpotUpdate::Withdrawn | SpotUpdate::Expired => self.forget_spot(&key, now),
            SpotUpdate::Unchanged | SpotUpdate::Stale => {}
        }
    }

    /// The peers this UAV needs to hear, when that changed since the last call (and `None`
    /// when it did not); see [`Interest`]. The poses of peers no longer followed are
    /// forgotten, so that a stale one never opens a pass. Cheap when nothing changed: call it
    /// after every input.
    pub fn poll_interest(&mut self, now: CommonTime) -> Option<Interest> {
        if !std::mem::take(&mut self.interest_stale) {
            return None;
        }
        let owners: BTreeSet<UavId> = self
            .rank(now)
            .into_iter()
            .map(|pass| pass.spot.owner)
            .chain(self.estimators.keys().map(|spot| spot.owner.clone()))
            .collect();
        // While owners are ahead, the masters the devices are locked to are needed too.
        let devices: BTreeSet<UavId> = if owners.is_empty() {
            BTreeSet::new()
        } else {
            self.devices.iter().map(|d| d.peer.clone()).filter(|peer| peer != &self.me).collect()
        };
        let poses: BTreeSet<UavId> = owners.iter().chain(&devices).cloned().collect();
        let plans = owners.iter().chain(self.owner.visitors()).cloned().collect();
        let areas = Cell::near_path(&self.route.remaining(now), self.config.area_margin_m);
        let wanted = Interest { poses, plans, devices, areas };
        if wanted == self.followed {
            return None;
        }
        self.peer_poses.retain(|uav, _| wanted.poses.contains(uav));
        self.peer_devices.retain(|uav, _| wanted.devices.contains(uav));
        self.followed.clone_from(&wanted);
        Some(wanted)
    }

    /// Ranks the spots along the rest of the route, proposes windows for those within the
    /// horizon, abandons schedules whose spot dropped out before its window began, and returns
    /// the plan to publish.
    pub fn update_plan(&mut self, now: CommonTime) -> Plan {
        // Passes end as time goes by, and with them the need for their owners' poses.
        self.interest_stale = true;
        // A pass whose estimate says the visitor has left the spot is over: a later pass of
        // the same spot gets a fresh lock.
        self.estimators.retain(|_, track| track.estimator.predict(now).is_none_or(|p| p.exit_time >= now));
        let passes = self.rank(now);
        self.route_passes = passes.iter().map(|pass| (pass.spot.clone(), pass.clone())).collect();
        for (pass, prediction, value) in self.passes_to_propose(&passes, now) {
            self.schedules_started += 1;
            let Ok(id) = ScheduleId::new(format!("{}-{}", pass.spot.spot, self.schedules_started)) else {
                continue;
            };
            match Visitor::propose(
                id,
                self.me.clone(),
                pass.spot.clone(),
                &prediction,
                value,
                self.config.visitor.clone(),
                now,
            ) {
                Ok(visitor) => {
                    let window = visitor.window().clone();
                    self.outputs
                        .push_back(Output::Schedule(Role::Visitor, ScheduleChange::Proposed { window }));
                    self.schedules.insert(pass.spot.clone(), visitor);
                }
                Err(e) => debug!(spot = %pass.spot.spot, "cannot propose yet: {e}"),
            }
        }
        let dropped: Vec<SpotRef> = self
            .schedules
            .iter()
            .filter(|(spot, v)| !passes.iter().any(|p| &p.spot == *spot) && now < v.window().on_time)
            .map(|(spot, _)| spot.clone())
            .collect();
        for spot in dropped {
            if let Some(visitor) = self.schedules.get_mut(&spot) {
                info!(spot = %spot.spot, owner = %spot.owner, "the route no longer crosses the spot: abandoning its schedule");
                visitor.abort(AbortReason::SpotMissed, now);
            }
        }
        self.drain_visitors();
        ranking::plan(self.me.clone(), now, &passes, |spot| self.plan_status(spot))
    }

    /// The passes to propose now, each with its prediction and, under [`Policy::Value`], its
    /// bid. First come: every ranked pass within the negotiation horizon that has no schedule
    /// yet. By value: of those, and of the passes within
    /// [`AllocationConfig::lookahead_ns`](crate::allocation::AllocationConfig) beyond the
    /// horizon, the ones whose stay does not contend with the stay of a live schedule, and
    /// among them the subset without contending stays with the most expected data
    /// ([`allocation::stays_contend`], [`allocation::best_independent`]); the chosen ones
    /// within the horizon are proposed. Windows that overlap only by their margins do not
    /// contend: the radio hands over from one spot to the next as it flies on.
    fn passes_to_propose(
        &self,
        passes: &[ranking::Pass],
        now: CommonTime,
    ) -> Vec<(ranking::Pass, Prediction, Option<PassValue>)> {
        let allocation = &self.config.owner.allocation;
        let by_value = allocation.policy == Policy::Value;
        let reach_ns =
            self.config.negotiation_horizon_ns + if by_value { allocation.lookahead_ns } else { 0 };
        let open: Vec<(&ranking::Pass, Prediction)> = passes
            .iter()
            .filter(|pass| {
                !self.schedules.contains_key(&pass.spot)
                    && pass.entry.nanos_since(now) <= reach_ns
                    && !self.clocks.disagrees(&pass.spot.owner)
            })
            .map(|pass| (pass, self.best_prediction(pass, now)))
            .collect();
        let within = |pass: &ranking::Pass| pass.entry.nanos_since(now) <= self.config.negotiation_horizon_ns;
        if !by_value {
            return open
                .into_iter()
                .filter(|(p, _)| within(p))
                .map(|(p, pr)| (p.clone(), pr, None))
                .collect();
        }
        let stay = |pass: &ranking::Pass| Span { start: pass.entry, end: pass.exit };
        let busy: Vec<Span> = self
            .schedules
            .iter()
            .filter(|(_, v)| matches!(v.phase(), Phase::Proposed | Phase::Accepted | Phase::Committed))
            .filter_map(|(spot, _)| self.route_passes.get(spot).map(stay))
            .collect();
        let sized: Vec<(&ranking::Pass, Prediction, Span, PassValue)> = open
            .into_iter()
            .filter(|(pass, _)| !busy.iter().any(|b| allocation::stays_contend(b, &stay(pass))))
            .filter_map(|(pass, prediction)| {
                let edges = WindowEdges::of(&self.config.visitor, &prediction, now).ok()?;
                let value = self.pass_value(pass, &prediction, edges.on_time, edges.off_time);
                Some((pass, prediction, stay(pass), value))
            })
            .collect();
        let weights: Vec<f64> = sized
            .iter()
            .map(|(pass, _, _, value)| value.expected_bits * allocation.priority(&pass.spot.owner))
            .collect();
        allocation::best_independent(&weights, |i, j| allocation::stays_contend(&sized[i].2, &sized[j].2))
            .into_iter()
            .map(|i| &sized[i])
            .filter(|(pass, ..)| within(pass))
            .map(|(pass, prediction, _, value)| ((*pass).clone(), *prediction, Some(*value)))
            .collect()
    }

    /// What `pass` is worth flown in `window` as `prediction` forecasts it: the stay's data over
    /// the link model, times the chance that the window covers the stay.
    /// What `pass` is worth with its window switched on at `on_time` and off at `off_time`.
    fn pass_value(
        &self,
        pass: &ranking::Pass,
        prediction: &Prediction,
        on_time: CommonTime,
        off_time: CommonTime,
    ) -> PassValue {
        let Some(spot) = self.book.get(&pass.spot) else { return PassValue { expected_bits: 0.0 } };
        let owner = self.peer_poses.get(&spot.owner).map(|p| OwnerMotion::of(p, self.placement_sigma_m(p)));
        let middle = prediction.entry_time + prediction.exit_time.nanos_since(prediction.entry_time) / 2;
        let centre = ranking::centre_at(spot, owner.as_ref(), middle);
        let link = &self.config.owner.allocation.link;
        let bits = value::stay_bits(link, spot, centre, prediction.entry_time, prediction.exit_time, |t| {
            ranking::receiver_at(&self.route, &self.receiver, t)
        });
        value::pass_value(bits, value::coverage_probability(prediction, on_time, off_time))
    }

    /// Where a spot of the plan stands, and the window its schedule holds, for the published
    /// plan.
    pub fn plan_status(&self, spot: &SpotRef) -> (PlanStatus, Option<Window>) {
        let Some(visitor) = self.schedules.get(spot) else { return (PlanStatus::Ranked, None) };
        match visitor.phase() {
            Phase::Proposed | Phase::Accepted => (PlanStatus::Negotiating, Some(visitor.window().clone())),
            Phase::Committed => (PlanStatus::Committed, Some(visitor.window().clone())),
            _ => (PlanStatus::Ranked, None),
        }
    }

    /// A request to this UAV's schedule queryable; `None` for a request kind this build does not
    /// know (the driver then answers nothing and the visitor times out).
    pub fn handle_request(&mut self, request: &ScheduleRequest, now: CommonTime) -> Option<ScheduleReply> {
        let binding = match request {
            ScheduleRequest::Abort { .. } => None,
            request => Some(request.step()),
        };
        if let Some(step) = binding.filter(|s| self.clocks.disagrees(&s.visitor)) {
            return Some(ScheduleReply::Rejected { step, reason: RejectReason::ClockUncertain });
        }
        let reply = self.owner.handle_request(request, now).ok();
        // A new visitor's clock is to be watched.
        self.interest_stale = true;
        self.drain_owner();
        reply
    }

    /// The owner's reply to a request sent from [`Output::Transmit`].
    pub fn handle_reply(&mut self, request: &ScheduleRequest, reply: &ScheduleReply, now: CommonTime) {
        let step = request.step();
        if let Some(visitor) = self.schedules.values_mut().find(|v| v.window().schedule == step.schedule) {
            visitor.handle_reply(request, reply, now);
        }
        self.drain_visitors();
    }

    /// Another UAV's liveliness token went away: its spots, passes and schedules with it. The
    /// ended schedules are forgotten, so that an owner that comes back (a router restarted, a
    /// link healed) is negotiated with afresh if its spot is still ahead.
    pub fn handle_peer_lost(&mut self, uav: &UavId, now: CommonTime) {
        self.owner.handle_peer_lost(uav, now);
        self.drain_owner();
        for (spot, visitor) in &mut self.schedules {
            if &spot.owner == uav {
                visitor.handle_peer_lost(now);
            }
        }
        self.book.handle_owner_lost(uav);
        self.estimators.retain(|spot, _| &spot.owner != uav);
        self.interest_stale = true;
        self.peer_poses.remove(uav);
        self.clocks.forget(uav);
        self.drain_visitors();
        self.schedules.retain(|spot, _| &spot.owner != uav);
    }

    /// Ends every live schedule: the agent is shutting down.
    pub fn shutdown(&mut self, now: CommonTime) {
        for visitor in self.schedules.values_mut() {
            visitor.abort(AbortReason::Shutdown, now);
        }
        self.drain_visitors();
    }

    pub fn handle_timeout(&mut self, now: CommonTime) {
        for spot in self.book.handle_timeout(now) {
            self.forget_spot(&spot, now);
        }
        self.owner.handle_timeout(now);
        // Forgotten schedules take their visitors off the watch list.
        self.interest_stale = true;
        self.drain_owner();
        for visitor in self.schedules.values_mut() {
            visitor.handle_timeout(now);
        }
        self.drain_visitors();
    }

    /// When [`Coordinator::handle_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        let visitors = self.schedules.values().filter_map(Visitor::poll_timeout);
        visitors.chain(self.owner.poll_timeout()).chain(self.book.poll_timeout()).min()
    }

    /// The next thing to do. Call until `None` after every input.
    #[must_use]
    pub fn poll_output(&mut self, now: CommonTime) -> Option<Output> {
        if self.outputs.is_empty() {
            for visitor in self.schedules.values_mut() {
                if let Some(transmit) = visitor.poll_transmit(now) {
                    self.outputs.push_back(Output::Transmit(transmit));
                }
            }
            self.drain_visitors();
        }
        self.outputs.pop_front()
    }

    /// The Wi-Wi prediction of the spot's pass when it is surer than the route's, else the
    /// route's (a fresh estimator, seconds after its lock, knows less than the flight plan).
    fn best_prediction(&self, pass: &ranking::Pass, now: CommonTime) -> Prediction {
        let wiwi = self
            .estimators
            .get(&pass.spot)
            .and_then(|track| track.estimator.predict(now))
            .map(|p| p.to_estimate(self.me.clone(), pass.spot.clone()))
            .filter(|estimate| self.trusts(estimate, pass));
        match wiwi {
            Some(estimate) => Prediction::from_estimate(&estimate, self.clock_uncertainty_ns),
            None => Prediction {
                entry_time: pass.entry,
                exit_time: pass.exit,
                entry_sigma_ns: self.route_sigma_ns(pass),
                exit_sigma_ns: self.route_sigma_ns(pass),
                clock_uncertainty_ns: self.clock_uncertainty_ns,
            },
        }
    }

    /// The edges of `estimate` surer than a route prediction of σ `route_sigma_ns`.
    fn sure_edges(estimate: &Estimate, route_sigma_ns: i64) -> Edges {
        Edges { on: estimate.entry_sigma_ns < route_sigma_ns, off: estimate.exit_sigma_ns < route_sigma_ns }
    }

    /// Whether a Wi-Wi estimate replaces the route's prediction of `pass`: once it is surer
    /// than the route, and while both its instants lie within
    /// [`CoordinatorConfig::route_gate_sigmas`] combined σ of the route's.
    fn trusts(&self, estimate: &Estimate, pass: &ranking::Pass) -> bool {
        let edges = self.trusted_edges(estimate, pass);
        edges.on && edges.off
    }

    /// Each edge of a Wi-Wi estimate replaces the route's once it is surer than the route's and
    /// lies within [`CoordinatorConfig::route_gate_sigmas`] combined σ of it: the entry, a
    /// short horizon away, is trusted seconds before the exit is.
    fn trusted_edges(&self, estimate: &Estimate, pass: &ranking::Pass) -> Edges {
        let route_sigma_ns = self.route_sigma_ns(pass);
        let near_route = |estimated: CommonTime, sigma_ns: i64, route: CommonTime| {
            let allowed_ns = self.config.route_gate_sigmas * (route_sigma_ns as f64).hypot(sigma_ns as f64);
            (estimated.nanos_since(route) as f64).abs() <= allowed_ns
        };
        let sure = Self::sure_edges(estimate, route_sigma_ns);
        // Inside the spot the route's pass begins now: only the exit can be compared.
        let inside = pass.entry <= estimate.time;
        let entry_near = inside || near_route(estimate.entry_time, estimate.entry_sigma_ns, pass.entry);
        let exit_near = near_route(estimate.exit_time, estimate.exit_sigma_ns, pass.exit);
        // A track whose exit is off the route is broken as a whole: neither edge is taken.
        Edges { on: sure.on && entry_near && exit_near, off: sure.off && exit_near && entry_near }
    }

    /// The route's passes through the spots held, each carried spot placed from its owner's
    /// latest pose.
    fn rank(&self, now: CommonTime) -> Vec<ranking::Pass> {
        let owners =
            |owner: &UavId| self.peer_poses.get(owner).map(|p| OwnerMotion::of(p, self.placement_sigma_m(p)));
        // Before its first pose a UAV is taken to fly its route as RTK would hold it.
        let own_sigma_m = self.own_pose.as_ref().map_or(0.0, |p| self.placement_sigma_m(p));
        self.book.rank(&self.route, &self.receiver, &self.me, owners, own_sigma_m, now)
    }

    /// How far off a pose's position may be beyond what the route's σ allows for, 1σ per axis,
    /// m: nothing on RTK, a plain GNSS fix's error (`[estimation.position] gnss_sigma_m`)
    /// otherwise.
    fn placement_sigma_m(&self, pose: &Pose) -> f64 {
        ultraspot_estimation::placement_sigma_m(pose, self.config.estimators.position.gnss_sigma_m)
    }

    /// One σ of the route's prediction of `pass`, ns: the route's own, and the placement's.
    fn route_sigma_ns(&self, pass: &ranking::Pass) -> i64 {
        (self.config.route_sigma_ns as f64).hypot(pass.placement_sigma_ns as f64).round() as i64
    }

    /// The UAV whose master this UAV's devices range `owner`'s spot against: the owner itself
    /// when a device is locked to it, else the peer most devices are locked to.
    fn anchor_for(&self, owner: &UavId) -> Option<UavId> {
        if self.devices.iter().any(|d| &d.peer == owner) {
            return Some(owner.clone());
        }
        let mut counts: BTreeMap<&UavId, usize> = BTreeMap::new();
        for device in &self.devices {
            *counts.entry(&device.peer).or_default() += 1;
        }
        counts.into_iter().max_by_key(|(_, n)| *n).map(|(peer, _)| peer.clone())
    }

    /// Starts the pass estimator of `spot` once the [`LockRule`] holds and the ranked route
    /// passes through it, from the one pass model ([`PassSetup::for_pass`]).
    fn open_pass(&mut self, spot: &SpotRef) {
        // Only a pass the route is to fly: past a spot, a turn can point the straight line the
        // pass model draws back across it, and an estimator would start for a pass already over.
        if self.estimators.contains_key(spot) || !self.route_passes.contains_key(spot) {
            return;
        }
        let Some(anchor) = self.anchor_for(&spot.owner) else { return };
        let (Some(me), Some(owner), Some(anchor_pose), Some(announcement)) = (
            &self.own_pose,
            self.peer_poses.get(&spot.owner),
            self.peer_poses.get(&anchor),
            self.book.get(spot),
        ) else {
            return;
        };
        if !self.config.lock.holds(me, anchor_pose) {
            return;
        }
        let Some(master) = self.peer_devices.get(&anchor).map(|d| d.master) else {
            self.note_unset(
                spot,
                format!("no devices message from {anchor} yet: where its Wi-Wi master sits is unknown"),
            );
            return;
        };
        let Some(master) = master else {
            self.note_unset(spot, format!("{anchor} announces no Wi-Wi master"));
            return;
        };
        let devices: Vec<DeviceMount> = self
            .devices
            .iter()
            .filter(|d| d.peer == anchor)
            .map(|d| DeviceMount { uav: self.me.clone(), device: d.device.clone(), offset: d.offset })
            .collect();
        let inputs = PassInputs {
            visitor: me,
            devices: &devices,
            receiver: self.receiver,
            lambda_m: self.config.lambda_m,
            spot: announcement,
            owner,
            anchor: anchor_pose,
            master,
            gnss_sigma_m: self.config.estimators.position.gnss_sigma_m,
        };
        match PassSetup::for_pass(&inputs)
            .and_then(|setup| Ok((setup.build(self.config.method, &self.config.estimators)?, setup)))
        {
            Ok((mut estimator, setup)) => {
                let _ = estimator.on_pose(me);
                let _ = estimator.on_pose(anchor_pose);
                if owner.uav != anchor_pose.uav {
                    let _ = estimator.on_pose(owner);
                }
                info!(
                    spot = %spot.spot,
                    owner = %spot.owner,
                    %anchor,
                    d0_m = setup.lock.distance_m,
                    scenario = ?setup.scenario,
                    "pass estimator started"
                );
                self.unset.remove(spot);
                self.estimators.insert(spot.clone(), PassTrack { anchor, estimator });
            }
            // Spots the track does not cross, or has left, are no pass; nothing to report.
            Err(SetupError::MissesSpot | SetupError::PassBehind) => {}
            Err(e) => self.note_unset(spot, e.to_string()),
        }
    }

    /// Logs once per spot and reason why its pass estimator cannot start yet.
    fn note_unset(&mut self, spot: &SpotRef, why: String) {
        if self.unset.get(spot) != Some(&why) {
            warn!(spot = %spot.spot, owner = %spot.owner, "no Wi-Wi pass estimator yet: {why}");
            self.unset.insert(spot.clone(), why);
        }
    }

    fn forget_spot(&mut self, spot: &SpotRef, now: CommonTime) {
        self.estimators.remove(spot);
        self.interest_stale = true;
        if let Some(visitor) = self.schedules.get_mut(spot) {
            visitor.abort(AbortReason::SpotMissed, now);
        }
        self.drain_visitors();
    }

    fn drain_owner(&mut self) {
        while let Some(event) = self.owner.poll_event() {
            let (change, action) = match event {
                OwnerEvent::Reserved(window) => {
                    self.outputs
                        .push_back(Output::Schedule(Role::Owner, ScheduleChange::Accepted { window }));
                    continue;
                }
                OwnerEvent::Pending { window, decide_at } => {
                    let change = ScheduleChange::Pending { window, decide_at };
                    self.outputs.push_back(Output::Schedule(Role::Owner, change));
                    continue;
                }
                OwnerEvent::Committed(window) => {
                    (ScheduleChange::Committed { window: window.clone() }, Output::Arm(window))
                }
                OwnerEvent::Released { step, cause } => {
                    (ScheduleChange::Released { step: step.clone(), cause }, Output::Cancel(step))
                }
            };
            self.outputs.push_back(Output::Schedule(Role::Owner, change));
            self.outputs.push_back(action);
        }
    }

    fn drain_visitors(&mut self) {
        for visitor in self.schedules.values_mut() {
            while let Some(event) = visitor.poll_event() {
                let (change, action) = match event {
                    VisitorEvent::Committed(window) => {
                        (ScheduleChange::Committed { window: window.clone() }, Some(Output::Arm(window)))
                    }
                    VisitorEvent::Revised { previous, window } => (
                        ScheduleChange::Revised { previous_epoch: previous.epoch, window },
                        Some(Output::Cancel(previous)),
                    ),
                    VisitorEvent::Rejected { step, reason } => {
                        (ScheduleChange::Rejected { step: step.clone(), reason }, Some(Output::Cancel(step)))
                    }
                    VisitorEvent::Aborted { step, reason } => {
                        (ScheduleChange::Aborted { step: step.clone(), reason }, Some(Output::Cancel(step)))
                    }
                    VisitorEvent::Pending { window, decide_at } => {
                        (ScheduleChange::Pending { window, decide_at }, None)
                    }
                    VisitorEvent::Accepted(window) => (ScheduleChange::Accepted { window }, None),
                    VisitorEvent::Countered(window) => (ScheduleChange::Countered { window }, None),
                };
                self.outputs.push_back(Output::Schedule(Role::Visitor, change));
                self.outputs.extend(action);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{PI, TAU};

    use ultraspot_protocol::{DeviceId, Enu, FixKind, Quaternion, SpotId};

    use crate::route::RouteSpec;

    use super::*;
    use crate::negotiation::Transmit;

    const S: i64 = 1_000_000_000;

    fn uav(id: &str) -> UavId {
        UavId::new(id).unwrap()
    }

    fn pose(id: &str, t_s: i64, position: Enu, velocity: Enu) -> Pose {
        Pose {
            uav: uav(id),
            time: CommonTime(t_s * S),
            position,
            orientation: Quaternion::IDENTITY,
            velocity,
            fix: FixKind::Rtk,
        }
    }

    fn spot() -> SpotAnnouncement {
        SpotAnnouncement {
            owner: uav("a"),
            spot: SpotId::new("s1").unwrap(),
            epoch: 1,
            beam_origin: Enu::new(0.0, 0.0, 55.0),
            centre: Enu::new(0.0, 5.0, 50.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: CommonTime(0),
            valid_until: CommonTime(1_000 * S),
            withdrawn: false,
            transmitter_offset: None,
        }
    }

    /// The visitor's four slaves, locked to a's master.
    fn devices() -> Vec<SlaveDevice> {
        [("fl", 0.3, 0.3), ("fr", 0.3, -0.3), ("rl", -0.3, 0.3), ("rr", -0.3, -0.3)]
            .iter()
            .map(|&(d, forward, left)| SlaveDevice {
                device: DeviceId::new(d).unwrap(),
                peer: uav("a"),
                offset: BodyVector::new(forward, left, 0.0),
            })
            .collect()
    }

    /// The visitor's route: east along north = 5 m, up = 50 m at 1 m/s from east = −50 m at
    /// t = 0, so it is within w = 0.9 m of the beam axis (the east = 0 plane) from t = 49.1 s
    /// to t = 50.9 s.
    fn route() -> Route {
        let spec =
            RouteSpec { waypoints: vec![[-50.0, 5.0, 50.0], [50.0, 5.0, 50.0]], ..RouteSpec::default() };
        Route::new(&spec, CommonTime(0)).unwrap()
    }

    fn hover() -> Route {
        Route::new(&RouteSpec { hover: Some([0.0, 0.0, 55.0]), ..RouteSpec::default() }, CommonTime(0))
            .unwrap()
    }

    fn visitor_at(now: CommonTime) -> Coordinator {
        Coordinator::new(
            uav("b"),
            devices(),
            BodyVector::default(),
            route(),
            &[],
            CoordinatorConfig::default(),
            now,
        )
    }

    /// UAV a hovering and offering `spot()`.
    fn owner_at(now: CommonTime) -> Coordinator {
        Coordinator::new(
            uav("a"),
            vec![],
            BodyVector::default(),
            hover(),
            &[spot()],
            CoordinatorConfig::default(),
            now,
        )
    }

    /// What the coordinator asks the driver to do, its records for the flight log aside.
    fn drain(c: &mut Coordinator, now: CommonTime) -> Vec<Output> {
        drain_all(c, now)
            .into_iter()
            .filter(|o| !matches!(o, Output::Schedule(..) | Output::Peer(..)))
            .collect()
    }

    fn drain_all(c: &mut Coordinator, now: CommonTime) -> Vec<Output> {
        std::iter::from_fn(|| c.poll_output(now)).collect()
    }

    /// The names of the schedule records among `outputs`, with the side that wrote them.
    fn schedule_events(outputs: &[Output]) -> Vec<(Role, &'static str)> {
        outputs
            .iter()
            .filter_map(|o| match o {
                Output::Schedule(role, change) => Some((*role, change.event())),
                _ => None,
            })
            .collect()
    }

    /// Carries the visitor's requests to the owner and the replies back, with the time moved on
    /// to the next timer whenever neither has anything to send, until the visitor's schedule
    /// for `spot()` is committed (or 20 rounds). Returns the time then, the windows armed by
    /// each side and the schedule records of both, in order.
    #[allow(clippy::type_complexity)]
    fn negotiate(
        visitor: &mut Coordinator,
        owner: &mut Coordinator,
        mut now: CommonTime,
    ) -> (CommonTime, Vec<(&'static str, Window)>, Vec<(Role, &'static str)>) {
        let (mut armed, mut events) = (Vec::new(), Vec::new());
        for _ in 0..20 {
            let mut sent = false;
            let outputs = drain_all(visitor, now);
            events.extend(schedule_events(&outputs));
            for output in outputs {
                match output {
                    Output::Transmit(t) => {
                        assert_eq!(t.owner, uav("a"));
                        let reply = owner.handle_request(&t.request, now).unwrap();
                        visitor.handle_reply(&t.request, &reply, now);
                        sent = true;
                    }
                    Output::Arm(w) => armed.push(("b", w)),
                    Output::Schedule(..) | Output::Cancel(_) => {}
                    other => panic!("unexpected {other:?}"),
                }
            }
            let outputs = drain_all(owner, now);
            events.extend(schedule_events(&outputs));
            armed.extend(outputs.into_iter().filter_map(|o| match o {
                Output::Arm(w) => Some(("a", w)),
                _ => None,
            }));
            if visitor.plan_status(&spot().spot_ref()).0 == PlanStatus::Committed {
                let outputs = drain_all(visitor, now);
                events.extend(schedule_events(&outputs));
                armed.extend(outputs.into_iter().filter_map(|o| match o {
                    Output::Arm(w) => Some(("b", w)),
                    _ => None,
                }));
                break;
            }
            if !sent {
                let next = [visitor.poll_timeout(), owner.poll_timeout()].into_iter().flatten().min();
                now = next.expect("a timer runs while the schedule is open").max(now);
                owner.handle_timeout(now);
                visitor.handle_timeout(now);
            }
        }
        (now, armed, events)
    }

    #[test]
    fn visitor_and_owner_coordinators_commit_and_arm_the_same_window() {
        let now = CommonTime(10 * S);
        let mut owner = owner_at(now);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        // 39.1 s ahead: beyond the 20 s horizon, ranked but nothing proposed yet.
        let plan = visitor.update_plan(now);
        assert_eq!(plan.entries.len(), 1);
        assert_eq!(
            (plan.entries[0].entry_time, plan.entries[0].exit_time),
            (CommonTime(49_100_000_000), CommonTime(50_900_000_000))
        );
        assert_eq!(plan.entries[0].status, PlanStatus::Ranked);
        assert!(drain(&mut visitor, now).is_empty());
        // 14.1 s ahead: proposed from the route with its 300 ms σ.
        let now = CommonTime(35 * S);
        let _ = visitor.update_plan(now);
        let (status, proposed) = visitor.plan_status(&spot().spot_ref());
        assert_eq!(status, PlanStatus::Negotiating);
        assert_eq!(proposed.map(|w| (w.visitor, w.spot, w.epoch)), Some((uav("b"), spot().spot_ref(), 1)));
        let (decided, armed, events) = negotiate(&mut visitor, &mut owner, now);
        assert_eq!(armed.len(), 2, "{armed:?}");
        // The owner held the bid until 10 s before the window's switch-on at 48.498 s, then
        // reserved it (alone on the spot, as asked); the visitor's retry then heard so.
        assert_eq!(decided, CommonTime(38_498_000_000));
        // The flight-log records of both sides, in the order they happened: each logs the
        // wait for the decision once.
        assert_eq!(
            events,
            [
                (Role::Visitor, "proposed"),
                (Role::Owner, "pending"),
                (Role::Visitor, "pending"),
                (Role::Owner, "accepted"),
                (Role::Visitor, "accepted"),
                (Role::Owner, "committed"),
                (Role::Visitor, "committed")
            ],
            "{events:?}"
        );
        assert_eq!(armed[0].1, armed[1].1, "both sides arm one window");
        let w = &armed[0].1;
        // The route puts the pass at [49.1 s, 50.9 s] with σ = 300 ms: each edge 2σ + the
        // 2 ms guard out, [48.498 s, 51.502 s]; the window's guard (no clock uncertainty) is the
        // 2 ms and the trigger's 10 ms tolerance.
        assert_eq!(
            (w.on_time, w.off_time, w.guard_ns),
            (CommonTime(48_498_000_000), CommonTime(51_502_000_000), 12_000_000)
        );
        // The published plan carries the committed window to observers.
        assert_eq!(visitor.plan_status(&spot().spot_ref()), (PlanStatus::Committed, Some(w.clone())));
    }

    #[test]
    fn a_withdrawn_spot_or_a_lost_owner_ends_the_schedule() {
        let now = CommonTime(35 * S);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        let _ = visitor.update_plan(now);
        let _ = drain(&mut visitor, now);
        visitor.handle_peer_lost(&uav("a"), now);
        let outputs = drain(&mut visitor, now);
        assert!(outputs.iter().any(|o| matches!(o, Output::Cancel(_))), "{outputs:?}");
        assert_eq!(visitor.plan_status(&spot().spot_ref()), (PlanStatus::Ranked, None));

        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        let _ = visitor.update_plan(now);
        let _ = drain(&mut visitor, now);
        visitor.handle_spot(SpotAnnouncement { epoch: 2, withdrawn: true, ..spot() }, now);
        let outputs = drain(&mut visitor, now);
        assert!(outputs.iter().any(|o| matches!(o, Output::Cancel(_))), "{outputs:?}");
    }

    /// Feeds `peer`'s plan stamps to `c` as if they arrived `lag_ns` after they were taken.
    fn hear_stamps(c: &mut Coordinator, peer: &str, lag_ns: i64, now: CommonTime) {
        for i in 0..PeerClockConfig::default().samples as i64 {
            let stamp = now - lag_ns + (i - 20) * 100 * NANOS_PER_MILLI;
            c.handle_peer_stamp(&uav(peer), stamp, stamp + lag_ns);
        }
    }

    #[test]
    fn a_visitor_whose_clock_disagrees_with_the_owner_refuses_to_propose_and_commit() {
        let now = CommonTime(35 * S);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        hear_stamps(&mut visitor, "a", 2 * S, now);
        let _ = visitor.update_plan(now);
        let outputs = drain_all(&mut visitor, now);
        assert!(
            matches!(outputs.as_slice(), [Output::Peer(peer, PeerChange::ClocksDisagree { offset_ns })]
                if peer.as_str() == "a" && *offset_ns != 0),
            "nothing proposed to an owner 2 s off, and the disagreement recorded: {outputs:?}"
        );
        assert_eq!(visitor.plan_status(&spot().spot_ref()), (PlanStatus::Ranked, None));

        // Found out after the commit: the committed window is aborted and its trigger cancelled.
        let mut owner = owner_at(now);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        let _ = visitor.update_plan(now);
        let (now, ..) = negotiate(&mut visitor, &mut owner, now);
        assert_eq!(visitor.plan_status(&spot().spot_ref()).0, PlanStatus::Committed);
        hear_stamps(&mut visitor, "a", -S, now);
        let outputs = drain(&mut visitor, now);
        assert!(outputs.iter().any(|o| matches!(o, Output::Cancel(_))), "{outputs:?}");
        let abort = outputs.iter().find_map(|o| match o {
            Output::Transmit(Transmit { request: ScheduleRequest::Abort { reason, .. }, .. }) => Some(reason),
            _ => None,
        });
        assert_eq!(abort, Some(&AbortReason::ClockUncertain), "{outputs:?}");
    }

    #[test]
    fn an_owner_rejects_and_releases_a_visitor_whose_clock_disagrees() {
        let now = CommonTime(35 * S);
        let mut owner = owner_at(now);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        let _ = visitor.update_plan(now);
        let Some(Output::Transmit(propose)) = drain(&mut visitor, now).into_iter().next() else {
            panic!("the visitor proposes")
        };
        let Some(ScheduleReply::Pending { decide_at, .. }) = owner.handle_request(&propose.request, now)
        else {
            panic!("the owner holds the bid until its decision")
        };
        let now = decide_at;
        owner.handle_timeout(now);
        let accepted = owner.handle_request(&propose.request, now).unwrap();
        assert!(matches!(accepted, ScheduleReply::Accepted(_)), "{accepted:?}");
        // Stamps 300 ms in the future: the visitor's clock is ahead beyond the 100 ms tolerance.
        hear_stamps(&mut owner, "b", -300 * NANOS_PER_MILLI, now);
        assert!(
            drain(&mut owner, now).iter().any(|o| matches!(o, Output::Cancel(_))),
            "reservation released"
        );
        let Some(ScheduleReply::Rejected { reason, .. }) = owner.handle_request(&propose.request, now) else {
            panic!("a retry is refused")
        };
        assert_eq!(reason, RejectReason::ClockUncertain);
        // Within the tolerance again (a corrected offset): it may negotiate again.
        hear_stamps(&mut owner, "b", 5 * NANOS_PER_MILLI, now);
        assert!(!owner.clocks.disagrees(&uav("b")));
    }

    #[test]
    fn an_owner_lost_and_back_is_negotiated_with_afresh() {
        let now = CommonTime(35 * S);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        let _ = visitor.update_plan(now);
        let first = drain(&mut visitor, now);
        visitor.handle_peer_lost(&uav("a"), now);
        let _ = drain(&mut visitor, now);
        // The owner's next announcement, after the router came back.
        let later = now + S;
        visitor.handle_spot(spot(), later);
        let _ = visitor.update_plan(later);
        let second = drain(&mut visitor, later);
        let proposed = |outputs: &[Output]| {
            outputs.iter().find_map(|o| match o {
                Output::Transmit(Transmit { request: ScheduleRequest::Bid { window, .. }, .. }) => {
                    Some(window.schedule.clone())
                }
                _ => None,
            })
        };
        let (a, b) = (proposed(&first), proposed(&second));
        assert!(a.is_some() && b.is_some() && a != b, "a new schedule after the loss: {a:?} then {b:?}");
    }

    #[test]
    fn a_visitor_follows_the_owners_whose_spots_its_route_crosses_until_it_has_passed() {
        let now = CommonTime(0);
        let mut visitor = visitor_at(now);
        // x's spot is 40 m north of the route, which never comes within its 0.9 m.
        let aside = SpotAnnouncement {
            owner: uav("x"),
            centre: Enu::new(0.0, 45.0, 50.0),
            beam_origin: Enu::new(0.0, 40.0, 55.0),
            ..spot()
        };
        visitor.handle_spot(spot(), now);
        visitor.handle_spot(aside, now);
        let only_a = BTreeSet::from([uav("a")]);
        // The route, (−50, 5) to (50, 5), and 20 m around it: east −70…70, north −15…25.
        let areas = (-4..=3).flat_map(|east| (-1..=1).map(move |north| Cell { east, north })).collect();
        assert_eq!(
            visitor.poll_interest(now),
            Some(Interest { poses: only_a.clone(), plans: only_a.clone(), devices: only_a, areas })
        );
        assert_eq!(visitor.poll_interest(now), None, "nothing changed");
        visitor.handle_peer_pose(&pose("x", 0, Enu::new(0.0, 40.0, 55.0), Enu::ZERO));
        visitor.handle_peer_pose(&pose("a", 0, Enu::new(0.0, 0.0, 55.0), Enu::ZERO));
        assert_eq!(visitor.peer_poses.keys().collect::<Vec<_>>(), [&uav("a")], "x is not followed");
        // Past the exit at 50.9 s (no own pose, so no estimator holds a on): a is let go and
        // its pose forgotten.
        let later = CommonTime(52 * S);
        let _ = visitor.update_plan(later);
        let interest = visitor.poll_interest(later).unwrap();
        assert!(interest.poses.is_empty() && interest.plans.is_empty(), "{interest:?}");
        // From the planned position (about 2, 5) on: the cells behind it are let go.
        assert_eq!(interest.areas.first(), Some(&Cell { east: -1, north: -1 }));
        assert!(visitor.peer_poses.is_empty());
        // An owner hovering where no spot is on its way follows nobody's pose, and the plans
        // of the visitors that asked for its beam.
        let mut owner = owner_at(now);
        let around_the_hover = Cell::near_path(&[Enu::new(0.0, 0.0, 55.0)], 20.0);
        assert_eq!(
            owner.poll_interest(now),
            Some(Interest { areas: around_the_hover.clone(), ..Interest::default() })
        );
        let window = Window {
            schedule: ScheduleId::new("s1-1").unwrap(),
            visitor: uav("b"),
            spot: spot().spot_ref(),
            on_time: CommonTime(49 * S),
            off_time: CommonTime(51 * S),
            guard_ns: 500 * NANOS_PER_MILLI,
            commit_deadline: CommonTime(40 * S),
            epoch: 1,
        };
        assert!(owner.handle_request(&ScheduleRequest::Propose(window), now).is_some());
        assert_eq!(
            owner.poll_interest(now),
            Some(Interest {
                plans: BTreeSet::from([uav("b")]),
                poses: BTreeSet::new(),
                devices: BTreeSet::new(),
                areas: around_the_hover
            })
        );
    }

    #[test]
    fn a_wiwi_estimate_replaces_the_route_only_when_surer_and_consistent_with_it() {
        let visitor = visitor_at(CommonTime(0));
        // The route puts the pass at 49.1–50.9 s with σ = 300 ms; the gate is 3 combined σ.
        let (entry, exit) = (CommonTime(49_100_000_000), CommonTime(50_900_000_000));
        let route = ranking::Pass { spot: spot().spot_ref(), entry, exit, placement_sigma_ns: 0 };
        let estimate = |shift_ms: i64, sigma_ms: i64| Estimate {
            uav: uav("b"),
            spot: spot().spot_ref(),
            method: EstimateMethod::Fusion,
            time: CommonTime(30 * S),
            entry_time: entry + shift_ms * NANOS_PER_MILLI,
            exit_time: exit + shift_ms * NANOS_PER_MILLI,
            entry_sigma_ns: sigma_ms * NANOS_PER_MILLI,
            exit_sigma_ns: sigma_ms * NANOS_PER_MILLI,
            distance_m: 30.0,
        };
        assert!(visitor.trusts(&estimate(-400, 50), &route), "wind-sized: 400 ms of the 912 ms allowed");
        assert!(!visitor.trusts(&estimate(-400, 300), &route), "not surer than the route");
        // 3·√(300² + 50²) = 912 ms: 1.2 s early is a broken phase track, not wind (the
        // three-ground-spots fly-by produced estimates of 27 ms σ that were 1.5 s early).
        assert!(!visitor.trusts(&estimate(-1_200, 50), &route));
        assert!(!visitor.trusts(&estimate(1_000, 50), &route));
        // A spot placed from plain GNSS poses, 2 m (1σ) off, is 2 s off at 1 m/s: 3·√(2.02² +
        // 0.05²) s = 6.07 s allowed, and a route that sure trusts a 400 ms Wi-Wi estimate too.
        let placed = ranking::Pass { placement_sigma_ns: 2_000 * NANOS_PER_MILLI, ..route };
        assert!(visitor.trusts(&estimate(-1_200, 50), &placed));
        assert!(visitor.trusts(&estimate(6_000, 50), &placed));
        assert!(!visitor.trusts(&estimate(6_100, 50), &placed));
        assert!(visitor.trusts(&estimate(0, 400), &placed));
    }

    /// b's pose on the route at `t_ms`: east at 1 m/s from east = −50 m at t = 0, level.
    fn on_route(t_ms: i64) -> Pose {
        Pose {
            uav: uav("b"),
            time: CommonTime(t_ms * NANOS_PER_MILLI),
            position: Enu::new(-50.0 + t_ms as f64 / 1e3, 5.0, 50.0),
            orientation: Quaternion::IDENTITY,
            velocity: Enu::new(1.0, 0.0, 0.0),
            fix: FixKind::Rtk,
        }
    }

    #[test]
    fn a_pass_estimator_locks_once_the_rule_holds_and_the_masters_mount_is_known() {
        let now = CommonTime(0);
        let mut visitor = visitor_at(now);
        visitor.handle_spot(spot(), now);
        // The route is ranked (1 Hz): a pass through the spot is ahead.
        let _ = visitor.update_plan(now);
        let interest = visitor.poll_interest(now).unwrap();
        assert_eq!(
            (&interest.poses, &interest.devices),
            (&BTreeSet::from([uav("a")]), &BTreeSet::from([uav("a")]))
        );
        let owner = pose("a", 0, Enu::new(0.0, 0.0, 55.0), Enu::ZERO);
        visitor.handle_peer_pose(&owner);
        // Hovering 50 m off: the lock waits for motion along a track.
        visitor.handle_own_pose(&Pose { velocity: Enu::ZERO, ..on_route(0) });
        assert!(visitor.estimators.is_empty());
        // Moving, but a's devices unheard: where its master sits is unknown.
        visitor.handle_own_pose(&on_route(0));
        assert!(visitor.estimators.is_empty());
        assert_eq!(visitor.unset.len(), 1, "the reason is noted once");
        visitor.handle_peer_devices(Devices {
            uav: uav("a"),
            master: Some(BodyVector::default()),
            slaves: vec![],
        });
        visitor.handle_own_pose(&on_route(50));
        assert_eq!(visitor.estimators.len(), 1);

        // 40 s of exact Wi-Wi phases at 20 Hz from the four corners to a's master at (0, 0, 55):
        // the published estimate puts the entry at 49.1 s, the receiver (at the body centre)
        // 0.9 m before the beam.
        let master = Enu::new(0.0, 0.0, 55.0);
        let mut last = None;
        for k in 1..=800i64 {
            let body = on_route(50 + k * 50);
            let now = body.time;
            if k % 2 == 0 {
                visitor.handle_own_pose(&body);
                visitor.handle_peer_pose(&Pose { time: now, ..owner.clone() });
            }
            for (seq, slave) in devices().iter().enumerate() {
                let antenna = body.position.add(&Enu::new(slave.offset.forward, slave.offset.left, 0.0));
                let range_m = master.distance(&antenna);
                let sample = WiWiSample {
                    uav: uav("b"),
                    device: slave.device.clone(),
                    peer: uav("a"),
                    seq: (k * 4 + seq as i64) as u32,
                    time: now,
                    phase_rad: PI - (PI + TAU * range_m / WIWI_WAVELENGTH_M).rem_euclid(TAU),
                    rssi_dbm: -60.0,
                };
                visitor.handle_wiwi(&sample, now);
            }
            for output in drain(&mut visitor, now) {
                if let Output::Estimate(estimate) = output {
                    last = Some(estimate);
                }
            }
        }
        let estimate = last.expect("estimates are published");
        let error_ms = estimate.entry_time.nanos_since(CommonTime(49_100_000_000)) as f64 / 1e6;
        assert!(error_ms.abs() < 10.0, "entry {error_ms} ms off: {estimate:?}");
        // 9 s ahead, σ holds the speed's uncertainty over the remaining flight.
        assert!(estimate.entry_sigma_ns < 300 * NANOS_PER_MILLI, "{estimate:?}");
        assert_eq!(estimate.method, EstimateMethod::Fusion);
    }
}
