//! The per-vehicle solve: the certified fast path first ([`super::fast`],
//! only without separation constraints), else the convex program below,
//! solved by clarabel (the solver of record) with refinement.
#![allow(clippy::needless_range_loop)] // index maps shared by several arrays read best as loops
//!
//! Decision variables on a knot set K ⊇ {0, 1, .., p}: position and velocity
//! of each axis at each knot, and one auxiliary w per piece and axis. On a
//! piece of length h with (toward-terminal) end velocities v_a, v_b and
//! displacement Δ, ẋ ≥ 0 on the whole piece iff
//! (v_a + v_b, 2w, v_a − v_b) ∈ SOC₃ and β + w ≥ 0, β = 3Δ/h − v_a − v_b
//! (DESIGN.md). The energy of a Hermite piece is a convex quadratic of its end
//! states, the waypoint penalty is quadratic, the knot disc is one SOC₃ per
//! knot: clarabel solves the whole thing to optimality.
//!
//! What the refinement guarantees. Let F(z) = Σ_k E*(interval k; z) +
//! penalty(z) be the true least objective with the states z at the integer
//! knots fixed, E* the closed-form least-energy monotone transfer
//! ([`super::monotone_transfer_energy`]); the continuous optimum is min F.
//! The optimal path through z is, per interval, the Hermite cubic if that is
//! monotone, else decelerate–rest–accelerate, piecewise cubic with two extra
//! knots a, b known in closed form ([`super::rest_durations`]). After each
//! solve we put the inner knots of every interval at the monotonicity
//! boundary at the a, b of the current z and solve again. The new knot set
//! contains the optimal path through the current z, so the objective never
//! increases, and every returned path is feasible (it is a clarabel solution
//! on its knot set). If the rounds reach a fixed point, the restricted
//! objective touches F from above at z and is minimal there, so z meets F's
//! optimality conditions: the optimum. They need not reach it, and three
//! things kept them from it (exact_tests' `random_paths_where_clarabel_decides`,
//! once 1.2e-5 and 1.5e-2 above the optimum), each now handled:
//! - a fixed point at a corner of F's domain, where F is not differentiable
//!   and touching from above proves nothing: an interval at rest throughout,
//!   or a rest that ends exactly at an integer knot. Such an interval gets
//!   knots at 0.1 and 0.9 of it (a rest ending at a knot: at its middle) in
//!   phase 1, so the next solve can move the rest's ends into it;
//! - slow, linear convergence of the window ends (each solve on the old
//!   knots moves them part of the way): every third round they are
//!   extrapolated (Aitken's Δ²); a worse round is never kept, as below;
//! - a numerical failure of clarabel on pieces far shorter than a step (a
//!   window end 1e-3 from an integer knot): the round is retried with such
//!   ends moved onto the knot, and if that fails too, with the windows
//!   halfway from the last ones that solved; if nothing solves, clarabel's
//!   last iterate on the new knots (never kept, never returned) guides the
//!   next round's windows. Such rounds never count as a stall.
//!
//! In 2-D (an axis resting while the other moves, the staircases) the
//! refinement was also held back by scale, not by the windows: in absolute
//! cells the objective carries τΣ|ξ_k|² as a constant (1e7 on a 100-step
//! path), clarabel's relative gap is measured against it, and refined
//! rounds stopped early or failed, leaving paths up to 10 % above the
//! optimum. The program is now solved for the deviation from the waypoints'
//! piecewise-linear interpolation (`Builder::off`; a solve that fails so
//! is retried in absolute cells, which long holds from the start need).
//!
//! Measured (fast/tests.rs: `clarabel_alone_reaches_the_certified_optimum_*`):
//! on the 9 staircases that certify and the 19 seeded random 2-D paths that
//! do (τ 5 to 5000) this reaches the certified optimum to 1e-6 relative
//! (1e-8 but one at 6e-8; before, up to 2.9e-5 and 0.6 % on the staircases,
//! 1e-6 to 2e-5 on the random paths, 10 % on the bench's 100-step path).
//! Paths that start moving and must stop at once (an axis past its cell
//! centre with holds ahead, 0.07 of a step into interval 0) stalled too, on
//! 13 of the 856 vehicles of the fleets in report/level1's coverage test
//! that certify (worst 5.2 %): a rest window pinned from s cannot start
//! earlier, as the one piece decelerating into it needs Δ ≥ v_k(s − k)/3,
//! and v_0 is fixed. Every window now also gets a knot halfway between
//! its interval's start and its own (and between its end and the
//! interval's), and an extrapolation that overshoots is not a stall: on
//! those 856 clarabel alone is now within 8e-8 of the certified optimum
//! (the three worst are fast/tests.rs's
//! `clarabel_alone_reaches_the_certified_optimum_from_a_decelerating_start`).
//! It stays the fallback all the same: the
//! refinement is a measurement, not a certificate: a round that fails even with the
//! fallbacks, or an Infeasible/Solver error inside the rounds, stops the
//! refinement with the best path so far (then `refinement_status` says
//! so). The fast path, where it certifies, has no gap; it is tried first.
//! We stop when a round improves by less than 1e-8 relative.
//!
//! Files: [`setup`] (validation, rest windows, the objective), [`program`]
//! (the conic program on one knot set), this one (the entry points and
//! the refinement rounds).

mod program;
mod setup;

use setup::Setup;

use super::{Method, Params, Problem, Solution, SplineError};

/// A half-plane at one time: nᵀp(t) ≥ bound. Position at t is linear in
/// the end states of the piece holding t, so this is one linear row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    pub t: f64,
    pub n: [f64; 2],
    pub bound: f64,
}

/// Extra constraints on one vehicle, added by the fleet for separation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Constraints {
    pub cuts: Vec<Cut>,
    pub bounds: Vec<KnotBound>,
}

/// |p_axis(k)| ≤ bound at the integer knot k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnotBound {
    pub k: usize,
    pub axis: usize,
    pub bound: f64,
}

const MAX_ROUNDS: usize = 40;
const REL_IMPROVEMENT_STOP: f64 = 1e-8;
const MIN_KNOT_GAP: f64 = 1e-3;
/// Window ends this near an integer knot are moved onto it when a refined
/// solve fails numerically.
const COARSE_GAP: f64 = 1e-2;

/// Solves one vehicle's problem (no inter-vehicle constraints).
pub fn solve(vehicle: usize, problem: &Problem, params: &Params) -> Result<Solution, SplineError> {
    solve_with(vehicle, problem, params, &Constraints::default())
}

/// Solves one vehicle's problem with extra cut and knot constraints
/// (used by the fleet to enforce separation).
pub fn solve_with(
    vehicle: usize,
    problem: &Problem,
    params: &Params,
    extra: &Constraints,
) -> Result<Solution, SplineError> {
    solve_inner(vehicle, problem, params, extra, true)
}

/// [`solve_with`] without the certified fast path: clarabel always (the
/// solver of record; for tests and benchmarks).
pub fn solve_conic(
    vehicle: usize,
    problem: &Problem,
    params: &Params,
    extra: &Constraints,
) -> Result<Solution, SplineError> {
    solve_inner(vehicle, problem, params, extra, false)
}

/// The program with the ramps asked for, else (no path meets them: a
/// fast start that must stop at once, separation cuts) without ramps,
/// which the solution then says (`Solution::ramped`).
fn solve_inner(
    vehicle: usize,
    problem: &Problem,
    params: &Params,
    extra: &Constraints,
    allow_fast: bool,
) -> Result<Solution, SplineError> {
    let r = solve_program(vehicle, problem, params, extra, allow_fast);
    match r {
        Err(SplineError::Infeasible { .. } | SplineError::Solver { .. })
            if params.ramp_steps > 0.0 =>
        {
            let plain = Params {
                ramp_steps: 0.0,
                ..*params
            };
            solve_program(vehicle, problem, &plain, extra, allow_fast)
        }
        r => r,
    }
}

fn solve_program(
    vehicle: usize,
    problem: &Problem,
    params: &Params,
    extra: &Constraints,
    allow_fast: bool,
) -> Result<Solution, SplineError> {
    let setup = Setup::new(vehicle, problem, params)?;
    let p = setup.p;
    let (cuts, bounds) = (extra.cuts.as_slice(), extra.bounds.as_slice());
    for c in cuts {
        let finite = c.n.iter().all(|x| x.is_finite()) && c.bound.is_finite();
        if !(finite && c.t >= 0.0 && c.t <= p as f64) {
            return Err(bad(vehicle, format!("cut at t = {} is invalid", c.t)));
        }
    }
    for b in bounds {
        if b.k > p || b.axis > 1 || b.bound.is_nan() || b.bound < 0.0 {
            return Err(bad(
                vehicle,
                format!("knot bound at knot {} is invalid", b.k),
            ));
        }
        if b.k == 0 && problem.p0[b.axis].abs() > b.bound + 1e-12 {
            return Err(SplineError::Infeasible {
                vehicle,
                reason: format!(
                    "initial position {:?} breaks the bound |axis {}| <= {} needed for separation",
                    problem.p0, b.axis, b.bound
                ),
            });
        }
    }

    // Without separation constraints the continuous problem is solved
    // directly and certified (see [`super::fast`]); otherwise, or when the
    // certificate fails, clarabel.
    if allow_fast && cuts.is_empty() && bounds.is_empty() {
        let fast = super::fast::solve(
            problem,
            params.tau,
            params.end,
            setup.dir,
            setup.v0,
            setup.radius,
            params.ramp_steps,
        );
        if let Some((spline, hold_compression)) = fast {
            let mut sol = setup.solution(spline);
            sol.method = Method::Certified;
            sol.hold_compression = hold_compression;
            return Ok(sol);
        }
    }

    // A large initial speed may need a knot in the first interval: one cubic
    // from v_a needs Δ ≥ v_a/4 on a unit interval, which the room left may
    // not allow; a knot at 1.5·room/v_a always does (stopping over that time
    // covers room/2).
    let mut extra_knots: Vec<f64> = Vec::new();
    for a in 0..2 {
        let d = setup.dir[a];
        let va = d * setup.v0[a];
        if d == 0.0 || va <= 0.0 {
            continue;
        }
        let room = d * (problem.waypoints[1][a] - problem.p0[a]) + setup.radius;
        let knot = (1.5 * room / va).clamp(1e-3, 0.5);
        // Inside a ramp the ramp's own cubic decides (as on the fast path).
        if !(setup.ramp_start[a] && knot <= params.ramp_steps) {
            extra_knots.push(knot);
        }
    }
    // The acceleration ramps end at knots of their own.
    if setup.ramp_start.iter().any(|&r| r) {
        extra_knots.push(setup.params.ramp_steps);
    }
    if setup.ramp_dock {
        extra_knots.push(p as f64 - setup.params.ramp_steps);
    }
    extra_knots.sort_by(f64::total_cmp);
    extra_knots.dedup_by(|b, a| (*b - *a).abs() < MIN_KNOT_GAP);

    // Phase 1: knots at the rest windows of the current solution, every
    // piece still a free cone. Phase 2 (polish): the rest windows pinned
    // (velocity 0, position constant), which removes the cones at their apex
    // where the interior-point method is slow to converge.
    let mut windows: Vec<[Option<(f64, f64)>; 2]> = vec![[None, None]; p];
    let first = setup.solve_on(&extra_knots, &windows, false, cuts, bounds, false)?;
    let objective_one_cubic = first.objective;
    let mut current = first;
    let mut best = current.clone();
    let mut refinements = 0;
    let mut refinement_status = None;
    let mut history: Vec<Windows> = Vec::new();
    for pin in [false, true] {
        history.clear();
        // Phase 1 rounds need not improve (new windows replace old knots,
        // a corner probe can cost a round): it stops after two in a row
        // that do not (stopping after one left paths that start with a hold
        // up to 5 % above the optimum: 42 of the 856 certified vehicles of
        // the coverage test's fleets above 1e-6, with two 13).
        let mut stalls = 0;
        let stall_limit = if pin { 1 } else { 2 };
        for round in 0..MAX_ROUNDS {
            let next = setup.rest_windows(&current.spline, pin);
            let moved = window_change(&next, &windows);
            let any_rest = next.iter().flatten().any(Option::is_some);
            if (moved < 1e-7 && !(pin && round == 0)) || (pin && !any_rest) {
                break;
            }
            // The window ends converge linearly to the optimum's (each
            // solve on the old knots moves them part of the way): every
            // third round of either phase, extrapolate them (Aitken's Δ²).
            history.push(next.clone());
            let extrapolated = history.len() == 3;
            let next = if extrapolated {
                let h = std::mem::take(&mut history);
                extrapolate(&h[0], &h[1], &h[2])
            } else {
                next
            };
            let prev = std::mem::replace(&mut windows, next);
            let solve = |w: &Windows, rough: bool| {
                let knots = setup.knots_beside_rests(&extra_knots, w);
                setup.solve_on(&knots, w, pin, cuts, bounds, rough)
            };
            let mut rescued = false;
            let mut r = solve(&windows, false);
            if r.is_err() {
                // Pieces far shorter than a step (a window end next to an
                // integer knot, a touching point) make the program badly
                // conditioned: retry with those ends on the knot.
                let coarse = coarsen(&windows);
                if coarse != windows {
                    r = solve(&coarse, false);
                    if r.is_ok() {
                        windows = coarse;
                    }
                }
            }
            if r.is_err() {
                // Still failing (cones at their apex the interior-point
                // method cannot settle on these knots): halfway from the
                // last knots that solved, which are usually fine.
                let blend = coarsen(&blend(&prev, &windows));
                if blend != windows {
                    rescued = true;
                    r = solve(&blend, false);
                    if r.is_ok() {
                        windows = blend;
                    }
                }
            }
            // Nothing solved: clarabel's last iterate on the new knots, not
            // accurate enough to keep (nor to return), still says well
            // where the windows go next; it guides one more round.
            let mut guide = false;
            if r.is_err()
                && let Ok(sol) = solve(&windows, true)
            {
                guide = true;
                rescued = true;
                r = Ok(sol);
            }
            match r {
                Ok(sol) => current = sol,
                // A failed refinement leaves the best path so far, which is
                // feasible; say so in the solution.
                Err(e) => {
                    refinement_status = Some(e.to_string());
                    break;
                }
            }
            refinements += 1;
            let improvement = best.objective - current.objective;
            if improvement > 0.0 && !guide {
                best = current.clone();
            }
            // Phase 1 may need a round or two before a touching point opens
            // into a rest; the polish is kept only while it improves.
            let stalled = improvement <= REL_IMPROVEMENT_STOP * best.objective.max(1e-12);
            // A round on blended knots is a detour, not a verdict; so is
            // an extrapolation that overshot (it can put a rest's start
            // past the optimum's, where a pinned rest cannot come back
            // from): the next round goes on from the best path.
            if stalled && extrapolated && !rescued {
                current = best.clone();
                continue;
            }
            stalls = if stalled && !rescued { stalls + 1 } else { 0 };
            if stalls >= stall_limit && (pin || round >= 2) {
                break;
            }
        }
        current = best.clone();
    }
    Ok(Solution {
        refinements,
        refinement_status,
        objective_one_cubic,
        ..best
    })
}

/// Per interval and axis, the rest window [a, b] the next solve refines at.
type Windows = Vec<[Option<(f64, f64)>; 2]>;

/// Aitken's Δ² on every window end of three successive rounds whose moves
/// shrink in the same direction (same windows open in all three), kept
/// inside the window's interval; other windows as in the last round.
fn extrapolate(
    w0: &[[Option<(f64, f64)>; 2]],
    w1: &[[Option<(f64, f64)>; 2]],
    w2: &[[Option<(f64, f64)>; 2]],
) -> Vec<[Option<(f64, f64)>; 2]> {
    let ahead = |x0: f64, x1: f64, x2: f64| {
        let (d1, d2) = (x1 - x0, x2 - x1);
        if d1 * d2 > 0.0 && d2.abs() < 0.9 * d1.abs() {
            let r = d2 / d1;
            x2 + d2 * r / (1.0 - r)
        } else {
            x2
        }
    };
    (0..w2.len())
        .map(|k| {
            std::array::from_fn(|a| match (w0[k][a], w1[k][a], w2[k][a]) {
                (Some(x), Some(y), Some(z)) => {
                    let (lo, hi) = (k as f64, k as f64 + 1.0);
                    let s = ahead(x.0, y.0, z.0).clamp(lo, hi);
                    let e = ahead(x.1, y.1, z.1).clamp(lo, hi);
                    Some((s.min(e), s.max(e)))
                }
                _ => w2[k][a],
            })
        })
        .collect()
}

/// Halfway from the windows `a` to `b` where both have one, else `b`'s.
fn blend(a: &[[Option<(f64, f64)>; 2]], b: &[[Option<(f64, f64)>; 2]]) -> Windows {
    a.iter()
        .zip(b)
        .map(|(wa, wb)| {
            std::array::from_fn(|i| match (wa[i], wb[i]) {
                (Some(x), Some(y)) => Some((0.5 * (x.0 + y.0), 0.5 * (x.1 + y.1))),
                _ => wb[i],
            })
        })
        .collect()
}

/// Windows with ends within `COARSE_GAP` of an integer knot moved onto it,
/// and windows shorter than that dropped.
fn coarsen(windows: &[[Option<(f64, f64)>; 2]]) -> Vec<[Option<(f64, f64)>; 2]> {
    let snap = |t: f64| {
        let r = t.round();
        if (t - r).abs() < COARSE_GAP { r } else { t }
    };
    windows
        .iter()
        .map(|w| {
            w.map(|win| {
                win.and_then(|(a, b)| {
                    let (a, b) = (snap(a), snap(b));
                    (b - a >= COARSE_GAP).then_some((a, b))
                })
            })
        })
        .collect()
}

fn window_change(a: &[[Option<(f64, f64)>; 2]], b: &[[Option<(f64, f64)>; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(n, o)| n.iter().zip(o))
        .map(|(n, o)| match (n, o) {
            (Some(x), Some(y)) => (x.0 - y.0).abs().max((x.1 - y.1).abs()),
            (None, None) => 0.0,
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

fn bad(vehicle: usize, what: String) -> SplineError {
    SplineError::BadInput { vehicle, what }
}
