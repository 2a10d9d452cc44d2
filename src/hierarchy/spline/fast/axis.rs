//! One axis's primal active-set Newton method: the state (knot positions
//! and velocities, the active bounds), the reduced banded Hessian, the
//! ratio-tested Newton steps that land on bounds, and the snapping of
//! variables that all but reached one. The multipliers that release bounds
//! are in [`super::certify`]. Pure; depends on [`super::energy`] and the
//! banded Cholesky of [`crate::hierarchy::spline::unconstrained`].

use super::compress::Compressed;
use super::energy::{in_domain, ramp_energy, transfer, transfer_value};
use super::{DECREMENT_REL, NEWTON_ITERS, SNAP_DELTA, SNAP_U, SNAP_U_CLOSING};
use crate::hierarchy::spline::unconstrained::{BAND, Banded};

/// One axis in toward-terminal coordinates.
pub(super) struct Axis<'a> {
    pub(super) eta: &'a [f64],
    pub(super) tau: f64,
    pub(super) dock: bool,
    pub(super) y: Vec<f64>,
    pub(super) u: Vec<f64>,
    /// u_k fixed (at the measured u_0, at the docked 0, or active at 0).
    pub(super) fix_u: Vec<bool>,
    /// Interval k at rest: Δ_k = 0 (both end velocities fixed at 0).
    pub(super) rest: Vec<bool>,
    /// Bounds on y_k (the knot disc, when it is one-dimensional; a free
    /// end's y_p ≤ 0, never past the axis).
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    /// y_k held at its bound: +1 at hi, −1 at lo, 0 free.
    pub(super) at_bound: Vec<i8>,
    /// Velocities just released at the edge of a rest, with the rested
    /// intervals that released: see [`Axis::leave_corners`].
    pub(super) corners: Vec<(usize, Vec<usize>)>,
    /// The ramps (steps; 0: none) of interval 0 from rest and of interval
    /// p − 1 into the docked end ([`ramp_energy`]); never both on one
    /// interval.
    pub(super) ramps: Ramps,
    /// F and its full gradient (∂/∂y, ∂/∂u) at the point where
    /// [`Axis::newton`] last converged, for the multipliers (taken by
    /// [`Axis::certify_or_release`]; nothing moves in between).
    pub(super) converged_at: Option<(f64, Vec<f64>, Vec<f64>)>,
    /// The last [`Axis::newton`] stopped at a face minimum it reached by
    /// an exact step ([`Strategy::exact_faces`]) without checking the
    /// decrement: the certificate must check it before accepting.
    pub(super) unchecked: bool,
    pub(super) strategy: Strategy,
    /// Rests a wrong-sign multiplier would have released at the last bulk
    /// release, kept by [`Strategy::keep_still_rests`].
    pub(super) withheld: Vec<bool>,
    pub(super) stats: Stats,
    /// Long holds compressed: the knots' penalty weights and the locked
    /// rests ([`super::compress`]); `None`: every weight 1.
    pub(super) compressed: Option<&'a Compressed>,
}

/// What one axis's solve cost and how close to the face's minimum it
/// stopped.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Stats {
    /// Banded factorisations (the cost measure of the solve).
    pub(super) factorisations: usize,
    /// The largest entry of the last Newton step declined as below the
    /// decrement threshold (about the distance to the face's minimum: the
    /// accuracy the certificate leaves in the knot states).
    pub(super) last_step: f64,
}

/// Shortcuts of the outer loop that change the work, not the result (the
/// certificate is the same): both on by default; off, the solve takes the
/// longer sequence of earlier versions (the tests compare the two).
#[derive(Clone, Copy, Debug)]
pub(super) struct Strategy {
    /// A face whose minimum a full Newton step reached with every interval
    /// on E*'s Hermite branch at both ends of the step is not re-factorised
    /// to check the decrement, unless it is the last face (see
    /// [`Axis::newton`]).
    pub(super) exact_faces: bool,
    /// A bulk release leaves at rest the rested intervals both of whose end
    /// velocities stay fixed at 0 (see [`Axis::certify_or_release`]).
    pub(super) keep_still_rests: bool,
    /// A Newton step of length 0 that lands on nothing (cut to nothing by
    /// the wall of an interval about to close) ends the Newton call as a
    /// stall at once: the state is unchanged, so every later iteration
    /// would repeat it exactly up to [`NEWTON_ITERS`] and stall the same.
    pub(super) stop_stalls: bool,
}

impl Strategy {
    pub(super) const DEFAULT: Strategy = Strategy {
        exact_faces: true,
        keep_still_rests: true,
        stop_stalls: true,
    };
    #[cfg(test)]
    pub(super) const PLAIN: Strategy = Strategy {
        exact_faces: false,
        keep_still_rests: false,
        stop_stalls: false,
    };
}

/// One axis's acceleration ramps, in steps (0: none).
#[derive(Clone, Copy, Default)]
pub(super) struct Ramps {
    pub(super) start: f64,
    pub(super) dock: f64,
}

impl Ramps {
    /// The ramp of interval k of p: (r, whether it is the docking one).
    pub(super) fn of(&self, k: usize, p: usize) -> Option<(f64, bool)> {
        if k == 0 && self.start > 0.0 {
            Some((self.start, false))
        } else if k + 1 == p && self.dock > 0.0 {
            Some((self.dock, true))
        } else {
            None
        }
    }
}

/// An active bound: one to let go of, or one a step landed on.
#[derive(Clone, Copy)]
pub(super) enum Release {
    U(usize),
    Rest(usize),
    Bound(usize, usize),
}

/// Where each knot's y and u live in the reduced vector (None: fixed).
pub(super) struct Map {
    pub(super) y: Vec<Option<usize>>,
    pub(super) u: Vec<Option<usize>>,
    pub(super) n: usize,
}

impl Axis<'_> {
    pub(super) fn p(&self) -> usize {
        self.eta.len() - 1
    }

    /// The least energy of interval k in (Δ, u_k, u_{k+1}): E*, or on a
    /// ramped interval [`ramp_energy`] (its fixed end velocity, u_0 or the
    /// docked 0, left out of the derivatives).
    pub(super) fn energy(
        &self,
        k: usize,
        delta: f64,
        ua: f64,
        ub: f64,
    ) -> Option<(f64, [f64; 3], [[f64; 3]; 3])> {
        let Some((r, dock)) = self.ramps.of(k, self.p()) else {
            return transfer(delta, ua, ub);
        };
        if !in_domain(delta, ua, ub) {
            return None;
        }
        // The free velocity's slot: u_{k+1} from the start (u_0 fixed),
        // u_k into the dock (from rest, reversed).
        let (v, u0, slot) = if dock { (ua, 0.0, 1) } else { (ub, ua, 2) };
        let (e, g2, h2) = ramp_energy(delta, v, u0, r);
        let idx = [0, slot];
        let mut g = [0.0; 3];
        let mut h = [[0.0; 3]; 3];
        for i in 0..2 {
            g[idx[i]] = g2[i];
            for j in 0..2 {
                h[idx[i]][idx[j]] = h2[i][j];
            }
        }
        Some((e, g, h))
    }

    /// y_k fixed: the start, the docked end, or held at a bound.
    pub(super) fn pinned(&self, k: usize) -> bool {
        k == 0 || (self.dock && k == self.p()) || self.at_bound[k] != 0
    }

    pub(super) fn map(&self) -> Map {
        let p = self.p();
        // y groups: knots joined by rested intervals; a group holding a
        // fixed knot (0, or p when docked) is fixed.
        let mut group = vec![0usize; p + 1];
        for k in 1..=p {
            group[k] = if self.rest[k - 1] {
                group[k - 1]
            } else {
                group[k - 1] + 1
            };
        }
        let mut fixed = vec![false; group[p] + 1];
        for k in 0..=p {
            fixed[group[k]] |= self.pinned(k);
        }
        let fixed_group = |g: usize| fixed[g];
        let mut y = vec![None; p + 1];
        let mut u = vec![None; p + 1];
        let mut n = 0;
        for k in 0..=p {
            if !fixed_group(group[k]) {
                if k > 0 && group[k] == group[k - 1] {
                    y[k] = y[k - 1];
                } else {
                    y[k] = Some(n);
                    n += 1;
                }
            }
            if !self.fix_u[k] {
                u[k] = Some(n);
                n += 1;
            }
        }
        Map { y, u, n }
    }

    /// F at (y, u) (no derivatives: [`transfer_value`] off the ramps).
    pub(super) fn value(&self, y: &[f64], u: &[f64]) -> Option<f64> {
        let p = self.p();
        let mut f = 0.0;
        for k in 0..p {
            let (delta, ua, ub) = (y[k + 1] - y[k], u[k], u[k + 1]);
            f += if self.ramps.of(k, p).is_some() {
                self.energy(k, delta, ua, ub)?.0
            } else {
                transfer_value(delta, ua, ub)?
            };
        }
        for k in 0..=self.p() {
            f += self.tau * self.weight(k) * (y[k] - self.eta[k]).powi(2);
        }
        Some(f)
    }

    /// F, the full gradient (∂/∂y_k, ∂/∂u_k) and the reduced banded Hessian
    /// and gradient.
    #[allow(clippy::type_complexity)]
    pub(super) fn assemble(
        &self,
        map: &Map,
    ) -> Option<(f64, Vec<f64>, Vec<f64>, Banded, Vec<f64>)> {
        let p = self.p();
        let mut gy = vec![0.0; p + 1];
        let mut gu = vec![0.0; p + 1];
        let mut h = Banded::new(map.n);
        let mut f = 0.0;
        for k in 0..p {
            let (e, g3, h3) =
                self.energy(k, self.y[k + 1] - self.y[k], self.u[k], self.u[k + 1])?;
            f += e;
            // Variables (y_k, u_k, y_{k+1}, u_{k+1}); Δ = y_{k+1} − y_k, so
            // variable r is `sign[r]` times E*'s argument `arg[r]`.
            const ARG: [usize; 4] = [0, 1, 0, 2];
            const SIGN: [f64; 4] = [-1.0, 1.0, 1.0, 1.0];
            let idx = [map.y[k], map.u[k], map.y[k + 1], map.u[k + 1]];
            gy[k] -= g3[0];
            gu[k] += g3[1];
            gy[k + 1] += g3[0];
            gu[k + 1] += g3[2];
            for r in 0..4 {
                let Some(i) = idx[r] else { continue };
                for c in r..4 {
                    let Some(j) = idx[c] else { continue };
                    if i.abs_diff(j) > BAND {
                        return None;
                    }
                    let v = SIGN[r] * SIGN[c] * h3[ARG[r]][ARG[c]];
                    // Merged knots (same index) get both cross terms.
                    let v = if i == j && r != c { 2.0 * v } else { v };
                    h.add(i, j, v);
                }
            }
        }
        for k in 0..=p {
            let r = self.y[k] - self.eta[k];
            let tau = self.tau * self.weight(k);
            f += tau * r * r;
            gy[k] += 2.0 * tau * r;
            if let Some(i) = map.y[k] {
                h.add(i, i, 2.0 * tau);
            }
        }
        let mut g = vec![0.0; map.n];
        for k in 0..=p {
            if let Some(i) = map.y[k] {
                g[i] += gy[k];
            }
            if let Some(i) = map.u[k] {
                g[i] += gu[k];
            }
        }
        Some((f, gy, gu, h, g))
    }

    /// The point a step of `alpha` along the reduced direction `d` reaches,
    /// into `y` and `u` (buffers reused across the line search's trials).
    pub(super) fn apply(
        &self,
        map: &Map,
        d: &[f64],
        alpha: f64,
        y: &mut Vec<f64>,
        u: &mut Vec<f64>,
    ) {
        y.clone_from(&self.y);
        u.clone_from(&self.u);
        for k in 0..y.len() {
            if let Some(i) = map.y[k] {
                y[k] += alpha * d[i];
            }
            if let Some(i) = map.u[k] {
                u[k] += alpha * d[i];
            }
        }
    }

    /// Every interval off the ramps on E*'s Hermite branch at (y, u), where
    /// E* is the unconstrained Hermite energy (a quadratic).
    fn hermite_everywhere(&self, y: &[f64], u: &[f64]) -> bool {
        let p = self.p();
        (0..p).all(|k| {
            let (delta, ua, ub) = (y[k + 1] - y[k], u[k], u[k + 1]);
            self.ramps.of(k, p).is_some() || 3.0 * delta >= ua + ub - (ua * ub).sqrt()
        })
    }

    /// Newton on the current active face, which grows as variables reach
    /// their bounds: the step is cut at the first bound it would cross (a
    /// velocity at 0, a knot at its disc bound, an interval whose two end
    /// velocities are fixed at 0 closing to a rest), lands exactly on it and
    /// fixes it there. An interval with a moving end velocity cannot close
    /// (E* grows like 1/Δ): there the step stops short. Returns whether it
    /// converged (decrement below [`DECREMENT_REL`]·F on the final face).
    ///
    /// With `exact_ok`, a full step (not cut by a bound) from a point with
    /// every interval on the Hermite branch to another such point also
    /// counts as converged, unchecked ([`Axis::unchecked`]): the Hermite
    /// energy Q is a quadratic with E* ≥ Q everywhere (the least energy of
    /// monotone transfers is at least that of all transfers) and E* = Q
    /// there, so the step's end, Q's minimum on the face, is F's. Only the
    /// multipliers are read at such a point; the certificate re-checks the
    /// decrement before accepting it.
    pub(super) fn newton(&mut self, exact_ok: bool) -> Option<bool> {
        let p = self.p();
        self.converged_at = None;
        self.unchecked = false;
        let mut map = self.map();
        // Trial points of the line search and the bounds a step landed on.
        let (mut y, mut u) = (Vec::new(), Vec::new());
        let mut landed: Vec<Release> = Vec::new();
        for _ in 0..NEWTON_ITERS {
            let (f, gy, gu, h, g) = self.assemble(&map)?;
            if map.n == 0 {
                self.converged_at = Some((f, gy, gu));
                return Some(true);
            }
            let neg: Vec<f64> = g.iter().map(|x| -x).collect();
            // Singular: variables crowding a bound (an interval closing
            // with a velocity at 1e-11, whose rest-branch curvature blows
            // up) — the caller snaps them onto it, as after a stall.
            self.stats.factorisations += 1;
            let Some(d) = h.solve(neg) else {
                return Some(false);
            };
            let dec: f64 = -g.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>();
            if !dec.is_finite() {
                return None;
            }
            if dec <= DECREMENT_REL * f.max(1e-12) {
                self.stats.last_step = d.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
                self.converged_at = Some((f, gy, gu));
                return Some(true);
            }
            let dy = |k: usize| map.y[k].map_or(0.0, |i| d[i]);
            let du = |k: usize| map.u[k].map_or(0.0, |i| d[i]);
            // Ratio test. `land` is the longest step to a bound the point may
            // sit on; `wall` the step at which an interval with a moving end
            // velocity would close (outside F's domain).
            let mut land = 1.0f64;
            let mut wall = f64::INFINITY;
            for k in 0..=p {
                let dk = du(k);
                if map.u[k].is_some() && dk < 0.0 {
                    land = land.min(self.u[k] / -dk);
                }
                let dk = dy(k);
                if map.y[k].is_some() {
                    if dk > 0.0 {
                        land = land.min((self.hi[k] - self.y[k]) / dk);
                    } else if dk < 0.0 {
                        land = land.min((self.lo[k] - self.y[k]) / dk);
                    }
                }
            }
            for k in 0..p {
                let closing = dy(k) - dy(k + 1);
                if self.rest[k] || closing <= 0.0 {
                    continue;
                }
                let a = (self.y[k + 1] - self.y[k]) / closing;
                let stops =
                    self.fix_u[k] && self.fix_u[k + 1] && self.u[k] == 0.0 && self.u[k + 1] == 0.0;
                if stops {
                    land = land.min(a);
                } else {
                    wall = wall.min(a);
                }
            }
            let land = land.max(0.0);
            // Short of the wall: E* is finite but steep there.
            let mut alpha = if wall <= land { 0.5 * wall } else { land };
            let mut moved = false;
            // Q's step: from the Hermite branch everywhere, uncut by a bound.
            let quadratic =
                exact_ok && land >= 1.0 && wall > 1.0 && self.hermite_everywhere(&self.y, &self.u);
            landed.clear();
            for _ in 0..60 {
                let clamp = alpha == land && land < 1.0;
                self.apply(&map, &d, alpha, &mut y, &mut u);
                landed.clear();
                if clamp {
                    // Land exactly on the blocking bound(s): whatever crossed
                    // it (by rounding, at the same step) is put back on it.
                    for k in 0..=p {
                        let dk = du(k);
                        if map.u[k].is_some()
                            && (u[k] < 0.0 || (dk < 0.0 && self.u[k] / -dk <= land * (1.0 + 1e-12)))
                        {
                            u[k] = 0.0;
                            landed.push(Release::U(k));
                        }
                        if map.y[k].is_some() && !(self.lo[k] < y[k] && y[k] < self.hi[k]) {
                            y[k] = y[k].clamp(self.lo[k], self.hi[k]);
                            landed.push(Release::Bound(k, k));
                        }
                    }
                    for k in 0..p {
                        let closing = dy(k) - dy(k + 1);
                        let stops = u[k] == 0.0 && u[k + 1] == 0.0;
                        if !self.rest[k]
                            && closing > 0.0
                            && stops
                            && y[k + 1] - y[k] <= 1e-12 * (1.0 + y[k].abs())
                        {
                            // Close the interval: the moving side (with what
                            // rests joined to it) comes onto the other.
                            let (mut j, target) = if map.y[k + 1].is_some() {
                                (k + 1, y[k])
                            } else {
                                (k, y[k + 1])
                            };
                            let forward = j == k + 1;
                            loop {
                                y[j] = target;
                                if forward {
                                    if j == p || !self.rest[j] {
                                        break;
                                    }
                                    j += 1;
                                } else {
                                    if j == 0 || !self.rest[j - 1] {
                                        break;
                                    }
                                    j -= 1;
                                }
                            }
                            landed.push(Release::Rest(k));
                        }
                    }
                }
                if let Some(ft) = self.value(&y, &u)
                    && ft <= f - 1e-4 * alpha * dec
                {
                    std::mem::swap(&mut self.y, &mut y);
                    std::mem::swap(&mut self.u, &mut u);
                    moved = true;
                    if quadratic && alpha == 1.0 && self.hermite_everywhere(&self.y, &self.u) {
                        let (f, gy, gu, _, _) = self.assemble(&map)?;
                        self.converged_at = Some((f, gy, gu));
                        self.unchecked = true;
                        return Some(true);
                    }
                    break;
                }
                alpha *= 0.5;
            }
            if !moved || (self.strategy.stop_stalls && alpha == 0.0 && landed.is_empty()) {
                return Some(false);
            }
            if !landed.is_empty() {
                self.hold(&landed);
                map = self.map();
            }
        }
        Some(false)
    }

    /// Puts the bounds a step landed on into the active set.
    pub(super) fn hold(&mut self, landed: &[Release]) {
        for &r in landed {
            match r {
                Release::U(k) => self.fix_u[k] = true,
                Release::Rest(k) => {
                    self.rest[k] = true;
                    self.fix_u[k] = true;
                    self.fix_u[k + 1] = true;
                }
                Release::Bound(k, _) => {
                    self.at_bound[k] = if self.y[k] >= self.hi[k] { 1 } else { -1 };
                }
            }
        }
        self.join_rests();
    }

    /// Moves variables that reached a bound onto it (and the face).
    pub(super) fn snap(&mut self) -> bool {
        let p = self.p();
        let mut changed = false;
        for k in 0..=p {
            if !self.fix_u[k] && self.u[k] <= SNAP_U {
                self.fix_u[k] = true;
                self.u[k] = 0.0;
                changed = true;
            }
        }
        // An interval all but closed (Δ at rounding level) whose end
        // velocities are small but not yet at the snap level: Newton
        // approaches such a wall geometrically (the rest branch's curvature
        // ~ u³/Δ³ turns the Hessian singular first), so guess the rest; the
        // multipliers release it if that is wrong.
        for k in 0..p {
            let closing = self.y[k + 1] - self.y[k] <= SNAP_DELTA;
            // Fixed velocities (the measured start, the dock) stay as they are.
            let slow = [k, k + 1].map(|j| {
                if self.fix_u[j] {
                    self.u[j] == 0.0
                } else {
                    self.u[j] <= SNAP_U_CLOSING
                }
            });
            if !self.rest[k] && closing && slow[0] && slow[1] {
                for j in [k, k + 1] {
                    if !self.fix_u[j] {
                        self.fix_u[j] = true;
                        self.u[j] = 0.0;
                        changed = true;
                    }
                }
            }
        }
        for k in 0..p {
            if !self.rest[k]
                && self.fix_u[k]
                && self.fix_u[k + 1]
                && self.u[k] == 0.0
                && self.u[k + 1] == 0.0
                && self.y[k + 1] - self.y[k] <= SNAP_DELTA
            {
                self.rest[k] = true;
                changed = true;
            }
        }
        for k in 1..=p {
            if self.pinned(k) {
                continue;
            }
            if self.y[k] >= self.hi[k] - SNAP_DELTA {
                self.at_bound[k] = 1;
                self.y[k] = self.hi[k];
                changed = true;
            } else if self.y[k] <= self.lo[k] + SNAP_DELTA {
                self.at_bound[k] = -1;
                self.y[k] = self.lo[k];
                changed = true;
            }
        }
        if changed {
            self.join_rests();
        }
        changed
    }

    /// Makes every run of rested intervals one position (its fixed knot's,
    /// if it has one, else its first).
    pub(super) fn join_rests(&mut self) {
        let p = self.p();
        let mut k = 0;
        while k < p {
            if !self.rest[k] {
                k += 1;
                continue;
            }
            let start = k;
            while k < p && self.rest[k] {
                k += 1;
            }
            let value = (start..=k)
                .find(|&j| self.pinned(j))
                .map_or(self.y[start], |j| self.y[j]);
            for j in start..=k {
                self.y[j] = value;
            }
        }
    }
}
