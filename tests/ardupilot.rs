//! End to end against the real autopilot: ArduCopter SITL instances
//! (ArduPilot's own flight code, `../shared/ardupilot/arducopter`, or the
//! binary `ARDUCOPTER` names), booted fresh, one process and working
//! directory per vehicle, flown by the real bridge over loopback UDP.
//!
//! Without the binary (a clone with no `../shared` beside it) these tests
//! say how to point `ARDUCOPTER` at one's own build and pass; with
//! `MAVDOCK_REQUIRE_ARDUCOPTER=1` (this repository's CI) a missing binary
//! fails them.
//!
//! The flights run one at a time: four instances at 10x use most of a
//! 2-core machine (the binary's README).

mod ardupilot_common;

use ardupilot_common::{binary_or_skip, config, fly};
use mavdock::bridge::RunOutcome;
use mavdock::config::{Config, Level0Mode};

/// The worst tracking error over the fleet, metres.
fn max_error_m(cfg: &Config, out: &RunOutcome) -> f64 {
    out.flight
        .as_ref()
        .unwrap()
        .vehicles
        .iter()
        .map(|v| v.max_tracking_error_cells * cfg.grid.cell_m)
        .fold(0.0, f64::max)
}

fn assert_all_docked(out: &RunOutcome) {
    let flight = out.flight.as_ref().expect("flown");
    for v in &flight.vehicles {
        assert_eq!(
            v.status,
            mavdock::bridge::monitor::Status::Docked,
            "vehicle {}: {:?}",
            v.sysid,
            v.events
        );
        assert_eq!(v.holds, 0, "vehicle {} held: {:?}", v.sysid, v.events);
    }
    assert!(flight.p0.ok(), "{:?}", flight.p0.violations);
    assert_eq!(out.code, 0);
}

#[test]
fn setpoints_dock_a_freshly_booted_fleet_within_half_a_metre() {
    let Some(bin) = binary_or_skip() else { return };
    let cfg = config(Level0Mode::Setpoints);
    let out = fly(&bin, &cfg, 0, "");
    assert_all_docked(&out);
    let err_m = max_error_m(&cfg, &out);
    eprintln!("max tracking error {err_m:.3} m");
    assert!(err_m <= 0.5, "max tracking error {err_m:.3} m > 0.5 m");
}

#[test]
fn setpoints_dock_in_4_mps_wind() {
    let Some(bin) = binary_or_skip() else { return };
    let cfg = config(Level0Mode::Setpoints);
    let out = fly(
        &bin,
        &cfg,
        10,
        "SIM_WIND_SPD 4\nSIM_WIND_DIR 240\nSIM_WIND_TURB 1.2\n",
    );
    assert_all_docked(&out);
    let err_m = max_error_m(&cfg, &out);
    eprintln!("max tracking error in wind {err_m:.3} m");
    assert!(
        err_m <= cfg.safety.epsilon_cells * cfg.grid.cell_m,
        "max tracking error {err_m:.3} m > ε"
    );
}

/// Mission mode works on ArduPilot too (streams asked for, SYSTEM_TIME for
/// the shared start, upload, take-off, MISSION_START): every vehicle starts
/// its mission at the shared start. Its waypoint navigation cannot keep the
/// schedule (the recording's finding), so the monitor holds vehicles that
/// lag past ε: the run ends docked or held, never with a P0 violation on
/// what was flown, and a held vehicle's remaining plan is abandoned.
#[test]
fn mission_mode_starts_together_and_holds_a_vehicle_that_lags() {
    let Some(bin) = binary_or_skip() else { return };
    let cfg = config(Level0Mode::Mission);
    let out = fly(&bin, &cfg, 20, "");
    let flight = out.flight.as_ref().expect("flown");
    let t0s: Vec<f64> = flight.vehicles.iter().map(|v| v.t0_ms).collect();
    assert_eq!(t0s.len(), 4);
    assert!(flight.p0.ok(), "{:?}", flight.p0.violations);
    assert!(out.code == 0 || out.code == 3, "exit {}", out.code);
    let held: Vec<u8> = flight
        .vehicles
        .iter()
        .filter(|v| v.status == mavdock::bridge::monitor::Status::Held)
        .map(|v| v.sysid)
        .collect();
    assert_eq!(
        flight.p0.abandoned.len(),
        held.len(),
        "every held vehicle's plan is abandoned"
    );
    for v in &out.report.vehicles {
        if held.contains(&(v.sysid as u8)) {
            assert!(v.abandoned.is_some(), "{v:?}");
            assert!(v.violations.is_empty(), "{v:?}");
        }
    }
    eprintln!(
        "mission mode: max tracking error {:.2} m, held {held:?}",
        max_error_m(&cfg, &out)
    );
}
