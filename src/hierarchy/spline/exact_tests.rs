//! The solver against an independent computation of the continuous optimum.
//!
//! Independent method: the least objective with the states at the integer
//! knots fixed is Σ_k E*(interval k) + penalty, with E* DESIGN.md's closed
//! form (an interval's least-energy monotone transfer). That function is
//! convex in the knot states; it is minimised here by a projected Newton
//! method with finite-difference derivatives and box constraints — no conic
//! solver, no Hermite pieces, no refinement knots.

use super::*;

/// One axis, moving in +x: waypoints ξ_0..ξ_p, x(0) = ξ_0-ish given.
struct OneAxis {
    xi: Vec<f64>,
    x0: f64,
    v0: f64,
    tau: f64,
    radius: f64,
    end: EndCondition,
}

impl OneAxis {
    /// The free variables: x_1..x_{p-1}, v_1..v_{p-1} (dock) or up to p (free).
    fn n_knots(&self) -> usize {
        let p = self.xi.len() - 1;
        match self.end {
            EndCondition::Dock => p - 1,
            EndCondition::Free => p,
        }
    }

    fn unpack(&self, z: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let p = self.xi.len() - 1;
        let nk = self.n_knots();
        let mut x = vec![self.x0];
        let mut v = vec![self.v0];
        x.extend_from_slice(&z[..nk]);
        v.extend_from_slice(&z[nk..]);
        if self.end == EndCondition::Dock {
            x.push(0.0);
            v.push(0.0);
        }
        assert_eq!(x.len(), p + 1);
        (x, v)
    }

    fn f(&self, z: &[f64]) -> f64 {
        let (x, v) = self.unpack(z);
        let mut total = 0.0;
        for k in 0..x.len() - 1 {
            total += monotone_transfer_energy(x[k + 1] - x[k], 1.0, v[k], v[k + 1]);
        }
        for (k, (&xk, &xik)) in x.iter().zip(&self.xi).enumerate() {
            let _ = k;
            total += self.tau * (xk - xik) * (xk - xik);
        }
        total
    }

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let nk = self.n_knots();
        let mut lo = Vec::new();
        let mut hi = Vec::new();
        for k in 1..=nk {
            lo.push(self.xi[k] - self.radius);
            hi.push((self.xi[k] + self.radius).min(0.0));
        }
        for _ in 0..nk {
            lo.push(0.0);
            hi.push(f64::INFINITY);
        }
        (lo, hi)
    }

    fn grad(&self, z: &[f64], lo: &[f64]) -> Vec<f64> {
        let h = 1e-7;
        let f0 = self.f(z);
        (0..z.len())
            .map(|i| {
                let mut zp = z.to_vec();
                zp[i] += h;
                let mut zm = z.to_vec();
                zm[i] -= h;
                let fp = self.f(&zp);
                let fm = if zm[i] >= lo[i] {
                    self.f(&zm)
                } else {
                    f64::INFINITY
                };
                match (fp.is_finite(), fm.is_finite()) {
                    (true, true) => (fp - fm) / (2.0 * h),
                    (true, false) => (fp - f0) / h,
                    (false, true) => (f0 - fm) / h,
                    _ => 0.0,
                }
            })
            .collect()
    }

    /// Projected Newton on the box; returns the minimum value.
    fn minimise(&self, start: Vec<f64>) -> f64 {
        let (lo, hi) = self.bounds();
        let proj = |z: &[f64]| -> Vec<f64> {
            z.iter()
                .enumerate()
                .map(|(i, &zi)| zi.clamp(lo[i], hi[i]))
                .collect()
        };
        let mut z = proj(&start);
        let mut fz = self.f(&z);
        assert!(fz.is_finite(), "start must be feasible");
        let n = z.len();
        for _ in 0..500 {
            let g = self.grad(&z, &lo);
            let free: Vec<usize> = (0..n)
                .filter(|&i| {
                    !((z[i] <= lo[i] + 1e-12 && g[i] > 0.0)
                        || (z[i] >= hi[i] - 1e-12 && g[i] < 0.0))
                })
                .collect();
            let pg = free.iter().map(|&i| g[i].abs()).fold(0.0, f64::max);
            if pg < 1e-9 {
                break;
            }
            // Hessian on the free variables by differences of the gradient.
            let h2 = 1e-5;
            let nf = free.len();
            let mut hess = nalgebra::DMatrix::<f64>::zeros(nf, nf);
            for (c, &j) in free.iter().enumerate() {
                let mut zp = z.clone();
                zp[j] += h2;
                let mut zm = z.clone();
                zm[j] = (zm[j] - h2).max(lo[j]);
                let (gp, gm) = (self.grad(&zp, &lo), self.grad(&zm, &lo));
                for (r, &i) in free.iter().enumerate() {
                    hess[(r, c)] = (gp[i] - gm[i]) / (zp[j] - zm[j]);
                }
            }
            let hess = (&hess + hess.transpose()) * 0.5;
            let gf = nalgebra::DVector::from_iterator(nf, free.iter().map(|&i| g[i]));
            let mut lambda = 0.0;
            let step = loop {
                if !hess.iter().all(|x| x.is_finite()) || lambda > 1e30 {
                    // Differences across the domain's edge: a gradient step.
                    break -&gf;
                }
                let m = &hess + nalgebra::DMatrix::identity(nf, nf) * lambda;
                if let Some(ch) = m.cholesky() {
                    break ch.solve(&(-&gf));
                }
                lambda = if lambda == 0.0 { 1e-8 } else { lambda * 10.0 };
            };
            let mut alpha = 1.0;
            let mut improved = false;
            for _ in 0..60 {
                let mut trial = z.clone();
                for (r, &i) in free.iter().enumerate() {
                    trial[i] += alpha * step[r];
                }
                let trial = proj(&trial);
                let ft = self.f(&trial);
                let decrease: f64 = (0..n).map(|i| g[i] * (trial[i] - z[i])).sum();
                if ft.is_finite() && ft <= fz + 1e-4 * decrease.min(0.0) && ft <= fz {
                    improved = ft < fz;
                    z = trial;
                    fz = ft;
                    break;
                }
                alpha *= 0.5;
            }
            if !improved {
                // Newton stalled (kink or rounding): a projected gradient step.
                let mut a = 1e-2;
                let mut moved = false;
                for _ in 0..60 {
                    let trial: Vec<f64> =
                        proj(&(0..n).map(|i| z[i] - a * g[i]).collect::<Vec<_>>());
                    let ft = self.f(&trial);
                    if ft.is_finite() && ft < fz {
                        z = trial;
                        fz = ft;
                        moved = true;
                        break;
                    }
                    a *= 0.5;
                }
                if !moved {
                    break;
                }
            }
        }
        fz
    }

    /// A feasible start: the waypoints themselves, nudged to be increasing,
    /// with unit speeds where moving.
    fn start(&self) -> Vec<f64> {
        let nk = self.n_knots();
        let (lo, hi) = self.bounds();
        let mut z = Vec::new();
        let mut last = self.x0;
        for k in 1..=nk {
            let want = (self.xi[k] - 0.2 * self.radius).max(last + 0.01 * self.radius);
            last = want.clamp(lo[k - 1], hi[k - 1]);
            z.push(last);
        }
        z.extend(std::iter::repeat_n(0.3, nk));
        z
    }

    fn via(
        &self,
        f: fn(usize, &Problem, &Params, &Constraints) -> Result<Solution, SplineError>,
    ) -> Solution {
        let problem = Problem {
            waypoints: self.xi.iter().map(|&x| [x, 0.0]).collect(),
            p0: [self.x0, 0.0],
            v0: [self.v0, 0.0],
        };
        let params = Params {
            tau: self.tau,
            epsilon: 0.5 - self.radius,
            end: self.end,
            ramp_steps: 0.0,
        };
        f(0, &problem, &params, &Constraints::default()).expect("solvable")
    }
}

fn paper(tau: f64, end: EndCondition) -> OneAxis {
    OneAxis {
        xi: vec![-5.0, -4.0, -4.0, -3.0, -2.0, -2.0, -1.0, 0.0],
        x0: -5.0,
        v0: 0.0,
        tau,
        radius: 0.5,
        end,
    }
}

fn assert_matches(case: &OneAxis, label: &str, tol: f64) -> (f64, f64, f64) {
    assert_matches_via(case, label, tol, solve_with)
}

fn assert_matches_via(
    case: &OneAxis,
    label: &str,
    tol: f64,
    f: fn(usize, &Problem, &Params, &Constraints) -> Result<Solution, SplineError>,
) -> (f64, f64, f64) {
    let sol = case.via(f);
    // The independent minimisation from its own start and, because its
    // Newton steps can stall on the corners of F's domain (rests across
    // several knots), also from the solver's integer-knot states: F there is
    // the closed form's, not the solver's, so a suboptimal solver result
    // would be improved on, and the best of the two is the reference.
    let from_solver: Vec<f64> = {
        let ks = sol.knot_states();
        let nk = case.n_knots();
        let xs = ks[1..=nk].iter().map(|s| s.1[0]);
        let vs = ks[1..=nk].iter().map(|s| s.2[0].max(0.0));
        xs.chain(vs).collect()
    };
    let indep = case.minimise(case.start()).min(case.minimise(from_solver));
    let rel = (sol.objective - indep).abs() / indep.max(1e-12);
    eprintln!(
        "{label}: solver {:.9} ({:?}, one cubic per interval {:.9}, {} refinements, {:?}), independent {:.9}, rel diff {:.2e}",
        sol.objective,
        sol.method,
        sol.objective_one_cubic,
        sol.refinements,
        sol.refinement_status,
        indep,
        rel
    );
    assert!(
        sol.objective >= indep * (1.0 - 1e-9) && rel <= tol,
        "{label}: solver {} vs independent {} (rel {rel:e})",
        sol.objective,
        indep
    );
    // The path really is monotone: the exact minimum velocity of every piece.
    for piece in &sol.spline.pieces {
        let (t, v) = piece.min_velocity(0);
        assert!(v >= -1e-7, "{label}: velocity {v} at t = {t}");
    }
    (sol.objective, sol.objective_one_cubic, indep)
}

type Via = fn(usize, &Problem, &Params, &Constraints) -> Result<Solution, SplineError>;

/// The default path (certified fast path, clarabel fallback) and clarabel alone.
const METHODS: [(&str, Via); 2] = [("default", solve_with), ("conic", solve_conic)];

/// The bound: within 1e-6 relative of the continuous optimum.
const REL_TOL: f64 = 1e-6;

#[test]
fn paper_case_dock_matches_the_independent_optimum() {
    for tau in [10.0, 100.0, 1000.0] {
        for (how, f) in METHODS {
            assert_matches_via(
                &paper(tau, EndCondition::Dock),
                &format!("paper dock tau={tau} {how}"),
                REL_TOL,
                f,
            );
        }
    }
}

#[test]
fn paper_case_free_matches_the_independent_optimum() {
    for tau in [10.0, 100.0, 1000.0] {
        for (how, f) in METHODS {
            assert_matches_via(
                &paper(tau, EndCondition::Free),
                &format!("paper free tau={tau} {how}"),
                REL_TOL,
                f,
            );
        }
    }
}

/// Random one-axis cases (seed 7): holds anywhere, consecutive and at the
/// end included. `cases` picks which of the sequence are checked.
fn random_cases(cases: std::ops::Range<usize>, via: Via) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case_no in 0..cases.end {
        let p = rng.random_range(3..9usize);
        // A monotone cell path to 0 with some holds: p steps, d moves.
        let d = rng.random_range(p.div_ceil(2)..=p);
        let mut moves = vec![true; d];
        moves.extend(vec![false; p - d]);
        // Shuffle: holds anywhere, consecutive and at the end included.
        for i in (1..moves.len()).rev() {
            let j = rng.random_range(0..=i);
            moves.swap(i, j);
        }
        let mut xi = vec![-(d as f64)];
        for &m in &moves {
            let last = *xi.last().unwrap();
            xi.push(if m { last + 1.0 } else { last });
        }
        let case = OneAxis {
            x0: xi[0] + rng.random_range(-0.3..0.3),
            v0: rng.random_range(0.0..1.5),
            tau: [5.0, 50.0, 500.0][case_no % 3],
            radius: 0.5 - rng.random_range(0.0..0.2),
            end: if case_no % 4 == 3 {
                EndCondition::Free
            } else {
                EndCondition::Dock
            },
            xi,
        };
        if case_no < cases.start {
            continue;
        }
        assert_matches_via(
            &case,
            &format!("random case {case_no} {:?}", case.xi),
            REL_TOL,
            via,
        );
    }
}

#[test]
fn random_paths_match_the_independent_optimum() {
    // Cases 12, 22, 31 and 50 have a rest next to the start or a velocity to
    // release at the edge of a rest; clarabel's refinement alone stalls
    // above the optimum on them (1.2e-5 to 1.6e-2), the default path
    // certifies them.
    random_cases(0..60, solve_with);
}

/// Clarabel alone, on the cases of the same sequence where its refinement
/// used to stall above the optimum the default path certifies: 12 rests
/// across an integer knot next to the start (it stopped on a numerical
/// failure 1.2e-5 above), 22 rests through a whole interval (a corner of
/// F's domain where the rounds settled 1.5e-2 above), 31 and 50 release a
/// velocity at the edge of a rest.
#[test]
fn clarabel_alone_reaches_the_optimum_where_it_used_to_stall() {
    for case in [12, 22, 31, 50] {
        random_cases(case..case + 1, solve_conic);
    }
}

#[test]
fn large_initial_speed_is_feasible_with_a_rest_inside_the_first_interval() {
    // One cubic per interval cannot stop from 3 cells/step within the cell.
    let case = OneAxis {
        xi: vec![-3.0, -3.0, -2.0, -1.0, 0.0],
        x0: -3.0,
        v0: 3.0,
        tau: 100.0,
        radius: 0.5,
        end: EndCondition::Dock,
    };
    assert_matches(&case, "large initial speed", REL_TOL);
}

#[test]
fn single_interval_matches_the_closed_form() {
    // Two waypoints with a tight disc: the knot states are (almost) fixed, so
    // the optimum is the closed form itself.
    for va in [2.0, 1.0, 0.0, 3.0, 6.0] {
        let problem = Problem {
            waypoints: vec![[-1.0, 0.0], [0.0, 0.0]],
            p0: [-0.7, 0.0],
            v0: [va, 0.0],
        };
        let params = Params {
            tau: 1.0,
            epsilon: 0.0,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        };
        let sol = solve(0, &problem, &params).unwrap();
        let want = monotone_transfer_energy(0.7, 1.0, va, 0.0);
        assert!(
            (sol.energy - want).abs() <= 1e-6 * want.max(1e-9),
            "va={va}: {} vs {want}",
            sol.energy
        );
    }
}
