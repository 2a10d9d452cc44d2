//! Continuous-time separation of Level 1 paths: the exact certificate, the
//! predicate P1, and the constraints that make a fleet's splines meet
//! ρ + 2ε. Pure: depends on [`super::spline`] only.
#![allow(clippy::needless_range_loop)] // per-axis loops over paired arrays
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

use rayon::prelude::*;

use super::spline::poly;
use super::spline::{Cut, Spline};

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

/// One maximal time interval on which a path is outside the terminal cell,
/// as a polynomial per axis in u = t − t0.
#[derive(Debug, Clone)]
struct Segment {
    t0: f64,
    t1: f64,
    c: [[f64; 4]; 2],
    lo: [f64; 2],
    hi: [f64; 2],
}

fn shift(c: &[f64; 4], s: f64) -> [f64; 4] {
    // Taylor coefficients of the cubic at s.
    [
        c[0] + s * (c[1] + s * (c[2] + s * c[3])),
        c[1] + s * (2.0 * c[2] + 3.0 * s * c[3]),
        c[2] + 3.0 * s * c[3],
        c[3],
    ]
}

/// The parts of a path outside the terminal cell, up to time `horizon`.
fn outside_segments(spline: &Spline, horizon: f64) -> Vec<Segment> {
    let mut out = Vec::new();
    let mut pieces: Vec<(f64, f64, [[f64; 4]; 2])> = spline
        .pieces
        .iter()
        .filter(|p| p.t1 > p.t0)
        .map(|p| (p.t0, p.t1, [p.coeffs(0), p.coeffs(1)]))
        .collect();
    let end = spline.end_time();
    if horizon > end {
        let last = spline.position(end);
        pieces.push((
            end,
            horizon,
            [[last[0], 0.0, 0.0, 0.0], [last[1], 0.0, 0.0, 0.0]],
        ));
    }
    for (t0, t1, c) in pieces {
        let h = t1 - t0;
        let mut cuts = vec![0.0, h];
        for a in 0..2 {
            for b in [-0.5, 0.5] {
                let mut q = c[a];
                q[0] -= b;
                if !clear_of_zero(&q, h) {
                    cuts.extend(poly::roots_in(&q, 0.0, h));
                }
            }
        }
        cuts.sort_by(f64::total_cmp);
        cuts.dedup();
        for w in cuts.windows(2) {
            let (ua, ub) = (w[0], w[1]);
            if ub <= ua {
                continue;
            }
            let mid = 0.5 * (ua + ub);
            let (x, y) = (poly::eval(&c[0], mid), poly::eval(&c[1], mid));
            if x.abs().max(y.abs()) <= 0.5 {
                continue;
            }
            let cc = [shift(&c[0], ua), shift(&c[1], ua)];
            let mut lo = [0.0; 2];
            let mut hi = [0.0; 2];
            for a in 0..2 {
                lo[a] = poly::min_on(&cc[a], 0.0, ub - ua).1;
                hi[a] = poly::max_on(&cc[a], 0.0, ub - ua).1;
            }
            out.push(Segment {
                t0: t0 + ua,
                t1: t0 + ub,
                c: cc,
                lo,
                hi,
            });
        }
    }
    out
}

/// Whether the cubic `q` (power basis) certainly has no root on [0, h], so
/// that `poly::roots_in` would find none: its Bernstein coefficients, whose
/// hull holds its values, are all of one sign and clear of 0 by far more
/// than any rounding of theirs or of Horner's rule (a margin of 1e-9 of the
/// coefficients' scale), so every value `roots_in` computes has that sign.
fn clear_of_zero(q: &[f64; 4], h: f64) -> bool {
    let bern = bernstein(q, h);
    let margin = 1e-9 * (q[0].abs() + h * (q[1].abs() + h * (q[2].abs() + h * q[3].abs())));
    bern.iter().all(|&b| b > margin) || bern.iter().all(|&b| b < -margin)
}

/// Whether the boxes of two segments are at least `bound` apart.
fn boxes_apart(a: &Segment, b: &Segment, bound: f64) -> bool {
    let dx = (b.lo[0] - a.hi[0]).max(a.lo[0] - b.hi[0]).max(0.0);
    let dy = (b.lo[1] - a.hi[1]).max(a.lo[1] - b.hi[1]).max(0.0);
    !gap_below(dx, dy, bound)
}

/// Exactly `gap(dx, dy) < bound`, mostly without the hypot call: the sum
/// of squares (relative error a few ulp, as is hypot's) decides unless it
/// is within 1e-12 of bound².
fn gap_below(dx: f64, dy: f64, bound: f64) -> bool {
    if dx >= bound || dy >= bound {
        return false; // hypot ≥ max(dx, dy), also after rounding
    }
    if dx == 0.0 || dy == 0.0 {
        return gap(dx, dy) < bound;
    }
    let (s, b2) = (dx * dx + dy * dy, bound * bound);
    if s < b2 * (1.0 - 1e-12) {
        true
    } else if s > b2 * (1.0 + 1e-12) {
        false
    } else {
        gap(dx, dy) < bound
    }
}

/// hypot(dx, dy) for gaps dx, dy ≥ 0, without the call when one is 0
/// (then the result is the other exactly, as hypot's).
fn gap(dx: f64, dy: f64) -> f64 {
    if dx == 0.0 {
        dy
    } else if dy == 0.0 {
        dx
    } else {
        dx.hypot(dy)
    }
}
/// The exact minimum distance of vehicles i and j over the common time of
/// their segments `sa` and `sb`; `None` when they share no time or their
/// boxes already keep them at least `bound` apart. The plain search the
/// pruned [`pair_min`] is tested against.
#[cfg(test)]
fn segment_pair_min(i: usize, j: usize, sa: &Segment, sb: &Segment, bound: f64) -> Option<PairMin> {
    let (t0, t1, d) = difference(sa, sb, bound)?;
    Some(difference_min(i, j, t0, t1, &d))
}

/// The common time [t0, t1] of two segments and their difference a − b
/// there (per axis, in u = t − t0); `None` as in [`segment_pair_min`].
fn difference(sa: &Segment, sb: &Segment, bound: f64) -> Option<(f64, f64, [[f64; 4]; 2])> {
    let (t0, t1) = (sa.t0.max(sb.t0), sa.t1.min(sb.t1));
    if t1 < t0 || boxes_apart(sa, sb, bound) {
        return None;
    }
    let d: [[f64; 4]; 2] = std::array::from_fn(|ax| {
        let ca = shift(&sa.c[ax], t0 - sa.t0);
        let cb = shift(&sb.c[ax], t0 - sb.t0);
        [ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2], ca[3] - cb[3]]
    });
    Some((t0, t1, d))
}

/// The exact minimum of |d| on [t0, t1] (`d` from [`difference`]).
fn difference_min(i: usize, j: usize, t0: f64, t1: f64, d: &[[f64; 4]; 2]) -> PairMin {
    // |d|² = d_x² + d_y², with poly::mul and poly::add's exact arithmetic
    // (same order of sums), on the stack.
    let square = |c: &[f64; 4]| {
        let mut out = [0.0; 7];
        for (i, &ci) in c.iter().enumerate() {
            for (j, &cj) in c.iter().enumerate() {
                out[i + j] += ci * cj;
            }
        }
        out
    };
    let (sx, sy) = (square(&d[0]), square(&d[1]));
    let sq: [f64; 7] = std::array::from_fn(|k| 0.0 + sx[k] + sy[k]);
    let (u, v) = poly::min_on(&sq, 0.0, t1 - t0);
    PairMin {
        i,
        j,
        t: t0 + u,
        distance: v.max(0.0).sqrt(),
    }
}

/// The Bernstein coefficients of the cubic `q` (power basis) on [0, h]:
/// their hull holds q's values there.
fn bernstein(q: &[f64; 4], h: f64) -> [f64; 4] {
    let a = [q[0], q[1] * h, q[2] * h * h, q[3] * h * h * h];
    [
        a[0],
        a[0] + a[1] / 3.0,
        a[0] + (2.0 * a[1] + a[2]) / 3.0,
        a[0] + a[1] + a[2] + a[3],
    ]
}

/// Whether |d| ≥ `bound` all over [0, h], by a lower bound: per axis, the
/// gap between 0 and the hull of the Bernstein coefficients. Unlike the
/// boxes it follows the relative motion, so two vehicles moving side by
/// side get a tight bound.
fn difference_apart(d: &[[f64; 4]; 2], h: f64, bound: f64) -> bool {
    let g: [f64; 2] = std::array::from_fn(|ax| {
        let b = bernstein(&d[ax], h);
        let lo = b.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = b.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        lo.max(-hi).max(0.0)
    });
    !gap_below(g[0], g[1], bound)
}

/// The pair's closest approach as the plain segment-by-segment search
/// ([`segment_pair_min`] over all common segments, first minimum in time
/// order) gives it, whenever it is below `cap`; at or above `cap` the result
/// may be larger or `None`. Segment pairs whose lower bound
/// ([`difference_apart`]) is min(best so far, `cap`) + [`PRUNE_SLACK`] or
/// more are skipped: they cannot improve on the best (a tie
/// keeps the earlier one anyway), nor on anything below `cap`.
fn pair_min(
    i: usize,
    j: usize,
    a: &[Segment],
    b: &[Segment],
    within: f64,
    cap: f64,
) -> Option<PairMin> {
    let mut best: Option<PairMin> = None;
    // Each path's segments are in time order and do not overlap, so the ones
    // of `b` meeting `sa` (closed intervals) are a run whose start only moves
    // forward: the same segment pairs as the full double loop, in the same order.
    let mut first = 0;
    for sa in a {
        while first < b.len() && b[first].t1 < sa.t0 {
            first += 1;
        }
        for sb in b[first..].iter().take_while(|sb| sb.t0 <= sa.t1) {
            let bound = best.map_or(within, |m| m.distance.min(within));
            let Some((t0, t1, d)) = difference(sa, sb, bound) else {
                continue;
            };
            let useful = best.map_or(cap, |m| m.distance.min(cap));
            if difference_apart(&d, t1 - t0, useful + PRUNE_SLACK) {
                continue;
            }
            let m = difference_min(i, j, t0, t1, &d);
            if best.is_none_or(|b| m.distance < b.distance) {
                best = Some(m);
            }
        }
    }
    best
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

/// (vehicle or bucket index, lo corner, hi corner) of a box in cells.
type BucketBox = (usize, [f64; 2], [f64; 2]);

/// The pairs (i < j) that may have two time-overlapping segments whose boxes
/// are nearer than `within`, each with a lower bound on the distance of
/// those boxes (and so, up to rounding, on the pair's distance: the least
/// gap of its bucket boxes over the buckets they share); every other pair
/// is certified ≥ `within`.
///
/// Why it is sound: each vehicle gets one box per unit time bucket
/// b(t) = ⌊t⌋ (clamped to the horizon), the union of the boxes of its
/// segments [t0, t1] over buckets b(t0)..=b(t1) (a segment's box bounds it
/// exactly: per-axis extrema of the cubic). Two segments overlapping at time
/// t both cover bucket b(t), so that bucket's boxes contain theirs and are no
/// farther apart (the segment test skips them too). A sweep along x per bucket
/// finds the bucket-box pairs nearer than `within`.
fn candidate_pairs(
    segments: &[Vec<Segment>],
    horizon: f64,
    within: f64,
) -> Vec<(usize, usize, f64)> {
    let buckets = (horizon.ceil() as usize).max(1);
    let last = buckets - 1;
    let bucket = |t: f64| (t.floor().max(0.0) as usize).min(last);
    // Per bucket: (vehicle, lo, hi), vehicles in increasing order.
    let mut per_bucket: Vec<Vec<BucketBox>> = vec![Vec::new(); buckets];
    for (v, segs) in segments.iter().enumerate() {
        let mut boxes: Vec<BucketBox> = Vec::new();
        for sg in segs {
            for k in bucket(sg.t0)..=bucket(sg.t1) {
                match boxes.iter_mut().rev().find(|b| b.0 == k) {
                    Some(b) => {
                        for ax in 0..2 {
                            b.1[ax] = b.1[ax].min(sg.lo[ax]);
                            b.2[ax] = b.2[ax].max(sg.hi[ax]);
                        }
                    }
                    None => boxes.push((k, sg.lo, sg.hi)),
                }
            }
        }
        for (k, lo, hi) in boxes {
            per_bucket[k].push((v, lo, hi));
        }
    }
    let reach = within + PRUNE_SLACK;
    let mut pairs: Vec<(usize, usize, f64)> = per_bucket
        .par_iter_mut()
        .flat_map_iter(|entries| {
            entries.sort_by(|a, b| a.1[0].total_cmp(&b.1[0]));
            let mut found = Vec::new();
            for (p, a) in entries.iter().enumerate() {
                for b in &entries[p + 1..] {
                    if b.1[0] - a.2[0] >= reach {
                        break; // sorted by lo x: every later box is farther in x
                    }
                    let dx = (b.1[0] - a.2[0]).max(a.1[0] - b.2[0]).max(0.0);
                    let dy = (b.1[1] - a.2[1]).max(a.1[1] - b.2[1]).max(0.0);
                    if gap_below(dx, dy, reach) {
                        found.push((a.0.min(b.0), a.0.max(b.0), gap(dx, dy)));
                    }
                }
            }
            found
        })
        .collect();
    pairs.par_sort_unstable_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
    // Sorted by bound within a pair: keep the first, the least.
    pairs.dedup_by_key(|p| (p.0, p.1));
    pairs
}

/// Every path's segments outside the terminal cell, up to the fleet's horizon.
fn fleet_segments(splines: &[&Spline]) -> (Vec<Vec<Segment>>, f64) {
    let horizon = splines.iter().map(|s| s.end_time()).fold(0.0, f64::max);
    let segments = splines
        .par_iter()
        .map(|s| outside_segments(s, horizon))
        .collect();
    (segments, horizon)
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
        let (segments, horizon) = fleet_segments(splines);
        let candidates = candidate_pairs(&segments, horizon, within_cells);
        let reach = below + PRUNE_SLACK;
        let exact = |&(i, j, _): &(usize, usize, f64), within: f64, cap: f64| {
            pair_min(i, j, &segments[i], &segments[j], within, cap)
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
                    let (a, b) = (&segments[m.i], &segments[m.j]);
                    pair_min(m.i, m.j, a, b, within_cells, f64::INFINITY)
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
    let (segments, horizon) = fleet_segments(splines);
    candidate_pairs(&segments, horizon, within_cells)
        .into_par_iter()
        .filter_map(|(i, j, _)| {
            pair_min(
                i,
                j,
                &segments[i],
                &segments[j],
                within_cells,
                f64::INFINITY,
            )
        })
        .min_by(closer)
}

/// A failure of P1 (Def. 2.4).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum P1Violation {
    #[error(
        "vehicle {vehicle}: at step {k} it is at {at:?}, not inside the disc of radius {radius} around {cell:?}"
    )]
    Passage {
        vehicle: usize,
        k: usize,
        at: [f64; 2],
        cell: [f64; 2],
        radius: f64,
    },
    #[error(
        "vehicle {vehicle}: axis {axis} moves away from the terminal at t = {t} (velocity {velocity})"
    )]
    NotMonotone {
        vehicle: usize,
        axis: usize,
        t: f64,
        velocity: f64,
    },
    #[error("vehicle {vehicle}: the path has {pieces_end} steps but {steps} waypoint steps")]
    Length {
        vehicle: usize,
        pieces_end: f64,
        steps: usize,
    },
    #[error(
        "vehicles {i} and {j} come within {distance:.4} cells at t = {t:.4} steps; ρ + 2ε = {required}"
    )]
    TooClose {
        i: usize,
        j: usize,
        t: f64,
        distance: f64,
        required: f64,
    },
}

/// The result of checking P1 on a fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct P1Report {
    pub violations: Vec<P1Violation>,
    pub min_separation: Option<PairMin>,
}

impl P1Report {
    pub fn holds(&self) -> bool {
        self.violations.is_empty()
    }
}

/// Numerical slack of the checks, in cells and cells/step: the convex solver
/// meets its constraints to ~1e-8.
pub const CHECK_TOL: f64 = 1e-7;

/// P1 on any set of paths, however they were made: terminal approach at the
/// integer times (inside the cell ξ_k, within 1/2 − ε of its centre for
/// k ≥ 1; knot 0 is the measured start, within its cell), each axis monotone
/// toward the terminal for all t (exact minimum velocity per piece), and
/// pairwise separation > ρ + 2ε while both are outside the terminal cell.
pub fn check_p1(
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    epsilon: f64,
    rho: f64,
) -> P1Report {
    let separation = Separation::new(splines, 0.0, p1_radius(epsilon, rho));
    check_p1_with(waypoints, splines, epsilon, rho, &separation)
}

/// How far P1 looks for the closest pair (cells): beyond ρ + 2ε, so the
/// report names the closest pair even when it is safe.
pub fn p1_radius(epsilon: f64, rho: f64) -> f64 {
    (rho + 2.0 * epsilon).max(1.0) + 1.0
}

/// [`check_p1`] with the pairwise separation already computed (by
/// [`Separation::new`] on the same splines, within at least
/// [`p1_radius`]), as the fleet solve has it from its last round.
pub fn check_p1_with(
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    epsilon: f64,
    rho: f64,
    separation: &Separation,
) -> P1Report {
    assert!(
        separation.within() >= p1_radius(epsilon, rho),
        "P1 needs the separation within {}, got {}",
        p1_radius(epsilon, rho),
        separation.within()
    );
    let mut violations = Vec::new();
    for (v, (w, s)) in waypoints.iter().zip(splines).enumerate() {
        let steps = w.len().saturating_sub(1);
        if (s.end_time() - steps as f64).abs() > 1e-9 || s.start_time() != 0.0 {
            violations.push(P1Violation::Length {
                vehicle: v,
                pieces_end: s.end_time(),
                steps,
            });
            continue;
        }
        for (k, cell) in w.iter().enumerate() {
            let at = s.position(k as f64);
            let (ok, radius) = if k == 0 {
                let off = (at[0] - cell[0]).abs().max((at[1] - cell[1]).abs());
                (off <= 0.5 + CHECK_TOL, 0.5)
            } else {
                let r = 0.5 - epsilon;
                ((at[0] - cell[0]).hypot(at[1] - cell[1]) <= r + CHECK_TOL, r)
            };
            if !ok {
                violations.push(P1Violation::Passage {
                    vehicle: v,
                    k,
                    at,
                    cell: *cell,
                    radius,
                });
            }
        }
        let start = s.position(0.0);
        for axis in 0..2 {
            let d = if start[axis].abs() < 1e-12 {
                0.0
            } else {
                -start[axis].signum()
            };
            for piece in &s.pieces {
                let (t, vmin) = if d == 0.0 {
                    let (t1, lo) = piece.min_velocity(axis);
                    let neg = crate::hierarchy::spline::Piece {
                        p0: [-piece.p0[0], -piece.p0[1]],
                        v0: [-piece.v0[0], -piece.v0[1]],
                        p1: [-piece.p1[0], -piece.p1[1]],
                        v1: [-piece.v1[0], -piece.v1[1]],
                        ..*piece
                    };
                    let (t2, hi) = neg.min_velocity(axis);
                    if lo < hi { (t1, lo) } else { (t2, hi) }
                } else if d > 0.0 {
                    piece.min_velocity(axis)
                } else {
                    let neg = crate::hierarchy::spline::Piece {
                        p0: [-piece.p0[0], -piece.p0[1]],
                        v0: [-piece.v0[0], -piece.v0[1]],
                        p1: [-piece.p1[0], -piece.p1[1]],
                        v1: [-piece.v1[0], -piece.v1[1]],
                        ..*piece
                    };
                    neg.min_velocity(axis)
                };
                if vmin < -CHECK_TOL {
                    violations.push(P1Violation::NotMonotone {
                        vehicle: v,
                        axis,
                        t,
                        velocity: vmin,
                    });
                    break;
                }
            }
        }
    }
    let required = rho + 2.0 * epsilon;
    let min_separation = separation.min();
    if let Some(m) = min_separation
        && m.distance < required
    {
        violations.push(P1Violation::TooClose {
            i: m.i,
            j: m.j,
            t: m.t,
            distance: m.distance,
            required,
        });
    }
    P1Report {
        violations,
        min_separation,
    }
}

/// Every pair whose exact closest approach (both outside the terminal
/// cell) is below `below` cells, with where it happens.
pub fn close_pairs(splines: &[&Spline], below: f64) -> Vec<PairMin> {
    let (segments, horizon) = fleet_segments(splines);
    let mut out: Vec<PairMin> = candidate_pairs(&segments, horizon, below)
        .into_par_iter()
        .filter_map(|(i, j, _)| pair_min(i, j, &segments[i], &segments[j], below, below))
        .filter(|m| m.distance < below)
        .collect();
    out.sort_by_key(|m| (m.i, m.j));
    out
}

/// The two half-planes that push a too-close pair apart at its closest
/// approach: (cut for m.i, cut for m.j). `target` = ρ + 2ε plus a margin.
pub fn separating_cuts(a: &Spline, b: &Spline, m: &PairMin, target: f64) -> (Cut, Cut) {
    let (pa, pb) = (a.position(m.t), b.position(m.t));
    let d = [pa[0] - pb[0], pa[1] - pb[1]];
    let len = d[0].hypot(d[1]);
    let n = if len > 1e-9 {
        [d[0] / len, d[1] / len]
    } else {
        // On top of each other: separate along the line of their starts.
        let (sa, sb) = (a.position(0.0), b.position(0.0));
        let e = [sa[0] - sb[0], sa[1] - sb[1]];
        let l = e[0].hypot(e[1]).max(1e-12);
        [e[0] / l, e[1] / l]
    };
    let mid = n[0] * (pa[0] + pb[0]) / 2.0 + n[1] * (pa[1] + pb[1]) / 2.0;
    (
        Cut {
            t: m.t,
            n,
            bound: mid + target / 2.0,
        },
        Cut {
            t: m.t,
            n: [-n[0], -n[1]],
            bound: -mid + target / 2.0,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::spline::Piece;

    fn line(from: [f64; 2], to: [f64; 2], t0: f64, t1: f64) -> Spline {
        let v = [(to[0] - from[0]) / (t1 - t0), (to[1] - from[1]) / (t1 - t0)];
        Spline {
            pieces: vec![Piece {
                t0,
                t1,
                p0: from,
                v0: v,
                p1: to,
                v1: v,
            }],
        }
    }

    /// The certificate before pruning: every pair, every segment pair.
    fn brute_pair_min(
        i: usize,
        j: usize,
        a: &[Segment],
        b: &[Segment],
        within: f64,
    ) -> Option<PairMin> {
        let mut best: Option<PairMin> = None;
        for sa in a {
            for sb in b {
                let bound = best.map_or(within, |m| m.distance.min(within));
                if let Some(m) = segment_pair_min(i, j, sa, sb, bound)
                    && best.is_none_or(|b| m.distance < b.distance)
                {
                    best = Some(m);
                }
            }
        }
        best
    }

    fn brute_all(splines: &[&Spline], within: f64) -> Vec<PairMin> {
        let (segments, _) = fleet_segments(splines);
        let mut out = Vec::new();
        for i in 0..splines.len() {
            for j in (i + 1)..splines.len() {
                out.extend(brute_pair_min(i, j, &segments[i], &segments[j], within));
            }
        }
        out
    }

    /// Random monotone-ish piecewise cubics crowded into a small area, so
    /// many pairs come close, cross and touch the terminal cell.
    fn random_splines(seed: u64, n: usize, spread: f64) -> Vec<Spline> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let steps = rng.random_range(1..12usize);
                let mut p = [
                    rng.random_range(-spread..spread),
                    rng.random_range(-spread..spread),
                ];
                let mut v = [0.0, 0.0];
                let mut pieces = Vec::new();
                for k in 0..steps {
                    let last = k + 1 == steps;
                    let p1 = if last {
                        [0.0, 0.0]
                    } else {
                        [
                            p[0] * 0.8 + rng.random_range(-0.7..0.7),
                            p[1] * 0.8 + rng.random_range(-0.7..0.7),
                        ]
                    };
                    let v1 = if last {
                        [0.0, 0.0]
                    } else {
                        [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
                    };
                    pieces.push(Piece {
                        t0: k as f64,
                        t1: (k + 1) as f64,
                        p0: p,
                        v0: v,
                        p1,
                        v1,
                    });
                    (p, v) = (p1, v1);
                }
                Spline { pieces }
            })
            .collect()
    }

    #[test]
    fn pruning_matches_the_brute_force_certificate() {
        let mut close_seen = 0;
        for seed in 0..12u64 {
            let spread = [2.0, 4.0, 8.0][seed as usize % 3];
            let owned = random_splines(seed, 40, spread);
            let splines: Vec<&Spline> = owned.iter().collect();
            for within in [0.05, 0.3, 1.0, 2.0, 5.0, 1e9] {
                let all = brute_all(&splines, within);
                let want = all.iter().copied().min_by(closer);
                let got = min_separation(&splines, within);
                assert_eq!(got, want, "seed {seed} within {within}");
                let mut want_close: Vec<PairMin> =
                    all.into_iter().filter(|m| m.distance < within).collect();
                want_close.sort_by_key(|m| (m.i, m.j));
                close_seen += want_close.len();
                assert_eq!(close_pairs(&splines, within), want_close, "seed {seed}");
                // The shared computation gives both answers, for any radius
                // of the closest-pair search beyond the close-pair bound.
                // Small batches make the search in order of bound stop early.
                for wider in [within, 2.0 * within + 0.5, 1e9] {
                    let want_min = brute_all(&splines, wider).into_iter().min_by(closer);
                    for batch in [1, 5, MIN_BATCH] {
                        let sep = Separation::batched(&splines, within, wider, batch);
                        let at = format!("seed {seed} {within} {wider} {batch}");
                        assert_eq!(sep.close_pairs(), want_close, "{at}");
                        assert_eq!(sep.min(), want_min, "{at}");
                    }
                }
            }
        }
        // The comparison covered pairs that come close, not only far ones.
        assert!(close_seen > 100, "{close_seen}");
    }

    #[test]
    fn pruning_matches_the_brute_force_on_a_planned_fleet() {
        use crate::hierarchy::discrete::{self, Policy, fleets};
        use crate::hierarchy::spline::{EndCondition, Params, Problem, solve};
        let params = Params {
            tau: 100.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        let plan = discrete::plan(&fleets::random_fleet(3, 40, 6), Policy::Hold).unwrap();
        let owned: Vec<Spline> = plan
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let w: Vec<[f64; 2]> = p.cells().map(|c| c.centre()).collect();
                let problem = Problem {
                    p0: w[0],
                    v0: [0.0, 0.0],
                    waypoints: w,
                };
                solve(i, &problem, &params).unwrap().spline
            })
            .collect();
        let splines: Vec<&Spline> = owned.iter().collect();
        for within in [0.4, 2.0, 1e9] {
            let want = brute_all(&splines, within).into_iter().min_by(closer);
            assert_eq!(min_separation(&splines, within), want, "within {within}");
            for below in [0.0f64, 0.4, 0.7] {
                let sep = Separation::batched(&splines, below.min(within), within, 3);
                assert_eq!(sep.min(), want, "below {below} within {within}");
                assert_eq!(sep.close_pairs(), close_pairs(&splines, below.min(within)));
            }
        }
        assert!(min_separation(&splines, 2.0).is_some());
    }

    #[test]
    fn gap_below_is_the_hypot_comparison() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for k in 0..200_000 {
            let dx: f64 = if k % 5 == 0 {
                0.0
            } else {
                rng.random_range(0.0..2.0)
            };
            let dy: f64 = rng.random_range(0.0..2.0);
            let h = gap(dx, dy);
            // Bounds at, just around and away from the gap itself.
            let near = [
                h,
                h.next_up(),
                h.next_down(),
                h * (1.0 + 1e-13),
                h * 0.9,
                h * 1.1,
            ];
            for bound in near
                .into_iter()
                .chain([rng.random_range(0.0..3.0), f64::INFINITY])
            {
                assert_eq!(gap_below(dx, dy, bound), h < bound, "{dx} {dy} {bound}");
            }
        }
    }

    #[test]
    fn closest_pair_search_reads_past_a_loose_bound() {
        // A and B run side by side 2 cells apart, but their boxes nearly
        // touch (bound 0.1); C and D hover 1.5 apart (bound 1.5). The
        // search meets A–B first and must still look at C–D.
        let a = line([5.0, 5.0], [3.0, 5.0], 0.0, 1.0);
        let b = line([3.0, 5.1], [1.0, 5.1], 0.0, 1.0);
        let c = line([20.0, 20.0], [20.0, 20.0], 0.0, 1.0);
        let d = line([21.5, 20.0], [21.5, 20.0], 0.0, 1.0);
        let splines = [&a, &b, &c, &d];
        let want = brute_all(&splines, 3.0).into_iter().min_by(closer).unwrap();
        assert_eq!((want.i, want.j), (2, 3));
        assert!((want.distance - 1.5).abs() < 1e-12, "{want:?}");
        for batch in [1, 2, MIN_BATCH] {
            assert_eq!(
                Separation::batched(&splines, 0.0, 3.0, batch).min(),
                Some(want)
            );
        }
    }

    #[test]
    fn crossing_corner_has_the_exact_minimum() {
        // A enters (1,1) from the east while B leaves it southward:
        // D(t) = (1 − t, t), closest at t = 1/2, distance 1/√2.
        let a = line([2.0, 1.0], [1.0, 1.0], 0.0, 1.0);
        let b = line([1.0, 1.0], [1.0, 0.0], 0.0, 1.0);
        let m = min_separation(&[&a, &b], 10.0).unwrap();
        assert!((m.t - 0.5).abs() < 1e-9, "{m:?}");
        assert!((m.distance - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    }

    #[test]
    fn dense_sampling_never_beats_the_certificate() {
        // Two curved paths: sampling finds no smaller distance than the
        // certificate, and gets close to it.
        let a = Spline {
            pieces: vec![Piece {
                t0: 0.0,
                t1: 2.0,
                p0: [3.0, 1.0],
                v0: [-2.0, 0.3],
                p1: [1.0, 1.0],
                v1: [0.0, -0.4],
            }],
        };
        let b = line([1.0, 3.0], [1.2, 1.4], 0.0, 2.0);
        let m = min_separation(&[&a, &b], 10.0).unwrap();
        let mut sampled = f64::INFINITY;
        for i in 0..=200_000 {
            let t = 2.0 * i as f64 / 200_000.0;
            let (p, q) = (a.position(t), b.position(t));
            sampled = sampled.min((p[0] - q[0]).hypot(p[1] - q[1]));
        }
        assert!(sampled >= m.distance - 1e-12);
        assert!(sampled - m.distance < 1e-8, "{sampled} vs {}", m.distance);
    }

    #[test]
    fn terminal_cell_is_exempt() {
        // Both end at the terminal centre; inside the cell they may meet.
        let a = line([1.0, 0.0], [0.0, 0.0], 0.0, 1.0);
        let b = line([-1.0, 0.0], [0.0, 0.0], 0.0, 1.0);
        let m = min_separation(&[&a, &b], 10.0).unwrap();
        // Outside the cell they are ≥ 1 apart (at the border: x = ±1/2).
        assert!((m.distance - 1.0).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn p1_flags_a_reversal() {
        let s = Spline {
            pieces: vec![Piece {
                t0: 0.0,
                t1: 1.0,
                p0: [-1.0, 0.0],
                v0: [-1.0, 0.0],
                p1: [0.0, 0.0],
                v1: [0.0, 0.0],
            }],
        };
        let w = [[-1.0, 0.0], [0.0, 0.0]];
        let r = check_p1(&[&w], &[&s], 0.1, 0.2);
        assert!(
            r.violations
                .iter()
                .any(|v| matches!(v, P1Violation::NotMonotone { axis: 0, .. })),
            "{r:?}"
        );
    }
}
