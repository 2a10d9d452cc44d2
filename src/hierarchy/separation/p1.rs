//! The predicate P1 on any set of Level 1 paths (Def. 2.4): terminal
//! approach, monotonicity and the certified pairwise separation. Pure;
//! depends on [`super`] and [`crate::hierarchy::spline`].

use rayon::prelude::*;

use super::{PairMin, Separation};
use crate::hierarchy::spline::Spline;

/// A failure of P1 (Def. 2.4).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum P1Violation {
    #[error(
        "vehicle {vehicle}: at step {k} it is at {at:?}, not inside the disc of radius {radius} around {cell:?}"
    )]
    Passage {
        vehicle: usize,
        k: usize,
        at: [f64; 2],
        cell: [f64; 2],
        radius: f64,
    },
    #[error(
        "vehicle {vehicle}: axis {axis} moves away from the terminal at t = {t} (velocity {velocity})"
    )]
    NotMonotone {
        vehicle: usize,
        axis: usize,
        t: f64,
        velocity: f64,
    },
    #[error("vehicle {vehicle}: the path has {pieces_end} steps but {steps} waypoint steps")]
    Length {
        vehicle: usize,
        pieces_end: f64,
        steps: usize,
    },
    #[error(
        "vehicles {i} and {j} come within {distance:.4} cells at t = {t:.4} steps; ρ + 2ε = {required}"
    )]
    TooClose {
        i: usize,
        j: usize,
        t: f64,
        distance: f64,
        required: f64,
    },
}

/// The result of checking P1 on a fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct P1Report {
    pub violations: Vec<P1Violation>,
    pub min_separation: Option<PairMin>,
}

impl P1Report {
    pub fn holds(&self) -> bool {
        self.violations.is_empty()
    }
}

/// Numerical slack of the checks, in cells and cells/step: the convex solver
/// meets its constraints to ~1e-8.
pub const CHECK_TOL: f64 = 1e-7;

/// P1 on any set of paths, however they were made: terminal approach at the
/// integer times (inside the cell ξ_k, within 1/2 − ε of its centre for
/// k ≥ 1; knot 0 is the measured start, within its cell), each axis monotone
/// toward the terminal for all t (exact minimum velocity per piece), and
/// pairwise separation > ρ + 2ε while both are outside the terminal cell.
pub fn check_p1(
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    epsilon: f64,
    rho: f64,
) -> P1Report {
    let separation = Separation::new(splines, 0.0, p1_radius(epsilon, rho));
    check_p1_with(waypoints, splines, epsilon, rho, &separation)
}

/// How far P1 looks for the closest pair (cells): beyond ρ + 2ε, so the
/// report names the closest pair even when it is safe.
pub fn p1_radius(epsilon: f64, rho: f64) -> f64 {
    (rho + 2.0 * epsilon).max(1.0) + 1.0
}

/// [`check_p1`] with the pairwise separation already computed (by
/// [`Separation::new`] on the same splines, within at least
/// [`p1_radius`]), as the fleet solve has it from its last round.
pub fn check_p1_with(
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    epsilon: f64,
    rho: f64,
    separation: &Separation,
) -> P1Report {
    assert!(
        separation.within() >= p1_radius(epsilon, rho),
        "P1 needs the separation within {}, got {}",
        p1_radius(epsilon, rho),
        separation.within()
    );
    // Per vehicle in parallel; the violations in vehicle order.
    let mut violations: Vec<P1Violation> = waypoints
        .par_iter()
        .zip(splines)
        .enumerate()
        .flat_map_iter(|(v, (w, s))| vehicle_violations(v, w, s, epsilon))
        .collect();
    let required = rho + 2.0 * epsilon;
    let min_separation = separation.min();
    if let Some(m) = min_separation
        && m.distance < required
    {
        violations.push(P1Violation::TooClose {
            i: m.i,
            j: m.j,
            t: m.t,
            distance: m.distance,
            required,
        });
    }
    P1Report {
        violations,
        min_separation,
    }
}

/// P1's per-vehicle conditions on vehicle `v`'s path `s` (all but
/// separation): its length, the terminal approach at the knots, monotonicity.
fn vehicle_violations(v: usize, w: &[[f64; 2]], s: &Spline, epsilon: f64) -> Vec<P1Violation> {
    let mut violations = Vec::new();
    let steps = w.len().saturating_sub(1);
    if (s.end_time() - steps as f64).abs() > 1e-9 || s.start_time() != 0.0 {
        violations.push(P1Violation::Length {
            vehicle: v,
            pieces_end: s.end_time(),
            steps,
        });
        return violations;
    }
    for ((k, cell), at) in w.iter().enumerate().zip(s.knot_positions()) {
        let (ok, radius) = if k == 0 {
            let off = (at[0] - cell[0]).abs().max((at[1] - cell[1]).abs());
            (off <= 0.5 + CHECK_TOL, 0.5)
        } else {
            let r = 0.5 - epsilon;
            ((at[0] - cell[0]).hypot(at[1] - cell[1]) <= r + CHECK_TOL, r)
        };
        if !ok {
            violations.push(P1Violation::Passage {
                vehicle: v,
                k,
                at,
                cell: *cell,
                radius,
            });
        }
    }
    let start = s.position(0.0);
    for (axis, &at_start) in start.iter().enumerate() {
        let d = if at_start.abs() < 1e-12 {
            0.0
        } else {
            -at_start.signum()
        };
        for piece in &s.pieces {
            let (t, vmin) = if d == 0.0 {
                let (t1, lo) = piece.min_velocity(axis);
                let neg = piece.negated();
                let (t2, hi) = neg.min_velocity(axis);
                if lo < hi { (t1, lo) } else { (t2, hi) }
            } else if d > 0.0 {
                piece.min_velocity(axis)
            } else {
                let neg = piece.negated();
                neg.min_velocity(axis)
            };
            if vmin < -CHECK_TOL {
                violations.push(P1Violation::NotMonotone {
                    vehicle: v,
                    axis,
                    t,
                    velocity: vmin,
                });
                break;
            }
        }
    }
    violations
}
