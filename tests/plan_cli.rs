//! End-to-end tests of `mavdock plan`: exit codes, the printed plan, and the
//! JSON document, on the embedded default, the built-in scenarios and bad
//! input written to temporary files.

mod cli_common;

use std::path::PathBuf;
use std::process::Command;

use cli_common::TempDir;

use mavdock::hierarchy::grid::Cell;
use mavdock::report::plan::PlanJson;

fn mavdock(args: &[&str]) -> (u8, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mavdock"))
        .args(args)
        .output()
        .expect("run mavdock");
    (
        out.status.code().expect("exit code") as u8,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn read_json(p: &PathBuf) -> PlanJson {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The JSON's own cell strings obey the move rules and never share a cell.
fn check_json_paths(j: &PlanJson) {
    for v in &j.vehicles {
        assert_eq!(v.cells[0], v.start_cell);
        assert_eq!(*v.cells.last().unwrap(), Cell::new(0, 0));
        assert_eq!(v.cells.len() as u32, v.dock_step + 1);
        let holds = v.cells.windows(2).filter(|w| w[0] == w[1]).count() as u32;
        assert_eq!(holds, v.holds);
        assert_eq!(v.dock_step, v.level + v.holds);
    }
    let horizon = j.vehicles.iter().map(|v| v.cells.len()).max().unwrap_or(0);
    for k in 0..horizon {
        let mut at: Vec<Cell> = j
            .vehicles
            .iter()
            .filter_map(|v| v.cells.get(k).copied())
            .filter(|&c| c != Cell::new(0, 0))
            .collect();
        let n = at.len();
        at.sort();
        at.dedup();
        assert_eq!(at.len(), n, "shared cell at step {k}");
    }
}

#[test]
fn default_plan_is_feasible_and_exits_0() {
    let dir = TempDir::new("default");
    let out = dir.join("default.json");
    let (code, stdout, stderr) = mavdock(&["plan", "--json", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("P2 satisfied"), "{stdout}");
    assert!(stdout.contains("level 6:"), "{stdout}");
    let j = read_json(&out);
    assert!(j.feasible && j.blocked.is_empty() && j.p2.ok);
    assert!(j.vehicles.len() >= 12);
    assert!(j.vehicles.iter().all(|v| v.holds == 0));
    check_json_paths(&j);
}

#[test]
fn blocked_figures_exit_3_under_refuse_and_dock_under_hold() {
    let dir = TempDir::new("blocked");
    for (scenario, rule, level) in [
        ("fig1a-quadrant", "quadrant", 3),
        ("fig1b-level", "level", 3),
        ("fig1c-adjacent", "adjacent_quadrants", 3),
    ] {
        let out = dir.join(&format!("{scenario}.json"));
        let (code, stdout, _) = mavdock(&[
            "plan",
            "--scenario",
            scenario,
            "--json",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 3, "{scenario}: {stdout}");
        assert!(stdout.contains("BLOCKED"), "{stdout}");
        let j = read_json(&out);
        assert!(!j.feasible);
        assert!(
            j.blocked.iter().any(|b| b.rule == rule && b.level == level),
            "{scenario}: {:?}",
            j.blocked
        );

        let (code, stdout, _) = mavdock(&[
            "plan",
            "--scenario",
            &format!("{scenario}.toml"),
            "--policy",
            "hold",
            "--json",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{scenario}: {stdout}");
        assert!(stdout.contains("P2 satisfied with holds"), "{stdout}");
        let j = read_json(&out);
        assert!(!j.feasible && j.p2.ok && j.unplanned.is_empty());
        assert_eq!(j.p2.hold_method.as_deref(), Some("exact"));
        assert!(j.vehicles.iter().any(|v| v.holds > 0));
        check_json_paths(&j);
    }
}

#[test]
fn large_scenarios_plan() {
    let dir = TempDir::new("large");
    let out = dir.join("random.json");
    // random-large selects policy hold itself.
    let (code, stdout, _) = mavdock(&[
        "plan",
        "--scenario",
        "random-large",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}");
    let j = read_json(&out);
    assert_eq!(j.vehicles.len(), 200);
    assert!(j.p2.ok);
    assert_eq!(j.p2.hold_method.as_deref(), Some("heuristic"));
    // Regression guard on the heuristic's quality: on this fleet it meets
    // the four-docks-per-step lower bound, so it is optimal here.
    assert_eq!(j.p2.total_holds, j.p2.holds_lower_bound);
    assert!(stdout.contains("equals the lower bound"), "{stdout}");
    check_json_paths(&j);
    let (code, _, _) = mavdock(&["plan", "--scenario", "random-large", "--policy", "refuse"]);
    assert_eq!(code, 3);
    let (code, stdout, _) = mavdock(&[
        "plan",
        "--scenario",
        "dense",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}");
    let j = read_json(&out);
    assert!(j.feasible && j.vehicles.len() == 48);
    check_json_paths(&j);
}

#[test]
fn bad_input_exits_2_with_a_named_cause() {
    let dir = TempDir::new("bad");
    let cases = [
        ("[grid]\ncell_m = -3\n", "grid.cell_m must be > 0, got -3"),
        ("[grid]\nbogus = 1\n", "unknown field `bogus`"),
        (
            "[[vehicle]]\nsysid = 1\ncell = [1, 1]\n[[vehicle]]\nsysid = 1\ncell = [2, 1]\n",
            "vehicle[1].sysid 1 is already used",
        ),
        (
            "[[vehicle]]\nsysid = 1\nenu_m = [nan, 0.0]\n",
            "vehicle[0].enu_m must be finite",
        ),
        ("vehicle = []\n", "list is empty"),
        ("[grid\n", "not valid TOML"),
    ];
    for (i, (text, expect)) in cases.iter().enumerate() {
        let p = dir.join(&format!("bad{i}.toml"));
        std::fs::write(&p, text).unwrap();
        let (code, stdout, stderr) = mavdock(&["plan", "--scenario", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{text}: {stdout}{stderr}");
        assert!(stderr.contains(expect), "{text}: {stderr}");
        assert!(stderr.starts_with("mavdock: error:"), "{stderr}");
    }
    let (code, _, stderr) = mavdock(&["plan", "--config", "/nonexistent/mavdock.toml"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("cannot read /nonexistent/mavdock.toml"),
        "{stderr}"
    );
    let (code, _, stderr) = mavdock(&["plan", "--scenario", "no-such"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("fig1a-quadrant"), "{stderr}");
}

/// Two vehicles in one cell are a physical state, not bad input: one keeps
/// the cell, the other settles into a free neighbouring cell first.
#[test]
fn two_vehicles_in_one_cell_are_planned_with_a_settle_phase() {
    let dir = TempDir::new("crowded");
    let p = dir.join("crowded.toml");
    std::fs::write(
        &p,
        "[[vehicle]]\nsysid = 1\ncell = [1, 1]\n[[vehicle]]\nsysid = 2\nenu_m = [9.0, 12.0]\n",
    )
    .unwrap();
    let (code, stdout, stderr) = mavdock(&["plan", "--scenario", p.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("settle phase:"), "{stdout}");
    assert!(
        stdout.contains("vehicle 2 settles") && stdout.contains("moves to the free cell"),
        "{stdout}"
    );
    assert!(stdout.contains("P1 holds"), "{stdout}");
}

/// The JSON says who settles, why, from where to where and for how long,
/// and names the pairs closer than rho: vehicles 1 and 2 crowd (1, 1);
/// 3 and 4 landed 1 m apart across the border of (-2, 0) and (-1, 0).
#[test]
fn the_plan_json_has_the_settle_phase_and_the_hazards() {
    let dir = TempDir::new("settle-json");
    let p = dir.join("start.toml");
    std::fs::write(
        &p,
        "[[vehicle]]\nsysid = 1\ncell = [1, 1]\n[[vehicle]]\nsysid = 2\nenu_m = [9.0, 12.0]\n\
         [[vehicle]]\nsysid = 3\nenu_m = [-15.5, 0.0]\n[[vehicle]]\nsysid = 4\nenu_m = [-14.5, 0.0]\n",
    )
    .unwrap();
    let out = dir.join("plan.json");
    let (code, stdout, stderr) = mavdock(&[
        "plan",
        "--scenario",
        p.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("HAZARD: vehicles 3 and 4"), "{stdout}");
    let j = read_json(&out);
    let st = j.start.as_ref().expect("start fields");
    assert!(st.settle_steps > 0);
    assert_eq!(st.settle_s, f64::from(st.settle_steps) * j.step_s);
    let horizon = j.vehicles.iter().map(|v| v.dock_step).max().unwrap();
    assert_eq!(st.total_steps, st.settle_steps + horizon);
    assert_eq!(st.hazards.len(), 1, "{:?}", st.hazards);
    assert_eq!(st.hazards[0].sysids, [3, 4]);
    assert!((st.hazards[0].distance_m - 1.0).abs() < 1e-6);
    let v = |s: u32| st.vehicles.iter().find(|v| v.sysid == s).unwrap();
    // Vehicle 2 leaves the crowded cell for a free neighbour: its docking
    // plan starts from that cell's centre, where its settle phase ends.
    let two = v(2);
    assert!(two.settles);
    assert_eq!(two.reason.as_deref(), Some("crowded"));
    assert!(two.why.as_ref().unwrap().contains("moves to the free cell"));
    assert_eq!(two.measured_cell, Cell::new(1, 1));
    assert_ne!(two.start_cell, Cell::new(1, 1));
    assert_eq!(two.start_cells, two.start_cell.centre());
    assert_eq!(two.measured_cells, [0.9, 1.2]);
    assert_eq!(two.settle_steps, st.settle_steps);
    let planned = j.vehicles.iter().find(|p| p.sysid == 2).unwrap();
    assert_eq!(planned.start_cell, two.start_cell);
    // 3 and 4 settle apart, to their own centres, for being too close.
    for s in [3, 4] {
        assert_eq!(v(s).reason.as_deref(), Some("close"), "{:?}", v(s));
        assert_eq!(v(s).start_cells, v(s).measured_cell.centre());
    }
}

#[test]
fn docked_vehicle_is_reported_and_left_out() {
    let dir = TempDir::new("docked");
    let p = dir.join("docked.toml");
    std::fs::write(
        &p,
        "[[vehicle]]\nsysid = 5\nenu_m = [2.0, -3.0]\n[[vehicle]]\nsysid = 6\ncell = [0, 2]\n",
    )
    .unwrap();
    let out = dir.join("docked.json");
    let (code, stdout, _) = mavdock(&[
        "plan",
        "--scenario",
        p.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}");
    assert!(
        stdout.contains("vehicle 5 is in the terminal cell: docked"),
        "{stdout}"
    );
    let j = read_json(&out);
    assert_eq!(j.docked, vec![5]);
    assert_eq!(j.vehicles.len(), 1);
}

#[test]
fn whole_config_file_with_policy_from_the_file() {
    let dir = TempDir::new("whole");
    let p = dir.join("whole.toml");
    std::fs::write(
        &p,
        r#"
[terminal]
lat_deg = -35.363261
lon_deg = 149.165230
alt_m = 584.0
[grid]
cell_m = 4.0
step_s = 1.0
[safety]
epsilon_cells = 0.2
rho_cells = 0.1
[plan]
policy = "hold"
[limits]
max_speed_mps = 20.0
max_accel_mps2 = 20.0
[[vehicle]]
sysid = 11
cell = [3, 0]
[[vehicle]]
sysid = 12
enu_m = [8.0, 4.0]
[[vehicle]]
sysid = 13
cell = [1, 2]
"#,
    )
    .unwrap();
    let out = dir.join("whole.json");
    let (code, stdout, stderr) = mavdock(&[
        "plan",
        "--config",
        p.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let j = read_json(&out);
    assert_eq!(j.policy, "hold");
    assert_eq!((j.cell_m, j.step_s), (4.0, 1.0));
    // enu_m [8, 4] at 4 m cells is cell (2, 1): three vehicles in NE at level 3.
    assert_eq!(j.blocked.len(), 1);
    assert_eq!(j.p2.total_holds, 1);
    check_json_paths(&j);
    // --policy on the command line wins over the file.
    let (code, _, _) = mavdock(&[
        "plan",
        "--config",
        p.to_str().unwrap(),
        "--policy",
        "refuse",
    ]);
    assert_eq!(code, 3);
}

/// `mavdock plan | head -1`: the reader goes away early; mavdock must end
/// quietly (SIGPIPE, as Unix tools do), not panic in `print!`.
#[cfg(unix)]
#[test]
fn closed_stdout_ends_quietly_without_panic() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_mavdock"))
        .args(["plan", "--scenario", "random-large", "--policy", "hold"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run mavdock");
    // Close the read end before mavdock writes its plan.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "stderr: {stderr}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "status {:?}",
        out.status
    );
}

/// A plan faster than `[limits]` allows: `plan` prints the demands against
/// the limits, names every vehicle that asks too much, and exits 4; with
/// the limits raised the same plan is within them.
#[test]
fn a_plan_beyond_the_vehicle_limits_is_exit_4_naming_vehicle_demand_and_limit() {
    let dir = TempDir::new("limits");
    let p = dir.join("fast.toml");
    std::fs::write(&p, "[grid]\nstep_s = 2.0\n").unwrap();
    let (code, stdout, stderr) = mavdock(&["plan", "--scenario", p.to_str().unwrap()]);
    assert_eq!(code, 4, "{stdout}{stderr}");
    assert!(
        stdout.contains("limits: speed <= 15 m/s, accel <= 4 m/s²")
            && stdout.contains("15.00 m/s² (vehicle 1): EXCEEDED by 16 vehicle(s)"),
        "{stdout}"
    );
    assert!(
        stderr
            .contains("vehicle 1 needs 15.00 m/s² at t = 0.00 s, above limits.max_accel_mps2 = 4"),
        "{stderr}"
    );
    std::fs::write(
        &p,
        "[grid]\nstep_s = 2.0\n[limits]\nmax_accel_mps2 = 16.0\n",
    )
    .unwrap();
    let (code, stdout, stderr) = mavdock(&["plan", "--scenario", p.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(
        stdout.contains("within them (94 % of a limit at most)"),
        "{stdout}"
    );
    // The default config is within its limits.
    let (code, stdout, _) = mavdock(&["plan"]);
    assert_eq!(code, 0, "{stdout}");
    assert!(stdout.contains("within them"), "{stdout}");
}

/// `n` (a multiple of 4) vehicles with ids 1..=n, four per level on the
/// four semi-axes (levels 1..=n/4): distinct cells, and per level two in a
/// closed quadrant, three in two adjacent ones, four in all, so Assumption
/// 3.1 holds and the fleet docks without holds.
fn axes_fleet_toml(n: u32) -> String {
    let mut text = String::new();
    for id in 1..=n {
        let d = (id - 1) / 4 + 1;
        let d = i64::from(d);
        let [x, y] = [[d, 0], [0, d], [-d, 0], [0, -d]][((id - 1) % 4) as usize];
        text += &format!("[[vehicle]]\nsysid = {id}\ncell = [{x}, {y}]\n");
    }
    text
}

/// Offline planning takes identities wider than a MAVLink sysid: 300
/// vehicles, ids 1..=300, are planned and named in the JSON.
#[test]
fn plan_takes_a_fleet_beyond_255_ids() {
    let dir = TempDir::new("wide");
    let fleet = dir.join("wide-300.toml");
    std::fs::write(&fleet, axes_fleet_toml(300)).unwrap();
    let out = dir.join("wide.json");
    let (code, stdout, stderr) = mavdock(&[
        "plan",
        "--scenario",
        fleet.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let j = read_json(&out);
    let mut ids: Vec<u32> = j.vehicles.iter().map(|v| v.sysid).collect();
    ids.sort_unstable();
    assert_eq!(ids, (1..=300).collect::<Vec<u32>>());
    assert_eq!(j.p2.total_holds, 0);
    check_json_paths(&j);
}

/// `run` and `demo` talk MAVLink to the configured fleet: an id beyond a
/// sysid is refused up front (exit 2, naming the entry), before any link,
/// server or output directory; no vehicle is needed.
#[test]
fn live_commands_refuse_an_id_beyond_a_sysid_before_any_link() {
    let dir = TempDir::new("wide-live");
    let fleet = dir.join("wide-300.toml");
    std::fs::write(&fleet, axes_fleet_toml(300)).unwrap();
    let demo_out = dir.join("demo-out");
    for (cmd, extra) in [
        ("run", vec![]),
        ("demo", vec!["--out", demo_out.to_str().unwrap()]),
    ] {
        let mut args = vec![cmd, "--scenario", fleet.to_str().unwrap()];
        args.extend(extra);
        let (code, stdout, stderr) = mavdock(&args);
        assert_eq!(code, 2, "{cmd}: {stdout}{stderr}");
        let want = format!(
            "vehicle[255].sysid 256 is beyond a MAVLink system id (1..=255): `{cmd}` talks MAVLink; `plan` accepts it"
        );
        assert!(stderr.contains(&want), "{cmd}: {stderr}");
        assert!(!stderr.contains("panicked"), "{cmd}: {stderr}");
    }
    assert!(!demo_out.exists(), "demo wrote nothing before refusing");
}
