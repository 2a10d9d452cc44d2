//! Tests of the `hold` planners: the exact one against brute force, the
//! prioritized one against its cell-by-cell oracle (`reference.rs`) and P2.

use std::collections::HashSet;

use super::*;
use crate::hierarchy::discrete::{DiscretePlan, Policy, fleets, p2, p2_for_fleet, plan_with};
use crate::hierarchy::grid::TERMINAL;

use crate::hierarchy::discrete::test_util::v;

fn plan_of(paths: Vec<VehiclePath>) -> DiscretePlan {
    crate::hierarchy::discrete::test_util::plan_of(Policy::Hold, paths)
}

/// Every path from `c` with exactly `h` holds placed anywhere before
/// docking (independent of the planner: plain enumeration).
fn all_paths(c: Cell, h: u32, start_only: bool, prefix: &mut Vec<Cell>, out: &mut Vec<Vec<Cell>>) {
    prefix.push(c);
    if c == TERMINAL {
        if h == 0 {
            out.push(prefix.clone());
        }
    } else {
        if h > 0 {
            all_paths(c, h - 1, start_only, prefix, out);
        }
        // With holds only at the start, no hold may follow a move.
        if !(start_only && h > 0) {
            for n in c.inward_neighbours() {
                all_paths(n, h, start_only, prefix, out);
            }
        }
    }
    prefix.pop();
}

fn fits(path: &[Cell], taken: &HashSet<(usize, Cell)>) -> bool {
    path.iter()
        .enumerate()
        .all(|(k, &c)| c == TERMINAL || !taken.contains(&(k, c)))
}

fn search(
    fleet: &[Vehicle],
    i: usize,
    budget: u32,
    start_only: bool,
    taken: &mut HashSet<(usize, Cell)>,
) -> bool {
    if i == fleet.len() {
        return true;
    }
    for h in 0..=budget {
        let mut paths = Vec::new();
        all_paths(fleet[i].cell, h, start_only, &mut Vec::new(), &mut paths);
        for p in paths {
            if !fits(&p, taken) {
                continue;
            }
            let keys: Vec<(usize, Cell)> = p
                .iter()
                .enumerate()
                .filter(|(_, c)| **c != TERMINAL)
                .map(|(k, &c)| (k, c))
                .collect();
            taken.extend(keys.iter().copied());
            let ok = search(fleet, i + 1, budget - h, start_only, taken);
            for k in &keys {
                taken.remove(k);
            }
            if ok {
                return true;
            }
        }
    }
    false
}

/// The minimum total hold steps by brute force over hold placements.
fn brute_min(fleet: &[Vehicle], start_only: bool) -> u32 {
    (0..)
        .find(|&h| search(fleet, 0, h, start_only, &mut HashSet::new()))
        .unwrap()
}

fn small_fleets() -> Vec<Vec<Vehicle>> {
    let mut out = vec![
        vec![v(1, 3, 0), v(2, 2, 1), v(3, 1, 2)], // Figure 1 (a)
        vec![
            v(1, 2, 1),
            v(2, 1, 2),
            v(3, -1, 2),
            v(4, -2, -1),
            v(5, 1, -2),
        ], // (b)
        vec![v(1, 3, 0), v(2, 1, 2), v(3, -1, 2), v(4, -3, 0)], // (c)
        vec![
            v(1, 0, 1),
            v(2, 0, 2),
            v(3, 0, 3),
            v(4, 1, 1),
            v(5, 1, 2),
            v(6, 2, 1),
        ],
    ];
    for seed in 0..60 {
        let n = 2 + (seed as usize % 5);
        out.push(fleets::random_fleet(seed, n, 3));
    }
    out
}

#[test]
fn exact_hold_plans_match_brute_force_minimum() {
    for fleet in small_fleets() {
        let paths = exact_joint(&fleet, 1_000_000).expect("within budget");
        let plan = plan_of(paths);
        let r = p2(&plan);
        assert!(r.ok(), "{fleet:?}: {r:?}");
        let brute = brute_min(&fleet, false);
        assert_eq!(r.total_holds, u64::from(brute), "{fleet:?}");
        // The heuristic is sound and never beats the minimum.
        let h = plan_of(prioritized(&fleet));
        let rh = p2(&h);
        assert!(rh.ok(), "{fleet:?}: {rh:?}");
        assert!(rh.total_holds >= r.total_holds);
    }
}

/// Whether holding only at the start loses anything is checked, not
/// assumed: on every small fleet here (and on 20,000 random fleets of 5-8
/// vehicles within radius 2-5 in a one-off release-mode exploration with
/// this same brute force) the minimum with start-only holds equalled the
/// minimum over all hold placements. The planners do not rely on it: the
/// exact joint search and the heuristic both place holds anywhere.
#[test]
fn start_only_holds_reach_the_minimum_on_small_fleets() {
    for fleet in small_fleets() {
        let general = brute_min(&fleet, false);
        let start_only = brute_min(&fleet, true);
        assert_eq!(general, start_only, "{fleet:?}");
    }
    // The brute force does tell the two apart when holds are needed.
    let f = [v(1, 3, 0), v(2, 2, 1), v(3, 1, 2)];
    assert_eq!(brute_min(&f, false), 1);
}

/// Six vehicles are always within the exact search's default budget,
/// even packed into one quadrant far out or spread over many levels.
#[test]
fn six_vehicle_fleets_are_solved_exactly() {
    let hard = [
        vec![
            v(1, 6, 0),
            v(2, 5, 1),
            v(3, 4, 2),
            v(4, 3, 3),
            v(5, 2, 4),
            v(6, 1, 5),
        ],
        vec![
            v(1, 0, 6),
            v(2, 0, 5),
            v(3, 0, 4),
            v(4, 0, 3),
            v(5, 0, 2),
            v(6, 0, 1),
        ],
        vec![
            v(1, 8, 0),
            v(2, 7, 1),
            v(3, 1, 1),
            v(4, 2, 1),
            v(5, 1, 2),
            v(6, 6, 2),
        ],
    ];
    let random = (0..20).map(|s| fleets::random_fleet(100 + s, 6, 8));
    for fleet in hard.into_iter().chain(random) {
        let opts = PlanOptions {
            policy: Policy::Hold,
            ..PlanOptions::default()
        };
        let plan = plan_with(&fleet, &opts).unwrap();
        let r = p2(&plan);
        assert!(r.ok(), "{fleet:?}: {r:?}");
        if !plan.blocked.is_empty() {
            assert_eq!(plan.hold_method, Some(HoldMethod::Exact), "{fleet:?}");
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 64,
        // Deterministic: the same cases on every run and machine.
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d61_7664_6f63_6b32),
        ..proptest::prelude::ProptestConfig::default()
    })]

    /// Under `hold` every random fleet docks entirely with P2, holds only
    /// where Assumption 3.1 fails, and the holds never beat the
    /// throughput bound of the terminal.
    #[test]
    fn hold_docks_every_random_fleet(seed in 0u64..1_000_000, count in 1usize..80, radius in 1u32..10) {
        let fleet = fleets::random_fleet(seed, count, radius);
        let opts = PlanOptions { policy: Policy::Hold, ..PlanOptions::default() };
        let plan = plan_with(&fleet, &opts).unwrap();
        let r = p2_for_fleet(&plan, &fleet);
        proptest::prop_assert!(r.ok(), "{:?}", r.violations.first());
        proptest::prop_assert_eq!(plan.paths.len(), fleet.len());
        proptest::prop_assert_eq!(plan.blocked.is_empty(), r.total_holds == 0);
        let mut levels: Vec<u32> = fleet.iter().map(|v| v.cell.level()).collect();
        proptest::prop_assert!(r.total_holds >= dock_rate_bound(&mut levels));
    }
}

#[test]
fn dock_rate_bound_is_a_lower_bound() {
    // Six vehicles at level 1..: at most four dock per step.
    assert_eq!(dock_rate_bound(&mut [1, 1, 1, 1, 1, 1]), 2);
    assert_eq!(dock_rate_bound(&mut [0, 2, 1]), 0);
    // Nine at level 3: four dock at 3, four at 4 (one hold each), one at 5.
    assert_eq!(dock_rate_bound(&mut [3; 9]), 6);
}

#[test]
fn heuristic_docks_dense_random_fleets() {
    for seed in 0..10 {
        let fleet = fleets::random_fleet(seed, 150, 10);
        let opts = PlanOptions {
            policy: Policy::Hold,
            ..PlanOptions::default()
        };
        let plan = plan_with(&fleet, &opts).unwrap();
        assert_eq!(plan.hold_method, Some(HoldMethod::Heuristic));
        let r = p2(&plan);
        assert!(r.ok(), "seed {seed}: {:?}", r.violations.first());
        assert_eq!(plan.paths.len(), 150);
        assert!(r.total_holds > 0);
    }
}

#[test]
fn hold_on_a_large_mostly_feasible_fleet() {
    // 2,000 vehicles satisfying Assumption 3.1 up to level 1,000, plus a
    // blocked corner at level 500 (the whole NE quadrant's cells near
    // the diagonal) and two far vehicles that need the BFS-free fallback.
    let mut fleet = fleets::assumption_fleet(11, 2_000, 1_000);
    let taken: HashSet<Cell> = fleet.iter().map(|v| v.cell).collect();
    let mut next = 10_000;
    for x in 200..206 {
        let c = Cell::new(x, 500 - x);
        if !taken.contains(&c) {
            fleet.push(v(next, c.x, c.y));
            next += 1;
        }
    }
    let far = [
        Cell::new(300, 700),
        Cell::new(301, 699),
        Cell::new(302, 698),
    ];
    for c in far {
        if !taken.contains(&c) {
            fleet.push(v(next, c.x, c.y));
            next += 1;
        }
    }
    let opts = PlanOptions {
        policy: Policy::Hold,
        ..PlanOptions::default()
    };
    let plan = plan_with(&fleet, &opts).unwrap();
    assert!(!plan.blocked.is_empty());
    let r = p2(&plan);
    assert!(r.ok(), "{:?}", r.violations.first());
    assert_eq!(plan.paths.len(), fleet.len());
    assert!(r.total_holds > 0);
}

/// Random clusters of `count` vehicles within `radius` of `centre`
/// (distinct cells, none in the terminal).
fn cluster(seed: u64, count: usize, radius: u32, centre: Cell) -> Vec<Vehicle> {
    fleets::random_fleet(seed, count, radius)
        .into_iter()
        .map(|v| Vehicle {
            cell: Cell::new(v.cell.x + centre.x, v.cell.y + centre.y),
            ..v
        })
        .filter(|v| v.cell != TERMINAL)
        .collect()
}

/// The word-parallel BFS over quadrant bitsets returns the very paths of
/// the cell-by-cell planner it replaced (kept verbatim as the oracle
/// `reference`): on dense random fleets, on boxes wider than one word
/// (|x| > 63) and on clusters beyond the dense radius (the hash set).
#[test]
fn prioritized_matches_the_cell_by_cell_planner() {
    let mut cases: Vec<Vec<Vehicle>> = (0..24u64)
        .map(|s| fleets::random_fleet(s, 10 + 15 * s as usize, 2 + s as u32 % 11))
        .collect();
    cases.push(fleets::random_fleet(7, 400, 30));
    cases.push(cluster(1, 150, 8, Cell::new(100, 3)));
    cases.push(cluster(2, 150, 8, Cell::new(-4, -90)));
    cases.push(cluster(3, 120, 7, Cell::new(140, -20)));
    let mut mixed = fleets::random_fleet(4, 200, 12);
    mixed.extend(
        cluster(5, 100, 6, Cell::new(-135, 2))
            .into_iter()
            .map(|v| Vehicle {
                sysid: v.sysid + 1000,
                ..v
            }),
    );
    cases.push(mixed);
    // Boxes too large for the BFS (the start-hold fallback), and a
    // cluster beyond the dense radius mixed with near traffic.
    cases.push(cluster(6, 60, 6, Cell::new(150, 150)));
    let mut far = fleets::random_fleet(8, 150, 10);
    far.extend(
        cluster(9, 80, 6, Cell::new(-300, 4))
            .into_iter()
            .map(|v| Vehicle {
                sysid: v.sysid + 1000,
                ..v
            }),
    );
    cases.push(far);
    let mut holds = 0;
    for (k, fleet) in cases.iter().enumerate() {
        let got = prioritized(fleet);
        assert_eq!(got, reference::prioritized(fleet), "case {k}");
        holds += got.iter().map(|p| u64::from(p.holds())).sum::<u64>();
        let r = p2(&plan_of(got));
        assert!(r.ok(), "case {k}: {:?}", r.violations.first());
    }
    // The cases exercise the BFS (holds), not only the zero-hold paths.
    assert!(holds > 1000, "{holds}");
}

#[test]
fn start_hold_fallback_is_sound() {
    // Force the two-leg fallback and check it against P2.
    let fleet = fleets::random_fleet(5, 80, 8);
    let mut order = fleet.clone();
    order.sort_by_key(|v| (v.cell.level(), v.sysid));
    let mut res = Reservations::new(8);
    let mut paths = Vec::new();
    for v in order {
        let p = start_holds(v, &res);
        res.reserve_path(&p);
        paths.push(p);
    }
    let r = p2(&plan_of(paths));
    assert!(r.ok(), "{:?}", r.violations.first());
}
