//! The certificate of one axis's active set: the multipliers of the fixed
//! velocities, the rests and the knot bounds (releasing the wrong ones),
//! and the step off a corner of F's domain after a velocity at the edge
//! of a rest is released. Pure; depends on [`super::axis`].

use super::axis::{Axis, Release};

impl Axis<'_> {
    /// Checks the multipliers of the active bounds; frees the wrong ones.
    /// Returns true if the point is optimal.
    pub(super) fn certify_or_release(&mut self, measured_u0: bool, bulk: bool) -> Option<bool> {
        // F and its gradient where Newton converged (nothing moved since);
        // else assembled here.
        let (f, gy, gu) = match self.converged_at.take() {
            Some(at) => at,
            None => {
                let (f, gy, gu, _, _) = self.assemble(&self.map())?;
                (f, gy, gu)
            }
        };
        let tol = 1e-7 * (1.0 + f.abs());
        let p = self.p();
        // `bulk`: every bound with a wrong-sign multiplier is released;
        // otherwise only the most violated one (the usual active-set rule:
        // the Newton direction on the larger face then moves it off its
        // bound).
        let mut worst: Option<(f64, Release)> = None;
        let mut all: Vec<Release> = Vec::new();
        // Wrong multipliers on a compressed hold's locked rests are left
        // for later faces; if only they remain, the caller solves it
        // uncompressed ([`super::compress`]).
        let mut locked_wrong = false;
        let mut consider = |w: &mut Option<(f64, Release)>, m: f64, r: Release| {
            if self.breaks_lock(r) {
                locked_wrong = true;
                return;
            }
            all.push(r);
            if w.is_none_or(|(v, _)| m < v) {
                *w = Some((m, r));
            }
        };
        for k in 0..=p {
            let structural = (k == 0 && measured_u0) || (k == p && self.dock);
            // Also at the edge of a rest: the direction that starts the
            // knot moving (and opens the rested interval) changes F to first
            // order by ∂F/∂u_k alone, the rested interval's E* being of
            // second order there.
            if self.fix_u[k] && !structural && gu[k] < -tol {
                consider(&mut worst, gu[k], Release::U(k));
            }
        }
        // Each run of knots lo..=hi joined by rests shares one position. The
        // constraints y_{l+1} − y_l ≥ 0 have multipliers μ_l ≥ 0, a bound its
        // λ ≥ 0, from ∂F/∂y_m = μ_{m−1} − μ_m − λ_hi,m + λ_lo,m at every knot
        // (μ = 0 outside the run); the start and the docked end have free
        // multipliers, so only the parts outside the first and last such pin
        // are determined.
        let mut k = 0;
        while k <= p {
            let lo = k;
            while k < p && self.rest[k] {
                k += 1;
            }
            let hi = k;
            k += 1;
            let mut pins: Vec<usize> = (lo..=hi).filter(|&j| self.pinned(j)).collect();
            let bound_pins = pins.iter().filter(|&&j| self.at_bound[j] != 0).count();
            if bound_pins > 0 && bound_pins < pins.len() {
                return None; // a bound and a fixed end in one run: let clarabel decide
            }
            // Several knots of the run at the bound: the multipliers that
            // put all of λ on the first one (the others' λ = 0) certify.
            pins.truncate(1);
            let bound_pins = bound_pins.min(1);
            let (first, last) = match (pins.first(), pins.last()) {
                (Some(&a), Some(&b)) => (a, b),
                _ => (hi + 1, hi + 1),
            };
            let mut acc = 0.0;
            for l in lo..first.min(hi) {
                acc -= gy[l];
                if acc < -tol {
                    consider(&mut worst, acc, Release::Rest(l));
                }
            }
            if pins.is_empty() {
                continue;
            }
            let mut acc_r = 0.0;
            for l in (last..hi).rev() {
                acc_r += gy[l + 1];
                if acc_r < -tol {
                    consider(&mut worst, acc_r, Release::Rest(l));
                }
            }
            if bound_pins == 1 {
                let total: f64 = (lo..=hi).map(|j| gy[j]).sum();
                let lambda = if self.at_bound[first] > 0 {
                    -total
                } else {
                    total
                };
                if lambda < -tol {
                    consider(&mut worst, lambda, Release::Bound(lo, hi));
                }
            }
        }
        let Some((_, one)) = worst else {
            if locked_wrong {
                self.note_broken();
                return None;
            }
            return Some(true);
        };
        let mut chosen = if bulk { all } else { vec![one] };
        let withheld = std::mem::take(&mut self.withheld);
        if bulk && self.strategy.keep_still_rests {
            // A released rest both of whose end velocities stay fixed at 0
            // (no velocity released at either end, which would open it)
            // can open only by 12Δ² with Δ growing from 0; inside a long
            // run of holds the Newton direction on the larger face closes
            // it again at once, a zero-length step and a factorisation
            // wasted. Keep it at rest; its multiplier is read again at the
            // next face's minimum. If it is wrong again, the guess was
            // wrong: release it then as the plain sequence would have, its
            // end velocities still fixed (those are released later, from
            // an open interval, not from the corner of F's domain).
            let again = |l: usize| withheld.get(l).copied().unwrap_or(false);
            let deferred: Vec<usize> = chosen
                .iter()
                .filter_map(|r| match r {
                    Release::Rest(l) if again(*l) => Some(*l),
                    _ => None,
                })
                .collect();
            chosen.retain(
                |r| !matches!(r, Release::U(k) if deferred.iter().any(|&l| *k == l || *k == l + 1)),
            );
            let mut freed = vec![false; p + 1];
            for r in &chosen {
                if let Release::U(k) = r {
                    freed[*k] = true;
                }
            }
            let still = |r: &Release| matches!(r, Release::Rest(l) if !again(*l) && !freed[*l] && !freed[*l + 1]);
            if chosen.iter().any(|r| !still(r)) {
                let mut kept = vec![false; p];
                chosen.retain(|r| match r {
                    Release::Rest(l) if still(r) => {
                        kept[*l] = true;
                        false
                    }
                    _ => true,
                });
                self.withheld = kept;
            }
        }
        for r in chosen {
            self.release(r);
        }
        Some(false)
    }

    /// Knots joined to knot `k` by rests.
    pub(super) fn group(&self, k: usize) -> std::ops::RangeInclusive<usize> {
        let mut lo = k;
        while lo > 0 && self.rest[lo - 1] {
            lo -= 1;
        }
        let mut hi = k;
        while hi < self.p() && self.rest[hi] {
            hi += 1;
        }
        lo..=hi
    }

    /// A velocity released at the edge of a rest sits at a corner of F's
    /// domain: it can only grow if the rested interval opens with it
    /// (Δ > 0), and there E* is the rest branch c·u³/Δ, which the Hessian at
    /// the corner (the Hermite branch's) does not see, so Newton from there
    /// can send it straight back. Step off the corner first, along
    /// u_k = t, Δ = ρ·t (the far side of each opened interval moving away),
    /// choosing among a few ρ and t the point where F is least; if none
    /// lowers F, stay (the round then makes no progress and the caller
    /// releases one bound at a time, then gives up to clarabel). Small ρ
    /// matter: when moving the far side costs G to first order, the descent
    /// needs ρ below |∂F/∂u_k|/G (1e-3 on a moving start seen in the
    /// coverage test).
    pub(super) fn leave_corners(&mut self) {
        let corners = std::mem::take(&mut self.corners);
        for (k, opened) in corners {
            if self.fix_u[k] {
                continue;
            }
            let Some(f0) = self.value(&self.y, &self.u) else {
                return;
            };
            // Moves: (knots, direction). One opened interval: its right side
            // up or its left side down; two: both sides away from knot k.
            let side = |j: usize, up: bool| {
                let g = if up { self.group(j + 1) } else { self.group(j) };
                (g, if up { 1.0 } else { -1.0 })
            };
            let options: Vec<Vec<(std::ops::RangeInclusive<usize>, f64)>> = match opened[..] {
                [j] => vec![vec![side(j, true)], vec![side(j, false)]],
                [a, b] => vec![vec![side(a, false), side(b, true)]],
                _ => Vec::new(),
            };
            let movable = |m: &[(std::ops::RangeInclusive<usize>, f64)]| {
                m.iter().all(|(g, _)| g.clone().all(|i| !self.pinned(i)))
            };
            let mut best: Option<(f64, Vec<f64>, Vec<f64>)> = None;
            for moves in options.iter().filter(|m| movable(m)) {
                for rho in [0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4] {
                    let mut t = 1.0;
                    for _ in 0..30 {
                        let mut y = self.y.clone();
                        let mut u = self.u.clone();
                        u[k] = t;
                        for (g, dir) in moves {
                            for i in g.clone() {
                                y[i] += dir * rho * t;
                            }
                        }
                        let inside = (0..y.len()).all(|i| self.lo[i] <= y[i] && y[i] <= self.hi[i]);
                        if let Some(f) = self.value(&y, &u).filter(|_| inside)
                            && f < f0 - 1e-12 * f0.abs()
                        {
                            if best.as_ref().is_none_or(|b| f < b.0) {
                                best = Some((f, y, u));
                            }
                            break;
                        }
                        t *= 0.5;
                    }
                }
            }
            if let Some((_, y, u)) = best {
                self.y = y;
                self.u = u;
            }
        }
    }

    pub(super) fn release(&mut self, r: Release) {
        let p = self.p();
        match r {
            Release::U(k) => {
                self.fix_u[k] = false;
                self.u[k] = 0.0;
                let opened: Vec<usize> = [k.checked_sub(1), (k < p).then_some(k)]
                    .into_iter()
                    .flatten()
                    .filter(|&j| self.rest[j])
                    .collect();
                for &j in &opened {
                    self.rest[j] = false;
                }
                if !opened.is_empty() {
                    self.corners.push((k, opened));
                }
            }
            Release::Rest(l) => self.rest[l] = false,
            Release::Bound(lo, hi) => {
                for j in lo..=hi {
                    self.at_bound[j] = 0;
                }
            }
        }
    }
}
