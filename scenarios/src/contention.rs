//! Beam time under contention: the data the fired windows delivered, and the most that any
//! allocation of the same passes could have delivered.
//!
//! A pass delivers while the visitor is inside the spot (its truth) and both radios are on (the
//! windows the owner and the visitor fired), at the link rate of [`LinkModel`] along the
//! visitor's planned route through the announced spot. A visitor's radio serves one spot at a
//! time: where two of its delivering intervals overlap, the later one counts only from where
//! the earlier ended. Utilisation is the delivered time over the time some visitor was inside
//! each beam's spot (the union of the true stays, beam by beam): what the beams could have
//! carried.
//!
//! The offline optimum takes every pass that was proposed, with the window its visitor
//! proposed (read from a first-come run, in which every pass within the horizon is proposed),
//! and finds the subset worth the most in which no two windows of one spot overlap (guards
//! included, as the owner requires) and no two stays of one visitor contend for its radio
//! ([`stays_contend`]): a maximum-weight independent set of the conflict graph, solved exactly
//! ([`best_independent`]).

use std::collections::{BTreeMap, BTreeSet};

use ultraspot_coordination::allocation::value::stay_bits;
use ultraspot_coordination::allocation::{LinkModel, best_independent, stays_contend};
use ultraspot_coordination::negotiation::Span;
use ultraspot_coordination::ranking::receiver_at;
use ultraspot_coordination::route::Route;
use ultraspot_protocol::lifecycle::{Role, ScheduleChange};
use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{BodyVector, CommonTime, SpotAnnouncement, SpotRef, TriggerEdge, UavId, Window};

use crate::live::{LiveFlight, LivePass};
use crate::scenario::Scenario;

/// What a set of passes delivered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Delivery {
    /// True passes.
    pub passes: usize,
    /// Passes that delivered anything.
    pub served: usize,
    /// Data delivered, bits.
    pub bits: f64,
    /// Time both radios were on with the visitor inside, s (each visitor's radio counted once).
    pub delivered_s: f64,
    /// Time some visitor was inside each beam's spot, summed over the beams, s.
    pub opportunity_s: f64,
}

impl Delivery {
    /// Share of the beams' opportunity used, 0–1.
    pub fn utilisation(&self) -> f64 {
        if self.opportunity_s > 0.0 { self.delivered_s / self.opportunity_s } else { 0.0 }
    }

    pub fn add(&mut self, other: &Delivery) {
        self.passes += other.passes;
        self.served += other.served;
        self.bits += other.bits;
        self.delivered_s += other.delivered_s;
        self.opportunity_s += other.opportunity_s;
    }
}

/// Why a flight cannot be scored.
#[derive(Debug, thiserror::Error)]
pub enum ContentionError {
    #[error("the route of {0} cannot be built from the scenario")]
    Route(UavId),
    #[error("no announcement of {}/{} in the records", .0.owner, .0.spot)]
    Spot(SpotRef),
}

/// The link rate of each true pass, bit/s on average over its stay, and the spots announced.
struct Rates {
    spots: BTreeMap<SpotRef, SpotAnnouncement>,
    /// Each UAV's route and its receiver's mount (body frame, m).
    routes: BTreeMap<UavId, (Route, BodyVector)>,
    link: LinkModel,
}

impl Rates {
    fn new(scenario: &Scenario, records: &[LogRecord], link: &LinkModel) -> Result<Rates, ContentionError> {
        let mut spots = BTreeMap::new();
        for record in records {
            if let LogRecord::Spot(spot) = record {
                spots.entry(spot.spot_ref()).or_insert_with(|| spot.clone());
            }
        }
        let start = scenario.timebase().time(0.0);
        let mut routes = BTreeMap::new();
        for uav in &scenario.uavs {
            let settings = ultraspot_sim::agents::node_settings(scenario, &uav.id)
                .ok_or_else(|| ContentionError::Route(uav.id.clone()))?;
            let route =
                Route::new(&settings.route, start).map_err(|_| ContentionError::Route(uav.id.clone()))?;
            routes.insert(uav.id.clone(), (route, settings.receiver));
        }
        Ok(Rates { spots, routes, link: link.clone() })
    }

    /// Bits per second over `truth`'s stay.
    fn rate_bps(&self, truth: &Truth) -> Result<f64, ContentionError> {
        let spot = self.spots.get(&truth.spot).ok_or_else(|| ContentionError::Spot(truth.spot.clone()))?;
        let (route, receiver) =
            self.routes.get(&truth.uav).ok_or_else(|| ContentionError::Route(truth.uav.clone()))?;
        let bits = stay_bits(&self.link, spot, spot.centre, truth.entry_time, truth.exit_time, |t| {
            receiver_at(route, receiver, t)
        });
        let dwell_s = truth.exit_time.secs_since(truth.entry_time);
        Ok(if dwell_s > 0.0 { bits / dwell_s } else { 0.0 })
    }
}

/// One stretch of delivery: the visitor inside with both radios on.
struct Stretch {
    visitor: UavId,
    start: CommonTime,
    end: CommonTime,
    rate_bps: f64,
}

/// Adds up `stretches`, each visitor's radio serving one at a time (the earlier first).
fn total(mut stretches: Vec<Stretch>, passes: usize, opportunity_s: f64) -> Delivery {
    stretches.sort_by(|a, b| (&a.visitor, a.start, a.end).cmp(&(&b.visitor, b.start, b.end)));
    let mut delivery = Delivery { passes, opportunity_s, ..Delivery::default() };
    let mut busy: BTreeMap<UavId, CommonTime> = BTreeMap::new();
    for s in stretches {
        let from = busy.get(&s.visitor).map_or(s.start, |until| s.start.max(*until));
        if s.end > from {
            let secs = s.end.secs_since(from);
            delivery.served += 1;
            delivery.delivered_s += secs;
            delivery.bits += secs * s.rate_bps;
            busy.insert(s.visitor.clone(), s.end);
        }
    }
    delivery
}

/// Σ over the beams of the union of the true stays in them, s.
fn opportunity_s(truths: &[&Truth]) -> f64 {
    let mut by_spot: BTreeMap<&SpotRef, Vec<(CommonTime, CommonTime)>> = BTreeMap::new();
    for t in truths {
        by_spot.entry(&t.spot).or_default().push((t.entry_time, t.exit_time));
    }
    by_spot
        .into_values()
        .map(|mut stays| {
            stays.sort();
            let (mut sum, mut until) = (0.0, CommonTime::EPOCH);
            for (entry, exit) in stays {
                let from = entry.max(until);
                if exit > from {
                    sum += exit.secs_since(from);
                    until = exit;
                }
            }
            sum
        })
        .sum()
}

/// What the windows fired in `flight` delivered over the passes of `records` (a simulation
/// of `scenario`).
pub fn delivered(
    scenario: &Scenario,
    records: &[LogRecord],
    flight: &LiveFlight,
    link: &LinkModel,
) -> Result<Delivery, ContentionError> {
    let rates = Rates::new(scenario, records, link)?;
    let truths: Vec<&Truth> = flight.passes.iter().map(|p| &p.truth).collect();
    let mut stretches = Vec::new();
    for pass in &flight.passes {
        let LivePass { truth, fired: Some((von, voff)), owner_fired: Some((oon, ooff)), .. } = pass else {
            continue;
        };
        let (start, end) = (truth.entry_time.max(*von).max(*oon), truth.exit_time.min(*voff).min(*ooff));
        if end > start {
            stretches.push(Stretch {
                visitor: truth.uav.clone(),
                start,
                end,
                rate_bps: rates.rate_bps(truth)?,
            });
        }
    }
    Ok(total(stretches, truths.len(), opportunity_s(&truths)))
}

/// A pass the optimum may serve: its true stay, the window proposed for it, what it delivers.
struct Candidate {
    truth: Truth,
    window: Window,
    bits: f64,
    stretch: (CommonTime, CommonTime),
}

/// The most the passes of `first_come` (a first-come flight of `records`) could have delivered
/// with the windows proposed for them: see the module's documentation. Also the number of
/// passes whose window or stay conflicts with another's (0: nothing contends).
pub fn optimum(
    scenario: &Scenario,
    records: &[LogRecord],
    first_come: &LiveFlight,
    link: &LinkModel,
) -> Result<(Delivery, usize), ContentionError> {
    let rates = Rates::new(scenario, records, link)?;
    let mut proposed: BTreeMap<(UavId, SpotRef), Window> = BTreeMap::new();
    for record in &first_come.records {
        if let LogRecord::Schedule(r) = record
            && r.role == Role::Visitor
            && let ScheduleChange::Proposed { window, .. } = &r.change
        {
            proposed.entry((window.visitor.clone(), window.spot.clone())).or_insert_with(|| window.clone());
        }
    }
    let mut options = Vec::new();
    for pass in &first_come.passes {
        let Some(window) = proposed.get(&(pass.truth.uav.clone(), pass.truth.spot.clone())) else { continue };
        let (start, end) =
            (pass.truth.entry_time.max(window.on_time), pass.truth.exit_time.min(window.off_time));
        let secs = if end > start { end.secs_since(start) } else { 0.0 };
        options.push(Candidate {
            truth: pass.truth.clone(),
            window: window.clone(),
            bits: secs * rates.rate_bps(&pass.truth)?,
            stretch: (start, end),
        });
    }
    let conflicts = |a: &Candidate, b: &Candidate| {
        let beam = a.truth.spot == b.truth.spot && Span::of(&a.window).overlaps(&Span::of(&b.window));
        let radio = a.truth.uav == b.truth.uav
            && stays_contend(
                &Span { start: a.truth.entry_time, end: a.truth.exit_time },
                &Span { start: b.truth.entry_time, end: b.truth.exit_time },
            );
        beam || radio
    };
    let n = options.len();
    let contended = (0..n).filter(|&i| (0..n).any(|j| j != i && conflicts(&options[i], &options[j]))).count();
    let weights: Vec<f64> = options.iter().map(|o| o.bits).collect();
    let chosen = best_independent(&weights, |i, j| conflicts(&options[i], &options[j]));
    let stretches = chosen
        .iter()
        .map(|&i| &options[i])
        .filter(|o| o.stretch.1 > o.stretch.0)
        .map(|o| Stretch {
            visitor: o.truth.uav.clone(),
            start: o.stretch.0,
            end: o.stretch.1,
            rate_bps: o.bits / o.stretch.1.secs_since(o.stretch.0),
        })
        .collect();
    let truths: Vec<&Truth> = first_come.passes.iter().map(|p| &p.truth).collect();
    Ok((total(stretches, truths.len(), opportunity_s(&truths)), contended))
}

/// What the agents of a flight allocated and committed, from their records: the schedules an
/// owner reserved (an `accepted` record on the owner's side), and of those the ones its visitor
/// armed; and every trigger that fired outside the span of the window it was armed for, or
/// after its schedule had ended on that UAV (but the switch-off of a window switched on
/// before), each described.
#[derive(Debug, Clone, Default)]
pub struct Commitments {
    pub allocated: usize,
    pub committed: usize,
    pub violations: Vec<String>,
}

pub fn commitments(flight: &LiveFlight) -> Commitments {
    let mut allocated: BTreeSet<(UavId, String)> = BTreeSet::new();
    // Schedule ids are the visitor's own: (UAV, visitor, schedule, epoch) names one window.
    let mut armed: BTreeMap<(UavId, UavId, String, u32), Window> = BTreeMap::new();
    let mut visitor_armed: BTreeSet<(UavId, String)> = BTreeSet::new();
    let mut ended: BTreeMap<(UavId, UavId, String), CommonTime> = BTreeMap::new();
    let mut switched_on: BTreeSet<(UavId, UavId, String)> = BTreeSet::new();
    let mut out = Commitments::default();
    for record in &flight.records {
        match record {
            LogRecord::Schedule(r) => {
                let key = (r.change.step().visitor.clone(), r.change.schedule().as_str().to_owned());
                if r.role == Role::Owner && matches!(r.change, ScheduleChange::Accepted { .. }) {
                    allocated.insert(key.clone());
                }
                if r.change.ends_schedule() {
                    ended.entry((r.uav.clone(), key.0, key.1)).or_insert(r.time);
                }
            }
            LogRecord::Armed(a) => {
                let w = &a.window;
                armed.insert(
                    (a.uav.clone(), w.visitor.clone(), w.schedule.as_str().to_owned(), w.epoch),
                    w.clone(),
                );
                if a.uav == w.visitor {
                    visitor_armed.insert((w.visitor.clone(), w.schedule.as_str().to_owned()));
                }
            }
            LogRecord::Fired(e) => {
                let schedule = (e.uav.clone(), e.visitor.clone(), e.schedule.as_str().to_owned());
                let key = (schedule.0.clone(), schedule.1.clone(), schedule.2.clone(), e.epoch);
                let Some(window) = armed.get(&key) else {
                    out.violations.push(format!("{} fired {} epoch {} unarmed", e.uav, e.schedule, e.epoch));
                    continue;
                };
                if !Span::of(window).contains(e.actual_time) {
                    out.violations
                        .push(format!("{} fired {:?} of {} outside its window", e.uav, e.edge, e.schedule));
                }
                let off_of_on = e.edge == TriggerEdge::Off && switched_on.contains(&schedule);
                if ended.get(&schedule).is_some_and(|t| *t < e.actual_time) && !off_of_on {
                    out.violations.push(format!("{} fired {} after it ended", e.uav, e.schedule));
                }
                if e.edge == TriggerEdge::On {
                    switched_on.insert(schedule);
                }
            }
            _ => {}
        }
    }
    out.allocated = allocated.len();
    out.committed = allocated.iter().filter(|key| visitor_armed.contains(key)).count();
    out
}
