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

use std::collections::HashMap;

use rayon::prelude::*;

use super::spline::Spline;
use candidates::{Buckets, Candidate, window_candidates};
pub use cuts::separating_cuts;
pub use p1::{CHECK_TOL, P1Report, P1Violation, check_p1, check_p1_with, p1_radius};
use pair::pair_min;
use segment::{Outside, Segment, window_segments};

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

/// Pair minima evaluated per parallel batch when searching for the closest
/// pair in order of lower bound.
const MIN_BATCH: usize = 256;

/// About how many segments (and per-bucket boxes) one window of buckets
/// holds at once: separation's memory (64 + 40 bytes each), whatever the
/// fleet's length.
const SEGMENTS_PER_WINDOW: usize = 1 << 20;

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
    /// Per window of time (see [`Separation::windowed`]), one sweep at
    /// `within_cells` gives the candidate pairs with a lower bound each.
    /// Those with a bound under `below` are searched for the close pairs.
    /// The closest pair is then the closest of them if any is below `below`
    /// (any other pair is ≥ `below`); otherwise the candidates are
    /// evaluated in order of their bound, in batches, until the next bound
    /// exceeds the best distance found (plus [`PRUNE_SLACK`]): a pair never
    /// evaluated is farther than the best, so the result is the minimum
    /// over all.
    pub fn new(splines: &[&Spline], below: f64, within_cells: f64) -> Self {
        Self::windowed(splines, below, within_cells, Search::default())
    }

    /// [`Separation::new`] with its batch and window sizes, and whether to
    /// search for the closest pair at all.
    ///
    /// The fleet's time is cut into windows of whole buckets, taken in time
    /// order; a window holds the segments touching it (computed from the
    /// pieces there, then dropped: memory for about
    /// [`SEGMENTS_PER_WINDOW`] segments, not the fleet's), its candidate
    /// pairs, and searches only the segment pairs whose common time starts
    /// in it, each pair's search going on from where the earlier windows
    /// left it ([`pair_min`]), so it is the whole paths' search. The
    /// closest-pair search runs per window with the fleet's best so far
    /// carried over, until a close pair is found (then the closest pair is
    /// the closest close pair, searched again at `within_cells`).
    fn windowed(splines: &[&Spline], below: f64, within_cells: f64, search: Search) -> Self {
        assert!(
            below <= within_cells,
            "below {below} > within {within_cells}"
        );
        let reach = below + PRUNE_SLACK;
        let mut windows = Windows::new(splines, search.window);
        // Each pair's search so far, over the windows before: the close
        // pairs' (at `below`) and the closest pair's (at `within_cells`).
        let mut near: HashMap<(usize, usize), PairMin> = HashMap::new();
        let mut far: HashMap<(usize, usize), PairMin> = HashMap::new();
        let mut best: Option<PairMin> = None;
        let mut any_close = false;
        for (k0, k1) in windows.all() {
            windows.fill((k0, k1), None);
            let paths = windows.paths();
            let owns = |t: f64| (k0..k1).contains(&windows.buckets.of(t));
            let exact = |state: &HashMap<(usize, usize), PairMin>,
                         &(i, j, _): &Candidate,
                         within: f64,
                         cap: f64| {
                let from = state.get(&(i, j)).copied();
                pair_min((i, paths[i]), (j, paths[j]), within, cap, (from, owns))
                    .map(|m| ((i, j), m))
            };
            let candidates = window_candidates(&paths, windows.buckets, (k0, k1), within_cells);
            let found: Vec<_> = candidates
                .par_iter()
                .filter(|c| c.2 < reach)
                .filter_map(|c| exact(&near, c, below, below))
                .collect();
            any_close |= found.iter().any(|(_, m)| m.distance < below);
            near.extend(found);
            if !search.min || any_close {
                continue;
            }
            let mut order = candidates;
            order
                .par_sort_unstable_by(|a, b| a.2.total_cmp(&b.2).then((a.0, a.1).cmp(&(b.0, b.1))));
            for batch in order.chunks(search.batch) {
                let beyond = |c: &Candidate| best.is_some_and(|b| c.2 > b.distance + PRUNE_SLACK);
                if beyond(&batch[0]) {
                    break;
                }
                // Pairs that cannot beat the best so far need not be exact.
                let cap = best.map_or(f64::INFINITY, |b| b.distance);
                let found: Vec<_> = batch
                    .par_iter()
                    .filter(|c| !beyond(c))
                    .filter_map(|c| exact(&far, c, within_cells, cap))
                    .collect();
                let least = found.iter().map(|f| f.1).min_by(closer);
                best = best.into_iter().chain(least).min_by(closer);
                far.extend(found);
            }
        }
        let mut close: Vec<PairMin> = near.into_values().filter(|m| m.distance < below).collect();
        close.sort_unstable_by_key(|m| (m.i, m.j));
        let min = if close.is_empty() {
            best
        } else if search.min {
            // Any other pair is ≥ `below`: the closest pair is the closest
            // close pair, as the full search at `within_cells` gives it.
            windows.closest_of(&close, within_cells)
        } else {
            None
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
    Separation::new(splines, 0.0, within_cells).min()
}

/// Every pair whose exact closest approach (both outside the terminal
/// cell) is below `below` cells, with where it happens.
pub fn close_pairs(splines: &[&Spline], below: f64) -> Vec<PairMin> {
    let search = Search {
        min: false,
        ..Search::default()
    };
    Separation::windowed(splines, below, below, search).close
}

/// The fleet's time as windows of whole buckets, in time order, and the
/// segments of the current one (see [`window_segments`]).
struct Windows<'a> {
    splines: &'a [&'a Spline],
    horizon: f64,
    buckets: Buckets,
    width: usize,
    cursors: Vec<usize>,
    segments: Vec<Vec<Segment>>,
}

impl<'a> Windows<'a> {
    /// `width` buckets a window; `None`: about [`SEGMENTS_PER_WINDOW`]
    /// segments (one a vehicle and bucket).
    fn new(splines: &'a [&'a Spline], width: Option<usize>) -> Self {
        let horizon = splines.iter().map(|s| s.end_time()).fold(0.0, f64::max);
        let buckets = Buckets::up_to(horizon);
        let width = width
            .unwrap_or(SEGMENTS_PER_WINDOW / splines.len().max(1))
            .clamp(1, buckets.count());
        Windows {
            splines,
            horizon,
            buckets,
            width,
            cursors: vec![0; splines.len()],
            segments: vec![Vec::new(); splines.len()],
        }
    }

    /// Every window's buckets k0..k1, in order.
    fn all(&self) -> Vec<(usize, usize)> {
        let n = self.buckets.count();
        (0..n)
            .step_by(self.width)
            .map(|k0| (k0, (k0 + self.width).min(n)))
            .collect()
    }

    /// Makes the window `k0..k1` (after the ones before it) the current one,
    /// for the vehicles `used` marks (all if `None`).
    fn fill(&mut self, window: (usize, usize), used: Option<&[bool]>) {
        let (horizon, buckets) = (self.horizon, self.buckets);
        self.segments
            .par_iter_mut()
            .zip(&mut self.cursors)
            .zip(self.splines)
            .enumerate()
            .filter(|(v, _)| used.is_none_or(|u| u[*v]))
            .for_each(|(_, ((out, at), &spline))| {
                window_segments(spline, horizon, buckets, window, at, out)
            });
    }

    /// The current window's paths.
    fn paths(&self) -> Vec<Outside<'_>> {
        self.splines
            .iter()
            .zip(&self.segments)
            .map(|(&spline, s)| Outside {
                spline,
                segments: s,
            })
            .collect()
    }

    /// The closest of the pairs `close` (their whole searches at `within`,
    /// from the first window on), ties to the lowest (i, j). A pair is
    /// searched in every window, also where it is no candidate: its box
    /// tests skip those segment pairs, as in the whole search.
    fn closest_of(mut self, close: &[PairMin], within: f64) -> Option<PairMin> {
        let mut used = vec![false; self.splines.len()];
        for m in close {
            (used[m.i], used[m.j]) = (true, true);
        }
        self.cursors.fill(0);
        let mut state: Vec<Option<PairMin>> = vec![None; close.len()];
        for (k0, k1) in self.all() {
            self.fill((k0, k1), Some(&used));
            let paths = self.paths();
            let buckets = self.buckets;
            let owns = |t: f64| (k0..k1).contains(&buckets.of(t));
            state.par_iter_mut().zip(close).for_each(|(st, m)| {
                let (a, b) = ((m.i, paths[m.i]), (m.j, paths[m.j]));
                *st = pair_min(a, b, within, f64::INFINITY, (*st, owns));
            });
        }
        state.into_iter().flatten().min_by(closer)
    }
}

/// How [`Separation::windowed`] searches.
#[derive(Debug, Clone, Copy)]
struct Search {
    /// Pair minima per parallel batch of the closest-pair search.
    batch: usize,
    /// Buckets per window; `None`: about [`SEGMENTS_PER_WINDOW`] segments.
    window: Option<usize>,
    /// Whether to search for the closest pair (else only the close pairs).
    min: bool,
}

impl Default for Search {
    fn default() -> Self {
        Search {
            batch: MIN_BATCH,
            window: None,
            min: true,
        }
    }
}
