//! The agents themselves, flown in process on the scenario clock: what fires, scored.
//!
//! [`fly`] gives every UAV of a simulated run the [`Node`] the `ultraspot agent` binary runs
//! (its coordinator, negotiation and trigger planning, from the same settings as the
//! `agent.toml` the multi-process tests write for it, [`ultraspot_sim::agents`]) and plays the run's records into
//! them in time order: each UAV's own poses, fixes and Wi-Wi reports as its source would
//! deliver them. What a node publishes reaches only those that follow it (its pose, plan and
//! devices to the peers that asked for them, a spot to the agents hearing its cell), as Zenoh
//! subscriptions would, over the scenario's `[network]`: each ordered pair of UAVs a
//! [`PeerLink`] with its delay and jitter, on which poses are lost in bursts. Schedule
//! requests and replies take the same links each way. Triggers are armed, cancelled and fired
//! by each UAV's [`TriggerPlan`] at their planned instants. Nothing reads a clock or a socket,
//! so a (scenario, seed) flies the same way every time.
//!
//! The result is the windows the visitors' radios would switch on for, beside the truth of
//! each pass: [`LivePass`].

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ultraspot_coordination::coordinator::Interest;
use ultraspot_coordination::measurement::SourceEvent;
use ultraspot_coordination::node::{Node, NodeOutput, Outbound};
use ultraspot_coordination::route::Route;
use ultraspot_coordination::settings::{AllocationSettings, WindowConfig};
use ultraspot_coordination::trigger::TriggerPlan;
use ultraspot_protocol::area::Cell;
use ultraspot_protocol::lifecycle::ArmedRecord;
use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{
    CommonTime, Devices, Plan, Pose, ScheduleReply, ScheduleRequest, SpotAnnouncement, TriggerEdge,
    TriggerEvent, UavId,
};

use ultraspot_sim::network::{NetworkConfig, PeerLink};

use crate::scenario::Scenario;

/// How the in-process swarm's network behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// The network between the agents instead of the scenario's `[network]`.
    pub network: Option<NetworkConfig>,
    /// How long after the last record the swarm keeps running, ns: the triggers of a pass at
    /// the very end still fire.
    pub tail_ns: i64,
    /// Every agent's `[window]` settings (default: the agent's).
    pub window: WindowConfig,
    /// Every agent's `[allocation]` settings (default: the agent's).
    pub allocation: AllocationSettings,
    /// Share of schedule requests and of replies lost on the way, each independently, 0–1:
    /// what `[faults] drop_negotiation` does to a real agent.
    pub negotiation_loss: f64,
    /// Seeds the network's and the negotiation's losses, so that a run is reproducible (the
    /// runner gives each simulated seed its own).
    pub seed: u64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            network: None,
            tail_ns: 5_000_000_000,
            window: WindowConfig::default(),
            allocation: AllocationSettings::default(),
            negotiation_loss: 0.0,
            seed: 0,
        }
    }
}

/// Why the swarm could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("the agent of {0} cannot be configured from the scenario")]
    NotInScenario(UavId),
    #[error("the agent of {uav}: {field}: {problem}")]
    Config { uav: UavId, field: String, problem: String },
    #[error("the agent of {uav}: route: {problem}")]
    Route { uav: UavId, problem: String },
}

/// One pass as the swarm flew it.
#[derive(Debug, Clone, PartialEq)]
pub struct LivePass {
    pub truth: Truth,
    /// When the visitor's trigger switched on and off for this spot: the first window it
    /// fired there. `None` when nothing fired.
    pub fired: Option<(CommonTime, CommonTime)>,
    /// The same schedule as the owner fired it.
    pub owner_fired: Option<(CommonTime, CommonTime)>,
    /// Whether the owner's triggers are known (`score` of a visitor's log alone knows only
    /// the visitor's).
    pub owner_seen: bool,
}

impl LivePass {
    /// Fired on − true entry, ns.
    pub fn on_error_ns(&self) -> Option<i64> {
        self.fired.map(|(on, _)| on.nanos_since(self.truth.entry_time))
    }

    /// Fired off − true exit, ns.
    pub fn off_error_ns(&self) -> Option<i64> {
        self.fired.map(|(_, off)| off.nanos_since(self.truth.exit_time))
    }

    /// Time the visitor was inside while the window was on, ns.
    fn overlap_ns(&self) -> i64 {
        self.fired.map_or(0, |(on, off)| {
            off.min(self.truth.exit_time).nanos_since(on.max(self.truth.entry_time)).max(0)
        })
    }

    /// Whether the window was on for the whole pass.
    pub fn covered(&self) -> bool {
        self.fired.is_some_and(|(on, off)| on <= self.truth.entry_time && off >= self.truth.exit_time)
    }

    /// Share of the pass during which the window was on, 0–1 (0 when nothing fired).
    pub fn covered_share(&self) -> f64 {
        self.overlap_ns() as f64 / self.truth.exit_time.nanos_since(self.truth.entry_time).max(1) as f64
    }

    /// Share of the fired beam time with no visitor inside, 0–1; `None` when nothing fired.
    pub fn waste(&self) -> Option<f64> {
        let (on, off) = self.fired?;
        Some(1.0 - self.overlap_ns() as f64 / off.nanos_since(on).max(1) as f64)
    }
}

/// Flies the UAVs of `scenario` (one variant) through `records`, the time-ordered records of
/// one of its simulations, and returns every pass of the records' `truth` with what fired.
pub fn fly(
    scenario: &Scenario,
    records: &[LogRecord],
    options: &LiveOptions,
) -> Result<Vec<LivePass>, LiveError> {
    fly_logged(scenario, records, options).map(|flight| flight.passes)
}

/// What [`fly_logged`] gives: the passes, and what the agents would have written in their
/// flight logs about them.
#[derive(Debug, Clone)]
pub struct LiveFlight {
    pub passes: Vec<LivePass>,
    /// Every agent's `schedule`, `peer`, `armed` and `fired` records, by time (an agent's own
    /// records in the order it made them).
    pub records: Vec<LogRecord>,
}

/// [`fly`], keeping the agents' lifecycle records: the story of each negotiation for a
/// recording or a log.
pub fn fly_logged(
    scenario: &Scenario,
    records: &[LogRecord],
    options: &LiveOptions,
) -> Result<LiveFlight, LiveError> {
    let start = scenario.timebase().time(0.0);
    let mut swarm = Swarm::new(scenario, start, options)?;
    let mut end = start;
    for record in records {
        let Some(uav) = ultraspot_sim::simulation::record_uav(record) else { continue };
        let Some(index) = swarm.index(uav) else { continue };
        let Some(event) = SourceEvent::of_record(record.clone(), uav) else { continue };
        let time = event.time();
        swarm.run_until(time);
        swarm.nodes[index].node.handle_measurement(event, time);
        swarm.drain(index, time);
        end = end.max(time);
    }
    swarm.run_until(end + options.tail_ns);
    let truths = records.iter().filter_map(|r| match r {
        LogRecord::Truth(t) => Some(t.clone()),
        _ => None,
    });
    let passes = truths.map(|truth| swarm.pass(truth)).collect();
    let mut records: Vec<LogRecord> = swarm.nodes.into_iter().flat_map(|m| m.records).collect();
    records.sort_by_key(LogRecord::time);
    Ok(LiveFlight { passes, records })
}

/// One agent of the swarm.
struct Member {
    node: Node,
    triggers: TriggerPlan,
    /// What it last asked to hear.
    interest: Interest,
    fired: Vec<TriggerEvent>,
    /// What its flight log would hold of its decisions.
    records: Vec<LogRecord>,
}

/// A message on its way.
enum Delivery {
    Pose(Pose),
    Spot(SpotAnnouncement),
    Plan(Plan),
    Devices(Devices),
    Request { from: usize, request: ScheduleRequest },
    Reply { request: ScheduleRequest, reply: ScheduleReply },
}

struct Swarm {
    nodes: Vec<Member>,
    ids: BTreeMap<UavId, usize>,
    network: NetworkConfig,
    seed: u64,
    /// The link from one agent to another, made when first used.
    links: BTreeMap<(usize, usize), PeerLink>,
    /// Deliveries by (due, order of sending): the same instant keeps the sending order.
    queue: BinaryHeap<Reverse<(CommonTime, u64, usize)>>,
    deliveries: BTreeMap<u64, Delivery>,
    sent: u64,
    negotiation_loss: f64,
    losses: ChaCha8Rng,
}

impl Swarm {
    fn new(scenario: &Scenario, start: CommonTime, options: &LiveOptions) -> Result<Swarm, LiveError> {
        let network = options.network.clone().unwrap_or_else(|| scenario.network.clone());
        let window = options.window.clone();
        let allocation = options.allocation.clone();
        let mut nodes = Vec::new();
        let mut ids = BTreeMap::new();
        for spec in &scenario.uavs {
            let uav = spec.id.clone();
            let mut settings = ultraspot_sim::agents::node_settings(scenario, &uav)
                .ok_or_else(|| LiveError::NotInScenario(uav.clone()))?;
            settings.window = window.clone();
            settings.allocation = allocation.clone();
            settings.check().map_err(|(field, problem)| LiveError::Config {
                uav: uav.clone(),
                field,
                problem,
            })?;
            let route = Route::new(&settings.route, start)
                .map_err(|e| LiveError::Route { uav: uav.clone(), problem: e.to_string() })?;
            // The scenario's own clock, at 1×.
            let node = Node::new(settings.node_config(route, 1.0), start);
            ids.insert(uav.clone(), nodes.len());
            nodes.push(Member {
                node,
                triggers: TriggerPlan::new(uav),
                interest: Interest::default(),
                fired: Vec::new(),
                records: Vec::new(),
            });
        }
        let mut swarm = Swarm {
            nodes,
            ids,
            network,
            seed: options.seed,
            links: BTreeMap::new(),
            queue: BinaryHeap::new(),
            deliveries: BTreeMap::new(),
            sent: 0,
            negotiation_loss: options.negotiation_loss,
            losses: ChaCha8Rng::seed_from_u64(options.seed),
        };
        for index in 0..swarm.nodes.len() {
            swarm.drain(index, start);
        }
        Ok(swarm)
    }

    fn index(&self, uav: &UavId) -> Option<usize> {
        self.ids.get(uav).copied()
    }

    /// Runs every delivery, timer and trigger due before `until`, in time order.
    fn run_until(&mut self, until: CommonTime) {
        loop {
            let delivery = self.queue.peek().map(|Reverse((t, _, _))| *t);
            let timer = self.nodes.iter().map(|m| m.node.poll_timeout()).min();
            let trigger = self.nodes.iter().filter_map(|m| m.triggers.poll_timeout()).min();
            let Some(now) = [delivery, timer, trigger].into_iter().flatten().min().filter(|t| *t < until)
            else {
                return;
            };
            if delivery == Some(now) {
                let Some(Reverse((_, id, to))) = self.queue.pop() else { return };
                if let Some(delivery) = self.deliveries.remove(&id) {
                    self.deliver(to, delivery, now);
                }
            } else if trigger == Some(now) {
                for member in &mut self.nodes {
                    while let Some(due) = member.triggers.next_due().filter(|d| d.planned <= now) {
                        if let Some(event) = member.triggers.fire(&due, now) {
                            member.records.push(LogRecord::Fired(event.clone()));
                            member.fired.push(event);
                        }
                    }
                }
            } else {
                for index in 0..self.nodes.len() {
                    if self.nodes[index].node.poll_timeout() <= now {
                        self.nodes[index].node.handle_timeout(now);
                        self.drain(index, now);
                    }
                }
            }
        }
    }

    fn send(&mut self, from: usize, to: usize, delivery: Delivery, now: CommonTime) {
        let negotiation = matches!(delivery, Delivery::Request { .. } | Delivery::Reply { .. });
        if negotiation && self.negotiation_loss > 0.0 && self.losses.random::<f64>() < self.negotiation_loss {
            return;
        }
        let link = self.links.entry((from, to)).or_insert_with(|| {
            let (a, b) = (self.nodes[from].node.uav(), self.nodes[to].node.uav());
            PeerLink::new(&self.network, self.seed, a, b)
        });
        let Some(arrival) = link.carry(now, matches!(delivery, Delivery::Pose(_))) else { return };
        self.sent += 1;
        self.deliveries.insert(self.sent, delivery);
        self.queue.push(Reverse((arrival, self.sent, to)));
    }

    fn deliver(&mut self, to: usize, delivery: Delivery, now: CommonTime) {
        let node = &mut self.nodes[to].node;
        match delivery {
            Delivery::Pose(pose) => node.handle_peer_pose(&pose),
            Delivery::Spot(spot) => node.handle_spot(spot, now),
            Delivery::Plan(plan) => node.handle_peer_stamp(&plan.uav, plan.time, now),
            Delivery::Devices(devices) => node.handle_peer_devices(devices),
            Delivery::Request { from, request } => {
                if let Some(reply) = node.handle_request(&request, now) {
                    self.drain(to, now);
                    self.send(to, from, Delivery::Reply { request, reply }, now);
                    return;
                }
            }
            Delivery::Reply { request, reply } => node.handle_reply(&request, &reply, now),
        }
        self.drain(to, now);
    }

    /// Carries out what node `index` decided at `now`.
    fn drain(&mut self, index: usize, now: CommonTime) {
        while let Some(output) = self.nodes[index].node.poll_output(now) {
            match output {
                NodeOutput::Publish(outbound) => self.publish(index, outbound, now),
                NodeOutput::Request(transmit) => {
                    if let Some(owner) = self.index(&transmit.owner) {
                        self.send(
                            index,
                            owner,
                            Delivery::Request { from: index, request: transmit.request },
                            now,
                        );
                    }
                }
                NodeOutput::Arm(window) => {
                    let member = &mut self.nodes[index];
                    // A window the table refuses (an older epoch) stays unarmed, as in the agent.
                    let _ = member.triggers.arm(&window, now);
                    let uav = member.node.uav().clone();
                    member.records.push(LogRecord::Armed(ArmedRecord { uav, time: now, window }));
                }
                NodeOutput::Cancel(step) => self.nodes[index].triggers.cancel(&step, now),
                NodeOutput::Follow(interest) => self.nodes[index].interest = interest,
                NodeOutput::Record(record) => self.nodes[index].records.push(record),
            }
        }
    }

    /// Sends one of node `from`'s publications to the nodes that hear it.
    fn publish(&mut self, from: usize, outbound: Outbound, now: CommonTime) {
        let uav = self.nodes[from].node.uav().clone();
        let hears = |interest: &Interest| -> bool {
            match &outbound {
                Outbound::Pose(_) => interest.poses.contains(&uav),
                Outbound::Plan(_) => interest.plans.contains(&uav),
                Outbound::Devices(_) => interest.devices.contains(&uav),
                Outbound::Spot(spot) => interest.areas.contains(&Cell::of(&spot.centre)),
                Outbound::WiWi(_) | Outbound::Estimate(_) | Outbound::Guidance(_) => false,
            }
        };
        let listeners: Vec<usize> =
            (0..self.nodes.len()).filter(|&i| i != from && hears(&self.nodes[i].interest)).collect();
        for to in listeners {
            let delivery = match &outbound {
                Outbound::Pose(pose) => Delivery::Pose(pose.clone()),
                Outbound::Plan(plan) => Delivery::Plan(plan.clone()),
                Outbound::Devices(devices) => Delivery::Devices(devices.clone()),
                Outbound::Spot(spot) => Delivery::Spot(spot.clone()),
                Outbound::WiWi(_) | Outbound::Estimate(_) | Outbound::Guidance(_) => continue,
            };
            self.send(from, to, delivery, now);
        }
    }

    /// The first window the visitor of `truth` fired at its spot, and the owner's.
    fn pass(&self, truth: Truth) -> LivePass {
        let window = |uav: &UavId| fired_window(&self.nodes[self.index(uav)?].fired, uav, &truth);
        LivePass {
            fired: window(&truth.uav),
            owner_fired: window(&truth.spot.owner),
            owner_seen: true,
            truth,
        }
    }
}

/// The first window `uav` fired (switch-on to switch-off, actual instants) for the visitor of
/// `truth` at its spot, among `events`.
pub fn fired_window(events: &[TriggerEvent], uav: &UavId, truth: &Truth) -> Option<(CommonTime, CommonTime)> {
    let on = events.iter().find(|e| {
        &e.uav == uav && e.edge == TriggerEdge::On && e.spot == truth.spot && e.visitor == truth.uav
    })?;
    // A window whose end moved while it was on switches off under its newer epoch.
    let off = events.iter().find(|e| {
        &e.uav == uav
            && e.edge == TriggerEdge::Off
            && e.schedule == on.schedule
            && e.visitor == on.visitor
            && e.epoch >= on.epoch
            && e.actual_time >= on.actual_time
    })?;
    Some((on.actual_time, off.actual_time))
}
