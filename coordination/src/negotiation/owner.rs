//! The owner side: one schedule table for all the beams (spots) of one UAV.
//!
//! Visitors choose schedule ids, so the table is bounded by the owner, not by them: at most
//! [`OwnerConfig::max_schedules_per_visitor`] schedules of one visitor and
//! [`OwnerConfig::max_schedules`] in all; a new schedule beyond either is refused as
//! [`RejectReason::TooManySchedules`] and not kept. A window no spot on offer covers (unknown
//! spot, outside its validity, malformed) is refused and, for a new schedule, not kept either;
//! every kept schedule is forgotten once its window (with its guard) is over, so nothing a
//! visitor sends holds an entry past the validity of the owner's spots and a guard.
//!
//! Cost per request, with n the schedules on the table (at most `max_schedules`): O(n) to
//! expire, O(n) to find a conflict, O(n + k log k) to find a counter-offer past the k windows
//! held on the spot.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use ultraspot_protocol::{
    AbortReason, CommonTime, PassValue, RejectReason, ScheduleId, ScheduleReply, ScheduleRequest,
    ScheduleStep, SpotAnnouncement, SpotRef, UavId, Window,
};

use super::{NegotiationError, Result, Span, is_well_formed};
use crate::allocation::{self, AllocationConfig, Candidate, Ledger, Policy};

/// What the owner does with a window whose span overlaps another visitor's on the same spot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OverlapPolicy {
    /// Refuse with [`RejectReason::Overlap`] naming the schedule in the way. The default: the
    /// visitor's estimate, not the owner, knows when the visitor is inside the spot.
    #[default]
    Reject,
    /// Offer the earliest window of the same length and guard after the conflicts (same commit
    /// deadline), or refuse when none fits in the spot's validity.
    Counter,
}

/// How the owner answers, and how much of what visitors send it keeps.
#[derive(Debug, Clone)]
pub struct OwnerConfig {
    pub on_overlap: OverlapPolicy,
    /// Most schedules kept for one visitor: reserved, committed, or refused and not yet
    /// forgotten. Default 8. A visitor negotiates a spot only once its entry is within its
    /// negotiation horizon (20 s), one schedule per pass, so it has a few of one owner's spots
    /// at a time; an ended schedule stays until its window is over, and one is reopened under
    /// a new id after the owner was lost and came back. 8 is twice what that needs; more from
    /// one visitor is a broken or hostile one, and it must not crowd out the others.
    pub max_schedules_per_visitor: u32,
    /// Most schedules kept in total, all visitors together. Default 256: 32 visitors at the
    /// per-visitor cap, far more than can be near one owner within a negotiation horizon (a
    /// beam serves one visitor at a time), while every request's walk over the table stays a
    /// few microseconds.
    pub max_schedules: u32,
    /// Who gets the beam when windows contend: the first to ask, or the most data
    /// ([`crate::allocation`]).
    pub allocation: AllocationConfig,
}

impl Default for OwnerConfig {
    fn default() -> Self {
        Self {
            on_overlap: OverlapPolicy::default(),
            max_schedules_per_visitor: 8,
            max_schedules: 256,
            allocation: AllocationConfig::default(),
        }
    }
}

/// What the driver must act on, drained by [`Owner::poll_event`].
#[derive(Debug, Clone, PartialEq)]
pub enum OwnerEvent {
    /// The owner holds this proposal undecided until `decide_at`, when its allocation weighs
    /// it against the others on the spot: for the flight log; nothing to arm.
    Pending { window: Window, decide_at: CommonTime },
    /// The owner holds its beam for this window (accepted, or countered) until the commit
    /// deadline: the allocation's decision, for the flight log; nothing to arm yet.
    Reserved(Window),
    /// The visitor committed: arm the owner's trigger for this window.
    Committed(Window),
    /// The window no longer holds the beam: cancel any trigger armed for `step`.
    Released { step: ScheduleStep, cause: ReleaseCause },
}

pub use ultraspot_protocol::ReleaseCause;

/// Visitors choose schedule ids, so an id is only unique together with its visitor.
type ScheduleKey = (UavId, ScheduleId);

/// The owner's record of the latest epoch it saw of one schedule.
#[derive(Debug)]
struct Entry {
    epoch: u32,
    /// The proposal or revision that opened `epoch`, to recognise its retries.
    request: Window,
    state: EpochState,
    /// What the visitor's bid says the pass is worth, bits, capped by what the window could
    /// carry; 0 for a proposal that came without a bid.
    value_bits: f64,
    /// After this, no request about the schedule can matter any more: the entry is dropped.
    forget_at: CommonTime,
}

#[derive(Debug)]
enum EpochState {
    /// Admitted and undecided: the beam is allocated among the proposals on the spot at
    /// `decide_at` ([`Policy::Value`]).
    Pending {
        decide_at: CommonTime,
    },
    /// Accepted (or countered) and holding the beam until the commit deadline.
    Reserved(Window),
    Committed(Window),
    /// Holds nothing; every later request for this epoch is refused for this reason.
    Closed(RejectReason),
}

impl Entry {
    fn held(&self) -> Option<&Window> {
        match &self.state {
            EpochState::Reserved(w) | EpochState::Committed(w) => Some(w),
            EpochState::Pending { .. } | EpochState::Closed(_) => None,
        }
    }

    /// Whether the epoch holds the beam or waits for its decision.
    fn is_live(&self) -> bool {
        !matches!(self.state, EpochState::Closed(_))
    }

    fn decide_at(&self) -> Option<CommonTime> {
        match self.state {
            EpochState::Pending { decide_at } => Some(decide_at),
            _ => None,
        }
    }

    /// The answer to the request that opened the epoch, as it stands now.
    fn proposal_reply(&self) -> ScheduleReply {
        match (&self.state, self.held()) {
            (EpochState::Closed(reason), _) => rejected(self.request.step(), reason.clone()),
            (EpochState::Pending { decide_at }, _) => {
                ScheduleReply::Pending { step: self.request.step(), decide_at: *decide_at }
            }
            (_, Some(held)) if *held != self.request => ScheduleReply::Counter(held.clone()),
            _ => ScheduleReply::Accepted(self.request.step()),
        }
    }
}

fn rejected(step: ScheduleStep, reason: RejectReason) -> ScheduleReply {
    ScheduleReply::Rejected { step, reason }
}

/// The schedule table of one owner UAV.
#[derive(Debug)]
pub struct Owner {
    config: OwnerConfig,
    spots: BTreeMap<SpotRef, SpotAnnouncement>,
    schedules: BTreeMap<ScheduleKey, Entry>,
    /// Bound on the owner's own common-clock error, ns.
    clock_uncertainty_ns: i64,
    /// What each visitor was committed, for proportional fairness.
    ledger: Ledger,
    events: VecDeque<OwnerEvent>,
}

impl Owner {
    pub fn new(config: OwnerConfig) -> Self {
        Self {
            config,
            spots: BTreeMap::new(),
            schedules: BTreeMap::new(),
            clock_uncertainty_ns: 0,
            ledger: Ledger::default(),
            events: VecDeque::new(),
        }
    }

    /// Offers a spot, or updates it (a lower epoch than the one held is ignored). Windows the
    /// updated spot no longer covers are released.
    pub fn announce_spot(&mut self, spot: SpotAnnouncement, now: CommonTime) {
        self.expire(now);
        let spot_ref = spot.spot_ref();
        if self.spots.get(&spot_ref).is_some_and(|held| held.epoch > spot.epoch) {
            return;
        }
        let uncovered: Vec<ScheduleKey> = self
            .schedules
            .iter()
            .filter(|(_, e)| e.is_live() && e.request.spot == spot_ref)
            .filter(|(_, e)| !covers(&spot, e.held().unwrap_or(&e.request)))
            .map(|(key, _)| key.clone())
            .collect();
        self.spots.insert(spot_ref, spot);
        for key in uncovered {
            self.close(&key, ReleaseCause::SpotUnavailable, RejectReason::SpotUnavailable);
        }
    }

    /// Updates the bound on the owner's clock error, ns. A window whose guard is smaller cannot
    /// promise its triggers land inside the span, so it is refused (SPEC §5).
    pub fn set_clock_uncertainty(&mut self, uncertainty_ns: i64) {
        self.clock_uncertainty_ns = uncertainty_ns;
    }

    /// Answers one request from a visitor. The reply goes back to the querier unchanged.
    pub fn handle_request(&mut self, request: &ScheduleRequest, now: CommonTime) -> Result<ScheduleReply> {
        self.expire(now);
        Ok(match request {
            ScheduleRequest::Propose(window) | ScheduleRequest::Revise(window) => {
                self.handle_window(window, None, now)
            }
            ScheduleRequest::Bid { window, value } => self.handle_window(window, Some(value), now),
            ScheduleRequest::Commit(step) => self.handle_commit(step, now),
            ScheduleRequest::Abort { step, reason } => self.handle_abort(step, reason),
            other => return Err(NegotiationError::UnsupportedRequest(Box::new(other.clone()))),
        })
    }

    /// The visitor's liveliness token went away: release all its windows.
    pub fn handle_peer_lost(&mut self, visitor: &UavId, now: CommonTime) {
        self.release_visitor(visitor, ReleaseCause::Aborted(AbortReason::PeerLost), now);
    }

    /// The visitor's clock disagrees with the owner's beyond what a guard can absorb: release
    /// its uncommitted windows (their commits will be refused as [`RejectReason::ClockUncertain`]).
    /// Committed ones stay: the visitor would never learn of a release and fire alone; it
    /// aborts them itself if it sees the disagreement too.
    pub fn handle_peer_clock_disagrees(&mut self, visitor: &UavId, now: CommonTime) {
        self.release_visitor(visitor, ReleaseCause::ClockUncertain, now);
    }

    fn release_visitor(&mut self, visitor: &UavId, cause: ReleaseCause, now: CommonTime) {
        let keep_committed = cause == ReleaseCause::ClockUncertain;
        self.expire(now);
        let reason = match cause {
            ReleaseCause::ClockUncertain => RejectReason::ClockUncertain,
            _ => RejectReason::UnknownSchedule,
        };
        let keys: Vec<ScheduleKey> = self
            .schedules
            .iter()
            .filter(|((v, _), e)| v == visitor && e.is_live())
            .filter(|(_, e)| !(keep_committed && matches!(e.state, EpochState::Committed(_))))
            .map(|(key, _)| key.clone())
            .collect();
        for key in keys {
            self.close(&key, cause.clone(), reason.clone());
        }
    }

    /// Lapses uncommitted windows whose deadline passed and forgets finished schedules.
    pub fn handle_timeout(&mut self, now: CommonTime) {
        self.expire(now);
    }

    /// When [`Owner::handle_timeout`] must next be called: the earliest decision, commit
    /// deadline or clean-up time. Call after every input.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        self.schedules
            .values()
            .map(|e| match &e.state {
                EpochState::Reserved(w) => w.commit_deadline.min(e.forget_at),
                EpochState::Pending { decide_at } => (*decide_at).min(e.forget_at),
                _ => e.forget_at,
            })
            .min()
    }

    /// The next thing the driver must act on. Call until `None` after every input.
    #[must_use]
    pub fn poll_event(&mut self) -> Option<OwnerEvent> {
        self.events.pop_front()
    }

    /// The visitors with a schedule on the table (held, or refused and not yet forgotten).
    pub fn visitors(&self) -> impl Iterator<Item = &UavId> {
        self.schedules.keys().map(|(visitor, _)| visitor)
    }

    /// The committed windows currently held, e.g. for the viewer.
    pub fn committed_windows(&self) -> impl Iterator<Item = &Window> {
        self.schedules.values().filter_map(|e| match &e.state {
            EpochState::Committed(w) => Some(w),
            _ => None,
        })
    }

    fn handle_window(&mut self, window: &Window, bid: Option<&PassValue>, now: CommonTime) -> ScheduleReply {
        let key = (window.visitor.clone(), window.schedule.clone());
        // When the entry this window replaces would have been forgotten; `None`: a new schedule.
        let mut replaced_until = None;
        // Allocated already (held, or refused): a new epoch is placed at once, not weighed.
        let mut decided = false;
        let mut value_bits = bid.map_or(0.0, |bid| self.capped_value(window, bid));
        if let Some(entry) = self.schedules.get(&key) {
            if window.epoch < entry.epoch {
                return rejected(window.step(), RejectReason::StaleEpoch { current: entry.epoch });
            }
            if window.epoch == entry.epoch {
                return match (&entry.state, *window == entry.request) {
                    (EpochState::Closed(reason), _) => rejected(window.step(), reason.clone()),
                    (_, true) => entry.proposal_reply(),
                    // Changing a window without raising its epoch would make retries ambiguous.
                    (_, false) => rejected(window.step(), RejectReason::StaleEpoch { current: entry.epoch }),
                };
            }
            if let EpochState::Committed(held) = &entry.state
                && reshapes(held, window)
            {
                return self.reshape(key, window, now);
            }
            if let Some(old) = entry.held() {
                let step = old.step();
                self.events.push_back(OwnerEvent::Released { step, cause: ReleaseCause::Revised });
            }
            decided = entry.decide_at().is_none();
            if bid.is_none() {
                value_bits = entry.value_bits;
            }
            replaced_until = Some(entry.forget_at);
        }
        let admitted = self.admit(window, now);
        let on_offer = self.on_offer(window);
        if replaced_until.is_none() {
            // Nothing to keep consistent with yet: a window no spot on offer covers would hold
            // an entry until an off_time only the visitor chose, so it is refused unkept (a
            // retry is judged afresh), and so is a schedule beyond the caps.
            if let Err(reason) = &admitted
                && !on_offer
            {
                return rejected(window.step(), reason.clone());
            }
            if let Some(limit) = self.full(&window.visitor) {
                return rejected(window.step(), RejectReason::TooManySchedules { limit });
            }
        }
        let weighed = self.config.allocation.policy == Policy::Value && !decided;
        let state = match admitted {
            Ok(()) if weighed => {
                let decide_at = self.decision_time(window);
                self.events.push_back(OwnerEvent::Pending { window: window.clone(), decide_at });
                EpochState::Pending { decide_at }
            }
            admitted => self.placed(admitted.and_then(|()| self.place(window))),
        };
        let forget_at = match (&state, replaced_until) {
            (EpochState::Reserved(held), _) => Span::of(held).end.max(Span::of(window).end),
            (_, Some(until)) if !on_offer => until.min(Span::of(window).end),
            _ => Span::of(window).end,
        };
        let entry = Entry { epoch: window.epoch, request: window.clone(), state, value_bits, forget_at };
        self.schedules.insert(key.clone(), entry);
        self.allocate(now);
        self.schedules
            .get(&key)
            .map_or_else(|| rejected(window.step(), RejectReason::UnknownSchedule), Entry::proposal_reply)
    }

    /// The state of a placed window (reserved, with the event that logs it) or a refusal.
    fn placed(&mut self, placed: Result<Window, RejectReason>) -> EpochState {
        match placed {
            Ok(held) => {
                self.events.push_back(OwnerEvent::Reserved(held.clone()));
                EpochState::Reserved(held)
            }
            Err(reason) => EpochState::Closed(reason),
        }
    }

    /// A bid's worth, bits, capped by what `window` could carry at the spot's fastest rate: a
    /// visitor can claim no more than the whole window at full speed.
    fn capped_value(&self, window: &Window, bid: &PassValue) -> f64 {
        let link = &self.config.allocation.link;
        let bound = self.spots.get(&window.spot).map_or(0.0, |spot| {
            link.peak_rate_bps(spot.half_width_m, spot.range_m()) * window.off_time.secs_since(window.on_time)
        });
        bid.expected_bits.clamp(0.0, bound.max(0.0))
    }

    /// When a proposal for `window` is decided: [`AllocationConfig::decision_lead_ns`] before
    /// its switch-on, and in any case before its commit deadline.
    fn decision_time(&self, window: &Window) -> CommonTime {
        (window.on_time - self.config.allocation.decision_lead_ns).min(window.commit_deadline)
    }

    /// Decides the proposals due by `now`: on each spot with one due, the pending proposals
    /// that no held window blocks are weighed together ([`allocation::best_disjoint`]); the due
    /// ones chosen are reserved, the others refused (or countered) in favour of a chosen one
    /// they overlap. A due proposal a held window blocks is placed as under first come. Not
    /// yet due proposals stay pending, counted in the choice: they may still win.
    fn allocate(&mut self, now: CommonTime) {
        let due_spots: BTreeSet<SpotRef> = self
            .schedules
            .values()
            .filter(|e| e.decide_at().is_some_and(|at| at <= now))
            .map(|e| e.request.spot.clone())
            .collect();
        for spot in due_spots {
            self.allocate_spot(&spot, now);
        }
    }

    fn allocate_spot(&mut self, spot: &SpotRef, now: CommonTime) {
        let held: Vec<Span> = self
            .schedules
            .values()
            .filter_map(Entry::held)
            .filter(|w| &w.spot == spot)
            .map(Span::of)
            .collect();
        let (pending, blocked): (Vec<ScheduleKey>, Vec<ScheduleKey>) = self
            .schedules
            .iter()
            .filter(|(_, e)| e.decide_at().is_some() && &e.request.spot == spot)
            .map(|(key, _)| key.clone())
            .partition(|key| {
                let span = Span::of(&self.schedules[key].request);
                !held.iter().any(|h| h.overlaps(&span))
            });
        let beam_second_bits = self
            .spots
            .get(spot)
            .map_or(1.0, |s| self.config.allocation.link.peak_rate_bps(s.half_width_m, s.range_m()));
        let allocation = &self.config.allocation;
        let candidates: Vec<Candidate> = pending
            .iter()
            .map(|key| {
                let entry = &self.schedules[key];
                let served = self.ledger.served(&key.0, now, allocation.fairness_memory_ns);
                let weight = allocation::weight(
                    allocation.fairness,
                    entry.value_bits,
                    allocation.priority(&key.0),
                    served,
                    beam_second_bits,
                );
                Candidate { span: Span::of(&entry.request), weight }
            })
            .collect();
        let chosen: BTreeSet<usize> = allocation::best_disjoint(&candidates).into_iter().collect();
        let due = |entry: &Entry| entry.decide_at().is_some_and(|at| at <= now);
        // Winners first, so that a counter-offer to a loser keeps clear of them.
        for key in chosen.iter().map(|&i| &pending[i]) {
            if due(&self.schedules[key]) {
                self.place_pending(key, now);
            }
        }
        for (i, key) in pending.iter().enumerate().filter(|(i, _)| !chosen.contains(i)) {
            if !due(&self.schedules[key]) {
                continue;
            }
            let window = self.schedules[key].request.clone();
            let winner = chosen
                .iter()
                .map(|&j| &pending[j])
                .find(|other| candidates[i].span.overlaps(&Span::of(&self.schedules[*other].request)));
            let overlap =
                RejectReason::Overlap { other: winner.map_or(window.schedule.clone(), |w| w.1.clone()) };
            let placed = self.admit(&window, now).and_then(|()| match self.config.on_overlap {
                OverlapPolicy::Reject => Err(overlap.clone()),
                OverlapPolicy::Counter => self.counter(&window).ok_or(overlap.clone()),
            });
            let state = self.placed(placed);
            self.decide(key, state);
        }
        for key in &blocked {
            if due(&self.schedules[key]) {
                self.place_pending(key, now);
            }
        }
    }

    /// Decides the pending proposal `key` as first come would: its window, a counter, or why
    /// neither, against what is held on the spot now.
    fn place_pending(&mut self, key: &ScheduleKey, now: CommonTime) {
        let window = self.schedules[key].request.clone();
        let state = self.placed(self.admit(&window, now).and_then(|()| self.place(&window)));
        self.decide(key, state);
    }

    /// Records the decision on a pending proposal.
    fn decide(&mut self, key: &ScheduleKey, state: EpochState) {
        if let Some(entry) = self.schedules.get_mut(key) {
            if let EpochState::Reserved(held) = &state {
                entry.forget_at = entry.forget_at.max(Span::of(held).end);
            }
            entry.state = state;
        }
    }

    /// Whether some spot on offer covers the whole of a well-formed `window`: only then is its
    /// end bounded by the owner (the spot's validity) rather than by the visitor.
    fn on_offer(&self, window: &Window) -> bool {
        is_well_formed(window) && self.spots.get(&window.spot).is_some_and(|spot| covers(spot, window))
    }

    /// The cap a new schedule of `visitor` would exceed, if any.
    fn full(&self, visitor: &UavId) -> Option<u32> {
        let (per_visitor, total) = (self.config.max_schedules_per_visitor, self.config.max_schedules);
        let held = self.schedules.keys().filter(|(v, _)| v == visitor).count();
        if held >= per_visitor as usize {
            Some(per_visitor)
        } else if self.schedules.len() >= total as usize {
            Some(total)
        } else {
            None
        }
    }

    /// A revision that reshapes a committed window (the visitor's [`super::Visitor::reshape`]:
    /// its edges moved, the switch-on still after the commit deadline): taken at once, without a new
    /// commit, when the reshaped window is still on offer and free; refused otherwise, and
    /// then the committed window stands.
    fn reshape(&mut self, key: ScheduleKey, window: &Window, now: CommonTime) -> ScheduleReply {
        let refusal = if !is_well_formed(window) || window.off_time <= now {
            Some(RejectReason::InvalidWindow)
        } else if !self.spots.get(&window.spot).is_some_and(|spot| covers(spot, window)) {
            Some(RejectReason::SpotUnavailable)
        } else {
            self.conflict(window).map(|other| RejectReason::Overlap { other: other.schedule.clone() })
        };
        if let Some(reason) = refusal {
            return rejected(window.step(), reason);
        }
        self.events.push_back(OwnerEvent::Committed(window.clone()));
        let value_bits = self.schedules.get(&key).map_or(0.0, |e| e.value_bits);
        let entry = Entry {
            epoch: window.epoch,
            request: window.clone(),
            state: EpochState::Committed(window.clone()),
            value_bits,
            forget_at: Span::of(window).end,
        };
        self.schedules.insert(key, entry);
        ScheduleReply::Accepted(window.step())
    }

    /// Why a new epoch's window cannot be reserved, whatever else is held: the checks that
    /// need no walk over the table.
    fn admit(&self, window: &Window, now: CommonTime) -> Result<(), RejectReason> {
        if !is_well_formed(window) {
            return Err(RejectReason::InvalidWindow);
        }
        if now >= window.commit_deadline {
            return Err(RejectReason::DeadlinePassed);
        }
        let spot = self.spots.get(&window.spot).ok_or(RejectReason::UnknownSpot)?;
        if !covers(spot, window) {
            return Err(RejectReason::SpotUnavailable);
        }
        if self.clock_uncertainty_ns > window.guard_ns {
            return Err(RejectReason::ClockUncertain);
        }
        Ok(())
    }

    /// The window to reserve for an admitted one: itself, or a counter, or why neither.
    fn place(&self, window: &Window) -> Result<Window, RejectReason> {
        if !self.spots.contains_key(&window.spot) {
            return Err(RejectReason::UnknownSpot);
        }
        let Some(first) = self.conflict(window) else {
            return Ok(window.clone());
        };
        let overlap = RejectReason::Overlap { other: first.schedule.clone() };
        if self.config.on_overlap == OverlapPolicy::Reject {
            return Err(overlap);
        }
        self.counter(window).ok_or(overlap)
    }

    /// The earliest window like `window` that overlaps nothing held on its spot, if the spot's
    /// validity still covers it.
    fn counter(&self, window: &Window) -> Option<Window> {
        let spot = self.spots.get(&window.spot)?;
        let counter = self.earliest_free(window);
        // Shifting later only ever leaves the validity: had any shift on the way left it, so
        // would the last.
        covers(spot, &counter).then_some(counter)
    }

    /// The held windows of other schedules on `window`'s spot. One pass over the table.
    fn others_on_spot<'s>(&'s self, window: &Window) -> impl Iterator<Item = &'s Window> {
        self.schedules
            .iter()
            .filter(|((visitor, schedule), _)| *visitor != window.visitor || *schedule != window.schedule)
            .filter_map(|(_, e)| e.held())
            .filter(|held| held.spot == window.spot)
    }

    /// A window of another schedule holding the same spot over an overlapping span: the first
    /// in table order, the one a refusal names. O(n).
    fn conflict(&self, window: &Window) -> Option<&Window> {
        let span = Span::of(window);
        self.others_on_spot(window).find(|held| Span::of(held).overlaps(&span))
    }

    /// `window` moved (length, guard and commit deadline kept) to the earliest switch-on, no
    /// earlier than its own, whose span overlaps no other schedule's on the spot.
    ///
    /// One sweep over the k held spans sorted by start, O(n + k log k): a span that overlaps
    /// the candidate pushes its start to that span's end (every start before it overlaps that
    /// span too); a span passed without a push either ended before the candidate's start, which
    /// only moves later, or starts after its end, as then do all the spans after it.
    fn earliest_free(&self, window: &Window) -> Window {
        let mut held: Vec<Span> = self.others_on_spot(window).map(Span::of).collect();
        held.sort_unstable_by_key(|span| span.start);
        let mut counter = window.clone();
        for span in held {
            let candidate = Span::of(&counter);
            if span.overlaps(&candidate) {
                let shift_ns = span.end.nanos_since(candidate.start);
                counter.on_time = counter.on_time + shift_ns;
                counter.off_time = counter.off_time + shift_ns;
            }
        }
        counter
    }

    fn handle_commit(&mut self, step: &ScheduleStep, now: CommonTime) -> ScheduleReply {
        let key = (step.visitor.clone(), step.schedule.clone());
        let Some(entry) = self.schedules.get_mut(&key) else {
            return rejected(step.clone(), RejectReason::UnknownSchedule);
        };
        if step.epoch != entry.epoch {
            let reason = if step.epoch < entry.epoch {
                RejectReason::StaleEpoch { current: entry.epoch }
            } else {
                RejectReason::UnknownSchedule
            };
            return rejected(step.clone(), reason);
        }
        // `expire` ran first, so a reservation still held is before its commit deadline.
        match &entry.state {
            EpochState::Reserved(held) if self.clock_uncertainty_ns > held.guard_ns => {
                self.close(&key, ReleaseCause::ClockUncertain, RejectReason::ClockUncertain);
                rejected(step.clone(), RejectReason::ClockUncertain)
            }
            EpochState::Reserved(held) => {
                let held = held.clone();
                self.events.push_back(OwnerEvent::Committed(held.clone()));
                entry.state = EpochState::Committed(held);
                let memory_ns = self.config.allocation.fairness_memory_ns;
                self.ledger.add(&step.visitor, entry.value_bits, now, memory_ns);
                ScheduleReply::Accepted(step.clone())
            }
            // Undecided: nothing to commit yet; the visitor asks again at the decision.
            EpochState::Pending { .. } => entry.proposal_reply(),
            EpochState::Committed(_) => ScheduleReply::Accepted(step.clone()),
            EpochState::Closed(reason) => rejected(step.clone(), reason.clone()),
        }
    }

    fn handle_abort(&mut self, step: &ScheduleStep, reason: &AbortReason) -> ScheduleReply {
        let key = (step.visitor.clone(), step.schedule.clone());
        let Some(entry) = self.schedules.get_mut(&key) else {
            return rejected(step.clone(), RejectReason::UnknownSchedule);
        };
        if step.epoch < entry.epoch {
            return rejected(step.clone(), RejectReason::StaleEpoch { current: entry.epoch });
        }
        // An abort may overtake the revision it follows: raising the epoch here keeps that
        // revision, when it arrives, from reopening the schedule.
        entry.epoch = step.epoch;
        if entry.is_live() {
            self.close(&key, ReleaseCause::Aborted(reason.clone()), RejectReason::UnknownSchedule);
        }
        ScheduleReply::Accepted(step.clone())
    }

    fn expire(&mut self, now: CommonTime) {
        let lapsed: Vec<ScheduleKey> = self
            .schedules
            .iter()
            .filter(|(_, e)| matches!(&e.state, EpochState::Reserved(w) if w.commit_deadline <= now))
            .map(|(key, _)| key.clone())
            .collect();
        for key in lapsed {
            self.close(&key, ReleaseCause::Lapsed, RejectReason::DeadlinePassed);
        }
        self.schedules.retain(|_, e| e.forget_at > now);
        self.allocate(now);
    }

    /// Frees the beam held by `key`; later requests for this epoch are refused with `answer`.
    /// A pending proposal is released too: it held no beam, but the flight log then tells the
    /// end of every schedule the owner kept.
    fn close(&mut self, key: &ScheduleKey, cause: ReleaseCause, answer: RejectReason) {
        let Some(entry) = self.schedules.get_mut(key) else { return };
        if entry.is_live() {
            let step = ScheduleStep { epoch: entry.epoch, ..entry.held().unwrap_or(&entry.request).step() };
            self.events.push_back(OwnerEvent::Released { step, cause });
        }
        entry.state = EpochState::Closed(answer);
    }
}

/// Whether `revision` reshapes `held`: a later epoch with the same guard and commit deadline,
/// switched on after that deadline (both sides have held the schedule since).
fn reshapes(held: &Window, revision: &Window) -> bool {
    revision.epoch > held.epoch
        && revision.on_time > revision.commit_deadline
        && revision.guard_ns == held.guard_ns
        && revision.commit_deadline == held.commit_deadline
        && revision.spot == held.spot
}

/// Whether the spot is on offer for the whole of `window`.
fn covers(spot: &SpotAnnouncement, window: &Window) -> bool {
    !spot.withdrawn && spot.valid_from <= window.on_time && window.off_time <= spot.valid_until
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::ScheduleReply::{Accepted, Counter, Rejected};
    use ultraspot_protocol::ScheduleRequest::{Abort, Commit, Propose, Revise};

    use super::*;
    use crate::negotiation::harness::{at_ms, ms, schedule, spot, spot_ref, uav};

    /// Visitor `v`'s schedule `s`, epoch 1, on for [on_ms, off_ms) with a 10 ms guard and the
    /// commit deadline 500 ms before switch-on.
    fn window(v: &str, on_ms: i64, off_ms: i64) -> Window {
        Window {
            schedule: schedule(&format!("s-{v}")),
            visitor: uav(v),
            spot: spot_ref(),
            epoch: 1,
            on_time: at_ms(on_ms),
            off_time: at_ms(off_ms),
            guard_ns: ms(10),
            commit_deadline: at_ms(on_ms - 500),
        }
    }

    fn owner(on_overlap: OverlapPolicy) -> Owner {
        let mut owner = Owner::new(OwnerConfig { on_overlap, ..OwnerConfig::default() });
        owner.announce_spot(spot(), CommonTime::EPOCH);
        owner
    }

    #[track_caller]
    fn send(owner: &mut Owner, request: ScheduleRequest, now_ms: i64) -> ScheduleReply {
        owner.handle_request(&request, at_ms(now_ms)).expect("known request")
    }

    #[track_caller]
    fn refused(owner: &mut Owner, request: ScheduleRequest, now_ms: i64, reason: RejectReason) {
        match send(owner, request, now_ms) {
            Rejected { reason: got, .. } => assert_eq!(got, reason),
            other => panic!("expected a rejection for {reason:?}, got {other:?}"),
        }
    }

    /// What the owner must act on (its [`OwnerEvent::Reserved`] and [`OwnerEvent::Pending`]
    /// records aside).
    fn events(owner: &mut Owner) -> Vec<OwnerEvent> {
        std::iter::from_fn(|| owner.poll_event())
            .filter(|e| !matches!(e, OwnerEvent::Reserved(_) | OwnerEvent::Pending { .. }))
            .collect()
    }

    #[test]
    fn accepts_then_commits_a_free_window_and_retries_change_nothing() {
        let mut o = owner(OverlapPolicy::Reject);
        let w = window("a", 1_000, 2_000);
        for _ in 0..2 {
            assert_eq!(send(&mut o, Propose(w.clone()), 0), Accepted(w.step()));
        }
        assert_eq!(o.poll_timeout(), Some(w.commit_deadline));
        for _ in 0..2 {
            assert_eq!(send(&mut o, Commit(w.step()), 100), Accepted(w.step()));
        }
        assert_eq!(events(&mut o), [OwnerEvent::Committed(w.clone())]);
        // A late duplicate of the proposal after the commit gets the same answer too.
        assert_eq!(send(&mut o, Propose(w.clone()), 600), Accepted(w.step()));
    }

    #[test]
    fn guards_that_touch_another_window_are_an_overlap() {
        let mut o = owner(OverlapPolicy::Reject);
        send(&mut o, Propose(window("a", 1_000, 2_000)), 0);
        // [2 010 − 10, …] touches a's span end (2 010): allowed. One ms earlier overlaps.
        assert!(matches!(send(&mut o, Propose(window("b", 2_020, 3_000)), 0), Accepted(_)));
        refused(
            &mut o,
            Propose(window("c", 2_019, 3_000)),
            0,
            RejectReason::Overlap { other: schedule("s-a") },
        );
    }

    #[test]
    fn counters_with_the_earliest_free_window_after_all_conflicts() {
        let mut o = owner(OverlapPolicy::Counter);
        send(&mut o, Propose(window("a", 1_000, 2_000)), 0);
        send(&mut o, Propose(window("b", 2_020, 2_500)), 0);
        let asked = window("c", 1_500, 1_800);
        let expected = Window { on_time: at_ms(2_520), off_time: at_ms(2_820), ..asked.clone() };
        assert_eq!(send(&mut o, Propose(asked.clone()), 0), Counter(expected.clone()));
        assert_eq!(send(&mut o, Propose(asked), 0), Counter(expected.clone()), "retry, same answer");
        assert_eq!(send(&mut o, Commit(expected.step()), 10), Accepted(expected.step()));
    }

    #[test]
    fn refuses_unknown_unavailable_and_malformed_windows() {
        let mut o = owner(OverlapPolicy::Reject);
        let foreign =
            Window { spot: SpotRef { owner: uav("other"), ..spot_ref() }, ..window("a", 1_000, 2_000) };
        refused(&mut o, Propose(foreign), 0, RejectReason::UnknownSpot);
        let late = window("b", 999_000, 1_001_000);
        refused(&mut o, Propose(late), 0, RejectReason::SpotUnavailable);
        let backwards = Window { off_time: at_ms(900), ..window("c", 1_000, 2_000) };
        refused(&mut o, Propose(backwards), 0, RejectReason::InvalidWindow);
        let deadline_after_on = Window { commit_deadline: at_ms(1_500), ..window("d", 1_000, 2_000) };
        refused(&mut o, Propose(deadline_after_on), 0, RejectReason::InvalidWindow);
        refused(&mut o, Propose(window("e", 1_000, 2_000)), 500, RejectReason::DeadlinePassed);
    }

    #[test]
    fn withdrawing_the_spot_releases_its_windows() {
        let mut o = owner(OverlapPolicy::Reject);
        let w = window("a", 1_000, 2_000);
        send(&mut o, Propose(w.clone()), 0);
        o.announce_spot(SpotAnnouncement { epoch: 2, withdrawn: true, ..spot() }, at_ms(10));
        assert_eq!(
            events(&mut o),
            [OwnerEvent::Released { step: w.step(), cause: ReleaseCause::SpotUnavailable }]
        );
        refused(&mut o, Commit(w.step()), 20, RejectReason::SpotUnavailable);
        refused(&mut o, Propose(window("b", 3_000, 4_000)), 20, RejectReason::SpotUnavailable);
    }

    #[test]
    fn stale_epochs_are_refused_with_the_current_one() {
        let mut o = owner(OverlapPolicy::Reject);
        let first = window("a", 1_000, 2_000);
        let second = Window { epoch: 2, on_time: at_ms(1_100), ..first.clone() };
        send(&mut o, Propose(first.clone()), 0);
        assert_eq!(send(&mut o, Revise(second.clone()), 10), Accepted(second.step()));
        refused(&mut o, Propose(first.clone()), 20, RejectReason::StaleEpoch { current: 2 });
        refused(&mut o, Commit(first.step()), 20, RejectReason::StaleEpoch { current: 2 });
        let changed_in_place = Window { off_time: at_ms(1_900), ..second };
        refused(&mut o, Revise(changed_in_place), 20, RejectReason::StaleEpoch { current: 2 });
    }

    /// An owner that committed a's window over [1 000, 2 000) ms and reserves b's from 2 100 ms.
    fn a_committed_and_b_reserved_after_it() -> (Owner, Window) {
        let mut o = owner(OverlapPolicy::Reject);
        let a = window("a", 1_000, 2_000);
        send(&mut o, Propose(a.clone()), 0);
        send(&mut o, Commit(a.step()), 0);
        send(&mut o, Propose(window("b", 2_100, 3_000)), 0);
        events(&mut o);
        (o, a)
    }

    #[test]
    fn a_revision_replaces_the_window_and_is_checked_for_overlap_again() {
        let (mut o, a) = a_committed_and_b_reserved_after_it();
        let wider = Window {
            epoch: 2,
            on_time: at_ms(900),
            off_time: at_ms(2_500),
            commit_deadline: at_ms(400),
            ..a.clone()
        };
        refused(&mut o, Revise(wider), 10, RejectReason::Overlap { other: schedule("s-b") });
        assert_eq!(events(&mut o), [OwnerEvent::Released { step: a.step(), cause: ReleaseCause::Revised }]);
        assert!(o.committed_windows().next().is_none(), "a refused revision ends the schedule");
    }

    #[test]
    fn a_reshape_of_a_committed_window_takes_effect_without_a_commit_or_is_refused_and_changes_nothing() {
        let (mut o, a) = a_committed_and_b_reserved_after_it();
        // Switched on at 1 000 ms; at 1 500 ms the visitor moves the end to 1 900 ms.
        let shorter = Window { epoch: 2, off_time: at_ms(1_900), ..a.clone() };
        assert_eq!(send(&mut o, Revise(shorter.clone()), 1_500), Accepted(shorter.step()));
        assert_eq!(events(&mut o), [OwnerEvent::Committed(shorter.clone())], "armed again, nothing released");
        assert_eq!(send(&mut o, Revise(shorter.clone()), 1_510), Accepted(shorter.step()), "retries agree");
        // Moving the end into b's window (reserved until 1 600 ms) is refused; the reshaped window
        // stands.
        let into_b = Window { epoch: 3, off_time: at_ms(2_200), ..shorter.clone() };
        refused(&mut o, Revise(into_b), 1_550, RejectReason::Overlap { other: schedule("s-b") });
        assert!(events(&mut o).is_empty());
        assert_eq!(o.committed_windows().collect::<Vec<_>>(), [&shorter]);
        // A switch-on moved earlier, still after the commit deadline (500 ms), is a reshape
        // too; one at or before the deadline is not, and lacks a commit of its own.
        let earlier = Window { epoch: 4, on_time: at_ms(800), ..shorter.clone() };
        assert_eq!(send(&mut o, Revise(earlier.clone()), 1_560), Accepted(earlier.step()));
        assert_eq!(events(&mut o), [OwnerEvent::Committed(earlier.clone())]);
        let before_deadline = Window { epoch: 5, on_time: at_ms(500), ..earlier.clone() };
        refused(&mut o, Revise(before_deadline), 1_570, RejectReason::DeadlinePassed);
    }

    #[test]
    fn commits_after_the_deadline_are_refused_and_the_window_lapses() {
        let mut o = owner(OverlapPolicy::Reject);
        let w = window("a", 1_000, 2_000);
        send(&mut o, Propose(w.clone()), 0);
        o.handle_timeout(w.commit_deadline);
        assert_eq!(events(&mut o), [OwnerEvent::Released { step: w.step(), cause: ReleaseCause::Lapsed }]);
        refused(&mut o, Commit(w.step()), 500, RejectReason::DeadlinePassed);
        let same_slot = Window { commit_deadline: at_ms(900), ..window("b", 1_000, 2_000) };
        assert_eq!(
            send(&mut o, Propose(same_slot.clone()), 600),
            Accepted(same_slot.step()),
            "the beam is free"
        );
    }

    #[test]
    fn abort_and_peer_loss_free_the_beam() {
        let mut o = owner(OverlapPolicy::Reject);
        let (a, b) = (window("a", 1_000, 2_000), window("b", 3_000, 4_000));
        send(&mut o, Propose(a.clone()), 0);
        send(&mut o, Propose(b.clone()), 0);
        let abort = Abort { step: a.step(), reason: AbortReason::SpotMissed };
        assert_eq!(send(&mut o, abort.clone(), 10), Accepted(a.step()));
        assert_eq!(send(&mut o, abort, 10), Accepted(a.step()), "abort is idempotent");
        refused(&mut o, Propose(a.clone()), 10, RejectReason::UnknownSchedule);
        o.handle_peer_lost(&uav("b"), at_ms(20));
        let cause = |r| ReleaseCause::Aborted(r);
        assert_eq!(
            events(&mut o),
            [
                OwnerEvent::Released { step: a.step(), cause: cause(AbortReason::SpotMissed) },
                OwnerEvent::Released { step: b.step(), cause: cause(AbortReason::PeerLost) },
            ]
        );
        let taker = window("c", 1_000, 4_000);
        assert_eq!(send(&mut o, Propose(taker.clone()), 30), Accepted(taker.step()));
    }

    #[test]
    fn an_abort_overtaking_its_revision_keeps_the_revision_out() {
        let mut o = owner(OverlapPolicy::Reject);
        let first = window("a", 1_000, 2_000);
        send(&mut o, Propose(first.clone()), 0);
        let revised = Window { epoch: 2, ..first };
        send(&mut o, Abort { step: revised.step(), reason: AbortReason::Shutdown }, 10);
        refused(&mut o, Revise(revised), 20, RejectReason::UnknownSchedule);
    }

    /// Visitor `v`'s schedule `id` over [on_ms, off_ms), otherwise as [`window`].
    fn window_of(v: &str, id: &str, on_ms: i64, off_ms: i64) -> Window {
        Window { schedule: schedule(id), ..window(v, on_ms, off_ms) }
    }

    /// How many schedules of `v` the owner keeps.
    fn kept_of(o: &Owner, v: &str) -> usize {
        o.visitors().filter(|visitor| **visitor == uav(v)).count()
    }

    #[test]
    fn a_visitor_flooding_new_schedules_keeps_only_its_cap_and_others_still_get_the_beam() {
        let mut o = owner(OverlapPolicy::Reject);
        let cap = OwnerConfig::default().max_schedules_per_visitor;
        let mut too_many = 0;
        for i in 0..10_000 {
            let flood = window_of("m", &format!("m-{i}"), 1_000, 2_000);
            match send(&mut o, Propose(flood), 0) {
                Rejected { reason: RejectReason::TooManySchedules { limit }, .. } => {
                    assert_eq!(limit, cap);
                    too_many += 1;
                }
                // The first takes the beam, the next ones overlap it: all kept, up to the cap.
                other => assert!(i < cap, "proposal {i} beyond the cap was answered {other:?}"),
            }
        }
        assert_eq!(too_many, 10_000 - cap as usize, "every proposal beyond the cap is refused");
        assert_eq!(kept_of(&o, "m"), cap as usize, "the visitor keeps exactly its cap");
        let genuine = window("g", 3_000, 4_000);
        assert_eq!(send(&mut o, Propose(genuine.clone()), 10), Accepted(genuine.step()));
        assert_eq!(send(&mut o, Commit(genuine.step()), 20), Accepted(genuine.step()));
        assert_eq!(events(&mut o), [OwnerEvent::Committed(genuine)]);
    }

    #[test]
    fn proposals_from_many_visitors_stop_at_the_total_cap_until_their_windows_are_over() {
        let mut o = owner(OverlapPolicy::Reject);
        let config = OwnerConfig::default();
        let (per_visitor, total) = (config.max_schedules_per_visitor, config.max_schedules);
        let visitors = 2 * total / per_visitor;
        let mut too_many = 0;
        for v in 0..visitors {
            // Each visitor stays within its own cap; together they ask for twice the table.
            for i in 0..per_visitor {
                let w = window_of(&format!("v{v}"), &format!("s-{v}-{i}"), 1_000, 2_000);
                if let Rejected { reason: RejectReason::TooManySchedules { limit }, .. } =
                    send(&mut o, Propose(w), 0)
                {
                    assert_eq!(limit, total);
                    too_many += 1;
                }
            }
        }
        assert_eq!(o.visitors().count(), total as usize);
        assert_eq!(too_many, (visitors * per_visitor - total) as usize);
        let latecomer = window("late", 3_000, 4_000);
        refused(&mut o, Propose(latecomer.clone()), 10, RejectReason::TooManySchedules { limit: total });
        // Every window ends at 2 010 ms with its guard: the owner wakes then and forgets them all.
        assert_eq!(o.poll_timeout(), Some(window("v0", 1_000, 2_000).commit_deadline));
        o.handle_timeout(at_ms(500));
        assert_eq!(o.poll_timeout(), Some(at_ms(2_010)));
        o.handle_timeout(at_ms(2_010));
        assert_eq!((o.visitors().count(), o.poll_timeout()), (0, None));
        assert_eq!(send(&mut o, Propose(latecomer.clone()), 2_010), Accepted(latecomer.step()));
    }

    #[test]
    fn windows_the_owner_does_not_offer_are_refused_and_not_kept() {
        let mut o = owner(OverlapPolicy::Reject);
        let valid_until_ms = spot().valid_until.0 / ms(1);
        let beyond = window("a", valid_until_ms - 1_000, valid_until_ms + 1);
        refused(&mut o, Propose(beyond), 0, RejectReason::SpotUnavailable);
        let far = Window { off_time: CommonTime(i64::MAX - ms(10)), ..window("a", 1_000, 2_000) };
        refused(&mut o, Propose(far), 0, RejectReason::SpotUnavailable);
        let foreign =
            Window { spot: SpotRef { owner: uav("other"), ..spot_ref() }, ..window("a", 1_000, 2_000) };
        refused(&mut o, Revise(foreign), 0, RejectReason::UnknownSpot);
        let backwards = Window { off_time: at_ms(900), ..window("a", 1_000, 2_000) };
        refused(&mut o, Propose(backwards), 0, RejectReason::InvalidWindow);
        assert_eq!((o.visitors().count(), o.poll_timeout()), (0, None), "nothing kept");
        // Not kept, so not counted either: any number of them leaves the visitor's cap whole.
        for i in 0..100 {
            let w = window_of("a", &format!("far-{i}"), valid_until_ms, valid_until_ms + 1_000);
            refused(&mut o, Propose(w), 0, RejectReason::SpotUnavailable);
        }
        let genuine = window("a", 1_000, 2_000);
        assert_eq!(send(&mut o, Propose(genuine.clone()), 0), Accepted(genuine.step()));
    }

    #[test]
    fn a_revision_beyond_the_validity_ends_the_schedule_without_extending_its_stay() {
        let mut o = owner(OverlapPolicy::Reject);
        let w = window("a", 1_000, 2_000);
        send(&mut o, Propose(w.clone()), 0);
        let beyond = Window { epoch: 2, off_time: CommonTime(i64::MAX - ms(10)), ..w.clone() };
        refused(&mut o, Revise(beyond.clone()), 10, RejectReason::SpotUnavailable);
        assert_eq!(events(&mut o), [OwnerEvent::Released { step: w.step(), cause: ReleaseCause::Revised }]);
        refused(&mut o, Revise(beyond), 20, RejectReason::SpotUnavailable);
        // Forgotten when the old window would have been (2 000 ms + its 10 ms guard), not when
        // the visitor's chosen off_time says.
        assert_eq!(o.poll_timeout(), Some(at_ms(2_010)));
        o.handle_timeout(at_ms(2_010));
        assert_eq!(o.visitors().count(), 0);
    }

    #[test]
    fn counters_past_a_run_of_windows_whatever_order_they_were_taken_in() {
        let mut o = owner(OverlapPolicy::Counter);
        // Taken latest first, and under names whose order is not the windows' order.
        for (v, on, off) in [("m", 2_520, 3_000), ("a", 2_020, 2_500), ("z", 1_000, 2_000)] {
            let w = window(v, on, off);
            assert_eq!(send(&mut o, Propose(w.clone()), 0), Accepted(w.step()));
        }
        let asked = window("c", 1_500, 1_800);
        let expected = Window { on_time: at_ms(3_020), off_time: at_ms(3_320), ..asked.clone() };
        assert_eq!(send(&mut o, Propose(asked), 0), Counter(expected));
        // Once the rest of the validity is taken (from c's countered window on), the refusal
        // names what the asked window overlaps.
        let valid_until_ms = spot().valid_until.0 / ms(1);
        let last = window("y", 3_340, valid_until_ms);
        assert_eq!(send(&mut o, Propose(last.clone()), 0), Accepted(last.step()));
        refused(
            &mut o,
            Propose(window("d", 1_500, 1_800)),
            0,
            RejectReason::Overlap { other: schedule("s-z") },
        );
    }

    #[test]
    fn refuses_guards_smaller_than_its_clock_uncertainty() {
        let mut o = owner(OverlapPolicy::Reject);
        let (a, b) = (window("a", 1_000, 2_000), window("b", 3_000, 4_000));
        send(&mut o, Propose(a.clone()), 0);
        o.set_clock_uncertainty(ms(10) + 1);
        refused(&mut o, Propose(b), 0, RejectReason::ClockUncertain);
        refused(&mut o, Commit(a.step()), 10, RejectReason::ClockUncertain);
        o.set_clock_uncertainty(0);
        refused(&mut o, Commit(a.step()), 20, RejectReason::ClockUncertain);
    }

    /// Visitor `v`'s bid for [on_ms, off_ms) worth `bits`.
    fn bid(v: &str, on_ms: i64, off_ms: i64, bits: f64) -> ScheduleRequest {
        ScheduleRequest::Bid { window: window(v, on_ms, off_ms), value: PassValue { expected_bits: bits } }
    }

    fn pending(at_ms_: i64, w: &Window) -> ScheduleReply {
        ScheduleReply::Pending { step: w.step(), decide_at: at_ms(at_ms_) }
    }

    #[test]
    fn contending_bids_are_held_and_then_decided_together_by_what_they_deliver() {
        let mut o = owner(OverlapPolicy::Reject);
        // a asks first for 20.0–21.0 s, worth 2 Gbit; b later for 20.5–23.0 s, worth 9 Gbit.
        let (a, b) = (window("a", 20_000, 21_000), window("b", 20_500, 23_000));
        assert_eq!(send(&mut o, bid("a", 20_000, 21_000, 2e9), 0), pending(10_000, &a));
        assert_eq!(send(&mut o, bid("b", 20_500, 23_000, 9e9), 100), pending(10_500, &b));
        // Undecided: a retry and a premature commit hear the same; nothing is held yet.
        assert_eq!(send(&mut o, bid("a", 20_000, 21_000, 2e9), 5_000), pending(10_000, &a));
        assert_eq!(send(&mut o, Commit(a.step()), 5_000), pending(10_000, &a));
        assert_eq!(o.poll_timeout(), Some(at_ms(10_000)));
        // Held undecided: logged once per proposal, not per retry; nothing to act on yet.
        let held: Vec<OwnerEvent> = std::iter::from_fn(|| o.poll_event()).collect();
        assert_eq!(
            held,
            vec![
                OwnerEvent::Pending { window: a.clone(), decide_at: at_ms(10_000) },
                OwnerEvent::Pending { window: b.clone(), decide_at: at_ms(10_500) },
            ]
        );
        // At a's decision both are weighed: b's 9 Gbit beat a's 2, though a asked first. b is
        // not due until 10.5 s and stays pending (a later bid could still beat it).
        o.handle_timeout(at_ms(10_000));
        refused(
            &mut o,
            bid("a", 20_000, 21_000, 2e9),
            10_001,
            RejectReason::Overlap { other: schedule("s-b") },
        );
        assert_eq!(send(&mut o, bid("b", 20_500, 23_000, 9e9), 10_001), pending(10_500, &b));
        o.handle_timeout(at_ms(10_500));
        let reserved: Vec<OwnerEvent> = std::iter::from_fn(|| o.poll_event()).collect();
        assert_eq!(reserved, vec![OwnerEvent::Reserved(b.clone())]);
        assert_eq!(send(&mut o, bid("b", 20_500, 23_000, 9e9), 10_501), Accepted(b.step()));
        assert_eq!(send(&mut o, Commit(b.step()), 10_502), Accepted(b.step()));
        assert_eq!(events(&mut o), vec![OwnerEvent::Committed(b)]);
    }

    #[test]
    fn first_come_serves_the_first_request_at_once() {
        let mut o = Owner::new(OwnerConfig {
            allocation: AllocationConfig { policy: Policy::FirstCome, ..AllocationConfig::default() },
            ..OwnerConfig::default()
        });
        o.announce_spot(spot(), CommonTime::EPOCH);
        let a = window("a", 20_000, 21_000);
        assert_eq!(send(&mut o, bid("a", 20_000, 21_000, 2e9), 0), Accepted(a.step()));
        refused(&mut o, bid("b", 20_500, 23_000, 9e9), 100, RejectReason::Overlap { other: schedule("s-a") });
    }

    #[test]
    fn a_bid_alone_on_its_spot_is_reserved_as_asked_and_a_late_one_at_once() {
        let mut o = owner(OverlapPolicy::Reject);
        let a = window("a", 20_000, 21_000);
        assert_eq!(send(&mut o, bid("a", 20_000, 21_000, 2e9), 0), pending(10_000, &a));
        o.handle_timeout(at_ms(10_000));
        assert_eq!(send(&mut o, bid("a", 20_000, 21_000, 2e9), 10_000), Accepted(a.step()));
        // A proposal arriving inside the decision lead is decided on arrival, against what is held.
        let late = window("b", 12_000, 13_000);
        assert_eq!(send(&mut o, Propose(late.clone()), 10_000), Accepted(late.step()));
        // One that a held window blocks is refused at its decision, whatever it bids.
        let c = window("c", 20_500, 21_500);
        assert_eq!(send(&mut o, bid("c", 20_500, 21_500, 9e9), 10_000), pending(10_500, &c));
        o.handle_timeout(at_ms(10_500));
        refused(
            &mut o,
            bid("c", 20_500, 21_500, 9e9),
            10_500,
            RejectReason::Overlap { other: schedule("s-a") },
        );
    }

    #[test]
    fn a_bid_counts_no_more_than_its_window_can_carry() {
        let mut o = owner(OverlapPolicy::Reject);
        // a claims 100 Gbit for a 1 s window: at most 1 s at the spot's 4.62 Gbit/s counts, less
        // than b's honest 8 Gbit over 2.5 s.
        send(&mut o, bid("a", 20_000, 21_000, 1e11), 0);
        send(&mut o, bid("b", 20_500, 23_000, 8e9), 0);
        o.handle_timeout(at_ms(10_000));
        refused(
            &mut o,
            bid("a", 20_000, 21_000, 1e11),
            10_000,
            RejectReason::Overlap { other: schedule("s-b") },
        );
    }

    #[test]
    fn a_pending_bid_whose_visitor_aborts_or_is_lost_is_not_allocated() {
        let mut o = owner(OverlapPolicy::Reject);
        let (a, b) = (window("a", 20_000, 21_000), window("b", 20_500, 23_000));
        send(&mut o, bid("a", 20_000, 21_000, 2e9), 0);
        send(&mut o, bid("b", 20_500, 23_000, 9e9), 0);
        o.handle_peer_lost(&uav("b"), at_ms(1_000));
        assert_eq!(
            send(&mut o, Abort { step: a.step(), reason: AbortReason::SpotMissed }, 2_000),
            Accepted(a.step())
        );
        let released = |w: &Window, cause| OwnerEvent::Released { step: w.step(), cause };
        assert_eq!(
            events(&mut o),
            vec![
                released(&b, ReleaseCause::Aborted(AbortReason::PeerLost)),
                released(&a, ReleaseCause::Aborted(AbortReason::SpotMissed))
            ]
        );
        o.handle_timeout(at_ms(10_000));
        assert!(events(&mut o).is_empty(), "nothing left to decide");
        refused(&mut o, bid("b", 20_500, 23_000, 9e9), 10_000, RejectReason::UnknownSchedule);
    }

    #[test]
    fn proportional_fairness_gives_a_contended_beam_to_the_visitor_served_less() {
        let fair = AllocationConfig {
            fairness: crate::allocation::Fairness::ProportionalFair,
            ..AllocationConfig::default()
        };
        let mut o = Owner::new(OwnerConfig { allocation: fair, ..OwnerConfig::default() });
        o.announce_spot(spot(), CommonTime::EPOCH);
        // a is served a 9 Gbit pass first.
        let early = Window { schedule: schedule("s-a0"), ..window("a", 12_000, 14_000) };
        let propose = ScheduleRequest::Bid { window: early.clone(), value: PassValue { expected_bits: 9e9 } };
        send(&mut o, propose, 0);
        o.handle_timeout(at_ms(2_000));
        assert_eq!(send(&mut o, Commit(early.step()), 2_000), Accepted(early.step()));
        // Then a and b contend with equal bids: under the total the first in table order would
        // do; proportional fairness gives it to b, served nothing yet.
        send(&mut o, bid("a", 20_000, 21_000, 4e9), 3_000);
        send(&mut o, bid("b", 20_100, 21_100, 4e9), 3_000);
        o.handle_timeout(at_ms(10_000));
        refused(
            &mut o,
            bid("a", 20_000, 21_000, 4e9),
            10_000,
            RejectReason::Overlap { other: schedule("s-b") },
        );
    }
}
