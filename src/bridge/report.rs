//! The run's final table and its `--report` JSON: the config that matters,
//! the plan (as `plan --json`), and per vehicle its docking, tracking error,
//! separation and holds. Plain data built from the plan and the flight.

use serde::Serialize;

use crate::config::Config;
use crate::hierarchy::capability::Demand;
use crate::hierarchy::discrete::{DiscretePlan, P2Report};
use crate::hierarchy::spline::{FleetPlan, Problem};
use crate::report::plan::PlanJson;

use super::monitor::{FlightResult, Status};

#[derive(Debug, Clone, Serialize)]
pub struct ConfigJson {
    pub terminal: [f64; 3],
    pub cell_m: f64,
    pub step_s: f64,
    pub epsilon_cells: f64,
    pub rho_cells: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    pub sysid: u32,
    pub status: Option<Status>,
    pub docked: bool,
    pub docked_step: Option<u32>,
    pub planned_dock_step: u32,
    pub max_tracking_error_cells: Option<f64>,
    /// Smallest distance to any other vehicle over the flight, metres.
    pub min_separation_m: Option<f64>,
    pub holds: u32,
    pub speed_corrections: u32,
    /// Plan time 0 on the vehicle's clock (time_boot_ms).
    pub mission_start_time_boot_ms: Option<f64>,
    pub violations: Vec<String>,
    /// "held at t = ... steps": the plan from there on was abandoned, not
    /// flown (so not judged); absent for a vehicle that was never held.
    pub abandoned: Option<String>,
    pub events: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub config: ConfigJson,
    pub plan: PlanJson,
    /// Why the run stopped before flying, if it did.
    pub stopped: Option<String>,
    pub vehicles: Vec<VehicleReport>,
    pub min_separation_m: Option<f64>,
    pub violations: Vec<String>,
}

impl RunReport {
    pub fn new(
        cfg: &Config,
        plan: &DiscretePlan,
        p2: &P2Report,
        level1: Option<&(Vec<Problem>, FleetPlan)>,
        demands: &[Demand],
        flight: Option<&FlightResult>,
        stopped: Option<String>,
    ) -> Self {
        let mut json = PlanJson::new(plan, p2, cfg.grid.cell_m, cfg.grid.step_s);
        if let Some((_, fleet)) = level1 {
            crate::report::level1::add_to_json(&mut json, cfg, plan, fleet, demands);
        }
        let cell_m = cfg.grid.cell_m;
        let vehicles = plan
            .paths
            .iter()
            .map(|path| {
                let f = flight
                    .and_then(|f| f.vehicles.iter().find(|v| u32::from(v.sysid) == path.sysid));
                let docked_step = flight.and_then(|f| {
                    f.p0.docked_step
                        .iter()
                        .find(|d| d.0 == path.sysid)
                        .and_then(|d| d.1)
                });
                let min_sep = f.and_then(|me| {
                    flight?
                        .vehicles
                        .iter()
                        .filter(|o| o.sysid != me.sysid)
                        .filter_map(|o| {
                            crate::hierarchy::flight::p0(
                                &[me.track.clone(), o.track.clone()],
                                None,
                                crate::hierarchy::flight::P0Params {
                                    rho_cells: 0.0,
                                    epsilon_cells: 0.0,
                                },
                            )
                            .min_separation
                            .map(|c| c.distance_cells * cell_m)
                        })
                        .reduce(f64::min)
                });
                VehicleReport {
                    sysid: path.sysid,
                    status: f.map(|v| v.status),
                    docked: f.is_some_and(|v| v.status == Status::Docked),
                    docked_step,
                    planned_dock_step: path.dock_step(),
                    max_tracking_error_cells: f.map(|v| v.max_tracking_error_cells),
                    min_separation_m: min_sep,
                    holds: f.map_or(0, |v| v.holds),
                    speed_corrections: f.map_or(0, |v| v.speed_corrections),
                    mission_start_time_boot_ms: f.map(|v| v.t0_ms),
                    violations: flight
                        .map(|fl| {
                            fl.p0
                                .violations
                                .iter()
                                .filter(|x| x.involves(path.sysid))
                                .map(|x| x.to_string())
                                .collect()
                        })
                        .unwrap_or_default(),
                    abandoned: flight.and_then(|fl| {
                        fl.p0
                            .abandoned
                            .iter()
                            .find(|a| a.0 == path.sysid)
                            .map(|a| format!("held at t = {:.2} steps", a.1))
                    }),
                    events: f.map(|v| v.events.clone()).unwrap_or_default(),
                }
            })
            .collect();
        RunReport {
            config: ConfigJson {
                terminal: [
                    cfg.terminal.lat_deg,
                    cfg.terminal.lon_deg,
                    cfg.terminal.alt_m,
                ],
                cell_m,
                step_s: cfg.grid.step_s,
                epsilon_cells: cfg.safety.epsilon_cells,
                rho_cells: cfg.safety.rho_cells,
            },
            plan: json,
            stopped,
            vehicles,
            min_separation_m: flight
                .and_then(|f| f.p0.min_separation)
                .map(|c| c.distance_cells * cell_m),
            violations: flight
                .map(|f| f.p0.violations.iter().map(|v| v.to_string()).collect())
                .unwrap_or_default(),
        }
    }

    /// The final table, one line per vehicle, and the fleet's verdict.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        if let Some(why) = &self.stopped {
            let _ = writeln!(s, "not flown: {why}");
            return s;
        }
        let _ = writeln!(
            s,
            "{:>5} {:>8} {:>7} {:>7} {:>12} {:>10} {:>5}",
            "sysid", "status", "docked", "planned", "max err/cell", "min sep m", "holds"
        );
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        for v in &self.vehicles {
            let _ = writeln!(
                s,
                "{:>5} {:>8} {:>7} {:>7} {:>12} {:>10} {:>5}",
                v.sysid,
                v.status
                    .map_or("-".into(), |x| format!("{x:?}").to_lowercase()),
                v.docked_step.map_or("-".into(), |d| d.to_string()),
                v.planned_dock_step,
                opt(v.max_tracking_error_cells, 3),
                opt(v.min_separation_m, 2),
                v.holds
            );
        }
        for v in &self.vehicles {
            if let Some(a) = &v.abandoned {
                let _ = writeln!(s, "vehicle {}: plan abandoned ({a})", v.sysid);
            }
        }
        let _ = writeln!(
            s,
            "fleet: min separation {} m (rho {} m), {} violation(s){}",
            opt(self.min_separation_m, 2),
            self.config.rho_cells * self.config.cell_m,
            self.violations.len(),
            if self.violations.is_empty() {
                String::new()
            } else {
                format!(": {}", self.violations.join("; "))
            }
        );
        s
    }
}
