//! A swarm of one owner and N visitors on a virtual clock, joined by a lossy link, after
//! quinn-proto's `tests/util.rs` `Pair` and smoltcp's fault injector. Nothing here sleeps.

use ultraspot_protocol::time::{NANOS_PER_MILLI, NANOS_PER_SEC};
use ultraspot_protocol::{
    CommonTime, Enu, ScheduleId, ScheduleReply, ScheduleRequest, SpotAnnouncement, SpotId, SpotRef,
    TriggerEvent, UavId,
};

use super::{Owner, OwnerConfig, OwnerEvent, Prediction, Visitor, VisitorConfig, VisitorEvent};
use crate::trigger::TriggerPlan;

#[track_caller]
pub fn uav(id: &str) -> UavId {
    UavId::new(id).expect("test ids are valid")
}

#[track_caller]
pub fn schedule(id: &str) -> ScheduleId {
    ScheduleId::new(id).expect("test ids are valid")
}

pub fn ms(ms: i64) -> i64 {
    ms * NANOS_PER_MILLI
}

pub fn at_ms(t: i64) -> CommonTime {
    CommonTime(ms(t))
}

pub fn spot_ref() -> SpotRef {
    SpotRef { owner: uav("owner"), spot: SpotId::new("beam-1").expect("test ids are valid") }
}

/// The owner's one spot, on offer for the first 1000 s.
pub fn spot() -> SpotAnnouncement {
    SpotAnnouncement {
        owner: uav("owner"),
        spot: spot_ref().spot,
        epoch: 1,
        beam_origin: Enu { east: 0.0, north: 0.0, up: 5.0 },
        centre: Enu { east: 5.0, north: 0.0, up: 0.0 },
        half_width_m: 0.9,
        half_depth_m: 2.0,
        valid_from: CommonTime::EPOCH,
        valid_until: CommonTime(1_000 * NANOS_PER_SEC),
        withdrawn: false,
        transmitter_offset: None,
    }
}

/// A stay from `entry_ms` to `exit_ms` with a 10 ms σ and a 100 ns clock bound.
pub fn prediction(entry_ms: i64, exit_ms: i64) -> Prediction {
    Prediction {
        entry_time: at_ms(entry_ms),
        exit_time: at_ms(exit_ms),
        entry_sigma_ns: ms(10),
        exit_sigma_ns: ms(10),
        clock_uncertainty_ns: 100,
    }
}

/// What the link does to each message, independently in each direction.
#[derive(Debug, Clone)]
pub struct Link {
    pub latency_ns: i64,
    /// Extra delay drawn uniformly from 0..=jitter_ns; enough of it reorders messages.
    pub jitter_ns: i64,
    pub loss: f64,
    pub duplication: f64,
}

impl Default for Link {
    fn default() -> Self {
        Self { latency_ns: ms(5), jitter_ns: 0, loss: 0.0, duplication: 0.0 }
    }
}

/// SplitMix64: seeded, tiny, good enough to draw losses.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn chance(&mut self, p: f64) -> bool {
        ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    fn up_to(&mut self, max: i64) -> i64 {
        (self.next_u64() % (max as u64 + 1)) as i64
    }
}

#[derive(Clone)]
enum Payload {
    Request { from: usize, request: ScheduleRequest },
    Reply { to: usize, request: ScheduleRequest, reply: ScheduleReply },
}

struct Packet {
    deliver_at: CommonTime,
    payload: Payload,
}

pub struct Member {
    pub visitor: Visitor,
    pub alive: bool,
    pub triggers: TriggerPlan,
    pub events: Vec<VisitorEvent>,
    pub fired: Vec<TriggerEvent>,
    /// Requests handed to the link, retransmissions included.
    pub sent: usize,
}

pub struct Swarm {
    pub now: CommonTime,
    pub owner: Owner,
    pub owner_alive: bool,
    pub owner_triggers: TriggerPlan,
    pub owner_events: Vec<OwnerEvent>,
    pub owner_fired: Vec<TriggerEvent>,
    pub members: Vec<Member>,
    link: Link,
    rng: Rng,
    in_flight: Vec<Packet>,
}

/// Steps after which `drive` declares a livelock.
const MAX_STEPS: usize = 1_000_000;

impl Swarm {
    pub fn new(config: OwnerConfig, link: Link, seed: u64) -> Self {
        let mut owner = Owner::new(config);
        owner.announce_spot(spot(), CommonTime::EPOCH);
        Self {
            now: CommonTime::EPOCH,
            owner,
            owner_alive: true,
            owner_triggers: TriggerPlan::new(uav("owner")),
            owner_events: Vec::new(),
            owner_fired: Vec::new(),
            members: Vec::new(),
            link,
            rng: Rng(seed),
            in_flight: Vec::new(),
        }
    }

    /// Adds a visitor `visitor-<index>` proposing schedule `s-<index>` now; returns the index.
    #[track_caller]
    pub fn add_visitor(&mut self, prediction: &Prediction, config: VisitorConfig) -> usize {
        let index = self.members.len();
        let id = uav(&format!("visitor-{index}"));
        let visitor = Visitor::propose(
            schedule(&format!("s-{index}")),
            id.clone(),
            spot_ref(),
            prediction,
            None,
            config,
            self.now,
        )
        .expect("test predictions are valid");
        self.members.push(Member {
            visitor,
            alive: true,
            triggers: TriggerPlan::new(id),
            events: Vec::new(),
            fired: Vec::new(),
            sent: 0,
        });
        self.flush();
        index
    }

    /// Advances the clock to the next delivery, timeout or trigger and handles it. Returns
    /// `false` once nothing is left to happen.
    pub fn step(&mut self) -> bool {
        let Some(next) = self.next_wakeup() else { return false };
        self.now = self.now.max(next);
        let now = self.now;
        let (due, later) = std::mem::take(&mut self.in_flight).into_iter().partition(|p| p.deliver_at <= now);
        self.in_flight = later;
        let mut due: Vec<Packet> = due;
        due.sort_by_key(|p| p.deliver_at);
        for packet in due {
            self.deliver(packet.payload);
        }
        if self.owner_alive {
            self.owner.handle_timeout(now);
            fire_due(&mut self.owner_triggers, &mut self.owner_fired, now);
        }
        for m in self.members.iter_mut().filter(|m| m.alive) {
            m.visitor.handle_timeout(now);
            fire_due(&mut m.triggers, &mut m.fired, now);
        }
        self.flush();
        true
    }

    /// Runs until nothing is left to happen.
    #[track_caller]
    pub fn drive(&mut self) {
        for _ in 0..MAX_STEPS {
            if !self.step() {
                return;
            }
        }
        panic!("swarm still busy after {MAX_STEPS} steps at {}", self.now);
    }

    /// Runs until the clock reaches `t` (or nothing is left to happen).
    pub fn drive_until(&mut self, t: CommonTime) {
        while self.next_wakeup().is_some_and(|next| next <= t) {
            self.step();
        }
        self.now = self.now.max(t);
    }

    /// The owner dies: visitors see its liveliness token go.
    pub fn kill_owner(&mut self) {
        self.owner_alive = false;
        let now = self.now;
        for m in self.members.iter_mut().filter(|m| m.alive) {
            m.visitor.handle_peer_lost(now);
        }
        self.flush();
    }

    /// Visitor `index` dies: the owner sees its liveliness token go.
    pub fn kill_visitor(&mut self, index: usize) {
        self.members[index].alive = false;
        let id = self.members[index].visitor.window().visitor.clone();
        self.owner.handle_peer_lost(&id, self.now);
        self.flush();
    }

    fn next_wakeup(&self) -> Option<CommonTime> {
        let packets = self.in_flight.iter().map(|p| p.deliver_at);
        let owner = self.owner_alive.then(|| [self.owner.poll_timeout(), self.owner_triggers.poll_timeout()]);
        let members = self
            .members
            .iter()
            .filter(|m| m.alive)
            .flat_map(|m| [m.visitor.poll_timeout(), m.triggers.poll_timeout()]);
        packets.chain(owner.into_iter().flatten().flatten()).chain(members.flatten()).min()
    }

    fn deliver(&mut self, payload: Payload) {
        let now = self.now;
        match payload {
            Payload::Request { from, request } if self.owner_alive => {
                let reply =
                    self.owner.handle_request(&request, now).expect("the harness sends known requests");
                self.send(Payload::Reply { to: from, request, reply });
            }
            Payload::Reply { to, request, reply } if self.members[to].alive => {
                self.members[to].visitor.handle_reply(&request, &reply, now);
            }
            _ => {}
        }
    }

    /// Drains every node's outputs: transmits onto the link, events into the trigger plans.
    fn flush(&mut self) {
        let now = self.now;
        let mut outgoing = Vec::new();
        for (index, m) in self.members.iter_mut().enumerate().filter(|(_, m)| m.alive) {
            while let Some(transmit) = m.visitor.poll_transmit(now) {
                m.sent += 1;
                outgoing.push(Payload::Request { from: index, request: transmit.request });
            }
            while let Some(event) = m.visitor.poll_event() {
                match &event {
                    VisitorEvent::Committed(w) => m.triggers.arm(w, now).expect("committed windows arm"),
                    VisitorEvent::Revised { previous: step, .. }
                    | VisitorEvent::Rejected { step, .. }
                    | VisitorEvent::Aborted { step, .. } => m.triggers.cancel(step, now),
                    VisitorEvent::Pending { .. } | VisitorEvent::Accepted(_) | VisitorEvent::Countered(_) => {
                    }
                }
                m.events.push(event);
            }
        }
        for payload in outgoing {
            self.send(payload);
        }
        while let Some(event) = self.owner.poll_event() {
            match &event {
                OwnerEvent::Committed(w) => self.owner_triggers.arm(w, now).expect("committed windows arm"),
                OwnerEvent::Released { step, .. } => self.owner_triggers.cancel(step, now),
                OwnerEvent::Reserved(_) | OwnerEvent::Pending { .. } => {}
            }
            self.owner_events.push(event);
        }
    }

    fn send(&mut self, payload: Payload) {
        if self.rng.chance(self.link.loss) {
            return;
        }
        if self.rng.chance(self.link.duplication) {
            self.enqueue(payload.clone());
        }
        self.enqueue(payload);
    }

    fn enqueue(&mut self, payload: Payload) {
        let deliver_at = self.now + self.link.latency_ns + self.rng.up_to(self.link.jitter_ns);
        self.in_flight.push(Packet { deliver_at, payload });
    }
}

/// Fires every edge due by `now` exactly on time, as a perfect timer would.
fn fire_due(plan: &mut TriggerPlan, fired: &mut Vec<TriggerEvent>, now: CommonTime) {
    while let Some(due) = plan.next_due().filter(|due| due.planned <= now) {
        fired.extend(plan.fire(&due, now));
    }
}
