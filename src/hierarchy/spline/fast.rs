//! The structured exact fast path for one vehicle without separation
//! constraints: the continuous problem solved directly in the integer-knot
//! states, with a certificate, falling back to the conic solve otherwise.
//! Pure; depends on [`super`] only.
#![allow(clippy::needless_range_loop)] // knot-indexed arrays read best as loops
//!
//! With the knot discs inactive the two axes decouple, and on one axis (in
//! the toward-terminal coordinate y, velocity u) the continuous optimum is
//! min F(z), F = Σ_k E*(Δ_k, u_k, u_{k+1}) + τ Σ_k (y_k − η_k)², E* the
//! closed-form least-energy monotone transfer ([`super::monotone_transfer_energy`]),
//! Δ_k = y_{k+1} − y_k. F is convex (a partial minimum of a convex problem),
//! C¹ inside its domain and piecewise C², with the Hessian block-banded (each
//! E* couples two neighbouring knots). We run Newton's method with a banded
//! Cholesky on a primal active set — knot velocities fixed at u_k = 0 and
//! whole intervals at rest (Δ_k = 0, both end velocities 0, where E* is
//! positively homogeneous of degree 2 and so adds nothing to first order).
//! Each Newton step is cut at the first bound it would cross and lands on it
//! exactly, which joins the active set (a ratio test, as in a primal
//! active-set QP method); at a face's minimum every bound with a wrong-sign
//! multiplier is released at once, and only the most violated one when
//! that made no progress. A singular Hessian (iterates crowding the wall of
//! an interval about to close, Δ ~ 1e-12 with an end velocity ~ 1e-6, as
//! when an axis whose waypoints are all 0 starts a little off its line) is
//! treated like a stalled face: variables that all but reached a bound are
//! snapped onto it, an all but closed interval with slow ends (≤ 1e-4)
//! becoming a rest, and the multipliers release any wrong guess.
//!
//! Certificate (else `None`, and the caller runs clarabel): the Newton
//! decrement on the free variables is below 1e-13·F (so F is within that of
//! its minimum on the active face, F being convex); every fixed u_k = 0 has
//! ∂F/∂u_k ≥ 0 and every run of rested intervals has non-negative
//! multipliers (partial sums of ∂F/∂y), which with convexity are the
//! optimality conditions of the continuous problem on the axis; and the
//! knot discs hold strictly on the 2-D result (and a free end is not past
//! the axis), so their multipliers are zero and the 2-D KKT conditions are
//! the two axes' together. The path is then rebuilt exactly: per interval
//! the Hermite cubic, or decelerate–rest–accelerate with the closed-form
//! times ([`super::rest_durations`]), both axes split at the union of their
//! breakpoints.
//!
//! Acceleration ramps (`super::Params::ramp_steps`): interval 0 of an axis
//! starting at rest and interval p − 1 into the docked end are then not E*
//! but [`ramp_energy`], the energy of one cubic ramp from zero acceleration
//! joined C² to one cubic, a quadratic in the interval's free end state,
//! relaxed (monotonicity not imposed); the certificate also requires both
//! cubics strictly monotone, where the relaxed optimum is the optimum. A
//! one-step path with both ramps on its one interval goes to clarabel.

use super::unconstrained::Banded;
use super::{EndCondition, Piece, Problem, Spline, rest_durations};

const NEWTON_ITERS: usize = 80;
const OUTER_ITERS: usize = 400;
const DECREMENT_REL: f64 = 1e-13;
const SNAP_U: f64 = 1e-7;
/// End velocities of an all but closed interval snapped to 0 (see `snap`).
const SNAP_U_CLOSING: f64 = 1e-4;
const SNAP_DELTA: f64 = 1e-8;

/// E*(Δ, ua, ub) on a unit interval with its gradient and Hessian in
/// (Δ, ua, ub); `None` outside the domain.
fn transfer(delta: f64, ua: f64, ub: f64) -> Option<(f64, [f64; 3], [[f64; 3]; 3])> {
    if !in_domain(delta, ua, ub) {
        return None;
    }
    if 3.0 * delta >= ua + ub - (ua * ub).sqrt() {
        // Hermite: 12 m² + (ub − ua)², m = Δ − (ua + ub)/2.
        let m = delta - 0.5 * (ua + ub);
        let e = ub - ua;
        let gm = [1.0, -0.5, -0.5];
        let ge = [0.0, -1.0, 1.0];
        let mut h = [[0.0; 3]; 3];
        let mut g = [0.0; 3];
        for i in 0..3 {
            g[i] = 24.0 * m * gm[i] + 2.0 * e * ge[i];
            for j in 0..3 {
                h[i][j] = 24.0 * gm[i] * gm[j] + 2.0 * ge[i] * ge[j];
            }
        }
        Some((12.0 * m * m + e * e, g, h))
    } else {
        // Rest: c s²/Δ, s = ua^1.5 + ub^1.5, c = 4/9.
        let c = 4.0 / 9.0;
        let (ra, rb) = (ua.sqrt(), ub.sqrt());
        let s = ua * ra + ub * rb;
        let ds = [0.0, 1.5 * ra, 1.5 * rb];
        // s'' = 0.75/√u, capped below u = 1e-4: the curvature is infinite at
        // u = 0, which would freeze a velocity there; an underestimate only
        // damps Newton (the line search keeps it a descent) and makes the
        // decrement test more conservative.
        let dds = [0.0, 0.75 / ra.max(1e-2), 0.75 / rb.max(1e-2)];
        let f = c * s * s / delta;
        let mut g = [0.0; 3];
        let mut h = [[0.0; 3]; 3];
        g[0] = -c * s * s / (delta * delta);
        for i in 1..3 {
            g[i] = 2.0 * c * s * ds[i] / delta;
        }
        h[0][0] = 2.0 * c * s * s / (delta * delta * delta);
        for i in 1..3 {
            h[0][i] = -2.0 * c * s * ds[i] / (delta * delta);
            h[i][0] = h[0][i];
            for j in 1..3 {
                h[i][j] = 2.0 * c * ds[i] * ds[j] / delta;
            }
            h[i][i] += 2.0 * c * s * dds[i] / delta;
        }
        Some((f, g, h))
    }
}

/// The least ∫ẍ² on a unit interval of an axis that ramps: from velocity
/// u0 with zero acceleration, one cubic x = u0·τ + cτ³ on [0, r], then one
/// cubic on [r, 1] to displacement Δ and end velocity v, the two joined
/// with continuous acceleration, which fixes c = (3Δ − (3r + 2h)u0 − hv)/(3r),
/// h = 1 − r (see [`ramp_shape`]). A convex quadratic in (Δ, v), here for
/// all (Δ, v): monotonicity is checked on the result ([`ramp_is_monotone`]),
/// so that where it holds strictly the relaxed optimum is the optimum. The
/// interval into a docked end (to rest with zero acceleration) is the same
/// path from rest reversed in time: the same energy in (Δ, v_a), u0 = 0.
fn ramp_energy(delta: f64, v: f64, u0: f64, r: f64) -> (f64, [f64; 2], [[f64; 2]; 2]) {
    let h = 1.0 - r;
    // E = Σ w ℓ², ℓ = gᵀ(Δ, v) + b affine: the ramp's 12r³c², and the
    // second cubic's Hermite energy 12m²/h³ + e²/h from its start state
    // (u0·r + cr³, u0 + 3cr²).
    let (gc, bc) = (
        [1.0 / r, -h / (3.0 * r)],
        -u0 * (3.0 * r + 2.0 * h) / (3.0 * r),
    );
    let k1 = r * r * r + 1.5 * h * r * r;
    let gm = [1.0 - k1 * gc[0], -0.5 * h - k1 * gc[1]];
    let bm = -k1 * bc - u0 * (r + 0.5 * h);
    let ge = [-3.0 * r * r * gc[0], 1.0 - 3.0 * r * r * gc[1]];
    let be = -u0 - 3.0 * r * r * bc;
    let terms = [
        (12.0 * r * r * r, gc, bc),
        (12.0 / (h * h * h), gm, bm),
        (1.0 / h, ge, be),
    ];
    let mut e = 0.0;
    let mut g = [0.0; 2];
    let mut hess = [[0.0; 2]; 2];
    for (w, gl, b) in terms {
        let l = gl[0] * delta + gl[1] * v + b;
        e += w * l * l;
        for i in 0..2 {
            g[i] += 2.0 * w * l * gl[i];
            for j in 0..2 {
                hess[i][j] += 2.0 * w * gl[i] * gl[j];
            }
        }
    }
    (e, g, hess)
}

/// The ramp of [`ramp_energy`]: c, and the second cubic's start state
/// (displacement, velocity) at τ = r.
fn ramp_shape(delta: f64, v: f64, u0: f64, r: f64) -> (f64, f64, f64) {
    let h = 1.0 - r;
    let c = (3.0 * delta - (3.0 * r + 2.0 * h) * u0 - h * v) / (3.0 * r);
    (c, u0 * r + c * r * r * r, u0 + 3.0 * c * r * r)
}

/// Both cubics of a ramp strictly monotone (the ramp from rest may start
/// at zero velocity, the free end may be at rest), or the interval at rest.
fn ramp_is_monotone(delta: f64, v: f64, u0: f64, r: f64) -> bool {
    let scale = delta.abs() + v.abs() + u0.abs();
    if scale == 0.0 {
        return true;
    }
    let tol = 1e-9 * scale;
    let (c, dr, vr) = ramp_shape(delta, v, u0, r);
    let h = 1.0 - r;
    let beta = 3.0 * (delta - dr) / h - vr - v;
    // ẋ = u0 + 3cτ² on the ramp: least at τ = 0 (c ≥ 0) or at r.
    let ramp_ok = if u0 == 0.0 {
        c > tol
    } else {
        u0 > 0.0 && vr > tol
    };
    // The free end may be at rest (its bound u ≥ 0 active, which the
    // active set handles): with β > 0 the cubic is then positive up to it,
    // and the monotone set is locally that bound alone.
    ramp_ok && v >= 0.0 && beta + (vr * v).sqrt() > tol
}

/// Position (relative to the interval's start) and velocity of a ramp
/// from u0 at s ∈ [0, 1].
fn ramp_state(s: f64, delta: f64, v: f64, u0: f64, r: f64) -> (f64, f64) {
    let (c, dr, vr) = ramp_shape(delta, v, u0, r);
    if s <= r {
        return (u0 * s + c * s * s * s, u0 + 3.0 * c * s * s);
    }
    let h = 1.0 - r;
    let d = delta - dr;
    let c2 = (3.0 * d / h - 2.0 * vr - v) / h;
    let c3 = (-2.0 * d / h + vr + v) / (h * h);
    let x = s - r;
    (
        dr + x * (vr + x * (c2 + x * c3)),
        vr + x * (2.0 * c2 + 3.0 * x * c3),
    )
}

/// Where [`transfer`] is defined (a monotone transfer exists).
#[inline]
fn in_domain(delta: f64, ua: f64, ub: f64) -> bool {
    !(delta < 0.0 || ua < 0.0 || ub < 0.0 || (delta == 0.0 && ua + ub > 0.0))
}

/// One axis in toward-terminal coordinates.
struct Axis<'a> {
    eta: &'a [f64],
    tau: f64,
    dock: bool,
    y: Vec<f64>,
    u: Vec<f64>,
    /// u_k fixed (at the measured u_0, at the docked 0, or active at 0).
    fix_u: Vec<bool>,
    /// Interval k at rest: Δ_k = 0 (both end velocities fixed at 0).
    rest: Vec<bool>,
    /// Bounds on y_k (the knot disc, when it is one-dimensional; a free
    /// end's y_p ≤ 0, never past the axis).
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// y_k held at its bound: +1 at hi, −1 at lo, 0 free.
    at_bound: Vec<i8>,
    /// Velocities just released at the edge of a rest, with the rested
    /// intervals that released: see [`Axis::leave_corners`].
    corners: Vec<(usize, Vec<usize>)>,
    /// The ramps (steps; 0: none) of interval 0 from rest and of interval
    /// p − 1 into the docked end ([`ramp_energy`]); never both on one
    /// interval.
    ramps: Ramps,
}

/// One axis's acceleration ramps, in steps (0: none).
#[derive(Clone, Copy, Default)]
struct Ramps {
    start: f64,
    dock: f64,
}

impl Ramps {
    /// The ramp of interval k of p: (r, whether it is the docking one).
    fn of(&self, k: usize, p: usize) -> Option<(f64, bool)> {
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
enum Release {
    U(usize),
    Rest(usize),
    Bound(usize, usize),
}

/// Where each knot's y and u live in the reduced vector (None: fixed).
struct Map {
    y: Vec<Option<usize>>,
    u: Vec<Option<usize>>,
    n: usize,
}

impl Axis<'_> {
    fn p(&self) -> usize {
        self.eta.len() - 1
    }

    /// The least energy of interval k in (Δ, u_k, u_{k+1}): E*, or on a
    /// ramped interval [`ramp_energy`] (its fixed end velocity, u_0 or the
    /// docked 0, left out of the derivatives).
    fn energy(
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
    fn pinned(&self, k: usize) -> bool {
        k == 0 || (self.dock && k == self.p()) || self.at_bound[k] != 0
    }

    fn map(&self) -> Map {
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

    /// F, and its gradient in the full (y, u) coordinates.
    fn value(&self, y: &[f64], u: &[f64]) -> Option<f64> {
        let mut f = 0.0;
        for k in 0..self.p() {
            f += self.energy(k, y[k + 1] - y[k], u[k], u[k + 1])?.0;
        }
        for k in 0..=self.p() {
            f += self.tau * (y[k] - self.eta[k]).powi(2);
        }
        Some(f)
    }

    /// F, the full gradient (∂/∂y_k, ∂/∂u_k) and the reduced banded Hessian
    /// and gradient.
    #[allow(clippy::type_complexity)]
    fn assemble(&self, map: &Map) -> Option<(f64, Vec<f64>, Vec<f64>, Banded, Vec<f64>)> {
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
                    if i.abs_diff(j) > super::unconstrained::BAND {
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
            f += self.tau * r * r;
            gy[k] += 2.0 * self.tau * r;
            if let Some(i) = map.y[k] {
                h.add(i, i, 2.0 * self.tau);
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

    fn apply(&self, map: &Map, d: &[f64], alpha: f64) -> (Vec<f64>, Vec<f64>) {
        let mut y = self.y.clone();
        let mut u = self.u.clone();
        for k in 0..y.len() {
            if let Some(i) = map.y[k] {
                y[k] += alpha * d[i];
            }
            if let Some(i) = map.u[k] {
                u[k] += alpha * d[i];
            }
        }
        (y, u)
    }

    /// Newton on the current active face, which grows as variables reach
    /// their bounds: the step is cut at the first bound it would cross (a
    /// velocity at 0, a knot at its disc bound, an interval whose two end
    /// velocities are fixed at 0 closing to a rest), lands exactly on it and
    /// fixes it there. An interval with a moving end velocity cannot close
    /// (E* grows like 1/Δ): there the step stops short. Returns whether it
    /// converged (decrement below [`DECREMENT_REL`]·F on the final face).
    fn newton(&mut self) -> Option<bool> {
        let p = self.p();
        let mut map = self.map();
        for _ in 0..NEWTON_ITERS {
            let (f, _, _, h, g) = self.assemble(&map)?;
            if map.n == 0 {
                return Some(true);
            }
            let neg: Vec<f64> = g.iter().map(|x| -x).collect();
            // Singular: variables crowding a bound (an interval closing
            // with a velocity at 1e-11, whose rest-branch curvature blows
            // up) — the caller snaps them onto it, as after a stall.
            let Some(d) = h.solve(neg) else {
                return Some(false);
            };
            let dec: f64 = -g.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>();
            if !dec.is_finite() {
                return None;
            }
            if dec <= DECREMENT_REL * f.max(1e-12) {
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
            let mut landed: Vec<Release> = Vec::new();
            for _ in 0..60 {
                let clamp = alpha == land && land < 1.0;
                let (mut y, mut u) = self.apply(&map, &d, alpha);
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
                    self.y = y;
                    self.u = u;
                    moved = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !moved {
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
    fn hold(&mut self, landed: &[Release]) {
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
    fn snap(&mut self) -> bool {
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
    fn join_rests(&mut self) {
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

    /// Checks the multipliers of the active bounds; frees the wrong ones.
    /// Returns true if the point is optimal.
    fn certify_or_release(&mut self, measured_u0: bool, bulk: bool) -> Option<bool> {
        let map = self.map();
        let (f, gy, gu, _, _) = self.assemble(&map)?;
        let tol = 1e-7 * (1.0 + f.abs());
        let p = self.p();
        // `bulk`: every bound with a wrong-sign multiplier is released;
        // otherwise only the most violated one (the usual active-set rule:
        // the Newton direction on the larger face then moves it off its
        // bound).
        let mut worst: Option<(f64, Release)> = None;
        let mut all: Vec<Release> = Vec::new();
        let mut consider = |w: &mut Option<(f64, Release)>, m: f64, r: Release| {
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
            return Some(true);
        };
        let chosen = if bulk { all } else { vec![one] };
        for r in chosen {
            self.release(r);
        }
        Some(false)
    }

    /// Knots joined to knot `k` by rests.
    fn group(&self, k: usize) -> std::ops::RangeInclusive<usize> {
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
    fn leave_corners(&mut self) {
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

    fn release(&mut self, r: Release) {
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

/// Rest breakpoints of interval k on one axis (absolute times), if it rests.
fn rest_window(k: usize, y: &[f64], u: &[f64]) -> Option<(f64, f64)> {
    let (delta, ua, ub) = (y[k + 1] - y[k], u[k], u[k + 1]);
    if 3.0 * delta >= ua + ub - (ua * ub).sqrt() {
        return None;
    }
    let (t1, t2) = rest_durations(delta, ua, ub);
    Some((k as f64 + t1, k as f64 + 1.0 - t2))
}

/// The exact one-axis path at time t inside interval k.
fn axis_state(k: usize, t: f64, y: &[f64], u: &[f64]) -> (f64, f64) {
    let s = (t - k as f64).clamp(0.0, 1.0);
    let (ya, yb, ua, ub) = (y[k], y[k + 1], u[k], u[k + 1]);
    let delta = yb - ya;
    if 3.0 * delta >= ua + ub - (ua * ub).sqrt() {
        let c2 = 3.0 * delta - 2.0 * ua - ub;
        let c3 = -2.0 * delta + ua + ub;
        return (
            ya + s * (ua + s * (c2 + s * c3)),
            ua + s * (2.0 * c2 + 3.0 * s * c3),
        );
    }
    let (t1, t2) = rest_durations(delta, ua, ub);
    if t1 > 0.0 && s <= t1 {
        let r = s / t1;
        return (
            ya + ua * t1 * (r - r * r + r * r * r / 3.0),
            ua * (1.0 - r).powi(2),
        );
    }
    if t2 > 0.0 && s >= 1.0 - t2 {
        let w = (s - (1.0 - t2)) / t2;
        return (yb - ub * t2 / 3.0 * (1.0 - w * w * w), ub * w * w);
    }
    (ya + ua * t1 / 3.0, 0.0)
}

/// Knot positions to start from: y0, then the waypoints made strictly
/// increasing outside the given rests; with a docked end, spread evenly
/// between y0 and 0 over the moving intervals when that does not fit.
/// `None` if no such start lies in the bounds.
fn start_positions(
    eta: &[f64],
    y0: f64,
    dock: bool,
    rest: &[bool],
    lo: &[f64],
    hi: &[f64],
) -> Option<Vec<f64>> {
    let p = eta.len() - 1;
    let mut y = vec![0.0; p + 1];
    y[0] = y0;
    for k in 1..=p {
        y[k] = if rest[k - 1] {
            y[k - 1]
        } else {
            eta[k].max(y[k - 1] + 0.05).clamp(lo[k], hi[k])
        };
    }
    let ordered = |y: &[f64]| {
        (0..p).all(|k| {
            if rest[k] {
                y[k + 1] == y[k]
            } else {
                y[k + 1] > y[k]
            }
        })
    };
    let bounded = |y: &[f64]| (0..=p).all(|k| lo[k] <= y[k] && y[k] <= hi[k]);
    if dock && !(y[p] == 0.0 && ordered(&y)) {
        let moves = rest.iter().filter(|&&r| !r).count();
        if moves == 0 || y0 >= 0.0 {
            return None;
        }
        let mut m = 0;
        for k in 1..=p {
            if !rest[k - 1] {
                m += 1;
            }
            y[k] = y0 * (1.0 - m as f64 / moves as f64);
        }
        y[p] = 0.0;
    }
    (ordered(&y) && bounded(&y)).then_some(y)
}

/// Solves one axis; `None` if the certificate fails.
fn solve_axis(
    eta: &[f64],
    y0: f64,
    u0: f64,
    tau: f64,
    dock: bool,
    half_width: Option<&[f64]>,
    ramps: Ramps,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let p = eta.len() - 1;
    let mut lo = vec![f64::NEG_INFINITY; p + 1];
    let mut hi = vec![f64::INFINITY; p + 1];
    if let Some(w) = half_width {
        for k in 1..=p {
            lo[k] = eta[k] - w[k];
            hi[k] = eta[k] + w[k];
        }
    }
    if !dock {
        hi[p] = hi[p].min(0.0);
    }
    let mut fix_u = vec![false; p + 1];
    fix_u[0] = true;
    if dock {
        fix_u[p] = true;
    }
    // Start: every hold of the waypoints rests (unless the vehicle is moving
    // at t = 0 there); the multipliers free what should move.
    let mut rest = vec![false; p];
    for k in 0..p {
        if eta[k + 1] == eta[k] && !(k == 0 && u0 > 0.0) {
            rest[k] = true;
            fix_u[k] = true;
            fix_u[k + 1] = true;
        }
    }
    let y = match start_positions(eta, y0, dock, &rest, &lo, &hi) {
        Some(y) => y,
        None => {
            // The leading hold cannot rest at y0 (it runs into the docked
            // end, or leaves no room before it): let it move.
            for k in 0..p {
                if !rest[k] {
                    break;
                }
                rest[k] = false;
                fix_u[k + 1] = dock && k + 1 == p;
            }
            start_positions(eta, y0, dock, &rest, &lo, &hi)?
        }
    };
    let mut u = vec![0.0; p + 1];
    u[0] = u0;
    for k in 1..=p {
        if !fix_u[k] {
            let right = if k < p { y[k + 1] - y[k] } else { 0.0 };
            u[k] = (0.5 * (y[k] - y[k - 1] + right)).max(1e-3);
        }
    }
    let mut axis = Axis {
        eta,
        tau,
        dock,
        y,
        u,
        fix_u,
        rest,
        lo,
        hi,
        at_bound: vec![0; p + 1],
        corners: Vec::new(),
        ramps,
    };
    axis.join_rests();
    axis.value(&axis.y, &axis.u)?;
    if (0..=p).any(|k| !(axis.lo[k] <= axis.y[k] && axis.y[k] <= axis.hi[k])) {
        return None;
    }
    // Release every wrong bound at once; a round that then makes no
    // progress (the Newton direction on the larger face sends the released
    // variables straight back onto their bounds) is redone releasing only
    // the most violated one, for which the direction moves it off its bound;
    // if even that makes none, the released velocity sits at a corner of the
    // domain and is stepped off it ([`Axis::leave_corners`]) before giving up.
    let mut bulk = true;
    let mut corner_step = false;
    let mut last_f = f64::INFINITY;
    for _ in 0..OUTER_ITERS {
        let converged = axis.newton()?;
        if !converged {
            if axis.snap() {
                continue;
            }
            return None;
        }
        let f = axis.value(&axis.y, &axis.u)?;
        let progressed = f < last_f - 1e-15 * f.abs();
        if !progressed && !bulk && corner_step {
            return None;
        }
        let use_corner = !progressed && !bulk;
        bulk = progressed;
        last_f = f;
        if axis.certify_or_release(true, bulk)? {
            // The ramps' energy is relaxed (monotonicity unchecked): the
            // relaxed optimum is the optimum where they are strictly
            // monotone; elsewhere clarabel decides.
            let ramps_hold = (0..p).all(|k| {
                axis.ramps.of(k, p).is_none_or(|(r, dock)| {
                    let d = axis.y[k + 1] - axis.y[k];
                    if dock {
                        ramp_is_monotone(d, axis.u[k], 0.0, r)
                    } else {
                        ramp_is_monotone(d, axis.u[k + 1], axis.u[k], r)
                    }
                })
            });
            return ramps_hold.then_some((axis.y, axis.u));
        }
        if use_corner {
            axis.leave_corners();
        } else {
            axis.corners.clear();
        }
        corner_step = use_corner;
    }
    None
}

/// The certified optimum of one vehicle without separation constraints, or
/// `None` when the certificate fails (then the conic solve decides).
pub(super) fn solve(
    problem: &Problem,
    tau: f64,
    end: EndCondition,
    dir: [f64; 2],
    v0: [f64; 2],
    radius: f64,
    ramp_steps: f64,
) -> Option<Spline> {
    let w = &problem.waypoints;
    let p = w.len() - 1;
    let dock = end == EndCondition::Dock;
    let mut states: [(Vec<f64>, Vec<f64>); 2] = Default::default();
    // The same ramps as the conic program's (`solve.rs`): from the start
    // on every axis that moves, into the docked end.
    let ramps: [Ramps; 2] = std::array::from_fn(|a| Ramps {
        start: if dir[a] != 0.0 { ramp_steps } else { 0.0 },
        dock: if dock { ramp_steps } else { 0.0 },
    });
    if p == 1 && ramps.iter().any(|r| r.start > 0.0 && r.dock > 0.0) {
        return None; // both ramps on one interval: clarabel
    }
    for a in 0..2 {
        let d = dir[a];
        if d == 0.0 {
            states[a] = (vec![0.0; p + 1], vec![0.0; p + 1]);
            continue;
        }
        let eta: Vec<f64> = w.iter().map(|c| d * c[a]).collect();
        // With the other axis fixed at 0 the knot disc is a bound on this one.
        let half: Option<Vec<f64>> = (dir[1 - a] == 0.0).then(|| {
            w.iter()
                .map(|c| (radius * radius - c[1 - a] * c[1 - a]).max(0.0).sqrt())
                .collect()
        });
        let (y, u) = solve_axis(
            &eta,
            d * problem.p0[a],
            d * v0[a],
            tau,
            dock,
            half.as_deref(),
            ramps[a],
        )?;
        if !dock && y[p] > 0.0 {
            return None; // not reached: the bound is kept
        }
        states[a] = (y, u);
    }
    // Knot discs: strictly inside when both axes move (their multipliers
    // are then zero); on one moving axis they were bounds of its solve.
    let one_axis = dir[0] == 0.0 || dir[1] == 0.0;
    for k in 1..=p {
        let dx = dir[0] * states[0].0[k] - w[k][0];
        let dy = dir[1] * states[1].0[k] - w[k][1];
        let slack = if one_axis { 1e-12 } else { -1e-9 };
        if dx.hypot(dy) > radius + slack {
            return None;
        }
    }
    let mut pieces = Vec::with_capacity(2 * p);
    for k in 0..p {
        let mut times = vec![k as f64, k as f64 + 1.0];
        for a in 0..2 {
            if dir[a] == 0.0 {
                continue;
            }
            if let Some((r, into_dock)) = ramps[a].of(k, p) {
                times.push(k as f64 + if into_dock { 1.0 - r } else { r });
            } else if let Some((ta, tb)) = rest_window(k, &states[a].0, &states[a].1) {
                times.push(ta);
                times.push(tb);
            }
        }
        times.sort_by(f64::total_cmp);
        let mut kept: Vec<f64> = Vec::with_capacity(times.len());
        for t in times {
            if kept.last().is_none_or(|&l| t - l > 1e-9) {
                kept.push(t);
            }
        }
        *kept.last_mut().expect("two times") = k as f64 + 1.0;
        let at = |t: f64| {
            let mut pos = [0.0; 2];
            let mut vel = [0.0; 2];
            for a in 0..2 {
                if dir[a] != 0.0 {
                    let (y, u) = if t == k as f64 + 1.0 {
                        (states[a].0[k + 1], states[a].1[k + 1])
                    } else if t == k as f64 {
                        (states[a].0[k], states[a].1[k])
                    } else if let Some((r, into_dock)) = ramps[a].of(k, p) {
                        let (y, u) = (&states[a].0, &states[a].1);
                        let delta = y[k + 1] - y[k];
                        let s = t - k as f64;
                        if into_dock {
                            // The ramp from rest reversed in time.
                            let (x, v) = ramp_state(1.0 - s, delta, u[k], 0.0, r);
                            (y[k + 1] - x, v)
                        } else {
                            let (x, v) = ramp_state(s, delta, u[k + 1], u[k], r);
                            (y[k] + x, v)
                        }
                    } else {
                        axis_state(k, t, &states[a].0, &states[a].1)
                    };
                    pos[a] = dir[a] * y;
                    vel[a] = dir[a] * u;
                }
            }
            (pos, vel)
        };
        for win in kept.windows(2) {
            let (p0, v0) = at(win[0]);
            let (p1, v1) = at(win[1]);
            pieces.push(Piece {
                t0: win[0],
                t1: win[1],
                p0,
                v0,
                p1,
                v1,
            });
        }
    }
    Some(Spline { pieces })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::separation::check_p1;
    use crate::hierarchy::spline::{Constraints, Method, Params, solve_conic, solve_with};

    /// Solves `problem` both ways; where the fast path certifies, clarabel
    /// alone must reach its optimum to `tol` relative (never below it, by
    /// more than rounding), and both results pass the independent P1 checker.
    /// Returns the two objectives and whether it certified.
    fn both_ways(label: &str, problem: &Problem, params: &Params, tol: f64) -> (f64, f64, bool) {
        let w = problem.waypoints.as_slice();
        let sol = solve_with(0, problem, params, &Constraints::default()).unwrap();
        let conic = solve_conic(0, problem, params, &Constraints::default()).unwrap();
        for (how, s) in [("default", &sol), ("clarabel", &conic)] {
            let report = check_p1(&[w], &[&s.spline], params.epsilon, 0.0);
            assert!(report.holds(), "{label} {how}: {:?}", report.violations);
        }
        let certified = sol.method == Method::Certified;
        let rel = (conic.objective - sol.objective) / sol.objective;
        eprintln!(
            "{label}: {:?} {:.9}, clarabel {:.9} ({} refinements, {:?}), rel {rel:.2e}",
            sol.method, sol.objective, conic.objective, conic.refinements, conic.refinement_status
        );
        if certified {
            assert!(
                (-1e-9..=tol).contains(&rel),
                "{label}: certified {} vs clarabel {} (rel {rel:e})",
                sol.objective,
                conic.objective
            );
        } else {
            assert!(sol.objective <= conic.objective * (1.0 + 1e-9), "{label}");
        }
        (sol.objective, conic.objective, certified)
    }

    #[test]
    fn clarabel_alone_reaches_the_certified_optimum_on_staircases() {
        // 2-D paths (both axes move, holds on each axis while the other
        // moves): the certified result and clarabel's both pass the P1
        // checker, and clarabel's refinement reaches the certified optimum
        // to 1e-6 (it used to stall up to 10 % above it on longer ones).
        // At τ = 10 the first, third and fourth do not certify (the first
        // and third: a knot disc active with both axes moving): clarabel
        // decides, nothing to compare with.
        let paths: [&[[f64; 2]]; 4] = [
            &[
                [-3.0, -2.0],
                [-2.0, -2.0],
                [-2.0, -1.0],
                [-1.0, -1.0],
                [-1.0, 0.0],
                [0.0, 0.0],
            ],
            &[
                [2.0, 3.0],
                [2.0, 2.0],
                [2.0, 2.0],
                [1.0, 2.0],
                [0.0, 2.0],
                [0.0, 1.0],
                [0.0, 0.0],
            ],
            &[
                [-1.0, 4.0],
                [-1.0, 3.0],
                [-1.0, 2.0],
                [-1.0, 1.0],
                [0.0, 1.0],
                [0.0, 0.0],
            ],
            // A hold at the start (a fleet vehicle waiting its turn), where
            // clarabel's phase 1 stopped after one round that did not
            // improve, 0.6 % above.
            &[
                [1.0, -3.0],
                [1.0, -3.0],
                [1.0, -3.0],
                [1.0, -2.0],
                [1.0, -1.0],
                [1.0, 0.0],
                [0.0, 0.0],
            ],
        ];
        let mut certified = 0;
        for (i, w) in paths.iter().enumerate() {
            let problem = Problem::at_rest(w.to_vec());
            for tau in [10.0, 100.0, 1000.0] {
                let params = Params {
                    tau,
                    epsilon: 0.1,
                    end: EndCondition::Dock,
                    ramp_steps: 0.0,
                };
                let label = format!("staircase {i} tau {tau}");
                certified += usize::from(both_ways(&label, &problem, &params, 1e-6).2);
            }
        }
        assert_eq!(certified, 9, "which staircases certify changed");
    }

    /// A random monotone cell path to the terminal from a cell up to `r`
    /// away on each axis: each step moves one axis one cell, or holds.
    fn random_staircase(rng: &mut rand_chacha::ChaCha8Rng, r: i32) -> Vec<[f64; 2]> {
        use rand::RngExt;
        let mut c = [0i32; 2];
        while c == [0, 0] {
            c = [rng.random_range(-r..=r), rng.random_range(-r..=r)];
        }
        let mut cells = vec![c];
        while c != [0, 0] {
            let a = rng.random_range(0..2usize);
            if rng.random_range(0..5) == 0 {
                // hold
            } else if c[a] != 0 {
                c[a] -= c[a].signum();
            } else {
                c[1 - a] -= c[1 - a].signum();
            }
            cells.push(c);
        }
        cells
            .iter()
            .map(|c| [f64::from(c[0]), f64::from(c[1])])
            .collect()
    }

    #[test]
    fn clarabel_alone_reaches_the_certified_optimum_on_random_2d_paths() {
        // Seeded: 2-D staircases of up to 24 steps with holds, τ from 5 to
        // 5000, starting at rest. Where the fast path certifies (a knot disc
        // active with both axes moving, it declines), clarabel alone must
        // match it to 1e-6.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut certified = 0;
        let cases = 24;
        for case in 0..cases {
            let w = random_staircase(&mut rng, 8);
            let params = Params {
                tau: [5.0, 50.0, 500.0, 5000.0][case % 4],
                epsilon: rng.random_range(0.0..0.2),
                end: EndCondition::Dock,
                ramp_steps: 0.0,
            };
            let label = format!(
                "random 2-D case {case} tau {} ({} steps)",
                params.tau,
                w.len() - 1
            );
            certified += usize::from(both_ways(&label, &Problem::at_rest(w), &params, 1e-6).2);
        }
        assert!(
            certified >= cases * 2 / 3,
            "only {certified} of {cases} certified"
        );
    }

    #[test]
    fn a_small_offset_across_an_all_zero_axis_certifies() {
        // The y waypoints are all 0 but the vehicle starts a little off
        // that line: y must close the offset and then rest at 0, and the
        // Newton iterates crowd the wall of an all but closed interval
        // (Δ ~ 1e-12, end velocity 1e-6), where the Hessian turned singular
        // and the fast path gave up. Now it certifies, and clarabel agrees.
        let w: Vec<[f64; 2]> = (0..=6).map(|k| [f64::from(k) - 6.0, 0.0]).collect();
        for (dy, vy) in [(0.1, 0.0), (-0.1, 0.0), (0.05, 0.0), (0.13, 0.0)] {
            let problem = Problem {
                p0: [-6.0, dy],
                v0: [0.0, vy],
                waypoints: w.clone(),
            };
            let params = Params {
                tau: 100.0,
                epsilon: 0.1,
                end: EndCondition::Dock,
                ramp_steps: 0.0,
            };
            let label = format!("offset {dy}");
            let (_, _, certified) = both_ways(&label, &problem, &params, 1e-6);
            assert!(certified, "{label}: fell back to clarabel");
        }
    }

    #[test]
    fn clarabel_alone_reaches_the_certified_optimum_from_a_decelerating_start() {
        // From report/level1's coverage fleets (random_fleet seeds 1 and 2,
        // moving starts): both axes start moving, one must stop within 0.1
        // of a step (the start is past the cell centre, the next waypoints
        // hold), the other holds too or moves on. Clarabel's rounds used to
        // settle on a later stop (5.2 % above the optimum on the first,
        // 3.6e-4 and 6.5e-5 on the others): a rest window pinned from
        // its start cannot start earlier, and the deceleration into it
        // from the fixed initial velocity has no knot to stop at before it.
        type Case<'a> = ([f64; 2], [f64; 2], &'a [[f64; 2]]);
        let cases: [Case; 3] = [
            (
                [-1.8875656764692323, -6.005022853098749],
                [0.2119872216256685, 0.17316274114011235],
                &[
                    [-2.0, -6.0],
                    [-2.0, -6.0],
                    [-2.0, -6.0],
                    [-2.0, -5.0],
                    [-2.0, -4.0],
                    [-2.0, -3.0],
                    [-2.0, -2.0],
                    [-2.0, -1.0],
                    [-1.0, -1.0],
                    [0.0, -1.0],
                    [0.0, 0.0],
                ],
            ),
            (
                [0.8736784122450324, -9.087160175227664],
                [-0.054474758642719334, 0.10946492645083401],
                &[
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -9.0],
                    [1.0, -8.0],
                    [1.0, -7.0],
                    [1.0, -6.0],
                    [1.0, -5.0],
                    [1.0, -4.0],
                    [1.0, -3.0],
                    [1.0, -2.0],
                    [1.0, -1.0],
                    [1.0, 0.0],
                    [0.0, 0.0],
                ],
            ),
            (
                [0.14436285005670804, 9.863287146729112],
                [-0.21553926250032532, -0.03508846397437158],
                &[
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 10.0],
                    [0.0, 9.0],
                    [0.0, 8.0],
                    [0.0, 7.0],
                    [0.0, 6.0],
                    [0.0, 5.0],
                    [0.0, 4.0],
                    [0.0, 3.0],
                    [0.0, 2.0],
                    [0.0, 1.0],
                    [0.0, 0.0],
                ],
            ),
        ];
        let params = Params {
            tau: 100.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        for (i, (p0, v0, w)) in cases.into_iter().enumerate() {
            let problem = Problem {
                p0,
                v0,
                waypoints: w.to_vec(),
            };
            let label = format!("decelerating start {i}");
            let (_, _, certified) = both_ways(&label, &problem, &params, 1e-6);
            assert!(certified, "{label}: fell back to clarabel");
        }
    }

    #[test]
    fn transfer_is_c1_at_the_branch_switch() {
        let (va, vb): (f64, f64) = (1.3, 0.4);
        let delta = (va + vb - (va * vb).sqrt()) / 3.0;
        let (_, ga, _) = transfer(delta * (1.0 + 1e-9), va, vb).unwrap();
        let (_, gb, _) = transfer(delta * (1.0 - 1e-9), va, vb).unwrap();
        for i in 0..3 {
            assert!(
                (ga[i] - gb[i]).abs() < 1e-6 * (1.0 + ga[i].abs()),
                "{ga:?} {gb:?}"
            );
        }
    }

    #[test]
    fn transfer_gradient_matches_differences() {
        for (d, va, vb) in [(0.2, 1.0, 0.5), (0.9, 0.3, 1.1), (0.05, 0.4, 0.0)] {
            let (_, g, h) = transfer(d, va, vb).unwrap();
            let x = [d, va, vb];
            for i in 0..3 {
                let e = 1e-6;
                let mut xp = x;
                let mut xm = x;
                xp[i] += e;
                xm[i] -= e;
                if xm[i] < 0.0 {
                    continue;
                }
                let (fp, gp, _) = transfer(xp[0], xp[1], xp[2]).unwrap();
                let (fm, gm, _) = transfer(xm[0], xm[1], xm[2]).unwrap();
                assert!((fp - fm) / (2.0 * e) - g[i] < 1e-5 * (1.0 + g[i].abs()));
                for j in 0..3 {
                    let num = (gp[j] - gm[j]) / (2.0 * e);
                    assert!(
                        (num - h[j][i]).abs() < 1e-4 * (1.0 + num.abs()),
                        "{i}{j}: {num} {}",
                        h[j][i]
                    );
                }
            }
        }
    }

    /// The ramp's closed form is the energy of the two cubics it names
    /// (evaluated exactly as Hermite pieces), they start with zero
    /// acceleration and join with continuous acceleration; its gradient
    /// and Hessian match differences.
    #[test]
    fn ramp_energy_is_the_energy_of_its_two_cubics() {
        for (delta, v, u0, r) in [
            (0.8, 1.1, 0.0, 0.1),
            (0.3, 0.2, 0.0, 0.25),
            (1.0, 0.0, 0.0, 0.4),
            (0.5, 1.4, 0.0, 0.05),
            (0.9, 0.6, 1.2, 0.2),
            (0.4, 0.3, 0.5, 0.1),
        ] {
            let at = |s: f64| ramp_state(s, delta, v, u0, r);
            let piece = |t0: f64, t1: f64| {
                let ((x0, v0), (x1, v1)) = (at(t0), at(t1));
                Piece {
                    t0,
                    t1,
                    p0: [x0, 0.0],
                    v0: [v0, 0.0],
                    p1: [x1, 0.0],
                    v1: [v1, 0.0],
                }
            };
            let spline = Spline {
                pieces: vec![piece(0.0, r), piece(r, 1.0)],
            };
            let (e, g, h) = ramp_energy(delta, v, u0, r);
            assert!(
                (spline.energy() - e).abs() < 1e-9 * e,
                "{} vs {e}",
                spline.energy()
            );
            let end = spline.state(1.0);
            assert!((end.p[0] - delta).abs() < 1e-12 && (end.v[0] - v).abs() < 1e-12);
            assert!((spline.state(0.0).v[0] - u0).abs() < 1e-12);
            assert!(
                spline.state(0.0).a[0].abs() < 1e-12,
                "starts with zero acceleration"
            );
            let a_left = spline.pieces[0].coeffs(0);
            let a_right = spline.pieces[1].coeffs(0);
            let (al, ar) = (2.0 * a_left[2] + 6.0 * r * a_left[3], 2.0 * a_right[2]);
            assert!(
                (al - ar).abs() < 1e-9 * (1.0 + al.abs()),
                "C² at r: {al} vs {ar}"
            );
            let x = [delta, v];
            for i in 0..2 {
                let eps = 1e-6;
                let (mut xp, mut xm) = (x, x);
                xp[i] += eps;
                xm[i] -= eps;
                let (fp, gp, _) = ramp_energy(xp[0], xp[1], u0, r);
                let (fm, gm, _) = ramp_energy(xm[0], xm[1], u0, r);
                let num = (fp - fm) / (2.0 * eps);
                assert!(
                    (num - g[i]).abs() < 1e-5 * (1.0 + g[i].abs()),
                    "{num} {}",
                    g[i]
                );
                for j in 0..2 {
                    let num = (gp[j] - gm[j]) / (2.0 * eps);
                    assert!((num - h[j][i]).abs() < 1e-4 * (1.0 + num.abs()));
                }
            }
        }
    }

    /// The acceleration at a time, from the piece that starts there (or,
    /// at the end, the one that ends there).
    fn accel_after(s: &Spline, t: f64) -> [f64; 2] {
        let pc = s
            .pieces
            .iter()
            .find(|pc| (pc.t0 - t).abs() < 1e-12)
            .unwrap();
        [0, 1].map(|a| 2.0 * pc.coeffs(a)[2])
    }

    fn accel_before(s: &Spline, t: f64) -> [f64; 2] {
        let pc = s
            .pieces
            .iter()
            .find(|pc| (pc.t1 - t).abs() < 1e-12)
            .unwrap();
        let h = pc.t1 - pc.t0;
        [0, 1].map(|a| {
            let c = pc.coeffs(a);
            2.0 * c[2] + 6.0 * h * c[3]
        })
    }

    /// With ramps, a path from rest starts and docks with zero
    /// acceleration and keeps it continuous through the ramps' knots, on
    /// both solvers; where the fast path certifies (its ramps strictly
    /// monotone) clarabel alone reaches its optimum, both pass P1, and the
    /// ramps cost energy over the plain optimum (the program without them
    /// is a relaxation of it). Without the ramps every one of these paths
    /// starts with an acceleration step.
    #[test]
    fn ramps_start_and_dock_with_zero_acceleration_on_both_solvers() {
        let paths: Vec<Vec<[f64; 2]>> = vec![
            (0..=4).rev().map(|x| [x as f64, 0.0]).collect(),
            vec![[2.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
            vec![
                [-3.0, -2.0],
                [-2.0, -2.0],
                [-2.0, -1.0],
                [-1.0, -1.0],
                [-1.0, 0.0],
                [0.0, 0.0],
            ],
            vec![
                [2.0, 3.0],
                [2.0, 2.0],
                [2.0, 2.0],
                [1.0, 2.0],
                [0.0, 2.0],
                [0.0, 1.0],
                [0.0, 0.0],
            ],
            vec![
                [-1.0, 4.0],
                [-1.0, 3.0],
                [-1.0, 2.0],
                [-1.0, 1.0],
                [0.0, 1.0],
                [0.0, 0.0],
            ],
            vec![[1.0, 0.0], [0.0, 0.0]],
            vec![[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]],
        ];
        let (mut certified, mut cases) = (0, 0);
        for w in &paths {
            let problem = Problem::at_rest(w.clone());
            let plain = Params {
                tau: 100.0,
                epsilon: 0.1,
                end: EndCondition::Dock,
                ramp_steps: 0.0,
            };
            let before = solve_with(0, &problem, &plain, &Constraints::default()).unwrap();
            let step = accel_after(&before.spline, 0.0);
            assert!(
                step[0].hypot(step[1]) > 0.1,
                "{w:?}: the plain path starts with a step"
            );
            for r in [0.1, 0.25] {
                let params = Params {
                    ramp_steps: r,
                    ..plain
                };
                let label = format!("{w:?} r {r}");
                let (fast, _, ok) = both_ways(&label, &problem, &params, 1e-6);
                cases += 1;
                certified += usize::from(ok);
                assert!(
                    fast >= before.objective * (1.0 - 1e-9),
                    "{label}: below the relaxation"
                );
                let sol = solve_with(0, &problem, &params, &Constraints::default()).unwrap();
                let conic = solve_conic(0, &problem, &params, &Constraints::default()).unwrap();
                for (how, s) in [("default", &sol.spline), ("clarabel", &conic.spline)] {
                    let end = s.end_time();
                    let (a0, a1) = (accel_after(s, 0.0), accel_before(s, end));
                    assert!(a0[0].hypot(a0[1]) < 1e-6, "{label} {how}: a(0) = {a0:?}");
                    assert!(a1[0].hypot(a1[1]) < 1e-6, "{label} {how}: a(end) = {a1:?}");
                    for t in [r, end - r] {
                        let (l, rr) = (accel_before(s, t), accel_after(s, t));
                        let jump = (l[0] - rr[0]).hypot(l[1] - rr[1]);
                        assert!(
                            jump < 1e-6,
                            "{label} {how}: acceleration jumps {jump} at {t}"
                        );
                    }
                }
            }
        }
        // The straight paths and the staircase that holds on one axis at
        // its ends certify; the other staircases (a knot disc or a hold
        // next to a ramp) and the one-step path (both ramps on its one
        // interval) go to clarabel: measured 6 of 14.
        eprintln!("{certified} of {cases} certified");
        assert!(certified >= 6, "{certified} of {cases} certified");
    }

    /// A reference: one step from rest to the dock with ramps of a third of
    /// a step is the unique C² spline on knots 0, 1/3, 2/3, 1 with zero
    /// velocity and acceleration at both ends: x = 1 − 9t³/2 on the first
    /// third, symmetric, ∫ẍ² = 27 (the plain cubic: 12).
    #[test]
    fn a_one_step_dock_with_third_step_ramps_is_the_c2_reference() {
        let problem = Problem::at_rest(vec![[1.0, 0.0], [0.0, 0.0]]);
        let params = Params {
            tau: 100.0,
            epsilon: 0.0,
            end: EndCondition::Dock,
            ramp_steps: 1.0 / 3.0,
        };
        let sol = solve_with(0, &problem, &params, &Constraints::default()).unwrap();
        assert_eq!(
            sol.method,
            Method::Conic,
            "both ramps on one interval: clarabel"
        );
        assert!((sol.objective - 27.0).abs() < 1e-5, "{}", sol.objective);
        for (t, x) in [
            (1.0 / 3.0, 1.0 - 4.5 / 27.0),
            (0.5, 0.5),
            (0.2, 1.0 - 4.5 * 0.008),
        ] {
            let got = sol.spline.position(t)[0];
            assert!((got - x).abs() < 1e-6, "x({t}) = {got}, want {x}");
        }
        let plain = Params {
            ramp_steps: 0.0,
            ..params
        };
        let cubic = solve_with(0, &problem, &plain, &Constraints::default()).unwrap();
        assert!((cubic.objective - 12.0).abs() < 1e-9, "{}", cubic.objective);
    }
}
