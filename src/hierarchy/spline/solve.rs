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
//! Measured (fast.rs's tests `clarabel_alone_reaches_the_certified_optimum_*`):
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
//! (the three worst are fast.rs's
//! `clarabel_alone_reaches_the_certified_optimum_from_a_decelerating_start`).
//! It stays the fallback all the same: the
//! refinement is a measurement, not a certificate: a round that fails even with the
//! fallbacks, or an Infeasible/Solver error inside the rounds, stops the
//! refinement with the best path so far (then `refinement_status` says
//! so). The fast path, where it certifies, has no gap; it is tried first.
//! We stop when a round improves by less than 1e-8 relative.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::{
    EndCondition, Method, Params, Piece, Problem, Solution, Spline, SplineError, rest_durations,
};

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
        if let Some(spline) = fast {
            let mut sol = setup.solution(spline);
            sol.method = Method::Certified;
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

/// Validated data shared by every solve of one vehicle.
struct Setup<'a> {
    vehicle: usize,
    problem: &'a Problem,
    params: Params,
    p: usize,
    /// +1: the axis increases toward the terminal; −1 decreases; 0 fixed at 0.
    dir: [f64; 2],
    v0: [f64; 2],
    clipped: [bool; 2],
    radius: f64,
    /// Per axis: it may move, so it starts with zero acceleration over the
    /// ramp (`Params::ramp_steps` > 0): a hovering or cruising vehicle has
    /// none.
    ramp_start: [bool; 2],
    /// The path docks with zero acceleration over the ramp.
    ramp_dock: bool,
}

impl<'a> Setup<'a> {
    fn new(vehicle: usize, problem: &'a Problem, params: &Params) -> Result<Self, SplineError> {
        let w = &problem.waypoints;
        if w.len() < 2 {
            return Err(bad(
                vehicle,
                format!(
                    "needs at least 2 waypoints (steps 0..p, p >= 1), got {}",
                    w.len()
                ),
            ));
        }
        if let Some((k, _)) = w
            .iter()
            .enumerate()
            .find(|(_, c)| !c[0].is_finite() || !c[1].is_finite())
        {
            return Err(bad(vehicle, format!("waypoint {k} is not finite")));
        }
        if !(params.tau.is_finite() && params.tau > 0.0) {
            return Err(bad(
                vehicle,
                format!("spline.tau must be > 0 and finite, got {}", params.tau),
            ));
        }
        if !(params.ramp_steps >= 0.0 && params.ramp_steps < 0.5) {
            return Err(bad(
                vehicle,
                format!(
                    "the acceleration ramp must be in [0, 0.5) steps, got {}",
                    params.ramp_steps
                ),
            ));
        }
        if !(params.epsilon >= 0.0 && params.epsilon < 0.5) {
            return Err(bad(
                vehicle,
                format!("epsilon must be in [0, 0.5) cells, got {}", params.epsilon),
            ));
        }
        let all_finite = problem.p0.iter().chain(&problem.v0).all(|x| x.is_finite());
        if !all_finite {
            return Err(bad(
                vehicle,
                format!(
                    "initial state is not finite: p0 {:?}, v0 {:?}",
                    problem.p0, problem.v0
                ),
            ));
        }
        let p = w.len() - 1;
        let radius = 0.5 - params.epsilon;
        let off = (0..2)
            .map(|a| (problem.p0[a] - w[0][a]).abs())
            .fold(0.0, f64::max);
        if off > 0.5 + 1e-9 {
            return Err(bad(
                vehicle,
                format!(
                    "initial position {:?} is not in its start cell {:?}",
                    problem.p0, w[0]
                ),
            ));
        }
        if params.end == EndCondition::Dock && (w[p][0] != 0.0 || w[p][1] != 0.0) {
            return Err(bad(
                vehicle,
                format!(
                    "end = dock needs the last waypoint at the terminal, got {:?}",
                    w[p]
                ),
            ));
        }
        let (dir, v0, clipped) = super::clip_velocity(problem.p0, problem.v0);
        for a in 0..2 {
            let x0 = problem.p0[a];
            let room = dir[a] * (w[1][a] - x0) + radius;
            if dir[a] != 0.0 && room < -1e-12 {
                return Err(SplineError::Infeasible {
                    vehicle,
                    reason: format!(
                        "initial position {:?} is already past the disc of waypoint 1 {:?} on axis {}; \
                         a monotone path cannot go back",
                        problem.p0, w[1], a
                    ),
                });
            }
        }
        let ramp = params.ramp_steps > 0.0;
        Ok(Setup {
            vehicle,
            problem,
            params: *params,
            p,
            dir,
            v0,
            clipped,
            radius,
            ramp_start: [0, 1].map(|a| ramp && dir[a] != 0.0),
            ramp_dock: ramp && params.end == EndCondition::Dock,
        })
    }

    /// Whether interval k of axis `a` is ramped: interval 0 (every moving
    /// axis), or the last one into the dock.
    fn ramped(&self, k: usize, a: usize) -> bool {
        (k == 0 && self.ramp_start[a]) || (k + 1 == self.p && self.ramp_dock && self.dir[a] != 0.0)
    }

    /// `extra` and, per rest window, a knot halfway between the interval's
    /// start and the window's, and one halfway between the window's end and
    /// the interval's. A deceleration from v_k into a pinned rest at s on
    /// one piece needs Δ ≥ v_k(s − k)/3, so without a knot before s the
    /// next solve cannot stop earlier, only later (and in phase 1 only down
    /// to Δ = v_k(s − k)/4); from a fixed initial velocity in interval 0
    /// that held rests 0.2 of a step in where the optimum stops at 0.07
    /// (5 % above it). Likewise for the acceleration out of a rest.
    fn knots_beside_rests(&self, extra: &[f64], windows: &[[Option<(f64, f64)>; 2]]) -> Vec<f64> {
        let mut out = extra.to_vec();
        for (k, w) in windows.iter().enumerate() {
            let (lo, hi) = (k as f64, k as f64 + 1.0);
            for a in 0..2 {
                let Some((s, e)) = w[a] else { continue };
                if s > lo + 4.0 * MIN_KNOT_GAP && (k > 0 || self.v0[a] != 0.0) {
                    out.push(0.5 * (lo + s));
                }
                if e < hi - 4.0 * MIN_KNOT_GAP {
                    out.push(0.5 * (e + hi));
                }
            }
        }
        out
    }

    /// The rest windows [a, b] of every interval and axis whose current knot
    /// states put it on the rest branch of the closed form.
    fn rest_windows(&self, spline: &Spline, genuine_only: bool) -> Vec<[Option<(f64, f64)>; 2]> {
        (0..self.p)
            .map(|k| {
                let (sa, sb) = (spline.state(k as f64), spline.state(k as f64 + 1.0));
                let mut out = [None, None];
                for (a, slot) in out.iter_mut().enumerate() {
                    let d = self.dir[a];
                    if d == 0.0 {
                        continue;
                    }
                    // A ramped interval is two cubics on this axis (see
                    // `solve_on`, and the fast path's ramps), which cannot
                    // rest inside it: no window.
                    if self.ramped(k, a) {
                        continue;
                    }
                    let delta = (d * (sb.p[a] - sa.p[a])).max(0.0);
                    let (va, vb) = ((d * sa.v[a]).max(0.0), (d * sb.v[a]).max(0.0));
                    let scale = va + vb;
                    if scale <= 1e-9 {
                        // At rest all through the interval: a corner of F's
                        // domain, where a fixed point of the rounds need not
                        // be optimal. Knots near both ends let the next
                        // solve carry a rest's start (end) into the
                        // interval, where the optimum usually has it (a
                        // middle knot alone left 2-D staircases 2e-5 above).
                        if !genuine_only && delta <= 1e-9 {
                            *slot = Some((k as f64 + 0.1, k as f64 + 0.9));
                        }
                        continue;
                    }
                    // Tolerant: a cubic touching ẋ = 0 is the limit of a rest.
                    let tol = if genuine_only { 1e-7 } else { 1e-3 };
                    if 3.0 * delta > va + vb - (va * vb).sqrt() + tol * scale {
                        continue;
                    }
                    let (mut t1, mut t2) = rest_durations(delta, va, vb);
                    if t1 + t2 > 1.0 - 2.0 * MIN_KNOT_GAP && genuine_only {
                        continue;
                    }
                    if t1 + t2 > 1.0 - MIN_KNOT_GAP {
                        // Not (or barely) a rest: two knots around the point
                        // where the cubic touches ẋ = 0 let the next solve
                        // open a rest there if it pays.
                        let (lo, hi) = ((1.0 - t2).max(0.0), t1.min(1.0));
                        t1 = lo.min(hi);
                        t2 = 1.0 - lo.max(hi);
                        // Touching at an end of the interval (a rest that
                        // ends, or starts, exactly at the integer knot): knots
                        // there add nothing, so give the next solve room to
                        // carry the rest into the interval (a knot at its
                        // middle), else the rounds stall at that knot.
                        if !genuine_only && 1.0 - t2 - t1 < MIN_KNOT_GAP {
                            if t1 < MIN_KNOT_GAP {
                                t2 = 0.5;
                            } else if 1.0 - t2 > 1.0 - MIN_KNOT_GAP {
                                t1 = 0.5;
                            }
                        }
                    }
                    // Never start a rest at t = 0 unless the vehicle starts at rest.
                    let can_snap_start = k > 0 || self.v0[a] == 0.0;
                    let snap = |t: f64| {
                        if t < MIN_KNOT_GAP && can_snap_start {
                            0.0
                        } else if t < MIN_KNOT_GAP {
                            MIN_KNOT_GAP
                        } else if t > 1.0 - MIN_KNOT_GAP {
                            1.0
                        } else {
                            t
                        }
                    };
                    *slot = Some((k as f64 + snap(t1), k as f64 + snap(1.0 - t2)));
                }
                out
            })
            .collect()
    }

    fn solve_on(
        &self,
        extra: &[f64],
        windows: &[[Option<(f64, f64)>; 2]],
        pin: bool,
        cuts: &[Cut],
        bounds: &[KnotBound],
        rough: bool,
    ) -> Result<Solution, SplineError> {
        let p = self.p;
        let mut knots: Vec<f64> = Vec::with_capacity(p + 1 + extra.len() + 4 * p);
        let mut orig: Vec<usize> = Vec::with_capacity(p + 1); // index of knot k in `knots`
        for k in 0..=p {
            orig.push(knots.len());
            knots.push(k as f64);
            if k < p {
                let mut inner: Vec<f64> = windows[k]
                    .iter()
                    .flatten()
                    .flat_map(|&(a, b)| [a, b])
                    .chain(extra.iter().copied())
                    .filter(|&t| {
                        t > k as f64 + MIN_KNOT_GAP / 2.0 && t < k as f64 + 1.0 - MIN_KNOT_GAP / 2.0
                    })
                    .collect();
                inner.sort_by(f64::total_cmp);
                inner.dedup_by(|b, a| (*b - *a).abs() < MIN_KNOT_GAP / 2.0);
                knots.extend(inner);
            }
        }
        let knot_index = |t: f64| {
            let i = knots.partition_point(|&x| x < t - MIN_KNOT_GAP / 2.0);
            i.min(knots.len() - 1)
        };
        // Pieces (and knots) at rest on an axis, from the windows.
        let mut rest_piece = vec![[false; 2]; knots.len()];
        let mut rest_pins: Vec<(usize, usize, usize)> = Vec::new(); // (axis, ja, jb)
        for w in windows {
            for (a, win) in w.iter().enumerate() {
                if let Some((ta, tb)) = *win {
                    let (ja, jb) = (knot_index(ta), knot_index(tb));
                    if jb > ja && pin {
                        for r in &mut rest_piece[ja..jb] {
                            r[a] = true;
                        }
                        rest_pins.push((a, ja, jb));
                    }
                }
            }
        }
        let m = knots.len() - 1; // pieces
        let xi = |j: usize, a: usize| (j * 2 + a) * 2;
        let vi = |j: usize, a: usize| (j * 2 + a) * 2 + 1;
        let wi = |j: usize, a: usize| 4 * (m + 1) + j * 2 + a;
        let n = 4 * (m + 1) + 2 * m;

        let mut b = Builder::new(n);
        // Solve for the deviation from the waypoints' piecewise-linear
        // interpolation (positions) and its slopes (velocities): in absolute
        // cells the objective carries τΣ|ξ_k|² (1e7 on a 100-step path) as a
        // constant, the relative gap tolerance is measured against it, and
        // clarabel stopped early or failed (InsufficientProgress) with the
        // path 10 % above its optimum.
        let w = &self.problem.waypoints;
        let slope = |k: usize, a: usize| w[k + 1][a] - w[k][a];
        for (j, &t) in knots.iter().enumerate() {
            let k = (t.floor() as usize).min(p - 1);
            let at_knot = t == k as f64 || t == (k + 1) as f64;
            for a in 0..2 {
                b.off[xi(j, a)] = w[k][a] + (t - k as f64) * slope(k, a);
                b.off[vi(j, a)] = if at_knot {
                    // Mean of the slopes either side (one at the ends).
                    let kk = t as usize;
                    0.5 * (slope(kk.saturating_sub(1), a) + slope(kk.min(p - 1), a))
                } else {
                    slope(k, a)
                };
            }
        }
        let tau = self.params.tau;
        // Energy: per piece and axis, two squared linear forms.
        for j in 0..m {
            let h = knots[j + 1] - knots[j];
            for a in 0..2 {
                let s = (12.0 / (h * h * h)).sqrt();
                b.square(&[
                    (xi(j + 1, a), s),
                    (xi(j, a), -s),
                    (vi(j, a), -s * h / 2.0),
                    (vi(j + 1, a), -s * h / 2.0),
                ]);
                let s2 = 1.0 / h.sqrt();
                b.square(&[(vi(j + 1, a), s2), (vi(j, a), -s2)]);
            }
        }
        // Waypoint penalty at the integer knots.
        for (k, &j) in orig.iter().enumerate() {
            for a in 0..2 {
                let target = self.problem.waypoints[k][a];
                b.diag(xi(j, a), 2.0 * tau);
                b.q[xi(j, a)] += -2.0 * tau * target;
            }
        }
        // Initial state.
        for a in 0..2 {
            b.zero(&[(xi(0, a), 1.0)], self.problem.p0[a]);
            b.zero(&[(vi(0, a), 1.0)], self.v0[a]);
        }
        // End.
        for a in 0..2 {
            let d = self.dir[a];
            if d == 0.0 {
                continue; // fixed at 0 below
            }
            match self.params.end {
                EndCondition::Dock => {
                    b.zero(&[(xi(m, a), 1.0)], 0.0);
                    b.zero(&[(vi(m, a), 1.0)], 0.0);
                }
                EndCondition::Free => {
                    // −d·x_m ≥ 0: never past the axis.
                    b.nonneg(&[(xi(m, a), d)], 0.0);
                }
            }
        }
        // Rest windows: velocity 0 and position constant on [a, b].
        let mut pinned_v = vec![[false; 2]; knots.len()];
        for a in 0..2 {
            // "Pinned" means fixed at zero: then the cone degenerates.
            pinned_v[0][a] = self.v0[a] == 0.0;
            if self.params.end == EndCondition::Dock || self.dir[a] == 0.0 {
                pinned_v[m][a] = true;
            }
        }
        for &(a, ja, jb) in &rest_pins {
            if self.dir[a] == 0.0 {
                continue;
            }
            for j in ja..=jb {
                if !pinned_v[j][a] {
                    pinned_v[j][a] = true;
                    b.zero(&[(vi(j, a), 1.0)], 0.0);
                }
                if j > ja {
                    b.zero(&[(xi(j, a), 1.0), (xi(ja, a), -1.0)], 0.0);
                }
            }
        }
        // Monotonicity, exactly, per piece and axis.
        for j in 0..m {
            let h = knots[j + 1] - knots[j];
            for a in 0..2 {
                let d = self.dir[a];
                if d == 0.0 {
                    if j == 0 {
                        for jj in 0..=m {
                            if jj > 0 {
                                b.zero(&[(xi(jj, a), 1.0)], 0.0);
                                b.zero(&[(vi(jj, a), 1.0)], 0.0);
                            }
                        }
                    }
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    continue;
                }
                if rest_piece[j][a] {
                    // At rest (pinned below): a cone at its apex would only
                    // slow the interior-point method down.
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    continue;
                }
                // s = w + d(3(x_b − x_a)/h − v_a − v_b) ≥ 0
                b.nonneg(
                    &[
                        (wi(j, a), -1.0),
                        (xi(j + 1, a), -3.0 * d / h),
                        (xi(j, a), 3.0 * d / h),
                        (vi(j, a), d),
                        (vi(j + 1, a), d),
                    ],
                    0.0,
                );
                if pinned_v[j][a] || pinned_v[j + 1][a] {
                    // One end velocity is fixed (at rest or measured): then
                    // ẋ ≥ 0 on the piece iff β ≥ 0 with w = 0 and the other
                    // end ≥ 0 — linear, no cone at its apex.
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    let other = if pinned_v[j][a] {
                        vi(j + 1, a)
                    } else {
                        vi(j, a)
                    };
                    b.nonneg(&[(other, -d)], 0.0);
                    if pinned_v[j][a] && pinned_v[j + 1][a] {
                        b.nonneg(&[(vi(j, a), -d)], 0.0);
                    }
                    continue;
                }
                // (d(v_a + v_b), 2w, d(v_a − v_b)) ∈ SOC₃
                b.soc(&[
                    (vec![(vi(j, a), -d), (vi(j + 1, a), -d)], 0.0),
                    (vec![(wi(j, a), -2.0)], 0.0),
                    (vec![(vi(j, a), -d), (vi(j + 1, a), d)], 0.0),
                ]);
            }
        }
        // Interior passage at knots 1..p.
        for (k, &j) in orig.iter().enumerate().skip(1) {
            let wpt = self.problem.waypoints[k];
            b.soc(&[
                (vec![], self.radius),
                (vec![(xi(j, 0), -1.0)], -wpt[0]),
                (vec![(xi(j, 1), -1.0)], -wpt[1]),
            ]);
        }
        // Acceleration ramps: zero acceleration at t = 0 on every axis that
        // may move, and at the docked end; on that axis the ramped interval
        // is two cubics, one on the ramp and one on the rest of the
        // interval, joined with continuous acceleration (elsewhere the
        // optimum is C² by itself). Knots inside either cubic (the other
        // axis's, the refinement's) join with continuous acceleration and
        // jerk, which makes the pieces one cubic: the same class as the
        // fast path's ramps, and without it extra knots would let the
        // acceleration jump just past the ramp. On a piece of length h the
        // acceleration at its start is (6(x_b − x_a)/h − 4v_a − 2v_b)/h, at
        // its end (−6(x_b − x_a)/h + 2v_a + 4v_b)/h, its jerk
        // 6(2(x_a − x_b)/h + v_a + v_b)/h²: linear rows. A piece at rest
        // (pinned) has none, so its rows are left out (they would repeat
        // the pins).
        let accel_start = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j + 1, a), sign * 6.0 / (h * h)),
                (xi(j, a), -sign * 6.0 / (h * h)),
                (vi(j, a), -sign * 4.0 / h),
                (vi(j + 1, a), -sign * 2.0 / h),
            ]
        };
        let accel_end = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j + 1, a), -sign * 6.0 / (h * h)),
                (xi(j, a), sign * 6.0 / (h * h)),
                (vi(j, a), sign * 2.0 / h),
                (vi(j + 1, a), sign * 4.0 / h),
            ]
        };
        let jerk = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j, a), sign * 12.0 / (h * h * h)),
                (xi(j + 1, a), -sign * 12.0 / (h * h * h)),
                (vi(j, a), sign * 6.0 / (h * h)),
                (vi(j + 1, a), sign * 6.0 / (h * h)),
            ]
        };
        // One row from two pieces' terms, the shared knot's summed.
        let merged = |mut row: Vec<(usize, f64)>, other: Vec<(usize, f64)>| {
            for (i, v) in other {
                match row.iter_mut().find(|e| e.0 == i) {
                    Some(e) => e.1 += v,
                    None => row.push((i, v)),
                }
            }
            row
        };
        let r = self.params.ramp_steps;
        let near = |t: f64, u: f64| (t - u).abs() < MIN_KNOT_GAP / 2.0;
        for a in 0..2 {
            if self.dir[a] == 0.0 {
                continue;
            }
            // Knots inside the ramped intervals: C² at all, C³ at all but
            // the ramps' own ends.
            let mut joins: Vec<usize> = Vec::new();
            if self.ramp_start[a] {
                if !rest_piece[0][a] {
                    b.zero(&accel_start(0, a, 1.0), 0.0);
                }
                joins.extend((1..m).filter(|&j| knots[j] < 1.0 - MIN_KNOT_GAP / 2.0));
            }
            if self.ramp_dock {
                if !rest_piece[m - 1][a] {
                    b.zero(&accel_end(m - 1, a, 1.0), 0.0);
                }
                let last = p as f64 - 1.0 + MIN_KNOT_GAP / 2.0;
                joins.extend((1..m).filter(|&j| knots[j] > last));
            }
            joins.sort_unstable();
            joins.dedup();
            let ramp_end = |t: f64| {
                (self.ramp_start[a] && near(t, r)) || (self.ramp_dock && near(t, p as f64 - r))
            };
            let one_cubic: Vec<usize> = joins
                .iter()
                .copied()
                .filter(|&j| !ramp_end(knots[j]))
                .collect();
            for &j in &one_cubic {
                if !(rest_piece[j - 1][a] || rest_piece[j][a]) {
                    b.zero(&merged(jerk(j - 1, a, 1.0), jerk(j, a, -1.0)), 0.0);
                }
            }
            for j in joins {
                let row = match (rest_piece[j - 1][a], rest_piece[j][a]) {
                    (true, true) => continue,
                    (true, false) => accel_start(j, a, 1.0),
                    (false, true) => accel_end(j - 1, a, 1.0),
                    (false, false) => merged(accel_end(j - 1, a, 1.0), accel_start(j, a, -1.0)),
                };
                b.zero(&row, 0.0);
            }
        }
        // Separation cuts: nᵀp(t) ≥ bound, p(t) in the Hermite basis.
        for c in cuts {
            let j = knots.partition_point(|&x| x <= c.t).clamp(1, m) - 1;
            let (ta, tb) = (knots[j], knots[j + 1]);
            let h = tb - ta;
            let s = ((c.t - ta) / h).clamp(0.0, 1.0);
            let (h00, h10) = (
                2.0 * s.powi(3) - 3.0 * s * s + 1.0,
                s.powi(3) - 2.0 * s * s + s,
            );
            let (h01, h11) = (-2.0 * s.powi(3) + 3.0 * s * s, s.powi(3) - s * s);
            let mut row = Vec::with_capacity(8);
            for a in 0..2 {
                let na = c.n[a];
                row.push((xi(j, a), -na * h00));
                row.push((vi(j, a), -na * h10 * h));
                row.push((xi(j + 1, a), -na * h01));
                row.push((vi(j + 1, a), -na * h11 * h));
            }
            b.nonneg(&row, -c.bound);
        }
        for kb in bounds {
            let j = orig[kb.k];
            b.nonneg(&[(xi(j, kb.axis), 1.0)], kb.bound);
            b.nonneg(&[(xi(j, kb.axis), -1.0)], kb.bound);
        }

        b.rough = rough;
        let x = b.solve(self.vehicle)?;
        // Read the path back; clip the solver's last-digit cone violations of
        // the knot velocities (|error| ~ 1e-9) so the exact check holds.
        let state = |j: usize| {
            let mut pos = [x[xi(j, 0)], x[xi(j, 1)]];
            let mut vel = [x[vi(j, 0)], x[vi(j, 1)]];
            for a in 0..2 {
                let d = self.dir[a];
                if d == 0.0 {
                    pos[a] = 0.0;
                    vel[a] = 0.0;
                } else if d * vel[a] < 0.0 {
                    vel[a] = 0.0;
                }
            }
            if j == 0 {
                pos = self.problem.p0;
                vel = self.v0;
            }
            if j == m && self.params.end == EndCondition::Dock {
                pos = [0.0; 2];
                vel = [0.0; 2];
            }
            (pos, vel)
        };
        let mut pieces = Vec::with_capacity(m);
        for j in 0..m {
            let (p0, v0) = state(j);
            let (p1, v1) = state(j + 1);
            pieces.push(Piece {
                t0: knots[j],
                t1: knots[j + 1],
                p0,
                v0,
                p1,
                v1,
            });
        }
        Ok(self.solution(Spline { pieces }))
    }

    /// The solution for a spline, its objective evaluated on it exactly.
    fn solution(&self, spline: Spline) -> Solution {
        let (p, tau) = (self.p, self.params.tau);
        let energy = spline.energy();
        let penalty: f64 = (0..=p)
            .map(|k| {
                let q = spline.position(k as f64);
                let w = self.problem.waypoints[k];
                tau * ((q[0] - w[0]).powi(2) + (q[1] - w[1]).powi(2))
            })
            .sum();
        Solution {
            spline,
            objective: energy + penalty,
            energy,
            penalty,
            v0_used: self.v0,
            v0_clipped: self.clipped,
            refinements: 0,
            refinement_status: None,
            objective_one_cubic: energy + penalty,
            method: Method::Conic,
            ramped: self.params.ramp_steps > 0.0,
        }
    }
}

type Row = (Vec<(usize, f64)>, f64);

/// Collects the conic program ½xᵀPx + qᵀx, Ax + s = b, s ∈ K in triplets.
struct Builder {
    n: usize,
    p_i: Vec<usize>,
    p_j: Vec<usize>,
    p_v: Vec<f64>,
    q: Vec<f64>,
    zero: Vec<Row>,
    nonneg: Vec<Row>,
    soc: Vec<[Row; 3]>,
    /// The program is solved for x − off (see `solve_on`).
    off: Vec<f64>,
    /// Also return the last iterate of a solve that stopped short.
    rough: bool,
}

impl Builder {
    fn new(n: usize) -> Self {
        Builder {
            n,
            p_i: Vec::new(),
            p_j: Vec::new(),
            p_v: Vec::new(),
            q: vec![0.0; n],
            zero: Vec::new(),
            nonneg: Vec::new(),
            soc: Vec::new(),
            off: vec![0.0; n],
            rough: false,
        }
    }

    /// Adds (gᵀx)² to the objective (P += 2ggᵀ, upper triangle).
    fn square(&mut self, g: &[(usize, f64)]) {
        for (a, &(i, gi)) in g.iter().enumerate() {
            for &(j, gj) in &g[a..] {
                self.p_i.push(i.min(j));
                self.p_j.push(i.max(j));
                self.p_v.push(2.0 * gi * gj);
            }
        }
    }

    fn diag(&mut self, i: usize, v: f64) {
        self.p_i.push(i);
        self.p_j.push(i);
        self.p_v.push(v);
    }

    /// Row: b − aᵀx = 0, written as the equality aᵀx = b.
    fn zero(&mut self, a: &[(usize, f64)], b: f64) {
        self.zero.push((a.to_vec(), b));
    }

    /// Row: b − aᵀx ≥ 0.
    fn nonneg(&mut self, a: &[(usize, f64)], b: f64) {
        self.nonneg.push((a.to_vec(), b));
    }

    /// Three rows b − Ax ∈ SOC₃ (first component the norm bound).
    fn soc(&mut self, rows: &[Row; 3]) {
        self.soc.push(rows.clone());
    }

    fn solve(self, vehicle: usize) -> Result<Vec<f64>, SplineError> {
        let r = self.solve_shifted(vehicle, &self.off);
        if matches!(r, Err(SplineError::Solver { .. })) {
            // The shift helps long paths (see `solve_on`) but is not always
            // what the interior-point method likes best (long holds from
            // the start, many cones at their apex): absolute cells again.
            let zero = vec![0.0; self.n];
            if let Ok(x) = self.solve_shifted(vehicle, &zero) {
                return Ok(x);
            }
        }
        r
    }

    fn solve_shifted(&self, vehicle: usize, off: &[f64]) -> Result<Vec<f64>, SplineError> {
        let n = self.n;
        // x = x̃ + off: ½x̃ᵀPx̃ + (q + P·off)ᵀx̃ + const, and b − A·off.
        let mut q = self.q.clone();
        for ((&i, &j), &v) in self.p_i.iter().zip(&self.p_j).zip(&self.p_v) {
            q[i] += v * off[j];
            if i != j {
                q[j] += v * off[i];
            }
        }
        let shift = |r: &Row| {
            (
                r.0.clone(),
                r.1 - r.0.iter().map(|&(j, a)| a * off[j]).sum::<f64>(),
            )
        };
        let zero: Vec<Row> = self.zero.iter().map(shift).collect();
        let nonneg: Vec<Row> = self.nonneg.iter().map(shift).collect();
        let soc: Vec<[Row; 3]> = self
            .soc
            .iter()
            .map(|b| [shift(&b[0]), shift(&b[1]), shift(&b[2])])
            .collect();
        let p = CscMatrix::new_from_triplets(
            n,
            n,
            self.p_i.clone(),
            self.p_j.clone(),
            self.p_v.clone(),
        );
        let mut ai = Vec::new();
        let mut aj = Vec::new();
        let mut av = Vec::new();
        let mut bv = Vec::new();
        let mut row = 0;
        let mut push = |r: &Row| {
            for &(j, v) in &r.0 {
                ai.push(row);
                aj.push(j);
                av.push(v);
            }
            bv.push(r.1);
            row += 1;
        };
        zero.iter().for_each(&mut push);
        nonneg.iter().for_each(&mut push);
        for block in &soc {
            block.iter().for_each(&mut push);
        }
        let mut cones = vec![
            SupportedConeT::ZeroConeT(zero.len()),
            SupportedConeT::NonnegativeConeT(nonneg.len()),
        ];
        cones.extend(std::iter::repeat_n(
            SupportedConeT::SecondOrderConeT(3),
            soc.len(),
        ));
        let a = CscMatrix::new_from_triplets(row, n, ai, aj, av);
        // Tighter than clarabel's defaults (1e-8 gap and feasibility): at
        // τ = 1000 the rest windows are read off the knot states, and 1e-8
        // there left the refinement ~1e-5 above the optimum; 1e-10 reaches
        // ~1e-7. Where the interior-point method cannot get that far (cones
        // at their apex) it stops with AlmostSolved, whose reduced
        // tolerances are set to the defaults' full ones: that status then
        // still certifies the default accuracy and is accepted below.
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 100,
            tol_gap_abs: 1e-10,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            tol_ktratio: 1e-7,
            reduced_tol_gap_abs: 1e-8,
            reduced_tol_gap_rel: 1e-8,
            reduced_tol_feas: 1e-8,
            reduced_tol_ktratio: 1e-6,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a, &bv, &cones, settings).map_err(|e| {
            SplineError::Solver {
                vehicle,
                status: "SetupError".into(),
                context: e.to_string(),
            }
        })?;
        solver.solve();
        let stopped_short = matches!(
            solver.solution.status,
            SolverStatus::InsufficientProgress
                | SolverStatus::NumericalError
                | SolverStatus::MaxIterations
        );
        match solver.solution.status {
            _ if self.rough && stopped_short => Ok(solver
                .solution
                .x
                .iter()
                .zip(off)
                .map(|(x, o)| x + o)
                .collect()),
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver
                .solution
                .x
                .iter()
                .zip(off)
                .map(|(x, o)| x + o)
                .collect()),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(SplineError::Infeasible {
                    vehicle,
                    reason: format!(
                        "no monotone path meets the knot discs, the end condition and the \
                         separation constraints (clarabel: {:?})",
                        solver.solution.status
                    ),
                })
            }
            other => Err(SplineError::Solver {
                vehicle,
                status: format!("{other:?}"),
                context: format!("{n} variables, {row} constraint rows"),
            }),
        }
    }
}
