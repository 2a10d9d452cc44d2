//! End to end beyond the default fleet: a vehicle that goes silent
//! mid-flight, a vehicle too weak for its plan held past ε, a sluggish one
//! kept on schedule by speed corrections, a blocked scenario flown with
//! holds, and the dense feasible scenario. The SITL and the bridge over
//! loopback UDP at a speed-up; assertions from the SITL's ground truth.

mod e2e_common;

use e2e_common::{fly, opts};
use mavdock::bridge::demo::DemoOptions;
use mavdock::bridge::monitor::Status;
use mavdock::config::Config;

#[test]
fn a_vehicle_silent_mid_flight_is_lost_its_dependents_held_and_nobody_collides() {
    let cfg = Config::load(None, None).unwrap();
    // Vehicle 8 flies (3, 1) → (3, 0) → (1, 0) → (0, 0), docking at step 4,
    // with vehicles 11 and 16 behind it in the same corridor; it stops
    // talking half a step into its mission and keeps flying it.
    let d = fly(
        &cfg,
        DemoOptions {
            silent: Some((8, 1.0)),
            ..opts()
        },
    );
    let flight = d.outcome.flight.as_ref().expect("flown");
    let table = d.outcome.report.table();
    let status = |s: u8| {
        flight
            .vehicles
            .iter()
            .find(|v| v.sysid == s)
            .unwrap()
            .status
    };
    assert_eq!(status(8), Status::Lost, "{table}");
    assert_eq!(d.outcome.code, 5, "exit code says lost:\n{table}");
    // Held vehicles were held because of vehicle 8 (or of a vehicle held
    // because of it), and at least one was: those whose plan passes near it.
    let held: Vec<_> = flight
        .vehicles
        .iter()
        .filter(|v| v.status == Status::Held)
        .collect();
    let events: Vec<_> = flight
        .vehicles
        .iter()
        .map(|v| (v.sysid, &v.events))
        .collect();
    assert!(!held.is_empty(), "{table}\n{events:?}");
    for v in &held {
        assert!(
            v.events.iter().any(|e| e.contains("passes near vehicle")),
            "vehicle {} held for {:?}",
            v.sysid,
            v.events
        );
    }
    // Everyone else docked on plan, by ground truth.
    for v in flight
        .vehicles
        .iter()
        .filter(|v| v.status == Status::Docked)
    {
        e2e_common::assert_path_on_plan(&cfg, &d, v.sysid);
    }
    // True separation among all, the silent vehicle's true track included.
    let min_m = e2e_common::true_min_separation_m(&cfg, &d);
    let rho_m = cfg.safety.rho_cells * cfg.grid.cell_m;
    assert!(min_m > rho_m, "true min separation {min_m} m <= {rho_m} m");
}

#[test]
fn a_blocked_scenario_flown_under_hold_docks_every_vehicle_at_its_held_step() {
    let mut cfg = Config::load(None, Some("fig1a-quadrant")).unwrap();
    cfg.plan.policy = mavdock::hierarchy::discrete::Policy::Hold;
    let d = fly(&cfg, opts());
    assert!(
        d.outcome
            .plan
            .paths
            .iter()
            .any(|p| !p.hold_steps().is_empty()),
        "the scenario needs holds"
    );
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}

#[test]
fn the_dense_scenario_docks_on_plan() {
    let cfg = Config::load(None, Some("dense")).unwrap();
    // 48 vehicles at 10x on a loaded 2-core machine fell behind (vehicles
    // unheard within the fleet wait, late vehicles held): 5x keeps pace.
    let d = fly(
        &cfg,
        DemoOptions {
            speedup: 5.0,
            ..opts()
        },
    );
    assert_eq!(d.outcome.plan.paths.len(), 48);
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{}", d.outcome.report.table());
}

#[test]
fn a_sluggish_autopilot_gets_speed_corrections_and_still_docks_on_plan() {
    // Speed corrections are mission mode's (setpoints need none), tested on
    // the SITL's simple model, whose waypoint following keeps a schedule
    // unless slowed: ArduCopter's own does not (tests/ardupilot.rs).
    let mut cfg = Config::load(None, None).unwrap();
    cfg.level0.mode = mavdock::config::Level0Mode::Mission;
    // Vehicle 16 (six steps from (3, 3)) answers velocity commands with a
    // 0.6 s lag instead of the fleet's 0.3 s: a disturbance the plan does
    // not model. Its error passes 0.45 ε, so the monitor corrects its speed
    // (measured with corrections off: it passes ε, 0.103 cells, and is held).
    let mut sluggish = mavdock::bridge::demo::sitl_config(&cfg, &opts())
        .unwrap()
        .limits;
    sluggish.velocity_tau_s = 0.6;
    let d = fly(
        &cfg,
        DemoOptions {
            vehicle_limits: vec![(16, sluggish)],
            simple_sitl: true,
            ..opts()
        },
    );
    let table = d.outcome.report.table();
    // Counted in the report JSON, as `--report` writes it.
    let report = serde_json::to_value(&d.outcome.report).unwrap();
    let v16 = report["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["sysid"] == 16)
        .unwrap();
    assert!(
        v16["speed_corrections"].as_u64().unwrap() >= 1,
        "vehicle 16 was corrected:\n{table}\n{v16}"
    );
    assert_eq!(v16["holds"], 0, "{table}");
    assert!(v16["max_tracking_error_cells"].as_f64().unwrap() < cfg.safety.epsilon_cells);
    e2e_common::assert_docked_on_plan(&cfg, &d);
    assert_eq!(d.outcome.code, 0, "{table}");
}

#[test]
fn a_vehicle_past_epsilon_is_held_with_its_dependents_and_nobody_collides() {
    let mut cfg = Config::load(None, None).unwrap();
    cfg.level0.mode = mavdock::config::Level0Mode::Mission;
    // Vehicle 16 is weaker than `[limits]` says: 0.3 m/s² where its plan
    // asks up to 1.7 (the SITL's simple model, where `Limits` is the
    // autopilot's). It cannot keep to its spline, passes ε, and must be
    // held (BRAKE) before it can break the guarantee; the run ends blocked.
    let mut weak = mavdock::bridge::demo::sitl_config(&cfg, &opts())
        .unwrap()
        .limits;
    weak.max_accel_mps2 = 0.3;
    let d = fly(
        &cfg,
        DemoOptions {
            vehicle_limits: vec![(16, weak)],
            simple_sitl: true,
            ..opts()
        },
    );
    let flight = d.outcome.flight.as_ref().expect("flown");
    let table = d.outcome.report.table();
    let v16 = flight.vehicles.iter().find(|v| v.sysid == 16).unwrap();
    assert_eq!(v16.status, Status::Held, "{table}");
    assert!(
        v16.events.iter().any(|e| e.contains("tracking error")),
        "held for {:?}",
        v16.events
    );
    assert_eq!(d.outcome.code, 3, "exit code says held:\n{table}");
    // Anyone else held was held for a vehicle it passes near; everyone
    // docked is on plan by ground truth; nobody came closer than ρ.
    for v in flight.vehicles.iter().filter(|v| v.sysid != 16) {
        match v.status {
            Status::Held => assert!(
                v.events.iter().any(|e| e.contains("passes near vehicle")),
                "vehicle {} held for {:?}",
                v.sysid,
                v.events
            ),
            Status::Docked => e2e_common::assert_path_on_plan(&cfg, &d, v.sysid),
            s => panic!("vehicle {} ended {s:?}:\n{table}", v.sysid),
        }
    }
    let min_m = e2e_common::true_min_separation_m(&cfg, &d);
    let rho_m = cfg.safety.rho_cells * cfg.grid.cell_m;
    assert!(min_m > rho_m, "true min separation {min_m} m <= {rho_m} m");
}
