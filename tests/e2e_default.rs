//! End to end: the in-process SITL with config/default.toml's fleet, the
//! bridge over loopback UDP at a speed-up, and assertions from the SITL's
//! ground truth (not from the bridge's report): every vehicle in its planned
//! cell at every step (one cell closer per step), docked at its planned
//! step, and true separation above ρ while outside the terminal cell.

mod e2e_common;

use e2e_common::{fly, opts};
use mavdock::bridge::demo::DemoOptions;
use mavdock::config::Config;

#[test]
fn default_fleet_docks_on_plan_by_ground_truth() {
    let cfg = Config::load(None, None).unwrap();
    let d = fly(&cfg, opts());
    assert_eq!(d.outcome.plan.paths.len(), 16);
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}

#[test]
fn wind_and_gps_noise_within_epsilon_still_dock_on_plan() {
    let cfg = Config::load(None, None).unwrap();
    let d = fly(
        &cfg,
        DemoOptions {
            wind_mps: 3.0,
            gps_sigma_m: 0.2,
            seed: 7,
            ..opts()
        },
    );
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}

#[test]
fn a_plan_faster_than_the_vehicles_can_fly_is_refused_and_nothing_flies() {
    // The default fleet on 2 s steps asks up to 15 m/s² (vehicle 1: one
    // cell from rest to rest in one step) of vehicles that do 4 m/s².
    let mut cfg = Config::load(None, None).unwrap();
    cfg.grid.step_s = 2.0;
    let d = fly(&cfg, opts());
    let table = d.outcome.report.table();
    assert_eq!(d.outcome.code, 4, "{table}");
    assert!(d.outcome.flight.is_none());
    let why = d.outcome.report.stopped.clone().unwrap_or_default();
    assert!(
        why.contains("vehicle 1 needs 15.00 m/s²") && why.contains("limits.max_accel_mps2 = 4"),
        "{why}"
    );
    assert!(d.truth.iter().all(|r| !r.armed && r.landed));
}

#[test]
fn blocked_fleet_is_refused_and_nothing_flies() {
    let cfg = Config::load(None, Some("fig1a-quadrant")).unwrap();
    let d = fly(&cfg, opts());
    assert_eq!(d.outcome.code, 3, "{}", d.outcome.report.table());
    assert!(d.outcome.flight.is_none());
    // Ground truth: nobody armed or left the ground.
    assert!(d.truth.iter().all(|r| !r.armed && r.landed));
}
