//! The separation certificate against brute force, and P1.

use super::pair::{gap, gap_below, segment_pair_min};
use super::segment::Outside;
use super::*;
use crate::hierarchy::spline::Piece;

fn line(from: [f64; 2], to: [f64; 2], t0: f64, t1: f64) -> Spline {
    let v = [(to[0] - from[0]) / (t1 - t0), (to[1] - from[1]) / (t1 - t0)];
    Spline {
        pieces: vec![Piece {
            t0,
            t1,
            p0: from,
            v0: v,
            p1: to,
            v1: v,
        }],
    }
}

/// The certificate before pruning: every pair, every segment pair.
fn brute_pair_min(i: usize, j: usize, a: &Outside, b: &Outside, within: f64) -> Option<PairMin> {
    let mut best: Option<PairMin> = None;
    for sa in &a.segments {
        for sb in &b.segments {
            let bound = best.map_or(within, |m| m.distance.min(within));
            if let Some(m) = segment_pair_min((i, a.spline), sa, (j, b.spline), sb, bound)
                && best.is_none_or(|b| m.distance < b.distance)
            {
                best = Some(m);
            }
        }
    }
    best
}

fn brute_all(splines: &[&Spline], within: f64) -> Vec<PairMin> {
    let (paths, _) = fleet_segments(splines);
    let mut out = Vec::new();
    for i in 0..splines.len() {
        for j in (i + 1)..splines.len() {
            out.extend(brute_pair_min(i, j, &paths[i], &paths[j], within));
        }
    }
    out
}

/// Random monotone-ish piecewise cubics crowded into a small area, so
/// many pairs come close, cross and touch the terminal cell.
fn random_splines(seed: u64, n: usize, spread: f64) -> Vec<Spline> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let steps = rng.random_range(1..12usize);
            let mut p = [
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
            ];
            let mut v = [0.0, 0.0];
            let mut pieces = Vec::new();
            for k in 0..steps {
                let last = k + 1 == steps;
                let p1 = if last {
                    [0.0, 0.0]
                } else {
                    [
                        p[0] * 0.8 + rng.random_range(-0.7..0.7),
                        p[1] * 0.8 + rng.random_range(-0.7..0.7),
                    ]
                };
                let v1 = if last {
                    [0.0, 0.0]
                } else {
                    [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
                };
                pieces.push(Piece {
                    t0: k as f64,
                    t1: (k + 1) as f64,
                    p0: p,
                    v0: v,
                    p1,
                    v1,
                });
                (p, v) = (p1, v1);
            }
            Spline { pieces }
        })
        .collect()
}

#[test]
fn pruning_matches_the_brute_force_certificate() {
    let mut close_seen = 0;
    for seed in 0..12u64 {
        let spread = [2.0, 4.0, 8.0][seed as usize % 3];
        let owned = random_splines(seed, 40, spread);
        let splines: Vec<&Spline> = owned.iter().collect();
        for within in [0.05, 0.3, 1.0, 2.0, 5.0, 1e9] {
            let all = brute_all(&splines, within);
            let want = all.iter().copied().min_by(closer);
            let got = min_separation(&splines, within);
            assert_eq!(got, want, "seed {seed} within {within}");
            let mut want_close: Vec<PairMin> =
                all.into_iter().filter(|m| m.distance < within).collect();
            want_close.sort_by_key(|m| (m.i, m.j));
            close_seen += want_close.len();
            assert_eq!(close_pairs(&splines, within), want_close, "seed {seed}");
            // The shared computation gives both answers, for any radius
            // of the closest-pair search beyond the close-pair bound.
            // Small batches make the search in order of bound stop early.
            for wider in [within, 2.0 * within + 0.5, 1e9] {
                let want_min = brute_all(&splines, wider).into_iter().min_by(closer);
                for batch in [1, 5, MIN_BATCH] {
                    let sep = Separation::batched(&splines, within, wider, batch);
                    let at = format!("seed {seed} {within} {wider} {batch}");
                    assert_eq!(sep.close_pairs(), want_close, "{at}");
                    assert_eq!(sep.min(), want_min, "{at}");
                }
            }
        }
    }
    // The comparison covered pairs that come close, not only far ones.
    assert!(close_seen > 100, "{close_seen}");
}

#[test]
fn pruning_matches_the_brute_force_on_a_planned_fleet() {
    use crate::hierarchy::discrete::{self, Policy, fleets};
    use crate::hierarchy::spline::{EndCondition, Params, Problem, solve};
    let params = Params {
        tau: 100.0,
        epsilon: 0.1,
        end: EndCondition::Dock,
        ramp_steps: 0.0,
    };
    let plan = discrete::plan(&fleets::random_fleet(3, 40, 6), Policy::Hold).unwrap();
    let owned: Vec<Spline> = plan
        .paths
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let w: Vec<[f64; 2]> = p.cells().map(|c| c.centre()).collect();
            let problem = Problem {
                p0: w[0],
                v0: [0.0, 0.0],
                waypoints: w,
            };
            solve(i, &problem, &params).unwrap().spline
        })
        .collect();
    let splines: Vec<&Spline> = owned.iter().collect();
    for within in [0.4, 2.0, 1e9] {
        let want = brute_all(&splines, within).into_iter().min_by(closer);
        assert_eq!(min_separation(&splines, within), want, "within {within}");
        for below in [0.0f64, 0.4, 0.7] {
            let sep = Separation::batched(&splines, below.min(within), within, 3);
            assert_eq!(sep.min(), want, "below {below} within {within}");
            assert_eq!(sep.close_pairs(), close_pairs(&splines, below.min(within)));
        }
    }
    assert!(min_separation(&splines, 2.0).is_some());
}

#[test]
fn gap_below_is_the_hypot_comparison() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for k in 0..200_000 {
        let dx: f64 = if k % 5 == 0 {
            0.0
        } else {
            rng.random_range(0.0..2.0)
        };
        let dy: f64 = rng.random_range(0.0..2.0);
        let h = gap(dx, dy);
        // Bounds at, just around and away from the gap itself.
        let near = [
            h,
            h.next_up(),
            h.next_down(),
            h * (1.0 + 1e-13),
            h * 0.9,
            h * 1.1,
        ];
        for bound in near
            .into_iter()
            .chain([rng.random_range(0.0..3.0), f64::INFINITY])
        {
            assert_eq!(gap_below(dx, dy, bound), h < bound, "{dx} {dy} {bound}");
        }
    }
}

#[test]
fn closest_pair_search_reads_past_a_loose_bound() {
    // A and B run side by side 2 cells apart, but their boxes nearly
    // touch (bound 0.1); C and D hover 1.5 apart (bound 1.5). The
    // search meets A–B first and must still look at C–D.
    let a = line([5.0, 5.0], [3.0, 5.0], 0.0, 1.0);
    let b = line([3.0, 5.1], [1.0, 5.1], 0.0, 1.0);
    let c = line([20.0, 20.0], [20.0, 20.0], 0.0, 1.0);
    let d = line([21.5, 20.0], [21.5, 20.0], 0.0, 1.0);
    let splines = [&a, &b, &c, &d];
    let want = brute_all(&splines, 3.0).into_iter().min_by(closer).unwrap();
    assert_eq!((want.i, want.j), (2, 3));
    assert!((want.distance - 1.5).abs() < 1e-12, "{want:?}");
    for batch in [1, 2, MIN_BATCH] {
        assert_eq!(
            Separation::batched(&splines, 0.0, 3.0, batch).min(),
            Some(want)
        );
    }
}

#[test]
fn crossing_corner_has_the_exact_minimum() {
    // A enters (1,1) from the east while B leaves it southward:
    // D(t) = (1 − t, t), closest at t = 1/2, distance 1/√2.
    let a = line([2.0, 1.0], [1.0, 1.0], 0.0, 1.0);
    let b = line([1.0, 1.0], [1.0, 0.0], 0.0, 1.0);
    let m = min_separation(&[&a, &b], 10.0).unwrap();
    assert!((m.t - 0.5).abs() < 1e-9, "{m:?}");
    assert!((m.distance - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
}

#[test]
fn dense_sampling_never_beats_the_certificate() {
    // Two curved paths: sampling finds no smaller distance than the
    // certificate, and gets close to it.
    let a = Spline {
        pieces: vec![Piece {
            t0: 0.0,
            t1: 2.0,
            p0: [3.0, 1.0],
            v0: [-2.0, 0.3],
            p1: [1.0, 1.0],
            v1: [0.0, -0.4],
        }],
    };
    let b = line([1.0, 3.0], [1.2, 1.4], 0.0, 2.0);
    let m = min_separation(&[&a, &b], 10.0).unwrap();
    let mut sampled = f64::INFINITY;
    for i in 0..=200_000 {
        let t = 2.0 * i as f64 / 200_000.0;
        let (p, q) = (a.position(t), b.position(t));
        sampled = sampled.min((p[0] - q[0]).hypot(p[1] - q[1]));
    }
    assert!(sampled >= m.distance - 1e-12);
    assert!(sampled - m.distance < 1e-8, "{sampled} vs {}", m.distance);
}

#[test]
fn terminal_cell_is_exempt() {
    // Both end at the terminal centre; inside the cell they may meet.
    let a = line([1.0, 0.0], [0.0, 0.0], 0.0, 1.0);
    let b = line([-1.0, 0.0], [0.0, 0.0], 0.0, 1.0);
    let m = min_separation(&[&a, &b], 10.0).unwrap();
    // Outside the cell they are ≥ 1 apart (at the border: x = ±1/2).
    assert!((m.distance - 1.0).abs() < 1e-9, "{m:?}");
}

#[test]
fn p1_flags_a_reversal() {
    let s = Spline {
        pieces: vec![Piece {
            t0: 0.0,
            t1: 1.0,
            p0: [-1.0, 0.0],
            v0: [-1.0, 0.0],
            p1: [0.0, 0.0],
            v1: [0.0, 0.0],
        }],
    };
    let w = [[-1.0, 0.0], [0.0, 0.0]];
    let r = check_p1(&[&w], &[&s], 0.1, 0.2);
    assert!(
        r.violations
            .iter()
            .any(|v| matches!(v, P1Violation::NotMonotone { axis: 0, .. })),
        "{r:?}"
    );
}
