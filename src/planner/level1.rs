//! Level 1 alone for a given discrete plan: one problem per planned
//! vehicle and the fleet solve. [`super::plan`] gets its Level 1 from the
//! start-state planner; this is for callers that hold a discrete plan
//! already (benches, tests).
//!
//! Depends on `config` and `hierarchy::{discrete, spline}`; pure.

use std::collections::HashMap;

use super::state::StartState;
use crate::config::Config;
use crate::hierarchy::discrete::DiscretePlan;
use crate::hierarchy::spline::{FleetError, FleetPlan, Problem, solve_fleet};

/// One Level 1 problem per planned vehicle, in the plan's order: waypoints
/// are the discrete path's cell centres, the start from `starts` (a vehicle
/// missing there starts at rest at its first cell's centre).
pub fn problems(plan: &DiscretePlan, starts: &HashMap<u32, StartState>) -> Vec<Problem> {
    plan.paths
        .iter()
        .map(|path| {
            let waypoints: Vec<[f64; 2]> = path.cells().map(|c| c.centre()).collect();
            let (p0, v0) = starts
                .get(&path.sysid)
                .map_or((waypoints[0], [0.0, 0.0]), |s| {
                    (s.pos_cells, s.vel_cells_per_step)
                });
            Problem { waypoints, p0, v0 }
        })
        .collect()
}

/// Plans Level 1 for the discrete plan from the given start states; `None`
/// if nothing is to be planned.
pub fn plan_level1(
    cfg: &Config,
    plan: &DiscretePlan,
    starts: &HashMap<u32, StartState>,
) -> Result<Option<(Vec<Problem>, FleetPlan)>, FleetError> {
    if plan.paths.is_empty() {
        return Ok(None);
    }
    let problems = problems(plan, starts);
    let fleet = solve_fleet(&problems, &super::params(cfg), cfg.safety.rho_cells)?;
    Ok(Some((problems, fleet)))
}
