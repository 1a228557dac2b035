//! The visitor side: one schedule, from its first proposal to its end.

use std::collections::VecDeque;

use ultraspot_protocol::{
    AbortReason, CommonTime, Estimate, RejectReason, ScheduleId, ScheduleReply, ScheduleRequest,
    ScheduleStep, SpotRef, UavId, Window,
};

use ultraspot_protocol::messages::MAX_GUARD_NS;
use ultraspot_protocol::time::NANOS_PER_MILLI;

use super::{NegotiationError, Result, Span, is_well_formed};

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

#[derive(Debug, Clone)]
pub struct VisitorConfig {
    /// k in guard = k·max(σ_entry, σ_exit) + clock uncertainty + margin; 3σ covers 99.7 % of a
    /// Gaussian timing error.
    pub guard_sigmas: f64,
    /// Fixed part of the guard, ns: radio switching time and the trigger's own jitter.
    pub guard_margin_ns: i64,
    /// How long before switch-on the commit deadline falls, ns: time for both sides to arm.
    pub commit_lead_ns: i64,
    /// Resend interval of an unanswered request, ns. Fixed rather than backed off: the commit
    /// deadline is seconds away at most, and every request is idempotent and tiny.
    pub retransmit_interval_ns: i64,
    /// A new prediction revises the window only when an edge of its span moves by more than
    /// this, ns, and by more than the new prediction's own σ: smaller changes are noise of the
    /// estimate, not worth a new epoch and a new commit.
    pub revise_threshold_ns: i64,
}

impl Default for VisitorConfig {
    fn default() -> Self {
        Self {
            guard_sigmas: 3.0,
            guard_margin_ns: 2 * NANOS_PER_MILLI,
            commit_lead_ns: 500 * NANOS_PER_MILLI,
            retransmit_interval_ns: 100 * NANOS_PER_MILLI,
            revise_threshold_ns: 20 * NANOS_PER_MILLI,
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
    Accepted(Window),
    /// The owner offered this window instead, and the visitor took it.
    Countered(Window),
    /// Arm the visitor's trigger for this window.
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
    send_due: bool,
    timers: TimerTable,
    events: VecDeque<VisitorEvent>,
}

impl Visitor {
    /// Starts a schedule by proposing the window `prediction` calls for (epoch 1).
    pub fn propose(
        schedule: ScheduleId,
        visitor: UavId,
        spot: SpotRef,
        prediction: &Prediction,
        config: VisitorConfig,
        now: CommonTime,
    ) -> Result<Self> {
        let first = ScheduleStep { schedule, visitor, epoch: 1 };
        let window = window_for(&config, first, spot, prediction, now)?;
        let mut visitor = Self {
            config,
            phase: Phase::Proposed,
            window: window.clone(),
            prediction: *prediction,
            clock_uncertainty_ns: prediction.clock_uncertainty_ns,
            outgoing: None,
            send_due: false,
            timers: TimerTable::default(),
            events: VecDeque::new(),
        };
        visitor.enter_epoch(ScheduleRequest::Propose(window), now);
        Ok(visitor)
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// The current epoch's window (the owner's counter once taken).
    pub fn window(&self) -> &Window {
        &self.window
    }

    /// Revises the window for a new prediction when an edge of its span moves by more than
    /// [`VisitorConfig::revise_threshold_ns`] and more than the prediction's σ. Returns whether a
    /// revision (next epoch) is sent.
    pub fn revise(&mut self, prediction: &Prediction, now: CommonTime) -> Result<bool> {
        self.handle_timeout(now);
        if !self.phase.is_live() {
            return Ok(false);
        }
        let step = ScheduleStep { epoch: self.window.epoch + 1, ..self.window.step() };
        let next = window_for(&self.config, step, self.window.spot.clone(), prediction, now)?;
        let (old, new) = (Span::of(&self.window), Span::of(&next));
        let moved_ns = old.start.nanos_since(new.start).abs().max(old.end.nanos_since(new.end).abs());
        let noise_ns = prediction.entry_sigma_ns.max(prediction.exit_sigma_ns);
        if moved_ns <= self.config.revise_threshold_ns.max(noise_ns) {
            return Ok(false);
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

    /// Abandons the schedule and tells the owner (retried until acknowledged or the span ends).
    pub fn abort(&mut self, reason: AbortReason, now: CommonTime) {
        self.handle_timeout(now);
        if self.phase.is_live() {
            let step = self.window.step();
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
        let current = self.window.step();
        let answered = match request {
            ScheduleRequest::Propose(w) | ScheduleRequest::Revise(w) => w.step(),
            ScheduleRequest::Commit(step) | ScheduleRequest::Abort { step, .. } => step.clone(),
            _ => return,
        };
        let reply_step = match reply {
            ScheduleReply::Accepted(step) | ScheduleReply::Rejected { step, .. } => step.clone(),
            ScheduleReply::Counter(w) => w.step(),
            _ => return,
        };
        if answered != current || reply_step != current {
            return;
        }
        match (request, reply, &self.phase) {
            (
                ScheduleRequest::Propose(_) | ScheduleRequest::Revise(_),
                ScheduleReply::Accepted(_),
                Phase::Proposed,
            ) => {
                self.events.push_back(VisitorEvent::Accepted(self.window.clone()));
                self.commit(now);
            }
            (
                ScheduleRequest::Propose(_) | ScheduleRequest::Revise(_),
                ScheduleReply::Counter(w),
                Phase::Proposed,
            ) => {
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

    /// The clock may use the part of the guard the estimate's σ does not.
    fn clock_within_guard(&self) -> bool {
        let sigma_part = sigma_guard_ns(&self.config, &self.prediction);
        self.clock_uncertainty_ns <= self.window.guard_ns - sigma_part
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
        self.stop_sending();
        self.timers.clear(Timer::CommitDeadline);
        self.events.push_back(event);
    }
}

/// k·max(σ_entry, σ_exit), ns, rounded up.
fn sigma_guard_ns(config: &VisitorConfig, prediction: &Prediction) -> i64 {
    let sigma_ns = prediction.entry_sigma_ns.max(prediction.exit_sigma_ns);
    (config.guard_sigmas * sigma_ns as f64).ceil() as i64
}

/// The window of `step` that `prediction` calls for: on/off at the predicted entry/exit,
/// guard = k·max(σ_entry, σ_exit) + clock uncertainty + margin, and the commit deadline
/// `commit_lead_ns` before switch-on.
fn window_for(
    config: &VisitorConfig,
    step: ScheduleStep,
    spot: SpotRef,
    prediction: &Prediction,
    now: CommonTime,
) -> Result<Window> {
    if prediction.exit_time <= prediction.entry_time {
        return Err(NegotiationError::InvalidPrediction("exit is not after entry"));
    }
    if prediction.entry_sigma_ns < 0 || prediction.exit_sigma_ns < 0 || prediction.clock_uncertainty_ns < 0 {
        return Err(NegotiationError::InvalidPrediction("negative σ or clock uncertainty"));
    }
    let guard_ns = sigma_guard_ns(config, prediction)
        .saturating_add(prediction.clock_uncertainty_ns)
        .saturating_add(config.guard_margin_ns);
    if guard_ns > MAX_GUARD_NS {
        return Err(NegotiationError::GuardTooLarge { guard_ns });
    }
    let commit_deadline = prediction.entry_time - config.commit_lead_ns;
    if commit_deadline <= now {
        return Err(NegotiationError::TooLate { deadline: commit_deadline });
    }
    Ok(Window {
        schedule: step.schedule,
        visitor: step.visitor,
        spot,
        epoch: step.epoch,
        on_time: prediction.entry_time,
        off_time: prediction.exit_time,
        guard_ns,
        commit_deadline,
    })
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::ScheduleReply::{Accepted, Counter, Rejected};
    use ultraspot_protocol::ScheduleRequest::{Abort, Commit, Propose, Revise};

    use super::*;
    use crate::negotiation::harness::{at_ms, ms, prediction, schedule, spot_ref, uav};

    /// A visitor that proposed at t = 0 for a stay over [3 s, 4 s].
    fn visitor() -> Visitor {
        Visitor::propose(
            schedule("s"),
            uav("v"),
            spot_ref(),
            &prediction(3_000, 4_000),
            VisitorConfig::default(),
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

    #[test]
    fn guard_is_k_sigma_plus_clock_uncertainty_plus_margin() {
        let mut p = prediction(3_000, 4_000);
        p.exit_sigma_ns = ms(20);
        let v = Visitor::propose(schedule("s"), uav("v"), spot_ref(), &p, VisitorConfig::default(), at_ms(0))
            .expect("valid prediction");
        let w = v.window();
        assert_eq!(w.guard_ns, 3 * ms(20) + 100 + ms(2));
        assert_eq!((w.on_time, w.off_time, w.commit_deadline), (at_ms(3_000), at_ms(4_000), at_ms(2_500)));
    }

    #[test]
    fn refuses_predictions_it_cannot_build_a_window_for() {
        let propose = |p: &Prediction, now_ms| {
            Visitor::propose(schedule("s"), uav("v"), spot_ref(), p, VisitorConfig::default(), at_ms(now_ms))
                .err()
        };
        let backwards = prediction(4_000, 3_000);
        assert!(matches!(propose(&backwards, 0), Some(NegotiationError::InvalidPrediction(_))));
        assert_eq!(
            propose(&prediction(3_000, 4_000), 2_500),
            Some(NegotiationError::TooLate { deadline: at_ms(2_500) })
        );
        let vague = Prediction { entry_sigma_ns: MAX_GUARD_NS, ..prediction(3_000, 4_000) };
        assert!(matches!(propose(&vague, 0), Some(NegotiationError::GuardTooLarge { .. })));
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
        let slack_ns = v.window().guard_ns - 3 * ms(10);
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
