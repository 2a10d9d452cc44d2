//! `mavdock verify --report RUN.json --truth TRUTH.csv`: P0 (Def. 2.2) on a
//! flown trajectory — the SITL's ground truth (`mavdock demo` writes
//! `truth.csv`) — against the plan and the per-vehicle start times in a run
//! report; the same checker ([`crate::hierarchy::flight::p0`]) the live
//! monitor uses. Every violation is listed with time, vehicles and distance.
//! `--tlog LOG` instead of `--truth` audits the recorded telemetry (see
//! `replay --verify`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use clap::Args;

use crate::bridge::replay::{AuditGrid, PlannedFlight};
use crate::exit;
use crate::hierarchy::discrete::{DiscretePlan, Policy, VehiclePath};
use crate::hierarchy::flight::{P0Params, Track, TrackPoint, p0};
use crate::hierarchy::grid::Cell;

#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The run report (`run --report` / `demo`'s report.json): plan, start times, grid.
    #[arg(long, value_name = "FILE")]
    pub report: PathBuf,
    /// Ground truth CSV (time_s,sysid,east_m,north_m,...), as the SITL writes it.
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "tlog",
        conflicts_with = "tlog"
    )]
    pub truth: Option<PathBuf>,
    /// The flight's tlog instead of ground truth (the same audit as
    /// `replay LOG --verify --plan REPORT`).
    #[arg(long, value_name = "LOG")]
    pub tlog: Option<PathBuf>,
}

/// What a run report says about the flight it planned.
#[derive(Debug, Clone)]
pub struct RunReportPlan {
    pub grid: AuditGrid,
    /// `[lat_deg, lon_deg, alt_m]` of the terminal.
    pub terminal: [f64; 3],
    pub planned: PlannedFlight,
}

/// Reads the plan, the grid and the per-vehicle plan time 0 (vehicle clock)
/// of a `run --report` JSON.
pub fn load_run_report(path: &Path) -> anyhow::Result<RunReportPlan> {
    let text = super::read_input(path)?;
    let r: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| super::InputError(format!("{} is not JSON: {e}", path.display())))?;
    let bad = |what: &str| ReportError {
        path: path.display().to_string(),
        what: what.to_string(),
    };
    let num = |v: &serde_json::Value, k: &str| v[k].as_f64().ok_or_else(|| bad(k));
    let cell_m = num(&r["config"], "cell_m")?;
    let step_s = num(&r["config"], "step_s")?;
    let rho = num(&r["config"], "rho_cells")?;
    let terminal: [f64; 3] = serde_json::from_value(r["config"]["terminal"].clone())
        .map_err(|_| bad("config.terminal"))?;
    let plan = plan_of(&r["plan"], "plan.", &bad)?;
    let mut t0_s: BTreeMap<u32, f64> = BTreeMap::new();
    for v in r["vehicles"].as_array().ok_or_else(|| bad("vehicles"))? {
        if let (Some(s), Some(t)) = (
            v["sysid"].as_u64(),
            v["mission_start_time_boot_ms"].as_f64(),
        ) {
            t0_s.insert(s as u32, t / 1000.0);
        }
    }
    Ok(RunReportPlan {
        grid: AuditGrid {
            cell_m,
            step_s,
            rho_cells: rho,
        },
        terminal,
        planned: PlannedFlight { plan, t0_s },
    })
}

/// The paths of a `plan --json` document (`plan` is its root, or a run
/// report's `plan`; `at` prefixes field names in errors).
fn plan_of(
    plan: &serde_json::Value,
    at: &str,
    bad: &dyn Fn(&str) -> ReportError,
) -> Result<DiscretePlan, ReportError> {
    let mut paths = Vec::new();
    for v in plan["vehicles"]
        .as_array()
        .ok_or_else(|| bad(&format!("{at}vehicles")))?
    {
        let sysid = v["sysid"]
            .as_u64()
            .ok_or_else(|| bad(&format!("{at}vehicles[].sysid")))? as u32;
        let cells: Vec<Cell> = serde_json::from_value(v["cells"].clone())
            .ok()
            .filter(|c: &Vec<Cell>| !c.is_empty())
            .ok_or_else(|| bad(&format!("{at}vehicles[].cells")))?;
        paths.push(VehiclePath::from_cells(sysid, &cells));
    }
    Ok(DiscretePlan {
        policy: Policy::Hold,
        paths,
        docked: Vec::new(),
        blocked: Vec::new(),
        unplanned: Vec::new(),
        hold_method: None,
    })
}

/// What `replay --verify --plan FILE` audits against: a run report (its
/// per-vehicle start times included), or a `plan --json` document, which
/// has none — plan time 0 then comes from `--t0` — nor a terminal or ρ,
/// which come from `cfg`.
pub fn load_audit_plan(path: &Path, cfg: &crate::config::Config) -> anyhow::Result<AuditPlan> {
    let text = super::read_input(path)?;
    let r: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| super::InputError(format!("{} is not JSON: {e}", path.display())))?;
    if r.get("config").is_some() {
        return Ok(AuditPlan::RunReport(load_run_report(path)?));
    }
    let bad = |what: &str| ReportError {
        path: path.display().to_string(),
        what: what.to_string(),
    };
    let num = |k: &str| r[k].as_f64().filter(|v| *v > 0.0).ok_or_else(|| bad(k));
    let (cell_m, step_s) = (num("cell_m")?, num("step_s")?);
    let plan = plan_of(&r, "", &bad)?;
    let t = cfg.terminal;
    Ok(AuditPlan::PlanJson(RunReportPlan {
        grid: AuditGrid {
            cell_m,
            step_s,
            rho_cells: cfg.safety.rho_cells,
        },
        terminal: [t.lat_deg, t.lon_deg, t.alt_m],
        planned: PlannedFlight {
            plan,
            t0_s: BTreeMap::new(),
        },
    }))
}

/// See [`load_audit_plan`].
#[derive(Debug, Clone)]
pub enum AuditPlan {
    RunReport(RunReportPlan),
    /// No start times (`planned.t0_s` is empty).
    PlanJson(RunReportPlan),
}

/// A run report without a field the audit needs.
#[derive(Debug, thiserror::Error)]
#[error("{path}: missing or invalid `{what}`")]
pub struct ReportError {
    pub path: String,
    pub what: String,
}

impl crate::exit::Coded for ReportError {
    fn exit_code(&self) -> u8 {
        exit::BAD_INPUT
    }
}

pub fn run(args: VerifyArgs) -> anyhow::Result<u8> {
    let rp = load_run_report(&args.report)?;
    if let Some(log) = &args.tlog {
        return super::replay::audit_tlog(log, &rp.grid, rp.terminal, None, Some(&rp.planned));
    }
    let truth = args
        .truth
        .as_ref()
        .expect("clap requires --truth or --tlog");
    let AuditGrid {
        cell_m,
        step_s,
        rho_cells: rho,
    } = rp.grid;
    let t0_s = &rp.planned.t0_s;
    let plan = &rp.planned.plan;
    let csv = std::fs::read_to_string(truth)
        .with_context(|| format!("cannot read {}", truth.display()))?;
    let mut tracks: BTreeMap<u32, Vec<TrackPoint>> = BTreeMap::new();
    for (n, line) in csv.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| -> anyhow::Result<f64> {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .ok_or_else(|| anyhow!("{} line {}: bad field {i}", truth.display(), n + 1))
        };
        let sysid = parse(1)? as u32;
        let Some(t0) = t0_s.get(&sysid) else { continue };
        tracks.entry(sysid).or_default().push(TrackPoint {
            t_steps: (parse(0)? - t0) / step_s,
            pos_cells: [parse(2)? / cell_m, parse(3)? / cell_m],
        });
    }
    let tracks: Vec<Track> = tracks
        .into_iter()
        .map(|(sysid, points)| Track { sysid, points })
        .collect();
    let report = p0(
        &tracks,
        Some(plan),
        P0Params {
            rho_cells: rho,
            // Strict before plan time 0: a start-state hazard pair must
            // not come closer at all than it started.
            epsilon_cells: 0.0,
        },
    );
    for v in &report.violations {
        println!("VIOLATION {v}");
    }
    if let Some(c) = report.min_separation {
        println!(
            "min separation {:.3} m: vehicles {} and {} at t = {:.3} steps",
            c.distance_cells * cell_m,
            c.sysids[0],
            c.sysids[1],
            c.t_steps
        );
    }
    for (sysid, d) in &report.docked_step {
        println!(
            "vehicle {sysid}: docked at step {}",
            d.map_or("-".into(), |d| d.to_string())
        );
    }
    println!("P0 {}", if report.ok() { "holds" } else { "FAILS" });
    Ok(if report.ok() { exit::OK } else { exit::UNSAFE })
}
