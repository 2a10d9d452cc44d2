//! The fast path against clarabel alone (the conic program with refinement)
//! and the closed forms against their definitions.

use super::energy::*;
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
fn transfer_value_is_transfer_to_the_bit() {
    // The line search compares values from `transfer_value` with F from
    // `transfer`: they must be the same numbers, on both branches, at the
    // boundary of the domain and outside it.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut branches = [0usize; 3];
    for i in 0..20_000 {
        let mut pick = |zero: bool| {
            if zero && rng.random_range(0..6) == 0 {
                0.0
            } else {
                rng.random_range(-0.1..2.0f64).max(0.0)
            }
        };
        let (delta, ua, ub) = (pick(true), pick(true), pick(true));
        let (delta, ua, ub) = if i % 97 == 0 {
            (-delta, ua, ub)
        } else {
            (delta, ua, ub)
        };
        let full = transfer(delta, ua, ub).map(|t| t.0);
        let value = transfer_value(delta, ua, ub);
        assert_eq!(
            value.map(f64::to_bits),
            full.map(f64::to_bits),
            "({delta}, {ua}, {ub})"
        );
        let branch = match full {
            None => 0,
            Some(_) if 3.0 * delta >= ua + ub - (ua * ub).sqrt() => 1,
            Some(_) => 2,
        };
        branches[branch] += 1;
    }
    assert!(branches.iter().all(|&n| n > 100), "{branches:?}");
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

/// The bench's staircase (benches/level1.rs `path`).
pub(super) fn bench_path(n: usize, seed: u64) -> Problem {
    let cells = crate::hierarchy::discrete::fleets::staircase(n, seed);
    Problem::at_rest(cells.iter().map(|c| c.centre()).collect())
}

/// Each moving axis of `problem` solved by [`solve_axis`] with `strategy`
/// (the per-axis set-up of [`solve`]): the knot states or `None`, and what
/// each cost.
type AxisRun = (Option<(Vec<f64>, Vec<f64>)>, Stats);
fn axis_runs(problem: &Problem, params: &Params, strategy: Strategy) -> Vec<AxisRun> {
    let w = &problem.waypoints;
    let (dir, v0, _) = crate::hierarchy::spline::clip_velocity(problem.p0, problem.v0);
    let radius = 0.5 - params.epsilon;
    let dock = params.end == EndCondition::Dock;
    let mut runs = Vec::new();
    for a in 0..2 {
        let d = dir[a];
        if d == 0.0 {
            continue;
        }
        let ramps = Ramps {
            start: params.ramp_steps,
            dock: if dock { params.ramp_steps } else { 0.0 },
        };
        let eta: Vec<f64> = w.iter().map(|c| d * c[a]).collect();
        let half: Option<Vec<f64>> = (dir[1 - a] == 0.0).then(|| {
            w.iter()
                .map(|c| (radius * radius - c[1 - a] * c[1 - a]).max(0.0).sqrt())
                .collect()
        });
        let mut stats = Stats::default();
        let solved = solve_axis(
            &AxisProblem {
                eta: &eta,
                y0: d * problem.p0[a],
                u0: d * v0[a],
                tau: params.tau,
                dock,
                half_width: half.as_deref(),
                ramps,
            },
            None,
            strategy,
            &mut stats,
        );
        runs.push((solved, stats));
    }
    runs
}

/// Totals of [`same_optimum`] over problems.
#[derive(Default, Debug)]
struct Agreement {
    factorisations: [usize; 2],
    certified: [usize; 2],
    /// Axes certified both ways; of those, agreeing to 1e-9 in every knot
    /// state.
    compared: usize,
    within_1e9: usize,
    /// The largest difference in a knot state, and that over the sum of
    /// the two solves' last Newton steps.
    max_diff: f64,
    max_diff_over_steps: f64,
}

/// The default strategy against the plain one on one problem: it certifies
/// wherever the plain one does, at the same knot states: to 1e-9
/// (relative to 1 + |state|), or where the certificate itself leaves more
/// (decrement below 1e-13·F: the last Newton step, declined, about the
/// distance to the optimum), within the two last steps together.
fn same_optimum(label: &str, problem: &Problem, params: &Params, acc: &mut Agreement) {
    let plain = axis_runs(problem, params, Strategy::PLAIN);
    let tuned = axis_runs(problem, params, Strategy::DEFAULT);
    for (a, (p, t)) in plain.iter().zip(&tuned).enumerate() {
        acc.factorisations[0] += p.1.factorisations;
        acc.factorisations[1] += t.1.factorisations;
        acc.certified[0] += usize::from(p.0.is_some());
        acc.certified[1] += usize::from(t.0.is_some());
        let Some((py, pu)) = &p.0 else { continue };
        let Some((ty, tu)) = &t.0 else {
            panic!("{label} axis {a}: the plain solve certifies, the default does not");
        };
        acc.compared += 1;
        let steps = p.1.last_step + t.1.last_step;
        let mut within = true;
        for k in 0..py.len() {
            for (what, x, z) in [("y", py[k], ty[k]), ("u", pu[k], tu[k])] {
                let diff = (x - z).abs();
                within &= diff <= 1e-9 * (1.0 + x.abs());
                acc.max_diff = acc.max_diff.max(diff);
                if steps > 0.0 {
                    acc.max_diff_over_steps = acc.max_diff_over_steps.max(diff / steps);
                }
                assert!(
                    diff <= 1e-9 * (1.0 + x.abs()) + 2.0 * steps,
                    "{label} axis {a}: {what}_{k} {x} (plain) vs {z} (default), last steps {steps:e}"
                );
            }
        }
        acc.within_1e9 += usize::from(within);
    }
}

#[test]
fn the_shortcuts_keep_the_optimum_and_the_coverage() {
    // The bench's staircases (benches/level1.rs), and 300 random
    // staircases with holds, τ from 5 to 5000, docked or free, with and
    // without ramps, from rest or moving: the default strategy certifies
    // wherever the plain one does, at the same knot states, and takes
    // fewer factorisations in all.
    use rand::{RngExt, SeedableRng};
    let base = Params {
        tau: 100.0,
        epsilon: 0.1,
        end: EndCondition::Dock,
        ramp_steps: 0.0,
    };
    for n in [10usize, 25, 50, 100, 1000] {
        let mut acc = Agreement::default();
        same_optimum(
            &format!("bench {n}"),
            &bench_path(n, n as u64),
            &base,
            &mut acc,
        );
        let [plain, tuned] = acc.factorisations;
        eprintln!("bench path {n} waypoints: {plain} factorisations plain, {tuned} default");
        assert!(tuned < plain && acc.certified == [2, 2], "{acc:?}");
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut acc = Agreement::default();
    let cases = 300;
    for case in 0..cases {
        let w = random_staircase(&mut rng, 1 + case as i32 % 12);
        let mut problem = Problem::at_rest(w.clone());
        if case % 3 == 1 {
            // Moving at t = 0 from inside the first cell.
            for a in 0..2 {
                problem.p0[a] = w[0][a] + rng.random_range(-0.15..0.15);
                problem.v0[a] = rng.random_range(-0.4..0.4);
            }
        }
        let params = Params {
            tau: [5.0, 50.0, 500.0, 5000.0][case % 4],
            epsilon: rng.random_range(0.0..0.2),
            end: if case % 5 == 4 {
                EndCondition::Free
            } else {
                EndCondition::Dock
            },
            ramp_steps: if case % 7 == 3 { 0.25 } else { 0.0 },
        };
        same_optimum(&format!("random case {case}"), &problem, &params, &mut acc);
    }
    eprintln!("{cases} random paths: {acc:?}");
    assert!(acc.factorisations[1] < acc.factorisations[0], "{acc:?}");
    assert!(
        acc.certified[1] >= acc.certified[0] && acc.certified[0] > cases,
        "{acc:?}"
    );
    assert!(acc.within_1e9 * 10 >= acc.compared * 9, "{acc:?}");
}
