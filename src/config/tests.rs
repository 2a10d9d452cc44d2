//! Unit tests of the config: parsing, defaults, scenarios, validation.

use super::*;
use crate::hierarchy::discrete::fleets::{assumption_fleet, random_fleet};

const MIN: &str = r#"
[terminal]
lat_deg = 47.0
lon_deg = 8.0
alt_m = 400.0
[grid]
cell_m = 10.0
step_s = 2.0
[safety]
epsilon_cells = 0.1
rho_cells = 0.2
[[vehicle]]
sysid = 1
cell = [2, -1]
"#;

fn with(extra: &str) -> Result<Config, ConfigError> {
    Config::from_layers(&[(MIN, "min"), (extra, "extra")])
}

fn err(extra: &str) -> String {
    with(extra).unwrap_err().to_string()
}

#[test]
fn a_nan_or_huge_setpoint_lead_is_refused_by_name() {
    // TOML has nan and inf literals; a NaN lead once held every vehicle.
    for bad in ["nan", "inf", "-0.1", "2.5"] {
        let e = err(&format!("[level0]\nlead_s = {bad}\n"));
        assert!(e.contains("level0.lead_s"), "{bad}: {e}");
    }
    assert_eq!(with("[level0]\nlead_s = 0.2\n").unwrap().level0.lead_s, 0.2);
}

#[test]
fn minimal_file_is_complete_with_defaults() {
    let c = Config::from_toml(MIN, "min").unwrap();
    assert_eq!(c.plan.policy, Policy::Refuse);
    assert_eq!(
        c.spline,
        SplineSection {
            tau: 100.0,
            end: EndCondition::Dock,
            samples_per_step: 8,
            ramp_s: 0.0,
        }
    );
    assert_eq!(
        c.fleet().unwrap(),
        vec![Vehicle {
            sysid: 1,
            cell: Cell::new(2, -1)
        }]
    );
}

#[test]
fn validation_names_the_field() {
    assert_eq!(
        err("[grid]\ncell_m = -3"),
        "grid.cell_m must be > 0, got -3"
    );
    assert_eq!(
        err("[grid]\nstep_s = nan"),
        "grid.step_s must be > 0, got NaN"
    );
    assert!(
        err("[safety]\nepsilon_cells = 0.5")
            .starts_with("safety.epsilon_cells must be in (0, 0.5)")
    );
    assert!(err("[safety]\nrho_cells = -1").starts_with("safety.rho_cells"));
    assert!(
        err("[spline]\nsamples_per_step = 0")
            .starts_with("spline.samples_per_step must be in 1..=64")
    );
    assert!(
        err("[spline]\nsamples_per_step = 4294967295")
            .starts_with("spline.samples_per_step must be in 1..=64")
    );
    assert!(err("[spline]\ntau = inf").starts_with("spline.tau"));
    assert_eq!(err("[spline]\ntau = 0"), "spline.tau must be > 0, got 0");
    assert_eq!(
        err("[limits]\nmax_accel_mps2 = 0"),
        "limits.max_accel_mps2 must be > 0, got 0"
    );
    assert_eq!(
        err("[limits]\nmax_speed_mps = -inf"),
        "limits.max_speed_mps must be > 0, got -inf"
    );
    assert!(err("[limits]\nmax_jerk = 1").contains("max_jerk"));
    assert!(err("[terminal]\nlat_deg = 95").contains("terminal latitude"));
    let e = err("[[vehicle]]\nsysid = 3\ncell = [1, 0]\nenu_m = [3.0, 4.0]");
    assert!(
        e.contains("vehicle[0] (sysid 3) needs exactly one of"),
        "{e}"
    );
    let e = err("[[vehicle]]\nsysid = 3\n");
    assert!(e.contains("got 0"), "{e}");
    let e = err("[[vehicle]]\nsysid = 3\ncell = [1, 0]\n[[vehicle]]\nsysid = 3\ncell = [2, 0]");
    assert_eq!(e, "vehicle[1].sysid 3 is already used by vehicle[0]");
    let e = err("[[vehicle]]\nsysid = 4294967296\ncell = [1, 0]");
    assert!(
        e.contains("sysid must be in 1..=4294967295, got 4294967296"),
        "{e}"
    );
    let e = err("[[vehicle]]\nsysid = -1\ncell = [1, 0]");
    assert!(e.contains("got -1"), "{e}");
    let e = err("[[vehicle]]\nsysid = 0\ncell = [1, 0]");
    assert!(e.contains("got 0"), "{e}");
    let e = err("[[vehicle]]\nsysid = 4\nenu_m = [nan, 1.0]");
    assert_eq!(e, "vehicle[0].enu_m must be finite, got NaN");
    let e = err("[[vehicle]]\nsysid = 4\ngeo = [47.0, inf]");
    assert!(e.starts_with("vehicle[0].geo"), "{e}");
    let e = err("vehicle = []");
    assert!(e.contains("vehicle list is empty"), "{e}");
}

/// A fleet from elsewhere (`replay`'s tlog) needs no `[[vehicle]]`;
/// vehicles that are listed are still checked.
#[test]
fn a_config_without_vehicles_loads_for_a_fleet_from_elsewhere() {
    let dir = std::env::temp_dir().join(format!("mavdock-nofleet-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let settings = DEFAULT_TOML.split("[[vehicle]]").next().unwrap();
    let path = dir.join("nofleet.toml");
    std::fs::write(&path, settings).unwrap();
    let e = Config::load(Some(&path), None).unwrap_err().to_string();
    assert!(e.contains("vehicle list is empty"), "{e}");
    let c = Config::load_without_fleet(Some(&path), None).unwrap();
    assert!(c.vehicles.is_empty());
    let dup = format!(
        "{settings}[[vehicle]]\nsysid = 1\ncell = [1, 0]\n[[vehicle]]\nsysid = 1\ncell = [2, 0]\n"
    );
    std::fs::write(&path, dup).unwrap();
    assert!(Config::load_without_fleet(Some(&path), None).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// One default: the code's and default.toml's samples per step agree.
#[test]
fn the_code_default_is_default_toml() {
    let d = Config::from_toml(DEFAULT_TOML, "default").unwrap();
    assert_eq!(
        d.spline.samples_per_step,
        SplineSection::default().samples_per_step
    );
    assert_eq!(d.safety.max_range_m, 2000.0);
}

/// Positions beyond the operating radius are refused with the
/// distance; a radius the planner cannot span is refused too.
#[test]
fn far_positions_and_radii_are_refused() {
    let e = err("[[vehicle]]\nsysid = 2\ncell = [300, 0]");
    assert_eq!(
        e,
        "vehicle[0] cell (300, 0) is 3000 m from the terminal, beyond the operating radius safety.max_range_m = 2000 m"
    );
    // The antipode, by latitude and longitude.
    let e = err("[[vehicle]]\nsysid = 2\ngeo = [-47.0, -172.0]");
    assert!(e.contains("beyond the operating radius"), "{e}");
    let e = err("[[vehicle]]\nsysid = 2\nenu_m = [1500.0, -1500.0]");
    assert!(e.contains("2121 m from the terminal"), "{e}");
    // Configurable.
    with("[safety]\nepsilon_cells = 0.1\nrho_cells = 0.2\nmax_range_m = 5000\n[[vehicle]]\nsysid = 2\ncell = [300, 0]")
        .unwrap();
    let e = err("[safety]\nepsilon_cells = 0.1\nrho_cells = 0.2\nmax_range_m = 1e9");
    assert!(
        e.starts_with("safety.max_range_m is 100000000 cells"),
        "{e}"
    );
    let e = err("[safety]\nepsilon_cells = 0.1\nrho_cells = 0.2\nmax_range_m = nan");
    assert!(e.starts_with("safety.max_range_m must be > 0"), "{e}");
}

proptest::proptest! {
    /// Every duration of the config that validates converts to a
    /// `Duration` (and a deadline) without a panic, for any f64.
    #[test]
    fn any_configured_duration_is_checked(v in proptest::prelude::any::<f64>(), field in 0usize..7) {
        let mut c = Config::from_toml(MIN, "min").unwrap();
        match field {
            0 => c.mission.wait_fleet_s = v,
            1 => c.mission.landing_budget_s = v,
            2 => c.link.stale_after_s = v,
            3 => c.link.heartbeat_period_s = v,
            4 => c.link.mission.ack_timeout_s = v,
            5 => c.link.mission.item_timeout_s = v,
            _ => c.link.command.ack_timeout_s = v,
        }
        if c.validate().is_ok() {
            proptest::prop_assert!(crate::timing::checked_secs("x", v, false).is_ok());
            let d = c.link.stale_after() + c.link.heartbeat_period() + c.link.mission.ack_timeout();
            let _ = crate::timing::after(tokio::time::Instant::now(), d);
        }
    }
}

/// Durations the runtime could not add to a clock are refused.
#[test]
fn huge_durations_are_refused() {
    for (toml, field) in [
        ("[mission]\nwait_fleet_s = 1e300", "mission.wait_fleet_s"),
        ("[link]\nstale_after_s = 1e19", "link.stale_after_s"),
        (
            "[link]\nheartbeat_period_s = 1e300",
            "link.heartbeat_period_s",
        ),
        (
            "[link.mission]\nack_timeout_s = 1e300",
            "link.mission.ack_timeout_s",
        ),
    ] {
        let e = err(toml);
        assert!(
            e.starts_with(field) && e.contains("at most 1e9"),
            "{toml}: {e}"
        );
    }
}

#[test]
fn unknown_keys_and_bad_types_are_errors() {
    let e = err("[grid]\ncel_m = 3.0");
    assert!(e.contains("cel_m"), "{e}");
    let e = err("[plan]\npolicy = \"wait\"");
    assert!(e.contains("wait"), "{e}");
    let e = err("[mystery]\nx = 1");
    assert!(e.contains("mystery"), "{e}");
    let e = Config::from_toml("[grid\n", "broken.toml").unwrap_err();
    assert_eq!(e.to_string(), "broken.toml is not valid TOML");
    let e = Config::from_toml("[grid]\ncell_m = 1.0\nstep_s = 1.0", "partial.toml").unwrap_err();
    assert!(e.to_string().contains("terminal"), "{e}");
}

#[test]
fn scenario_layers_merge_tables_and_replace_the_fleet() {
    let c = with("[grid]\ncell_m = 5.0\n[plan]\npolicy = \"hold\"\n[[vehicle]]\nsysid = 9\nenu_m = [12.5, -7.6]")
        .unwrap();
    assert_eq!(
        c.grid,
        Grid {
            cell_m: 5.0,
            step_s: 2.0
        }
    );
    assert_eq!(c.plan.policy, Policy::Hold);
    // 12.5 m is a border at 5 m cells: toward the terminal.
    assert_eq!(
        c.fleet().unwrap(),
        vec![Vehicle {
            sysid: 9,
            cell: Cell::new(2, -2)
        }]
    );
}

#[test]
fn geo_positions_map_through_the_terminal_frame() {
    let frame = LocalFrame::new(Geo {
        lat_deg: 47.0,
        lon_deg: 8.0,
        alt_m: 400.0,
    })
    .unwrap();
    let g = frame.to_geo(crate::geo::Enu {
        east_m: -31.0,
        north_m: 19.0,
        up_m: 0.0,
    });
    let extra = format!(
        "[[vehicle]]\nsysid = 5\ngeo = [{}, {}]",
        g.lat_deg, g.lon_deg
    );
    let c = with(&extra).unwrap();
    assert_eq!(c.fleet().unwrap()[0].cell, Cell::new(-3, 2));
}

#[test]
fn embedded_default_and_scenarios_are_valid() {
    let d = Config::load(None, None).unwrap();
    let fleet = d.fleet().unwrap();
    assert!(fleet.len() >= 12);
    for (name, _) in SCENARIOS {
        let c = Config::load(None, Some(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        c.fleet().unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    assert!(matches!(
        Config::load(None, Some("no-such-scenario")),
        Err(ConfigError::UnknownScenario { .. })
    ));
}

#[test]
fn random_large_scenario_is_the_seeded_fleet() {
    // config/scenarios/random-large.toml was written from this generator;
    // its header names the seed, count and radius.
    let c = Config::load(None, Some("random-large")).unwrap();
    let expect = random_fleet(2026, 200, 14);
    assert_eq!(c.fleet().unwrap(), expect);
}

#[test]
fn feasible_100_scenario_is_the_seeded_fleet() {
    // config/scenarios/feasible-100.toml was written from this generator
    // (the header names seed, count and max level); 100 vehicles, so the
    // generator's cap of two per level on average did not cut it.
    let c = Config::load(None, Some("feasible-100")).unwrap();
    let expect = assumption_fleet(2026, 100, 50);
    assert_eq!(expect.len(), 100);
    assert_eq!(c.fleet().unwrap(), expect);
}

/// Identities are u32 (offline planning takes any); duplicates are found
/// among wide ids too, naming both entries; only a command that talks
/// MAVLink to the fleet needs them in 1..=255, and says which entry is not.
#[test]
fn wide_ids_are_unique_and_refused_only_by_live_commands() {
    let c = with(
        "[[vehicle]]\nsysid = 300\ncell = [1, 0]\n[[vehicle]]\nsysid = 4294967295\ncell = [2, 0]",
    )
    .unwrap();
    let ids: Vec<u32> = c.fleet().unwrap().iter().map(|v| v.sysid).collect();
    assert_eq!(ids, [300, u32::MAX]);
    // 70000 and 70000 - 65536 = 4464 would share a u16 slot, 256 and 0 a u8
    // one: only equal ids clash.
    let text = "[[vehicle]]\nsysid = 70000\ncell = [1, 0]\n[[vehicle]]\nsysid = 4464\ncell = [2, 0]\n\
                [[vehicle]]\nsysid = 256\ncell = [3, 0]\n[[vehicle]]\nsysid = 70000\ncell = [4, 0]";
    assert_eq!(
        err(text),
        "vehicle[3].sysid 70000 is already used by vehicle[0]"
    );
    let e = c.mavlink_sysids("run").unwrap_err().to_string();
    assert_eq!(
        e,
        "vehicle[0].sysid 300 is beyond a MAVLink system id (1..=255): `run` talks MAVLink; `plan` accepts it"
    );
    let narrow =
        with("[[vehicle]]\nsysid = 255\ncell = [1, 0]\n[[vehicle]]\nsysid = 1\ncell = [2, 0]")
            .unwrap();
    assert_eq!(narrow.mavlink_sysids("demo").unwrap(), [255, 1]);
}
