//! The separation certificate against brute force, and P1.

use super::candidates::{candidates_per_bucket, least_per_pair};
use super::pair::{gap, gap_below, segment_pair_min};
use super::segment::outside_segments;
use super::segment::window_segments;
use super::*;
use crate::hierarchy::spline::Piece;

/// Every path's segments outside the terminal cell, up to the fleet's
/// horizon, all at once (the oracles' view).
fn whole_segments(splines: &[&Spline]) -> (Vec<Vec<Segment>>, f64) {
    let horizon = splines.iter().map(|s| s.end_time()).fold(0.0, f64::max);
    let segs = splines
        .iter()
        .map(|s| outside_segments(s, horizon))
        .collect();
    (segs, horizon)
}

fn views<'a>(splines: &[&'a Spline], segs: &'a [Vec<Segment>]) -> Vec<Outside<'a>> {
    splines
        .iter()
        .zip(segs)
        .map(|(&spline, s)| Outside {
            spline,
            segments: s,
        })
        .collect()
}

/// [`Separation::windowed`] with `batch` and `window` buckets a window.
fn sep(splines: &[&Spline], below: f64, within: f64, batch: usize, window: usize) -> Separation {
    let search = Search {
        batch,
        window: Some(window),
        min: true,
    };
    Separation::windowed(splines, below, within, search)
}

/// Consecutive pieces at rest (each end within `tol` of the run's first
/// point, speeds within `tol`) as one constant piece there: Level 1's
/// output with long rests, as a fleet at rest would have it.
fn merge_rests(s: &Spline, tol: f64) -> Spline {
    let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs().max((a[1] - b[1]).abs()) <= tol;
    let still = |p: &Piece, at: [f64; 2]| {
        near(p.p0, at) && near(p.p1, at) && near(p.v0, [0.0; 2]) && near(p.v1, [0.0; 2])
    };
    let mut pieces: Vec<Piece> = Vec::new();
    let mut run: Option<Piece> = None;
    for p in &s.pieces {
        match &mut run {
            Some(r) if still(p, r.p0) => r.t1 = p.t1,
            _ => {
                pieces.extend(run.take());
                if still(p, p.p0) {
                    run = Some(Piece {
                        p1: p.p0,
                        v0: [0.0; 2],
                        v1: [0.0; 2],
                        ..*p
                    });
                } else {
                    pieces.push(*p);
                }
            }
        }
    }
    pieces.extend(run);
    Spline { pieces }
}

/// Vehicles that wait long at points near each other (some on the
/// terminal cell's border or inside it) between short moves: many
/// constant pieces over many buckets, crowded so their boxes meet.
fn resting_splines(seed: u64, n: usize, spread: f64) -> Vec<Spline> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let mut t = rng.random_range(-2..3) as f64;
            let mut p = [
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
            ];
            if rng.random_range(0..6) == 0 {
                p[0] = 0.5; // on the border
            }
            let mut pieces = Vec::new();
            for _ in 0..rng.random_range(1..6) {
                let rest = rng.random_range(0.5..25.0f64).round().max(1.0);
                pieces.push(Piece {
                    t0: t,
                    t1: t + rest,
                    p0: p,
                    v0: [0.0; 2],
                    p1: p,
                    v1: [0.0; 2],
                });
                t += rest;
                let q = [
                    p[0] * 0.7 + rng.random_range(-0.6..0.6),
                    p[1] * 0.7 + rng.random_range(-0.6..0.6),
                ];
                let h = rng.random_range(1..3) as f64;
                pieces.push(Piece {
                    t0: t,
                    t1: t + h,
                    p0: p,
                    v0: [0.0; 2],
                    p1: q,
                    v1: [0.0; 2],
                });
                (t, p) = (t + h, q);
            }
            Spline { pieces }
        })
        .collect()
}

/// A `hold` fleet solved by Level 1, its rests merged (see [`merge_rests`]).
fn planned_fleet(seed: u64, n: usize, radius: u32, merged: bool) -> Vec<Spline> {
    use crate::hierarchy::discrete::{self, Policy, fleets};
    use crate::hierarchy::spline::{EndCondition, Params, Problem, solve};
    let params = Params {
        tau: 100.0,
        epsilon: 0.1,
        end: EndCondition::Dock,
        ramp_steps: 0.0,
    };
    let plan = discrete::plan(&fleets::random_fleet(seed, n, radius), Policy::Hold).unwrap();
    plan.paths
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let w: Vec<[f64; 2]> = p.cells().map(|c| c.centre()).collect();
            let problem = Problem {
                p0: w[0],
                v0: [0.0, 0.0],
                waypoints: w,
            };
            let s = solve(i, &problem, &params).unwrap().spline;
            if merged { merge_rests(&s, 1e-6) } else { s }
        })
        .collect()
}

/// The windows' candidates, merged over the windows: the per-bucket sweep's.
fn windowed_candidates(splines: &[&Spline], within: f64, width: usize) -> Vec<Candidate> {
    let horizon = splines.iter().map(|s| s.end_time()).fold(0.0, f64::max);
    let buckets = Buckets::up_to(horizon);
    let mut cursors = vec![0usize; splines.len()];
    let mut segs: Vec<Vec<Segment>> = vec![Vec::new(); splines.len()];
    let mut all = Vec::new();
    for k0 in (0..buckets.count()).step_by(width) {
        let k1 = (k0 + width).min(buckets.count());
        for ((out, at), &s) in segs.iter_mut().zip(&mut cursors).zip(splines) {
            window_segments(s, horizon, buckets, (k0, k1), at, out);
        }
        all.extend(window_candidates(
            &views(splines, &segs),
            buckets,
            (k0, k1),
            within,
        ));
    }
    least_per_pair(&mut all);
    all
}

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
    for sa in a.segments {
        for sb in b.segments {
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
    let (segs, _) = whole_segments(splines);
    let paths = views(splines, &segs);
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
                // Small windows split the pairs' segment pairs.
                for (batch, window) in [(1, 1000), (5, 3), (MIN_BATCH, 1)] {
                    let sep = sep(&splines, within, wider, batch, window);
                    let at = format!("seed {seed} {within} {wider} {batch} {window}");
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
    let owned = planned_fleet(3, 40, 6, false);
    let splines: Vec<&Spline> = owned.iter().collect();
    for within in [0.4, 2.0, 1e9] {
        let want = brute_all(&splines, within).into_iter().min_by(closer);
        assert_eq!(min_separation(&splines, within), want, "within {within}");
        for below in [0.0f64, 0.4, 0.7] {
            let sep = sep(&splines, below.min(within), within, 3, 5);
            assert_eq!(sep.min(), want, "below {below} within {within}");
            assert_eq!(sep.close_pairs(), close_pairs(&splines, below.min(within)));
        }
    }
    assert!(min_separation(&splines, 2.0).is_some());
}

/// Fleets whose paths rest for many buckets: hand-made, and a planned
/// `hold` fleet with its rests merged into constant pieces.
fn resting_fleets(seed: u64) -> Vec<Vec<Spline>> {
    let spread = [1.5, 3.0, 6.0][seed as usize % 3];
    vec![
        resting_splines(seed, 40, spread),
        planned_fleet(seed, 40, 6, true),
    ]
}

#[test]
fn window_segments_are_the_whole_paths_segments_there() {
    for seed in 0..4u64 {
        for owned in resting_fleets(seed)
            .into_iter()
            .chain([random_splines(seed, 30, 3.0)])
        {
            let splines: Vec<&Spline> = owned.iter().collect();
            let (whole, horizon) = whole_segments(&splines);
            let buckets = Buckets::up_to(horizon);
            for width in [1, 3, 50] {
                let mut cursors = vec![0usize; splines.len()];
                let mut out = Vec::new();
                for k0 in (0..buckets.count()).step_by(width) {
                    let k1 = (k0 + width).min(buckets.count());
                    for (v, s) in splines.iter().enumerate() {
                        window_segments(s, horizon, buckets, (k0, k1), &mut cursors[v], &mut out);
                        let want: Vec<String> = whole[v]
                            .iter()
                            .filter(|sg| buckets.of(sg.t1) >= k0 && buckets.of(sg.t0) < k1)
                            .map(|sg| format!("{sg:?}"))
                            .collect();
                        let got: Vec<String> = out.iter().map(|sg| format!("{sg:?}")).collect();
                        assert_eq!(got, want, "seed {seed} width {width} k0 {k0} vehicle {v}");
                    }
                }
            }
        }
    }
}

#[test]
fn windows_and_still_boxes_give_the_per_bucket_sweep() {
    let (mut pairs_seen, mut long_pieces) = (0, 0);
    for seed in 0..6u64 {
        let fleets = resting_fleets(seed)
            .into_iter()
            .chain([random_splines(seed, 40, 3.0)]);
        for owned in fleets {
            long_pieces += owned
                .iter()
                .flat_map(|s| &s.pieces)
                .filter(|p| p.t1 - p.t0 >= 8.0)
                .count();
            let splines: Vec<&Spline> = owned.iter().collect();
            let (segs, horizon) = whole_segments(&splines);
            for within in [0.05, 0.4, 2.0, 7.0] {
                let want = candidates_per_bucket(&views(&splines, &segs), horizon, within);
                pairs_seen += want.len();
                for width in [1, 2, 5, 17, 10_000] {
                    let got = windowed_candidates(&splines, within, width);
                    assert_eq!(got, want, "seed {seed} within {within} width {width}");
                }
            }
        }
    }
    // The fleets rest long (still boxes) and come near (pairs to find).
    assert!(long_pieces > 200, "{long_pieces}");
    assert!(pairs_seen > 2000, "{pairs_seen}");
}

/// `got == want`, showing only the pairs that differ.
fn same_pairs(got: &[PairMin], want: &[PairMin], at: &str) {
    let only = |a: &[PairMin], b: &[PairMin]| -> Vec<PairMin> {
        a.iter().filter(|m| !b.contains(m)).copied().collect()
    };
    assert!(
        got == want,
        "{at}: {} vs {}; only got {:?}; only wanted {:?}",
        got.len(),
        want.len(),
        only(got, want),
        only(want, got)
    );
}

#[test]
fn separation_of_resting_fleets_matches_the_brute_force() {
    let mut close_seen = 0;
    for seed in 0..6u64 {
        for owned in resting_fleets(seed) {
            let splines: Vec<&Spline> = owned.iter().collect();
            for (below, within) in [(0.0, 2.0), (0.4, 2.0), (0.7, 0.7), (1.0, 1e9)] {
                let want_min = brute_all(&splines, within).into_iter().min_by(closer);
                let mut want_close: Vec<PairMin> = brute_all(&splines, below)
                    .into_iter()
                    .filter(|m| m.distance < below)
                    .collect();
                want_close.sort_by_key(|m| (m.i, m.j));
                close_seen += want_close.len();
                for window in [1, 4, 1000] {
                    let got = sep(&splines, below, within, 7, window);
                    let at = format!("seed {seed} {below} {within} {window}");
                    same_pairs(got.close_pairs(), &want_close, &at);
                    assert_eq!(got.min(), want_min, "{at}");
                }
                same_pairs(&close_pairs(&splines, below), &want_close, "close_pairs");
            }
        }
    }
    assert!(close_seen > 50, "{close_seen}");
}

#[test]
fn knot_positions_are_the_splines_positions() {
    let mut fleets: Vec<Vec<Spline>> = (0..4u64)
        .flat_map(|seed| {
            [
                random_splines(seed, 30, 3.0),
                resting_splines(seed, 30, 3.0),
            ]
        })
        .collect();
    fleets.push(planned_fleet(2, 30, 5, true));
    // Zero-length pieces, and no pieces at all.
    let mut odd = random_splines(9, 5, 3.0);
    for s in &mut odd {
        let p = s.pieces[0];
        s.pieces.insert(0, Piece { t1: p.t0, ..p });
    }
    odd.push(Spline { pieces: vec![] });
    fleets.push(odd);
    for s in fleets.iter().flatten() {
        let n = s.end_time().max(0.0) as usize + 3;
        let got: Vec<[u64; 2]> = s
            .knot_positions()
            .take(n)
            .map(|p| p.map(f64::to_bits))
            .collect();
        let want: Vec<[u64; 2]> = (0..n)
            .map(|k| s.position(k as f64).map(f64::to_bits))
            .collect();
        assert_eq!(got, want, "{s:?}");
    }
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
        assert_eq!(sep(&splines, 0.0, 3.0, batch, 1).min(), Some(want));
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
