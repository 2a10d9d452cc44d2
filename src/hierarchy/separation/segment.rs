//! A path's parts outside the terminal cell ([`Segment`]s), with their
//! boxes. Pure; depends on [`crate::hierarchy::spline`] only.
//!
//! A segment does not store its polynomials: they are the spline piece's,
//! recomputed (the same arithmetic, so the same bits) when a pair needs
//! them. Stored, they would be the largest part of a fleet's memory (64 of
//! 112 bytes per step).
#![allow(clippy::needless_range_loop)] // per-axis loops over paired arrays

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

/// A path and its segments, in time order and not overlapping.
pub(super) struct Outside<'a> {
    pub spline: &'a Spline,
    pub segments: Vec<Segment>,
}

/// Piece `piece`'s polynomials in its local time (the rest: the last point).
fn piece_coeffs(spline: &Spline, piece: usize) -> [[f64; 4]; 2] {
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
pub(super) fn outside_segments(spline: &Spline, horizon: f64) -> Vec<Segment> {
    let mut out = Vec::new();
    let end = spline.end_time();
    let rest = (horizon > end).then_some((end, horizon, REST));
    let pieces = spline
        .pieces
        .iter()
        .enumerate()
        .filter(|(_, p)| p.t1 > p.t0)
        .map(|(k, p)| (p.t0, p.t1, k))
        .chain(rest);
    let mut cuts = Vec::new();
    for (t0, t1, piece) in pieces {
        let c = piece_coeffs(spline, piece);
        let h = t1 - t0;
        cuts.clear();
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
