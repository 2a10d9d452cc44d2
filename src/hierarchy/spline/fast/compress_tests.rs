//! The compressed solve of long holds against the uncompressed one, the
//! uncompressed certificate on the expanded point, the fallback, and the
//! rebuild's one piece per rested run.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::axis::{Axis, Ramps};
use super::compress::{Compressed, KEEP};
use super::*;

/// One axis's waypoints toward 0: runs of unit moves and holds, some long;
/// `start`/`before_dock` force a long hold there.
fn held_axis(rng: &mut ChaCha8Rng, start: bool, before_dock: bool) -> Vec<f64> {
    let mut steps: Vec<f64> = Vec::new(); // 0: hold, 1: move
    let long = |rng: &mut ChaCha8Rng| rng.random_range(2 * KEEP + 3..200);
    if start {
        steps.extend(std::iter::repeat_n(0.0, long(rng)));
    }
    for _ in 0..rng.random_range(1..5) {
        steps.extend(std::iter::repeat_n(1.0, rng.random_range(1..6)));
        let hold = match rng.random_range(0..3) {
            0 => long(rng),
            1 => rng.random_range(0..2 * KEEP + 3),
            _ => 0,
        };
        steps.extend(std::iter::repeat_n(0.0, hold));
    }
    steps.push(1.0);
    if before_dock {
        let n = long(rng);
        let last = steps.pop().expect("a move");
        steps.extend(std::iter::repeat_n(0.0, n));
        steps.push(last);
    }
    let moves: f64 = steps.iter().sum();
    let mut eta = vec![-moves];
    for s in steps {
        eta.push(eta.last().expect("a knot") + s);
    }
    eta
}

/// The uncompressed certificate at (y, u), on the face the point lies on:
/// Newton converges there without moving and every multiplier is right.
#[allow(clippy::too_many_arguments)]
fn certifies_uncompressed(
    eta: &[f64],
    tau: f64,
    dock: bool,
    half: Option<&[f64]>,
    ramps: Ramps,
    y: &[f64],
    u: &[f64],
) -> bool {
    let p = eta.len() - 1;
    let (lo, hi) = knot_bounds(eta, dock, half);
    let fix_u: Vec<bool> = (0..=p)
        .map(|k| k == 0 || (dock && k == p) || u[k] == 0.0)
        .collect();
    let rest: Vec<bool> = (0..p)
        .map(|k| y[k + 1] == y[k] && u[k] == 0.0 && u[k + 1] == 0.0)
        .collect();
    let at_bound: Vec<i8> = (0..=p)
        .map(|k| match k {
            0 => 0,
            _ if y[k] >= hi[k] => 1,
            _ if y[k] <= lo[k] => -1,
            _ => 0,
        })
        .collect();
    let mut axis = Axis {
        eta,
        tau,
        dock,
        y: y.to_vec(),
        u: u.to_vec(),
        fix_u,
        rest,
        lo,
        hi,
        at_bound,
        corners: Vec::new(),
        ramps,
        converged_at: None,
        unchecked: false,
        strategy: Strategy::PLAIN,
        withheld: Vec::new(),
        stats: Stats::default(),
        compressed: None,
    };
    // The plain strategy: the decrement always checked, nothing withheld.
    if axis.newton(false) != Some(true) {
        return false;
    }
    let moved =
        (0..=p).any(|k| (axis.y[k] - y[k]).abs() > 1e-12 || (axis.u[k] - u[k]).abs() > 1e-12);
    !moved && axis.certify_or_release(true, true) == Some(true)
}

#[derive(Debug, PartialEq)]
enum Outcome {
    Compressed,
    FellBack,
    Uncertified,
    OnlyFull,
    OnlyCompressed,
}

/// Solves the axis compressed and uncompressed: the same certificate, the
/// same point to 1e-9, which the uncompressed certificate accepts.
#[allow(clippy::too_many_arguments)]
fn compare(
    label: &str,
    eta: &[f64],
    y0: f64,
    u0: f64,
    tau: f64,
    dock: bool,
    half: Option<&[f64]>,
    ramps: Ramps,
) -> Outcome {
    let c = Compressed::of(eta, half, u0, KEEP).expect("a long hold");
    assert!(c.eta.len() < eta.len(), "{label}");
    let axis = AxisProblem {
        eta,
        y0,
        u0,
        tau,
        dock,
        half_width: half,
        ramps,
    };
    let small = solve_axis(
        &AxisProblem {
            eta: &c.eta,
            half_width: c.half.as_deref(),
            ..axis
        },
        Some(&c),
        Strategy::DEFAULT,
        &mut Stats::default(),
    );
    let full = solve_axis(&axis, None, Strategy::DEFAULT, &mut Stats::default());
    let wrapped = solve_axis_compressed(&axis, &mut HoldCompression::default());
    if c.broken.get() {
        assert_eq!(
            wrapped, full,
            "{label}: the fallback is the uncompressed solve"
        );
        return Outcome::FellBack;
    }
    let Some((ys, us)) = small else {
        assert!(wrapped.is_none(), "{label}");
        return if full.is_some() {
            Outcome::OnlyFull
        } else {
            Outcome::Uncertified
        };
    };
    let (ye, ue) = c.expand(&ys, &us);
    assert_eq!(wrapped, Some((ye.clone(), ue.clone())), "{label}");
    assert_eq!(ye.len(), eta.len(), "{label}");
    assert!(
        certifies_uncompressed(eta, tau, dock, half, ramps, &ye, &ue),
        "{label}: the uncompressed certificate rejects the expanded point"
    );
    // The uncompressed active-set path may fail to settle where the
    // compressed one does (clarabel then decides): the point is certified.
    let Some((yf, uf)) = full else {
        return Outcome::OnlyCompressed;
    };
    // Both are certified to a Newton decrement of 1e-13·F, not to the
    // bit: at τ = 1 the flat directions leave them up to ~1e-8 apart.
    let tol = if tau >= 10.0 { 1e-9 } else { 1e-7 };
    for k in 0..eta.len() {
        assert!(
            (ye[k] - yf[k]).abs() <= tol && (ue[k] - uf[k]).abs() <= tol,
            "{label}: knot {k}: compressed ({}, {}) vs ({}, {})",
            ye[k],
            ue[k],
            yf[k],
            uf[k]
        );
    }
    Outcome::Compressed
}

#[test]
fn compressed_holds_solve_to_the_uncompressed_optimum() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut outcomes = [0usize; 5];
    for case in 0..160 {
        let (start, before_dock) = (case % 4 == 1, case % 4 == 2);
        let mut eta = held_axis(&mut rng, start, before_dock);
        if case % 4 == 3 {
            // Long holds everywhere.
            eta = held_axis(&mut rng, true, true);
        }
        if Compressed::of(&eta, None, 0.0, KEEP).is_none() {
            continue;
        }
        let dock = case % 5 != 4;
        let y0 = eta[0]
            + if case % 3 == 0 {
                rng.random_range(-0.3..0.3)
            } else {
                0.0
            };
        let u0 = if case % 2 == 0 {
            0.0
        } else {
            rng.random_range(0.0..1.2)
        };
        let tau = [100.0, 10.0, 1.0][case % 3];
        // One moving axis: its knot discs are bounds (the other axis at 0).
        let half: Option<Vec<f64>> = (case % 6 < 2).then(|| vec![0.4; eta.len()]);
        let ramps = Ramps {
            start: if case % 7 == 0 { 0.3 } else { 0.0 },
            dock: if dock && case % 7 == 0 { 0.3 } else { 0.0 },
        };
        let label = format!(
            "case {case} (p {}, u0 {u0:.2}, tau {tau}, dock {dock})",
            eta.len() - 1
        );
        let o = compare(&label, &eta, y0, u0, tau, dock, half.as_deref(), ramps);
        outcomes[o as usize] += 1;
    }
    // [both certified, fell back, neither, only uncompressed, only compressed]
    eprintln!("outcomes {outcomes:?}");
    // Most certify compressed and agree; compression loses no certificate.
    assert!(outcomes[0] >= 100, "{outcomes:?}");
    assert_eq!(outcomes[3], 0, "{outcomes:?}");
}

#[test]
fn a_hold_the_optimum_leaves_early_falls_back_and_certifies() {
    // A weak pull to the waypoints (τ = 1e-3): the optimum starts moving
    // long before a 200-step hold ends, far past the kept knots, so the
    // certificate wants a locked rest released.
    let mut eta = vec![-6.0; 201];
    eta.extend([-5.0, -4.0, -3.0, -2.0, -1.0, 0.0]);
    let c = Compressed::of(&eta, None, 0.0, KEEP).expect("a long hold");
    let small = solve_axis(
        &AxisProblem {
            eta: &c.eta,
            y0: -6.0,
            u0: 0.0,
            tau: 1e-3,
            dock: true,
            half_width: None,
            ramps: Ramps::default(),
        },
        Some(&c),
        Strategy::DEFAULT,
        &mut Stats::default(),
    );
    assert!(
        small.is_none() && c.broken.get(),
        "the compressed face must break"
    );
    let mut used = HoldCompression::default();
    let (y, u) = solve_axis_compressed(
        &AxisProblem {
            eta: &eta,
            y0: -6.0,
            u0: 0.0,
            tau: 1e-3,
            dock: true,
            half_width: None,
            ramps: Ramps::default(),
        },
        &mut used,
    )
    .expect("the uncompressed solve certifies");
    assert_eq!(
        used,
        HoldCompression {
            axes: 1,
            fell_back: 1
        }
    );
    // It moves inside what was the middle of the hold (knots 9..=191).
    assert!(y[185] > -6.0 + 1e-3, "{}", y[185]);
    assert!(certifies_uncompressed(
        &eta,
        1e-3,
        true,
        None,
        Ramps::default(),
        &y,
        &u
    ));
}

#[test]
fn compression_keeps_the_ends_of_long_holds_only() {
    // A hold of 2W + 2 intervals (kept whole) and one of 2W + 50.
    let n_short = 2 * KEEP + 2;
    let n_long = 2 * KEEP + 50;
    let mut eta = vec![-3.0; n_short + 1];
    eta.extend([-2.0; 1]);
    eta.extend(vec![-1.0; n_long + 1]);
    eta.push(0.0);
    let p = eta.len() - 1;
    let c = Compressed::of(&eta, None, 0.0, KEEP).expect("the long hold");
    // The long hold's middle n_long − 2W − 1 knots become one.
    assert_eq!(c.eta.len(), p + 1 - (n_long - 2 * KEEP - 2));
    assert_eq!(c.count.iter().sum::<f64>() as usize, p + 1);
    assert_eq!(c.locked.iter().filter(|&&l| l).count(), 2);
    let m = c.count.iter().position(|&n| n > 1.0).expect("an M");
    assert_eq!(c.count[m] as usize, n_long - 2 * KEEP - 1);
    assert!(c.locked[m - 1] && c.locked[m]);
    // Its kept ends: W knots after the hold's first, W before its last.
    assert_eq!(m, n_short + 2 + KEEP + 1);
    // A start at speed: interval 0 is not a hold.
    assert!(Compressed::of(&[-1.0; 2 * KEEP + 4], None, 0.5, KEEP).is_none());
    assert!(Compressed::of(&[-1.0; 2 * KEEP + 4], None, 0.0, KEEP).is_some());
    // Knot bounds that differ along the hold break it.
    let mut half = vec![0.4; eta.len()];
    half[n_short + 2 + n_long / 2] = 0.3;
    let c2 = Compressed::of(&eta, Some(&half), 0.0, KEEP);
    assert!(c2.is_none_or(|c2| c2.eta.len() > c.eta.len()));
}

/// A 2-D path of cells: (axis, cells) moves and holds.
fn cells(start: [f64; 2], legs: &[(usize, usize)]) -> Vec<[f64; 2]> {
    let mut w = vec![start];
    for &(axis, n) in legs {
        for _ in 0..n {
            let mut c = *w.last().expect("a cell");
            if axis < 2 {
                c[axis] -= c[axis].signum();
            }
            w.push(c);
        }
    }
    w
}

#[test]
fn a_rested_run_is_one_piece_and_samples_the_same() {
    // Holds at the start, between the two axes' moves, before docking.
    let hold = 2;
    let paths = [
        cells([3.0, 2.0], &[(hold, 120), (0, 3), (hold, 40), (1, 2)]),
        cells(
            [-2.0, 4.0],
            &[(1, 2), (hold, 300), (0, 2), (1, 1), (hold, 60), (1, 1)],
        ),
        cells([0.0, -5.0], &[(1, 2), (hold, 80), (1, 3)]),
    ];
    for (i, w) in paths.iter().enumerate() {
        let problem = Problem::at_rest(w.clone());
        let p = w.len() - 1;
        let dir = problem.p0.map(|c| if c == 0.0 { 0.0 } else { -c.signum() });
        let ramps = [Ramps::default(); 2];
        let radius = 0.4;
        let spline = solve(
            &problem,
            100.0,
            EndCondition::Dock,
            dir,
            [0.0; 2],
            radius,
            0.0,
        )
        .expect("certifies");
        let (spline, used) = spline;
        // Every moving axis of these paths has a long hold, none moves in it.
        let moving = dir.iter().filter(|&&d| d != 0.0).count() as u8;
        assert_eq!(
            used,
            HoldCompression {
                axes: moving,
                fell_back: 0
            },
            "path {i}"
        );
        // The axes' knot states as `solve` finds them.
        let one_axis = dir.contains(&0.0);
        let states: [(Vec<f64>, Vec<f64>); 2] = std::array::from_fn(|a| {
            if dir[a] == 0.0 {
                return (vec![0.0; p + 1], vec![0.0; p + 1]);
            }
            let eta: Vec<f64> = w.iter().map(|c| dir[a] * c[a]).collect();
            let half: Option<Vec<f64>> = one_axis.then(|| {
                w.iter()
                    .map(|c| (radius * radius - c[1 - a] * c[1 - a]).max(0.0).sqrt())
                    .collect()
            });
            solve_axis_compressed(
                &AxisProblem {
                    eta: &eta,
                    y0: dir[a] * problem.p0[a],
                    u0: 0.0,
                    tau: 100.0,
                    dock: true,
                    half_width: half.as_deref(),
                    ramps: ramps[a],
                },
                &mut HoldCompression::default(),
            )
            .expect("certifies")
        });
        let merged = rebuild(&states, dir, ramps, true);
        let unmerged = rebuild(&states, dir, ramps, false);
        assert_eq!(spline.pieces, merged.pieces, "path {i}");
        // The rested intervals: each a piece of its own before.
        let rested = (0..p)
            .filter(|&k| {
                (0..2).all(|a| {
                    let (y, u) = (&states[a].0, &states[a].1);
                    dir[a] == 0.0 || (y[k + 1] == y[k] && u[k] == 0.0 && u[k + 1] == 0.0)
                })
            })
            .count();
        let runs = (0..p)
            .filter(|&k| {
                let r = |k: usize| {
                    (0..2).all(|a| {
                        let (y, u) = (&states[a].0, &states[a].1);
                        dir[a] == 0.0 || (y[k + 1] == y[k] && u[k] == 0.0 && u[k + 1] == 0.0)
                    })
                };
                r(k) && (k == 0 || !r(k - 1))
            })
            .count();
        assert!(rested > 70, "path {i}: {rested}");
        assert_eq!(
            unmerged.pieces.len() - merged.pieces.len(),
            rested - runs,
            "path {i}: one piece per rested run"
        );
        for j in 0..=8 * p {
            let t = j as f64 / 8.0;
            let (a, b) = (merged.state(t), unmerged.state(t));
            for ax in 0..2 {
                assert!(
                    (a.p[ax] - b.p[ax]).abs() <= 1e-9 && (a.v[ax] - b.v[ax]).abs() <= 1e-9,
                    "path {i} t {t}: {a:?} vs {b:?}"
                );
            }
        }
        assert_eq!(merged.end_time(), p as f64);
        assert!((merged.energy() - unmerged.energy()).abs() <= 1e-9 * (1.0 + unmerged.energy()));
    }
}
