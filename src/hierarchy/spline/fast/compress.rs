//! The compression of one axis's long holds before the Newton method, and
//! the expansion of the solution back to every knot. Pure; depends on
//! [`super::axis`] only.
//!
//! A run of n > 2·[`KEEP`] + 2 hold intervals of the waypoints (η and the
//! knot bounds equal along it; these start at rest) keeps [`KEEP`] knots at
//! each end and replaces the middle ones by one knot M whose penalty weight
//! is the number of knots it stands for (τ_k = τ·count_k), joined to its
//! neighbours by rests that are locked (never released). Then each Newton
//! iteration costs the moves, not the hold steps.
//!
//! Why this is exact: on a run of rests every interval's E* is 0 with zero
//! gradient (E* is positively homogeneous of degree 2), so the middle knots
//! share one y* and ∂F/∂y_k = 2τ(y* − η) is the same at each of them: the
//! run's y variable sees the summed gradient and curvature, which M's
//! weight gives; the partial sums of ∂F/∂y that are the rests' multipliers
//! are linear along the middle, so checking them at M's two ends (the two
//! locked rests) checks them all; the fixed u's in the middle have
//! ∂F/∂u = 0 ≥ 0. So the compressed point's KKT conditions are the full
//! problem's. A wrong-sign multiplier on a locked rest (or on a velocity
//! beside one) is left alone while other bounds are released (the early
//! faces, far from the optimum, often have one); if at a face's minimum
//! only such multipliers are wrong, the optimum moves inside the hold and
//! the caller solves the axis uncompressed (correct, just slower).

use std::cell::Cell;

use super::axis::{Axis, Release};

/// Knots kept at each end of a compressed hold: the optimum's motion may
/// reach this far into a hold (leaving it early, arriving late) without a
/// fallback. Chosen on the 10,000 hold fleet (docs/performance.md): as fast
/// as 4, faster than 16, no fallback.
pub(super) const KEEP: usize = 8;

/// One axis problem with its long holds compressed.
pub(super) struct Compressed {
    pub(super) eta: Vec<f64>,
    pub(super) half: Option<Vec<f64>>,
    /// The knots each compressed knot stands for: its penalty weight.
    pub(super) count: Vec<f64>,
    /// Per compressed interval: a locked rest (beside an M).
    pub(super) locked: Vec<bool>,
    /// Set when the solve met a locked rest it would release.
    pub(super) broken: Cell<bool>,
}

impl Compressed {
    /// The compression of the axis (waypoints `eta`, knot half widths
    /// `half`, start velocity `u0`), or `None` if no hold is long enough.
    /// The holds are the intervals `super::solve_axis` starts at rest.
    pub(super) fn of(eta: &[f64], half: Option<&[f64]>, u0: f64, keep: usize) -> Option<Self> {
        let p = eta.len() - 1;
        let hold =
            |k: usize| super::starts_at_rest(eta, u0, k) && half.is_none_or(|w| w[k + 1] == w[k]);
        let mut mid = vec![false; p + 1];
        let mut any = false;
        let mut k = 0;
        while k < p {
            if !hold(k) {
                k += 1;
                continue;
            }
            let a = k;
            while k < p && hold(k) {
                k += 1;
            }
            if k - a > 2 * keep + 2 {
                mid[a + keep + 1..k - keep].fill(true);
                any = true;
            }
        }
        if !any {
            return None;
        }
        let mut c = Compressed {
            eta: vec![eta[0]],
            half: half.map(|w| vec![w[0]]),
            count: vec![1.0],
            locked: Vec::new(),
            broken: Cell::new(false),
        };
        for k in 1..=p {
            if mid[k] && mid[k - 1] {
                *c.count.last_mut().expect("a knot") += 1.0;
                continue;
            }
            c.locked.push(mid[k] != mid[k - 1]);
            c.eta.push(eta[k]);
            if let (Some(h), Some(w)) = (c.half.as_mut(), half) {
                h.push(w[k]);
            }
            c.count.push(1.0);
        }
        Some(c)
    }

    /// The compressed solution at every knot of the full axis.
    pub(super) fn expand(&self, y: &[f64], u: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = self.count.iter().sum::<f64>() as usize;
        let (mut yf, mut uf) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for j in 0..self.count.len() {
            let reps = self.count[j] as usize;
            yf.extend(std::iter::repeat_n(y[j], reps));
            uf.extend(std::iter::repeat_n(u[j], reps));
        }
        (yf, uf)
    }
}

impl Axis<'_> {
    /// Knot k's penalty weight (the knots it stands for).
    #[inline]
    pub(super) fn weight(&self, k: usize) -> f64 {
        self.compressed.map_or(1.0, |c| c.count[k])
    }

    fn locked(&self, k: usize) -> bool {
        self.compressed.is_some_and(|c| c.locked[k])
    }

    /// Whether releasing `r` would open a locked rest.
    pub(super) fn breaks_lock(&self, r: Release) -> bool {
        let p = self.p();
        match r {
            Release::Rest(l) => self.locked(l),
            Release::U(k) => (k > 0 && self.locked(k - 1)) || (k < p && self.locked(k)),
            Release::Bound(..) => false,
        }
    }

    /// Marks the compression broken: a compressed hold must move.
    pub(super) fn note_broken(&self) {
        if let Some(c) = self.compressed {
            c.broken.set(true);
        }
    }

    /// Whether the start left a locked interval moving (the leading hold
    /// let go); if so, marks the compression broken.
    pub(super) fn locks_broken(&self) -> bool {
        let Some(c) = self.compressed else {
            return false;
        };
        let hit = (0..self.p()).any(|k| c.locked[k] && !self.rest[k]);
        if hit {
            c.broken.set(true);
        }
        hit
    }
}
