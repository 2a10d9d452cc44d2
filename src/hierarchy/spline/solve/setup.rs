//! One vehicle's validated data (`Setup`): the checks on the problem and
//! the parameters, the axes' directions and clipped initial velocity, the
//! rest windows of a solution that the refinement puts knots at, and a
//! solution's exact objective. Pure; depends on [`crate::hierarchy::spline`].

use super::{MIN_KNOT_GAP, bad};
use crate::hierarchy::spline::{
    EndCondition, Method, Params, Problem, Solution, Spline, SplineError, rest_durations,
};

/// Validated data shared by every solve of one vehicle.
pub(super) struct Setup<'a> {
    pub(super) vehicle: usize,
    pub(super) problem: &'a Problem,
    pub(super) params: Params,
    pub(super) p: usize,
    /// +1: the axis increases toward the terminal; −1 decreases; 0 fixed at 0.
    pub(super) dir: [f64; 2],
    pub(super) v0: [f64; 2],
    pub(super) clipped: [bool; 2],
    pub(super) radius: f64,
    /// Per axis: it may move, so it starts with zero acceleration over the
    /// ramp (`Params::ramp_steps` > 0): a hovering or cruising vehicle has
    /// none.
    pub(super) ramp_start: [bool; 2],
    /// The path docks with zero acceleration over the ramp.
    pub(super) ramp_dock: bool,
}

impl<'a> Setup<'a> {
    pub(super) fn new(
        vehicle: usize,
        problem: &'a Problem,
        params: &Params,
    ) -> Result<Self, SplineError> {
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
        let (dir, v0, clipped) = crate::hierarchy::spline::clip_velocity(problem.p0, problem.v0);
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
    pub(super) fn ramped(&self, k: usize, a: usize) -> bool {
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
    pub(super) fn knots_beside_rests(
        &self,
        extra: &[f64],
        windows: &[[Option<(f64, f64)>; 2]],
    ) -> Vec<f64> {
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
    pub(super) fn rest_windows(
        &self,
        spline: &Spline,
        genuine_only: bool,
    ) -> Vec<[Option<(f64, f64)>; 2]> {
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

    /// The solution for a spline, its objective evaluated on it exactly.
    pub(super) fn solution(&self, spline: Spline) -> Solution {
        let (p, tau) = (self.p, self.params.tau);
        let energy = spline.energy();
        let penalty: f64 = spline
            .knot_positions()
            .zip(&self.problem.waypoints[..=p])
            .map(|(q, w)| tau * ((q[0] - w[0]).powi(2) + (q[1] - w[1]).powi(2)))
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
            hold_compression: Default::default(),
        }
    }
}
