//! The config mapped onto the core's parameters: Level 1's [`Params`], the
//! start-state planner's [`StartParams`], and what each spline asks of its
//! vehicle on the configured grid.
//!
//! Depends on `config` and `hierarchy`; pure.

use crate::config::Config;
use crate::hierarchy::capability::Demand;
use crate::hierarchy::discrete::{DiscretePlan, Policy};
use crate::hierarchy::spline::{FleetPlan, Params};
use crate::hierarchy::start::StartParams;

/// Level 1 parameters from the config.
pub fn params(cfg: &Config) -> Params {
    Params {
        tau: cfg.spline.tau,
        epsilon: cfg.safety.epsilon_cells,
        end: cfg.spline.end,
        ramp_steps: cfg.spline.ramp_steps(cfg.grid.step_s),
    }
}

/// The start-state planner's parameters from the config.
pub fn start_params(cfg: &Config, policy: Policy) -> StartParams {
    StartParams {
        policy,
        level1: params(cfg),
        rho_cells: cfg.safety.rho_cells,
        limits: cfg.limits,
        cell_m: cfg.grid.cell_m,
        step_s: cfg.grid.step_s,
    }
}

/// What every planned vehicle's spline asks of it on the configured grid,
/// in the plan's order.
pub fn demands(cfg: &Config, plan: &DiscretePlan, fleet: &FleetPlan) -> Vec<Demand> {
    plan.paths
        .iter()
        .zip(&fleet.solutions)
        .map(|(p, s)| Demand::of(p.sysid, &s.spline, cfg.grid.cell_m, cfg.grid.step_s))
        .collect()
}
