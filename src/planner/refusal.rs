//! Why the pipeline refuses to certify a plan, as data: blocked, unsafe
//! or beyond the vehicles' limits, each with the sysids concerned.
//! Level 1's errors count vehicles by their position in the planning
//! order; here they are named by sysid.
//!
//! Depends on `hierarchy`; pure.

use crate::hierarchy::capability::{CapabilityError, Excess};
use crate::hierarchy::discrete::Policy;
use crate::hierarchy::separation::P1Violation;
use crate::hierarchy::spline::{FleetError, SplineError};

/// Why no plan is certified.
#[derive(Debug, Clone, thiserror::Error)]
pub enum Refusal {
    /// Level 2 left vehicles unplanned (Assumption 3.1 fails under
    /// `refuse`).
    #[error("blocked under policy {policy}: {}", levels.join("; "))]
    Blocked {
        policy: Policy,
        /// The vehicles not planned.
        sysids: Vec<u32>,
        /// Each blocked level, in words.
        levels: Vec<String>,
    },
    /// A predicate fails (P2, P1, the settle phase) or no safe plan exists
    /// from the fleet's state (Level 1 infeasible, a crowded cell, a pair
    /// closing).
    #[error("{why}")]
    Unsafe { sysids: Vec<u32>, why: String },
    /// The plan asks more than the vehicles can fly.
    #[error("{capability}")]
    BeyondLimits {
        sysids: Vec<u32>,
        capability: CapabilityError,
    },
}

impl Refusal {
    /// The vehicles concerned.
    pub fn sysids(&self) -> &[u32] {
        match self {
            Refusal::Blocked { sysids, .. }
            | Refusal::Unsafe { sysids, .. }
            | Refusal::BeyondLimits { sysids, .. } => sysids,
        }
    }

    pub(super) fn beyond_limits(capability: CapabilityError) -> Refusal {
        let sysids = capability
            .excesses
            .iter()
            .map(|x| match x {
                Excess::Speed { sysid, .. } | Excess::Accel { sysid, .. } => *sysid,
            })
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        Refusal::BeyondLimits { sysids, capability }
    }
}

/// A P1 violation in words, naming vehicles by sysid (`sysid_of` maps a
/// position in the planning order to its sysid).
pub fn p1_text(v: &P1Violation, sysid_of: &dyn Fn(usize) -> u32) -> String {
    match v {
        P1Violation::Passage {
            vehicle,
            k,
            at,
            cell,
            radius,
        } => format!(
            "vehicle {}: at step {k} it is at {at:?}, not inside the disc of radius {radius} around {cell:?}",
            sysid_of(*vehicle)
        ),
        P1Violation::NotMonotone {
            vehicle,
            axis,
            t,
            velocity,
        } => format!(
            "vehicle {}: axis {axis} moves away from the terminal at t = {t} (velocity {velocity})",
            sysid_of(*vehicle)
        ),
        P1Violation::Length {
            vehicle,
            pieces_end,
            steps,
        } => format!(
            "vehicle {}: the path has {pieces_end} steps but {steps} waypoint steps",
            sysid_of(*vehicle)
        ),
        P1Violation::TooClose {
            i,
            j,
            t,
            distance,
            required,
        } => format!(
            "vehicles {} and {} come within {distance:.4} cells at t = {t:.4} steps; ρ + 2ε = {required}",
            sysid_of(*i),
            sysid_of(*j)
        ),
    }
}

fn spline_text(e: &SplineError, sysid: u32) -> String {
    match e {
        SplineError::BadInput { what, .. } => format!("vehicle {sysid}: {what}"),
        SplineError::Infeasible { reason, .. } => format!("vehicle {sysid}: infeasible: {reason}"),
        SplineError::Solver {
            status, context, ..
        } => format!("vehicle {sysid}: the convex solver stopped with status {status} ({context})"),
    }
}

/// The positions in the planning order a Level 1 error names, sorted, once
/// each (the order `hierarchy::start` lists the sysids of
/// `StartError::Level1` in).
fn culprits(e: &FleetError) -> Vec<usize> {
    let mut v: Vec<usize> = match e {
        FleetError::Spline(
            SplineError::BadInput { vehicle, .. }
            | SplineError::Infeasible { vehicle, .. }
            | SplineError::Solver { vehicle, .. },
        )
        | FleetError::CutInfeasible { vehicle, .. } => return vec![*vehicle],
        FleetError::NotSeparated { i, j, .. } => return vec![*i, *j],
        FleetError::Unsafe(vs) => vs
            .iter()
            .flat_map(|v| match v {
                P1Violation::Passage { vehicle, .. }
                | P1Violation::NotMonotone { vehicle, .. }
                | P1Violation::Length { vehicle, .. } => vec![*vehicle],
                P1Violation::TooClose { i, j, .. } => vec![*i, *j],
            })
            .collect(),
        FleetError::BadRho(_) => vec![],
    };
    v.sort_unstable();
    v.dedup();
    v
}

/// A Level 1 failure from the start-state planner in words, naming its
/// vehicles by sysid: `sysids` are the culprits' sysids as
/// `StartError::Level1` lists them.
pub fn level1_text(e: &FleetError, sysids: &[u32]) -> String {
    let positions = culprits(e);
    let sysid_of = |i: usize| {
        positions
            .iter()
            .position(|&p| p == i)
            .and_then(|k| sysids.get(k))
            .copied()
            .unwrap_or(i as u32)
    };
    match e {
        FleetError::Spline(s) => spline_text(s, sysid_of(culprits(e)[0])),
        FleetError::CutInfeasible { vehicle, source } => format!(
            "vehicle {}: separation cuts made it infeasible: {}",
            sysid_of(*vehicle),
            spline_text(source, sysid_of(*vehicle))
        ),
        FleetError::NotSeparated {
            required,
            rounds,
            i,
            j,
            t,
            distance,
        } => format!(
            "separation rho + 2 epsilon = {required} could not be met after {rounds} rounds: vehicles {} and {} \
             at t = {t:.4} steps are {distance:.4} cells apart",
            sysid_of(*i),
            sysid_of(*j)
        ),
        FleetError::Unsafe(vs) => format!(
            "the Level 1 plan fails P1: {}",
            vs.iter()
                .map(|v| p1_text(v, &sysid_of))
                .collect::<Vec<_>>()
                .join("; ")
        ),
        FleetError::BadRho(_) => e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Level 1 counts vehicles by their position in the planning order;
    /// the refusal names them by sysid (one vehicle, sysid 42, was
    /// "vehicle 0").
    #[test]
    fn level1_failures_name_vehicles_by_sysid() {
        let e = FleetError::Spline(SplineError::Infeasible {
            vehicle: 0,
            reason: "no monotone spline".into(),
        });
        let t = level1_text(&e, &[42]);
        assert_eq!(t, "vehicle 42: infeasible: no monotone spline");
        let e = FleetError::NotSeparated {
            required: 0.4,
            rounds: 40,
            i: 1,
            j: 0,
            t: 2.0,
            distance: 0.3,
        };
        // i = 1 is listed first: sysid 7; j = 0: sysid 9.
        assert!(level1_text(&e, &[7, 9]).contains("vehicles 7 and 9 "));
        let e = FleetError::Unsafe(vec![
            P1Violation::TooClose {
                i: 2,
                j: 0,
                t: 1.0,
                distance: 0.1,
                required: 0.4,
            },
            P1Violation::Length {
                vehicle: 1,
                pieces_end: 3.0,
                steps: 4,
            },
        ]);
        // Culprits sorted by position 0, 1, 2 → sysids 5, 6, 8.
        let t = level1_text(&e, &[5, 6, 8]);
        assert!(t.contains("vehicles 8 and 5 come within"), "{t}");
        assert!(t.contains("vehicle 6: the path has"), "{t}");
    }
}
