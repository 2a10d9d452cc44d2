//! Closed forms of one interval of one axis: the least-energy monotone
//! transfer E* with its derivatives, the ramped interval's energy and
//! shape, and the exact path inside an interval. Pure; depends on
//! [`crate::hierarchy::spline`]'s closed forms only.

use crate::hierarchy::spline::rest_durations;

/// E*(Δ, ua, ub) on a unit interval with its gradient and Hessian in
/// (Δ, ua, ub); `None` outside the domain.
pub(super) fn transfer(delta: f64, ua: f64, ub: f64) -> Option<(f64, [f64; 3], [[f64; 3]; 3])> {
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

/// E*(Δ, ua, ub) alone, as [`transfer`] computes it (the same operations,
/// so the same value to the bit): the line search's trials need no
/// derivatives.
pub(super) fn transfer_value(delta: f64, ua: f64, ub: f64) -> Option<f64> {
    if !in_domain(delta, ua, ub) {
        return None;
    }
    if 3.0 * delta >= ua + ub - (ua * ub).sqrt() {
        let m = delta - 0.5 * (ua + ub);
        let e = ub - ua;
        Some(12.0 * m * m + e * e)
    } else {
        let c = 4.0 / 9.0;
        let s = ua * ua.sqrt() + ub * ub.sqrt();
        Some(c * s * s / delta)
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
pub(super) fn ramp_energy(delta: f64, v: f64, u0: f64, r: f64) -> (f64, [f64; 2], [[f64; 2]; 2]) {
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
pub(super) fn ramp_shape(delta: f64, v: f64, u0: f64, r: f64) -> (f64, f64, f64) {
    let h = 1.0 - r;
    let c = (3.0 * delta - (3.0 * r + 2.0 * h) * u0 - h * v) / (3.0 * r);
    (c, u0 * r + c * r * r * r, u0 + 3.0 * c * r * r)
}

/// Both cubics of a ramp strictly monotone (the ramp from rest may start
/// at zero velocity, the free end may be at rest), or the interval at rest.
pub(super) fn ramp_is_monotone(delta: f64, v: f64, u0: f64, r: f64) -> bool {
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
pub(super) fn ramp_state(s: f64, delta: f64, v: f64, u0: f64, r: f64) -> (f64, f64) {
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
pub(super) fn in_domain(delta: f64, ua: f64, ub: f64) -> bool {
    !(delta < 0.0 || ua < 0.0 || ub < 0.0 || (delta == 0.0 && ua + ub > 0.0))
}

pub(super) fn rest_window(k: usize, y: &[f64], u: &[f64]) -> Option<(f64, f64)> {
    let (delta, ua, ub) = (y[k + 1] - y[k], u[k], u[k + 1]);
    if 3.0 * delta >= ua + ub - (ua * ub).sqrt() {
        return None;
    }
    let (t1, t2) = rest_durations(delta, ua, ub);
    Some((k as f64 + t1, k as f64 + 1.0 - t2))
}

/// The exact one-axis path at time t inside interval k.
pub(super) fn axis_state(k: usize, t: f64, y: &[f64], u: &[f64]) -> (f64, f64) {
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
