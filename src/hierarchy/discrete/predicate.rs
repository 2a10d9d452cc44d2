//! P2 (Def. 3.1): the Level 2 predicate, checked on any [`DiscretePlan`]
//! however it was made.
//!
//! A plan satisfies P2 when every path starts at its vehicle's cell, each
//! step either moves one cell toward the terminal along a geodesic (|x| and
//! |y| never grow, exactly one changes by one) or holds in place, the path
//! ends in the terminal cell, no two vehicles share a non-terminal cell at the
//! same step, docked vehicles are in the terminal cell, and every vehicle is
//! planned. Holds are reported as holds, not as violations. [`p2_for_fleet`]
//! also checks that the plan covers exactly the given fleet.
//!
//! The check works on the paths' runs, not their cells, so its cost grows
//! with the number of runs (a few per vehicle), not with path lengths: a run
//! of inward moves obeys the move rules at once, holds are counted per run,
//! and conflicts are intersections of run segments ([`super::conflicts`]).
//! Pure; depends on [`crate::hierarchy::grid`].

use std::collections::HashSet;

use super::conflicts::{Shared, shared_cells};
use super::{DiscretePlan, Vehicle, VehiclePath};
use crate::hierarchy::grid::{Cell, TERMINAL};

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum P2Violation {
    /// A sysid appears twice among paths, docked and unplanned vehicles.
    DuplicateSysid { sysid: u32 },
    /// A step that is neither a hold nor a one-cell geodesic move.
    BadStep {
        sysid: u32,
        step: u32,
        from: Cell,
        to: Cell,
    },
    /// The path continues after reaching the terminal.
    AfterDock { sysid: u32, step: u32 },
    /// The path does not end in the terminal cell.
    NotDocked { sysid: u32, end: Cell },
    /// A vehicle listed as docked is not in the terminal cell.
    DockedOutside { sysid: u32, cell: Cell },
    /// A fleet vehicle the plan does not mention, or mentions with another
    /// start cell (only from [`p2_for_fleet`]).
    Missing { sysid: u32, cell: Cell },
    /// A plan entry for a vehicle that is not in the fleet, or whose start
    /// differs from the fleet's (only from [`p2_for_fleet`]).
    Foreign { sysid: u32, cell: Cell },
    /// Two or more vehicles in one non-terminal cell at one step.
    Conflict {
        step: u32,
        cell: Cell,
        sysids: Vec<u32>,
    },
}

impl std::fmt::Display for P2Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            P2Violation::DuplicateSysid { sysid } => write!(f, "sysid {sysid} appears twice"),
            P2Violation::BadStep {
                sysid,
                step,
                from,
                to,
            } => {
                write!(
                    f,
                    "vehicle {sysid} step {step}: {from} -> {to} is not a hold or a geodesic move"
                )
            }
            P2Violation::AfterDock { sysid, step } => {
                write!(f, "vehicle {sysid} moves on after docking (step {step})")
            }
            P2Violation::NotDocked { sysid, end } => {
                write!(f, "vehicle {sysid} ends at {end}, not the terminal")
            }
            P2Violation::DockedOutside { sysid, cell } => {
                write!(f, "vehicle {sysid} is listed as docked but is at {cell}")
            }
            P2Violation::Missing { sysid, cell } => {
                write!(
                    f,
                    "fleet vehicle {sysid} at {cell} is missing from the plan"
                )
            }
            P2Violation::Foreign { sysid, cell } => {
                write!(f, "plan vehicle {sysid} at {cell} is not in the fleet")
            }
            P2Violation::Conflict { step, cell, sysids } => {
                write!(f, "step {step}: vehicles {sysids:?} share cell {cell}")
            }
        }
    }
}

/// What P2 found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct P2Report {
    pub violations: Vec<P2Violation>,
    /// Vehicles that hold, with the steps k at which cell(k) = cell(k − 1).
    pub holds: Vec<(u32, Vec<u32>)>,
    pub total_holds: u64,
    /// Vehicles the plan has no path for (blocked levels under `refuse`).
    pub unplanned: Vec<u32>,
    /// The largest delay of any vehicle: its dock step minus its start
    /// level (0 when nobody holds).
    pub max_delay_steps: u32,
}

impl P2Report {
    /// P2 holds: every vehicle planned and docked, no violation.
    pub fn ok(&self) -> bool {
        self.violations.is_empty() && self.unplanned.is_empty()
    }

    /// One line for humans.
    pub fn verdict(&self) -> String {
        if !self.violations.is_empty() {
            format!(
                "P2 VIOLATED: {} violation(s), first: {}",
                self.violations.len(),
                self.violations[0]
            )
        } else if !self.unplanned.is_empty() {
            format!(
                "P2 not satisfied: {} vehicle(s) unplanned (blocked levels refused): {:?}",
                self.unplanned.len(),
                self.unplanned
            )
        } else if self.total_holds > 0 {
            format!(
                "P2 satisfied with holds: {} hold step(s) by {} vehicle(s), no shared cell at any step",
                self.total_holds,
                self.holds.len()
            )
        } else {
            "P2 satisfied: every vehicle moves one cell closer per step, no shared cell at any step"
                .to_string()
        }
    }
}

/// Checks P2 on `plan` and that it covers exactly `fleet`: every vehicle
/// appears once (path, docked or unplanned) with its own start cell.
pub fn p2_for_fleet(plan: &DiscretePlan, fleet: &[Vehicle]) -> P2Report {
    let mut r = p2(plan);
    let want: HashSet<Vehicle> = fleet.iter().copied().collect();
    let have: HashSet<Vehicle> = plan
        .paths
        .iter()
        .map(|p| Vehicle {
            sysid: p.sysid,
            cell: p.start,
        })
        .chain(plan.docked.iter().copied())
        .chain(plan.unplanned.iter().copied())
        .collect();
    let mut missing: Vec<&Vehicle> = want.difference(&have).collect();
    missing.sort();
    let mut foreign: Vec<&Vehicle> = have.difference(&want).collect();
    foreign.sort();
    for v in missing {
        r.violations.push(P2Violation::Missing {
            sysid: v.sysid,
            cell: v.cell,
        });
    }
    for v in foreign {
        r.violations.push(P2Violation::Foreign {
            sysid: v.sysid,
            cell: v.cell,
        });
    }
    r
}

/// The checks of the fleet as a whole, before any path: every sysid once,
/// docked vehicles in the terminal, the unplanned listed.
fn fleet_checks(plan: &DiscretePlan) -> P2Report {
    let mut r = P2Report::default();
    let mut ids = HashSet::new();
    let all_ids = plan
        .paths
        .iter()
        .map(|p| p.sysid)
        .chain(plan.docked.iter().map(|v| v.sysid))
        .chain(plan.unplanned.iter().map(|v| v.sysid));
    for id in all_ids {
        if !ids.insert(id) {
            r.violations.push(P2Violation::DuplicateSysid { sysid: id });
        }
    }
    for v in &plan.docked {
        if v.cell != TERMINAL {
            r.violations.push(P2Violation::DockedOutside {
                sysid: v.sysid,
                cell: v.cell,
            });
        }
    }
    r.unplanned = plan.unplanned.iter().map(|v| v.sysid).collect();
    r
}

/// Checks P2 on `plan`.
pub fn p2(plan: &DiscretePlan) -> P2Report {
    let mut r = fleet_checks(plan);

    // Per path, run by run: move rules, holds, and the span of k + level.
    let mut spans: Vec<(u64, u64)> = Vec::with_capacity(plan.paths.len());
    for p in &plan.paths {
        let (lo, hi) = check_moves(p, &mut r);
        r.max_delay_steps = r
            .max_delay_steps
            .max(p.dock_step().saturating_sub(p.start.level()));
        spans.push((lo, hi));
    }

    // Conflicts, reported in the order of the groups of overlapping spans
    // (two vehicles can meet only inside one), then by step and cell.
    spans.sort_unstable();
    let mut groups: Vec<(u64, u64)> = Vec::new();
    for (lo, hi) in spans {
        match groups.last_mut() {
            Some(g) if lo <= g.1 => g.1 = g.1.max(hi),
            _ => groups.push((lo, hi)),
        }
    }
    let mut shared: Vec<(usize, Shared, u32)> = shared_cells(&plan.paths)
        .into_iter()
        .map(|s| {
            let key = s.step + u64::from(s.cell.level());
            let g = groups.partition_point(|&(_, hi)| hi < key);
            (g, s, plan.paths[s.path].sysid)
        })
        .collect();
    shared.sort_unstable_by_key(|&(g, s, sysid)| (g, s.step, s.cell, sysid));
    for same in shared.chunk_by(|a, b| a.0 == b.0 && a.1.step == b.1.step && a.1.cell == b.1.cell) {
        r.violations.push(P2Violation::Conflict {
            step: same[0].1.step as u32,
            cell: same[0].1.cell,
            sysids: same.iter().map(|e| e.2).collect(),
        });
    }
    r
}

/// One path's move rules and holds, run by run (a run of inward moves is
/// checked at once; anything else step by step, as it may be a violation at
/// every step); returns the span of k + level(cell(k)) over the checked
/// steps.
fn check_moves(p: &VehiclePath, r: &mut P2Report) -> (u64, u64) {
    let mut prev = p.start;
    let mut k: u64 = 0;
    let mut lo = u64::from(p.start.level());
    let mut hi = lo;
    let mut holds: Vec<u32> = Vec::new();
    'runs: for run in p.runs.iter().filter(|r| r.len > 0) {
        let len = u64::from(run.len);
        if run.is_hold() {
            if prev == TERMINAL {
                r.violations.push(P2Violation::AfterDock {
                    sysid: p.sysid,
                    step: (k + 1) as u32,
                });
                break;
            }
            holds.extend((k + 1..=k + len).map(|s| s as u32));
            k += len;
            hi = hi.max(k + u64::from(prev.level()));
            continue;
        }
        let (dx, dy) = (i32::from(run.dx), i32::from(run.dy));
        // Inward unit moves keep k + level: `m` steps at once.
        let m = match (dx, dy) {
            (-1 | 1, 0) if prev.x * dx < 0 => len.min(u64::from(prev.x.unsigned_abs())),
            (0, -1 | 1) if prev.y * dy < 0 => len.min(u64::from(prev.y.unsigned_abs())),
            _ => 0,
        };
        if m > 0 {
            let key = k + u64::from(prev.level());
            lo = lo.min(key);
            hi = hi.max(key);
            let mi = m as i32;
            prev = Cell::new(prev.x + dx * mi, prev.y + dy * mi);
            k += m;
        }
        for _ in m..len {
            k += 1;
            if prev == TERMINAL {
                r.violations.push(P2Violation::AfterDock {
                    sysid: p.sysid,
                    step: k as u32,
                });
                break 'runs;
            }
            let c = Cell::new(prev.x + dx, prev.y + dy);
            if !prev.is_inward_step_to(c) {
                r.violations.push(P2Violation::BadStep {
                    sysid: p.sysid,
                    step: k as u32,
                    from: prev,
                    to: c,
                });
            }
            let key = k + u64::from(c.level());
            lo = lo.min(key);
            hi = hi.max(key);
            prev = c;
        }
    }
    if prev != TERMINAL {
        r.violations.push(P2Violation::NotDocked {
            sysid: p.sysid,
            end: prev,
        });
    }
    if !holds.is_empty() {
        r.total_holds += holds.len() as u64;
        r.holds.push((p.sysid, holds));
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::discrete::{Policy, Vehicle, VehiclePath};

    fn plan_of(paths: Vec<VehiclePath>) -> DiscretePlan {
        DiscretePlan {
            policy: Policy::Hold,
            paths,
            docked: vec![],
            blocked: vec![],
            unplanned: vec![],
            hold_method: None,
        }
    }

    /// The cell-by-cell P2 this module's run-based one replaced: every step
    /// of every path expanded, conflicts by sorting the (step, cell)
    /// entries of each group of overlapping spans. The reference the
    /// run-based check is compared with.
    fn p2_by_cells(plan: &DiscretePlan) -> P2Report {
        let mut r = super::fleet_checks(plan);
        let mut spans: Vec<(u64, u64, usize)> = Vec::new();
        for (i, p) in plan.paths.iter().enumerate() {
            let mut prev = p.start;
            let mut lo = u64::from(p.start.level());
            let mut hi = lo;
            let mut holds = Vec::new();
            for (k, c) in p.cells().enumerate().skip(1) {
                let k = k as u32;
                if prev == TERMINAL {
                    r.violations.push(P2Violation::AfterDock {
                        sysid: p.sysid,
                        step: k,
                    });
                    break;
                }
                if c == prev {
                    holds.push(k);
                } else if !prev.is_inward_step_to(c) {
                    r.violations.push(P2Violation::BadStep {
                        sysid: p.sysid,
                        step: k,
                        from: prev,
                        to: c,
                    });
                }
                let key = u64::from(k) + u64::from(c.level());
                lo = lo.min(key);
                hi = hi.max(key);
                prev = c;
            }
            if prev != TERMINAL {
                r.violations.push(P2Violation::NotDocked {
                    sysid: p.sysid,
                    end: prev,
                });
            }
            r.max_delay_steps = r
                .max_delay_steps
                .max(p.dock_step().saturating_sub(p.start.level()));
            if !holds.is_empty() {
                r.total_holds += holds.len() as u64;
                r.holds.push((p.sysid, holds));
            }
            spans.push((lo, hi, i));
        }
        spans.sort_unstable();
        let mut start = 0;
        while start < spans.len() {
            let mut end = start + 1;
            let mut hi = spans[start].1;
            while end < spans.len() && spans[end].0 <= hi {
                hi = hi.max(spans[end].1);
                end += 1;
            }
            let mut entries: Vec<(u32, Cell, u32)> = Vec::new();
            for &(_, _, i) in &spans[start..end] {
                let p = &plan.paths[i];
                for (k, c) in p.cells().enumerate() {
                    if c != TERMINAL {
                        entries.push((k as u32, c, p.sysid));
                    }
                }
            }
            entries.sort_unstable();
            for same in entries.chunk_by(|a, b| a.0 == b.0 && a.1 == b.1) {
                if same.len() > 1 {
                    r.violations.push(P2Violation::Conflict {
                        step: same[0].0,
                        cell: same[0].1,
                        sysids: same.iter().map(|e| e.2).collect(),
                    });
                }
            }
            start = end;
        }
        r
    }

    /// A random path near the terminal: mostly inward moves and holds, with
    /// outward, diagonal, jumping and empty runs mixed in when `wild`.
    fn random_path(rng: &mut impl rand::Rng, sysid: u32, radius: i32, wild: bool) -> VehiclePath {
        use crate::hierarchy::discrete::Run;
        use rand::RngExt;
        let start = Cell::new(
            rng.random_range(-radius..=radius),
            rng.random_range(-radius..=radius),
        );
        let mut c = start;
        let mut runs = Vec::new();
        while c != TERMINAL && runs.len() < 12 {
            let roll = rng.random_range(0..10);
            let run = if roll < 2 {
                Run {
                    dx: 0,
                    dy: 0,
                    len: rng.random_range(1..4),
                }
            } else if wild && roll == 2 {
                Run {
                    dx: rng.random_range(-2..=2),
                    dy: rng.random_range(-2..=2),
                    len: rng.random_range(0..4),
                }
            } else if c.x != 0 && (c.y == 0 || rng.random_bool(0.5)) {
                let max = c.x.unsigned_abs() + u32::from(wild);
                Run {
                    dx: -c.x.signum() as i8,
                    dy: 0,
                    len: rng.random_range(1..=max),
                }
            } else {
                let max = c.y.unsigned_abs() + u32::from(wild);
                Run {
                    dx: 0,
                    dy: -c.y.signum() as i8,
                    len: rng.random_range(1..=max),
                }
            };
            let k = run.len as i32;
            c = Cell::new(c.x + i32::from(run.dx) * k, c.y + i32::from(run.dy) * k);
            runs.push(run);
        }
        if wild && rng.random_bool(0.1) {
            runs.push(Run {
                dx: 0,
                dy: 0,
                len: rng.random_range(0..3),
            });
        }
        // Not through VehiclePath::new: keep empty and unmerged runs.
        VehiclePath { sysid, start, runs }
    }

    #[test]
    fn run_based_p2_equals_the_cell_by_cell_check() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
        let (mut conflicts, mut after_dock) = (0, 0);
        for round in 0..3000 {
            let wild = round % 2 == 1;
            let n = rng.random_range(1..12);
            let radius = rng.random_range(1..6);
            let paths = (0..n)
                .map(|i| random_path(&mut rng, i as u32 + 1 + u32::from(i % 5 == 4), radius, wild))
                .collect();
            let plan = plan_of(paths);
            let (new, old) = (p2(&plan), p2_by_cells(&plan));
            let is_conflict = |v: &&P2Violation| matches!(v, P2Violation::Conflict { .. });
            conflicts += old.violations.iter().filter(is_conflict).count();
            if old
                .violations
                .iter()
                .any(|v| matches!(v, P2Violation::AfterDock { .. }))
            {
                // The old check looked for conflicts only between paths whose
                // spans of k + level overlap, which misses meetings after a
                // vehicle moved on from the terminal; the new one finds them.
                after_dock += 1;
                let rest = |r: &P2Report| -> Vec<P2Violation> {
                    r.violations
                        .iter()
                        .filter(|v| !is_conflict(v))
                        .cloned()
                        .collect()
                };
                assert_eq!(rest(&new), rest(&old), "{plan:?}");
                // Each old conflict is found, with at least its vehicles.
                for v in old.violations.iter().filter(is_conflict) {
                    let P2Violation::Conflict { step, cell, sysids } = v else {
                        unreachable!()
                    };
                    let found = new.violations.iter().any(|w| {
                        matches!(w, P2Violation::Conflict { step: s, cell: c, sysids: ids }
                            if s == step && c == cell && sysids.iter().all(|id| ids.contains(id)))
                    });
                    assert!(found, "{v:?} missed in {plan:?}");
                }
                assert_eq!(
                    (new.holds.clone(), new.total_holds, new.max_delay_steps),
                    (old.holds.clone(), old.total_holds, old.max_delay_steps)
                );
            } else {
                assert_eq!(new, old, "{plan:?}");
            }
        }
        // The random plans exercise what they are meant to.
        assert!(
            conflicts > 1000 && after_dock > 100,
            "{conflicts} {after_dock}"
        );
    }

    #[test]
    fn run_based_p2_equals_the_cell_by_cell_check_on_planned_fleets() {
        use crate::hierarchy::discrete::{fleets, plan};
        for seed in 0..20 {
            let fleet = fleets::random_fleet(seed, 60, 8);
            let mut pl = plan(&fleet, Policy::Hold).unwrap();
            assert_eq!(p2(&pl), p2_by_cells(&pl));
            assert!(p2(&pl).ok());
            // One vehicle's path replaced by its neighbour's from its start:
            // conflicts wherever the two now meet.
            let other = pl.paths[1].clone();
            pl.paths[0].runs = other.runs;
            pl.paths[0].start = other.start;
            let r = p2(&pl);
            assert_eq!(r, p2_by_cells(&pl));
            assert!(!r.violations.is_empty());
        }
    }

    fn cells(v: &[(i32, i32)]) -> Vec<Cell> {
        v.iter().map(|&(x, y)| Cell::new(x, y)).collect()
    }

    #[test]
    fn p2_catches_every_kind_of_violation() {
        // Two level-2 vehicles crossing at (1, 1) at step 1.
        let a = VehiclePath::from_cells(1, &cells(&[(2, 0), (1, 0), (0, 0)]));
        let b = VehiclePath::from_cells(2, &cells(&[(1, 1), (1, 0), (0, 0)]));
        let r = p2(&plan_of(vec![a, b]));
        assert_eq!(
            r.violations,
            vec![P2Violation::Conflict {
                step: 1,
                cell: Cell::new(1, 0),
                sysids: vec![1, 2]
            }]
        );
        assert!(!r.ok());
        // A diagonal step, an axis crossing, a path that stops short, a move
        // after docking.
        let bad = [
            cells(&[(1, 1), (0, 0)]),
            cells(&[(1, 0), (0, 0), (-1, 0)]),
            cells(&[(0, 2), (0, 1)]),
            cells(&[(0, 1), (1, 1)]),
        ];
        for (i, c) in bad.iter().enumerate() {
            let r = p2(&plan_of(vec![VehiclePath::from_cells(i as u32, c)]));
            assert!(!r.violations.is_empty(), "{c:?} passed");
        }
        let mut p = plan_of(vec![]);
        p.docked.push(Vehicle {
            sysid: 3,
            cell: Cell::new(1, 0),
        });
        p.unplanned.push(Vehicle {
            sysid: 3,
            cell: Cell::new(2, 0),
        });
        let r = p2(&p);
        assert_eq!(r.violations.len(), 2, "{r:?}");
    }

    #[test]
    fn p2_for_fleet_checks_coverage() {
        let a = VehiclePath::from_cells(1, &cells(&[(0, 1), (0, 0)]));
        let plan = plan_of(vec![a]);
        let fleet = [
            Vehicle {
                sysid: 1,
                cell: Cell::new(0, 1),
            },
            Vehicle {
                sysid: 2,
                cell: Cell::new(1, 0),
            },
        ];
        let r = p2_for_fleet(&plan, &fleet);
        assert_eq!(
            r.violations,
            vec![P2Violation::Missing {
                sysid: 2,
                cell: Cell::new(1, 0)
            }]
        );
        let r = p2_for_fleet(&plan, &fleet[..1]);
        assert!(r.ok(), "{r:?}");
        let moved = [Vehicle {
            sysid: 1,
            cell: Cell::new(0, 2),
        }];
        assert_eq!(p2_for_fleet(&plan, &moved).violations.len(), 2);
    }

    #[test]
    fn holds_are_holds_and_levels_interact_when_holding() {
        // Vehicle 1 holds at (0, 2) for one step; vehicle 2 from level 3 on
        // the same axis reaches (0, 2) at step 1: a conflict across levels.
        let a = VehiclePath::from_cells(1, &cells(&[(0, 2), (0, 2), (0, 1), (0, 0)]));
        let b = VehiclePath::from_cells(2, &cells(&[(0, 3), (0, 2), (0, 1), (0, 0)]));
        let r = p2(&plan_of(vec![a.clone(), b]));
        assert_eq!(r.violations.len(), 2, "{r:?}"); // steps 1 and 2
        let c =
            VehiclePath::from_cells(2, &cells(&[(0, 3), (0, 3), (0, 3), (0, 2), (0, 1), (0, 0)]));
        let r = p2(&plan_of(vec![a, c]));
        assert!(r.ok(), "{r:?}");
        assert_eq!(r.total_holds, 3);
        assert_eq!(r.holds, vec![(1, vec![1]), (2, vec![1, 2])]);
        assert!(r.verdict().contains("with holds"));
    }
}
