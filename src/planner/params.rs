//! The config mapped onto the core's parameters: Level 1's [`Params`] and
//! the start-state planner's [`StartParams`] (which computes what each
//! spline asks of its vehicle, `StartPlan::demands`).
//!
//! Depends on `config` and `hierarchy`; pure.

use crate::config::Config;
use crate::hierarchy::discrete::Policy;
use crate::hierarchy::spline::Params;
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
