//! Beam time allocated for the most data delivered (sans I/O).
//!
//! An owner's beam serves one visitor at a time, and a visitor's 60 GHz radio one spot at a
//! time. With [`Policy::Value`] each proposal carries what its pass is worth
//! ([`value::pass_value`]: the stay's data over the [`link::LinkModel`], times the chance the
//! window covers it); an owner holds new proposals undecided until
//! [`AllocationConfig::decision_lead_ns`] before their switch-on and then serves, on each
//! spot, the subset of non-overlapping windows with the largest total weight
//! ([`choice::best_disjoint`]); a visitor proposes, among the passes of its route that would
//! hold its radio at the same time, the subset worth most. Where nothing contends every
//! proposal is served as it was asked, as under [`Policy::FirstCome`] (today's rule: the first
//! request holds the beam).

pub mod choice;
pub mod link;
pub mod value;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::{CommonTime, UavId};

pub use choice::{Candidate, best_disjoint, best_independent};

use crate::negotiation::Span;
pub use link::LinkModel;

/// Who gets a contended beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// The first request holds the beam; a later overlapping one is refused or countered.
    FirstCome,
    /// The most expected data: proposals are decided together, by their value.
    #[default]
    Value,
}

/// What "most" means among visitors (`[allocation] fairness`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fairness {
    /// The largest total of expected data.
    #[default]
    Total,
    /// Proportional fairness: a pass is weighted by ln(1 + value / (served + one second of the
    /// beam)), where `served` is what this owner already committed to the visitor (decaying
    /// over [`AllocationConfig::fairness_memory_ns`]). The sum of these weights approximates the
    /// sum of the logarithms of what each visitor gets, whose maximum is the proportionally
    /// fair share: a visitor served a lot yields to one served little.
    ProportionalFair,
}

/// How beam time is allocated (`[allocation]` of `agent.toml`); spans in ns.
#[derive(Debug, Clone, PartialEq)]
pub struct AllocationConfig {
    pub policy: Policy,
    pub fairness: Fairness,
    /// An owner decides a proposal this long before the window's switch-on, ns (at once when
    /// it arrives later). Visitors propose once the entry is within their negotiation horizon
    /// (20 s), so by then every pass that overlaps it has been proposed; 10 s leaves the
    /// commit, under loss, seconds to get through, and the window revisions that follow.
    pub decision_lead_ns: i64,
    /// A visitor weighs the passes entering its negotiation horizon against those this much
    /// beyond it, ns: a pass just beyond the horizon may overlap one inside it.
    pub lookahead_ns: i64,
    /// How long what an owner served a visitor counts for proportional fairness, ns (the time
    /// constant of its exponential decay).
    pub fairness_memory_ns: i64,
    /// Weights by peer: on an owner, each visitor's; on a visitor, each owner's. Absent: 1.
    pub priorities: BTreeMap<UavId, f64>,
    pub link: LinkModel,
}

impl Default for AllocationConfig {
    fn default() -> Self {
        AllocationConfig {
            policy: Policy::default(),
            fairness: Fairness::default(),
            decision_lead_ns: 10 * NANOS_PER_SEC,
            lookahead_ns: 10 * NANOS_PER_SEC,
            fairness_memory_ns: 600 * NANOS_PER_SEC,
            priorities: BTreeMap::new(),
            link: LinkModel::default(),
        }
    }
}

impl AllocationConfig {
    /// The weight of `peer`'s passes.
    pub fn priority(&self, peer: &UavId) -> f64 {
        self.priorities.get(peer).copied().unwrap_or(1.0)
    }
}

/// Whether two stays of one visitor contend for its radio: when they overlap by more than half
/// of the shorter one. The radio is inside one spot at a time, but it hands over: of two spots
/// that overlap a little along the route it serves the first and then the second, and loses
/// only the overlap; of two that overlap mostly it can serve only one.
pub fn stays_contend(a: &Span, b: &Span) -> bool {
    let overlap_ns = a.end.min(b.end).nanos_since(a.start.max(b.start));
    let shorter_ns = a.end.nanos_since(a.start).min(b.end.nanos_since(b.start));
    overlap_ns > 0 && 2 * overlap_ns > shorter_ns
}

/// What an owner has committed to each visitor, bits, decaying with time: the memory
/// [`Fairness::ProportionalFair`] weighs by. Visitors whose share has decayed below a bit are
/// forgotten, so the ledger holds only those served within a few memory spans.
#[derive(Debug, Clone, Default)]
pub struct Ledger {
    served: BTreeMap<UavId, (f64, CommonTime)>,
}

impl Ledger {
    /// What `visitor` has been served, as of `now`, bits.
    pub fn served(&self, visitor: &UavId, now: CommonTime, memory_ns: i64) -> f64 {
        self.served.get(visitor).map_or(0.0, |&(bits, at)| decayed(bits, at, now, memory_ns))
    }

    /// `bits` more committed to `visitor` at `now`.
    pub fn add(&mut self, visitor: &UavId, bits: f64, now: CommonTime, memory_ns: i64) {
        let held = self.served(visitor, now, memory_ns);
        self.served.insert(visitor.clone(), (held + bits, now));
        self.served.retain(|_, &mut (bits, at)| decayed(bits, at, now, memory_ns) >= 1.0);
    }
}

fn decayed(bits: f64, at: CommonTime, now: CommonTime, memory_ns: i64) -> f64 {
    let age_ns = now.nanos_since(at).max(0) as f64;
    bits * (-age_ns / memory_ns.max(1) as f64).exp()
}

/// The weight an owner gives a proposal worth `value_bits` from a visitor of `priority`
/// already served `served_bits`, under `fairness`; `beam_second_bits` is what one second of
/// the beam carries at most (the proportional-fair floor).
pub fn weight(
    fairness: Fairness,
    value_bits: f64,
    priority: f64,
    served_bits: f64,
    beam_second_bits: f64,
) -> f64 {
    let weighted = value_bits.max(0.0) * priority.max(0.0);
    match fairness {
        Fairness::Total => weighted,
        Fairness::ProportionalFair => (weighted / (served_bits.max(0.0) + beam_second_bits.max(1.0))).ln_1p(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportional_fairness_lets_a_visitor_served_little_outbid_one_served_much() {
        let second = 4.62e9;
        // Two passes of the same worth: the one whose visitor has had ten passes loses.
        let fresh = weight(Fairness::ProportionalFair, 8.0e9, 1.0, 0.0, second);
        let served = weight(Fairness::ProportionalFair, 8.0e9, 1.0, 10.0 * 8.0e9, second);
        assert!(fresh > served);
        // Under the total, both weigh what they are worth.
        assert_eq!(weight(Fairness::Total, 8.0e9, 1.0, 8.0e10, second), 8.0e9);
        assert_eq!(weight(Fairness::Total, 8.0e9, 2.0, 0.0, second), 1.6e10);
    }

    #[test]
    fn what_a_visitor_was_served_fades_over_the_memory_and_is_then_forgotten() {
        let v = UavId::new("v").unwrap_or_else(|e| panic!("{e}"));
        let mut ledger = Ledger::default();
        let memory = 600 * NANOS_PER_SEC;
        ledger.add(&v, 1000.0, CommonTime(0), memory);
        let later = CommonTime(memory);
        assert!((ledger.served(&v, later, memory) - 1000.0 / std::f64::consts::E).abs() < 1e-9);
        let other = UavId::new("w").unwrap_or_else(|e| panic!("{e}"));
        ledger.add(&other, 1.0, CommonTime(20 * memory), memory);
        assert_eq!(ledger.served.len(), 1);
    }
}
