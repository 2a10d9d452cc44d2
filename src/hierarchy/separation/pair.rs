//! The exact closest approach of one pair of paths, pruned by boxes and
//! Bernstein bounds. Pure; depends on [`crate::hierarchy::spline`] only.

use super::segment::{Outside, Segment, bernstein, shift};
use super::{PRUNE_SLACK, PairMin};
#[cfg(test)]
use crate::hierarchy::spline::Spline;
use crate::hierarchy::spline::poly;

/// Whether the boxes of two segments are at least `bound` apart.
fn boxes_apart(a: &Segment, b: &Segment, bound: f64) -> bool {
    let dx = (b.lo[0] - a.hi[0]).max(a.lo[0] - b.hi[0]).max(0.0);
    let dy = (b.lo[1] - a.hi[1]).max(a.lo[1] - b.hi[1]).max(0.0);
    !gap_below(dx, dy, bound)
}

/// Exactly `gap(dx, dy) < bound`, mostly without the hypot call: the sum
/// of squares (relative error a few ulp, as is hypot's) decides unless it
/// is within 1e-12 of bound².
pub(super) fn gap_below(dx: f64, dy: f64, bound: f64) -> bool {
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
pub(super) fn gap(dx: f64, dy: f64) -> f64 {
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
pub(super) fn segment_pair_min(
    (i, a): (usize, &Spline),
    sa: &Segment,
    (j, b): (usize, &Spline),
    sb: &Segment,
    bound: f64,
) -> Option<PairMin> {
    let (t0, t1) = common(sa, sb, bound)?;
    let d = difference(&sa.coeffs(a), sa, &sb.coeffs(b), sb, t0);
    Some(difference_min(i, j, t0, t1, &d))
}

/// The common time [t0, t1] of two segments; `None` when they share no
/// time or their boxes already keep them at least `bound` apart.
fn common(sa: &Segment, sb: &Segment, bound: f64) -> Option<(f64, f64)> {
    let (t0, t1) = (sa.t0.max(sb.t0), sa.t1.min(sb.t1));
    if t1 < t0 || boxes_apart(sa, sb, bound) {
        return None;
    }
    Some((t0, t1))
}

/// The difference a − b of two segments' polynomials `ca`, `cb` (from
/// [`Segment::coeffs`]) per axis, in u = t − t0 from their common start t0.
fn difference(
    ca: &[[f64; 4]; 2],
    sa: &Segment,
    cb: &[[f64; 4]; 2],
    sb: &Segment,
    t0: f64,
) -> [[f64; 4]; 2] {
    std::array::from_fn(|ax| {
        let ca = shift(&ca[ax], t0 - sa.t0);
        let cb = shift(&cb[ax], t0 - sb.t0);
        [ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2], ca[3] - cb[3]]
    })
}

/// The exact minimum of |d| on [t0, t1] (`d` from [`difference`]).
pub(super) fn difference_min(i: usize, j: usize, t0: f64, t1: f64, d: &[[f64; 4]; 2]) -> PairMin {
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
/// may be larger or `None`. Only the segment pairs whose common time starts
/// at a time `owns` accepts are searched (a window of the fleet's time),
/// starting from `from`, the search's best over the earlier windows: the
/// windows split the segment pairs in the search's order (their common
/// starts never decrease along it), so window by window the search is the
/// same as over the whole paths. Segment pairs whose lower
/// bound ([`difference_apart`]) is min(best so far, `cap`) + [`PRUNE_SLACK`]
/// or more are skipped: they cannot improve on the best (a tie keeps the
/// earlier one anyway), nor on anything below `cap`.
pub(super) fn pair_min(
    (i, a): (usize, Outside),
    (j, b): (usize, Outside),
    within: f64,
    cap: f64,
    (from, owns): (Option<PairMin>, impl Fn(f64) -> bool),
) -> Option<PairMin> {
    let mut best = from;
    // Each path's segments are in time order and do not overlap, so the ones
    // of `b` meeting `sa` (closed intervals) are a run whose start only moves
    // forward: the same segment pairs as the full double loop, in the same order.
    let (sb_all, mut first) = (b.segments, 0);
    for sa in a.segments {
        while first < sb_all.len() && sb_all[first].t1 < sa.t0 {
            first += 1;
        }
        // `sa`'s polynomials, once it meets a `sb` its box does not clear.
        let mut ca = None;
        for sb in sb_all[first..].iter().take_while(|sb| sb.t0 <= sa.t1) {
            if !owns(sa.t0.max(sb.t0)) {
                continue;
            }
            let bound = best.map_or(within, |m| m.distance.min(within));
            let Some((t0, t1)) = common(sa, sb, bound) else {
                continue;
            };
            let ca = ca.get_or_insert_with(|| sa.coeffs(a.spline));
            let d = difference(ca, sa, &sb.coeffs(b.spline), sb, t0);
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
