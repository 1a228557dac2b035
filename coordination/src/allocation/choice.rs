//! Which of the contending passes to serve: the most weight without conflicts.

use std::collections::BTreeSet;

use crate::negotiation::Span;

/// A pass that wants a beam (or a radio) over `span`, worth `weight`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub span: Span,
    pub weight: f64,
}

/// The indices (ascending) of the subset of `candidates` with the largest total weight whose
/// spans do not overlap pairwise (spans that only touch do not overlap, as
/// [`Span::overlaps`]). Exact: weighted interval scheduling by dynamic programming over the
/// spans sorted by end, O(n log n). Between equal totals the one with more passes wins, so a
/// pass that contends with nothing is always in, whatever its weight.
pub fn best_disjoint(candidates: &[Candidate]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by_key(|&i| (candidates[i].span.end, candidates[i].span.start, i));
    let ends: Vec<_> = order.iter().map(|&i| candidates[i].span.end).collect();
    // best[j]: the best (total, count) over the first j spans by end.
    let mut best: Vec<(f64, usize)> = vec![(0.0, 0); order.len() + 1];
    let mut compatible = vec![0; order.len()];
    for (j, &i) in order.iter().enumerate() {
        // The spans ending no later than this one starts.
        compatible[j] = ends[..j].partition_point(|end| *end <= candidates[i].span.start);
        let (total, count) = best[compatible[j]];
        let with = (total + candidates[i].weight.max(0.0), count + 1);
        best[j + 1] = if better(with, best[j]) { with } else { best[j] };
    }
    let mut chosen = Vec::new();
    let mut j = order.len();
    while j > 0 {
        let (total, count) = best[compatible[j - 1]];
        let with = (total + candidates[order[j - 1]].weight.max(0.0), count + 1);
        if best[j] == with && better(with, best[j - 1]) {
            chosen.push(order[j - 1]);
            j = compatible[j - 1];
        } else {
            j -= 1;
        }
    }
    chosen.sort_unstable();
    chosen
}

/// More weight, or as much with more passes.
fn better(a: (f64, usize), b: (f64, usize)) -> bool {
    a.0 > b.0 || (a.0 == b.0 && a.1 > b.1)
}

/// The indices (ascending) of the subset of candidates worth the most in which no two
/// `conflicts`, for a conflict that is not an overlap of intervals (weights ≥ 0). Exact: each connected component by branch and bound (include or exclude the vertex with
/// the most neighbours left; prune when even all that is left could not beat the best).
pub fn best_independent(weights: &[f64], conflicts: impl Fn(usize, usize) -> bool) -> Vec<usize> {
    let neighbours: Vec<BTreeSet<usize>> = (0..weights.len())
        .map(|i| (0..weights.len()).filter(|&j| j != i && conflicts(i, j)).collect())
        .collect();
    let mut seen = vec![false; weights.len()];
    let mut chosen = Vec::new();
    for root in 0..weights.len() {
        if seen[root] {
            continue;
        }
        let mut component = Vec::new();
        let mut stack = vec![root];
        seen[root] = true;
        while let Some(v) = stack.pop() {
            component.push(v);
            for &u in &neighbours[v] {
                if !seen[u] {
                    seen[u] = true;
                    stack.push(u);
                }
            }
        }
        let mut best = ((f64::NEG_INFINITY, 0), Vec::new());
        branch(weights, &neighbours, component.into_iter().collect(), (0.0, 0), &mut Vec::new(), &mut best);
        chosen.extend(best.1);
    }
    chosen.sort_unstable();
    chosen
}

fn branch(
    weights: &[f64],
    neighbours: &[BTreeSet<usize>],
    left: BTreeSet<usize>,
    sum: (f64, usize),
    taken: &mut Vec<usize>,
    best: &mut ((f64, usize), Vec<usize>),
) {
    let rest: f64 = left.iter().map(|&v| weights[v].max(0.0)).sum();
    if !better((sum.0 + rest, sum.1 + left.len()), best.0) {
        return;
    }
    let degree = |v: usize| neighbours[v].iter().filter(|u| left.contains(u)).count();
    let pivot = left.iter().copied().max_by_key(|&v| (degree(v), std::cmp::Reverse(v)));
    let Some(pivot) = pivot.filter(|&v| degree(v) > 0) else {
        // Nothing left contends: take it all (the bound above is this, and beat the best).
        let mut with = taken.clone();
        with.extend(left.iter().copied());
        *best = ((sum.0 + rest, sum.1 + left.len()), with);
        return;
    };
    let mut without_pivot_and_neighbours = left.clone();
    without_pivot_and_neighbours.remove(&pivot);
    for u in &neighbours[pivot] {
        without_pivot_and_neighbours.remove(u);
    }
    taken.push(pivot);
    let with = (sum.0 + weights[pivot].max(0.0), sum.1 + 1);
    branch(weights, neighbours, without_pivot_and_neighbours, with, taken, best);
    taken.pop();
    let mut without_pivot = left;
    without_pivot.remove(&pivot);
    branch(weights, neighbours, without_pivot, sum, taken, best);
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ultraspot_protocol::CommonTime;

    use super::*;

    fn candidate(start: i64, end: i64, weight: f64) -> Candidate {
        Candidate { span: Span { start: CommonTime(start), end: CommonTime(end) }, weight }
    }

    #[test]
    fn one_long_pass_loses_to_the_two_it_blocks_when_they_are_worth_more() {
        let c = [candidate(0, 10, 5.0), candidate(0, 4, 3.0), candidate(4, 10, 3.0)];
        assert_eq!(best_disjoint(&c), vec![1, 2]);
        let c = [candidate(0, 10, 7.0), candidate(0, 4, 3.0), candidate(4, 10, 3.0)];
        assert_eq!(best_disjoint(&c), vec![0]);
    }

    #[test]
    fn passes_that_contend_with_nothing_are_served_whatever_their_worth() {
        let c = [candidate(0, 1, 0.0), candidate(2, 3, 0.0), candidate(2, 5, 1.0)];
        assert_eq!(best_disjoint(&c), vec![0, 2]);
        assert_eq!(best_disjoint(&[]), Vec::<usize>::new());
    }

    /// Every subset of up to 10 candidates, tried.
    fn exhaustive(c: &[Candidate]) -> f64 {
        (0u32..1 << c.len())
            .filter(|mask| {
                (0..c.len()).all(|i| {
                    (0..i).all(|j| {
                        mask & (1 << i) == 0 || mask & (1 << j) == 0 || !c[i].span.overlaps(&c[j].span)
                    })
                })
            })
            .map(|mask| (0..c.len()).filter(|i| mask & (1 << i) != 0).map(|i| c[i].weight).sum::<f64>())
            .fold(0.0, f64::max)
    }

    #[test]
    fn independent_sets_are_exact_for_any_conflict() {
        // A path a–b–c–d worth 3, 4, 3, 1: {a, c} = 6 beats {b, d} = 5 and {a, d} = 4.
        let edges = [(0, 1), (1, 2), (2, 3)];
        let conflicts = |i: usize, j: usize| edges.contains(&(i.min(j), i.max(j)));
        assert_eq!(best_independent(&[3.0, 4.0, 3.0, 1.0], conflicts), vec![0, 2]);
        // Two components are solved apart; a vertex without conflicts is always in.
        let edges = [(0, 1)];
        let conflicts = |i: usize, j: usize| edges.contains(&(i.min(j), i.max(j)));
        assert_eq!(best_independent(&[1.0, 2.0, 0.0], conflicts), vec![1, 2]);
    }

    proptest! {
        #[test]
        fn matches_exhaustive_search(spans in proptest::collection::vec((0i64..50, 1i64..20, 0u32..100), 0..10)) {
            let c: Vec<Candidate> =
                spans.iter().map(|&(start, len, w)| candidate(start, start + len, f64::from(w))).collect();
            let chosen = best_disjoint(&c);
            for (k, &i) in chosen.iter().enumerate() {
                for &j in &chosen[..k] {
                    prop_assert!(!c[i].span.overlaps(&c[j].span));
                }
            }
            let total: f64 = chosen.iter().map(|&i| c[i].weight).sum();
            prop_assert_eq!(total, exhaustive(&c));
            let independent = best_independent(
                &c.iter().map(|x| x.weight).collect::<Vec<_>>(),
                |i, j| c[i].span.overlaps(&c[j].span),
            );
            let total: f64 = independent.iter().map(|&i| c[i].weight).sum();
            prop_assert_eq!(total, exhaustive(&c));
        }
    }
}
