//! The thin async driver around the cores: Zenoh in, Zenoh out, timers.
//!
//! [`run`] is the whole agent: it opens the configured source and the [`SwarmLink`], feeds the
//! [`Coordinator`] from both, publishes what the agent measures and decides, answers schedule
//! requests, and hands committed windows to the trigger task ([`triggers`]). One task owns the
//! coordinator, so no protocol logic needs a lock; every deadline is on the common clock and is
//! re-checked on waking.

pub mod triggers;

use std::collections::{BTreeSet, HashMap, HashSet};
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;
use tracing::{debug, info, warn};
use ultraspot_protocol::lifecycle::{
    ArmedRecord, PeerChange, PeerRecord, RequestKind, RequestRecord, ScheduleChange,
};
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::{
    CommonTime, Estimate, Guidance, Keys, Plan, Pose, ScheduleReply, ScheduleRequest, ScheduleStep,
    SpotAnnouncement, Topic, TriggerEvent, UavId, WiWiSample,
};

use crate::clock::Clock;
use crate::config::{AgentConfig, ConfigError};
use crate::coordinator::Interest;
use crate::faults::{Fate, FaultInjector, SkewedClock};
use crate::flight_log::{self, FlightLog};
use crate::link::{Inbound, Inbox, LinkError, PeerFeed, SpotFeed, SwarmLink};
use crate::mavlink::{
    Autopilot, AutopilotConfig, AutopilotCounters, Endpoint, MavlinkLink, PositionSource, Signing,
};
use crate::negotiation::Transmit;
use crate::node::{Node, NodeOutput, Outbound};
use crate::route::{InvalidRoute, Route};
use crate::source::{self, Source, SourceError, SourceEvent};
use crate::trigger::PreciseSleep;
use triggers::{StsuSink, TriggerCommand, TriggerSink};

/// How long a schedule request waits for its reply, host time. Requests are idempotent and the
/// visitor core retransmits on its own timer, so a lost reply only costs a retry.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(1);
/// How many copies of one request may be in flight at once. The core retransmits every
/// 100 ms of common time, which a 10× simulation makes 10 ms of host time: without a cap, a
/// slow owner is sent more copies the slower it answers, and drowns in them.
const MAX_IN_FLIGHT_COPIES: usize = 2;
/// How long shutdown waits for the aborts of open schedules to be answered, host time.
const SHUTDOWN_GRACE: Duration = Duration::from_millis(500);

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("route: {0}")]
    Route(#[from] InvalidRoute),
    #[error("prefix: {0}")]
    Prefix(#[from] ultraspot_protocol::keys::KeyError),
    #[error("cannot open the STSU port {path}: {source}")]
    Stsu { path: String, source: serialport::Error },
    #[error(transparent)]
    Mavlink(#[from] crate::mavlink::io::LinkError),
    #[error("MAVLink signing key {path}: {problem}")]
    SigningKey { path: String, problem: String },
    #[error("[signing]: {0}")]
    Security(#[from] crate::security::SecurityError),
    #[error(transparent)]
    FlightLog(#[from] flight_log::CreateError),
}

/// What one agent run did, for its exit report.
#[derive(Debug, Default, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RunReport {
    pub poses: u64,
    pub wiwi_samples: u64,
    pub estimates: u64,
    pub plans: u64,
    pub requests_sent: u64,
    pub requests_answered: u64,
    pub triggers: u64,
    pub guidance: u64,
    /// What the autopilot link saw, when there is one.
    pub mavlink: Option<AutopilotCounters>,
    /// What the serial ports or the replayed log counted (bad lines by kind, reopenings).
    pub source: Option<source::SourceCounters>,
    /// Inbound payloads that failed to decode and were dropped.
    pub bad_payloads: u64,
    /// Inbound messages dropped because the loop had left its queue full.
    pub inbound_overflows: u64,
    /// Inbound payloads dropped for naming another UAV or spot than their key.
    #[serde(default)]
    pub misattributed: u64,
    /// Publications that failed (the session was closing, or Zenoh refused).
    pub publish_errors: u64,
    /// Outgoing schedule requests and replies dropped by `[faults] drop_negotiation`.
    pub negotiation_dropped: u64,
    /// What the signature verifier accepted and refused, with `[signing]`.
    pub signatures: Option<ultraspot_protocol::signed::VerifyCounts>,
    pub heard: Heard,
    /// Flight-log records that could not be written.
    pub log_errors: u64,
    /// How long the agent ran, from opening its source to its stop, host ms.
    pub run_ms: u64,
}

/// What the agent heard from the swarm, decoded and checked, by kind: how its traffic grows
/// with the swarm (poses and plans from the peers it follows, spots from the cells along its
/// route).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Heard {
    pub spots: u64,
    pub peer_poses: u64,
    pub peer_plans: u64,
    pub peer_devices: u64,
    pub requests: u64,
}

impl std::fmt::Display for Heard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} spot announcements, {} peer poses, {} peer plans, {} peer devices, {} schedule requests",
            self.spots, self.peer_poses, self.peer_plans, self.peer_devices, self.requests
        )
    }
}

/// Reads the roster again on every SIGHUP: a member revoked there (`revoked = ["b"]`) is
/// refused from then on, without a restart.
async fn reload_roster_on_hangup(auth: Arc<crate::security::Auth>) {
    use tokio::signal::unix::{SignalKind, signal};
    let mut hangups = match signal(SignalKind::hangup()) {
        Ok(hangups) => hangups,
        Err(e) => {
            warn!("cannot listen for SIGHUP, the roster is read once: {e}");
            return;
        }
    };
    while hangups.recv().await.is_some() {
        match auth.reload_roster() {
            Ok(roster) => {
                let revoked: Vec<&str> = roster.revoked.iter().map(UavId::as_str).collect();
                info!(uavs = roster.uavs.len(), ?revoked, "SIGHUP: roster read again");
            }
            Err(e) => warn!("SIGHUP: reading the roster again: {e}; the roster held stays"),
        }
    }
}

/// A message the agent published or heard, shown to a [`Tap`].
#[derive(Debug, Clone, Copy)]
pub enum Observed<'a> {
    Pose(&'a Pose),
    WiWi(&'a WiWiSample),
    Spot(&'a SpotAnnouncement),
    Estimate(&'a Estimate),
    Plan(&'a Plan),
    Trigger(&'a TriggerEvent),
    /// What the agent decided or learnt: `schedule`, `request`, `armed`, `peer` and `devices`
    /// records, as its flight log gets them.
    Record(&'a LogRecord),
}

impl Observed<'_> {
    /// The flight-log record of what was observed; `None` for plans, which the log leaves out
    /// (their entries are the estimates and schedules it has).
    fn to_record(self) -> Option<LogRecord> {
        Some(match self {
            Observed::Pose(p) => LogRecord::Pose(p.clone()),
            Observed::WiWi(w) => LogRecord::Wiwi(w.clone()),
            Observed::Spot(s) => LogRecord::Spot(s.clone()),
            Observed::Estimate(e) => LogRecord::Estimate(e.clone()),
            Observed::Trigger(t) => LogRecord::Fired(t.clone()),
            Observed::Record(r) => (*r).clone(),
            Observed::Plan(_) => return None,
        })
    }
}

/// Sees every message the agent publishes and every spot and peer pose it hears, e.g. to
/// write a Rerun recording beside the agent (the `viz` feature of the binary).
pub type Tap = Box<dyn FnMut(Observed<'_>) + Send>;

/// Runs the agent of `config` until `shutdown` completes; then aborts its open schedules and
/// withdraws its liveliness token.
pub async fn run(config: AgentConfig, shutdown: impl Future<Output = ()>) -> Result<RunReport, RuntimeError> {
    run_with_tap(config, shutdown, None).await
}

/// [`run`], showing every message to `tap`.
pub async fn run_with_tap(
    config: AgentConfig,
    shutdown: impl Future<Output = ()>,
    tap: Option<Tap>,
) -> Result<RunReport, RuntimeError> {
    let started = std::time::Instant::now();
    let source::Opened { mut source, clock, origin } = source::open(&config)?;
    let origin = config.mavlink.as_ref().and_then(|m| m.origin).or(origin);
    let log = config.log.file.as_deref().map(|path| FlightLog::create(path, &config, origin)).transpose()?;
    let clock = SkewedClock::wrap(clock, config.faults.clock_skew_ns);
    if !config.faults.is_none() {
        warn!(faults = ?config.faults, "fault injection is on");
    }
    let keys = Keys::new(&config.prefix)?;
    let uav = config.uav.clone();
    let mut mavlink = open_mavlink(&config, clock.clone()).await?;
    // Read once: the verifier's senders, and with [tls] this node's access control.
    let signing = config
        .signing
        .as_ref()
        .map(|s| crate::security::RosterFile::load(&s.roster).map(|roster| (s, roster)))
        .transpose()?;
    let auth = signing
        .as_ref()
        .map(|(s, roster)| crate::security::Auth::load(s, roster, &uav, clock.clone()))
        .transpose()?;
    let mut zenoh = config.zenoh_config()?;
    if config.tls.is_some()
        && let Some((signing, roster)) = &signing
    {
        // Every node holds what its peers send it to the roster's rules, as the router does:
        // in a peer mesh there is no router to do it.
        let rules = crate::security::acl::node_access_control(roster, &keys).to_string();
        zenoh.insert_json5("access_control", &rules).map_err(|e| ConfigError::Zenoh {
            origin: signing.roster.display().to_string(),
            key: "access_control".into(),
            message: e.to_string(),
        })?;
    }
    let mut link = SwarmLink::open(zenoh, uav.clone(), keys, config.format).await?;
    if let Some(auth) = auth {
        link = link.with_auth(auth);
    }
    let link = Arc::new(link);
    if let Some(auth) = link.auth() {
        tokio::spawn(reload_roster_on_hangup(auth));
    }
    let Inbox { mut inbound, mut poses, mut plans, mut devices, mut spots, queryable: _serving } =
        link.inbound(!config.spots.is_empty()).await?;
    if tap.is_some() {
        // What the agent draws is the swarm, not only the peers it follows.
        poses.follow_everyone().await?;
        plans.follow_everyone().await?;
        devices.follow_everyone().await?;
        spots.hear_everyone().await?;
    }
    let start = clock.now();
    let route = Route::new(&config.route, start)?;
    let mut node = Node::new(config.node_config(route, clock.rate()), start);
    node.set_clock_uncertainty(clock.uncertainty_ns(), start);

    let (trigger_tx, trigger_rx) = mpsc::unbounded_channel();
    let (fired_tx, mut fired) = mpsc::unbounded_channel();
    tokio::spawn(triggers::run(
        uav.clone(),
        clock.clone(),
        trigger_rx,
        fired_tx,
        sinks(&config)?,
        PreciseSleep::default(),
    ));
    let (reply_tx, mut replies) = mpsc::unbounded_channel();
    let mut agent = Agent {
        uav: uav.clone(),
        link,
        clock,
        node,
        feeds: Feeds { poses, plans, devices, spots },
        mavlink: mavlink.as_ref().map(MavlinkLink::guidance_sender),
        trigger_tx,
        reply_tx,
        in_flight: Vec::new(),
        tap,
        log,
        faults: FaultInjector::new(&config.faults),
        report: RunReport::default(),
        watched_since: config.signing.is_some().then(HashMap::new),
        silenced: HashSet::new(),
    };
    let mut silence_checks = tokio::time::interval(SILENCE_LIMIT / 6);
    info!(uav = %agent.uav, spots = config.spots.len(), devices = config.devices.len(), "agent started");

    let mut source_open = true;
    tokio::pin!(shutdown);
    loop {
        let now = agent.clock.now();
        if agent.node.poll_timeout() <= now {
            agent.node.handle_timeout(now);
        }
        agent.drain(now).await;

        let deadline = agent.node.poll_timeout();
        let sleep = Duration::from_nanos(u64::try_from(agent.clock.host_nanos_until(deadline)).unwrap_or(0));
        tokio::select! {
            () = &mut shutdown => break,
            event = source.next(), if source_open => match event {
                Some(event) => agent.handle_source(event),
                None => {
                    info!("source exhausted; serving the swarm until shutdown");
                    source_open = false;
                }
            },
            Some(pose) = next_pose(&mut mavlink) => agent.handle_source(SourceEvent::Pose(pose)),
            Some(inbound) = inbound.recv() => agent.handle_inbound(inbound).await,
            Some((request, reply)) = replies.recv() => agent.handle_reply(request, reply),
            Some(event) = fired.recv() => agent.handle_fired(&event).await,
            _ = silence_checks.tick() => agent.check_silence(),
            () = tokio::time::sleep(sleep) => {}
        }
    }

    info!("shutting down: aborting open schedules");
    let now = agent.clock.now();
    agent.node.shutdown(now);
    agent.drain(now).await;
    let grace = tokio::time::sleep(SHUTDOWN_GRACE);
    tokio::pin!(grace);
    loop {
        tokio::select! {
            () = &mut grace => break,
            Some((request, reply)) = replies.recv() => agent.handle_reply(request, reply),
            Some(event) = fired.recv() => agent.handle_fired(&event).await,
        }
    }
    let mut report = agent.report.clone();
    report.bad_payloads = agent.link.counters().bad_payloads();
    report.inbound_overflows = agent.link.counters().overflows();
    report.misattributed = agent.link.counters().misattributed();
    report.signatures = agent.link.verify_counts();
    report.mavlink = mavlink.as_ref().map(MavlinkLink::counters);
    report.source = source.counters();
    report.run_ms = u64::try_from(started.elapsed().as_millis()).unwrap_or(u64::MAX);
    if let Some(log) = agent.log.take() {
        report.log_errors = log.errors();
        let summary = serde_json::to_value(&report).unwrap_or_default();
        report.log_errors = log.finish(summary);
    }
    drop(agent.trigger_tx);
    if let Ok(link) = Arc::try_unwrap(agent.link) {
        link.close().await?;
    }
    Ok(report)
}

/// The autopilot link of `[mavlink]`, started; `None` without one.
async fn open_mavlink(
    config: &AgentConfig,
    clock: Arc<dyn Clock>,
) -> Result<Option<MavlinkLink>, RuntimeError> {
    let Some(m) = &config.mavlink else { return Ok(None) };
    let signing = match &m.signing_key_file {
        Some(path) => {
            let key_error =
                |problem: String| RuntimeError::SigningKey { path: path.display().to_string(), problem };
            let text = std::fs::read_to_string(path).map_err(|e| key_error(e.to_string()))?;
            let key = Signing::parse_key(&text).ok_or_else(|| key_error("must hold 64 hex digits".into()))?;
            Some(Signing::new(key, m.signing_link_id))
        }
        None => None,
    };
    let position = match m.position {
        crate::config::PositionMode::Global => PositionSource::Global { origin: m.origin },
        crate::config::PositionMode::Local => PositionSource::Local { origin: m.local_origin },
    };
    let autopilot = Autopilot::new(
        AutopilotConfig {
            uav: config.uav.clone(),
            system_id: m.system_id,
            autopilot_component: m.autopilot_component,
            component_id: m.component_id,
            position,
            signing,
            timesync_interval_ns: i64::try_from(m.timesync_interval_ms)
                .unwrap_or(i64::MAX)
                .saturating_mul(NANOS_PER_SEC / 1_000),
            send_guidance: config.guidance.send_to_autopilot,
        },
        clock.now(),
    );
    // `check` has parsed the endpoint already; a failure here is the same message again.
    let endpoint = Endpoint::parse(&m.endpoint).map_err(|problem| ConfigError::Invalid {
        origin: "[mavlink]".into(),
        line: 0,
        column: 0,
        field: "mavlink.endpoint".into(),
        problem,
    })?;
    Ok(Some(MavlinkLink::open(&endpoint, autopilot, clock).await?))
}

/// The next pose of the autopilot link; never, without one.
async fn next_pose(link: &mut Option<MavlinkLink>) -> Option<Pose> {
    match link {
        Some(link) => link.next().await,
        None => std::future::pending().await,
    }
}

/// The trigger sinks of the configuration: the STSU board when a port is given.
fn sinks(config: &AgentConfig) -> Result<Vec<Box<dyn TriggerSink>>, RuntimeError> {
    let Some(path) = &config.trigger.stsu_port else {
        return Ok(Vec::new());
    };
    let name = path.to_string_lossy().into_owned();
    let port = serialport::new(&name, config.trigger.stsu_baud)
        .timeout(Duration::from_millis(100))
        .open()
        .map_err(|source| RuntimeError::Stsu { path: name, source })?;
    Ok(vec![Box::new(StsuSink::new(port))])
}

/// What a request asks, and of which schedule and epoch (`None` for kinds added later).
fn request_step(request: &ScheduleRequest) -> Option<(RequestKind, ScheduleStep)> {
    match request {
        // A bid is a proposal that says what the pass is worth.
        ScheduleRequest::Propose(w) | ScheduleRequest::Bid { window: w, .. } => {
            Some((RequestKind::Propose, w.step()))
        }
        ScheduleRequest::Revise(w) => Some((RequestKind::Revise, w.step())),
        ScheduleRequest::Commit(step) => Some((RequestKind::Commit, step.clone())),
        ScheduleRequest::Abort { step, .. } => Some((RequestKind::Abort, step.clone())),
        _ => None,
    }
}

/// The log line a person reads for a record (the flight log holds the record itself).
fn trace_record(record: &LogRecord) {
    match record {
        LogRecord::Schedule(r) => {
            let step = r.change.step();
            let (schedule, visitor, epoch, role) = (&step.schedule, &step.visitor, step.epoch, r.role);
            match &r.change {
                ScheduleChange::Proposed { window } => info!(
                    %schedule, spot = %window.spot.spot, owner = %window.spot.owner,
                    on = %window.on_time, off = %window.off_time, "proposing a window"
                ),
                ScheduleChange::Pending { decide_at, .. } => {
                    debug!(%schedule, %visitor, epoch, ?role, %decide_at, "window pending: the owner decides then")
                }
                ScheduleChange::Accepted { .. } => debug!(%schedule, epoch, "window accepted"),
                ScheduleChange::Countered { window } => {
                    info!(%schedule, epoch, on = %window.on_time, off = %window.off_time, "window countered")
                }
                // The `arming` line that follows says it at info level.
                ScheduleChange::Committed { window } => debug!(
                    %schedule, %visitor, epoch, ?role, on = %window.on_time, off = %window.off_time,
                    "schedule committed"
                ),
                ScheduleChange::Revised { window, .. } => {
                    info!(%schedule, epoch, on = %window.on_time, off = %window.off_time, "schedule revised")
                }
                ScheduleChange::Rejected { reason, .. } => {
                    info!(%schedule, epoch, ?reason, "window rejected")
                }
                ScheduleChange::Aborted { reason, .. } => {
                    info!(%schedule, epoch, ?reason, "schedule aborted")
                }
                ScheduleChange::Released { cause, .. } => {
                    info!(%schedule, %visitor, epoch, ?cause, "window released")
                }
            }
        }
        LogRecord::Peer(r) => match &r.change {
            PeerChange::Alive => info!(peer = %r.peer, "peer alive"),
            PeerChange::Lost => info!(peer = %r.peer, "peer lost"),
            PeerChange::ClocksDisagree { offset_ns } => warn!(
                peer = %r.peer, offset_ns, "clocks disagree beyond the tolerance: no schedules with this peer"
            ),
            PeerChange::ClocksAgree { offset_ns } => info!(peer = %r.peer, offset_ns, "clocks agree again"),
        },
        LogRecord::Request(r) => debug!(
            schedule = %r.step.schedule, owner = %r.owner, epoch = r.step.epoch, kind = ?r.kind,
            dropped = r.dropped, "schedule request"
        ),
        LogRecord::Armed(r) => info!(
            schedule = %r.window.schedule, visitor = %r.window.visitor, spot = %r.window.spot.spot,
            on = %r.window.on_time, off = %r.window.off_time, guard_ns = r.window.guard_ns, "arming"
        ),
        _ => {}
    }
}

/// The loop's state: the coordinator and the channels around it.
struct Agent {
    uav: UavId,
    link: Arc<SwarmLink>,
    clock: Arc<dyn Clock>,
    node: Node,
    feeds: Feeds,
    /// Where guidance goes besides Zenoh: the autopilot link, when sending is enabled there.
    mavlink: Option<mpsc::UnboundedSender<Guidance>>,
    trigger_tx: mpsc::UnboundedSender<TriggerCommand>,
    /// Each request sent comes back here with its reply, or `None` when it got none.
    reply_tx: mpsc::UnboundedSender<(ScheduleRequest, Option<ScheduleReply>)>,
    /// Requests sent and not yet answered or timed out (a few at a time: a short scan).
    in_flight: Vec<ScheduleRequest>,
    tap: Option<Tap>,
    log: Option<FlightLog>,
    faults: FaultInjector,
    report: RunReport,
    /// With `[signing]`: since when each followed peer has been followed (its first
    /// [`SILENCE_LIMIT`] to be heard).
    watched_since: Option<HashMap<UavId, std::time::Instant>>,
    /// Followed peers taken for lost after [`SILENCE_LIMIT`] without a verified message,
    /// whatever their liveliness token says.
    silenced: HashSet<UavId>,
}

/// A followed peer that sent no verified message for this long is lost, its liveliness token
/// or not: anyone who reaches the swarm can hold a token under its id (a dead UAV's schedules
/// would be held for ever), while only the UAV itself can sign. Poses come at 10–50 Hz and
/// plans at 1 Hz of common time, so three plans' worth at real speed.
const SILENCE_LIMIT: Duration = Duration::from_secs(3);

impl Agent {
    fn observe(&mut self, observed: Observed<'_>) {
        if let Some(log) = &mut self.log
            && let Some(record) = observed.to_record()
        {
            log.write(record);
        }
        if let Some(tap) = &mut self.tap {
            tap(observed);
        }
    }

    /// Says what the agent decided or learnt, and keeps it in the flight log.
    fn record(&mut self, record: LogRecord) {
        trace_record(&record);
        if let Some(tap) = &mut self.tap {
            tap(Observed::Record(&record));
        }
        if let Some(log) = &self.log {
            log.write(record);
        }
    }

    fn peer_record(&mut self, peer: &UavId, change: PeerChange) {
        let time = self.clock.now();
        self.record(LogRecord::Peer(PeerRecord { uav: self.uav.clone(), time, peer: peer.clone(), change }));
    }

    async fn publish<M: ultraspot_protocol::Message>(&mut self, topic: &Topic, msg: &M) {
        if let Err(e) = self.link.publish(topic, msg).await {
            self.report.publish_errors += 1;
            warn!("publishing on {topic:?}: {e}");
        }
    }

    /// [`Agent::publish`] for one of this UAV's spots, on its SPEC key and its cell's.
    async fn announce(&mut self, spot: &SpotAnnouncement) {
        if let Err(e) = self.link.announce(spot).await {
            self.report.publish_errors += 1;
            warn!("announcing {}: {e}", spot.spot);
        }
    }

    fn handle_reply(&mut self, request: ScheduleRequest, reply: Option<ScheduleReply>) {
        if let Some(i) = self.in_flight.iter().position(|r| *r == request) {
            self.in_flight.swap_remove(i);
        }
        let Some(reply) = reply else { return };
        self.report.requests_answered += 1;
        let now = self.clock.now();
        self.node.handle_reply(&request, &reply, now);
    }

    async fn handle_fired(&mut self, event: &TriggerEvent) {
        self.report.triggers += 1;
        self.observe(Observed::Trigger(event));
        self.publish(&Topic::Trigger { uav: self.uav.clone() }, event).await;
    }

    /// One of this UAV's measurements; what the node makes of it goes out on the next drain.
    fn handle_source(&mut self, event: SourceEvent) {
        match &event {
            SourceEvent::Pose(_) => self.report.poses += 1,
            SourceEvent::WiWi(_) => self.report.wiwi_samples += 1,
            SourceEvent::Gnss(fix) => {
                if let Some(log) = &mut self.log {
                    log.write(LogRecord::Gnss(fix.clone()));
                }
            }
        }
        self.node.handle_measurement(event, self.clock.now());
    }

    /// Takes for lost every followed peer that sent no verified message for [`SILENCE_LIMIT`],
    /// and for alive again one heard since.
    fn check_silence(&mut self) {
        let Some(watched) = &mut self.watched_since else { return };
        let followed: BTreeSet<UavId> =
            self.feeds.poses.followed().union(&self.feeds.plans.followed()).cloned().collect();
        let now = std::time::Instant::now();
        // A peer followed from now on gets its first SILENCE_LIMIT to be heard.
        watched.retain(|peer, _| followed.contains(peer));
        for peer in &followed {
            watched.entry(peer.clone()).or_insert(now);
        }
        let mut changes = Vec::new();
        for (peer, since) in watched.iter() {
            let last = self.link.last_heard(peer).map_or(*since, |heard| heard.max(*since));
            let silent = now.duration_since(last) > SILENCE_LIMIT;
            if silent != self.silenced.contains(peer) {
                changes.push((peer.clone(), silent));
            }
        }
        for (peer, silent) in changes {
            if silent {
                warn!(%peer, "no verified message for {SILENCE_LIMIT:?}: taken for lost, whatever its liveliness token says");
                self.silenced.insert(peer.clone());
                self.peer_record(&peer, PeerChange::Lost);
                self.node.handle_peer_lost(&peer, self.clock.now());
            } else {
                info!(%peer, "heard again after its silence");
                self.silenced.remove(&peer);
                self.peer_record(&peer, PeerChange::Alive);
            }
        }
    }

    async fn handle_inbound(&mut self, inbound: Inbound) {
        let now = self.clock.now();
        match inbound {
            Inbound::Spot(spot) => {
                self.report.heard.spots += 1;
                self.observe(Observed::Spot(&spot));
                self.node.handle_spot(spot, now);
            }
            Inbound::PeerPose(pose) => {
                self.report.heard.peer_poses += 1;
                self.observe(Observed::Pose(&pose));
                self.node.handle_peer_pose(&pose);
            }
            Inbound::PeerDevices(devices) => {
                self.report.heard.peer_devices += 1;
                self.record(LogRecord::Devices(devices.clone()));
                self.node.handle_peer_devices(devices);
            }
            // A plan is stamped as it is published (a pose when it was measured, which may be
            // long before on a busy source), so its time tells the sender's clock. It is
            // compared with this clock when the link received it: a busy loop is not a skew.
            Inbound::PeerPlan(plan, received) => {
                self.report.heard.peer_plans += 1;
                let waited_ns = (received.elapsed().as_nanos() as f64 * self.clock.rate()) as i64;
                self.node.handle_peer_stamp(&plan.uav, plan.time, now.saturating_add_nanos(-waited_ns));
            }
            Inbound::PeerAlive(peer) => self.peer_record(&peer, PeerChange::Alive),
            Inbound::PeerLost(peer) => {
                self.peer_record(&peer, PeerChange::Lost);
                self.node.handle_peer_lost(&peer, now);
            }
            Inbound::Request(request, query) => {
                self.report.heard.requests += 1;
                let Some(reply) = self.node.handle_request(&request, now) else { return };
                let delay = match self.faults.next_fate() {
                    Fate::Drop => {
                        self.report.negotiation_dropped += 1;
                        return;
                    }
                    Fate::Send(delay) => delay,
                };
                let link = self.link.clone();
                let send = async move {
                    tokio::time::sleep(delay).await;
                    if let Err(e) = link.reply(&query, &reply).await {
                        warn!("replying to a schedule request: {e}");
                    }
                };
                // Held replies must not hold the loop up.
                if delay.is_zero() {
                    send.await;
                } else {
                    tokio::spawn(send);
                }
            }
        }
    }

    /// Carries out everything the node decided.
    async fn drain(&mut self, now: CommonTime) {
        while let Some(output) = self.node.poll_output(now) {
            match output {
                NodeOutput::Publish(outbound) => self.send(outbound).await,
                NodeOutput::Request(transmit) => self.request(transmit),
                NodeOutput::Arm(window) => {
                    let record = ArmedRecord { uav: self.uav.clone(), time: now, window: window.clone() };
                    self.record(LogRecord::Armed(record));
                    let _ = self.trigger_tx.send(TriggerCommand::Arm(window));
                }
                NodeOutput::Cancel(step) => {
                    let _ = self.trigger_tx.send(TriggerCommand::Cancel(step));
                }
                NodeOutput::Follow(interest) => self.follow(&interest).await,
                NodeOutput::Record(record) => self.record(record),
            }
        }
    }

    /// Puts one of the node's messages on its key, shown to the tap first.
    async fn send(&mut self, outbound: Outbound) {
        let uav = self.uav.clone();
        match outbound {
            Outbound::Pose(pose) => {
                self.observe(Observed::Pose(&pose));
                self.publish(&Topic::Pose { uav }, &pose).await;
            }
            Outbound::WiWi(sample) => {
                self.observe(Observed::WiWi(&sample));
                self.publish(&Topic::WiWi { uav, device: sample.device.clone() }, &sample).await;
            }
            Outbound::Spot(spot) => {
                self.observe(Observed::Spot(&spot));
                self.announce(&spot).await;
            }
            Outbound::Plan(plan) => {
                self.report.plans += 1;
                self.observe(Observed::Plan(&plan));
                self.publish(&Topic::Plan { uav }, &plan).await;
            }
            Outbound::Devices(devices) => {
                self.publish(&Topic::Devices { uav }, &devices).await;
                self.record(LogRecord::Devices(devices));
            }
            Outbound::Estimate(estimate) => {
                self.report.estimates += 1;
                self.observe(Observed::Estimate(&estimate));
                self.publish(&Topic::Estimate { uav, spot: estimate.spot.clone() }, &estimate).await;
            }
            Outbound::Guidance(guidance) => {
                self.report.guidance += 1;
                self.publish(&Topic::Guidance { uav }, &guidance).await;
                if let Some(autopilot) = &self.mavlink {
                    let _ = autopilot.send(guidance);
                }
            }
        }
    }

    /// Sends a schedule request unless enough copies of it are in flight; its reply comes back
    /// through `reply_tx`.
    fn request(&mut self, transmit: Transmit) {
        let copies = self.in_flight.iter().filter(|r| **r == transmit.request).count();
        if copies >= MAX_IN_FLIGHT_COPIES {
            return;
        }
        self.report.requests_sent += 1;
        let fate = self.faults.next_fate();
        // One record per copy, so that round trips per schedule can be counted (BENCHMARKS.md).
        if let Some((kind, step)) = request_step(&transmit.request) {
            let record = RequestRecord {
                uav: self.uav.clone(),
                time: self.clock.now(),
                owner: transmit.owner.clone(),
                kind,
                step,
                dropped: fate == Fate::Drop,
            };
            self.record(LogRecord::Request(record));
        }
        let Fate::Send(delay) = fate else {
            self.report.negotiation_dropped += 1;
            return;
        };
        self.in_flight.push(transmit.request.clone());
        let (link, replies) = (self.link.clone(), self.reply_tx.clone());
        tokio::spawn(async move {
            tokio::time::sleep(delay).await;
            let reply = match link.request(&transmit.owner, &transmit.request, REQUEST_TIMEOUT).await {
                Ok(reply) => Some(reply),
                Err(e) => {
                    warn!(owner = %transmit.owner, "schedule request: {e}");
                    None
                }
            };
            let _ = replies.send((transmit.request, reply));
        });
    }

    /// Subscribes to what the node needs to hear, and drops what it no longer does.
    async fn follow(&mut self, interest: &Interest) {
        debug!(poses = ?interest.poses, plans = ?interest.plans, devices = ?interest.devices, areas = ?interest.areas, "following peers");
        let feeds = &mut self.feeds;
        for (feed, peers) in [
            (&mut feeds.poses, &interest.poses),
            (&mut feeds.plans, &interest.plans),
            (&mut feeds.devices, &interest.devices),
        ] {
            if let Err(e) = feed.follow(peers).await {
                warn!("subscribing to peers: {e}");
            }
        }
        if let Err(e) = feeds.spots.hear(&interest.areas).await {
            warn!("subscribing to the spots along the route: {e}");
        }
    }
}

/// The selective subscriptions of [`SwarmLink::inbound`], kept by the loop.
struct Feeds {
    poses: PeerFeed,
    plans: PeerFeed,
    devices: PeerFeed,
    spots: SpotFeed,
}
