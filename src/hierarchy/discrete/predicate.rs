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
//! The conflict check never materialises the whole fleet at once: at step k a
//! vehicle in cell c has k + level(c) equal to its start level plus the holds
//! so far, so two vehicles can meet only if those spans overlap; each group
//! of overlapping spans is checked by sorting its (step, cell) entries.
//! Pure; depends on [`crate::hierarchy::grid`].

use std::collections::HashSet;

use super::{DiscretePlan, Vehicle};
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

/// Checks P2 on `plan`.
pub fn p2(plan: &DiscretePlan) -> P2Report {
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

    // Per path: move rules, holds, and the span of k + level.
    let mut spans: Vec<(u64, u64, usize)> = Vec::with_capacity(plan.paths.len());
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

    // Conflicts, group by group of overlapping spans.
    spans.sort_unstable();
    let mut start = 0;
    while start < spans.len() {
        let mut end = start + 1;
        let mut hi = spans[start].1;
        while end < spans.len() && spans[end].0 <= hi {
            hi = hi.max(spans[end].1);
            end += 1;
        }
        if end - start > 1 {
            conflicts_in(plan, &spans[start..end], &mut r.violations);
        }
        start = end;
    }
    r
}

fn conflicts_in(plan: &DiscretePlan, group: &[(u64, u64, usize)], out: &mut Vec<P2Violation>) {
    let mut entries: Vec<(u32, Cell, u32)> = Vec::new();
    for &(_, _, i) in group {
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
            out.push(P2Violation::Conflict {
                step: same[0].0,
                cell: same[0].1,
                sysids: same.iter().map(|e| e.2).collect(),
            });
        }
    }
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
