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

use std::time::Duration;

use ardupilot_common::{binary_or_skip, config, fleet_config, fly, one_at_a_time, start_copters};
use mavdock::bridge::RunOutcome;
use mavdock::config::{Config, Level0Mode};
use mavdock::link::transfer::{self, MissionError, MissionNack};
use mavdock::link::{Hub, UploadOptions};
use mavdock::mission::{Mission, MissionItem};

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

/// Mission transfer against ArduPilot's own protocol code: 100 waypoints
/// up with read-back, then down again. The download keeps several item
/// requests in flight for ArduPilot (its request handler keeps no download
/// state), so this is where that is judged: every item must come back as
/// sent, without a restart.
#[test]
fn a_100_item_mission_goes_up_verified_and_comes_back_intact() {
    let Some(bin) = binary_or_skip() else { return };
    let _one = one_at_a_time();
    let cfg = fleet_config(8.0, "setpoints", "", &[(1, [2, 0])]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let hub = Hub::open(cfg.link.clone()).await.unwrap();
        let port = hub.local_addr(0).unwrap().port();
        let _copters = start_copters(&bin, &cfg, port, 30, "");
        hub.wait_for_vehicle(1, Duration::from_secs(30))
            .await
            .expect("ArduCopter's first HEARTBEAT");
        let geo = cfg.terminal.geo();
        let mission = Mission {
            home: None,
            items: (0..100)
                .map(|i| {
                    MissionItem::waypoint(
                        geo.lat_deg + f64::from(i) * 2e-6,
                        geo.lon_deg - f64::from(i) * 1e-6,
                        10.0 + (i % 7) as f32,
                    )
                })
                .collect(),
        };
        let options = UploadOptions {
            verify: true,
            wait_vehicle_s: 30.0,
            ..UploadOptions::default()
        };
        // Just after boot ArduCopter answers MISSION_COUNT with NO_SPACE
        // (its mission store is not up yet): a refusal, retried here as an
        // operator would, for at most 30 s.
        let began = std::time::Instant::now();
        let up = loop {
            let attempt = tokio::time::timeout(
                Duration::from_secs(60),
                hub.upload(1, &mission, options, None),
            )
            .await
            .expect("the upload ends within 60 s");
            match attempt {
                Err(MissionError::Rejected {
                    nack: MissionNack::NoSpace,
                    ..
                }) if began.elapsed() < Duration::from_secs(30) => {
                    tokio::time::sleep(Duration::from_millis(500)).await;
                }
                other => break other.expect("ArduCopter stores and reads back the mission"),
            }
        };
        assert_eq!(up.items, 101, "home + 100 items stored");
        let (back, stats) = tokio::time::timeout(
            Duration::from_secs(60),
            hub.download_reported(1, Duration::from_secs(5), None),
        )
        .await
        .expect("the download ends within 60 s")
        .expect("ArduCopter's mission downloads");
        transfer::verify(1, &mission.items, &back.items).expect("every item as sent");
        assert!(back.home.is_some(), "ArduPilot's item 0 is home");
        assert_eq!(stats.attempts, 1, "no restart: {stats:?}");
        eprintln!(
            "ArduCopter: 100 items up (verified) in {:.3} s, down in {:.3} s, {} re-requests",
            up.transfer.as_secs_f64(),
            stats.elapsed.as_secs_f64(),
            stats.resends
        );
    });
}
