//! End to end: the in-process SITL with config/default.toml's fleet, the
//! bridge over loopback UDP at a speed-up, and assertions from the SITL's
//! ground truth (not from the bridge's report): every vehicle in its planned
//! cell at every step (one cell closer per step), docked at its planned
//! step, and true separation above ρ while outside the terminal cell.

use mavdock::bridge::RunOptions;
use mavdock::bridge::demo::{DemoOptions, demo};
use mavdock::config::Config;
use mavdock::hierarchy::flight::z_cells;
use mavdock::hierarchy::grid::TERMINAL;

#[test]
fn default_fleet_docks_on_plan_by_ground_truth() {
    let cfg = Config::load(None, None).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let opts = DemoOptions {
        speedup: 10.0,
        truth_hz: 50.0,
        ..DemoOptions::default()
    };
    let d = rt
        .block_on(demo(&cfg, &opts, &RunOptions::default(), None))
        .expect("demo runs");
    let flight = d.outcome.flight.as_ref().expect("flown");
    let cell_m = cfg.grid.cell_m;
    let step_s = cfg.grid.step_s;
    let rho_m = cfg.safety.rho_cells * cell_m;
    assert_eq!(d.outcome.plan.paths.len(), 16);
    for path in &d.outcome.plan.paths {
        let sysid = path.sysid as u8;
        // Plan time 0 on the vehicle's clock; the SITL's clock is the same
        // simulation time as its truth (time_boot_ms = sim ms).
        let t0_s = flight
            .vehicles
            .iter()
            .find(|v| v.sysid == sysid)
            .unwrap()
            .t0_ms
            / 1000.0;
        let truth: Vec<_> = d.truth.iter().filter(|r| r.sysid == sysid).collect();
        let at = |t_s: f64| {
            let r = truth
                .iter()
                .min_by(|a, b| (a.time_s - t_s).abs().total_cmp(&(b.time_s - t_s).abs()))
                .unwrap();
            assert!((r.time_s - t_s).abs() < 0.05, "truth sample near {t_s}");
            [r.pos_enu_m[0] / cell_m, r.pos_enu_m[1] / cell_m]
        };
        let start = path.start.level();
        for k in 0..=path.dock_step() {
            let cell = z_cells(at(t0_s + f64::from(k) * step_s)).unwrap();
            assert_eq!(cell, path.cell_at(k), "vehicle {sysid} at step {k}");
            assert_eq!(
                cell.level(),
                start - k,
                "vehicle {sysid}: one cell closer per step"
            );
        }
        assert_eq!(
            z_cells(at(t0_s + f64::from(path.dock_step()) * step_s)),
            Some(TERMINAL)
        );
        // It landed and disarmed in the terminal cell.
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
    // True separation between every pair at every truth instant after the
    // start, while both are outside the terminal cell.
    let t_start = flight
        .vehicles
        .iter()
        .map(|v| v.t0_ms)
        .fold(f64::MAX, f64::min)
        / 1000.0;
    let mut by_time: std::collections::BTreeMap<i64, Vec<[f64; 2]>> = Default::default();
    for r in d.truth.iter().filter(|r| r.time_s >= t_start) {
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
    assert!(
        min_m > rho_m,
        "true min separation {min_m} m <= rho {rho_m} m"
    );
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}
