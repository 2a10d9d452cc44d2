//! Def. 2.2 on a recording: against a run report's plan or from the grid
//! alone, what the audit cannot use, and each violation with its times.

use std::collections::BTreeMap;

use crate::hierarchy::discrete::DiscretePlan;
use crate::hierarchy::flight::{P0Params, P0Report, P0Violation, grid_alone, p0_clocks};
use crate::hierarchy::grid::{TERMINAL, z_enu};

use super::*;

/// Height above home under which a disarmed vehicle counts as landed,
/// metres (a landed ArduPilot's relative altitude drifts by decimetres).
pub const LANDED_ALT_M: f64 = 1.0;

/// Vehicles that do not end the log landed and disarmed, with why: the
/// grid-alone audit's docking is "landed and disarmed in the terminal
/// cell" (the cell itself is [`grid_alone`]'s NotDocked).
pub fn not_landed(rec: &Recording) -> Vec<(u8, String)> {
    rec.vehicles
        .iter()
        .filter_map(|v| {
            let why = match (v.end_armed, v.end_alt_rel_m) {
                (Some(true), _) => "still armed at the end of the log".to_string(),
                (None, _) => "no HEARTBEAT to tell whether it disarmed".to_string(),
                (_, Some(h)) if h.abs() > LANDED_ALT_M => {
                    format!("disarmed but {h:.1} m above home at the end of the log")
                }
                _ => return None,
            };
            Some((v.sysid, why))
        })
        .collect()
}

/// The plan a flight is audited against: a run report's discrete plan and
/// each vehicle's plan time 0 on its own clock.
#[derive(Debug, Clone)]
pub struct PlannedFlight {
    pub plan: DiscretePlan,
    /// Plan time 0 per sysid, vehicle seconds (time_boot_ms / 1000).
    pub t0_s: BTreeMap<u32, f64>,
}

/// The grid the audit works in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuditGrid {
    pub cell_m: f64,
    pub step_s: f64,
    pub rho_cells: f64,
}

/// Def. 2.2 on the recorded positions: against `planned` (approach and
/// docking on each vehicle's clock from its plan time 0, separation on the
/// common clock), or from the grid alone on the common clock.
pub fn audit(rec: &Recording, planned: Option<&PlannedFlight>, g: AuditGrid) -> P0Report {
    // Separation is judged on the common clock, which has no plan time 0
    // to tell a settle phase by: ε is not used.
    let params = P0Params {
        rho_cells: g.rho_cells,
        epsilon_cells: 0.0,
    };
    let common = rec.common_tracks(g.cell_m, g.step_s);
    match planned {
        Some(p) => {
            let own = rec.own_tracks(&p.t0_s, g.cell_m, g.step_s);
            p0_clocks(&own, Some(&common), Some(&p.plan), params)
        }
        None => grid_alone(&common, params),
    }
}

/// What the audit cannot use, each a finding: an audit fails closed, so
/// data it cannot check is never a pass. The log's own faults (receive
/// times, impossible positions); per vehicle, samples lost to a frozen or
/// damaged time_boot_ms, impossible positions, a clock that does not map
/// onto the log's; against a plan, a log vehicle the plan does not have
/// that leaves the terminal cell (it was never planned, so nothing shows
/// it kept clear), or a plan with no vehicle at all.
pub fn unusable(rec: &Recording, planned: Option<&PlannedFlight>, g: AuditGrid) -> Vec<String> {
    let mut out = rec.faults.clone();
    for v in &rec.vehicles {
        let id = v.sysid;
        if v.uncovered > 0 {
            let [a, b] = v.uncovered_span_s.unwrap_or([0.0, 0.0]);
            out.push(format!(
                "vehicle {id}: {} position samples received {a:.3}..{b:.3} s since log start are unusable: \
                 their time_boot_ms repeated or went back while the vehicle kept reporting (a frozen or damaged clock)",
                v.uncovered
            ));
        }
        if v.bad_positions > 0 {
            out.push(format!(
                "vehicle {id}: {} GLOBAL_POSITION_INT with an impossible latitude/longitude",
                v.bad_positions
            ));
        }
        if v.clock.rms_residual_s > MAX_CLOCK_RESIDUAL_S {
            out.push(format!(
                "vehicle {id}: its clock does not map onto the log's (rms residual {:.3} s > {MAX_CLOCK_RESIDUAL_S} s)",
                v.clock.rms_residual_s
            ));
        }
    }
    if let Some(p) = planned {
        if p.plan.paths.is_empty() {
            out.push("the plan has no vehicle".into());
        }
        for v in &rec.vehicles {
            if p.plan.paths.iter().any(|x| x.sysid == u32::from(v.sysid)) {
                continue;
            }
            let away = v
                .samples
                .iter()
                .find(|s| z_enu(s.enu_m[0], s.enu_m[1], g.cell_m, "").ok() != Some(TERMINAL));
            if let Some(s) = away {
                out.push(format!(
                    "vehicle {} is in the log but not in the plan, and is outside the terminal cell at {:.3} s since log start: it was never audited against a plan",
                    v.sysid,
                    v.log_s(s)
                ));
            }
        }
    }
    out
}

/// A vehicle clock whose samples sit farther than this (RMS, log seconds)
/// from its fitted line cannot place its positions on the log's clock.
pub const MAX_CLOCK_RESIDUAL_S: f64 = 1.0;

/// A violation with its times: seconds since the log's first record and on
/// the clocks of the vehicles involved.
pub fn describe(
    v: &P0Violation,
    rec: &Recording,
    planned: Option<&PlannedFlight>,
    g: AuditGrid,
) -> String {
    let step_s = g.step_s;
    let clock = |sysid: u32, log_s: f64| {
        rec.vehicle(sysid).map_or(String::new(), |l| {
            format!("vehicle {sysid} clock {:.3} s", l.clock.to_vehicle(log_s))
        })
    };
    // A plan step on a vehicle's own clock, and that moment on the log's.
    let at_step = |sysid: u32, step: u32| {
        let t0 = planned.and_then(|p| p.t0_s.get(&sysid).copied());
        match (t0, rec.vehicle(sysid)) {
            (Some(t0), Some(l)) => {
                let boot = t0 + f64::from(step) * step_s;
                format!(
                    " [at {:.3} s since log start; vehicle {sysid} clock {boot:.3} s]",
                    l.clock.to_log(boot)
                )
            }
            _ => String::new(),
        }
    };
    let times = match v {
        P0Violation::Separation {
            sysids: [a, b],
            t_steps,
            distance_cells: _,
        } => {
            let log_s = t_steps * step_s;
            format!(
                " [at {log_s:.3} s since log start; {}, {}]",
                clock(*a, log_s),
                clock(*b, log_s)
            )
        }
        P0Violation::Outward { sysid, t_steps, .. }
        | P0Violation::NotDocked { sysid, t_steps, .. } => {
            let log_s = t_steps * step_s;
            format!(
                " [at {log_s:.3} s since log start; {}]",
                clock(*sysid, log_s)
            )
        }
        P0Violation::Approach { sysid, step, .. } | P0Violation::Gap { sysid, step } => {
            at_step(*sysid, *step)
        }
        P0Violation::Dock {
            sysid, dock_step, ..
        } => at_step(*sysid, *dock_step),
        P0Violation::BadSample { .. } | P0Violation::MissingTrack { .. } => String::new(),
    };
    let distance = match v {
        P0Violation::Separation { distance_cells, .. } => {
            format!(" ({:.3} m)", distance_cells * g.cell_m)
        }
        _ => String::new(),
    };
    format!("{v}{distance}{times}")
}
