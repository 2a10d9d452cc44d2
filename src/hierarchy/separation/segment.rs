//! A path's parts outside the terminal cell ([`Segment`]s), with their
//! boxes, whole or per window of time. Pure; depends on
//! [`crate::hierarchy::spline`] and [`super::candidates`]' buckets only.
//!
//! A segment does not store its polynomials: they are the spline piece's,
//! recomputed (the same arithmetic, so the same bits) when a pair needs
//! them. Stored, they would be the largest part of a fleet's memory (64 of
//! 112 bytes per step).
#![allow(clippy::needless_range_loop)] // per-axis loops over paired arrays

use super::candidates::Buckets;
use crate::hierarchy::spline::{Spline, poly};

/// The piece index of the rest after a path's last knot (not a piece).
const REST: usize = usize::MAX;

/// One maximal time interval on which a path is outside the terminal cell:
/// a part of one piece (or of the rest after the last knot), with its box
/// (the exact per-axis extrema of the cubic there).
#[derive(Debug, Clone, Copy)]
pub(super) struct Segment {
    pub t0: f64,
    pub t1: f64,
    /// t0 − the piece's start, as the piece's local time.
    ua: f64,
    /// Index into the spline's pieces, or [`REST`].
    piece: usize,
    pub lo: [f64; 2],
    pub hi: [f64; 2],
}

impl Segment {
    /// The segment's polynomial per axis in u = t − t0 (`spline` is the
    /// one it was cut from).
    pub fn coeffs(&self, spline: &Spline) -> [[f64; 4]; 2] {
        let c = piece_coeffs(spline, self.piece);
        [shift(&c[0], self.ua), shift(&c[1], self.ua)]
    }
}

/// A path and (some of) its segments, in time order and not overlapping.
#[derive(Clone, Copy)]
pub(super) struct Outside<'a> {
    pub spline: &'a Spline,
    pub segments: &'a [Segment],
}

/// Piece `piece`'s polynomials in its local time (the rest: the last point).
pub(super) fn piece_coeffs(spline: &Spline, piece: usize) -> [[f64; 4]; 2] {
    if piece == REST {
        let last = spline.position(spline.end_time());
        [[last[0], 0.0, 0.0, 0.0], [last[1], 0.0, 0.0, 0.0]]
    } else {
        let p = &spline.pieces[piece];
        [p.coeffs(0), p.coeffs(1)]
    }
}

/// Taylor coefficients of the cubic at s.
pub(super) fn shift(c: &[f64; 4], s: f64) -> [f64; 4] {
    [
        c[0] + s * (c[1] + s * (c[2] + s * c[3])),
        c[1] + s * (2.0 * c[2] + 3.0 * s * c[3]),
        c[2] + 3.0 * s * c[3],
        c[3],
    ]
}

/// The parts of a path outside the terminal cell, up to time `horizon`.
#[cfg(test)]
pub(super) fn outside_segments(spline: &Spline, horizon: f64) -> Vec<Segment> {
    let mut out = Vec::new();
    for k in 0..span_count(spline) {
        if let Some((t0, t1, piece)) = span(spline, horizon, k) {
            piece_segments(spline, t0, t1, piece, &mut out);
        }
    }
    out
}

/// How many time spans a path has up to `horizon`: its pieces, then the
/// rest after its last knot (possibly empty).
fn span_count(spline: &Spline) -> usize {
    spline.pieces.len() + 1
}

/// Span `k` of a path (see [`span_count`]) as (t0, t1, piece), `None` when
/// it is empty (a zero-length piece, or no rest before `horizon`).
fn span(spline: &Spline, horizon: f64, k: usize) -> Option<(f64, f64, usize)> {
    match spline.pieces.get(k) {
        Some(p) => (p.t1 > p.t0).then_some((p.t0, p.t1, k)),
        None => {
            let end = spline.end_time();
            (horizon > end).then_some((end, horizon, REST))
        }
    }
}

/// The segments of one path that touch the buckets `k0..k1` of `buckets`
/// (time order), computed from the pieces there alone. `cursor` is the
/// path's first span not wholly before the previous window: windows must
/// come in increasing order. A segment over a window border is in both
/// windows, the same segment (a piece's segments do not depend on the
/// window).
pub(super) fn window_segments(
    spline: &Spline,
    horizon: f64,
    buckets: Buckets,
    (k0, k1): (usize, usize),
    cursor: &mut usize,
    out: &mut Vec<Segment>,
) {
    out.clear();
    let n = span_count(spline);
    while *cursor < n && span(spline, horizon, *cursor).is_none_or(|(_, t1, _)| buckets.of(t1) < k0)
    {
        *cursor += 1;
    }
    for k in *cursor..n {
        let Some((t0, t1, piece)) = span(spline, horizon, k) else {
            continue;
        };
        if buckets.of(t0) >= k1 {
            break;
        }
        let from = out.len();
        piece_segments(spline, t0, t1, piece, out);
        // Drop this span's segments wholly outside the window (a long piece
        // may leave and re-enter the terminal cell).
        let mut keep = from;
        for s in from..out.len() {
            let sg = out[s];
            if buckets.of(sg.t1) >= k0 && buckets.of(sg.t0) < k1 {
                out[keep] = sg;
                keep += 1;
            }
        }
        out.truncate(keep);
    }
}

/// Appends the segments of one span [t0, t1] of `piece` to `out`.
pub(super) fn piece_segments(
    spline: &Spline,
    t0: f64,
    t1: f64,
    piece: usize,
    out: &mut Vec<Segment>,
) {
    let c = piece_coeffs(spline, piece);
    if let Some(at) = constant_clear(&c) {
        // At rest off the border: outside all the span long or never. The
        // same bits as the general case below (whose cuts are [0, h] only,
        // as no border polynomial can vanish).
        if at[0].abs().max(at[1].abs()) > 0.5 {
            out.push(Segment {
                t0: t0 + 0.0,
                t1: t0 + (t1 - t0),
                ua: 0.0,
                piece,
                lo: at,
                hi: at,
            });
        }
        return;
    }
    general_segments(&c, t0, t1, piece, out);
}

/// [`piece_segments`] without the constant case: border crossings from the
/// roots of the cubics.
pub(super) fn general_segments(
    c: &[[f64; 4]; 2],
    t0: f64,
    t1: f64,
    piece: usize,
    out: &mut Vec<Segment>,
) {
    let h = t1 - t0;
    let mut cuts = Vec::with_capacity(8);
    cuts.extend([0.0, h]);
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
            ua,
            piece,
            lo,
            hi,
        });
    }
}

/// The point of a constant piece whose coordinates are neither 0 nor on
/// the terminal cell's border (±1/2), `None` otherwise. Off those values
/// every sum with the zero coefficients in the general case is exact and
/// no border polynomial vanishes, so its segment is the O(1) one.
fn constant_clear(c: &[[f64; 4]; 2]) -> Option<[f64; 2]> {
    let still = c.iter().all(|q| q[1] == 0.0 && q[2] == 0.0 && q[3] == 0.0);
    let clear = |x: f64| x != 0.0 && x.abs() != 0.5 && x.is_finite();
    (still && clear(c[0][0]) && clear(c[1][0])).then_some([c[0][0], c[1][0]])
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

/// The Bernstein coefficients of the cubic `q` (power basis) on [0, h]:
/// their hull holds q's values there.
pub(super) fn bernstein(q: &[f64; 4], h: f64) -> [f64; 4] {
    let a = [q[0], q[1] * h, q[2] * h * h, q[3] * h * h * h];
    [
        a[0],
        a[0] + a[1] / 3.0,
        a[0] + (2.0 * a[1] + a[2]) / 3.0,
        a[0] + a[1] + a[2] + a[3],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_pieces_have_the_general_segments() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            0.25,
            0.5f64.next_up(),
            -0.5f64.next_down(),
        ];
        let mut fast = 0;
        for k in 0..20_000 {
            let mut at = [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
            if k % 3 == 0 {
                at[k % 2] = special[rng.random_range(0..special.len())];
            }
            let c = [[at[0], 0.0, 0.0, 0.0], [at[1], 0.0, 0.0, 0.0]];
            let t0 = rng.random_range(-5.0..50.0f64);
            let t1 = t0 + rng.random_range(0.1..40.0);
            let (mut got, mut want) = (Vec::new(), Vec::new());
            // The rest after the last knot takes the same path as a piece.
            let spline = Spline {
                pieces: vec![crate::hierarchy::spline::Piece {
                    t0: t0 - 1.0,
                    t1: t0,
                    p0: at,
                    v0: [0.0; 2],
                    p1: at,
                    v1: [0.0; 2],
                }],
            };
            piece_segments(&spline, t0, t1, REST, &mut got);
            general_segments(&c, t0, t1, REST, &mut want);
            fast += usize::from(constant_clear(&c).is_some());
            let show = |v: &[Segment]| format!("{v:?}");
            assert_eq!(show(&got), show(&want), "{at:?} {t0} {t1}");
        }
        assert!(fast > 10_000, "{fast}");
    }
}
