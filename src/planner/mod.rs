//! The one planning pipeline: a fleet's state (configured or measured:
//! positions, velocities, sysids) and the config → Level 2, P2, Level 1,
//! P1 (with the settle phase) and the vehicles' limits → a
//! [`CertifiedPlan`] or a typed [`Refusal`]. `plan`, `run`, `demo` and
//! `replay` all plan through [`plan`]; `report` only renders its result.
//!
//! - `state`: the fleet state at plan time 0 ([`StartState`], the
//!   configured start positions, the measured fleet);
//! - `params`: the config mapped onto the core's parameters;
//! - `level1`: Level 1 alone for a given discrete plan (benches, tests);
//! - `certified`: [`Planning`] (what was made) and [`CertifiedPlan`] (what
//!   may be flown; only [`plan`] constructs one);
//! - `refusal`: [`Refusal`], the reasons as data, vehicles named by sysid.
//!
//! Depends on `config` and `hierarchy`; pure (no I/O, no clock). Knows no
//! exit codes: the CLI maps a refusal to one.

mod certified;
mod level1;
mod params;
mod refusal;
mod state;

pub use certified::{CertifiedPlan, Planning, WideSysid};
pub use level1::{plan_level1, problems};
pub use params::{params, start_params};
pub use refusal::{Refusal, level1_text, p1_text};
pub use state::{StartState, measured, start_positions, starts_at_rest};

use crate::config::Config;
use crate::hierarchy::discrete::{self, Policy};
use crate::hierarchy::spline::{FleetError, SplineError};
use crate::hierarchy::start::{self, Measured, StartError};

/// What [`plan`] ends with when the fleet could be planned at all.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Every check passed: this plan may be flown.
    Certified(CertifiedPlan),
    /// Every vehicle is in the terminal cell already: nothing to plan.
    Docked(Planning),
    /// A plan was made (to be looked at) but is not certified.
    Refused {
        planning: Planning,
        refusal: Refusal,
    },
}

impl Outcome {
    /// The plan as made, whatever the verdict.
    pub fn planning(&self) -> &Planning {
        match self {
            Outcome::Certified(c) => c.planning(),
            Outcome::Docked(p) | Outcome::Refused { planning: p, .. } => p,
        }
    }
}

/// Why [`plan`] made no plan at all.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PlannerError {
    /// Bad input (a duplicate sysid, a NaN, a vehicle out of range) or a
    /// solver failure, as the start-state planner reports it.
    #[error(transparent)]
    Start(StartError),
    /// No safe plan exists from the fleet's state.
    #[error(transparent)]
    Refused(Refusal),
}

/// Plans `fleet` under `cfg` and `policy`: Level 2 and the settle phase,
/// P2 (with the fleet-level checks), Level 1 and P1, then the vehicles'
/// limits (`cfg.limits`). A plan that passes everything comes back
/// certified; one that fails comes back with its refusal, to be rendered.
pub fn plan(cfg: &Config, policy: Policy, fleet: &[Measured]) -> Result<Outcome, PlannerError> {
    let sp = start::plan_from_states(fleet, &start_params(cfg, policy)).map_err(refuse_start)?;
    let p2 = discrete::p2_for_fleet(&sp.plan, &sp.fleet);
    let planning = Planning { start: sp, p2 };
    let refused = |planning: Planning, refusal: Refusal| Ok(Outcome::Refused { planning, refusal });
    if !planning.p2.violations.is_empty() {
        let mut sysids: Vec<u32> = planning
            .p2
            .violations
            .iter()
            .flat_map(violation_sysids)
            .collect();
        sysids.sort_unstable();
        sysids.dedup();
        let why = planning.p2.verdict();
        return refused(planning, Refusal::Unsafe { sysids, why });
    }
    let plan = planning.plan();
    if !plan.unplanned.is_empty() {
        let refusal = Refusal::Blocked {
            policy: plan.policy,
            sysids: plan.unplanned.iter().map(|v| v.sysid).collect(),
            levels: plan.blocked.iter().map(|b| b.to_string()).collect(),
        };
        return refused(planning, refusal);
    }
    if plan.paths.is_empty() {
        return Ok(Outcome::Docked(planning));
    }
    let Some((_, level1)) = planning.level1() else {
        let sysids = plan.paths.iter().map(|p| p.sysid).collect();
        let why = "Level 2 planned the fleet but Level 1 made no plan".to_string();
        return refused(planning, Refusal::Unsafe { sysids, why });
    };
    if !level1.p1.holds() {
        let sysid_of = |i: usize| plan.paths[i].sysid;
        let why = format!(
            "P1 fails: {}",
            level1
                .p1
                .violations
                .iter()
                .map(|v| p1_text(v, &sysid_of))
                .collect::<Vec<_>>()
                .join("; ")
        );
        let sysids = plan.paths.iter().map(|p| p.sysid).collect();
        return refused(planning, Refusal::Unsafe { sysids, why });
    }
    if let Some(settle) = &planning.start.p1
        && !settle.holds()
    {
        let why = "the settle phase fails its predicate".to_string();
        let sysids = plan.paths.iter().map(|p| p.sysid).collect();
        return refused(planning, Refusal::Unsafe { sysids, why });
    }
    if let Some(e) = planning.start.capability.clone() {
        return refused(planning, Refusal::beyond_limits(e));
    }
    Ok(Outcome::Certified(CertifiedPlan::certified(planning)))
}

/// The sysids a P2 violation names.
fn violation_sysids(v: &discrete::P2Violation) -> Vec<u32> {
    use discrete::P2Violation as V;
    match v {
        V::DuplicateSysid { sysid }
        | V::BadStep { sysid, .. }
        | V::AfterDock { sysid, .. }
        | V::NotDocked { sysid, .. }
        | V::DockedOutside { sysid, .. }
        | V::Missing { sysid, .. }
        | V::Foreign { sysid, .. } => vec![*sysid],
        V::Conflict { sysids, .. } => sysids.clone(),
    }
}

/// The start-state planner's errors: those that say no safe plan exists
/// become refusals (Level 1 named by sysid); bad input stays an error.
fn refuse_start(e: StartError) -> PlannerError {
    match e {
        StartError::Level1 { sysids, source } => match source {
            FleetError::Spline(SplineError::BadInput { .. }) | FleetError::BadRho(_) => {
                PlannerError::Start(StartError::Level1 { sysids, source })
            }
            source => {
                let why = format!("Level 1: {}", level1_text(&source, &sysids));
                PlannerError::Refused(Refusal::Unsafe { sysids, why })
            }
        },
        StartError::Crowded { ref sysids, .. } => PlannerError::Refused(Refusal::Unsafe {
            sysids: sysids.clone(),
            why: e.to_string(),
        }),
        StartError::Closing { sysids, .. } => PlannerError::Refused(Refusal::Unsafe {
            sysids: sysids.to_vec(),
            why: e.to_string(),
        }),
        StartError::Settle { .. } => PlannerError::Refused(Refusal::Unsafe {
            sysids: Vec::new(),
            why: e.to_string(),
        }),
        e => PlannerError::Start(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn configured(cfg: &Config) -> Vec<Measured> {
        measured(&cfg.fleet().unwrap(), &starts_at_rest(cfg))
    }

    /// The default fleet is certified; its splines are the plan's vehicles.
    #[test]
    fn the_default_fleet_is_certified() {
        let cfg = Config::load(None, None).unwrap();
        let Outcome::Certified(c) = plan(&cfg, cfg.plan.policy, &configured(&cfg)).unwrap() else {
            panic!("not certified")
        };
        let sysids: Vec<u32> = c.splines().map(|(s, _)| s).collect();
        assert_eq!(sysids.len(), cfg.vehicles.len());
        assert!(c.p2().ok() && c.fleet_plan().p1.holds());
    }

    /// An identity wider than a sysid is planned and certified offline; only
    /// the MAVLink view of the plan refuses it, naming it.
    #[test]
    fn a_wide_id_is_certified_but_has_no_mavlink_view() {
        let mut cfg = Config::load(None, None).unwrap();
        let narrow = cfg.clone();
        cfg.vehicles[0].sysid = 300;
        let Outcome::Certified(c) = plan(&cfg, cfg.plan.policy, &configured(&cfg)).unwrap() else {
            panic!("not certified")
        };
        assert!(c.splines().any(|(s, _)| s == 300));
        assert_eq!(c.mavlink_splines().unwrap_err(), WideSysid { id: 300 });
        let Outcome::Certified(c) =
            plan(&narrow, narrow.plan.policy, &configured(&narrow)).unwrap()
        else {
            panic!("not certified")
        };
        let wide: Vec<u32> = c.splines().map(|(s, _)| s).collect();
        let live: Vec<u32> = c
            .mavlink_splines()
            .unwrap()
            .iter()
            .map(|(s, _)| u32::from(*s))
            .collect();
        assert_eq!(live, wide);
    }

    /// A blocked level under `refuse` is a refusal naming the unplanned
    /// vehicles; limits the plan exceeds are another.
    #[test]
    fn blocked_and_beyond_limits_are_refusals_with_sysids() {
        let cfg = Config::load(None, Some("fig1a-quadrant")).unwrap();
        match plan(&cfg, Policy::Refuse, &configured(&cfg)).unwrap() {
            Outcome::Refused {
                planning,
                refusal: Refusal::Blocked { sysids, .. },
            } => {
                let unplanned: Vec<u32> =
                    planning.plan().unplanned.iter().map(|v| v.sysid).collect();
                assert!(!sysids.is_empty());
                assert_eq!(sysids, unplanned);
            }
            other => panic!("{other:?}"),
        }
        let mut slow = Config::load(None, None).unwrap();
        slow.limits.max_speed_mps = 1.0;
        match plan(&slow, slow.plan.policy, &configured(&slow)).unwrap() {
            Outcome::Refused {
                refusal: r @ Refusal::BeyondLimits { .. },
                ..
            } => assert!(!r.sysids().is_empty()),
            other => panic!("{other:?}"),
        }
    }

    /// `plan` printed a Level 1 failure of one vehicle, sysid 42, as
    /// "vehicle 0: infeasible ..." (its position in the planning order).
    #[test]
    fn a_level1_refusal_names_the_sysid_not_the_position() {
        let e = StartError::Level1 {
            sysids: vec![42],
            source: FleetError::Spline(SplineError::Infeasible {
                vehicle: 0,
                reason: "no monotone spline".into(),
            }),
        };
        assert!(e.to_string().contains("vehicle 0: infeasible"));
        let t = refuse_start(e).to_string();
        assert!(t.contains("vehicle 42: infeasible"), "{t}");
        assert!(!t.contains("vehicle 0"), "{t}");
    }
}
