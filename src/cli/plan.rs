//! `mavdock plan`: load the config (and scenario), run Level 2, print the
//! plan per level with the P2 verdict, optionally write the JSON report.
//! Thin: the planning is [`crate::planner`]'s, the rendering `report`'s.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use crate::config::Config;
use crate::exit;
use crate::hierarchy::discrete::{self, DiscretePlan, P2Report, Policy};
use crate::planner::{self, Outcome, Refusal, StartState};

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Config file (TOML); default: the embedded config/default.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario laid over the config: a built-in name (fig1a-quadrant,
    /// fig1b-level, fig1c-adjacent, dense, random-large, feasible-100) or a
    /// TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Override `[plan] policy`.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// Write the plan as JSON to this file.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Draw the grid, the terminal, each vehicle's cells, spline and knots (SVG).
    #[arg(long, value_name = "OUT")]
    pub svg: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PolicyArg {
    Refuse,
    Hold,
}

pub fn run(args: PlanArgs) -> anyhow::Result<u8> {
    let cfg = Config::load(args.config.as_deref(), args.scenario.as_deref())?;
    let fleet = cfg.fleet()?;
    let starts = planner::starts_at_rest(&cfg);
    let out = Outputs {
        json: args.json.as_deref(),
        svg: args.svg.as_deref(),
    };
    plan_fleet(&cfg, policy(args.policy, &cfg), &fleet, &starts, out)
}

/// `--policy` if given, else the config's `[plan] policy`.
pub fn policy(arg: Option<PolicyArg>, cfg: &Config) -> Policy {
    match arg {
        Some(PolicyArg::Refuse) => Policy::Refuse,
        Some(PolicyArg::Hold) => Policy::Hold,
        None => cfg.plan.policy,
    }
}

/// Where `plan`'s files go.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs<'a> {
    pub json: Option<&'a Path>,
    pub svg: Option<&'a Path>,
}

/// `plan`'s work on any fleet (the configured one, or one rebuilt from a
/// tlog by `replay`): the pipeline ([`crate::planner::plan`]), the
/// print-out, the JSON and the SVG; returns the exit code.
pub fn plan_fleet(
    cfg: &Config,
    policy: Policy,
    fleet: &[discrete::Vehicle],
    starts: &HashMap<u32, StartState>,
    out: Outputs<'_>,
) -> anyhow::Result<u8> {
    let stdout = std::io::stdout();
    let mut text = std::io::BufWriter::new(stdout.lock());
    let code = plan_fleet_to(&mut text, cfg, policy, fleet, starts, out);
    text.flush()?;
    code
}

/// [`plan_fleet`] with the print-out going to `text` (a sink for benches
/// and profiling).
pub fn plan_fleet_to(
    text: &mut dyn Write,
    cfg: &Config,
    policy: Policy,
    fleet: &[discrete::Vehicle],
    starts: &HashMap<u32, StartState>,
    out: Outputs<'_>,
) -> anyhow::Result<u8> {
    let measured = planner::measured(fleet, starts);
    let outcome = planner::plan(cfg, policy, &measured)?;
    let planning = outcome.planning();
    let sp = &planning.start;
    let plan = &sp.plan;
    let report = &planning.p2;
    write!(text, "{}", crate::report::level1::render_starts(cfg, sp))?;
    write!(text, "{}", render(plan, report))?;
    // Level 1 only on a plan that satisfies P2.
    let level1 = if report.violations.is_empty() {
        sp.level1.as_ref()
    } else {
        None
    };
    if let Some((_, fleet)) = level1 {
        write!(text, "{}", crate::report::level1::render(cfg, plan, fleet))?;
    }
    if let (Some(out), Some((problems, fleet))) = (out.svg, level1) {
        let waypoints: Vec<Vec<[f64; 2]>> = problems.iter().map(|p| p.waypoints.clone()).collect();
        let splines: Vec<_> = fleet.solutions.iter().map(|s| &s.spline).collect();
        crate::plot::fleet_svg(out, &waypoints, &splines)?;
    }
    if let Some(out) = out.json {
        // Streamed: a 10,000-vehicle document is over a gigabyte.
        let write = || -> std::io::Result<()> {
            let mut w = std::io::BufWriter::new(std::fs::File::create(out)?);
            crate::report::level1::write_plan_json(
                &mut w,
                cfg,
                plan,
                report,
                level1.map(|(_, fleet)| fleet),
                crate::report::level1::start_json(cfg, sp),
            )?;
            w.write_all(b"\n")?;
            w.flush()
        };
        write().with_context(|| format!("cannot write {}", out.display()))?;
    }
    match outcome {
        Outcome::Certified(_) | Outcome::Docked(_) => Ok(exit::OK),
        // The print-out says why: its P2 verdict, its blocked levels.
        Outcome::Refused { planning, refusal } if !planning.p2.violations.is_empty() => {
            Ok(exit::of_refusal(&refusal))
        }
        Outcome::Refused {
            refusal: refusal @ Refusal::Blocked { .. },
            ..
        } => Ok(exit::of_refusal(&refusal)),
        // A plan the vehicles cannot fly (or that fails P1) is written, to
        // be looked at, but is an error (exit 4), as `run` refuses to
        // upload it.
        Outcome::Refused { refusal, .. } => Err(refusal.into()),
    }
}

/// The human-readable plan: per level, each vehicle's cells and holds; the
/// blocked levels; one line with the P2 verdict.
pub fn render(plan: &DiscretePlan, p2: &P2Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "policy {}: {} planned, {} docked at start, {} unplanned",
        plan.policy,
        plan.paths.len(),
        plan.docked.len(),
        plan.unplanned.len()
    );
    for v in &plan.docked {
        let _ = writeln!(s, "  vehicle {} is in the terminal cell: docked", v.sysid);
    }
    let mut levels: Vec<u32> = plan
        .paths
        .iter()
        .map(|p| p.start.level())
        .chain(plan.unplanned.iter().map(|v| v.cell.level()))
        .collect();
    levels.sort_unstable();
    levels.dedup();
    for level in levels {
        let _ = writeln!(s, "level {level}:");
        for b in plan.blocked.iter().filter(|b| b.level == level) {
            let _ = writeln!(s, "  BLOCKED {b}");
        }
        for p in plan.paths.iter().filter(|p| p.start.level() == level) {
            // A cell held for n steps prints once as `(x, y)×n`.
            let all: Vec<_> = p.cells().collect();
            let cells: Vec<String> = all
                .chunk_by(|a, b| a == b)
                .map(|run| match run.len() {
                    1 => run[0].to_string(),
                    n => format!("{}×{n}", run[0]),
                })
                .collect();
            let holds = match p.holds() {
                0 => String::new(),
                h => format!(" [holds {h} at steps {}]", ranges(&p.hold_steps())),
            };
            let _ = writeln!(
                s,
                "  vehicle {} dock step {}{}: {}",
                p.sysid,
                p.dock_step(),
                holds,
                cells.join(" ")
            );
        }
        for v in plan.unplanned.iter().filter(|v| v.cell.level() == level) {
            let _ = writeln!(
                s,
                "  vehicle {} at {}: not planned (level blocked)",
                v.sysid, v.cell
            );
        }
    }
    if let Some(m) = plan.hold_method {
        let starts: Vec<discrete::Vehicle> = plan
            .paths
            .iter()
            .map(|p| discrete::Vehicle {
                sysid: p.sysid,
                cell: p.start,
            })
            .collect();
        let bound = discrete::hold::holds_lower_bound(&starts);
        let total = plan.total_holds();
        let how = match m {
            discrete::HoldMethod::Exact => "the exact minimum",
            discrete::HoldMethod::Heuristic if total == bound => {
                "heuristic, minimal: equals the lower bound"
            }
            discrete::HoldMethod::Heuristic => "heuristic, not proven minimal",
        };
        let _ = writeln!(
            s,
            "holds: {total} step(s) in total ({how}; lower bound {bound}: at most 4 dock per step)"
        );
    }
    let _ = writeln!(s, "{}", p2.verdict());
    s
}

/// `1-3, 7, 9-10` for the sorted steps [1, 2, 3, 7, 9, 10].
fn ranges(steps: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < steps.len() {
        let mut j = i;
        while j + 1 < steps.len() && steps[j + 1] == steps[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            steps[i].to_string()
        } else {
            format!("{}-{}", steps[i], steps[j])
        });
        i = j + 1;
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    #[test]
    fn ranges_compress_runs() {
        assert_eq!(super::ranges(&[1, 2, 3, 7, 9, 10]), "1-3, 7, 9-10");
        assert_eq!(super::ranges(&[]), "");
    }
}
