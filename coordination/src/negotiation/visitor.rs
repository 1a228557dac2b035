//! The visitor side: one schedule, from its first proposal to its end.

use std::collections::VecDeque;

use ultraspot_protocol::{
    AbortReason, CommonTime, Estimate, PassValue, RejectReason, ScheduleId, ScheduleReply, ScheduleRequest,
    ScheduleStep, SpotRef, UavId, Window,
};

use ultraspot_protocol::messages::MAX_GUARD_NS;
use ultraspot_protocol::time::NANOS_PER_MILLI;

use super::{NegotiationError, Result, Span, is_well_formed};

/// Which edges of a window a prediction may move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edges {
    /// The switch-on.
    pub on: bool,
    /// The switch-off.
    pub off: bool,
}

impl Edges {
    pub const BOTH: Edges = Edges { on: true, off: true };
    pub const NEITHER: Edges = Edges { on: false, off: false };
}

/// When the visitor expects to be inside the spot, and how sure it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Prediction {
    pub entry_time: CommonTime,
    pub exit_time: CommonTime,
    /// One standard deviation of `entry_time`, ns.
    pub entry_sigma_ns: i64,
    /// One standard deviation of `exit_time`, ns.
    pub exit_sigma_ns: i64,
    /// Bound on the visitor's own common-clock error when the prediction was made, ns.
    pub clock_uncertainty_ns: i64,
}

impl Prediction {
    pub fn from_estimate(estimate: &Estimate, clock_uncertainty_ns: i64) -> Self {
        Self {
            entry_time: estimate.entry_time,
            exit_time: estimate.exit_time,
            entry_sigma_ns: estimate.entry_sigma_ns,
            exit_sigma_ns: estimate.exit_sigma_ns,
            clock_uncertainty_ns,
        }
    }
}

/// How a visitor sizes and negotiates its windows. The window it proposes is
/// [entry − k·σ_entry − guard − clock, exit + k·σ_exit + guard + clock]: wide while the
/// prediction is unsure (from the route), tightened by revisions as σ shrinks.
#[derive(Debug, Clone)]
pub struct VisitorConfig {
    /// k: each edge is moved out by k standard deviations of the predicted instant. With an
    /// honest σ, 2.0 leaves an edge uncovered in 2.3 % of passes (one-sided Gaussian) and
    /// covers both edges in 95.4 %: the whole pass in 95 % of passes, the target, for the least
    /// beam time. A larger k buys coverage with waste and an earlier switch-on.
    pub window_sigmas: f64,
    /// Fixed widening of each edge, ns: the transceivers' switching time and the trigger's own
    /// jitter.
    pub guard_ns: i64,
    /// How late past an edge a trigger may still fire, ns, beyond the guard: a loaded host
    /// wakes late now and then. With the guard and the clock uncertainty it makes the
    /// window's [`Window::guard_ns`], which other windows keep clear of; it does not widen the
    /// switched window.
    pub trigger_tolerance_ns: i64,
    /// How long before switch-on the commit deadline falls, ns: time for both sides to arm.
    pub commit_lead_ns: i64,
    /// Resend interval of an unanswered request, ns. Fixed rather than backed off: the commit
    /// deadline is seconds away at most, and every request is idempotent and tiny.
    pub retransmit_interval_ns: i64,
    /// A new prediction revises the window only when an edge of its span moves by more than
    /// this, ns, and by more than the new prediction's own σ: smaller changes are noise of the
    /// estimate, not worth a new epoch and a new commit.
    pub revise_threshold_ns: i64,
    /// A reshape ([`Visitor::reshape`]) is sent when an edge moves by more than this, ns: one
    /// round trip and no new commit, so it is worth sending for a few milliseconds of beam
    /// time, and the estimate moves less than that between two Wi-Wi reports.
    pub reshape_threshold_ns: i64,
}

impl Default for VisitorConfig {
    fn default() -> Self {
        Self {
            window_sigmas: 2.0,
            guard_ns: 2 * NANOS_PER_MILLI,
            trigger_tolerance_ns: 10 * NANOS_PER_MILLI,
            commit_lead_ns: 300 * NANOS_PER_MILLI,
            retransmit_interval_ns: 100 * NANOS_PER_MILLI,
            revise_threshold_ns: 20 * NANOS_PER_MILLI,
            reshape_threshold_ns: 5 * NANOS_PER_MILLI,
        }
    }
}

/// Where the schedule stands.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// The current epoch is sent, not yet answered.
    Proposed,
    /// The owner accepted (or countered) the current epoch; the commit is in flight.
    Accepted,
    /// Both sides armed the current epoch.
    Committed,
    /// A committed window has passed.
    Finished,
    Aborted(AbortReason),
    Rejected(RejectReason),
}

impl Phase {
    fn is_live(&self) -> bool {
        matches!(self, Phase::Proposed | Phase::Accepted | Phase::Committed)
    }
}

/// A request for the driver to send to `owner`'s schedule queryable, and to hand back with the
/// reply to [`Visitor::handle_reply`].
#[derive(Debug, Clone, PartialEq)]
pub struct Transmit {
    pub owner: UavId,
    pub request: ScheduleRequest,
}

/// What the driver must act on, drained by [`Visitor::poll_event`].
#[derive(Debug, Clone, PartialEq)]
pub enum VisitorEvent {
    /// The owner holds this proposal undecided until `decide_at` (its allocation weighs it
    /// then); the visitor asks again at that instant. Once per epoch and decision time.
    Pending {
        window: Window,
        decide_at: CommonTime,
    },
    Accepted(Window),
    /// The owner offered this window instead, and the visitor took it.
    Countered(Window),
    /// Arm the visitor's trigger for this window: a new one, or the committed one reshaped
    /// ([`Visitor::reshape`]).
    Committed(Window),
    /// A new epoch replaced `previous`: cancel any trigger armed for it.
    Revised {
        previous: ScheduleStep,
        window: Window,
    },
    /// Cancel any trigger armed for `step`; the schedule is over.
    Rejected {
        step: ScheduleStep,
        reason: RejectReason,
    },
    /// Cancel any trigger armed for `step`; the schedule is over.
    Aborted {
        step: ScheduleStep,
        reason: AbortReason,
    },
}

#[derive(Debug, Clone, Copy)]
enum Timer {
    /// Resend the outstanding request.
    Retransmit,
    /// Uncommitted by now: abort, since the owner may or may not have armed.
    CommitDeadline,
    /// The span is over: nothing left to protect, stop retrying.
    WindowEnd,
}

/// Like quinn-proto's timer table: one optional deadline per [`Timer`].
#[derive(Debug, Default)]
struct TimerTable([Option<CommonTime>; 3]);

impl TimerTable {
    fn set(&mut self, timer: Timer, at: CommonTime) {
        self.0[timer as usize] = Some(at);
    }

    fn clear(&mut self, timer: Timer) {
        self.0[timer as usize] = None;
    }

    fn is_due(&self, timer: Timer, now: CommonTime) -> bool {
        self.0[timer as usize].is_some_and(|at| at <= now)
    }

    fn next(&self) -> Option<CommonTime> {
        self.0.iter().flatten().min().copied()
    }
}

/// One schedule, seen from the visitor. It exists from its first proposal on.
#[derive(Debug)]
pub struct Visitor {
    config: VisitorConfig,
    phase: Phase,
    window: Window,
    prediction: Prediction,
    /// Latest bound on the visitor's clock error, ns.
    clock_uncertainty_ns: i64,
    /// The request being retransmitted until answered, if any.
    outgoing: Option<ScheduleRequest>,
    /// A reshape of the committed window ([`Visitor::reshape`]), sent and not yet answered.
    reshaping: Option<Window>,
    /// The switch-on of the window as last committed (reshapes aside): no reshape moves it
    /// earlier than that.
    committed_on_time: CommonTime,
    /// When `outgoing` was first sent.
    sent_at: CommonTime,
    /// The longest a request of this schedule waited for its answer, retransmissions
    /// included, ns: what a revision's two round trips will take on this link.
    slowest_answer_ns: i64,
    send_due: bool,
    /// The epoch and decision time of the last `Pending` reported, so that the answers to
    /// retransmissions report it once.
    pending_reported: Option<(u32, CommonTime)>,
    timers: TimerTable,
    events: VecDeque<VisitorEvent>,
}

impl Visitor {
    /// Starts a schedule by proposing the window `prediction` calls for (epoch 1), as a bid of
    /// `value` when it is given ([`ScheduleRequest::Bid`]).
    pub fn propose(
        schedule: ScheduleId,
        visitor: UavId,
        spot: SpotRef,
        prediction: &Prediction,
        value: Option<PassValue>,
        config: VisitorConfig,
        now: CommonTime,
    ) -> Result<Self> {
        let first = ScheduleStep { schedule, visitor, epoch: 1 };
        let window = window_for(&config, first, spot, prediction, now)?;
        let request = match value {
            Some(value) => ScheduleRequest::Bid { window: window.clone(), value },
            None => ScheduleRequest::Propose(window.clone()),
        };
        let mut visitor = Self {
            config,
            phase: Phase::Proposed,
            window: window.clone(),
            prediction: *prediction,
            clock_uncertainty_ns: prediction.clock_uncertainty_ns,
            outgoing: None,
            reshaping: None,
            committed_on_time: window.on_time,
            sent_at: now,
            slowest_answer_ns: 0,
            send_due: false,
            pending_reported: None,
            timers: TimerTable::default(),
            events: VecDeque::new(),
        };
        visitor.enter_epoch(request, now);
        Ok(visitor)
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// The current epoch's window (the owner's counter once taken).
    pub fn window(&self) -> &Window {
        &self.window
    }

    /// Whether a revision sent now can be committed in time: no request of this schedule
    /// awaits an answer, and two of the slowest answers seen so far (the revision's, then the
    /// commit's) fit before the commit deadline. On a slow link a revision sent later than that
    /// would release the committed window on both sides and leave none armed; reshaping
    /// ([`Visitor::reshape`]) takes one round trip and keeps it.
    pub fn can_revise(&self, now: CommonTime) -> bool {
        self.phase == Phase::Committed
            && self.reshaping.is_none()
            && self.commits_by(self.window.commit_deadline, now)
    }

    /// Whether a revision sent now and then its commit, two of the slowest answers seen so
    /// far, are both answered before `deadline`.
    fn commits_by(&self, deadline: CommonTime, now: CommonTime) -> bool {
        now.saturating_add_nanos(2 * self.slowest_answer_ns) < deadline
    }

    /// Revises the window for a new prediction when an edge of its span moves by more than
    /// [`VisitorConfig::revise_threshold_ns`] and more than the prediction's σ. Returns whether a
    /// revision (next epoch) is sent. Once committed, only a switch-on earlier than the
    /// committed one takes a new epoch; other moves are [reshapes](Self::reshape) (returning
    /// whether one is sent).
    pub fn revise(&mut self, prediction: &Prediction, now: CommonTime) -> Result<bool> {
        self.handle_timeout(now);
        if !self.phase.is_live() {
            return Ok(false);
        }
        let step = ScheduleStep { epoch: self.window.epoch + 1, ..self.window.step() };
        let next = match window_for(&self.config, step, self.window.spot.clone(), prediction, now) {
            // Its deadline already passed: no revision can commit; the committed window can
            // still be reshaped.
            Err(NegotiationError::TooLate { .. }) if self.phase == Phase::Committed => {
                return self.reshape(prediction, Edges::BOTH, now);
            }
            next => next?,
        };
        let (old, new) = (Span::of(&self.window), Span::of(&next));
        let moved_ns = old.start.nanos_since(new.start).abs().max(old.end.nanos_since(new.end).abs());
        let noise_ns = prediction.entry_sigma_ns.max(prediction.exit_sigma_ns);
        if moved_ns <= self.config.revise_threshold_ns.max(noise_ns) {
            return Ok(false);
        }
        // A revision releases the committed window on both sides until its new epoch commits,
        // which under loss may not happen by the deadline: the pass is then lost. A committed
        // window that need not switch on earlier than it was committed is reshaped instead, in
        // one round trip, the committed window holding meanwhile. So is one whose new switch-on
        // has come so close that its own commit deadline leaves no room for the two answers a
        // revision takes: released and lapsed, it would lose the pass the committed window may
        // still catch (a switch-on moved 3.2 s earlier, to 0.34 s ahead, its deadline 37 ms
        // away: scenarios/README.md, "A revision that cannot commit").
        if self.phase == Phase::Committed
            && (next.on_time >= self.committed_on_time || !self.commits_by(next.commit_deadline, now))
        {
            return self.reshape(prediction, Edges::BOTH, now);
        }
        let previous = self.window.step();
        self.prediction = *prediction;
        self.clock_uncertainty_ns = prediction.clock_uncertainty_ns;
        self.window = next.clone();
        self.phase = Phase::Proposed;
        self.events.push_back(VisitorEvent::Revised { previous, window: next.clone() });
        self.enter_epoch(ScheduleRequest::Revise(next), now);
        Ok(true)
    }

    /// Moves the committed window's edges to where `prediction` now puts them (k·σ, the guard
    /// and the clock outside the entry and exit), without a new commit: late in the approach,
    /// and while the visitor is inside, the edges are a short horizon away and far better known
    /// than when the window was committed. The switch-on moves either way but never earlier
    /// than it was committed (the window stays within what both sides committed), the
    /// switch-off either way; an edge is moved only while it, and where it goes, is further
    /// ahead than a retransmission interval and than the slowest answer seen, so that both
    /// sides hold the move before it fires. One round trip: the owner moves its own trigger when it accepts, this
    /// side when it hears so ([`VisitorEvent::Committed`] with the reshaped window); a refused
    /// move leaves the window as it was. Moves within the reshape threshold are not sent.
    /// Returns whether one is sent.
    ///
    /// Were the acceptance lost on every retry, the two sides would switch at the two instants:
    /// apart by the move at most, each within its own armed window.
    pub fn reshape(&mut self, prediction: &Prediction, edges: Edges, now: CommonTime) -> Result<bool> {
        self.handle_timeout(now);
        // One reshape at a time: the owner applies them in order, and the next is drawn from
        // what it holds once it has answered.
        if self.phase != Phase::Committed || self.reshaping.is_some() {
            return Ok(false);
        }
        check_prediction(prediction)?;
        let margin = |sigma_ns| {
            sigmas_ns(&self.config, sigma_ns)
                .saturating_add(self.config.guard_ns)
                .saturating_add(prediction.clock_uncertainty_ns)
        };
        // The answer must be back before the edge, or the two sides would switch it apart.
        let answer_ns = self.config.retransmit_interval_ns.max(self.slowest_answer_ns);
        let ahead = |t: CommonTime| now.saturating_add_nanos(answer_ns) < t;
        let current = &self.window;
        // Bounded by the committed switch-on, not by the last reshape's: each reshape follows
        // the newest prediction, earlier or later, so that the edge is not the latest of many
        // noisy predictions (the far tail of their spread) but the current one.
        let earliest_on = self.committed_on_time.max(now.saturating_add_nanos(answer_ns + 1));
        let on_time = if edges.on && ahead(current.on_time) {
            earliest_on.max(prediction.entry_time - margin(prediction.entry_sigma_ns))
        } else {
            current.on_time
        };
        let off_time = if edges.off && ahead(current.off_time) {
            prediction.exit_time + margin(prediction.exit_sigma_ns)
        } else {
            current.off_time
        };
        let moved_ns =
            on_time.nanos_since(current.on_time).abs().max(off_time.nanos_since(current.off_time).abs());
        if moved_ns <= self.config.reshape_threshold_ns || off_time <= on_time || !ahead(off_time) {
            return Ok(false);
        }
        let reshaped = Window { epoch: current.epoch + 1, on_time, off_time, ..current.clone() };
        self.reshaping = Some(reshaped.clone());
        self.send(ScheduleRequest::Revise(reshaped), now);
        Ok(true)
    }

    /// Abandons the schedule and tells the owner (retried until acknowledged or the span ends).
    pub fn abort(&mut self, reason: AbortReason, now: CommonTime) {
        self.handle_timeout(now);
        if self.phase.is_live() {
            // The owner may have taken a reshape already: abort the epoch it holds.
            let step = self.reshaping.as_ref().unwrap_or(&self.window).step();
            self.end(
                Phase::Aborted(reason.clone()),
                VisitorEvent::Aborted { step: step.clone(), reason: reason.clone() },
            );
            self.send(ScheduleRequest::Abort { step, reason }, now);
        }
    }

    /// The owner's liveliness token went away: the schedule is over, with nobody to tell.
    pub fn handle_peer_lost(&mut self, now: CommonTime) {
        self.handle_timeout(now);
        if self.phase.is_live() {
            let (step, reason) = (self.window.step(), AbortReason::PeerLost);
            self.end(Phase::Aborted(reason.clone()), VisitorEvent::Aborted { step, reason });
        }
    }

    /// A new bound on the visitor's clock error, ns. Beyond what the guard leaves for the clock
    /// the triggers could land outside the span, so the schedule is aborted (before or after
    /// the commit).
    pub fn handle_clock_uncertainty(&mut self, uncertainty_ns: i64, now: CommonTime) {
        self.clock_uncertainty_ns = uncertainty_ns;
        if self.phase.is_live() && !self.clock_within_guard() {
            self.abort(AbortReason::ClockUncertain, now);
        }
    }

    /// Takes the owner's `reply` to `request`, which must be the request as this visitor sent
    /// it (Zenoh pairs them per query). Duplicate, late and stale replies are ignored.
    pub fn handle_reply(&mut self, request: &ScheduleRequest, reply: &ScheduleReply, now: CommonTime) {
        self.handle_timeout(now);
        if self.outgoing.as_ref() == Some(request) {
            self.slowest_answer_ns = self.slowest_answer_ns.max(now.nanos_since(self.sent_at));
        }
        if self.handle_reshape_reply(request, reply) {
            return;
        }
        let current = self.window.step();
        let answered = request.step();
        let reply_step = match reply {
            ScheduleReply::Accepted(step)
            | ScheduleReply::Rejected { step, .. }
            | ScheduleReply::Pending { step, .. } => step.clone(),
            ScheduleReply::Counter(w) => w.step(),
            _ => return,
        };
        if answered != current || reply_step != current {
            return;
        }
        let proposal = matches!(
            request,
            ScheduleRequest::Propose(_) | ScheduleRequest::Revise(_) | ScheduleRequest::Bid { .. }
        );
        match (request, reply, &self.phase) {
            // Undecided: ask again when the owner decides (or a retransmission interval on, if
            // that time has come already: the owner's decision is on its way).
            (_, ScheduleReply::Pending { decide_at, .. }, Phase::Proposed) if proposal => {
                let retry = (*decide_at).max(now + self.config.retransmit_interval_ns);
                self.timers.set(Timer::Retransmit, retry);
                // The decision's answer is timed from the retry: the wait is not the link's.
                self.sent_at = retry;
                let heard = Some((self.window.epoch, *decide_at));
                if self.pending_reported != heard {
                    self.pending_reported = heard;
                    let event = VisitorEvent::Pending { window: self.window.clone(), decide_at: *decide_at };
                    self.events.push_back(event);
                }
            }
            (_, ScheduleReply::Accepted(_), Phase::Proposed) if proposal => {
                self.events.push_back(VisitorEvent::Accepted(self.window.clone()));
                self.commit(now);
            }
            (_, ScheduleReply::Counter(w), Phase::Proposed) if proposal => {
                if self.acceptable_counter(w, now) {
                    self.window = w.clone();
                    self.timers.set(Timer::WindowEnd, Span::of(w).end);
                    self.events.push_back(VisitorEvent::Countered(w.clone()));
                    self.commit(now);
                } else {
                    self.abort(AbortReason::SpotMissed, now);
                }
            }
            (ScheduleRequest::Commit(_), ScheduleReply::Accepted(_), Phase::Accepted) => {
                self.phase = Phase::Committed;
                self.committed_on_time = self.window.on_time;
                self.stop_sending();
                self.timers.clear(Timer::CommitDeadline);
                self.events.push_back(VisitorEvent::Committed(self.window.clone()));
            }
            (_, ScheduleReply::Rejected { reason, .. }, Phase::Proposed | Phase::Accepted) => {
                let event = VisitorEvent::Rejected { step: current, reason: reason.clone() };
                self.end(Phase::Rejected(reason.clone()), event);
            }
            // Whatever the answer, the owner holds nothing for this schedule any more.
            (ScheduleRequest::Abort { .. }, _, Phase::Aborted(_)) => self.stop_sending(),
            _ => {}
        }
    }

    /// The owner's answer to the pending reshape, if `request` is that reshape; `false` for
    /// any other request.
    fn handle_reshape_reply(&mut self, request: &ScheduleRequest, reply: &ScheduleReply) -> bool {
        let (Some(pending), ScheduleRequest::Revise(sent)) = (&self.reshaping, request) else {
            return false;
        };
        if sent != pending {
            return false;
        }
        let step = pending.step();
        match reply {
            ScheduleReply::Accepted(accepted) if *accepted == step && self.phase == Phase::Committed => {
                self.window = pending.clone();
                self.timers.set(Timer::WindowEnd, Span::of(&self.window).end);
                self.events.push_back(VisitorEvent::Committed(self.window.clone()));
            }
            // Refused: the window stands as committed.
            _ => {}
        }
        self.reshaping = None;
        self.stop_sending();
        true
    }

    /// Fires due timers: retransmission, the commit deadline, the end of the span.
    pub fn handle_timeout(&mut self, now: CommonTime) {
        if self.timers.is_due(Timer::WindowEnd, now) {
            self.timers = TimerTable::default();
            self.outgoing = None;
            if self.phase == Phase::Committed {
                self.phase = Phase::Finished;
            }
            return;
        }
        if self.timers.is_due(Timer::CommitDeadline, now) {
            self.timers.clear(Timer::CommitDeadline);
            self.abort(AbortReason::CommitUnconfirmed, now);
        }
        if self.timers.is_due(Timer::Retransmit, now) {
            self.send_due = true;
            self.timers.set(Timer::Retransmit, now + self.config.retransmit_interval_ns);
        }
    }

    /// When [`Visitor::handle_timeout`] must next be called. Call after every input.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        self.timers.next()
    }

    /// The request to send now, if any. Timers due at `now` are handled first, so a commit is
    /// never sent after its deadline whatever order the driver calls in.
    #[must_use]
    pub fn poll_transmit(&mut self, now: CommonTime) -> Option<Transmit> {
        self.handle_timeout(now);
        if !std::mem::take(&mut self.send_due) {
            return None;
        }
        let request = self.outgoing.clone()?;
        Some(Transmit { owner: self.window.spot.owner.clone(), request })
    }

    /// The next thing the driver must act on. Call until `None` after every input.
    #[must_use]
    pub fn poll_event(&mut self) -> Option<VisitorEvent> {
        self.events.pop_front()
    }

    fn enter_epoch(&mut self, request: ScheduleRequest, now: CommonTime) {
        self.timers.set(Timer::CommitDeadline, self.window.commit_deadline);
        self.timers.set(Timer::WindowEnd, Span::of(&self.window).end);
        self.send(request, now);
    }

    fn commit(&mut self, now: CommonTime) {
        self.phase = Phase::Accepted;
        if self.clock_within_guard() {
            self.send(ScheduleRequest::Commit(self.window.step()), now);
        } else {
            self.abort(AbortReason::ClockUncertain, now);
        }
    }

    /// The clock may use the part of the window's guard the fixed guard and the trigger's
    /// tolerance do not.
    fn clock_within_guard(&self) -> bool {
        let kept_ns = self.config.guard_ns + self.config.trigger_tolerance_ns;
        self.clock_uncertainty_ns <= self.window.guard_ns - kept_ns
    }

    /// A counter is taken when it is well formed, still committable, no less guarded than asked,
    /// and still overlaps the predicted stay: partial coverage beats none.
    fn acceptable_counter(&self, counter: &Window, now: CommonTime) -> bool {
        is_well_formed(counter)
            && counter.spot == self.window.spot
            && now < counter.commit_deadline
            && counter.guard_ns >= self.window.guard_ns
            && counter.on_time < self.prediction.exit_time
            && self.prediction.entry_time < counter.off_time
    }

    fn send(&mut self, request: ScheduleRequest, now: CommonTime) {
        self.outgoing = Some(request);
        self.sent_at = now;
        self.send_due = true;
        self.timers.set(Timer::Retransmit, now + self.config.retransmit_interval_ns);
    }

    fn stop_sending(&mut self) {
        self.outgoing = None;
        self.send_due = false;
        self.timers.clear(Timer::Retransmit);
    }

    fn end(&mut self, phase: Phase, event: VisitorEvent) {
        self.phase = phase;
        self.reshaping = None;
        self.stop_sending();
        self.timers.clear(Timer::CommitDeadline);
        self.events.push_back(event);
    }
}

/// k·σ, ns, rounded up.
fn sigmas_ns(config: &VisitorConfig, sigma_ns: i64) -> i64 {
    (config.window_sigmas * sigma_ns as f64).ceil() as i64
}

/// A prediction a window can be drawn from: exit after entry, no negative σ.
fn check_prediction(prediction: &Prediction) -> Result<()> {
    if prediction.exit_time <= prediction.entry_time {
        return Err(NegotiationError::InvalidPrediction("exit is not after entry"));
    }
    if prediction.entry_sigma_ns < 0 || prediction.exit_sigma_ns < 0 || prediction.clock_uncertainty_ns < 0 {
        return Err(NegotiationError::InvalidPrediction("negative σ or clock uncertainty"));
    }
    Ok(())
}

/// Where a window that `prediction` calls for switches on and off: [entry − k·σ_entry − guard −
/// clock, exit + k·σ_exit + guard + clock], its guard the fixed guard, the clock uncertainty and
/// the trigger's tolerance, and the commit deadline `commit_lead_ns` before switch-on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WindowEdges {
    pub on_time: CommonTime,
    pub off_time: CommonTime,
    /// ns.
    pub guard_ns: i64,
    pub commit_deadline: CommonTime,
}

impl WindowEdges {
    pub(crate) fn of(
        config: &VisitorConfig,
        prediction: &Prediction,
        now: CommonTime,
    ) -> Result<WindowEdges> {
        check_prediction(prediction)?;
        let margin_ns = config.guard_ns.saturating_add(prediction.clock_uncertainty_ns);
        let guard_ns = margin_ns.saturating_add(config.trigger_tolerance_ns);
        if guard_ns > MAX_GUARD_NS {
            return Err(NegotiationError::GuardTooLarge { guard_ns });
        }
        let sigma_ns = prediction.entry_sigma_ns.max(prediction.exit_sigma_ns);
        if sigmas_ns(config, sigma_ns) > MAX_GUARD_NS {
            return Err(NegotiationError::TooUnsure { sigma_ns });
        }
        let on_time =
            prediction.entry_time - sigmas_ns(config, prediction.entry_sigma_ns).saturating_add(margin_ns);
        let off_time =
            prediction.exit_time + sigmas_ns(config, prediction.exit_sigma_ns).saturating_add(margin_ns);
        let commit_deadline = on_time - config.commit_lead_ns;
        if commit_deadline <= now {
            return Err(NegotiationError::TooLate { deadline: commit_deadline });
        }
        Ok(WindowEdges { on_time, off_time, guard_ns, commit_deadline })
    }
}

/// The window of `step` that `prediction` calls for ([`WindowEdges`]).
fn window_for(
    config: &VisitorConfig,
    step: ScheduleStep,
    spot: SpotRef,
    prediction: &Prediction,
    now: CommonTime,
) -> Result<Window> {
    let edges = WindowEdges::of(config, prediction, now)?;
    Ok(Window {
        schedule: step.schedule,
        visitor: step.visitor,
        spot,
        epoch: step.epoch,
        on_time: edges.on_time,
        off_time: edges.off_time,
        guard_ns: edges.guard_ns,
        commit_deadline: edges.commit_deadline,
    })
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::ScheduleReply::{Accepted, Counter, Rejected};
    use ultraspot_protocol::ScheduleRequest::{Abort, Commit, Propose, Revise};

    use super::*;
    use crate::negotiation::harness::{at_ms, ms, prediction, schedule, spot_ref, uav};

    /// The settings these tests are written for: k = 3, a 10 ms guard, a 5 ms trigger tolerance
    /// and a 500 ms commit lead,
    /// so that a stay over [3 s, 4 s] with the harness's 10 ms σ and 100 ns clock bound is
    /// proposed as [2 960 ms − 100 ns, 4 040 ms + 100 ns], to commit by 2 460 ms − 100 ns.
    fn config() -> VisitorConfig {
        VisitorConfig {
            window_sigmas: 3.0,
            guard_ns: ms(10),
            trigger_tolerance_ns: ms(5),
            commit_lead_ns: ms(500),
            ..VisitorConfig::default()
        }
    }

    /// A visitor that proposed at t = 0 for a stay over [3 s, 4 s].
    fn visitor() -> Visitor {
        Visitor::propose(
            schedule("s"),
            uav("v"),
            spot_ref(),
            &prediction(3_000, 4_000),
            None,
            config(),
            at_ms(0),
        )
        .expect("valid prediction")
    }

    #[track_caller]
    fn sent(v: &mut Visitor, now_ms: i64) -> ScheduleRequest {
        v.poll_transmit(at_ms(now_ms)).expect("a request to send").request
    }

    #[track_caller]
    fn sent_nothing(v: &mut Visitor, now_ms: i64) {
        assert_eq!(v.poll_transmit(at_ms(now_ms)), None);
    }

    /// Sends what is due and answers it with `answer(request)`.
    #[track_caller]
    fn exchange(
        v: &mut Visitor,
        now_ms: i64,
        answer: impl Fn(&ScheduleRequest) -> ScheduleReply,
    ) -> ScheduleRequest {
        let request = sent(v, now_ms);
        v.handle_reply(&request, &answer(&request), at_ms(now_ms));
        request
    }

    fn accept(request: &ScheduleRequest) -> ScheduleReply {
        Accepted(step_of(request))
    }

    fn events(v: &mut Visitor) -> Vec<VisitorEvent> {
        std::iter::from_fn(|| v.poll_event()).collect()
    }

    /// A visitor whose window [2 960 ms − 100 ns, 4 040 ms + 100 ns] is committed.
    fn committed() -> Visitor {
        let mut v = visitor();
        exchange(&mut v, 0, accept);
        exchange(&mut v, 0, accept);
        assert_eq!(v.phase(), &Phase::Committed);
        let _ = events(&mut v);
        v
    }

    #[test]
    fn a_pending_bid_is_reported_once_and_asked_again_at_the_owners_decision() {
        let value = Some(PassValue { expected_bits: 1e9 });
        let mut v = Visitor::propose(
            schedule("s"),
            uav("v"),
            spot_ref(),
            &prediction(3_000, 4_000),
            value,
            config(),
            at_ms(0),
        )
        .expect("valid prediction");
        let bid = sent(&mut v, 0);
        assert!(matches!(bid, ScheduleRequest::Bid { .. }), "{bid:?}");
        let window = v.window().clone();
        let pending = ScheduleReply::Pending { step: window.step(), decide_at: at_ms(1_500) };
        v.handle_reply(&bid, &pending, at_ms(10));
        assert_eq!(
            events(&mut v),
            [VisitorEvent::Pending { window: window.clone(), decide_at: at_ms(1_500) }]
        );
        // The answer to a retransmission says the same: nothing new to report.
        v.handle_reply(&bid, &pending, at_ms(20));
        assert_eq!(events(&mut v), []);
        sent_nothing(&mut v, 1_000);
        assert_eq!(sent(&mut v, 1_500), bid, "asked again at the decision, not every retransmit interval");
        v.handle_reply(&bid, &Accepted(window.step()), at_ms(1_510));
        assert_eq!(events(&mut v), [VisitorEvent::Accepted(window)]);
        assert_eq!(v.phase(), &Phase::Accepted);
    }

    #[test]
    fn a_committed_window_is_reshaped_unless_it_must_switch_on_earlier_than_committed() {
        // The stay moves 240 ms later: the committed window is reshaped (still committed, and
        // held until the owner has the new edges), so a lost answer cannot cost the pass.
        let mut v = committed();
        assert_eq!(v.revise(&prediction(3_240, 4_240), at_ms(1_000)), Ok(true));
        let Revise(reshaped) = sent(&mut v, 1_000) else { panic!("a reshape is sent as a revise") };
        assert_eq!(reshaped.on_time, at_ms(3_240 - 30 - 10) - 100);
        assert_eq!((v.phase(), v.window().epoch), (&Phase::Committed, 1));
        assert_eq!(events(&mut v), []);
        v.handle_reply(&Revise(reshaped.clone()), &Accepted(reshaped.step()), at_ms(1_010));
        assert_eq!(events(&mut v), [VisitorEvent::Committed(reshaped)]);
        // Had it to switch on 200 ms before the committed switch-on, only a new epoch could.
        let mut v = committed();
        assert_eq!(v.revise(&prediction(2_800, 3_800), at_ms(1_000)), Ok(true));
        let Revise(revised) = sent(&mut v, 1_000) else { panic!("a revision") };
        assert_eq!((revised.epoch, v.phase()), (2, &Phase::Proposed));
        assert!(matches!(events(&mut v).as_slice(), [VisitorEvent::Revised { .. }]));
    }

    #[test]
    fn a_revision_is_only_started_when_two_of_the_slowest_answers_fit_before_the_deadline() {
        let mut v = visitor();
        assert!(!v.can_revise(at_ms(0)), "the proposal awaits its answer");
        // Each answer takes 400 ms (the proposal's after a retransmission at 100 ms)...
        let propose = sent(&mut v, 0);
        sent(&mut v, 100);
        v.handle_reply(&propose, &accept(&propose), at_ms(400));
        assert!(!v.can_revise(at_ms(400)), "the commit awaits its answer");
        let commit = sent(&mut v, 400);
        v.handle_reply(&commit, &accept(&commit), at_ms(800));
        assert_eq!(v.phase(), &Phase::Committed);
        // ... so a revision and its commit need 800 ms before the deadline at 2 460 ms.
        assert!(v.can_revise(at_ms(1_600)));
        assert!(!v.can_revise(at_ms(1_700)));
        // A reshape is still on: one round trip, the committed window kept meanwhile.
        let closer = Prediction { entry_sigma_ns: ms(2), ..prediction(3_000, 4_000) };
        assert_eq!(v.reshape(&closer, Edges::BOTH, at_ms(1_700)), Ok(true));
        assert!(!v.can_revise(at_ms(1_000)), "one request at a time");
    }

    #[test]
    fn a_switch_on_moved_too_close_to_commit_a_revision_keeps_the_committed_window() {
        // Answers take 400 ms: committed at 800 ms, the window [2 960 ms, 4 040 ms] could still
        // be revised at 1 600 ms (its deadline, 2 460 ms, is 860 ms away). But a stay moved to
        // [2 450 ms, 3 450 ms] switches on at 2 410 ms, to commit by 1 910 ms, less than two
        // answers away: a revision would release the committed window and lapse. The committed
        // window holds; its switch-off follows the estimate. The same when the new deadline has
        // passed already (a stay moved to [1 950 ms, 2 950 ms], to commit by 1 410 ms).
        for (entry_ms, exit_ms) in [(2_450, 3_450), (1_950, 2_950)] {
            let mut v = visitor();
            let propose = sent(&mut v, 0);
            v.handle_reply(&propose, &accept(&propose), at_ms(400));
            let commit = sent(&mut v, 400);
            v.handle_reply(&commit, &accept(&commit), at_ms(800));
            let _ = events(&mut v);
            let committed_on = v.window().on_time;
            assert!(v.can_revise(at_ms(1_600)));
            assert_eq!(v.revise(&prediction(entry_ms, exit_ms), at_ms(1_600)), Ok(true), "{entry_ms} ms");
            let Revise(reshaped) = sent(&mut v, 1_600) else { panic!("a reshape is sent as a revise") };
            assert_eq!(reshaped.on_time, committed_on, "{reshaped:?}");
            assert_eq!(reshaped.off_time, at_ms(exit_ms + 30 + 10) + 100);
            assert_eq!((v.phase(), v.window().epoch), (&Phase::Committed, 1));
            assert_eq!(events(&mut v), [], "no revision, nothing released");
        }
    }

    #[test]
    fn a_committed_window_is_reshaped_in_one_round_trip_without_a_new_commit() {
        let mut v = committed();
        let on = v.window().on_time;
        // At 3 100 ms the window is on: the estimate puts the exit at 3 900 ms, σ 5 ms. Only
        // the end moves: to 3 900 + 3·5 + 10 ms + 100 ns.
        let closer = Prediction { exit_sigma_ns: ms(5), ..prediction(3_000, 3_900) };
        assert_eq!(v.reshape(&closer, Edges::BOTH, at_ms(3_100)), Ok(true));
        let request = sent(&mut v, 3_100);
        let Revise(reshaped) = request.clone() else { panic!("a revision: {request:?}") };
        assert_eq!((reshaped.epoch, reshaped.on_time, reshaped.off_time), (2, on, at_ms(3_925) + 100));
        assert_eq!(reshaped.commit_deadline, v.window().commit_deadline, "no new commit");
        // One at a time: nothing more is sent until the owner answers.
        let later = Prediction { exit_sigma_ns: ms(5), ..prediction(3_000, 3_800) };
        assert_eq!(v.reshape(&later, Edges::BOTH, at_ms(3_110)), Ok(false));
        v.handle_reply(&request, &accept(&request), at_ms(3_120));
        assert_eq!(v.window(), &reshaped);
        assert_eq!(events(&mut v), [VisitorEvent::Committed(reshaped.clone())], "armed again, moved");
        assert_eq!(v.phase(), &Phase::Committed);
        sent_nothing(&mut v, 3_300);
        // Refused: the window stands as it was.
        assert_eq!(v.reshape(&later, Edges::BOTH, at_ms(3_130)), Ok(true));
        let refusal =
            exchange(&mut v, 3_130, |r| Rejected { step: step_of(r), reason: RejectReason::SpotUnavailable });
        assert!(matches!(refusal, Revise(w) if w.epoch == 3));
        assert_eq!((v.window(), v.phase()), (&reshaped, &Phase::Committed));
        assert!(events(&mut v).is_empty());
    }

    #[test]
    fn a_reshape_follows_the_newest_entry_either_way_but_never_before_the_committed_switch_on() {
        let mut v = committed();
        let (on, off) = (v.window().on_time, v.window().off_time);
        let sure = |entry_ms, exit_ms| Prediction { entry_sigma_ns: ms(2), ..prediction(entry_ms, exit_ms) };
        let on_edge = Edges { on: true, off: false };
        // Before switch-on, an entry estimate 100 ms earlier than committed would widen the
        // window into time the owner may have given away: the switch-on stays, nothing is sent.
        assert_eq!(v.reshape(&sure(2_900, 4_000), on_edge, at_ms(1_000)), Ok(false));
        // 100 ms later narrows it: 3 100 − 3·2 − 10 ms − 100 ns.
        assert_eq!(v.reshape(&sure(3_100, 3_500), on_edge, at_ms(1_000)), Ok(true));
        let request = sent(&mut v, 1_000);
        let Revise(reshaped) = request.clone() else { panic!("a revision: {request:?}") };
        assert_eq!(
            (reshaped.on_time, reshaped.off_time),
            (at_ms(3_084) - 100, off),
            "the exit is not trusted yet"
        );
        v.handle_reply(&request, &accept(&request), at_ms(1_010));
        // The next estimate is back at 3 000 ms: the switch-on follows it, to 2 984 ms, rather
        // than stay at the latest of the estimates seen.
        assert_eq!(v.reshape(&sure(3_000, 3_500), on_edge, at_ms(1_100)), Ok(true));
        let Revise(back) = sent(&mut v, 1_100) else { panic!("a revision") };
        assert_eq!(back.on_time, at_ms(2_984) - 100);
        assert!(back.on_time > on, "still within the committed window");
    }

    #[test]
    fn each_edge_is_k_sigma_plus_the_guard_plus_the_clock_out_and_the_guard_is_the_rest() {
        // σ 10 ms at entry, 20 ms at exit, clock 100 ns, k = 3, guard 10 ms:
        // on = 3000 − 30 − 10 ms − 100 ns, off = 4000 + 60 + 10 ms + 100 ns.
        let mut p = prediction(3_000, 4_000);
        p.exit_sigma_ns = ms(20);
        let v = Visitor::propose(schedule("s"), uav("v"), spot_ref(), &p, None, config(), at_ms(0))
            .expect("valid prediction");
        let w = v.window();
        assert_eq!((w.on_time, w.off_time), (at_ms(2_960) - 100, at_ms(4_070) + 100));
        assert_eq!(
            (w.guard_ns, w.commit_deadline),
            (ms(15) + 100, at_ms(2_460) - 100),
            "guard: 10 + 5 ms + clock"
        );
        // k = 1 and no guard: the window is the prediction ± σ (and the clock).
        let tight = VisitorConfig { window_sigmas: 1.0, guard_ns: 0, ..config() };
        let v = Visitor::propose(schedule("s"), uav("v"), spot_ref(), &p, None, tight, at_ms(0)).unwrap();
        assert_eq!((v.window().on_time, v.window().off_time), (at_ms(2_990) - 100, at_ms(4_020) + 100));
    }

    #[test]
    fn refuses_predictions_it_cannot_build_a_window_for() {
        let propose = |p: &Prediction, now_ms| {
            Visitor::propose(schedule("s"), uav("v"), spot_ref(), p, None, config(), at_ms(now_ms)).err()
        };
        let backwards = prediction(4_000, 3_000);
        assert!(matches!(propose(&backwards, 0), Some(NegotiationError::InvalidPrediction(_))));
        // The commit deadline is 500 ms before the widened on edge, 2 960 ms − 100 ns.
        assert_eq!(
            propose(&prediction(3_000, 4_000), 2_460),
            Some(NegotiationError::TooLate { deadline: at_ms(2_460) - 100 })
        );
        let vague = Prediction { entry_sigma_ns: MAX_GUARD_NS, ..prediction(3_000, 4_000) };
        assert!(matches!(propose(&vague, 0), Some(NegotiationError::TooUnsure { .. })));
    }

    #[test]
    fn retransmits_until_answered_then_commits() {
        let mut v = visitor();
        let propose = sent(&mut v, 0);
        sent_nothing(&mut v, 99);
        assert_eq!(v.poll_timeout(), Some(at_ms(100)));
        assert_eq!(sent(&mut v, 100), propose);
        v.handle_reply(&propose, &accept(&propose), at_ms(150));
        let commit = sent(&mut v, 150);
        assert_eq!(commit, Commit(v.window().step()));
        v.handle_reply(&commit, &accept(&commit), at_ms(160));
        assert_eq!(v.phase(), &Phase::Committed);
        sent_nothing(&mut v, 1_000);
        assert!(matches!(events(&mut v).as_slice(), [VisitorEvent::Accepted(_), VisitorEvent::Committed(_)]));
    }

    #[test]
    fn duplicate_and_late_replies_are_ignored() {
        let mut v = visitor();
        let propose = exchange(&mut v, 0, accept);
        let commit = exchange(&mut v, 10, accept);
        events(&mut v);
        v.handle_reply(&propose, &accept(&propose), at_ms(20));
        v.handle_reply(&commit, &accept(&commit), at_ms(20));
        v.handle_reply(
            &commit,
            &Rejected { step: v.window().step(), reason: RejectReason::DeadlinePassed },
            at_ms(20),
        );
        assert_eq!(v.phase(), &Phase::Committed);
        assert_eq!(events(&mut v), []);
        sent_nothing(&mut v, 20);
    }

    #[test]
    fn replies_to_an_older_epoch_are_ignored_after_a_revision() {
        let mut v = visitor();
        let propose = sent(&mut v, 0);
        assert_eq!(v.revise(&prediction(3_100, 3_900), at_ms(10)), Ok(true));
        v.handle_reply(&propose, &accept(&propose), at_ms(20));
        assert_eq!(v.phase(), &Phase::Proposed);
        assert!(matches!(sent(&mut v, 20), Revise(w) if w.epoch == 2));
    }

    #[test]
    fn small_changes_do_not_revise() {
        // A move of 50 ms within an estimate's σ of 80 ms is noise; 100 ms is not.
        let sigma = |p: Prediction| Prediction { entry_sigma_ns: ms(80), exit_sigma_ns: ms(80), ..p };
        let mut v = Visitor::propose(
            schedule("s"),
            uav("v"),
            spot_ref(),
            &sigma(prediction(3_000, 4_000)),
            None,
            VisitorConfig::default(),
            at_ms(0),
        )
        .expect("valid prediction");
        assert_eq!(v.revise(&sigma(prediction(3_050, 4_050)), at_ms(10)), Ok(false));
        assert_eq!(v.revise(&sigma(prediction(3_100, 4_100)), at_ms(10)), Ok(true));
        let mut v = visitor();
        assert_eq!(v.revise(&prediction(3_015, 4_015), at_ms(10)), Ok(false));
        assert_eq!(v.window().epoch, 1);
    }

    #[test]
    fn a_counter_inside_the_stay_is_taken_one_outside_is_aborted() {
        let mut v = visitor();
        let counter = Window { on_time: at_ms(3_500), off_time: at_ms(4_500), ..v.window().clone() };
        exchange(&mut v, 0, |_| Counter(counter.clone()));
        assert_eq!(v.window(), &counter);
        assert_eq!(sent(&mut v, 0), Commit(counter.step()));

        let mut v = visitor();
        let missed = Window { on_time: at_ms(4_100), off_time: at_ms(4_500), ..v.window().clone() };
        exchange(&mut v, 0, |_| Counter(missed.clone()));
        assert_eq!(v.phase(), &Phase::Aborted(AbortReason::SpotMissed));
        assert!(matches!(sent(&mut v, 0), Abort { reason: AbortReason::SpotMissed, .. }));
    }

    #[test]
    fn never_commits_after_the_deadline() {
        let mut v = visitor();
        let propose = sent(&mut v, 0);
        v.handle_reply(&propose, &accept(&propose), at_ms(2_500));
        assert_eq!(v.phase(), &Phase::Aborted(AbortReason::CommitUnconfirmed));
        assert!(matches!(sent(&mut v, 2_500), Abort { reason: AbortReason::CommitUnconfirmed, .. }));
    }

    #[test]
    fn an_unconfirmed_commit_is_aborted_at_the_deadline_and_the_abort_retried() {
        let mut v = visitor();
        exchange(&mut v, 0, accept);
        assert!(matches!(sent(&mut v, 0), Commit(_)));
        v.handle_timeout(at_ms(2_500));
        let abort = sent(&mut v, 2_500);
        assert_eq!(sent(&mut v, 2_600), abort);
        v.handle_reply(
            &abort,
            &Rejected { step: v.window().step(), reason: RejectReason::UnknownSchedule },
            at_ms(2_650),
        );
        sent_nothing(&mut v, 3_000);
    }

    #[test]
    fn a_clock_beyond_the_guard_refuses_to_commit() {
        let mut v = visitor();
        let slack_ns = v.window().guard_ns - config().guard_ns - config().trigger_tolerance_ns;
        v.handle_clock_uncertainty(slack_ns + 1, at_ms(0));
        assert_eq!(v.phase(), &Phase::Aborted(AbortReason::ClockUncertain));
        assert!(matches!(sent(&mut v, 0), Abort { reason: AbortReason::ClockUncertain, .. }));
    }

    #[test]
    fn rejection_and_owner_loss_end_the_schedule() {
        let mut v = visitor();
        let reason = RejectReason::Overlap { other: schedule("t") };
        exchange(&mut v, 0, |r| Rejected { step: step_of(r), reason: reason.clone() });
        assert_eq!(v.phase(), &Phase::Rejected(reason));
        sent_nothing(&mut v, 500);

        let mut v = visitor();
        exchange(&mut v, 0, accept);
        v.handle_peer_lost(at_ms(10));
        assert_eq!(v.phase(), &Phase::Aborted(AbortReason::PeerLost));
        sent_nothing(&mut v, 500);
    }

    fn step_of(request: &ScheduleRequest) -> ScheduleStep {
        match request {
            Propose(w) | Revise(w) => w.step(),
            Commit(step) | Abort { step, .. } => step.clone(),
            other => panic!("unexpected {other:?}"),
        }
    }
}
