//! End to end through the command line, as a user runs it:
//! - `mavdock demo --scenario NAME` flies the named scenario's fleet, not
//!   the default one (a blocked figure: refused, exit 3, nobody took off);
//! - `mavdock demo --scenario FILE` flies a small fleet of its own, every
//!   vehicle on plan by the SITL's ground truth (truth.csv);
//! - `mavdock run --discover` against a SITL fleet whose system ids are not
//!   the configured ones (one `udpout` endpoint per simulated vehicle): the
//!   same config without `--discover` names the missing vehicle (exit 5);
//!   with it, the heard vehicles are planned and dock on plan by ground
//!   truth.

mod cli_common;
mod e2e_common;

use std::collections::BTreeSet;

use cli_common::{TempDir, mavdock, text};
use e2e_common::{assert_cells_by_truth, min_separation_by_truth, planned_from_report};
use mavdock::config::Config;

fn read_json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn sysids(truth: &[mavdock_sitl::VehicleTruth]) -> BTreeSet<u8> {
    truth.iter().map(|r| r.sysid).collect()
}

/// Every vehicle of `report`'s plan docked on plan by `truth`, the fleet
/// started together and stayed more than ρ apart outside the terminal cell.
fn assert_report_flight_by_truth(
    cfg: &Config,
    report: &serde_json::Value,
    truth: &[mavdock_sitl::VehicleTruth],
) {
    let planned = planned_from_report(report);
    assert!(!planned.is_empty());
    let t0s: Vec<f64> = planned.iter().map(|p| p.t0_s).collect();
    let t_start = t0s.iter().copied().fold(f64::MAX, f64::min);
    let skew_s = t0s.iter().copied().fold(f64::MIN, f64::max) - t_start;
    assert!(skew_s <= 0.125 * cfg.grid.step_s, "starts {t0s:?}");
    for p in &planned {
        assert_cells_by_truth(cfg.grid.cell_m, cfg.grid.step_s, p, truth);
    }
    let rho_m = cfg.safety.rho_cells * cfg.grid.cell_m;
    let min_m = min_separation_by_truth(cfg.grid.cell_m, t_start, truth);
    assert!(min_m > rho_m, "true min separation {min_m} m <= {rho_m} m");
}

#[test]
fn demo_scenario_by_name_flies_that_scenario_refused_when_blocked() {
    let _one = e2e_common::exclusive_flight();
    let dir = TempDir::new("fig1c");
    let out = mavdock()
        .args(["demo", "--quiet", "--scenario", "fig1c-adjacent", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(3), "{t}");
    let report = read_json(&dir.join("report.json"));
    assert!(
        report["stopped"].as_str().unwrap().contains("blocked"),
        "{report}"
    );
    let unplanned: Vec<u64> = report["plan"]["unplanned"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(unplanned, [1, 2, 3, 4], "{report}");
    // Ground truth: the SITL flew fig1c's four vehicles (not the default 16),
    // and none of them armed or left the ground.
    let truth = e2e_common::read_truth_csv(&dir.join("truth.csv"));
    assert_eq!(sysids(&truth), BTreeSet::from([1, 2, 3, 4]));
    assert!(truth.iter().all(|r| !r.armed && r.landed));
}

#[test]
fn demo_scenario_file_flies_its_own_fleet_on_plan_by_ground_truth() {
    let _one = e2e_common::exclusive_flight();
    let dir = TempDir::new("small");
    let scenario = dir.join("small.toml");
    // Levels 2, 2 and 3 in three quadrants: feasible, no holds.
    std::fs::write(
        &scenario,
        "[[vehicle]]\nsysid = 31\ncell = [2, 0]\n\n\
         [[vehicle]]\nsysid = 32\ncell = [-1, -1]\n\n\
         [[vehicle]]\nsysid = 33\ncell = [-1, 2]\n",
    )
    .unwrap();
    let out = mavdock()
        .args(["demo", "--quiet", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(0), "{t}");
    let cfg = Config::load(None, Some(scenario.to_str().unwrap())).unwrap();
    let report = read_json(&dir.join("report.json"));
    let truth = e2e_common::read_truth_csv(&dir.join("truth.csv"));
    assert_eq!(sysids(&truth), BTreeSet::from([31, 32, 33]));
    assert_eq!(planned_from_report(&report).len(), 3);
    assert_report_flight_by_truth(&cfg, &report, &truth);
}

/// The embedded config with `[[vehicle]]` replaced by vehicle 1 alone (not
/// in the SITL fleet), one `udpout` endpoint per simulated vehicle, the
/// link timeouts `mavdock demo` uses at 10x, and a 4 s fleet wait.
fn run_config(endpoints: &[String]) -> String {
    let mut t: toml::Table = toml::from_str(mavdock::config::DEFAULT_TOML).unwrap();
    let d = mavdock::link::LinkSettings::default();
    let scaled = |s: f64, floor_s: f64| toml::Value::Float((s / 10.0).max(floor_s).min(s));
    let mut link = toml::Table::new();
    link.insert("endpoints".into(), endpoints.to_vec().into());
    link.insert("stale_after_s".into(), toml::Value::Float(0.5));
    let mut command = toml::Table::new();
    command.insert(
        "ack_timeout_s".into(),
        scaled(d.command.ack_timeout_s, 0.15),
    );
    let mut mission = toml::Table::new();
    mission.insert("ack_timeout_s".into(), scaled(d.mission.ack_timeout_s, 0.2));
    mission.insert(
        "item_timeout_s".into(),
        scaled(d.mission.item_timeout_s, 0.1),
    );
    link.insert("command".into(), command.into());
    link.insert("mission".into(), mission.into());
    t.insert("link".into(), link.into());
    let mut m = toml::Table::new();
    m.insert("wait_fleet_s".into(), toml::Value::Float(4.0));
    t.insert("mission".into(), m.into());
    let mut v = toml::Table::new();
    v.insert("sysid".into(), 1.into());
    v.insert("cell".into(), vec![1, 0].into());
    t.insert("vehicle".into(), vec![toml::Value::from(v)].into());
    toml::to_string(&t).unwrap()
}

#[test]
fn run_discover_plans_the_heard_fleet_and_it_docks_on_plan_by_ground_truth() {
    let _one = e2e_common::exclusive_flight();
    // The SITL's fleet: three vehicles with system ids nobody configured.
    let fleet_cfg = Config::from_toml(
        &format!(
            "{}\n[[vehicle]]\nsysid = 21\ncell = [2, 0]\n\n\
             [[vehicle]]\nsysid = 22\ncell = [-1, -1]\n\n\
             [[vehicle]]\nsysid = 23\ncell = [0, 3]\n",
            strip_vehicles(mavdock::config::DEFAULT_TOML)
        ),
        "the SITL fleet",
    )
    .unwrap();
    let sitl = mavdock::bridge::demo::sitl_config(&fleet_cfg, &e2e_common::opts()).unwrap();
    assert!(sitl.gcs.is_none(), "vehicles answer whoever writes to them");
    // The SITL runs on this runtime's threads while the CLI runs below.
    let rt = tokio::runtime::Runtime::new().unwrap();
    let fleet = rt.block_on(mavdock_sitl::Fleet::start(sitl)).unwrap();
    let endpoints: Vec<String> = fleet
        .vehicles()
        .iter()
        .map(|v| format!("udpout:{}", v.addr))
        .collect();
    let dir = TempDir::new("discover");
    let config = dir.join("run.toml");
    std::fs::write(&config, run_config(&endpoints)).unwrap();
    let run_cfg = Config::load(Some(&config), None).unwrap();
    let report_path = dir.join("report.json");

    let without = mavdock()
        .args(["run", "--quiet", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let with = mavdock()
        .args(["run", "--quiet", "--discover", "--config"])
        .arg(&config)
        .arg("--report")
        .arg(&report_path)
        .output()
        .unwrap();
    let truth = fleet.truth_history();
    let _ = rt.block_on(fleet.shutdown());

    let t = text(&without);
    assert_eq!(without.status.code(), Some(5), "{t}");
    assert!(
        t.contains("vehicles not ready")
            && t.contains("1: no HEARTBEAT")
            && t.contains("heard: [21, 22, 23]"),
        "{t}"
    );
    let t = text(&with);
    assert_eq!(with.status.code(), Some(0), "{t}");
    let report = read_json(&report_path);
    let planned: BTreeSet<u8> = planned_from_report(&report)
        .iter()
        .map(|p| p.sysid)
        .collect();
    assert_eq!(planned, BTreeSet::from([21, 22, 23]), "{t}");
    assert_report_flight_by_truth(&run_cfg, &report, &truth);
}

/// `text` without its `[[vehicle]]` tables.
fn strip_vehicles(text: &str) -> String {
    let mut t: toml::Table = toml::from_str(text).unwrap();
    t.remove("vehicle");
    toml::to_string(&t).unwrap()
}
