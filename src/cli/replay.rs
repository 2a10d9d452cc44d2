//! `mavdock replay LOG.tlog`: a recorded flight, three ways.
//! - default: rebuild the fleet state at `--at` (default: the first moment
//!   every vehicle in the log has a position) and plan from it as if live,
//!   with `plan`'s output (print-out, `--json`, `--svg`);
//! - `--verify [--plan REPORT.json]`: Def. 2.2 on the recorded positions,
//!   against a run report's plan or from the grid alone; exit 4 on a
//!   violation;
//! - `--to URL [--rate X]`: re-send the frames with their timing.
//!
//! Thin: the work is in [`crate::bridge::replay`] and [`super::plan`].

use std::path::{Path, PathBuf};

use clap::Args;

use crate::bridge::replay::{self, AuditGrid, PlannedFlight, Recording};
use crate::config::Config;
use crate::exit;
use crate::geo::{Geo, LocalFrame};

use super::plan::{Outputs, PolicyArg};

/// `replay --verify --plan` given the wrong kind of start time.
#[derive(Debug, thiserror::Error)]
#[error("{path} {what}")]
pub struct PlanTimeError {
    pub path: String,
    pub what: String,
}

impl crate::exit::Coded for PlanTimeError {
    fn exit_code(&self) -> u8 {
        exit::BAD_INPUT
    }
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The tlog (as `run --tlog`, `telemetry --tlog`, MAVProxy write them).
    #[arg(value_name = "LOG")]
    pub log: PathBuf,
    /// Config file (TOML): terminal, grid, safety; default: the embedded
    /// config/default.toml. Its fleet is replaced by the log's vehicles.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario laid over the config (as for `plan`).
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Override `[plan] policy`.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// The moment to plan from, seconds since the log's first record
    /// (default: the first moment every vehicle has a position).
    #[arg(long, value_name = "SECONDS", conflicts_with_all = ["verify", "to"])]
    pub at: Option<f64>,
    /// Write the plan as JSON to this file.
    #[arg(long, value_name = "OUT", conflicts_with_all = ["verify", "to"])]
    pub json: Option<PathBuf>,
    /// Draw the plan (SVG), as `plan --svg`.
    #[arg(long, value_name = "OUT", conflicts_with_all = ["verify", "to"])]
    pub svg: Option<PathBuf>,
    /// Audit the recorded flight with Def. 2.2 instead of planning.
    #[arg(long, conflicts_with = "to")]
    pub verify: bool,
    /// With --verify: the run report (`run --report`) whose plan and
    /// per-vehicle start times the flight is checked against, or a `plan
    /// --json` output with `--t0`; without it, the grid alone.
    #[arg(long, value_name = "REPORT|PLAN", requires = "verify")]
    pub plan: Option<PathBuf>,
    /// With --plan PLAN.json (a `plan --json` output, which has no start
    /// times): plan time 0 as seconds since the log's first record, the
    /// same moment for every vehicle.
    #[arg(long, value_name = "SECONDS", requires = "plan")]
    pub t0: Option<f64>,
    /// Re-send the recorded frames to this endpoint (udpout:HOST:PORT, ...).
    #[arg(long, value_name = "URL")]
    pub to: Option<String>,
    /// With --to: playback speed (2 = twice as fast).
    #[arg(long, value_name = "X", default_value_t = 1.0, requires = "to")]
    pub rate: f64,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<u8> {
    if let Some(url) = &args.to {
        let rt = tokio::runtime::Runtime::new()?;
        let stats = rt.block_on(replay::play(&args.log, url, args.rate, true))?;
        println!(
            "replay: sent {} frames to {url}{}{}",
            stats.frames,
            if stats.skipped_bytes > 0 {
                format!(" ({} damaged bytes skipped)", stats.skipped_bytes)
            } else {
                String::new()
            },
            if stats.interrupted {
                " (interrupted)"
            } else {
                ""
            }
        );
        return Ok(exit::OK);
    }
    let cfg = Config::load_without_fleet(args.config.as_deref(), args.scenario.as_deref())?;
    if args.verify {
        return match &args.plan {
            Some(file) => {
                use super::verify::AuditPlan;
                let bad = |what: String| PlanTimeError {
                    path: file.display().to_string(),
                    what,
                };
                let (rp, t0_log_s) = match (super::verify::load_audit_plan(file, &cfg)?, args.t0)
                {
                    (AuditPlan::RunReport(rp), None) => (rp, None),
                    (AuditPlan::RunReport(_), Some(_)) => Err(bad(
                        "is a run report, which has each vehicle's start time: --t0 is only for a `plan --json` output".into(),
                    ))?,
                    (AuditPlan::PlanJson(_), None) => Err(bad(
                        "is a `plan --json` output, which has no start time: give plan time 0 with --t0 SECONDS (since the log's first record)".into(),
                    ))?,
                    (AuditPlan::PlanJson(_), Some(t)) if !(t.is_finite() && t >= 0.0) => {
                        Err(bad(format!("--t0 {t} is not a time in the log (seconds >= 0)")))?
                    }
                    (AuditPlan::PlanJson(rp), Some(t)) => (rp, Some(t)),
                };
                audit_tlog_at(
                    &args.log,
                    &rp.grid,
                    rp.terminal,
                    Some(&cfg),
                    Some(&rp.planned),
                    t0_log_s,
                )
            }
            None => {
                let g = AuditGrid {
                    cell_m: cfg.grid.cell_m,
                    step_s: cfg.grid.step_s,
                    rho_cells: cfg.safety.rho_cells,
                };
                let t = cfg.terminal;
                audit_tlog(
                    &args.log,
                    &g,
                    [t.lat_deg, t.lon_deg, t.alt_m],
                    Some(&cfg),
                    None,
                )
            }
        };
    }
    plan_from_log(&args, &cfg)
}

fn open(log: &Path, terminal: [f64; 3], own_system_id: u8) -> anyhow::Result<Recording> {
    let frame = LocalFrame::new(Geo {
        lat_deg: terminal[0],
        lon_deg: terminal[1],
        alt_m: terminal[2],
    })?;
    let rec = Recording::open(log, &frame, own_system_id)?;
    // A damaged log is still used; say which bytes were not.
    for s in &rec.skipped {
        eprintln!("warning: {}: skipped {s}", log.display());
    }
    // A few by offset, then how many (never one line per record).
    const LIST: usize = 5;
    for offset in rec.bad_timestamps.iter().take(LIST) {
        eprintln!(
            "warning: {}: record at byte {offset} has a damaged timestamp; its neighbours' time is used",
            log.display()
        );
    }
    if rec.bad_timestamps.len() > LIST {
        eprintln!(
            "warning: {}: {} records have a damaged timestamp in all",
            log.display(),
            rec.bad_timestamps.len()
        );
    }
    Ok(rec)
}

fn plan_from_log(args: &ReplayArgs, cfg: &Config) -> anyhow::Result<u8> {
    let t = cfg.terminal;
    let rec = open(
        &args.log,
        [t.lat_deg, t.lon_deg, t.alt_m],
        cfg.link.system_id,
    )?;
    if !rec.faults.is_empty() {
        return Err(replay::ReplayError::Unusable {
            path: args.log.clone(),
            faults: rec.faults.clone(),
        }
        .into());
    }
    let default_at = rec.all_positioned_s();
    let at_s = match args.at {
        Some(at) if !(at.is_finite() && (0.0..=rec.end_s).contains(&at)) => {
            return Err(replay::ReplayError::AtOutside {
                at_s: at,
                end_s: rec.end_s,
            }
            .into());
        }
        Some(at) => at,
        None => default_at,
    };
    let states = rec.state_at(at_s);
    if states.is_empty() {
        return Err(replay::ReplayError::NothingAt {
            at_s,
            first_s: rec
                .vehicles
                .iter()
                .filter_map(|v| v.samples.first().map(|s| v.log_s(s)))
                .fold(f64::INFINITY, f64::min),
        }
        .into());
    }
    let sysids: Vec<String> = states.iter().map(|s| s.sysid.to_string()).collect();
    println!(
        "replay: fleet state at {at_s:.3} s after the log's first record{}; sysids used: {}",
        if args.at.is_none() {
            " (the first moment every vehicle has a position)"
        } else {
            ""
        },
        sysids.join(", ")
    );
    let missing: Vec<String> = rec
        .vehicles
        .iter()
        .filter(|v| !states.iter().any(|s| s.sysid == v.sysid))
        .map(|v| v.sysid.to_string())
        .collect();
    if !missing.is_empty() {
        println!(
            "  no position yet at that moment (left out): {}",
            missing.join(", ")
        );
    }
    if !rec.not_vehicles.is_empty() {
        let ids: Vec<String> = rec.not_vehicles.iter().map(|s| s.to_string()).collect();
        println!(
            "  not vehicles (ground stations, bridge): {}",
            ids.join(", ")
        );
    }
    for s in &states {
        println!(
            "  vehicle {}: own clock {:.3} s, ENU ({:.2}, {:.2}) m, velocity ({:.2}, {:.2}) m/s{}",
            s.sysid,
            s.boot_s,
            s.enu_m[0],
            s.enu_m[1],
            s.vel_enu_mps[0],
            s.vel_enu_mps[1],
            if s.age_s > 0.0 {
                format!(" (last sample {:.3} s before)", s.age_s)
            } else {
                String::new()
            }
        );
    }
    let start = replay::start_fleet(&states, cfg.grid.cell_m, cfg.grid.step_s, &cfg.safety)?;
    if !start.docked.is_empty() {
        let ids: Vec<String> = start.docked.iter().map(|s| s.to_string()).collect();
        println!(
            "  in the terminal cell (docked, not planned): {}",
            ids.join(", ")
        );
    }
    if start.fleet.is_empty() {
        // As `run` says of such a fleet: nothing to plan, not an error.
        println!("every vehicle is docked already: nothing to plan");
        return Ok(exit::OK);
    }
    let out = Outputs {
        json: args.json.as_deref(),
        svg: args.svg.as_deref(),
    };
    super::plan::plan_fleet(
        cfg,
        super::plan::policy(args.policy, cfg),
        &start.fleet,
        &start.starts,
        out,
    )
}

/// The audit shared by `replay --verify` and `verify --tlog`: read the log
/// in the terminal's frame, check Def. 2.2 (against `planned` or from the
/// grid alone), list every violation with its times; 4 if there is one.
pub fn audit_tlog(
    log: &Path,
    g: &AuditGrid,
    terminal: [f64; 3],
    cfg: Option<&Config>,
    planned: Option<&PlannedFlight>,
) -> anyhow::Result<u8> {
    audit_tlog_at(log, g, terminal, cfg, planned, None)
}

/// [`audit_tlog`]; with `t0_log_s`, every planned vehicle's plan time 0 is
/// that moment of the log (seconds since its first record), put on the
/// vehicle's own clock by its clock fit.
fn audit_tlog_at(
    log: &Path,
    g: &AuditGrid,
    terminal: [f64; 3],
    cfg: Option<&Config>,
    planned: Option<&PlannedFlight>,
    t0_log_s: Option<f64>,
) -> anyhow::Result<u8> {
    let own = cfg.map_or(crate::link::LinkSettings::default().system_id, |c| {
        c.link.system_id
    });
    let rec = open(log, terminal, own)?;
    if let Some(t0) = t0_log_s
        && t0 > rec.end_s
    {
        Err(PlanTimeError {
            path: log.display().to_string(),
            what: format!("is {:.3} s long: --t0 {t0} is after its end", rec.end_s),
        })?;
    }
    let timed;
    let planned = match (planned, t0_log_s) {
        (Some(p), Some(t0)) => {
            let mut p = p.clone();
            for v in &rec.vehicles {
                if p.plan.paths.iter().any(|x| x.sysid == u32::from(v.sysid)) {
                    p.t0_s.insert(u32::from(v.sysid), v.clock.to_vehicle(t0));
                }
            }
            println!("plan time 0 at {t0:.3} s since the log's first record");
            timed = p;
            Some(&timed)
        }
        (p, _) => p,
    };
    let report = replay::audit(&rec, planned, *g);
    let sysids: Vec<String> = rec.vehicles.iter().map(|v| v.sysid.to_string()).collect();
    println!(
        "audit of {} ({}): {} records, {:.1} s, vehicles {}",
        log.display(),
        if planned.is_some() {
            "against the run report's plan"
        } else {
            "grid alone"
        },
        rec.records,
        rec.end_s,
        sysids.join(", ")
    );
    for v in &rec.vehicles {
        println!(
            "  vehicle {}: {} samples, clock rate {:.4} log s per vehicle s (rms residual {:.1} ms){}",
            v.sysid,
            v.samples.len(),
            v.clock.rate,
            v.clock.rms_residual_s * 1e3,
            if v.dropped > 0 {
                format!(", {} repeated or out-of-order samples dropped", v.dropped)
            } else {
                String::new()
            }
        );
        if v.reboots > 0 {
            println!(
                "  warning: vehicle {} rebooted {} time(s) in the log (time_boot_ms went back); \
                 its earlier samples are carried onto its last boot's clock by their receive times",
                v.sysid, v.reboots
            );
        }
    }
    for v in &report.violations {
        println!("VIOLATION {}", replay::describe(v, &rec, planned, *g));
    }
    // Data the audit cannot use is a finding, never a pass.
    let unusable = replay::unusable(&rec, planned, *g);
    for u in &unusable {
        println!("VIOLATION unusable data: {u}");
    }
    if let Some(c) = report.min_separation {
        let log_s = c.t_steps * g.step_s;
        println!(
            "min separation {:.3} m: vehicles {} and {} at {log_s:.3} s since log start",
            c.distance_cells * g.cell_m,
            c.sysids[0],
            c.sysids[1],
        );
    }
    if planned.is_some() {
        for (sysid, d) in &report.docked_step {
            println!(
                "vehicle {sysid}: docked at step {}",
                d.map_or("-".into(), |d| d.to_string())
            );
        }
    } else {
        // No plan, no step 0: only whether each track ends docked.
        let undocked = report
            .violations
            .iter()
            .filter(|v| matches!(v, crate::hierarchy::flight::P0Violation::NotDocked { .. }))
            .count();
        println!(
            "{} of {} vehicles end in the terminal cell",
            rec.vehicles.len() - undocked,
            rec.vehicles.len()
        );
    }
    // From the grid alone, docking is landed and disarmed in the terminal
    // cell (a plan's docking step is P0's own check).
    let not_landed = if planned.is_none() {
        replay::not_landed(&rec)
    } else {
        Vec::new()
    };
    for (sysid, why) in &not_landed {
        println!("VIOLATION vehicle {sysid} did not dock: {why}");
    }
    let ok = report.ok() && not_landed.is_empty() && unusable.is_empty();
    println!("P0 {}", if ok { "holds" } else { "FAILS" });
    Ok(if ok { exit::OK } else { exit::UNSAFE })
}
