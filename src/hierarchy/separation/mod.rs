//! Continuous-time separation of Level 1 paths: the exact certificate, the
//! predicate P1, and the constraints that make a fleet's splines meet
//! ρ + 2ε. Pure: depends on [`super::spline`] and rayon only.
//!
//! # The certificate
//! On every common time interval of two piecewise cubics the squared
//! distance is a polynomial of degree ≤ 6; its minimum is found exactly from
//! the real roots of its derivative ([`super::spline::poly`]). A pair counts
//! only while BOTH vehicles are outside the terminal cell (max(|x|,|y|) > 1/2):
//! docked vehicles leave the airspace. The times a path crosses the terminal
//! cell's border are roots of cubics too, so the "outside" sets are exact.
//! After its last knot a path stays at its last point.
//!
//! # Making plans meet ρ + 2ε
//! The cell and monotonicity constraints do not imply separation (two
//! vehicles crossing neighbouring cell borders at the same moment can come
//! arbitrarily close), so the fleet solve ([`super::spline::solve_fleet`])
//! runs a cutting-plane loop inside Level 1, leaving the discrete plan alone:
//! solve every vehicle; certify; for every pair whose exact closest approach
//! is below ρ + 2ε, add to each of the two vehicles a half-plane at the time t*
//! of closest approach, nᵀp_A(t*) ≥ nᵀm + (ρ + 2ε)/2 + μ and
//! −nᵀp_B(t*) ≥ −nᵀm + (ρ + 2ε)/2 + μ (m the midpoint, n the unit direction
//! from B to A, μ a small margin), which are linear in the Hermite knot
//! states; re-solve the vehicles that got cuts; repeat.
//!
//! Guarantee: a plan leaves Level 1 only if its exact certificate
//! ([`min_separation`]) is ≥ ρ + 2ε — the certificate is the proof, since it
//! is the minimum of the pairwise squared-distance polynomials over the
//! continuous time set where both vehicles are outside the terminal cell.
//! Each cut is a convex constraint, so every re-solve is still an exact
//! convex program; the cuts make the old closest approach infeasible, so the
//! violation cannot recur at the same time. What is NOT guaranteed is that
//! the loop succeeds: if the cuts make a vehicle infeasible or the rounds run
//! out, the fleet is refused as unsafe and nothing goes downstream.

mod candidates;
mod cuts;
mod p1;
mod pair;
mod segment;
#[cfg(test)]
mod tests;

use rayon::prelude::*;

use super::spline::Spline;
use candidates::candidate_pairs;
pub use cuts::separating_cuts;
pub use p1::{CHECK_TOL, P1Report, P1Violation, check_p1, check_p1_with, p1_radius};
use pair::pair_min;
use segment::{Outside, outside_segments};

/// The closest approach of two vehicles over continuous time.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PairMin {
    pub i: usize,
    pub j: usize,
    /// When (steps).
    pub t: f64,
    /// How close (cells).
    pub distance: f64,
}

/// The fleet's order on closest approaches: nearest first, ties to the
/// lowest (i, j), so the reported pair does not depend on thread timing.
fn closer(a: &PairMin, b: &PairMin) -> std::cmp::Ordering {
    a.distance
        .total_cmp(&b.distance)
        .then((a.i, a.j).cmp(&(b.i, b.j)))
}

/// Slack on the pruning tests (cells), so rounding in `hypot` can never
/// drop a pair the segment-level test would keep.
const PRUNE_SLACK: f64 = 1e-9;

/// Every path's segments outside the terminal cell, up to the fleet's horizon.
fn fleet_segments<'a>(splines: &[&'a Spline]) -> (Vec<Outside<'a>>, f64) {
    let horizon = splines.iter().map(|s| s.end_time()).fold(0.0, f64::max);
    let paths = splines
        .par_iter()
        .map(|&spline| Outside {
            spline,
            segments: outside_segments(spline, horizon),
        })
        .collect();
    (paths, horizon)
}

/// Pair minima evaluated per parallel batch when searching for the closest
/// pair in order of lower bound.
const MIN_BATCH: usize = 256;

/// A fleet's pairwise separation, computed once (segments, pruning, exact
/// pair minima) for both its readers, the separation loop of the fleet
/// solve (the pairs closer than ρ + 2ε) and P1 (the closest pair within a
/// wider radius, to report it even when it is safe).
#[derive(Debug, Clone)]
pub struct Separation {
    within: f64,
    /// Ordered by (i, j).
    close: Vec<PairMin>,
    min: Option<PairMin>,
}

impl Separation {
    /// The pairs closer than `below` cells, exactly as [`close_pairs`] finds
    /// them, and the closest pair as [`min_separation`] with `within_cells`
    /// finds it (`below` ≤ `within_cells`).
    ///
    /// One sweep at `within_cells` gives the candidate pairs with a lower
    /// bound each. Those with a bound under `below` are the ones
    /// [`close_pairs`] evaluates, and are evaluated the same way. The
    /// closest pair is then the closest of them if any is below `below` (any
    /// other pair is ≥ `below`); otherwise the candidates are evaluated in
    /// order of their bound, in batches, until the next bound exceeds the
    /// best distance found (plus [`PRUNE_SLACK`]): a pair never evaluated is
    /// farther than the best, so the result is the minimum over all.
    pub fn new(splines: &[&Spline], below: f64, within_cells: f64) -> Self {
        Self::batched(splines, below, within_cells, MIN_BATCH)
    }

    fn batched(splines: &[&Spline], below: f64, within_cells: f64, batch: usize) -> Self {
        assert!(
            below <= within_cells,
            "below {below} > within {within_cells}"
        );
        let (paths, horizon) = fleet_segments(splines);
        let candidates = candidate_pairs(&paths, horizon, within_cells);
        let reach = below + PRUNE_SLACK;
        let exact = |&(i, j, _): &(usize, usize, f64), within: f64, cap: f64| {
            pair_min(i, j, &paths[i], &paths[j], within, cap)
        };
        let close: Vec<PairMin> = candidates
            .par_iter()
            .filter(|c| c.2 < reach)
            .filter_map(|c| exact(c, below, below))
            .filter(|m| m.distance < below)
            .collect();
        let min = if close.is_empty() {
            let mut order = candidates;
            order
                .par_sort_unstable_by(|a, b| a.2.total_cmp(&b.2).then((a.0, a.1).cmp(&(b.0, b.1))));
            let mut best: Option<PairMin> = None;
            for batch in order.chunks(batch) {
                let beyond =
                    |c: &(usize, usize, f64)| best.is_some_and(|b| c.2 > b.distance + PRUNE_SLACK);
                if beyond(&batch[0]) {
                    break;
                }
                // Pairs that cannot beat the best so far need not be exact.
                let cap = best.map_or(f64::INFINITY, |b| b.distance);
                let found = batch
                    .par_iter()
                    .filter(|c| !beyond(c))
                    .filter_map(|c| exact(c, within_cells, cap))
                    .min_by(closer);
                best = best.into_iter().chain(found).min_by(closer);
            }
            best
        } else {
            // The closest pair as the full search at `within_cells` gives it.
            close
                .par_iter()
                .filter_map(|m| {
                    pair_min(
                        m.i,
                        m.j,
                        &paths[m.i],
                        &paths[m.j],
                        within_cells,
                        f64::INFINITY,
                    )
                })
                .min_by(closer)
        };
        Separation {
            within: within_cells,
            close,
            min,
        }
    }

    /// The radius the closest pair was searched within.
    pub fn within(&self) -> f64 {
        self.within
    }

    /// The closest pair, ties to the lowest (i, j); exact when nearer than
    /// [`Separation::within`], `None` if no pair comes that near.
    pub fn min(&self) -> Option<PairMin> {
        self.min
    }

    /// Every pair closer than the `below` it was computed for, with where
    /// it happens, ordered by (i, j).
    pub fn close_pairs(&self) -> &[PairMin] {
        &self.close
    }
}

/// The exact closest approach over all pairs of paths, counting only times
/// when both vehicles are outside the terminal cell. Pairs that never come
/// within `within_cells` of each other are skipped (their distance is
/// certified ≥ `within_cells` by bounding boxes); `None` if no pair does.
pub fn min_separation(splines: &[&Spline], within_cells: f64) -> Option<PairMin> {
    let (paths, horizon) = fleet_segments(splines);
    candidate_pairs(&paths, horizon, within_cells)
        .into_par_iter()
        .filter_map(|(i, j, _)| pair_min(i, j, &paths[i], &paths[j], within_cells, f64::INFINITY))
        .min_by(closer)
}

/// Every pair whose exact closest approach (both outside the terminal
/// cell) is below `below` cells, with where it happens.
pub fn close_pairs(splines: &[&Spline], below: f64) -> Vec<PairMin> {
    let (paths, horizon) = fleet_segments(splines);
    let mut out: Vec<PairMin> = candidate_pairs(&paths, horizon, below)
        .into_par_iter()
        .filter_map(|(i, j, _)| pair_min(i, j, &paths[i], &paths[j], below, below))
        .filter(|m| m.distance < below)
        .collect();
    out.sort_by_key(|m| (m.i, m.j));
    out
}
