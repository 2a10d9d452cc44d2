//! Level 2 of the hierarchy: the discrete plan (X2 = strings of cells).
//!
//! Every vehicle occupies one cell per step and moves one cell toward the
//! terminal per step along a Manhattan geodesic, or — under policy `hold` —
//! spends a step in place. No two vehicles share a non-terminal cell at the
//! same step. The submodules:
//! - [`path`]: run-length paths ([`VehiclePath`]), expanded lazily.
//! - [`assumption`]: Assumption 3.1 with closed quadrants, and the
//!   constructive fast path (semi-axis assignment, two-leg paths).
//! - [`exact`]: the exact per-level solver (vertex-disjoint paths by
//!   max-flow), the ground truth the rule is tested against.
//! - [`hold`]: the `hold` policy (exact joint search on small fleets,
//!   prioritized space-time search otherwise).
//! - [`predicate`]: P2, which checks any [`DiscretePlan`] however it was made
//!   (its conflict search on runs in `conflicts`).
//! - [`fleets`]: seeded fleet generators for tests, scenarios and benches.
//!
//! Pure: depends only on [`super::grid`], serde and thiserror.

pub mod assumption;
mod conflicts;
pub mod exact;
pub mod fleets;
pub mod hold;
pub mod path;
pub mod predicate;

use std::collections::HashSet;

use serde::{Deserialize, Serialize};

use super::grid::{Cell, MAX_COORD_CELLS, TERMINAL};
pub use assumption::{Rule, Violation, check_assumption};
pub use path::{Run, VehiclePath};
pub use predicate::{P2Report, P2Violation, p2, p2_for_fleet};

/// A vehicle as the planner sees it: an identifier (the MAVLink system id
/// for real fleets; wider than u8 so benchmarks can plan 10,000 vehicles)
/// and its start cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Vehicle {
    pub sysid: u32,
    pub cell: Cell,
}

/// What to do with a fleet that violates Assumption 3.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// Refuse the blocked levels: name them, plan only the others.
    #[default]
    Refuse,
    /// Let vehicles hold in place so that the whole fleet docks.
    Hold,
}

impl std::fmt::Display for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Policy::Refuse => "refuse",
            Policy::Hold => "hold",
        })
    }
}

/// Which per-level solver decides feasibility and makes the paths of levels
/// that need no holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// Assumption 3.1 and its constructive two-leg paths: O(1) per vehicle.
    /// Exhaustively tested to agree with [`Solver::Exact`].
    #[default]
    Rule,
    /// Max-flow on each level's time-expanded graph: O(level²) per level.
    Exact,
}

/// How the holds of a plan were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum HoldMethod {
    /// Joint search over the whole fleet: the total number of hold steps is
    /// the minimum over all plans (general hold placements).
    Exact,
    /// Prioritized planning: sound and complete (every vehicle docks, no
    /// conflicts), but the total may exceed the minimum.
    Heuristic,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanOptions {
    pub policy: Policy,
    pub solver: Solver,
    /// Under `hold`, fleets of at most this many undocked vehicles are
    /// solved by the exact joint search; larger ones by the heuristic.
    pub exact_hold_max_vehicles: usize,
    /// State budget of the exact joint search; when exceeded the heuristic
    /// result is used instead (and the plan says so).
    pub exact_hold_max_states: usize,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            policy: Policy::Refuse,
            solver: Solver::Rule,
            exact_hold_max_vehicles: 6,
            exact_hold_max_states: 400_000,
        }
    }
}

/// The result of Level 2 planning.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscretePlan {
    pub policy: Policy,
    /// One path per planned vehicle, ordered by start level then sysid.
    pub paths: Vec<VehiclePath>,
    /// Vehicles already in the terminal cell at step 0: left out of the plan.
    pub docked: Vec<Vehicle>,
    /// Every Assumption 3.1 violation of the input fleet. Under `refuse`
    /// these levels are not planned; under `hold` holds resolve them.
    pub blocked: Vec<Violation>,
    /// Vehicles left without a path (their level is blocked, policy refuse).
    pub unplanned: Vec<Vehicle>,
    /// How holds were found, when the policy is `hold` and the fleet needed
    /// any planning beyond Assumption 3.1.
    pub hold_method: Option<HoldMethod>,
}

impl DiscretePlan {
    /// True when every vehicle docks with no holds (Assumption 3.1 holds).
    pub fn feasible(&self) -> bool {
        self.unplanned.is_empty() && self.total_holds() == 0
    }

    pub fn total_holds(&self) -> u64 {
        self.paths.iter().map(|p| u64::from(p.holds())).sum()
    }

    /// The path of a vehicle, by sysid.
    pub fn path(&self, sysid: u32) -> Option<&VehiclePath> {
        self.paths.iter().find(|p| p.sysid == sysid)
    }

    /// The last dock step of the plan (0 when nothing is planned).
    pub fn horizon(&self) -> u32 {
        self.paths.iter().map(|p| p.dock_step()).max().unwrap_or(0)
    }
}

/// Bad planner input. Blocked fleets are not errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("the fleet is empty: at least one [[vehicle]] is needed")]
    EmptyFleet,
    #[error("sysid {sysid} is used by more than one vehicle")]
    DuplicateSysid { sysid: u32 },
    #[error("vehicles {sysids:?} start in the same cell {cell}")]
    SharedCell { cell: Cell, sysids: Vec<u32> },
    #[error("vehicle {sysid} starts at {cell}, more than {max} cells from the terminal")]
    OutOfRange { sysid: u32, cell: Cell, max: i64 },
    #[error(
        "internal error: at level {level} the path construction and Assumption 3.1 disagree \
         (paths found: {exact_feasible}, rule satisfied: {rule_feasible})"
    )]
    SolverDisagreement {
        level: u32,
        exact_feasible: bool,
        rule_feasible: bool,
    },
}

/// Rejects what no plan can be made for: an empty fleet, duplicate sysids,
/// two vehicles in one cell, coordinates off the grid.
pub fn validate_fleet(fleet: &[Vehicle]) -> Result<(), PlanError> {
    if fleet.is_empty() {
        return Err(PlanError::EmptyFleet);
    }
    let mut sysids = HashSet::with_capacity(fleet.len());
    let mut cells: HashSet<Cell> = HashSet::with_capacity(fleet.len());
    for v in fleet {
        if i64::from(v.cell.x).abs() > MAX_COORD_CELLS
            || i64::from(v.cell.y).abs() > MAX_COORD_CELLS
        {
            return Err(PlanError::OutOfRange {
                sysid: v.sysid,
                cell: v.cell,
                max: MAX_COORD_CELLS,
            });
        }
        if !sysids.insert(v.sysid) {
            return Err(PlanError::DuplicateSysid { sysid: v.sysid });
        }
        if !cells.insert(v.cell) {
            let mut sysids: Vec<u32> = fleet
                .iter()
                .filter(|w| w.cell == v.cell)
                .map(|w| w.sysid)
                .collect();
            sysids.sort_unstable();
            return Err(PlanError::SharedCell {
                cell: v.cell,
                sysids,
            });
        }
    }
    Ok(())
}

/// Plans with the default options and the given policy.
pub fn plan(fleet: &[Vehicle], policy: Policy) -> Result<DiscretePlan, PlanError> {
    plan_with(
        fleet,
        &PlanOptions {
            policy,
            ..PlanOptions::default()
        },
    )
}

/// Level 2 planning.
///
/// Levels never interact without holds (at step k a vehicle from level d is
/// on level d − k), so each level is solved alone; the levels that satisfy
/// Assumption 3.1 get two-leg geodesics with no holds. Under `refuse` the
/// others are reported and left out; under `hold` the whole fleet is planned
/// together by [`hold::plan_holds`], because a holding vehicle occupies a
/// cell that vehicles from higher levels pass through.
pub fn plan_with(fleet: &[Vehicle], opts: &PlanOptions) -> Result<DiscretePlan, PlanError> {
    validate_fleet(fleet)?;
    let (docked, mut active): (Vec<Vehicle>, Vec<Vehicle>) =
        fleet.iter().partition(|v| v.cell == TERMINAL);
    active.sort_unstable_by_key(|v| (v.cell.level(), v.sysid));
    let mut docked = docked;
    docked.sort_unstable_by_key(|v| v.sysid);

    let blocked = check_assumption(&active);
    let mut paths = Vec::with_capacity(active.len());
    let mut unplanned = Vec::new();
    let mut hold_method = None;

    if opts.policy == Policy::Hold && !blocked.is_empty() {
        let (p, m) = hold::plan_holds(&active, opts);
        paths = p;
        hold_method = Some(m);
    } else {
        let blocked_levels: HashSet<u32> = blocked.iter().map(|v| v.level).collect();
        for group in active.chunk_by(|a, b| a.cell.level() == b.cell.level()) {
            let level = group[0].cell.level();
            let rule_ok = !blocked_levels.contains(&level);
            match opts.solver {
                Solver::Rule => {
                    if rule_ok {
                        let ps = assumption::constructive_paths(group).ok_or(
                            PlanError::SolverDisagreement {
                                level,
                                exact_feasible: false,
                                rule_feasible: true,
                            },
                        )?;
                        paths.extend(ps);
                    } else {
                        unplanned.extend_from_slice(group);
                    }
                }
                Solver::Exact => {
                    let cells: Vec<Cell> = group.iter().map(|v| v.cell).collect();
                    match exact::solve_level(&cells) {
                        exact::LevelSolution::Paths(ps) if rule_ok => {
                            for (v, cells) in group.iter().zip(ps) {
                                paths.push(VehiclePath::from_cells(v.sysid, &cells));
                            }
                        }
                        exact::LevelSolution::Blocked { .. } if !rule_ok => {
                            unplanned.extend_from_slice(group);
                        }
                        sol => {
                            return Err(PlanError::SolverDisagreement {
                                level,
                                exact_feasible: matches!(sol, exact::LevelSolution::Paths(_)),
                                rule_feasible: rule_ok,
                            });
                        }
                    }
                }
            }
        }
    }
    Ok(DiscretePlan {
        policy: opts.policy,
        paths,
        docked,
        blocked,
        unplanned,
        hold_method,
    })
}

/// Small constructors shared by the Level 2 unit tests.
#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    pub fn v(sysid: u32, x: i32, y: i32) -> Vehicle {
        Vehicle {
            sysid,
            cell: Cell::new(x, y),
        }
    }

    /// A plan made of `paths` alone, to feed P2 directly.
    pub fn plan_of(policy: Policy, paths: Vec<VehiclePath>) -> DiscretePlan {
        DiscretePlan {
            policy,
            paths,
            docked: vec![],
            blocked: vec![],
            unplanned: vec![],
            hold_method: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use test_util::v;

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert_eq!(plan(&[], Policy::Refuse), Err(PlanError::EmptyFleet));
        assert_eq!(
            plan(&[v(1, 1, 2), v(1, 2, 2)], Policy::Refuse),
            Err(PlanError::DuplicateSysid { sysid: 1 })
        );
        let e = plan(&[v(1, 1, 2), v(2, 3, 3), v(3, 1, 2)], Policy::Hold).unwrap_err();
        assert_eq!(
            e,
            PlanError::SharedCell {
                cell: Cell::new(1, 2),
                sysids: vec![1, 3]
            }
        );
        assert!(e.to_string().contains("(1, 2)"));
        assert!(matches!(
            plan(&[v(1, i32::MAX, 0)], Policy::Refuse),
            Err(PlanError::OutOfRange { .. })
        ));
    }

    #[test]
    fn docked_vehicles_are_left_out() {
        let p = plan(&[v(9, 0, 0), v(2, 0, 2)], Policy::Refuse).unwrap();
        assert_eq!(p.docked, vec![v(9, 0, 0)]);
        assert_eq!(p.paths.len(), 1);
        assert!(p2(&p).ok());
        let only = plan(&[v(9, 0, 0)], Policy::Hold).unwrap();
        assert!(only.paths.is_empty() && p2(&only).ok() && only.feasible());
    }

    #[test]
    fn refuse_plans_the_unblocked_levels() {
        // Level 3: three vehicles in the closed NE quadrant (Figure 1a);
        // level 2: two vehicles, fine.
        let fleet = [v(1, 3, 0), v(2, 2, 1), v(3, 1, 2), v(4, -2, 0), v(5, 0, -2)];
        let p = plan(&fleet, Policy::Refuse).unwrap();
        assert!(!p.feasible());
        assert_eq!(p.blocked.len(), 1);
        assert_eq!(p.blocked[0].level, 3);
        assert_eq!(p.blocked[0].rule, Rule::Quadrant);
        assert_eq!(p.blocked[0].vehicles, vec![1, 2, 3]);
        assert_eq!(p.unplanned.len(), 3);
        assert_eq!(p.paths.len(), 2);
        let r = p2(&p);
        assert!(r.violations.is_empty() && !r.ok());
        assert_eq!(r.unplanned, vec![1, 2, 3]);
    }

    #[test]
    fn exact_and_rule_solvers_give_valid_plans() {
        let fleet = [
            v(1, 3, 0),
            v(2, 2, 1),
            v(3, -1, 2),
            v(4, -2, -1),
            v(5, 0, 1),
        ];
        for solver in [Solver::Rule, Solver::Exact] {
            let p = plan_with(
                &fleet,
                &PlanOptions {
                    solver,
                    ..PlanOptions::default()
                },
            )
            .unwrap();
            assert!(p.feasible(), "{solver:?}");
            let r = p2(&p);
            assert!(r.ok(), "{solver:?}: {r:?}");
        }
    }

    /// The cells of one level, counter-clockwise from (d, 0).
    fn level_cells(d: i32) -> Vec<Cell> {
        let mut out = Vec::new();
        for i in 0..d {
            out.push(Cell::new(d - i, i));
            out.push(Cell::new(-i, d - i));
            out.push(Cell::new(-(d - i), -i));
            out.push(Cell::new(i, -(d - i)));
        }
        out
    }

    fn check_subset(cells: &[Cell]) {
        let fleet: Vec<Vehicle> = cells
            .iter()
            .enumerate()
            .map(|(i, &c)| Vehicle {
                sysid: i as u32 + 1,
                cell: c,
            })
            .collect();
        let rule_ok = check_assumption(&fleet).is_empty();
        let exact = exact::solve_level(cells);
        assert_eq!(
            rule_ok,
            matches!(exact, exact::LevelSolution::Paths(_)),
            "{cells:?}: {exact:?}"
        );
        let mk = |paths| DiscretePlan {
            policy: Policy::Refuse,
            paths,
            docked: vec![],
            blocked: vec![],
            unplanned: vec![],
            hold_method: None,
        };
        if let exact::LevelSolution::Paths(ps) = exact {
            let paths = fleet
                .iter()
                .zip(&ps)
                .map(|(v, c)| VehiclePath::from_cells(v.sysid, c))
                .collect();
            let r = p2(&mk(paths));
            assert!(r.ok() && r.total_holds == 0, "exact {cells:?}: {r:?}");
            let paths =
                assumption::constructive_paths(&fleet).expect("rule ok but no construction");
            let r = p2(&mk(paths));
            assert!(r.ok() && r.total_holds == 0, "rule {cells:?}: {r:?}");
        } else {
            assert!(assumption::constructive_paths(&fleet).is_none());
        }
    }

    #[test]
    fn rule_agrees_with_exact_on_every_subset_of_levels_1_to_4() {
        let mut checked = 0;
        for d in 1..=4 {
            let all = level_cells(d);
            assert_eq!(all.len(), 4 * d as usize);
            for mask in 1u32..(1 << all.len()) {
                let cells: Vec<Cell> = (0..all.len())
                    .filter(|&i| mask >> i & 1 == 1)
                    .map(|i| all[i])
                    .collect();
                check_subset(&cells);
                checked += 1;
            }
        }
        assert_eq!(checked, 15 + 255 + 4095 + 65535);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 300,
            // Deterministic: the same cases on every run and machine.
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d61_7664_6f63_6b32),
            ..proptest::prelude::ProptestConfig::default()
        })]

        /// Larger levels: random subsets of up to 7 cells of levels 5..=40.
        #[test]
        fn rule_agrees_with_exact_on_larger_levels(
            d in 5i32..=40,
            picks in proptest::collection::vec(0usize..160, 1..=7),
        ) {
            let all = level_cells(d);
            let mut cells: Vec<Cell> = picks.iter().map(|&i| all[i % all.len()]).collect();
            cells.sort();
            cells.dedup();
            check_subset(&cells);
        }

        /// Whole random fleets: refuse plans exactly the levels the rule
        /// accepts, with the rule and the exact solver alike, and P2 holds on
        /// everything planned.
        #[test]
        fn refuse_on_random_fleets(seed in 0u64..1_000_000, count in 1usize..60, radius in 1u32..12) {
            let fleet = fleets::random_fleet(seed, count, radius);
            let rule = plan_with(&fleet, &PlanOptions::default()).unwrap();
            let exact = plan_with(&fleet, &PlanOptions { solver: Solver::Exact, ..PlanOptions::default() }).unwrap();
            for p in [&rule, &exact] {
                let r = p2_for_fleet(p, &fleet);
                proptest::prop_assert!(r.violations.is_empty(), "{:?}", r);
                proptest::prop_assert_eq!(p.paths.len() + p.unplanned.len() + p.docked.len(), fleet.len());
                let blocked: HashSet<u32> = p.blocked.iter().map(|b| b.level).collect();
                proptest::prop_assert!(p.unplanned.iter().all(|v| blocked.contains(&v.cell.level())));
                proptest::prop_assert!(p.paths.iter().all(|v| !blocked.contains(&v.start.level())));
            }
            proptest::prop_assert_eq!(&rule.unplanned, &exact.unplanned);
        }
    }
}
