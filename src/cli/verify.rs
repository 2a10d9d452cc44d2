//! `mavdock verify --report RUN.json --truth TRUTH.csv`: P0 (Def. 2.2) on a
//! flown trajectory — the SITL's ground truth (`mavdock demo` writes
//! `truth.csv`) — against the plan and the per-vehicle start times in a run
//! report; the same checker ([`crate::hierarchy::flight::p0`]) the live
//! monitor uses. Every violation is listed with time, vehicles and distance.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, anyhow};
use clap::Args;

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
    #[arg(long, value_name = "FILE")]
    pub truth: PathBuf,
}

pub fn run(args: VerifyArgs) -> anyhow::Result<u8> {
    let text = std::fs::read_to_string(&args.report)
        .with_context(|| format!("cannot read {}", args.report.display()))?;
    let r: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", args.report.display()))?;
    let bad = |what: &str| anyhow!("{}: missing or invalid `{what}`", args.report.display());
    let num = |v: &serde_json::Value, k: &str| v[k].as_f64().ok_or_else(|| bad(k));
    let cell_m = num(&r["config"], "cell_m")?;
    let step_s = num(&r["config"], "step_s")?;
    let rho = num(&r["config"], "rho_cells")?;
    let mut paths = Vec::new();
    for v in r["plan"]["vehicles"]
        .as_array()
        .ok_or_else(|| bad("plan.vehicles"))?
    {
        let sysid = v["sysid"]
            .as_u64()
            .ok_or_else(|| bad("plan.vehicles[].sysid"))? as u32;
        let cells: Vec<Cell> =
            serde_json::from_value(v["cells"].clone()).map_err(|_| bad("plan.vehicles[].cells"))?;
        paths.push(VehiclePath::from_cells(sysid, &cells));
    }
    let mut t0_s: BTreeMap<u32, f64> = BTreeMap::new();
    for v in r["vehicles"].as_array().ok_or_else(|| bad("vehicles"))? {
        if let (Some(s), Some(t)) = (
            v["sysid"].as_u64(),
            v["mission_start_time_boot_ms"].as_f64(),
        ) {
            t0_s.insert(s as u32, t / 1000.0);
        }
    }
    let plan = DiscretePlan {
        policy: Policy::Hold,
        paths,
        docked: Vec::new(),
        blocked: Vec::new(),
        unplanned: Vec::new(),
        hold_method: None,
    };
    let csv = std::fs::read_to_string(&args.truth)
        .with_context(|| format!("cannot read {}", args.truth.display()))?;
    let mut tracks: BTreeMap<u32, Vec<TrackPoint>> = BTreeMap::new();
    for (n, line) in csv.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| -> anyhow::Result<f64> {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .ok_or_else(|| anyhow!("{} line {}: bad field {i}", args.truth.display(), n + 1))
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
    let report = p0(&tracks, Some(&plan), P0Params { rho_cells: rho });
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
