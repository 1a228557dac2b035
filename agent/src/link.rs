//! The agent's link to the swarm: one Zenoh session, typed.
//!
//! Everything that touches Zenoh is here, so the cores stay sans-I/O: [`SwarmLink::publish`]
//! encodes and puts a message on its key, [`SwarmLink::request`] asks an owner's schedule
//! queryable, and every subscription feeds one [`Inbound`] stream of decoded values. Payloads
//! that do not decode are counted in [`LinkCounters`] and dropped, never acted on.
//!
//! Liveliness is heard from the whole swarm; poses, plans and devices only from the peers the
//! agent follows ([`PeerFeed`]), spots only from the ground cells along its route ([`SpotFeed`], see
//! [`ultraspot_protocol::area`]). An agent needs the data of the few owners ahead of it and of
//! the visitors it serves; hearing everyone's would make what each agent receives grow with
//! the swarm.
//!
//! With [`SwarmLink::with_auth`] every payload sent is signed, and every payload received must
//! verify as a message of its author (a spot's owner, a pose's UAV, a request's visitor, the
//! owner asked); refused ones are counted by the verifier, logged once per sender and reason,
//! and dropped like undecodable ones.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::hash::{Hash, Hasher};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use tokio::sync::mpsc;
use tracing::{debug, warn};
use ultraspot_protocol::area::Cell;
use ultraspot_protocol::codec::{self, DecodeError, EncodeError};
use ultraspot_protocol::signed::{Refused, VerifyCounts, signed_encoding};
use ultraspot_protocol::{
    Devices, Keys, Message, Plan, Pose, ScheduleReply, ScheduleRequest, SpotAnnouncement, SpotId, Topic,
    UavId, WireFormat,
};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Query, QueryTarget, Queryable};
use zenoh::sample::{Sample, SampleKind};

use crate::security::Auth;

/// How many decoded inbound values may wait for the agent's loop before subscribers block.
const INBOUND_CAPACITY: usize = 1024;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error("no answer from {owner}'s schedule queryable within {timeout:?}")]
    NoReply { owner: UavId, timeout: Duration },
    #[error("{owner}'s schedule queryable answered with an error: {detail}")]
    ReplyError { owner: UavId, detail: String },
    #[error("refusing the reply: {0}")]
    Refused(Refused),
}

/// What arrives from the swarm, decoded and checked.
#[derive(Debug)]
pub enum Inbound {
    Spot(SpotAnnouncement),
    /// Another UAV's pose.
    PeerPose(Pose),
    /// Where another UAV's Wi-Wi antennas sit.
    PeerDevices(Devices),
    /// Another UAV's plan; its time is that UAV's clock as it published it. With the host
    /// instant the link received it, so that the time it then waited for the agent's loop
    /// does not read as a clock offset.
    PeerPlan(Plan, std::time::Instant),
    /// A UAV's liveliness token appeared (also for those alive when the agent started).
    PeerAlive(UavId),
    /// A UAV's liveliness token went away: it stopped or lost the network.
    PeerLost(UavId),
    /// A visitor's request to this agent's schedule queryable; answer with
    /// [`SwarmLink::reply`].
    Request(ScheduleRequest, Query),
}

/// Counts of what the link dropped, shared with the tasks that feed [`Inbound`].
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Payloads that failed to decode or to pass their range checks.
    pub bad_payloads: AtomicU64,
    /// Samples on keys that are not ultraspot topics (or carry ids that break the rules).
    pub foreign_keys: AtomicU64,
    /// Samples about this agent itself echoed back (ignored).
    pub own_samples: AtomicU64,
    /// Messages dropped because the agent's loop had left its inbound queue full.
    pub overflows: AtomicU64,
    /// Spot samples that arrived twice at once, through two subscriptions (two cells an owner
    /// put it under, or a cell's and the whole swarm's): the second copy is dropped before it
    /// is verified, where it would count as a replay. Also an owner's note under the cell a
    /// spot left, when the move itself was heard first under its new cell.
    pub duplicates: AtomicU64,
    /// Payloads that name another UAV (or spot) than the key they came under, or a spot under
    /// a cell's key that neither holds it nor is where this agent last heard it: a member that
    /// may put only under its own keys (the router's access control) would otherwise speak for
    /// any UAV, e.g. withdraw another owner's spot.
    pub misattributed: AtomicU64,
}

impl LinkCounters {
    pub fn bad_payloads(&self) -> u64 {
        self.bad_payloads.load(Ordering::Relaxed)
    }

    pub fn foreign_keys(&self) -> u64 {
        self.foreign_keys.load(Ordering::Relaxed)
    }

    pub fn overflows(&self) -> u64 {
        self.overflows.load(Ordering::Relaxed)
    }

    pub fn misattributed(&self) -> u64 {
        self.misattributed.load(Ordering::Relaxed)
    }
}

/// A Zenoh session speaking the ultraspot protocol for one UAV.
pub struct SwarmLink {
    session: zenoh::Session,
    keys: Keys,
    uav: UavId,
    format: WireFormat,
    counters: Arc<LinkCounters>,
    auth: Option<Arc<Auth>>,
    /// With `[signing]`: when a verified message of each peer last arrived (in Zenoh's
    /// callback, before any queue), for [`SwarmLink::last_heard`].
    heard_from: HeardFrom,
    /// The cell each of this UAV's spots was last announced under.
    announced_cells: std::sync::Mutex<HashMap<SpotId, Cell>>,
    // Held for the agent's lifetime: dropping it tells every peer this UAV is gone.
    _alive: zenoh::liveliness::LivelinessToken,
}

impl SwarmLink {
    /// Opens the session and declares this UAV's liveliness token.
    pub async fn open(
        config: zenoh::Config,
        uav: UavId,
        keys: Keys,
        format: WireFormat,
    ) -> Result<Self, LinkError> {
        let session = zenoh::open(config).await?;
        let alive = session.liveliness().declare_token(keys.alive(&uav)).await?;
        Ok(Self {
            session,
            keys,
            uav,
            format,
            counters: Arc::default(),
            auth: None,
            heard_from: HeardFrom::default(),
            announced_cells: std::sync::Mutex::default(),
            _alive: alive,
        })
    }

    /// Signs everything this link sends and verifies everything it receives from now on; call
    /// it before [`SwarmLink::inbound`].
    /// When a verified message of `peer` last arrived, with `[signing]`; `None` before any or
    /// without signing (then nothing a peer sends proves it is there).
    pub fn last_heard(&self, peer: &UavId) -> Option<std::time::Instant> {
        self.heard_from.lock().unwrap_or_else(std::sync::PoisonError::into_inner).get(peer).copied()
    }

    /// The signer and verifier, with `[signing]`.
    pub fn auth(&self) -> Option<Arc<Auth>> {
        self.auth.clone()
    }

    pub fn with_auth(mut self, auth: Auth) -> Self {
        self.auth = Some(Arc::new(auth));
        self
    }

    /// What the verifier accepted and refused, when signing is on.
    pub fn verify_counts(&self) -> Option<VerifyCounts> {
        self.auth.as_ref().map(|auth| auth.counts())
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    pub fn uav(&self) -> &UavId {
        &self.uav
    }

    pub fn counters(&self) -> &Arc<LinkCounters> {
        &self.counters
    }

    /// `msg` in the link's wire format, signed for `key` when signing is on, with its Zenoh
    /// encoding.
    fn encode<M: Message>(&self, msg: &M, key: &str) -> Result<(Vec<u8>, String), EncodeError> {
        match &self.auth {
            Some(auth) => Ok((auth.seal(msg, key, self.format)?, signed_encoding(self.format))),
            None => Ok((codec::encode(msg, self.format)?, self.format.encoding().to_owned())),
        }
    }

    /// Encodes `msg` in the link's wire format (signed when signing is on) and puts it on
    /// `topic`'s key. Fired triggers wait for room on a congested link, since each is reported
    /// once; everything else is dropped there, since a newer sample soon follows.
    pub async fn publish<M: Message>(&self, topic: &Topic, msg: &M) -> Result<(), LinkError> {
        let key = self.keys.key(topic);
        let (bytes, encoding) = self.encode(msg, &key)?;
        let congestion = match topic {
            Topic::Trigger { .. } => CongestionControl::Block,
            _ => CongestionControl::Drop,
        };
        self.session.put(key, bytes).encoding(encoding).congestion_control(congestion).await?;
        Ok(())
    }

    /// Puts one of this UAV's spot announcements on its SPEC key and on the key of the cell
    /// holding its centre ([`Keys::area_spot`]), signed for each key. When the centre moved to
    /// another cell since the last announcement, also on the old cell's key: the agents that
    /// hear only that cell learn that the spot left it.
    pub async fn announce(&self, spot: &SpotAnnouncement) -> Result<(), LinkError> {
        let cell = Cell::of(&spot.centre);
        let left = self
            .announced_cells
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(spot.spot.clone(), cell)
            .filter(|old| *old != cell);
        let keys = [
            Some(self.keys.spot(&spot.owner, &spot.spot)),
            Some(self.keys.area_spot(cell, &spot.owner, &spot.spot)),
            left.map(|old| self.keys.area_spot(old, &spot.owner, &spot.spot)),
        ];
        for key in keys.into_iter().flatten() {
            let (bytes, encoding) = self.encode(spot, &key)?;
            self.session
                .put(key, bytes)
                .encoding(encoding)
                .congestion_control(CongestionControl::Drop)
                .await?;
        }
        Ok(())
    }

    /// Sends `request` to `owner`'s schedule queryable and waits for its reply.
    pub async fn request(
        &self,
        owner: &UavId,
        request: &ScheduleRequest,
        timeout: Duration,
    ) -> Result<ScheduleReply, LinkError> {
        let key = self.keys.schedule(owner);
        let (bytes, encoding) = self.encode(request, &key)?;
        let replies = self
            .session
            .get(&key)
            .payload(bytes)
            .encoding(encoding)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .await?;
        // Every queryable on the key answers (`QueryTarget::All`): the first reply that opens
        // (with `[signing]`, one the owner signed) is the owner's. Taking the first to arrive
        // would let anything that declares a queryable on the key, and answers fast, stand in
        // for the owner or, when signatures are checked, have the owner's reply thrown away.
        let mut refused = None;
        while let Ok(reply) = replies.recv_async().await {
            let result = match reply.into_result() {
                Ok(sample) if sample.key_expr().as_str() != key => {
                    self.counters.foreign_keys.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                Ok(sample) => open(self.auth.as_deref(), &sample, |_: &ScheduleReply| owner.clone()).map_err(
                    |e| match e {
                        Refused::Decode(e) => LinkError::Decode(e),
                        rejected => LinkError::Refused(rejected),
                    },
                ),
                Err(e) => Err(LinkError::ReplyError {
                    owner: owner.clone(),
                    detail: String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
                }),
            };
            match result {
                Ok(reply) => return Ok(reply),
                Err(e) => refused = Some(e),
            }
        }
        Err(refused.unwrap_or(LinkError::NoReply { owner: owner.clone(), timeout }))
    }

    /// Answers a schedule request received as [`Inbound::Request`].
    pub async fn reply(&self, query: &Query, reply: &ScheduleReply) -> Result<(), LinkError> {
        // Reply on the concrete key: the query's own key expression may be a wildcard.
        let key = self.keys.schedule(&self.uav);
        let (bytes, encoding) = self.encode(reply, &key)?;
        query.reply(key, bytes).encoding(encoding).await?;
        Ok(())
    }

    /// Subscribes to liveliness and, when `serve_schedule` is set, declares this UAV's
    /// schedule queryable. Everything arrives on [`Inbox::inbound`], the poses, plans and
    /// spots its feeds hear too; the subscriptions live as long as the receiver does (a
    /// feed's as long as the feed).
    pub async fn inbound(&self, serve_schedule: bool) -> Result<Inbox, LinkError> {
        let (tx, rx) = mpsc::channel(INBOUND_CAPACITY);
        let alive = self.session.liveliness().declare_subscriber(self.keys.all_alive()).history(true).await?;
        let ctx = Forwarder {
            keys: self.keys.clone(),
            uav: self.uav.clone(),
            counters: self.counters.clone(),
            auth: self.auth.clone(),
            tx,
            heard_spots: Arc::default(),
            warned_keys: Arc::default(),
            heard_from: self.heard_from.clone(),
        };
        let queryable = if serve_schedule {
            let forwarder = ctx.clone();
            // Handed on from Zenoh's callback without waiting: a visitor whose request finds
            // the loop's queue full gets no reply and retries; a blocked callback would stall
            // every other sample of the session behind it.
            let queryable = self
                .session
                .declare_queryable(self.keys.schedule(&self.uav))
                .complete(true)
                .callback(move |query| {
                    if let Some(request) = forwarder.request(&query) {
                        forwarder.hand_on(Inbound::Request(request, query));
                    }
                })
                .await?;
            Some(queryable)
        } else {
            None
        };
        tokio::spawn(ctx.clone().samples(alive, |ctx, sample| match ctx.topic(&sample) {
            Some(Topic::Alive { uav }) if uav == ctx.uav => ctx.own(),
            Some(Topic::Alive { uav }) => Some(match sample.kind() {
                SampleKind::Put => Inbound::PeerAlive(uav),
                SampleKind::Delete => Inbound::PeerLost(uav),
            }),
            _ => None,
        }));
        let feed = |kind| PeerFeed {
            session: self.session.clone(),
            forwarder: ctx.clone(),
            kind,
            peers: BTreeMap::new(),
            everyone: None,
        };
        let (poses, plans, devices) =
            (feed(PeerTopic::Pose), feed(PeerTopic::Plan), feed(PeerTopic::Devices));
        let spots = SpotFeed {
            session: self.session.clone(),
            forwarder: ctx.clone(),
            cells: BTreeMap::new(),
            everyone: None,
        };
        Ok(Inbox { inbound: rx, poses, plans, devices, spots, queryable })
    }

    /// Closes the session: the liveliness token goes with it.
    pub async fn close(self) -> Result<(), LinkError> {
        self.session.close().await?;
        Ok(())
    }
}

/// What [`SwarmLink::inbound`] opens: the stream of everything heard, and the feeds that
/// choose whose poses and plans, and which cells' spots, are part of it (none at first).
pub struct Inbox {
    pub inbound: mpsc::Receiver<Inbound>,
    pub poses: PeerFeed,
    pub plans: PeerFeed,
    pub devices: PeerFeed,
    pub spots: SpotFeed,
    /// This UAV's schedule queryable, with `serve_schedule`: it answers for as long as it is
    /// held.
    pub queryable: Option<Queryable<()>>,
}

/// The per-peer topics an agent follows selectively.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerTopic {
    Pose,
    Plan,
    Devices,
}

impl PeerTopic {
    /// The key expression of `peer`'s samples, or of everyone's.
    fn key_expr(self, keys: &Keys, peer: Option<&UavId>) -> String {
        let peer = peer.map_or("*", UavId::as_str);
        match self {
            PeerTopic::Pose => format!("{}/{peer}/pose", keys.prefix()),
            PeerTopic::Plan => format!("{}/{peer}/plan", keys.prefix()),
            PeerTopic::Devices => format!("{}/{peer}/devices", keys.prefix()),
        }
    }

    /// The decoding of a sample of this topic.
    fn forward(self) -> Forward {
        match self {
            PeerTopic::Pose => |ctx, sample| match ctx.topic(&sample) {
                Some(Topic::Pose { uav }) if uav != ctx.uav => {
                    ctx.decode_from(&sample, &uav, |p: &Pose| p.uav.clone()).map(Inbound::PeerPose)
                }
                Some(Topic::Pose { .. }) => ctx.own(),
                _ => None,
            },
            PeerTopic::Plan => |ctx, sample| match ctx.topic(&sample) {
                Some(Topic::Plan { uav }) if uav != ctx.uav => {
                    let received = std::time::Instant::now();
                    ctx.decode_from(&sample, &uav, |p: &Plan| p.uav.clone())
                        .map(|plan| Inbound::PeerPlan(plan, received))
                }
                Some(Topic::Plan { .. }) => ctx.own(),
                _ => None,
            },
            PeerTopic::Devices => |ctx, sample| match ctx.topic(&sample) {
                Some(Topic::Devices { uav }) if uav != ctx.uav => {
                    ctx.decode_from(&sample, &uav, |d: &Devices| d.uav.clone()).map(Inbound::PeerDevices)
                }
                Some(Topic::Devices { .. }) => ctx.own(),
                _ => None,
            },
        }
    }
}

/// What a subscription makes of each of its samples (in Zenoh's callback).
type Forward = fn(&Forwarder, Sample) -> Option<Inbound>;

/// A spot announcement, under its SPEC key or a cell's.
fn forward_spot(ctx: &Forwarder, sample: Sample) -> Option<Inbound> {
    let (owner, spot, cell) = match ctx.topic(&sample)? {
        Topic::Spot { owner, spot } => (owner, spot, None),
        Topic::AreaSpot { owner, spot, cell } => (owner, spot, Some(cell)),
        _ => return None,
    };
    // An owner hears its own spots under the cells near it: they need no copy check.
    if owner == ctx.uav {
        ctx.own()
    } else if ctx.repeated_spot(&owner, &spot, &sample) {
        None
    } else {
        let announcement = ctx.decode_from(&sample, &owner, |s: &SpotAnnouncement| s.owner.clone())?;
        if announcement.spot != spot {
            ctx.misattributed(&sample, &format!("spot {}", announcement.spot));
            return None;
        }
        if !ctx.filed_where_it_is(&announcement, cell, &sample) {
            return None;
        }
        Some(Inbound::Spot(announcement))
    }
}

/// One per-peer topic's subscriptions, feeding the agent's [`Inbound`] stream: one per
/// followed peer, or one for the whole swarm once [`PeerFeed::follow_everyone`] was called.
pub struct PeerFeed {
    session: zenoh::Session,
    forwarder: Forwarder,
    kind: PeerTopic,
    /// Each followed peer's subscription (dropping one undeclares it).
    peers: BTreeMap<UavId, Subscriber<()>>,
    /// The whole swarm's subscription, for good: peers are then not needed.
    everyone: Option<Subscriber<()>>,
}

impl PeerFeed {
    /// Hears exactly `peers` on this topic from now on: subscribes to the new ones and
    /// undeclares the subscriptions of those no longer named. No change once
    /// [`PeerFeed::follow_everyone`] was called.
    pub async fn follow(&mut self, peers: &BTreeSet<UavId>) -> Result<(), LinkError> {
        if self.everyone.is_some() {
            return Ok(());
        }
        let others: BTreeSet<UavId> = peers.iter().filter(|p| *p != &self.forwarder.uav).cloned().collect();
        let (keys, kind) = (&self.forwarder.keys, self.kind);
        let subscribe = |peer: &UavId| (kind.key_expr(keys, Some(peer)), kind.forward());
        resubscribe(&self.session, &self.forwarder, &mut self.peers, &others, subscribe).await
    }

    /// Hears every peer on this topic for good, e.g. for an agent that also draws the swarm.
    pub async fn follow_everyone(&mut self) -> Result<(), LinkError> {
        if self.everyone.is_none() {
            let key = self.kind.key_expr(&self.forwarder.keys, None);
            self.everyone = Some(self.forwarder.subscribe(&self.session, key, self.kind.forward()).await?);
            self.peers.clear();
        }
        Ok(())
    }

    /// The peers subscribed to one by one.
    pub fn followed(&self) -> BTreeSet<UavId> {
        self.peers.keys().cloned().collect()
    }

    /// Whether the whole swarm's subscription is open.
    pub fn hears_everyone(&self) -> bool {
        self.everyone.is_some()
    }
}

/// The spot announcements an agent hears: those under the cells it names
/// ([`SpotFeed::hear`]), plus every owner's once [`SpotFeed::hear_everyone`] was called. A
/// spot that two subscriptions deliver at once arrives once ([`LinkCounters::duplicates`]).
pub struct SpotFeed {
    session: zenoh::Session,
    forwarder: Forwarder,
    /// Each cell's subscription (dropping one undeclares it).
    cells: BTreeMap<Cell, Subscriber<()>>,
    /// Every owner's SPEC keys, for good.
    everyone: Option<Subscriber<()>>,
}

impl SpotFeed {
    /// Hears the spots under exactly `cells` from now on.
    pub async fn hear(&mut self, cells: &BTreeSet<Cell>) -> Result<(), LinkError> {
        let keys = &self.forwarder.keys;
        let subscribe = |cell: &Cell| (keys.area_spots(*cell), forward_spot as Forward);
        resubscribe(&self.session, &self.forwarder, &mut self.cells, cells, subscribe).await
    }

    /// Hears every spot of the swarm for good (its SPEC keys), beside the cells named, e.g.
    /// for an agent that also draws the swarm.
    pub async fn hear_everyone(&mut self) -> Result<(), LinkError> {
        if self.everyone.is_none() {
            let key = self.forwarder.keys.all_spots();
            self.everyone = Some(self.forwarder.subscribe(&self.session, key, forward_spot).await?);
        }
        Ok(())
    }

    /// The cells subscribed to.
    pub fn cells(&self) -> BTreeSet<Cell> {
        self.cells.keys().copied().collect()
    }
}

/// Keeps one subscription per key of `wanted` in `held`: undeclares those no longer wanted and
/// declares the new ones, with the key expression and forwarding `subscribe` names. One that
/// fails is left out, so that the next call retries it; the others still go ahead.
async fn resubscribe<K: Ord + Clone>(
    session: &zenoh::Session,
    forwarder: &Forwarder,
    held: &mut BTreeMap<K, Subscriber<()>>,
    wanted: &BTreeSet<K>,
    subscribe: impl Fn(&K) -> (String, Forward),
) -> Result<(), LinkError> {
    held.retain(|key, _| wanted.contains(key));
    let mut result = Ok(());
    for key in wanted {
        if held.contains_key(key) {
            continue;
        }
        let (key_expr, forward) = subscribe(key);
        match forwarder.subscribe(session, key_expr, forward).await {
            Ok(subscriber) => {
                held.insert(key.clone(), subscriber);
            }
            Err(e) => result = Err(e),
        }
    }
    result
}

/// Decodes a received sample; with `auth`, only a verified message of `author`.
fn open<M: Message>(
    auth: Option<&Auth>,
    sample: &Sample,
    author: impl FnOnce(&M) -> UavId,
) -> Result<M, Refused> {
    let key = sample.key_expr().as_str();
    open_bytes(auth, &sample.payload().to_bytes(), &sample.encoding().to_string(), key, author)
}

/// [`open`] of a payload in the format its Zenoh `encoding` names, received under `key`.
fn open_bytes<M: Message>(
    auth: Option<&Auth>,
    bytes: &[u8],
    encoding: &str,
    key: &str,
    author: impl FnOnce(&M) -> UavId,
) -> Result<M, Refused> {
    match auth {
        Some(auth) => auth.open(bytes, encoding, key, author),
        None => Ok(codec::decode_with_encoding(bytes, encoding)?),
    }
}

/// Whether the `n`th dropped message of a kind is logged: the first, then every thousandth, so
/// a flood costs no log line per message.
fn log_nth(n: u64) -> bool {
    n == 1 || n.is_multiple_of(1000)
}

/// What the subscriber tasks share.
#[derive(Clone)]
struct Forwarder {
    keys: Keys,
    uav: UavId,
    counters: Arc<LinkCounters>,
    auth: Option<Arc<Auth>>,
    tx: mpsc::Sender<Inbound>,
    /// What was last heard of each peer's spot.
    heard_spots: Arc<std::sync::Mutex<HeardSpots>>,
    /// Keys whose first undecodable payload was logged.
    warned_keys: Arc<std::sync::Mutex<std::collections::HashSet<String>>>,
    heard_from: HeardFrom,
}

/// What a [`Forwarder`] last heard of one spot.
#[derive(Clone, Copy)]
struct HeardSpot {
    /// A digest of the last payload and when it came, to drop the second copy of a sample
    /// that two subscriptions delivered.
    payload: Option<(u64, std::time::Instant)>,
    /// The cell the last verified announcement was centred in, and its epoch, for
    /// [`Forwarder::filed_where_it_is`]; none before one was verified.
    centred_in: Option<(Cell, u32)>,
}

/// Most spots a [`Forwarder`] remembers: a large swarm's spots many times over. Entries are
/// made before a sample's signature is checked, so without a bound a roster member that made
/// up spot ids by the thousand would grow the map without end.
const MAX_HEARD_SPOTS: usize = 4096;

/// What was last heard of each peer's spot, at most [`MAX_HEARD_SPOTS`] of them.
#[derive(Default)]
struct HeardSpots(HashMap<(UavId, SpotId), HeardSpot>);

impl HeardSpots {
    /// The entry of `key`, made if it is new. When the map is full the spot heard longest ago
    /// is forgotten: its next sample is checked as a first one, and a note of its move under
    /// the cell it left counts as misattributed.
    fn entry(&mut self, key: (UavId, SpotId)) -> &mut HeardSpot {
        if self.0.len() >= MAX_HEARD_SPOTS && !self.0.contains_key(&key) {
            let oldest = self
                .0
                .iter()
                .min_by_key(|(_, heard)| heard.payload.map(|(_, at)| at))
                .map(|(k, _)| k.clone());
            if let Some(oldest) = oldest {
                self.0.remove(&oldest);
            }
        }
        self.0.entry(key).or_insert(HeardSpot { payload: None, centred_in: None })
    }

    fn get_mut(&mut self, key: &(UavId, SpotId)) -> Option<&mut HeardSpot> {
        self.0.get_mut(key)
    }
}

/// When a verified message of each peer last arrived.
type HeardFrom = Arc<std::sync::Mutex<HashMap<UavId, std::time::Instant>>>;

/// Most keys [`Forwarder::first_bad_payload_on`] remembers.
const MAX_WARNED_KEYS: usize = 1024;

/// Two subscriptions of one session hand out their copies of a sample at once; a publisher's
/// next (even identical) announcement comes at least a tick of its clock later.
const COPY_WINDOW: Duration = Duration::from_millis(20);

impl Forwarder {
    /// A subscription whose samples are decoded and handed on in Zenoh's own callback: the
    /// bulk of an agent's traffic, so no task stands between Zenoh and the agent's loop.
    async fn subscribe(
        &self,
        session: &zenoh::Session,
        key_expr: String,
        forward: Forward,
    ) -> Result<Subscriber<()>, LinkError> {
        let forwarder = self.clone();
        let subscriber = session
            .declare_subscriber(key_expr)
            .callback(move |sample| {
                if let Some(inbound) = forward(&forwarder, sample) {
                    forwarder.hand_on(inbound);
                }
            })
            .await?;
        Ok(subscriber)
    }

    /// Whether this sample of `owner`'s `spot` is the second copy of the last one. Checked
    /// before the signature, so a copy costs no verification; that is why the spot's entry is
    /// locked twice per sample, here and in [`Forwarder::filed_where_it_is`], and not held
    /// across the verification, which would stall the session's other callbacks.
    fn repeated_spot(&self, owner: &UavId, spot: &SpotId, sample: &Sample) -> bool {
        let mut digest = std::hash::DefaultHasher::new();
        sample.payload().to_bytes().hash(&mut digest);
        let payload = (digest.finish(), std::time::Instant::now());
        let mut heard = self.heard_spots.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let entry = heard.entry((owner.clone(), spot.clone()));
        let repeated = entry.payload.replace(payload).is_some_and(|(previous, at)| {
            previous == payload.0 && payload.1.duration_since(at) < COPY_WINDOW
        });
        if repeated {
            self.counters.duplicates.fetch_add(1, Ordering::Relaxed);
        }
        repeated
    }

    /// Whether a spot announcement came under a key that fits where the spot is: its SPEC key
    /// (`cell` none), the cell holding its centre, or the cell this agent last heard it in (an
    /// owner puts a spot that moved under the cell it left too, for the agents that hear only
    /// that one, [`SwarmLink::announce`]). That note, heard after the move itself, is dropped
    /// as a copy; any other spot under a cell that does not hold it is dropped and counted as
    /// misattributed: filed far from where it is, it would reach the wrong visitors and miss
    /// the right ones.
    fn filed_where_it_is(&self, spot: &SpotAnnouncement, cell: Option<Cell>, sample: &Sample) -> bool {
        let centred_in = Cell::of(&spot.centre);
        let mut heard = self.heard_spots.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        // [`Forwarder::repeated_spot`] made the entry before the signature was checked.
        let Some(entry) = heard.get_mut(&(spot.owner.clone(), spot.spot.clone())) else {
            return cell.is_none_or(|cell| cell == centred_in);
        };
        let held = entry.centred_in;
        let fits = cell.is_none_or(|cell| cell == centred_in || held.is_some_and(|(last, _)| last == cell));
        if fits {
            if held.is_none_or(|(_, epoch)| spot.epoch >= epoch) {
                entry.centred_in = Some((centred_in, spot.epoch));
            }
            return true;
        }
        drop(heard);
        if held.is_some_and(|(_, epoch)| spot.epoch <= epoch) {
            self.counters.duplicates.fetch_add(1, Ordering::Relaxed);
        } else {
            self.misattributed(sample, &format!("a spot centred in cell {centred_in}"));
        }
        false
    }

    fn topic(&self, sample: &Sample) -> Option<Topic> {
        match self.keys.parse(sample.key_expr().as_str()) {
            Ok(topic) => Some(topic),
            Err(e) => {
                self.counters.foreign_keys.fetch_add(1, Ordering::Relaxed);
                debug!("ignoring sample: {e}");
                None
            }
        }
    }

    fn decode<M: Message>(&self, sample: &Sample, author: impl FnOnce(&M) -> UavId) -> Option<M> {
        self.accept(open(self.auth.as_deref(), sample, author), sample.key_expr().as_str())
    }

    /// [`Forwarder::decode`] of a sample under `key_uav`'s key: a payload whose author is
    /// another UAV is dropped and counted ([`LinkCounters::misattributed`]).
    fn decode_from<M: Message>(
        &self,
        sample: &Sample,
        key_uav: &UavId,
        author: fn(&M) -> UavId,
    ) -> Option<M> {
        let msg = self.decode(sample, author)?;
        let named = author(&msg);
        if named != *key_uav {
            self.misattributed(sample, &format!("UAV {named}"));
            return None;
        }
        self.heard(named);
        Some(msg)
    }

    /// A message of `peer` verified (only with `[signing]`: unsigned ones prove nothing).
    fn heard(&self, peer: UavId) {
        if self.auth.is_some() {
            self.heard_from
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .insert(peer, std::time::Instant::now());
        }
    }

    fn misattributed(&self, sample: &Sample, named: &str) {
        let n = self.counters.misattributed.fetch_add(1, Ordering::Relaxed) + 1;
        if log_nth(n) {
            let key = sample.key_expr().as_str();
            warn!(key, misattributed = n, "dropping a payload that names {named}, not the one of its key");
        }
    }

    /// The message, or `None` after counting and logging why it was dropped.
    fn accept<M>(&self, opened: Result<M, Refused>, key: &str) -> Option<M> {
        match opened {
            Ok(msg) => Some(msg),
            Err(Refused::Decode(e)) => {
                let n = self.counters.bad_payloads.fetch_add(1, Ordering::Relaxed) + 1;
                if self.first_bad_payload_on(key) {
                    warn!(
                        key,
                        bad_payloads = n,
                        "dropping payload: {e} (further ones on this key are counted, not logged)"
                    );
                } else {
                    debug!(key, bad_payloads = n, "dropping payload: {e}");
                }
                None
            }
            Err(refused @ Refused::Rejected { first, .. }) => {
                if first {
                    warn!(
                        key,
                        "refusing {refused} (further refusals of this sender for this reason are counted, not logged)"
                    );
                } else {
                    debug!(key, "refusing {refused}");
                }
                None
            }
        }
    }

    /// Whether no undecodable payload came on `key` before: each key's first is logged, the
    /// rest only counted, so a flood of garbage costs no log line per sample. Keys beyond the
    /// first [`MAX_WARNED_KEYS`] are not remembered and each has its first logged.
    fn first_bad_payload_on(&self, key: &str) -> bool {
        let mut warned = self.warned_keys.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if warned.contains(key) {
            return false;
        }
        if warned.len() < MAX_WARNED_KEYS {
            warned.insert(key.to_owned());
            return true;
        }
        // A flood over ever new keys: one line per thousand.
        self.counters.bad_payloads.load(Ordering::Relaxed).is_multiple_of(1000)
    }

    fn own(&self) -> Option<Inbound> {
        self.counters.own_samples.fetch_add(1, Ordering::Relaxed);
        None
    }

    /// Hands `inbound` to the agent's loop without waiting (it runs in Zenoh's callback); when
    /// the loop is so far behind that the queue is full, the message is dropped and counted.
    fn hand_on(&self, inbound: Inbound) {
        if let Err(mpsc::error::TrySendError::Full(_)) = self.tx.try_send(inbound) {
            let n = self.counters.overflows.fetch_add(1, Ordering::Relaxed) + 1;
            if log_nth(n) {
                warn!(overflows = n, "the agent's loop is behind: inbound queue full, dropping a message");
            }
        }
    }

    /// Forwards what `map` makes of each sample until the agent drops its receiver.
    async fn samples(
        self,
        subscriber: Subscriber<FifoChannelHandler<Sample>>,
        map: fn(&Self, Sample) -> Option<Inbound>,
    ) {
        while let Ok(sample) = subscriber.recv_async().await {
            if let Some(inbound) = map(&self, sample)
                && self.tx.send(inbound).await.is_err()
            {
                break;
            }
        }
    }

    /// The schedule request a query carries, decoded and (with `[signing]`) verified.
    fn request(&self, query: &Query) -> Option<ScheduleRequest> {
        let Some(payload) = query.payload() else {
            self.counters.bad_payloads.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        let encoding = query.encoding().map(ToString::to_string).unwrap_or_default();
        let key = query.key_expr().as_str();
        let opened =
            open_bytes(self.auth.as_deref(), &payload.to_bytes(), &encoding, key, |r: &ScheduleRequest| {
                r.visitor().clone()
            });
        let request = self.accept(opened, key)?;
        self.heard(request.visitor().clone());
        Some(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spots_heard_are_bounded_and_the_one_heard_longest_ago_goes_first() {
        let owner = UavId::new("a").unwrap_or_else(|e| panic!("{e}"));
        let key = |i: usize| (owner.clone(), SpotId::new(format!("s{i}")).unwrap_or_else(|e| panic!("{e}")));
        let start = std::time::Instant::now();
        let mut heard = HeardSpots::default();
        for i in 0..=MAX_HEARD_SPOTS {
            heard.entry(key(i)).payload = Some((0, start + Duration::from_millis(i as u64)));
        }
        assert_eq!(heard.0.len(), MAX_HEARD_SPOTS);
        assert!(heard.get_mut(&key(0)).is_none(), "s0 was heard first");
        assert!(heard.get_mut(&key(1)).is_some() && heard.get_mut(&key(MAX_HEARD_SPOTS)).is_some());
        // A spot already held is never the one forgotten for itself.
        heard.entry(key(1)).payload = Some((0, start + Duration::from_secs(60)));
        assert_eq!(heard.0.len(), MAX_HEARD_SPOTS);
        heard.entry(key(MAX_HEARD_SPOTS + 1));
        assert!(heard.get_mut(&key(1)).is_some() && heard.get_mut(&key(2)).is_none());
    }
}
