//! The structured exact fast path for one vehicle without separation
//! constraints: the continuous problem solved directly in the integer-knot
//! states, with a certificate, falling back to the conic solve otherwise.
//! Pure; depends on [`super`] (the types and closed forms) and its banded
//! Cholesky only.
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
//! breakpoints; a run of intervals at rest on every moving axis (a hold) is
//! one constant piece.
//!
//! Long holds: each axis is solved with the middle of every long hold of
//! the waypoints compressed to one weighted knot ([`compress`], exact), so
//! a Newton iteration costs the moves, not the hold steps.
//!
//! Acceleration ramps (`super::Params::ramp_steps`): interval 0 of an axis
//! starting at rest and interval p − 1 into the docked end are then not E*
//! but [`ramp_energy`], the energy of one cubic ramp from zero acceleration
//! joined C² to one cubic, a quadratic in the interval's free end state,
//! relaxed (monotonicity not imposed); the certificate also requires both
//! cubics strictly monotone, where the relaxed optimum is the optimum. A
//! one-step path with both ramps on its one interval goes to clarabel.
//!
//! Work, not result ([`axis::Strategy`], all on by default; the tests run
//! both ways and compare): a face minimum that a full step reached from and
//! to E*'s Hermite branch everywhere is exact (E* is at least the Hermite
//! quadratic and equal to it there) and is not re-factorised to check the
//! decrement unless the multipliers accept it; a bulk release keeps at rest
//! the rests whose two end velocities stay fixed (the Newton direction
//! would close them again at once); a zero-length step that lands on
//! nothing ends the Newton call as the stall it is.
//!
//! Files: [`energy`] (one interval's closed forms), [`axis`] (the state
//! and the Newton method on an active face), [`certify`] (the multipliers
//! and the corner step), [`compress`] (the long holds), this one (start,
//! the outer loop, the 2-D rebuild).

mod axis;
mod certify;
mod compress;
#[cfg(test)]
mod compress_tests;
mod energy;
#[cfg(test)]
mod tests;

use super::{EndCondition, HoldCompression, Piece, Problem, Spline};
use axis::{Axis, Ramps, Stats, Strategy};
use compress::Compressed;
use energy::{axis_state, ramp_is_monotone, ramp_state, rest_window};

const NEWTON_ITERS: usize = 80;
const OUTER_ITERS: usize = 400;
const DECREMENT_REL: f64 = 1e-13;
const SNAP_U: f64 = 1e-7;
/// End velocities of an all but closed interval snapped to 0 (see `snap`).
const SNAP_U_CLOSING: f64 = 1e-4;
const SNAP_DELTA: f64 = 1e-8;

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

/// Whether interval k starts at rest: a hold of the waypoints, unless the
/// vehicle is moving at t = 0 there (the compression's holds are these).
fn starts_at_rest(eta: &[f64], u0: f64, k: usize) -> bool {
    eta[k + 1] == eta[k] && !(k == 0 && u0 > 0.0)
}

/// The bounds on an axis's knots: its disc where it is one-dimensional
/// (`half_width`), and a free end never past the axis.
fn knot_bounds(eta: &[f64], dock: bool, half_width: Option<&[f64]>) -> (Vec<f64>, Vec<f64>) {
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
    (lo, hi)
}

/// One axis's problem in toward-terminal coordinates: the waypoints, the
/// start (position, velocity), the weight τ, a docked end, the half-widths
/// of the knot discs where they bound this axis alone, the ramps.
#[derive(Clone, Copy)]
struct AxisProblem<'a> {
    eta: &'a [f64],
    y0: f64,
    u0: f64,
    tau: f64,
    dock: bool,
    half_width: Option<&'a [f64]>,
    ramps: Ramps,
}

/// Solves one axis with its long holds compressed ([`compress`]), falling
/// back to the uncompressed solve when a compressed hold must move (counted
/// in `used`); `None` if the certificate fails.
fn solve_axis_compressed(
    axis: &AxisProblem,
    used: &mut HoldCompression,
) -> Option<(Vec<f64>, Vec<f64>)> {
    if let Some(c) = Compressed::of(axis.eta, axis.half_width, axis.u0, compress::KEEP) {
        used.axes += 1;
        let solved = solve_axis(
            &AxisProblem {
                eta: &c.eta,
                half_width: c.half.as_deref(),
                ..*axis
            },
            Some(&c),
            Strategy::DEFAULT,
            &mut Stats::default(),
        );
        if !c.broken.get() {
            return solved.map(|(y, u)| c.expand(&y, &u));
        }
        used.fell_back += 1;
    }
    solve_axis(axis, None, Strategy::DEFAULT, &mut Stats::default())
}

/// Solves one axis (`compressed`: its compressed form, whose weights and
/// locked rests it carries); `None` if the certificate fails. `stats`:
/// what it cost.
fn solve_axis(
    axis_problem: &AxisProblem,
    compressed: Option<&Compressed>,
    strategy: Strategy,
    stats: &mut Stats,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let AxisProblem {
        eta,
        y0,
        u0,
        tau,
        dock,
        half_width,
        ramps,
    } = *axis_problem;
    let p = eta.len() - 1;
    let (lo, hi) = knot_bounds(eta, dock, half_width);
    let mut fix_u = vec![false; p + 1];
    fix_u[0] = true;
    if dock {
        fix_u[p] = true;
    }
    // Start: every hold of the waypoints rests (unless the vehicle is moving
    // at t = 0 there); the multipliers free what should move.
    let mut rest = vec![false; p];
    for k in 0..p {
        if starts_at_rest(eta, u0, k) {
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
        converged_at: None,
        unchecked: false,
        strategy,
        withheld: Vec::new(),
        stats: Stats::default(),
        compressed,
    };
    if axis.locks_broken() {
        *stats = axis.stats;
        return None; // the leading hold let go: the caller falls back
    }
    let solved = axis_outer_loop(&mut axis);
    *stats = axis.stats;
    solved
}

/// The outer loop of [`solve_axis`] from its start point.
fn axis_outer_loop(axis: &mut Axis) -> Option<(Vec<f64>, Vec<f64>)> {
    let p = axis.p();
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
    //
    // A face minimum reached by an exact step is accepted only after the
    // decrement is checked there (`recheck`: one more Newton call, which
    // neither counts as a round nor changes the rules above).
    let mut bulk = true;
    let mut corner_step = false;
    let mut last_f = f64::INFINITY;
    let mut recheck = false;
    for _ in 0..OUTER_ITERS {
        let converged = axis.newton(axis.strategy.exact_faces && !recheck)?;
        if !converged {
            recheck = false;
            if axis.snap() {
                continue;
            }
            return None;
        }
        let f = axis.value(&axis.y, &axis.u)?;
        let use_corner = if std::mem::take(&mut recheck) {
            false
        } else {
            let progressed = f < last_f - 1e-15 * f.abs();
            if !progressed && !bulk && corner_step {
                return None;
            }
            let use_corner = !progressed && !bulk;
            bulk = progressed;
            last_f = f;
            use_corner
        };
        if axis.certify_or_release(true, bulk)? {
            if axis.unchecked {
                recheck = true;
                continue;
            }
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
            return ramps_hold.then(|| (std::mem::take(&mut axis.y), std::mem::take(&mut axis.u)));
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
) -> Option<(Spline, HoldCompression)> {
    let w = &problem.waypoints;
    let p = w.len() - 1;
    let dock = end == EndCondition::Dock;
    let mut states: [(Vec<f64>, Vec<f64>); 2] = Default::default();
    let mut used = HoldCompression::default();
    // The same ramps as the conic program's (`solve/program.rs`): from the start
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
        let (y, u) = solve_axis_compressed(
            &AxisProblem {
                eta: &eta,
                y0: d * problem.p0[a],
                u0: d * v0[a],
                tau,
                dock,
                half_width: half.as_deref(),
                ramps: ramps[a],
            },
            &mut used,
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
    Some((rebuild(&states, dir, ramps, true), used))
}

/// The exact 2-D path from both axes' knot states: per interval the Hermite
/// cubic, or decelerate–rest–accelerate, or a ramp, both axes split at the
/// union of their breakpoints. With `merge_rests`, a run of intervals at
/// rest on every moving axis is one constant piece (else one per interval).
fn rebuild(
    states: &[(Vec<f64>, Vec<f64>); 2],
    dir: [f64; 2],
    ramps: [Ramps; 2],
    merge_rests: bool,
) -> Spline {
    let p = states[0].0.len() - 1;
    let mut pieces: Vec<Piece> = Vec::new();
    // Breakpoints of one interval (its ends, ramps, rest windows), reused.
    let mut times: Vec<f64> = Vec::with_capacity(6);
    let mut kept: Vec<f64> = Vec::with_capacity(6);
    // The last piece is a rest interval's, open to extension.
    let mut resting = false;
    for k in 0..p {
        let rests = (0..2).all(|a| {
            let (y, u) = (&states[a].0, &states[a].1);
            dir[a] == 0.0 || (y[k + 1] == y[k] && u[k] == 0.0 && u[k + 1] == 0.0)
        });
        if merge_rests && rests {
            if resting && let Some(last) = pieces.last_mut() {
                last.t1 = k as f64 + 1.0;
                continue;
            }
            resting = true;
        } else {
            resting = false;
        }
        times.clear();
        times.extend([k as f64, k as f64 + 1.0]);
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
        kept.clear();
        for &t in &times {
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
    Spline { pieces }
}
