//! The fleet at Level 1: separation constraints from the discrete plans,
//! every vehicle solved in parallel (rayon), then P1 checked on the result.
//! Pure; depends on [`super`] and [`crate::hierarchy::separation`].

use rayon::prelude::*;

use super::{Constraints, Params, Problem, Solution, SplineError, solve_with};
use crate::hierarchy::separation::{
    self, P1Report, P1Violation, Separation, p1_radius, separating_cuts,
};

/// Every vehicle's spline and the fleet's P1 report (which holds).
#[derive(Debug, Clone)]
pub struct FleetPlan {
    pub solutions: Vec<Solution>,
    pub p1: P1Report,
    /// Cutting-plane rounds used for separation.
    pub separation_rounds: usize,
    /// Separation cuts added, over all vehicles.
    pub cuts: usize,
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum FleetError {
    #[error(transparent)]
    Spline(#[from] SplineError),
    #[error("safety.rho_cells must be >= 0 and finite, got {0}")]
    BadRho(f64),
    #[error(
        "separation rho + 2 epsilon = {required} could not be met after {rounds} rounds: vehicles {i} and {j} \
         at t = {t:.4} steps are {distance:.4} cells apart"
    )]
    NotSeparated {
        required: f64,
        rounds: usize,
        i: usize,
        j: usize,
        t: f64,
        distance: f64,
    },
    #[error("vehicle {vehicle}: separation cuts made it infeasible: {source}")]
    CutInfeasible {
        vehicle: usize,
        #[source]
        source: SplineError,
    },
    #[error("the Level 1 plan fails P1: {}", .0.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("; "))]
    Unsafe(Vec<P1Violation>),
}

const MAX_SEPARATION_ROUNDS: usize = 40;

/// Plans every vehicle's spline (in parallel), enforces separation ρ + 2ε by
/// cutting planes (see [`crate::hierarchy::separation`]) and certifies P1.
/// `rho` in cells.
pub fn solve_fleet(
    problems: &[Problem],
    params: &Params,
    rho: f64,
) -> Result<FleetPlan, FleetError> {
    if !(rho >= 0.0 && rho.is_finite()) {
        return Err(FleetError::BadRho(rho));
    }
    let required = rho + 2.0 * params.epsilon;
    // A small margin so the re-solved pair clears the bound, not just touches it.
    let target = required + 1e-3 + 0.02 * required;
    let mut extra = vec![Constraints::default(); problems.len()];
    let mut solutions = solve_all(problems, params, &extra)?;
    let mut rounds = 0;
    let mut cuts = 0;
    // Each round's pairwise minima, computed once out to P1's radius: the
    // close pairs come from it, and the last round's is P1's.
    let within = p1_radius(params.epsilon, rho);
    let separation = loop {
        let splines: Vec<_> = solutions.iter().map(|s| &s.spline).collect();
        let separation = Separation::new(&splines, required, within);
        let close = separation.close_pairs();
        if close.is_empty() {
            break separation;
        }
        if rounds == MAX_SEPARATION_ROUNDS {
            let worst = close
                .iter()
                .min_by(|a, b| a.distance.total_cmp(&b.distance))
                .copied()
                .expect("non-empty");
            return Err(FleetError::NotSeparated {
                required,
                rounds,
                i: worst.i,
                j: worst.j,
                t: worst.t,
                distance: worst.distance,
            });
        }
        rounds += 1;
        let mut touched = vec![false; problems.len()];
        for m in close {
            let (ca, cb) = separating_cuts(splines[m.i], splines[m.j], m, target);
            extra[m.i].cuts.push(ca);
            extra[m.j].cuts.push(cb);
            touched[m.i] = true;
            touched[m.j] = true;
            cuts += 2;
        }
        let resolved: Vec<(usize, Solution)> = (0..problems.len())
            .into_par_iter()
            .filter(|&i| touched[i])
            .map(|i| {
                solve_with(i, &problems[i], params, &extra[i])
                    .map(|s| (i, compact(s)))
                    .map_err(|source| FleetError::CutInfeasible { vehicle: i, source })
            })
            .collect::<Result<_, _>>()?;
        for (i, s) in resolved {
            solutions[i] = s;
        }
    };
    let waypoints: Vec<&[[f64; 2]]> = problems.iter().map(|p| p.waypoints.as_slice()).collect();
    let splines: Vec<_> = solutions.iter().map(|s| &s.spline).collect();
    let p1 = separation::check_p1_with(&waypoints, &splines, params.epsilon, rho, &separation);
    if !p1.holds() {
        return Err(FleetError::Unsafe(p1.violations));
    }
    Ok(FleetPlan {
        solutions,
        p1,
        separation_rounds: rounds,
        cuts,
    })
}

/// Every vehicle solved in parallel, longest paths first so that the last
/// ones to finish on each core are short (a 300-step path solved last would
/// leave the other core idle); the error reported is the lowest vehicle's.
fn solve_all(
    problems: &[Problem],
    params: &Params,
    extra: &[Constraints],
) -> Result<Vec<Solution>, SplineError> {
    let mut order: Vec<usize> = (0..problems.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(problems[i].waypoints.len()));
    let mut solved: Vec<(usize, Result<Solution, SplineError>)> = order
        .par_iter()
        .with_max_len(1)
        .map(|&i| (i, solve_with(i, &problems[i], params, &extra[i])))
        .collect();
    solved.sort_by_key(|(i, _)| *i);
    solved.into_iter().map(|(_, r)| r.map(compact)).collect()
}

/// The solution with its pieces' spare capacity freed: the solver reserves
/// room for two pieces per step, and the fleet holds every path until its
/// plan is written (at 10,000 vehicles, gigabytes).
fn compact(mut s: Solution) -> Solution {
    s.spline.pieces.shrink_to_fit();
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::separation::min_separation;
    use crate::hierarchy::spline::{EndCondition, solve};

    fn at_centre(w: Vec<[f64; 2]>) -> Problem {
        Problem::at_rest(w)
    }

    /// A valid discrete plan (distinct cells at every step) with a corner
    /// crossing (A, B), two followers (C into F's cell, D into E's) and three
    /// vehicles docking at the same step from adjacent sides (B, E, F).
    fn corner_fleet() -> Vec<Problem> {
        vec![
            at_centre(vec![[2.0, 1.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]),
            at_centre(vec![[1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]),
            at_centre(vec![[-2.0, 1.0], [-1.0, 1.0], [-1.0, 0.0], [0.0, 0.0]]),
            at_centre(vec![[-1.0, -2.0], [-1.0, -1.0], [0.0, -1.0], [0.0, 0.0]]),
            at_centre(vec![[0.0, -2.0], [0.0, -1.0], [0.0, 0.0]]),
            at_centre(vec![[-1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]),
        ]
    }

    #[test]
    fn fleet_meets_rho_plus_two_epsilon() {
        let params = Params {
            tau: 100.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        let rho = 0.3;
        let plan = solve_fleet(&corner_fleet(), &params, rho).expect("plans");
        eprintln!("rounds {} cuts {}", plan.separation_rounds, plan.cuts);
        let m = plan.p1.min_separation.expect("pairs come near");
        assert!(m.distance >= rho + 2.0 * params.epsilon, "{m:?}");
    }

    #[test]
    fn cuts_raise_the_separation_above_the_smooth_splines() {
        // The independent splines (no separation constraints) are smoother
        // but closer: the constraints are doing real work.
        let params = Params {
            tau: 10.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        let fleet = corner_fleet();
        let free: Vec<_> = fleet
            .iter()
            .enumerate()
            .map(|(i, p)| solve(i, p, &params).unwrap().spline)
            .collect();
        let refs: Vec<_> = free.iter().collect();
        let loose = min_separation(&refs, 5.0).unwrap();
        let required = loose.distance + 0.05;
        eprintln!("independent splines: {loose:?}");
        let plan = solve_fleet(&fleet, &params, required - 0.2).expect("plans");
        let tight = plan.p1.min_separation.unwrap();
        eprintln!(
            "with cuts: {tight:?}, {} rounds, {} cuts",
            plan.separation_rounds, plan.cuts
        );
        assert!(plan.cuts > 0);
        assert!(tight.distance >= required, "{tight:?} vs {loose:?}");
    }

    #[test]
    fn infeasible_start_is_a_typed_error() {
        // Starts beyond the far side of the next cell's disc: cannot go back.
        let p = Problem {
            waypoints: vec![[-1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]],
            p0: [-0.55, 0.0],
            v0: [0.0, 0.0],
        };
        let params = Params {
            tau: 100.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        match solve_fleet(&[p], &params, 0.2) {
            Err(FleetError::Spline(SplineError::Infeasible { vehicle: 0, .. })) => {}
            other => panic!("{other:?}"),
        }
    }
}
