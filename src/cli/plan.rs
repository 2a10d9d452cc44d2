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
use crate::hierarchy::discrete::{self, Policy};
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
    write!(text, "{}", crate::report::plan::render(plan, report))?;
    // Level 1 only on a plan that satisfies P2.
    let level1 = if report.violations.is_empty() {
        sp.level1.as_ref()
    } else {
        None
    };
    if let Some((_, fleet)) = level1 {
        let text_l1 = crate::report::level1::render(cfg, plan, fleet, &sp.demands);
        write!(text, "{text_l1}")?;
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
                level1.map(|(_, fleet)| (fleet, sp.demands.as_slice())),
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
