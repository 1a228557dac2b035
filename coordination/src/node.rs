//! One agent minus its sockets.
//!
//! A [`Node`] is everything `ultraspot agent` decides, sans I/O: the [`Coordinator`], the
//! guidance core, and the agent's own announcements on the 1 Hz period (its spots, placed from
//! its pose when it carries them; its Wi-Wi devices; its plan). It takes plain values with
//! `now` as an argument and hands out [`NodeOutput`]s: what to publish, which requests to
//! send, which windows to arm or cancel, whose data to follow. The Zenoh runtime
//! (the agent's runtime) drives one; the scenario runner's in-process swarm drives one per UAV
//! on the scenario clock. So the windows that runner scores are the windows the binary fires.
//!
//! Call [`Node::handle_timeout`] when [`Node::poll_timeout`] has passed, and drain
//! [`Node::poll_output`] after every input.

use std::collections::{BTreeMap, VecDeque};

use ultraspot_protocol::lifecycle::{PeerRecord, ScheduleRecord};
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::time::{NANOS_PER_MILLI, NANOS_PER_SEC};
use ultraspot_protocol::{
    BodyVector, CommonTime, Devices, Enu, Estimate, Guidance, Plan, Pose, ScheduleReply, ScheduleRequest,
    ScheduleStep, SlaveDevice, SpotAnnouncement, SpotId, SpotRef, UavId, WiWiSample, Window,
};

use crate::coordinator::{Coordinator, CoordinatorConfig, Interest, Output};
use crate::guidance::{GuidanceConfig, GuidanceCore};
use crate::measurement::SourceEvent;
use crate::negotiation::Transmit;
use crate::route::Route;
use crate::spot::SpotConfig;

/// Owners re-announce their spots and devices, and visitors re-rank and publish their plan,
/// this often on the common clock (SPEC §4: 1 Hz).
pub const PERIOD_NS: i64 = NANOS_PER_SEC;
/// A carried spot whose centre moved more than this since its epoch was raised gets a new
/// epoch, m (the simulator's announcer does the same).
pub const EPOCH_MOVE_M: f64 = 0.01;
/// A spot's estimate is published at most this often on the common clock, ns (10 Hz). The
/// coordinator and the guidance act on every one, one per Wi-Wi sample and spot (tens a
/// second each); a viewer needs no more than this, and on a loaded host the puts of every
/// one kept the agent's loop from its inbound messages.
pub const ESTIMATE_PERIOD_NS: i64 = 100 * NANOS_PER_MILLI;

/// What a node is, from its configuration.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    pub uav: UavId,
    pub route: Route,
    /// This UAV's Wi-Wi master, m, body frame, if it carries one.
    pub master: Option<BodyVector>,
    /// Its 60 GHz receiver, m, body frame.
    pub receiver: BodyVector,
    /// Its Wi-Wi slaves.
    pub devices: Vec<SlaveDevice>,
    /// The spots it offers.
    pub spots: Vec<SpotConfig>,
    pub coordinator: CoordinatorConfig,
    pub guidance: GuidanceConfig,
}

/// A message for the swarm, on its own key.
#[derive(Debug, Clone, PartialEq)]
pub enum Outbound {
    /// This UAV's pose.
    Pose(Pose),
    /// One of this UAV's Wi-Wi reports.
    WiWi(WiWiSample),
    /// One of this UAV's spots, on its key and its cell's.
    Spot(SpotAnnouncement),
    Plan(Plan),
    Devices(Devices),
    Estimate(Estimate),
    Guidance(Guidance),
}

/// What the driver must do, drained by [`Node::poll_output`].
#[derive(Debug, Clone, PartialEq)]
pub enum NodeOutput {
    Publish(Outbound),
    /// Send this request to the owner's schedule queryable; hand the reply (with the request)
    /// to [`Node::handle_reply`].
    Request(Transmit),
    /// Arm the transceiver trigger for this committed window.
    Arm(Window),
    /// Void any trigger armed for this epoch (and older ones) of the schedule.
    Cancel(ScheduleStep),
    /// Hear exactly these peers' poses, plans and devices, and these cells' spots.
    Follow(Interest),
    /// What the node decided or learnt, stamped: for the flight log (a `schedule` or `peer`
    /// record).
    Record(LogRecord),
}

/// One agent's decisions, sans I/O.
pub struct Node {
    uav: UavId,
    route: Route,
    spots: Vec<SpotConfig>,
    devices: Option<Devices>,
    /// When the agent started: its spots are offered from then on.
    start: CommonTime,
    next_period: CommonTime,
    /// Each own spot's epoch and the centre it was raised at, m, ENU.
    epochs: BTreeMap<SpotId, (u32, Enu)>,
    own_position: Option<Enu>,
    /// When each spot's estimate was last published.
    estimates_published: BTreeMap<SpotRef, CommonTime>,
    coordinator: Coordinator,
    guidance: GuidanceCore,
    outputs: VecDeque<NodeOutput>,
}

impl Node {
    /// A node starting at `now`: its first period is due at once.
    pub fn new(config: NodeConfig, now: CommonTime) -> Node {
        let devices = (config.master.is_some() || !config.devices.is_empty()).then(|| Devices {
            uav: config.uav.clone(),
            master: config.master,
            slaves: config.devices.clone(),
        });
        let mut node = Node {
            uav: config.uav.clone(),
            route: config.route.clone(),
            spots: config.spots,
            devices,
            start: now,
            next_period: now,
            epochs: BTreeMap::new(),
            own_position: None,
            estimates_published: BTreeMap::new(),
            guidance: GuidanceCore::new(config.uav.clone(), config.guidance),
            coordinator: Coordinator::new(
                config.uav,
                config.devices,
                config.receiver,
                config.route,
                &[],
                config.coordinator,
                now,
            ),
            outputs: VecDeque::new(),
        };
        for spot in node.own_spots(now) {
            node.coordinator.handle_own_spot(spot, now);
        }
        node
    }

    pub fn uav(&self) -> &UavId {
        &self.uav
    }

    /// A new bound on this UAV's common-clock error, ns.
    pub fn set_clock_uncertainty(&mut self, uncertainty_ns: i64, now: CommonTime) {
        self.coordinator.set_clock_uncertainty(uncertainty_ns, now);
    }

    /// One of this UAV's own measurements: published, and fed to the cores.
    pub fn handle_measurement(&mut self, event: SourceEvent, now: CommonTime) {
        match event {
            SourceEvent::Pose(pose) => {
                self.own_position = Some(pose.position);
                self.coordinator.handle_own_pose(&pose);
                self.guidance.handle_pose(&pose);
                self.outputs.push_back(NodeOutput::Publish(Outbound::Pose(pose)));
            }
            SourceEvent::WiWi(sample) => {
                self.coordinator.handle_wiwi(&sample, now);
                self.guidance.handle_wiwi(&sample);
                self.outputs.push_back(NodeOutput::Publish(Outbound::WiWi(sample)));
            }
            SourceEvent::Gnss(fix) => self.coordinator.handle_fix(&fix),
        }
    }

    /// Another UAV's spot announcement.
    pub fn handle_spot(&mut self, spot: SpotAnnouncement, now: CommonTime) {
        self.coordinator.handle_spot(spot, now);
    }

    /// Another UAV's pose.
    pub fn handle_peer_pose(&mut self, pose: &Pose) {
        self.coordinator.handle_peer_pose(pose);
    }

    /// Another UAV's devices.
    pub fn handle_peer_devices(&mut self, devices: Devices) {
        self.coordinator.handle_peer_devices(devices);
    }

    /// A stamp of `peer`'s clock (its plan's time) that arrived when this clock read `now`.
    pub fn handle_peer_stamp(&mut self, peer: &UavId, stamp: CommonTime, now: CommonTime) {
        self.coordinator.handle_peer_stamp(peer, stamp, now);
    }

    /// Another UAV's liveliness token went away.
    pub fn handle_peer_lost(&mut self, peer: &UavId, now: CommonTime) {
        self.coordinator.handle_peer_lost(peer, now);
    }

    /// A request to this UAV's schedule queryable; `None` for a kind this build does not know.
    pub fn handle_request(&mut self, request: &ScheduleRequest, now: CommonTime) -> Option<ScheduleReply> {
        self.coordinator.handle_request(request, now)
    }

    /// The owner's reply to a request from [`NodeOutput::Request`].
    pub fn handle_reply(&mut self, request: &ScheduleRequest, reply: &ScheduleReply, now: CommonTime) {
        self.coordinator.handle_reply(request, reply, now);
    }

    /// Ends every live schedule: the agent is shutting down.
    pub fn shutdown(&mut self, now: CommonTime) {
        self.coordinator.shutdown(now);
    }

    /// The period's announcements once it is due, and the coordinator's timers.
    pub fn handle_timeout(&mut self, now: CommonTime) {
        if now >= self.next_period {
            for spot in self.own_spots(now) {
                self.coordinator.handle_own_spot(spot.clone(), now);
                self.outputs.push_back(NodeOutput::Publish(Outbound::Spot(spot)));
            }
            if let Some(devices) = &self.devices {
                self.outputs.push_back(NodeOutput::Publish(Outbound::Devices(devices.clone())));
            }
            let plan = self.coordinator.update_plan(now);
            self.outputs.push_back(NodeOutput::Publish(Outbound::Plan(plan)));
            self.next_period = now + PERIOD_NS;
        }
        if self.coordinator.poll_timeout().is_some_and(|t| t <= now) {
            self.coordinator.handle_timeout(now);
        }
    }

    /// When [`Node::handle_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> CommonTime {
        [self.coordinator.poll_timeout(), self.guidance.poll_timeout()]
            .into_iter()
            .flatten()
            .fold(self.next_period, CommonTime::min)
    }

    /// The next thing to do. Call until `None` after every input.
    #[must_use]
    pub fn poll_output(&mut self, now: CommonTime) -> Option<NodeOutput> {
        if self.outputs.is_empty() {
            self.collect(now);
        }
        self.outputs.pop_front()
    }

    fn collect(&mut self, now: CommonTime) {
        while let Some(output) = self.coordinator.poll_output(now) {
            self.outputs.push_back(match output {
                Output::Transmit(transmit) => NodeOutput::Request(transmit),
                Output::Estimate(estimate) => {
                    self.guidance.handle_estimate(&estimate);
                    let last = self.estimates_published.get(&estimate.spot);
                    if last.is_some_and(|t| estimate.time.nanos_since(*t) < ESTIMATE_PERIOD_NS) {
                        continue;
                    }
                    // Only the spots estimated within the last period are kept: the map stays as
                    // small as the passes under way.
                    self.estimates_published
                        .retain(|_, t| estimate.time.nanos_since(*t) < ESTIMATE_PERIOD_NS);
                    self.estimates_published.insert(estimate.spot.clone(), estimate.time);
                    NodeOutput::Publish(Outbound::Estimate(estimate))
                }
                Output::Arm(window) => {
                    self.guidance.handle_window(&window);
                    NodeOutput::Arm(window)
                }
                Output::Cancel(step) => {
                    self.guidance.handle_cancel(&step);
                    NodeOutput::Cancel(step)
                }
                Output::Schedule(role, change) => NodeOutput::Record(LogRecord::Schedule(ScheduleRecord {
                    uav: self.uav.clone(),
                    time: now,
                    role,
                    change,
                })),
                Output::Peer(peer, change) => NodeOutput::Record(LogRecord::Peer(PeerRecord {
                    uav: self.uav.clone(),
                    time: now,
                    peer,
                    change,
                })),
            });
        }
        if let Some(interest) = self.coordinator.poll_interest(now) {
            self.outputs.push_back(NodeOutput::Follow(interest));
        }
        while let Some(guidance) = self.guidance.poll_guidance(now) {
            self.outputs.push_back(NodeOutput::Publish(Outbound::Guidance(guidance)));
        }
    }

    /// This UAV's spots as they stand at `now`: a carried spot where its body is (the latest
    /// pose, or the route's plan before the first), its epoch raised when it has moved.
    fn own_spots(&mut self, now: CommonTime) -> Vec<SpotAnnouncement> {
        let body = self.own_position.unwrap_or_else(|| self.route.state(now).position);
        let (uav, start) = (self.uav.clone(), self.start);
        self.spots
            .iter()
            .map(|config| {
                let placed = config.announcement(&uav, 1, start, now, &body);
                let (epoch, at) = self.epochs.entry(config.id.clone()).or_insert((1, placed.centre));
                if at.distance(&placed.centre) > EPOCH_MOVE_M {
                    *epoch += 1;
                    *at = placed.centre;
                }
                SpotAnnouncement { epoch: *epoch, ..placed }
            })
            .collect()
    }
}
