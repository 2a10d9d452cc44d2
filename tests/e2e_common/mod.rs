//! Shared ground-truth checks of the end-to-end tests: from the SITL's own
//! truth history, never from the bridge's report.
//!
//! Not every test file uses every helper.
#![allow(dead_code)]

use mavdock::bridge::RunOptions;
use mavdock::bridge::demo::{DemoOptions, DemoRun, demo};
use mavdock::config::Config;
use mavdock::hierarchy::flight::z_cells;
use mavdock::hierarchy::grid::{Cell, TERMINAL};
use mavdock::report::plan::PlanJson;
use mavdock_sitl::VehicleTruth;

/// Flights run one at a time. The SITL keeps its speed-up against the wall
/// clock, so two fleets and two bridges sharing 2 cores starve each other and
/// the vehicles fall behind schedule for reasons that are not the bridge's.
pub fn exclusive_flight() -> std::sync::MutexGuard<'static, ()> {
    static FLIGHT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A failed flight must not poison the others.
    FLIGHT.lock().unwrap_or_else(|e| e.into_inner())
}

/// The tests' flight: the demo (in-process SITL, bridge over loopback UDP)
/// at 10x with ground truth at 50 Hz, unless `opts` says otherwise.
pub fn opts() -> DemoOptions {
    DemoOptions {
        speedup: 10.0,
        truth_hz: 50.0,
        ..DemoOptions::default()
    }
}

/// Flies `cfg` with `opts`, one flight at a time, and says how long it took.
pub fn fly(cfg: &Config, opts: DemoOptions) -> DemoRun {
    let _one_at_a_time = exclusive_flight();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let began = std::time::Instant::now();
    let d = rt
        .block_on(demo(cfg, &opts, &RunOptions::default(), None))
        .expect("demo runs");
    eprintln!("flight took {:.1} s wall", began.elapsed().as_secs_f64());
    d
}

/// Every planned vehicle was in its planned cell at every step (one cell
/// closer per step except at its planned holds), in the terminal cell at its
/// dock step, landed and disarmed there at the end; every pair stayed more
/// than ρ apart while both were outside the terminal cell. Returns the true
/// minimum separation in metres.
pub fn assert_docked_on_plan(cfg: &Config, d: &DemoRun) -> f64 {
    let flight = d.outcome.flight.as_ref().expect("flown");
    let step_s = cfg.grid.step_s;
    let rho_m = cfg.safety.rho_cells * cfg.grid.cell_m;
    // The plan has one time 0 for the whole fleet: every vehicle must have
    // started within a small fraction of a step of the others (the SITL's
    // vehicles share one simulation clock), or the per-vehicle checks below
    // would pass while the fleet as a whole is off its schedule.
    let t0s: Vec<f64> = flight.vehicles.iter().map(|v| v.t0_ms / 1000.0).collect();
    let skew_s =
        t0s.iter().fold(f64::MIN, |a, &b| a.max(b)) - t0s.iter().fold(f64::MAX, |a, &b| a.min(b));
    assert!(
        skew_s <= 0.125 * step_s,
        "mission starts spread over {skew_s:.3} s of vehicle time (step {step_s} s): {t0s:?}"
    );
    for path in &d.outcome.plan.paths {
        assert_path_on_plan(cfg, d, path.sysid as u8);
    }
    let min_m = true_min_separation_m(cfg, d);
    assert!(
        min_m > rho_m,
        "true min separation {min_m} m <= rho {rho_m} m"
    );
    min_m
}

/// Vehicle `sysid` was in its planned cell at every step (one cell closer
/// per step except at its planned holds), in the terminal cell at its dock
/// step, and landed and disarmed there at the end — by ground truth.
/// Plan time 0 of `sysid` on its own clock, s: the SITL's time_boot_ms is
/// its simulation time, the clock of its truth.
pub fn t0_s_of(d: &DemoRun, sysid: u8) -> f64 {
    let flight = d.outcome.flight.as_ref().expect("flown");
    flight
        .vehicles
        .iter()
        .find(|v| v.sysid == sysid)
        .expect("the vehicle was flown")
        .t0_ms
        / 1000.0
}

pub fn assert_path_on_plan(cfg: &Config, d: &DemoRun, sysid: u8) {
    let path = d
        .outcome
        .plan
        .paths
        .iter()
        .find(|p| p.sysid == u32::from(sysid))
        .expect("planned");
    let t0_s = t0_s_of(d, sysid);
    let planned = PlannedCells {
        sysid,
        cells: path.cells().collect(),
        hold_steps: path.hold_steps(),
        t0_s,
    };
    assert_cells_by_truth(cfg.grid.cell_m, cfg.grid.step_s, &planned, &d.truth);
}

/// One vehicle's plan as the ground-truth checks need it: its cell at every
/// step from 0 to docking, its hold steps, and plan time 0 on its clock.
pub struct PlannedCells {
    pub sysid: u8,
    pub cells: Vec<Cell>,
    pub hold_steps: Vec<u32>,
    pub t0_s: f64,
}

/// Every vehicle of a run report's plan (`plan.vehicles[]`, with plan time 0
/// from `vehicles[].mission_start_time_boot_ms`): what a CLI flight's checks
/// read, since they have no [`DemoRun`].
pub fn planned_from_report(report: &serde_json::Value) -> Vec<PlannedCells> {
    let plan: PlanJson = serde_json::from_value(report["plan"].clone()).expect("plan JSON");
    plan.vehicles
        .iter()
        .map(|v| {
            let t0_ms = report["vehicles"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["sysid"].as_u64() == Some(u64::from(v.sysid)))
                .and_then(|r| r["mission_start_time_boot_ms"].as_f64())
                .unwrap_or_else(|| panic!("vehicle {} has a mission start", v.sysid));
            PlannedCells {
                sysid: v.sysid as u8,
                cells: v.cells.clone(),
                hold_steps: v.hold_steps.clone(),
                t0_s: t0_ms / 1000.0,
            }
        })
        .collect()
}

/// [`PlannedCells`] checked against the SITL's truth history: in its
/// planned cell at every step, one cell closer per step except at its
/// holds, in the terminal cell at its dock step, landed and disarmed there
/// at the end.
pub fn assert_cells_by_truth(cell_m: f64, step_s: f64, p: &PlannedCells, truth: &[VehicleTruth]) {
    let sysid = p.sysid;
    let truth: Vec<_> = truth.iter().filter(|r| r.sysid == sysid).collect();
    assert!(!truth.is_empty(), "vehicle {sysid} in the truth");
    let at = |t_s: f64| {
        let r = truth
            .iter()
            .min_by(|a, b| (a.time_s - t_s).abs().total_cmp(&(b.time_s - t_s).abs()))
            .unwrap();
        // Within half a sample of 10 Hz truth (the CLI demo's rate).
        assert!((r.time_s - t_s).abs() <= 0.0505, "truth sample near {t_s}");
        [r.pos_enu_m[0] / cell_m, r.pos_enu_m[1] / cell_m]
    };
    let dock_step = p.cells.len() as u32 - 1;
    let mut level = p.cells[0].level();
    for (k, planned) in (0..).zip(&p.cells) {
        let cell = z_cells(at(p.t0_s + f64::from(k) * step_s)).unwrap();
        assert_eq!(cell, *planned, "vehicle {sysid} at step {k}");
        if k > 0 && !p.hold_steps.contains(&k) {
            level -= 1;
        }
        assert_eq!(
            cell.level(),
            level,
            "vehicle {sysid}: one cell closer at step {k}"
        );
    }
    assert_eq!(
        z_cells(at(p.t0_s + f64::from(dock_step) * step_s)),
        Some(TERMINAL),
        "vehicle {sysid} docked at its step"
    );
    let last = truth.last().unwrap();
    assert!(
        !last.armed && last.landed,
        "vehicle {sysid} landed and disarmed"
    );
    assert_eq!(
        z_cells([last.pos_enu_m[0] / cell_m, last.pos_enu_m[1] / cell_m]),
        Some(TERMINAL)
    );
}

/// The smallest true distance between two vehicles at the same truth
/// instant after the first start, both outside the terminal cell.
pub fn true_min_separation_m(cfg: &Config, d: &DemoRun) -> f64 {
    let t_start = d.outcome.flight.as_ref().map_or(0.0, |f| {
        f.vehicles.iter().map(|v| v.t0_ms).fold(f64::MAX, f64::min) / 1000.0
    });
    min_separation_by_truth(cfg.grid.cell_m, t_start, &d.truth)
}

/// The smallest true distance between two vehicles at the same truth
/// instant from `t_start_s` on, both outside the terminal cell, metres.
pub fn min_separation_by_truth(cell_m: f64, t_start_s: f64, truth: &[VehicleTruth]) -> f64 {
    let mut by_time: std::collections::BTreeMap<i64, Vec<[f64; 2]>> = Default::default();
    for r in truth.iter().filter(|r| r.time_s >= t_start_s) {
        let p = [r.pos_enu_m[0], r.pos_enu_m[1]];
        if z_cells([p[0] / cell_m, p[1] / cell_m]) != Some(TERMINAL) {
            by_time
                .entry((r.time_s * 1000.0).round() as i64)
                .or_default()
                .push(p);
        }
    }
    let mut min_m = f64::INFINITY;
    for ps in by_time.values() {
        for (i, a) in ps.iter().enumerate() {
            for b in &ps[i + 1..] {
                min_m = min_m.min((a[0] - b[0]).hypot(a[1] - b[1]));
            }
        }
    }
    min_m
}

/// Reads a truth CSV as the SITL writes it (`mavdock demo`'s truth.csv).
pub fn read_truth_csv(path: &std::path::Path) -> Vec<VehicleTruth> {
    use mavdock_sitl::Mode;
    let modes = [
        Mode::Stabilize,
        Mode::AltHold,
        Mode::Auto,
        Mode::Guided,
        Mode::Loiter,
        Mode::Rtl,
        Mode::Land,
        Mode::Brake,
    ];
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(mavdock_sitl::truth::CSV_HEADER));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let x = |i: usize| f[i].parse::<f64>().unwrap();
            VehicleTruth {
                time_s: x(0),
                sysid: f[1].parse().unwrap(),
                pos_enu_m: [x(2), x(3), x(4)],
                vel_enu_mps: [x(5), x(6), x(7)],
                lat_deg: x(8),
                lon_deg: x(9),
                alt_m: x(10),
                mode: *modes.iter().find(|m| m.name() == f[11]).unwrap(),
                armed: f[12] == "1",
                landed: f[13] == "1",
                mission_seq: f[14].parse().unwrap(),
            }
        })
        .collect()
}
