//! What the pipeline made of a fleet ([`Planning`]: the start plan and the
//! P2 report, to render whatever the verdict) and the one type that may be
//! flown: [`CertifiedPlan`], a planning that passed P2, P1 (with the settle
//! phase) and the vehicles' limits.
//!
//! Only [`super::plan`] constructs a `CertifiedPlan` (its field is private
//! and it has no public constructor); mission building and setpoint
//! streaming take nothing else, so an uncertified plan cannot be flown.
//!
//! Depends on `hierarchy`; pure.

use crate::hierarchy::capability::Demand;
use crate::hierarchy::discrete::{DiscretePlan, P2Report};
use crate::hierarchy::spline::{FleetPlan, Problem, Spline};
use crate::hierarchy::start::StartPlan;

/// The pipeline's work on a fleet, certified or not: everything the
/// print-out, the JSON documents and the run report show.
#[derive(Debug, Clone)]
pub struct Planning {
    /// Level 2 (with the start states, the settle phase and Level 1 when
    /// Level 2 planned everyone).
    pub start: StartPlan,
    /// P2 on the discrete plan, with the fleet-level checks (every sysid
    /// once, planned, docked or unplanned).
    pub p2: P2Report,
}

impl Planning {
    pub fn plan(&self) -> &DiscretePlan {
        &self.start.plan
    }

    /// Level 1 as planned (`None` when Level 2 planned nobody or is
    /// blocked).
    pub fn level1(&self) -> Option<&(Vec<Problem>, FleetPlan)> {
        self.start.level1.as_ref()
    }
}

/// A plan that satisfies P2, P1 and the vehicles' limits: the only plan
/// that may be flown.
#[derive(Debug, Clone)]
pub struct CertifiedPlan {
    planning: Planning,
}

impl CertifiedPlan {
    /// Only for [`super::plan`], after every check passed; `planning` has
    /// Level 1.
    pub(super) fn certified(planning: Planning) -> CertifiedPlan {
        debug_assert!(planning.start.level1.is_some());
        CertifiedPlan { planning }
    }

    pub fn planning(&self) -> &Planning {
        &self.planning
    }

    pub fn plan(&self) -> &DiscretePlan {
        &self.planning.start.plan
    }

    pub fn p2(&self) -> &P2Report {
        &self.planning.p2
    }

    pub fn start(&self) -> &StartPlan {
        &self.planning.start
    }

    fn level1(&self) -> &(Vec<Problem>, FleetPlan) {
        self.planning
            .start
            .level1
            .as_ref()
            .expect("a certified plan has Level 1")
    }

    /// The Level 1 problems, in the plan's order.
    pub fn problems(&self) -> &[Problem] {
        &self.level1().0
    }

    /// The certified splines and the P1 report, in the plan's order.
    pub fn fleet_plan(&self) -> &FleetPlan {
        &self.level1().1
    }

    /// What each certified spline asks of its vehicle, in the plan's order
    /// (computed once, by the start-state planner).
    pub fn demands(&self) -> &[Demand] {
        &self.planning.start.demands
    }

    /// Every planned vehicle's sysid and spline, in the plan's order.
    pub fn splines(&self) -> impl Iterator<Item = (u32, &Spline)> {
        self.plan()
            .paths
            .iter()
            .zip(&self.fleet_plan().solutions)
            .map(|(p, s)| (p.sysid, &s.spline))
    }

    /// [`Self::splines`] with each identity as a MAVLink system id, for a
    /// live link: an offline plan may name identities wider than a u8,
    /// which no link can address (the first such is the error).
    pub fn mavlink_splines(&self) -> Result<Vec<(u8, &Spline)>, WideSysid> {
        self.splines()
            .map(|(id, s)| {
                u8::try_from(id)
                    .ok()
                    .filter(|&sysid| sysid >= 1)
                    .map(|sysid| (sysid, s))
                    .ok_or(WideSysid { id })
            })
            .collect()
    }
}

/// A planned identity that is no MAVLink system id (1..=255).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "vehicle {id} is beyond a MAVLink system id (1..=255): a plan for it can be made, not flown"
)]
pub struct WideSysid {
    pub id: u32,
}
